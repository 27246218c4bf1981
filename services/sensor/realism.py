"""Realism check of the simulated BioTac: the same channel statistics on simulated and real trials.

Every statistic is computed per trial on one class of frames and then summarised over trials
(median, min, max). The frame classes, from the trial's labels (§3.3):

- ``rest``: the leading run of no-contact frames (label -1), at most `REST_WINDOW` frames (the
  same window the Penn importer takes its baseline from). Tared recordings (``meta["tared"]``,
  the BioTac-slide set) start in contact and have no rest of their own: no rest statistics.
- ``contact``: every contact frame (label != -1), slipping or not. For the Penn recordings,
  the squeeze that holds and slides (its press, hold and slide: `penn_phases`), the one
  contact a simulated collection trial has: their tap and second squeeze (tared Pdc ~240-385
  counts whatever the squeeze's target) have no counterpart in §3.2's procedure.
- Drifts and ranges (``grows_with_length``) are compared only between trials whose frames of
  the class last alike (within `LENGTH_RATIO_MAX`); statistics over the contact's first
  second compare otherwise.
- Electrode changes are also given per tared Pdc count; each source is compared with the
  simulated trials of its load (`matched_sim`: the Penn squeezes hold at ~150 counts, the
  slide CSVs at ~34; `REALISM_COLLECTS` collects at 35 and 150, each at its source's
  sliding speed).
- ``press`` and ``hold``: contact frames not known to slip (label 0, or -2 = contact with
  unknown slip state) in runs of at least `HOLD_MIN_RUN` frames (a contact held for 0.1 s, not
  a momentary dip of the arm's speed in the middle of a slide: the BioTac-slide set has 1-4
  frame dips), split where tared Pdc first reaches `SETTLED_FRACTION` of the run's held level
  (`settle`): the press before, the hold after. The Penn recordings have no kinematics (all
  contact frames are -2): their run is the squeeze-and-hold phase `penn_phases` finds from the
  signals. The split is what makes the holds comparable: a Penn squeeze holds for seconds after
  a press of ~0.8 s, while a collection slip trial slides as soon as its target is reached
  (§3.2), so its pre-slide frames are mostly press, where the AC-coupled Pac follows the ramp.
  A collection's slip trial has no hold at all: past its press its slide's speed ramps in
  (controller/survey.py) and loads the skin tangentially while it still sticks, labelled static
  by the skin's sliding, which no squeeze-and-hold does (those frames read 39-139 counts of Pac
  RMS against a still hold's ~4).
- ``slide``: slip frames (label 1); for the Penn recordings the slide phase of `penn_phases`
  (signed counts, unlike the rectified BioTac-slide set).
- ``steady_slide``: the middle half of the longest run of slide frames, contiguous for a
  spectrum. Outside it lie the onset's pressure transient and the release, and on the Penn
  slides an event 4.0 s (3.8-4.2 s) into their ~5 s slide, where Pdc dips and the electrodes
  spike, that holds a median 94% of the slide's 10-30 Hz Pac energy: over their whole run less
  its first and last 0.2 s, Penn's 10-30 Hz band read 16.9 counts RMS, over the middle 4.3.
  The Penn slides last 4.8-5.1 s, so their middle half ends 0.0-0.2 s before that event.
- ``all``: every frame.

A trial contributes to a statistic only when the class has at least `MIN_FRAMES` frames.
Statistics that need raw levels skip tared trials; statistics whose value changes when the
signal is rectified (per-frame std, signed change, range) skip ``meta["rectified"]`` trials
(the BioTac-slide counts are |x - rest|). Pac RMS about the baseline is the same for a signal
and its rectified copy, which is why it is given next to the per-frame std.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from scipy.signal import welch

from slipguard.constants import (
    FRAME_DT,
    FRAME_HZ,
    LABEL_NO_CONTACT,
    LABEL_SLIP,
    LABEL_STATIC,
    LABEL_UNKNOWN,
    N_ELECTRODES,
    P_THRESH_COUNTS,
    PAC_HZ,
    PAC_PER_FRAME,
)
from slipguard.data.dataset import Trial
from slipguard.errors import UserError
from slipguard.markdown import md_table
from slipguard.skin_mechanics import (
    BIOTAC_FEM_DEPTH_MM,
    BIOTAC_FEM_FORCE_N,
    DEFAULT_TIP_LAW,
    TIP_LAWS,
)
from slipguard.tactile.labels import displacement_per_frame

REST_WINDOW = 100  # frames of the leading rest run used for rest statistics (1 s)
MIN_FRAMES = 20  # frames a class needs in a trial before that trial contributes (0.2 s)
HOLD_MIN_RUN = 10  # consecutive non-slip contact frames that make a hold (0.1 s)
SETTLED_FRACTION = 0.9  # a press ends where tared Pdc first reaches this share of its hold
STEADY_SHARE = 0.5  # the middle share of a slide that its spectrum is taken over

_E = slice(0, N_ELECTRODES)
_PAC = slice(N_ELECTRODES, N_ELECTRODES + PAC_PER_FRAME)
_PDC, _TDC, _TAC = N_ELECTRODES + PAC_PER_FRAME, N_ELECTRODES + PAC_PER_FRAME + 1, -1


@dataclass(frozen=True)
class Frames:
    """The frames of one class of one trial: raw and tared x_t (eq. 2) and fingertip speed."""

    raw: np.ndarray  # (n, 44) counts
    tared: np.ndarray  # (n, 44) counts - baseline
    speed: np.ndarray  # (n,) m/s, NaN without kinematics
    pdc_rate: np.ndarray  # (n,) counts/s, the tared Pdc's rate over the whole trial


@dataclass(frozen=True)
class Stat:
    """One statistic: its frame class, unit, definition and per-trial function."""

    name: str
    frames: str
    unit: str
    doc: str
    fn: Callable[[Frames], float]
    needs_raw: bool = False  # raw levels: undefined for tared recordings
    sign_sensitive: bool = False  # changes under rectification: undefined for rectified ones
    grows_with_length: bool = False  # a drift or range: compared only on trials of like length
    per_sensor: bool = False  # a sensor's own offset: compared only against enough sensors
    procedure: str = ""  # why the procedure, not the rig, sets it: shown, never judged


def _rms(x: np.ndarray) -> np.ndarray:
    """RMS of each row: equal for a signal and its rectified copy."""
    return np.sqrt(np.mean(x**2, axis=1))


def _spread(x: np.ndarray) -> float:
    return float(np.percentile(x, 99) - np.percentile(x, 1))


def _median_of(
    per_frame: Callable[[np.ndarray], np.ndarray], part: slice | int, tared: bool
) -> Callable[[Frames], float]:
    """fn(Frames): median over frames of `per_frame` applied to one part of x_t."""
    return lambda f: np.median(per_frame((f.tared if tared else f.raw)[:, part]))


def _each(fn: Callable, axis: int) -> Callable[[np.ndarray], np.ndarray]:
    return lambda x: fn(x, axis=axis)


def _mean_abs(x: np.ndarray) -> np.ndarray:
    return np.mean(np.abs(x), axis=1)


def _max_abs(x: np.ndarray) -> np.ndarray:
    return np.max(np.abs(x), axis=1)


def _per_pdc(per_frame: Callable[[np.ndarray], np.ndarray]) -> Callable[[Frames], float]:
    """fn(Frames): median over pressed frames of an electrode statistic per tared Pdc count,
    the electrodes' sensitivity to pressure: comparable between holds at different loads."""

    def fn(f: Frames) -> float:
        pdc = f.tared[:, _PDC]
        pressed = pdc >= P_THRESH_COUNTS
        return (
            np.median(per_frame(f.tared[pressed][:, _E]) / pdc[pressed])
            if pressed.any()
            else math.nan
        )

    return fn


def _ramp_gain(f: Frames) -> float:
    """Least-squares slope through the origin of the frame mean of tared Pac against the Pdc
    rate: an AC coupling's answer to a ramp (G * tau of a first-order high-pass)."""
    rate, pac = f.pdc_rate, np.mean(f.tared[:, _PAC], axis=1)
    power = float(rate @ rate)
    return float(rate @ pac) / power if power > 0 else math.nan


# Pac bands of a steady slide: a real slide's Pac swings from frame to frame (10-100 Hz) where
# the per-frame spread and RMS cannot tell where its power lies
PAC_BANDS_HZ = ((10.0, 30.0), (30.0, 100.0), (100.0, 300.0), (300.0, 1100.0))
_WELCH_SAMPLES = 512  # 0.23 s segments: 4.3 Hz resolution at PAC_HZ


def _pac_band_rms(lo: float, hi: float) -> Callable[[Frames], float]:
    """fn(Frames): RMS (counts) of the frames' Pac samples, in time order, within lo-hi Hz
    (Welch's power spectral density integrated over the band; the top band takes Nyquist)."""

    def fn(f: Frames) -> float:
        x = f.tared[:, _PAC].ravel()
        freq, power = welch(x, fs=PAC_HZ, nperseg=min(_WELCH_SAMPLES, len(x)))
        band = (freq >= lo) & ((freq < hi) | (hi >= PAC_HZ / 2))  # the top band: Nyquist too
        return float(np.sqrt(np.sum(power[band]) * (freq[1] - freq[0])))

    return fn


# Tdc stays flat for about a second after a contact begins and then cools (the thermistor's
# lag, thermal.py) and Tac rises to its peak by ~3 s, so a cooling rate or a Tac level depends
# on how long it is measured: both sources over the same first second of contact (a simulated
# collection contact lasts ~1.4 s, a Penn squeeze ~16)
COOLING_WINDOW_S = 1.0
COOLING_FRAMES = round(COOLING_WINDOW_S * FRAME_HZ)


def _slope_per_s(x: np.ndarray) -> float:
    """Least-squares slope of a series sampled at FRAME_HZ, per second."""
    t = np.arange(len(x)) / FRAME_HZ
    return float(np.polyfit(t, x, 1)[0]) if len(x) > 1 else math.nan


_FRAME_STD = "median over frames of the std of a frame's 22 Pac samples"
_FRAME_RMS = "median over frames of the RMS of a frame's 22 tared Pac samples"
_IDENT = np.asarray

# fmt: off
STATS: tuple[Stat, ...] = (
    Stat("pdc_rest_level", "rest", "counts", "median raw Pdc",
         _median_of(_IDENT, _PDC, False), needs_raw=True, per_sensor=True),
    Stat("pdc_rest_std", "rest", "counts", "std of Pdc (sensor noise)",
         lambda f: np.std(f.raw[:, _PDC])),
    Stat("electrode_rest_level", "rest", "counts", "median over electrodes of each one's median",
         lambda f: np.median(np.median(f.raw[:, _E], axis=0)), needs_raw=True, per_sensor=True),
    Stat("electrode_rest_min", "rest", "counts", "lowest electrode median",
         lambda f: np.min(np.median(f.raw[:, _E], axis=0)), needs_raw=True, per_sensor=True),
    Stat("electrode_rest_max", "rest", "counts", "highest electrode median",
         lambda f: np.max(np.median(f.raw[:, _E], axis=0)), needs_raw=True, per_sensor=True),
    Stat("electrode_rest_std", "rest", "counts", "median over electrodes of each one's std",
         lambda f: np.median(np.std(f.raw[:, _E], axis=0))),
    Stat("pac_rest_level", "rest", "counts", "median raw Pac sample",
         _median_of(_IDENT, _PAC, False), needs_raw=True, per_sensor=True),
    Stat("pac_rest_frame_std", "rest", "counts", _FRAME_STD,
         _median_of(_each(np.std, 1), _PAC, False), sign_sensitive=True),
    Stat("pac_rest_rms", "rest", "counts", _FRAME_RMS, _median_of(_rms, _PAC, True)),
    Stat("tdc_rest_level", "rest", "counts", "median raw Tdc",
         _median_of(_IDENT, _TDC, False), needs_raw=True, per_sensor=True),
    Stat("tdc_rest_std", "rest", "counts", "std of Tdc", lambda f: np.std(f.raw[:, _TDC])),
    Stat("tac_rest_level", "rest", "counts", "median raw Tac",
         _median_of(_IDENT, _TAC, False), needs_raw=True, per_sensor=True),
    Stat("tac_rest_std", "rest", "counts", "std of Tac", lambda f: np.std(f.raw[:, _TAC])),
    Stat("pdc_contact_median", "contact", "counts", "median tared Pdc",
         _median_of(_IDENT, _PDC, True)),
    Stat("pdc_contact_p95", "contact", "counts", "95th percentile of tared Pdc",
         lambda f: np.percentile(f.tared[:, _PDC], 95)),
    Stat("pdc_slide_median", "slide", "counts", "median tared Pdc",
         _median_of(_IDENT, _PDC, True)),
    Stat("pdc_press_rate", "press", "counts/s", "median rate of tared Pdc",
         lambda f: np.median(f.pdc_rate),
         procedure="how fast the finger presses is the procedure's choice, not the rig's "
                   "(§3.2 gives no speed; the Penn gripper squeezes slower): shown to read "
                   "the ramp gain by"),
    Stat("pac_press_ramp_gain", "press", "counts/(count/s)",
         "least-squares slope through 0 of the frame mean of tared Pac on the Pdc rate "
         "(the AC coupling's ramp response)", _ramp_gain, sign_sensitive=True),
    Stat("electrode_hold_mean_change", "hold", "counts",
         "median over frames of the mean tared electrode (signed)",
         _median_of(_each(np.mean, 1), _E, True), sign_sensitive=True),
    Stat("electrode_hold_min_change", "hold", "counts",
         "median over frames of the lowest tared electrode (pressed ones fall)",
         _median_of(_each(np.min, 1), _E, True), sign_sensitive=True),
    Stat("electrode_hold_max_change", "hold", "counts",
         "median over frames of the highest tared electrode (some side ones rise)",
         _median_of(_each(np.max, 1), _E, True), sign_sensitive=True),
    Stat("electrode_hold_mean_abs", "hold", "counts",
         "median over frames of the mean |tared electrode|", _median_of(_mean_abs, _E, True)),
    Stat("electrode_hold_max_abs", "hold", "counts",
         "median over frames of the largest |tared electrode|", _median_of(_max_abs, _E, True)),
    Stat("electrode_hold_mean_abs_per_pdc", "hold", "counts/count",
         "median over pressed frames of the mean |tared electrode| per tared Pdc count",
         _per_pdc(_mean_abs)),
    Stat("electrode_hold_max_abs_per_pdc", "hold", "counts/count",
         "median over pressed frames of the largest |tared electrode| per tared Pdc count",
         _per_pdc(_max_abs)),
    Stat("electrode_slide_mean_abs", "slide", "counts",
         "median over frames of the mean |tared electrode|", _median_of(_mean_abs, _E, True)),
    Stat("electrode_slide_max_abs", "slide", "counts",
         "median over frames of the largest |tared electrode|", _median_of(_max_abs, _E, True)),
    Stat("pac_hold_frame_std", "hold", "counts", _FRAME_STD,
         _median_of(_each(np.std, 1), _PAC, False), sign_sensitive=True),
    Stat("pac_hold_rms", "hold", "counts", _FRAME_RMS, _median_of(_rms, _PAC, True)),
    Stat("pac_slide_frame_std", "slide", "counts", _FRAME_STD,
         _median_of(_each(np.std, 1), _PAC, False), sign_sensitive=True),
    Stat("pac_slide_rms", "slide", "counts", _FRAME_RMS, _median_of(_rms, _PAC, True)),
    *(Stat(f"pac_slide_band_{lo:g}_{hi:g}", "steady_slide", "counts",
           f"RMS of the Pac samples in {lo:g}-{hi:g} Hz (Welch, the frames in time order)",
           _pac_band_rms(lo, hi), sign_sensitive=True) for lo, hi in PAC_BANDS_HZ),
    Stat("pdc_slide_rate_rms", "slide", "counts/s", "RMS rate of tared Pdc",
         lambda f: float(np.sqrt(np.mean(f.pdc_rate**2))),
         procedure="how steadily the finger holds its pressure while sliding is the "
                   "controller's (§2.5's survey corrections), not the rig's: shown because Pac "
                   "follows the Pdc rate at the ramp gain, most of pac_slide_rms"),
    Stat("tdc_range", "all", "counts", "1st-99th percentile spread of Tdc over the trial",
         lambda f: _spread(f.raw[:, _TDC]), sign_sensitive=True, grows_with_length=True),
    Stat("tac_range", "all", "counts", "1st-99th percentile spread of Tac over the trial",
         lambda f: _spread(f.raw[:, _TAC]), sign_sensitive=True, grows_with_length=True),
    Stat("tdc_contact_abs", "contact", "counts", "median |tared Tdc|",
         _median_of(np.abs, _TDC, True), grows_with_length=True),
    Stat("tdc_contact_rate", "contact", "counts/s",
         f"least-squares slope of tared Tdc over the contact's first {COOLING_WINDOW_S:g} s "
         "(the fluid's first cooling)",
         lambda f: _slope_per_s(f.tared[:COOLING_FRAMES, _TDC]), sign_sensitive=True),
    Stat("tac_contact_abs", "contact", "counts", "median |tared Tac|",
         _median_of(np.abs, _TAC, True), grows_with_length=True),  # ~40 at 3 s, then decays
    Stat("tac_contact_rise", "contact", "counts",
         f"median tared Tac over the contact's first {COOLING_WINDOW_S:g} s (its rise as the "
         "fluid first cools)",
         lambda f: float(np.median(f.tared[:COOLING_FRAMES, _TAC])), sign_sensitive=True),
    Stat("tip_speed_slide", "slide", "m/s", "median fingertip speed (|dp| per frame / dt)",
         lambda f: np.median(f.speed)),
)
# fmt: on


def fingertip_speed(trial: Trial) -> np.ndarray:
    """Fingertip speed per frame (m/s) from tip_position, as §3.3 labels see it; NaN if unknown."""
    speed = displacement_per_frame(trial.tip_position) / FRAME_DT
    speed[~np.all(np.isfinite(trial.tip_position), axis=1)] = np.nan
    return speed


def long_runs(mask: np.ndarray, min_len: int) -> np.ndarray:
    """The True frames of `mask` that lie in runs of at least `min_len` consecutive frames."""
    edges = np.diff(np.concatenate([[0], mask.astype(np.int8), [0]]))
    starts, ends = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)
    keep = ends - starts >= min_len
    delta = np.zeros(len(mask) + 1, dtype=np.int64)
    np.add.at(delta, starts[keep], 1)
    np.add.at(delta, ends[keep], -1)
    return np.cumsum(delta[:-1]) > 0


def frame_classes(trial: Trial) -> dict[str, np.ndarray]:
    """Boolean masks of the frame classes of the module docstring, one per class name."""
    label = trial.label
    no_contact = label == LABEL_NO_CONTACT
    leading = int(np.argmin(no_contact)) if not no_contact.all() else len(label)
    rest = np.zeros(len(label), dtype=bool)
    if not trial.meta.get("tared", False):
        rest[: min(leading, REST_WINDOW)] = True
    classes = {
        "rest": rest,
        "contact": ~no_contact,
        "hold": long_runs((label == LABEL_STATIC) | (label == LABEL_UNKNOWN), HOLD_MIN_RUN),
        "slide": label == LABEL_SLIP,
        "all": np.ones(len(label), dtype=bool),
    }
    if trial.meta.get("source") == PENN_SOURCE:  # no labels: the phases from the signals
        try:
            phases = penn_phases(trial)
        except PhaseError:  # no clear squeeze and slide: no hold, slide (nor contact) class
            phases = {"hold": slice(0, 0), "slide": slice(0, 0)}
        for name in ("hold", "slide"):
            classes[name] = np.zeros(len(label), dtype=bool)
            classes[name][phases[name]] = True
        classes["contact"] = classes["hold"] | classes["slide"]  # the squeeze, adjacent phases
    classes["press"], classes["hold"] = settle(classes["hold"], trial.tared()[:, _PDC])
    if trial.meta.get("procedure") == "slip":  # a collection's slip trial: stick, not hold
        classes["hold"][:] = False
    classes["steady_slide"] = steady(classes["slide"])
    return classes


def steady(mask: np.ndarray, share: float = STEADY_SHARE) -> np.ndarray:
    """The middle `share` of the longest run of `mask` (all False if `mask` is)."""
    out = np.zeros_like(mask)
    if spans := runs(mask):
        start, stop = max(spans, key=lambda r: r[1] - r[0])
        cut = math.ceil((stop - start) * (1.0 - share) / 2.0)  # never more than the share
        out[start + cut : stop - cut] = True
    return out


def settle(held: np.ndarray, pdc: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(press, hold) masks of the runs of `held`: each run's frames before tared `pdc` first
    reaches SETTLED_FRACTION of the run's held level (the median of its second half), and the
    frames from there on."""
    press, hold = np.zeros_like(held), np.zeros_like(held)
    for start, stop in runs(held):
        level = np.median(pdc[(start + stop) // 2 : stop])
        settled = start + int(np.argmax(pdc[start:stop] >= SETTLED_FRACTION * level))
        press[start:settled], hold[settled:stop] = True, True
    return press, hold


def trial_stats(trial: Trial, masks: dict[str, np.ndarray] | None = None) -> dict[str, float]:
    """Every statistic of `STATS` for one trial (NaN where the trial cannot define it); `masks`
    are its `frame_classes` when already found."""
    raw, tared, speed = trial.raw(), trial.tared(), fingertip_speed(trial)
    rate = np.gradient(tared[:, _PDC]) * FRAME_HZ if len(tared) > 1 else np.zeros(len(tared))
    masks = frame_classes(trial) if masks is None else masks
    tared_rec, rectified = trial.meta.get("tared", False), trial.meta.get("rectified", False)
    out = {}
    for stat in STATS:
        mask = masks[stat.frames]
        skip = (stat.needs_raw and tared_rec) or (stat.sign_sensitive and rectified)
        if skip or np.count_nonzero(mask) < MIN_FRAMES:
            out[stat.name] = math.nan
        else:
            out[stat.name] = float(stat.fn(Frames(raw[mask], tared[mask], speed[mask], rate[mask])))
    return out


def channel_stats(trials: Sequence[Trial]) -> dict[str, dict[str, float | int | str]]:
    """Per statistic: median, min and max over the trials that define it, and their count.

    Definitions are in `STATS` and the module docstring; the same code serves sim and real.
    """
    classes = [frame_classes(t) for t in trials]  # once per trial: Penn phases are searched for
    per_trial = [trial_stats(t, c) for t, c in zip(trials, classes, strict=True)]
    lengths = [{k: int(m.sum()) for k, m in c.items()} for c in classes]
    out: dict[str, dict[str, float | int | str]] = {}
    for stat in STATS:
        values = np.array([s[stat.name] for s in per_trial], dtype=np.float64)
        defined = np.isfinite(values)
        values = values[defined]
        frames = [n[stat.frames] for n, ok in zip(lengths, defined, strict=True) if ok]
        summary = (
            (np.median(values), values.min(), values.max()) if len(values) else (math.nan,) * 3
        )
        out[stat.name] = {
            "median": float(summary[0]),
            "min": float(summary[1]),
            "max": float(summary[2]),
            "n_trials": len(values),
            "class_frames": float(np.median(frames)) if frames else 0.0,  # of trials defining it
            "frames": stat.frames,
            "unit": stat.unit,
        }
    return out


# --- the phases of a Penn trial (README of the recordings) ----------------------------------

PENN_PHASES = ("rest", "tap", "hold", "slide", "release", "second_squeeze")
PENN_SOURCE = "penn-haptics"  # importers' meta["source"] of the Penn HDF5 recordings
CHANGE_WINDOW = 25  # frames over which the electrode change rate is taken (0.25 s)
QUIET_FACTOR = 3.0  # a frame is "changing" above this many times the contact's quiet rate
QUIET_PERCENTILE = 25  # the quiet rate: this percentile of the main contact's change rate
MIN_CHANGE_RUN = 10  # frames a change must last to count (a glitch or a single step does not)
MIN_CONTACT_RUN = 10  # frames of tared Pdc >= P_THRESH_COUNTS that make a contact (0.1 s)
MIN_HOLD_FRAMES = 300  # the squeeze-and-hold lasts at least 3 s in every Penn trial
RELEASE_FRACTION = 0.5  # the slide ends where Pdc falls below this share of the held Pdc


class PhaseError(UserError, ValueError):
    """A recording whose phases cannot be found from its signals."""


def runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """(start, stop) of every run of True frames in `mask`, in order (stop exclusive)."""
    edges = np.diff(np.concatenate([[0], mask.astype(np.int8), [0]]))
    return list(zip(np.flatnonzero(edges == 1).tolist(), np.flatnonzero(edges == -1).tolist(),
                    strict=True))  # fmt: skip


def electrode_change(tared: np.ndarray, window: int = CHANGE_WINDOW) -> np.ndarray:
    """Per frame, the mean over electrodes of |E_t - E_{t-window}| (counts; history = frame 0):
    near the noise floor while the skin is held still, high while it squeezes or slides."""
    e = tared[:, _E]
    past = np.concatenate([np.repeat(e[:1], window, axis=0), e[:-window]])[: len(e)]
    return np.mean(np.abs(e - past), axis=1)


def _main_contact(pdc: np.ndarray, where: str) -> tuple[list[tuple[int, int]], int]:
    """The contacts (runs of tared Pdc over the contact threshold) and the longest one's index."""
    contacts = [r for r in runs(pdc >= P_THRESH_COUNTS) if r[1] - r[0] >= MIN_CONTACT_RUN]
    if not contacts:
        raise PhaseError(f"{where}: no contact (tared Pdc never >= {P_THRESH_COUNTS} counts)")
    main = max(range(len(contacts)), key=lambda i: contacts[i][1] - contacts[i][0])
    return contacts, main


def _slide_onset(rate: np.ndarray, where: str) -> tuple[int, int]:
    """(start, end) within the main contact of its longest quiet run: the held squeeze, whose
    end is the slide's onset. Changing = over QUIET_FACTOR x the quiet rate for MIN_CHANGE_RUN."""
    changing = long_runs(
        rate >= QUIET_FACTOR * np.percentile(rate, QUIET_PERCENTILE), MIN_CHANGE_RUN
    )
    quiet = runs(~changing)
    if not quiet:
        raise PhaseError(f"{where}: the electrodes never rest during the main contact")
    return max(quiet, key=lambda r: r[1] - r[0])


def penn_phases(trial: Trial) -> dict[str, slice]:
    """The phases of one Penn trial finger, in time order, found from its signals (README):
    rest, tap (if any), hold (squeeze and hold), slide, release, second_squeeze (if any).

    Contacts are runs of tared Pdc over P_THRESH_COUNTS; the longest is the squeeze that holds
    and then slides. Within it the electrodes settle (the hold) and start to change again when
    the finger slides (`electrode_change`); the slide lasts until Pdc falls on release.
    """
    where = str(trial.meta.get("id", "trial"))
    tared = trial.tared()
    pdc = tared[:, _PDC]
    contacts, main = _main_contact(pdc, where)
    start, stop = contacts[main]
    quiet_start, onset = (
        start + i for i in _slide_onset(electrode_change(tared)[start:stop], where)
    )
    held = np.median(pdc[quiet_start:onset])
    pressed = np.flatnonzero(pdc[onset:stop] >= RELEASE_FRACTION * held)
    slide_end = onset + (int(pressed[-1]) + 1 if len(pressed) else 0)
    if onset - start < MIN_HOLD_FRAMES or slide_end - onset < MIN_CHANGE_RUN:
        raise PhaseError(f"{where}: no squeeze-and-hold followed by a slide "
                         f"(hold {onset - start}, slide {slide_end - onset} frames)")  # fmt: skip
    after = contacts[main + 1] if main + 1 < len(contacts) else None
    phases = {"rest": slice(0, contacts[0][0])}
    if main > 0:
        phases["tap"] = slice(contacts[0][0], contacts[main - 1][1])
    phases |= {"hold": slice(start, onset), "slide": slice(onset, slide_end),
               "release": slice(slide_end, after[0] if after else trial.n_frames)}  # fmt: skip
    if after:
        phases["second_squeeze"] = slice(*after)
    return phases


# --- the per-source tables -----------------------------------------------------------------

REPORT_SCHEMA = "slipguard-realism/3"  # realism.json layout; `load_baseline` reads versions 1-3


class BaselineError(UserError, ValueError):
    """A baseline stats file (a previous realism.json) that is missing or not one."""


def _fmt(x: float) -> str:
    return "–" if not math.isfinite(x) else f"{x:.4g}"


def _cell(s: dict) -> str:
    if not s["n_trials"]:
        return "n/a"
    return f"{_fmt(s['median'])} [{_fmt(s['min'])}, {_fmt(s['max'])}] ({s['n_trials']})"


def _all_meta(trials: Sequence[Trial], key: str) -> bool:
    return bool(trials) and all(t.meta.get(key, False) for t in trials)


def why_not_comparable(stat: Stat, sim: dict, real: dict, trials: Sequence[Trial]) -> str | None:
    """Why a statistic cannot be compared on a source (None when it can): the first reason that
    applies to the source's trials, so the report argues each "n/a" instead of leaving a gap."""
    if not sim["n_trials"]:
        return f"no simulated trial has {MIN_FRAMES} {stat.frames} frames"
    if real["n_trials"]:
        return stat.procedure or _few_sensors(stat, trials) or _unlike_lengths(stat, sim, real)
    tared, rectified = _all_meta(trials, "tared"), _all_meta(trials, "rectified")
    labelled = any(np.any(t.label == LABEL_SLIP) for t in trials)
    reasons = (
        (
            stat.frames == "rest" and tared,
            "tared by the dataset and in contact from frame 0: no rest",
        ),
        (
            stat.frames == "press" and tared,
            "tared by the dataset and in contact from frame 0: no press recorded",
        ),
        (stat.needs_raw and tared, "counts tared by the dataset: no raw levels"),
        (stat.sign_sensitive and rectified, "rectified |x - rest| counts: sign and spread lost"),
        (
            stat.frames == "slide" and not labelled,
            "no slip labels (no kinematics): no slide frames",
        ),
        (stat.frames == "hold", f"no contact held {HOLD_MIN_RUN} frames without sliding"),
        (
            stat.frames == "press",
            f"no press of {MIN_FRAMES} frames before a contact held without sliding",
        ),
    )
    return next((why for applies, why in reasons if applies),
                f"no trial has {MIN_FRAMES} {stat.frames} frames")  # fmt: skip


MIN_SENSORS = 5  # a source's rest levels span the sensors' population only with this many


def sensors(trials: Sequence[Trial]) -> int:
    """How many sensors a source's trials come from (one per finger name: the Penn gripper's
    two BioTacs are finger_0 and finger_1 in every file)."""
    return len({t.meta.get("finger") for t in trials})


def _few_sensors(stat: Stat, trials: Sequence[Trial]) -> str | None:
    """Why a sensor's own rest offset is not compared with too few real sensors (or None)."""
    if not stat.per_sensor or (k := sensors(trials)) >= MIN_SENSORS:
        return None
    return (
        f"a sensor's own offset (taring removes it): the one simulated sensor, drawn around "
        f"the Penn sensors' levels (sensor/params.py), against {k} real sensor(s), too few "
        f"for a range of sensors ({MIN_SENSORS})"
    )


LENGTH_RATIO_MAX = 2.0  # trials this much longer or shorter do not compare drifts and ranges


def _unlike_lengths(stat: Stat, sim: dict, real: dict) -> str | None:
    """Why a drift or range is not compared between trials of unlike length (None if alike)."""
    n_sim, n_real = sim.get("class_frames"), real.get("class_frames")
    if not stat.grows_with_length or not n_sim or not n_real:
        return None
    if max(n_sim, n_real) <= LENGTH_RATIO_MAX * min(n_sim, n_real):
        return None
    return (
        f"grows with the trial's length: {stat.frames} frames {n_sim / FRAME_HZ:.3g} s "
        f"simulated, {n_real / FRAME_HZ:.3g} s real (the first-second statistics compare instead)"
    )


def verdict(stat: Stat, sim: dict, real: dict, trials: Sequence[Trial]) -> str:
    """ "within", "low" or "high": the simulated median against the source's real min..max;
    "n/a: <reason>" when the statistic cannot be compared there."""
    if (why := why_not_comparable(stat, sim, real, trials)) is not None:
        return f"n/a: {why}"
    if sim["median"] < real["min"]:
        return "low"
    if sim["median"] > real["max"]:
        return "high"
    return "within"


def change(now: float, was: float | None, has_baseline: bool = True) -> str:
    """The simulated median's change since the baseline, e.g. "+12.3 (was 40.1)"."""
    if not has_baseline:
        return "–"
    if was is None:
        return "new"
    if not math.isfinite(was):
        return "was n/a" if math.isfinite(now) else "n/a (was n/a)"
    if not math.isfinite(now):
        return f"n/a (was {_fmt(was)})"
    return f"{now - was:+.3g} (was {_fmt(was)})"


def source_table(
    sim_stats: dict,
    real_stats: dict,
    trials: Sequence[Trial],
    baseline: dict[str, float] | None = None,
) -> tuple[str, dict[str, str]]:
    """Markdown table of one real source (sim, the source's range, verdict, change since the
    baseline) and the verdict per statistic."""
    header = ["statistic", "frames", "unit", "sim median [min, max] (trials)",
              "real: median [min, max] (trials)", "verdict", "change since baseline"]  # fmt: skip
    rows, verdicts = [], {}
    for stat in STATS:
        sim, real = sim_stats[stat.name], real_stats[stat.name]
        verdicts[stat.name] = verdict(stat, sim, real, trials)
        was = None if baseline is None else baseline.get(stat.name)
        delta = change(sim["median"], was, baseline is not None)
        rows.append([stat.name, stat.frames, stat.unit, _cell(sim), _cell(real),
                     verdicts[stat.name], delta])  # fmt: skip
    return md_table(header, rows) + "\n", verdicts


def summary_line(source: str, verdicts: dict[str, str]) -> str:
    """The source's summary: "N of M comparable statistics within the real range (K n/a)"."""
    values = list(verdicts.values())
    comparable = [v for v in values if not v.startswith("n/a")]
    n_in, n_na = comparable.count("within"), len(values) - len(comparable)
    return (f"- **{source}: {n_in} of {len(comparable)} comparable statistics within the real "
            f"range** ({n_na} of {len(values)} not comparable: n/a).")  # fmt: skip


def read_baseline(path: Path | str) -> dict:
    """A previous realism.json's payload, read once (a pipe such as `<(git show ...)` cannot be
    read twice) and checked: BaselineError naming the file when it is not one."""
    path = Path(path)
    try:
        payload = json.loads(path.read_text())
    except FileNotFoundError:
        raise BaselineError(f"{path}: no such baseline file (give --baseline PATH)") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as err:
        raise BaselineError(f"{path}: not a JSON baseline ({err})") from None
    baseline_medians(payload, path)
    return payload


def baseline_medians(payload: object, path: Path | str, source: str | None = None
                     ) -> dict[str, float]:  # fmt: skip
    """The simulated medians of a realism.json payload (NaN where it had none): those the file
    compared with `source` (schema 3; none for a source it did not hold), else, for an older
    file or no source, its overall ones. `path` names the file in errors."""
    sim = payload.get("sim") if isinstance(payload, dict) else None
    by_source = payload.get("sim_by_source") if isinstance(payload, dict) else None
    if isinstance(by_source, dict) and source is not None:  # schema 3: the source's own load
        if source not in by_source:
            return {}  # a source the baseline did not hold: every statistic is "new"
        sim = by_source[source]
    if not isinstance(sim, dict) or not all(isinstance(v, dict) for v in sim.values()):
        raise BaselineError(f"{path}: not a realism stats file (no 'sim' statistics)")
    try:
        return {k: math.nan if v.get("median") is None else float(v["median"])
                for k, v in sim.items()}  # fmt: skip
    except (TypeError, ValueError) as err:
        raise BaselineError(f"{path}: a 'sim' median is not a number ({err})") from None


def load_baseline(path: Path | str, source: str | None = None) -> dict[str, float]:
    """`baseline_medians` of the realism.json at `path`."""
    return baseline_medians(read_baseline(path), path, source)


def load_baselines(path: Path | str, sources: Sequence[str], payload: dict | None = None
                   ) -> dict[str, dict[str, float]]:  # fmt: skip
    """`baseline_medians` for each real source, keyed by source, from one read of `path` (or
    from its `payload`, already read)."""
    payload = read_baseline(path) if payload is None else payload
    return {source: baseline_medians(payload, path, source) for source in sources}


def contact_pdc(trials: Sequence[Trial]) -> float:
    """Median over trials of each one's median tared Pdc on its contact frames: the load."""
    values = [np.median(t.tared()[t.label != LABEL_NO_CONTACT, _PDC]) for t in trials
              if np.any(t.label != LABEL_NO_CONTACT)]  # fmt: skip
    return float(np.median(values)) if values else math.nan


COLLECTED_FOR = "collected_for"  # trial meta: the real source a realism collection is made for


def matched_sim(sim: Sequence[Trial], real: Sequence[Trial]) -> tuple[list[Trial], float | None]:
    """The simulated trials collected for the real source (meta `collected_for`: the report's
    own collections, config.files.REALISM_COLLECTS, at its load, sliding speed and kind of
    object), else those at the target pressure nearest the source's contact Pdc (a like load:
    electrode changes, Pac and cooling all grow with it); and their target. All of them (and
    None) when a given simulated set has one target or none."""
    sources = {t.meta.get("source") for t in real} - {None}  # untagged trials match none
    own = [t for t in sim if t.meta.get(COLLECTED_FOR) in sources]
    if own:
        targets = _targets(own)
        return own, targets[0] if len(targets) == 1 else None
    targets = _targets(sim)
    load = contact_pdc(real)
    if len(targets) < 2 or not math.isfinite(load):
        return list(sim), None
    nearest = min(targets, key=lambda p: abs(p - load))
    return [t for t in sim if t.meta.get("target_pdc") == nearest], nearest


def _targets(trials: Sequence[Trial]) -> list[float]:
    """The collection targets (tared Pdc counts) of these trials, sorted, each once."""
    return sorted({float(t.meta["target_pdc"]) for t in trials if "target_pdc" in t.meta})


def definitions() -> str:
    """Markdown list of the statistics' definitions (for the report)."""
    return "".join(f"- `{s.name}` ({s.frames} frames): {s.doc}\n" for s in STATS)


# --- plots (Fig. 3 of the paper) ------------------------------------------------------------

_ROWS = ("Pdc", "Pac", "electrodes", "Tdc", "Tac", "speed\n(m/s)", "label")
SLIP_SHADE = "shaded: slip frames (label 1, §3.3)"
LEAD_S = 0.5  # a comparison window starts this long before the first contact
_LABEL_TICKS = {
    LABEL_UNKNOWN: "unknown",
    LABEL_NO_CONTACT: "none",
    LABEL_STATIC: "static",
    LABEL_SLIP: "slip",
}


def _draw_trial(axes: Sequence, trial: Trial, title: str) -> None:
    """Draw one trial's tared traces into 7 stacked axes (rows of `_ROWS`), slip frames shaded."""
    tared, n = trial.tared(), trial.n_frames
    t = np.arange(n) / FRAME_HZ
    t_pac = np.arange(n * PAC_PER_FRAME) / PAC_HZ
    slip = trial.label == LABEL_SLIP
    axes[0].plot(t, tared[:, _PDC], lw=0.8, color="k")
    axes[0].axhline(P_THRESH_COUNTS, ls="--", lw=0.6, color="tab:red")
    axes[1].plot(t_pac, tared[:, _PAC].ravel(), lw=0.3, color="tab:blue", rasterized=True)
    colors = [f"C{i % 10}" for i in range(N_ELECTRODES)]
    for e in range(N_ELECTRODES):
        axes[2].plot(t, tared[:, e], lw=0.5, color=colors[e])
    axes[3].plot(t, tared[:, _TDC], lw=0.8, color="tab:orange")
    axes[4].plot(t, tared[:, _TAC], lw=0.8, color="tab:brown")
    speed = fingertip_speed(trial)
    if np.isfinite(speed).any():
        axes[5].plot(t, speed, lw=0.8, color="tab:green")
    else:
        axes[5].set_yticks([])
        axes[5].text(
            0.5, 0.5, "no kinematics", ha="center", va="center", transform=axes[5].transAxes
        )
    axes[6].step(t, trial.label, where="post", lw=0.8, color="k")
    axes[6].set_yticks(list(_LABEL_TICKS), list(_LABEL_TICKS.values()))
    axes[6].set_ylim(-2.5, 1.5)
    for ax in axes:
        ax.fill_between(
            t,
            0,
            1,
            where=slip,
            transform=ax.get_xaxis_transform(),
            color="tab:red",
            alpha=0.12,
            lw=0,
            label=SLIP_SHADE if ax is axes[0] else None,
        )
        ax.grid(alpha=0.3)
    axes[-1].set_xlabel("time (s)")
    axes[0].set_title(title, fontsize=9)


def _trial_title(trial: Trial, title: str | None) -> str:
    base = title or str(trial.meta.get("id", trial.meta.get("source", "trial")))
    tail = " — counts tared |x - rest| by the dataset" if trial.meta.get("rectified") else ""
    return base + tail


def _label_rows(axes: Sequence) -> None:
    for ax, name in zip(axes, _ROWS, strict=True):
        ax.set_ylabel(name if "\n" in name or name == "label" else f"{name}\n(counts)", fontsize=8)


def _shade_legend(fig: Figure, axes: Sequence) -> None:
    """The legend of the shaded phases (and the contact threshold), below the figure."""
    handles, labels = axes[0].get_legend_handles_labels()
    line = Line2D([], [], ls="--", lw=0.6, color="tab:red")
    fig.legend([*handles, line], [*labels, f"contact threshold ({P_THRESH_COUNTS} counts)"],
               loc="outside lower center", ncols=2, fontsize=8)  # fmt: skip


def plot_traces(trial: Trial, path: Path | str, title: str | None = None) -> Path:
    """PNG of one trial's traces like the paper's Fig. 3 (tared counts; shaded = slip)."""
    fig = Figure(figsize=(10, 12), dpi=100, layout="constrained")
    axes = fig.subplots(len(_ROWS), 1, sharex=True)
    _draw_trial(axes, trial, _trial_title(trial, title))
    _label_rows(axes)
    _shade_legend(fig, axes)
    return _save(fig, path)


def contact_window(trial: Trial, length_s: float) -> tuple[float, float]:
    """A `length_s` window of the trial from just before its first contact (or its start)."""
    touching = np.flatnonzero(trial.label != LABEL_NO_CONTACT)
    start = max(0.0, touching[0] / FRAME_HZ - LEAD_S) if touching.size else 0.0
    start = min(start, max(0.0, trial.n_frames / FRAME_HZ - length_s))
    return start, start + length_s


def comparison_figure(sim_trial: Trial, real_trial: Trial) -> Figure:
    """A simulated and a real trial side by side: each row on one shared y scale, both columns
    over the same time span (the shorter trial's length, from just before first contact)."""
    fig = Figure(figsize=(16, 12), dpi=100, layout="constrained")
    axes = fig.subplots(len(_ROWS), 2, sharex="col", sharey="row")
    span = min(sim_trial.n_frames, real_trial.n_frames) / FRAME_HZ
    for col, (kind, trial) in enumerate((("simulated", sim_trial), ("real", real_trial))):
        name = f"{kind}: {trial.meta.get('id', '')} ({span:.1f} s shown)"
        _draw_trial(axes[:, col], trial, _trial_title(trial, name))
        axes[0, col].set_xlim(*contact_window(trial, span))
    _label_rows(axes[:, 0])
    _shade_legend(fig, axes[:, 0])
    rows = zip(_row_values(sim_trial), _row_values(real_trial), strict=True)
    for row, (sim_y, real_y) in enumerate(rows):
        lims = _robust_limits(np.concatenate([sim_y, real_y]))
        if lims is not None:
            axes[row, 0].set_ylim(*lims)
    return fig


def plot_comparison(sim_trial: Trial, real_trial: Trial, path: Path | str) -> Path:
    """PNG of comparison_figure."""
    return _save(comparison_figure(sim_trial, real_trial), path)


def _row_values(trial: Trial) -> list[np.ndarray]:
    """The plotted values of each row (for shared robust y limits); the label row is fixed."""
    tared = trial.tared()
    return [
        tared[:, _PDC],
        tared[:, _PAC].ravel(),
        tared[:, _E].ravel(),
        tared[:, _TDC],
        tared[:, _TAC],
        fingertip_speed(trial),
        np.array([]),
    ]


def _robust_limits(values: np.ndarray) -> tuple[float, float] | None:
    """0.5-99.5 percentile limits with a margin, so saturated impacts do not flatten a row."""
    values = values[np.isfinite(values)]
    if not len(values):
        return None
    lo, hi = np.percentile(values, [0.5, 99.5])
    span = hi - lo
    pad = 0.05 * span if span > 0 else 0.05 * abs(hi) + 1e-6
    return float(lo - pad), float(hi + pad)


def _save(fig: Figure, path: Path | str) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, format="png")
    return path


# --- the report -----------------------------------------------------------------------------


def _pick(trials: Sequence[Trial]) -> Trial:
    """The first trial with slip frames, else the first trial (the most telling trace)."""
    return next((t for t in trials if np.any(t.label == LABEL_SLIP)), trials[0])


def _by_source(trials: Sequence[Trial]) -> dict[str, list[Trial]]:
    groups: dict[str, list[Trial]] = {}
    for trial in trials:
        groups.setdefault(str(trial.meta.get("source", "real")), []).append(trial)
    return groups


def json_safe(obj: object) -> object:
    if isinstance(obj, dict):
        return {k: json_safe(v) for k, v in obj.items()}
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj


def _images(sim_trials: Sequence[Trial], sources: dict[str, list[Trial]], out: Path) -> list:
    """(caption, PNG) of the simulated traces and, per source, its traces and the comparison."""
    sim = _pick(sim_trials)
    images = [("simulated trial", plot_traces(sim, out / "traces_sim.png"))]
    for source, trials in sources.items():
        real = _pick(trials)
        images.append((f"real trial ({source})", plot_traces(real, out / f"traces_{source}.png")))
        images.append(
            (f"simulated vs {source}", plot_comparison(sim, real, out / f"compare_{source}.png"))
        )
    return images


def _load_line(matched: Sequence[Trial], target: float | None, real: Sequence[Trial]) -> str:
    """Which simulated trials a source is compared with, and why (its load)."""
    load = f"the source's median contact Pdc is {contact_pdc(real):.0f} counts"
    if matched and COLLECTED_FOR in matched[0].meta:
        at = "" if target is None else f" at a target of {target:g} counts"
        return (f"Compared with the {len(matched)} simulated trials collected for this source"
                f"{at} (its load, sliding speed and kind of object; {load}).")  # fmt: skip
    if target is None:
        return f"Compared with all {len(matched)} simulated trials ({load})."
    return (
        f"Compared with the {len(matched)} simulated trials collected at a target of "
        f"{target:g} counts, the nearest to its load ({load})."
    )


def _baseline_note(baseline: object, baseline_name: str | None) -> str:
    if baseline is None:
        return "No baseline: the 'change since baseline' column is empty (–)."
    return f"Change since baseline: simulated median now minus in `{baseline_name}`."


def write_report(
    sim_trials: Sequence[Trial],
    real_trials: Sequence[Trial],
    out_dir: Path | str,
    baselines: dict[str, dict[str, float]] | None = None,
    baseline_name: str | None = None,
    appendix: str = "",
) -> Path:
    """Write realism.md (one table per real source against the simulated trials of a like load,
    definitions, `appendix`, figure links), realism.json (the stats a later run takes as its
    baseline, per source) and the PNGs. `baselines`: per source, as `load_baselines` gives."""
    if not sim_trials or not real_trials:
        raise ValueError(
            f"realism report needs both sets: {len(sim_trials)} simulated, "
            f"{len(real_trials)} real trials"
        )
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    sources = _by_source(real_trials)
    by_source = {s: channel_stats(t) for s, t in sources.items()}
    sections, verdicts, sim_by_source = [], {}, {}
    for source, trials in sources.items():
        matched, target = matched_sim(sim_trials, trials)
        sim_by_source[source] = channel_stats(matched)
        base = None if baselines is None else baselines.get(source)
        table, verdicts[source] = source_table(sim_by_source[source], by_source[source], trials,
                                               base)  # fmt: skip
        sections += [f"## {source} ({len(trials)} trials)\n",
                     _load_line(matched, target, trials) + "\n",
                     summary_line(source, verdicts[source]) + "\n", table]  # fmt: skip
    payload = {"schema": REPORT_SCHEMA, "sim": channel_stats(sim_trials),
               "sim_by_source": sim_by_source, "real": channel_stats(real_trials),
               "real_by_source": by_source, "verdicts": verdicts}  # fmt: skip
    (out / "realism.json").write_text(json.dumps(json_safe(payload), indent=1, sort_keys=True))
    text = [
        "# Realism of the simulated BioTac\n",
        f"{len(sim_trials)} simulated trials against each real source. Cells: median over trials "
        "[min, max] (number of trials defining the statistic); the verdict places the simulated "
        "median against the source's min..max (within / low / high), or says why the statistic "
        f"cannot be compared there (n/a). {_baseline_note(baselines, baseline_name)}\n",
        *(summary_line(s, v) for s, v in verdicts.items()),
        "",
        *sections,
        appendix,
        tip_law_section(out),
        "## Definitions\n",
        (__doc__ or "").split("\n\n", 1)[1].strip() + "\n",
        definitions(),
        "## Figures\n",
        *(
            f"### {name}\n\n![{name}]({img.name})\n"
            for name, img in _images(sim_trials, sources, out)
        ),
    ]
    path = out / "realism.md"
    path.write_text("\n".join(text))
    return path


def tip_law_section(out: Path) -> str:
    """The arm's fingertip laws against the one FE source of BioTac force-indentation points
    found (skin_mechanics): a table and `tip_law.png`."""
    png = plot_tip_laws(out / "tip_law.png")
    points = [(d, f) for d, f in zip(BIOTAC_FEM_DEPTH_MM, BIOTAC_FEM_FORCE_N, strict=True)
              if round(10 * d) % 5 == 0]  # fmt: skip
    rows = [[f"{d:.1f}", f"{f:.3f}", *(f"{float(law.force(d * 1e-3)):.3f}" for law in
             TIP_LAWS.values())] for d, f in points]  # fmt: skip
    depths = [[f"{fn:g}", *(f"{1e3 * float(law.indentation(fn)):.2f}" for law in
               TIP_LAWS.values())] for fn in (0.5, 1.0, 3.0, 5.0, 10.0)]  # fmt: skip
    return "\n".join([
        "## The fingertip's force-indentation law (the arm)\n",
        f"The rig's tip (`{DEFAULT_TIP_LAW}`, the default) follows the points of a COMSOL "
        "BioTac SP model (bsadr/biotac, a flat indenter, fluid layer included); "
        "`[physics] tip_law = \"hertz\"` is Hertz on the skin modulus of NVlabs' FE BioTac, "
        "the rig of older stores. The two sources disagree by 6-9x in force at the same "
        "depth; neither is checked here against a measured sensor.\n",
        md_table(["depth (mm)", "FE source (N)", *(f"{n} (N)" for n in TIP_LAWS)], rows),
        "",
        md_table(["force (N)", *(f"{n} depth (mm)" for n in TIP_LAWS)], depths),
        f"\n![tip law]({png.name})\n",
    ])  # fmt: skip


def plot_tip_laws(path: Path | str) -> Path:
    """The fingertip's force-indentation laws (skin_mechanics) against the FE source's points."""
    fig = Figure(figsize=(6.0, 4.0))
    ax = fig.add_subplot()
    depth_mm = np.linspace(0.0, 4.0, 200)
    notes = {
        "hertz": " (NVlabs skin modulus, R 7 mm)",
        "biotac-fem": " (past 1.5 mm: extrapolated)",
    }
    for name, law in TIP_LAWS.items():
        ax.plot(
            depth_mm, law.force(depth_mm * 1e-3), label=f"tip law {name!r}{notes.get(name, '')}"
        )
    ax.plot(BIOTAC_FEM_DEPTH_MM, BIOTAC_FEM_FORCE_N, "ko", ms=4,
            label="bsadr/biotac FE points (BioTac SP)")  # fmt: skip
    ax.set(xlabel="indentation (mm)", ylabel="normal force (N)", ylim=(0.0, 12.0),
           title="fingertip on a rigid flat")  # fmt: skip
    ax.grid(alpha=0.3)
    ax.legend()
    return _save(fig, path)
