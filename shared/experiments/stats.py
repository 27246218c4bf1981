"""Analysis of the grip-stabilization campaigns (paper §3.6-§3.7, §4.5-§4.6) from stored records.

Pure functions: trial rows (dicts, one per trial, as the campaign runner writes them) and
per-trial traces (dicts of numpy arrays indexed by frame k) in, numbers and Markdown out.

Fixed plane (§4.5): success = the object was not dropped when the trial ended. Rates are per
(feature, tau, object); Fig. 13's mean +- std is over objects (each object weighs the same,
sample std, ddof=1). The Kruskal-Wallis H-test across horizons (§4.5) is run per feature with
one sample per (tau, object): the group of horizon tau holds that horizon's per-object success
rates (7 values with the seven objects), the reading of "success rates as a function of
prediction time horizon" closest to the paper's Fig. 11 data.

Human partner (§4.6, judged by hand in the paper, measured here). Conventions of a trace:
row k is frame k; `tip`, `object`, `partner` are positions after frame k; `cmd[k]` and
`mode[k]` are the command issued at the end of frame k (it acts during frame k+1); `onsets`
are frames j whose step is the first with the partner's new target velocity. Velocities and
positions "along the normal" are projected on ONE axis per trial: the unit mean of the known
contact normals (toward the object; + = pressing) over the engaged frames (mode exit or
stabilize; all known rows if none). Per-frame Wettels normals jitter by degrees, which would
leak tangential motion into the normal component; a fixed axis also gives Fig. 12 its
position axis. Definitions and numbers: see `reaction_times`, `oscillation`,
`object_displacement`.
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy import stats

from slipguard.constants import FRAME_DT, HORIZONS_FRAMES, OBJECTS, SLIP_SPEED_THRESH_M_S
from slipguard.errors import UserError
from slipguard.tactile.labels import runs

FEATURES = ("single", "delta", "complex", "complex_delta", "spectral")  # of the campaigns
FEATURE_LABELS = {
    "single": "single",
    "delta": "delta",
    "complex": "complex single",
    "complex_delta": "complex delta",
    "spectral": "spectral (detector)",
}
TAUS = HORIZONS_FRAMES
ENGAGED = ("exit", "stabilize")  # controller modes in contact with the object (§2.6)

# Reaction (module doc): a response is a change of the commanded normal velocity by more than
# REACTION_CMD_MPS (a quarter of the default delta = 0.02 m/s of eq. 11, far above the
# normal-estimate jitter of a steady press), or a deviation of the fingertip from its
# constant-velocity path along the normal by more than REACTION_MOVE_M (0.5 mm: 2.5 frames of a
# 0.02 m/s press). Searched until the next onset, at most REACTION_WINDOW_S (partner segments
# last 0.2-0.8 s).
REACTION_CMD_MPS = 0.005
REACTION_MOVE_M = 0.0005
REACTION_WINDOW_S = 1.0
# Oscillation: normal velocities below this are "still" and carry no sign (1 mm/s, 5 % of
# delta: arm tracking ripple, not a motion).
OSCILLATION_DEADBAND_MPS = 0.001

PARTNER_METRICS = (
    "reaction_s",
    "reaction_motion_s",
    "responded",
    "responded_chance",
    "onsets",
    "oscillation_hz",
    "bursts_per_s",
    "oscillation_rms_mps",
    "stabilize_s",
    "displacement_max_m",
    "displacement_final_m",
    "displacement_fall_m",
)

ROW_KEYS = {  # key: (accepted types, name in errors)
    "feature": ((str,), "a str"),
    "tau": ((numbers.Integral,), "an int"),
    "object": ((str,), "a str"),
    "dropped": ((bool, np.bool_), "a bool"),
}


class StatsError(UserError, ValueError):
    """Rows that cannot be analysed as asked (missing keys, mixed scenarios, bad values)."""


class TraceError(UserError, ValueError):
    """A trial trace with a missing entry or a badly shaped array."""


# --- rows -----------------------------------------------------------------------------------


def _check_rows(rows: Iterable[Mapping[str, Any]], extra: Sequence[str] = ()) -> list[Mapping]:
    rows = list(rows)
    for i, r in enumerate(rows):
        for key, (kinds, name) in ROW_KEYS.items():
            v = r.get(key)
            if not isinstance(v, kinds) or (key == "tau" and isinstance(v, bool)):
                raise StatsError(f"row {i} (trial {r.get('trial')}): {key!r} must be {name}: {v!r}")
        if r["tau"] < 0:
            raise StatsError(f"row {i} (trial {r.get('trial')}): tau must be >= 0: {r['tau']}")
        for key in extra:
            if key not in r:
                raise StatsError(f"row {i} (trial {r.get('trial')}): missing {key!r}")
    return rows


def _single(rows: Sequence[Mapping], key: str) -> None:
    values = {r.get(key) for r in rows}
    if len(values) > 1:
        raise StatsError(f"rows mix {key} values {sorted(map(str, values))}: filter them first")


def feature_order(features: Iterable[str]) -> list[str]:
    """Known features in the paper's order, then any others sorted."""
    present = set(features)
    return [f for f in FEATURES if f in present] + sorted(present - set(FEATURES))


def object_order(objects: Iterable[str]) -> list[str]:
    """The seven objects in constants.OBJECTS order, then any others sorted."""
    present = set(objects)
    return [o for o in OBJECTS if o in present] + sorted(present - set(OBJECTS))


@dataclass(frozen=True)
class Rate:
    """Successes (object not dropped, §3.6) out of trials."""

    successes: int
    trials: int

    @property
    def rate(self) -> float:
        return self.successes / self.trials


@dataclass(frozen=True)
class MeanStd:
    """Mean and sample std (ddof=1; NaN for one value) over n values."""

    mean: float
    std: float
    n: int


def _mean_std(values: Sequence[float]) -> MeanStd:
    v = np.asarray(values, float)
    v = v[np.isfinite(v)]
    if v.size == 0:
        return MeanStd(math.nan, math.nan, 0)
    std = float(np.std(v, ddof=1)) if v.size > 1 else math.nan
    return MeanStd(float(np.mean(v)), std, int(v.size))


def success_rates(rows: Iterable[Mapping[str, Any]]) -> dict[tuple[str, int, str], Rate]:
    """Success rate per (feature, tau, object) (Fig. 11); rows of one scenario and one ramp."""
    rows = _check_rows(rows)
    _single(rows, "scenario")
    _single(rows, "ramp")
    counts: dict[tuple[str, int, str], list[int]] = {}
    for r in rows:
        c = counts.setdefault((r["feature"], int(r["tau"]), r["object"]), [0, 0])
        c[0] += not r["dropped"]
        c[1] += 1
    return {k: Rate(s, n) for k, (s, n) in sorted(counts.items())}


def mean_std_over_objects(
    rates: Mapping[tuple[str, int, str], Rate],
) -> dict[tuple[str, int], MeanStd]:
    """Mean +- std of the per-object success rates per (feature, tau) (Fig. 13)."""
    groups: dict[tuple[str, int], list[float]] = {}
    for (feature, tau, _), rate in rates.items():
        groups.setdefault((feature, tau), []).append(rate.rate)
    return {k: _mean_std(v) for k, v in sorted(groups.items())}


# --- Kruskal-Wallis across horizons (§4.5) --------------------------------------------------


@dataclass(frozen=True)
class KruskalResult:
    """H-test of one feature's success rates across horizons; `sizes` is objects per tau.

    `degenerate` is "" for a regular test; otherwise it says why H and p were set by rule:
    "all values identical" -> H = 0, p = 1 (no rank differences, so no evidence of a horizon
    effect; scipy would return NaN); "fewer than 2 horizons" -> H = p = NaN (nothing to test).
    """

    feature: str
    h: float
    p: float
    sizes: dict[int, int]
    degenerate: str = ""


def kruskal_groups(feature: str, groups: Mapping[int, Sequence[float]]) -> KruskalResult:
    """scipy.stats.kruskal (tie-corrected H, chi-square p) on {tau: samples}, with the rules
    of KruskalResult for degenerate inputs."""
    groups = {t: np.asarray(v, float) for t, v in sorted(groups.items()) if len(v) > 0}
    sizes = {t: int(v.size) for t, v in groups.items()}
    if len(groups) < 2:
        return KruskalResult(feature, math.nan, math.nan, sizes, "fewer than 2 horizons")
    pooled = np.concatenate(list(groups.values()))
    if np.all(pooled == pooled[0]):
        return KruskalResult(feature, 0.0, 1.0, sizes, "all values identical")
    h, p = stats.kruskal(*groups.values())
    return KruskalResult(feature, float(h), float(p), sizes)


def kruskal_by_feature(rows: Iterable[Mapping[str, Any]]) -> dict[str, KruskalResult]:
    """Per feature, Kruskal-Wallis across horizons; samples = per-object success rates (§4.5)."""
    rates = success_rates(rows)
    by_feature: dict[str, dict[int, list[float]]] = {}
    for (feature, tau, _), rate in rates.items():
        by_feature.setdefault(feature, {}).setdefault(tau, []).append(rate.rate)
    return {f: kruskal_groups(f, by_feature[f]) for f in feature_order(by_feature)}


# --- Markdown tables ------------------------------------------------------------------------


def _md(header: Sequence[str], body: Iterable[Sequence[str]]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(row) + " |" for row in body]
    return "\n".join(lines) + "\n"


def _pct(x: float, std: float | None = None) -> str:
    if not math.isfinite(x):
        return "-"
    if std is None:
        return f"{100 * x:.0f}"
    return f"{100 * x:.0f} ± {100 * std:.0f}" if math.isfinite(std) else f"{100 * x:.0f}"


def success_table_md(rates: Mapping[tuple[str, int, str], Rate]) -> str:
    """Fig. 11 as a table: a row per (feature, tau), a column per object; "% (held/trials)",
    and the mean over objects."""
    objects = object_order(o for _, _, o in rates)
    summary = mean_std_over_objects(rates)
    body = []
    for feature in feature_order(f for f, _, _ in rates):
        for tau in sorted({t for f, t, _ in rates if f == feature}):
            cells = []
            for o in objects:
                r = rates.get((feature, tau, o))
                cells.append("-" if r is None else f"{_pct(r.rate)} ({r.successes}/{r.trials})")
            body.append([FEATURE_LABELS.get(feature, feature), str(tau), *cells,
                         _pct(summary[(feature, tau)].mean)])  # fmt: skip
    return _md(["feature", "tau_f", *objects, "mean"], body)


def mean_std_table_md(summary: Mapping[tuple[str, int], MeanStd]) -> str:
    """Fig. 13 as a table: success % mean ± std over objects, a row per feature, a column per
    tau_f."""
    taus = sorted({t for _, t in summary})
    body = []
    for feature in feature_order(f for f, _ in summary):
        cells = [summary.get((feature, t)) for t in taus]
        body.append([FEATURE_LABELS.get(feature, feature),
                     *("-" if c is None else _pct(c.mean, c.std) for c in cells)])  # fmt: skip
    return _md(["feature", *(f"tau_f = {t}" for t in taus)], body)


def kruskal_table_md(results: Mapping[str, KruskalResult]) -> str:
    """H, p and group sizes per feature; a note where a rule replaced the test."""
    body = []
    for feature, r in results.items():
        sizes = ", ".join(f"{t}: {n}" for t, n in r.sizes.items())
        h = "-" if not math.isfinite(r.h) else f"{r.h:.3f}"
        p = "-" if not math.isfinite(r.p) else f"{r.p:.4g}"
        body.append([FEATURE_LABELS.get(feature, feature), h, p, sizes, r.degenerate or ""])
    return _md(["feature", "H", "p", "objects per tau_f", "note"], body)


# --- traces ---------------------------------------------------------------------------------


def _frames(trace: Mapping[str, Any], *keys: str) -> int:
    """Check that `keys` exist with one row per frame ((N, 3) for vectors); return N."""
    vectors = {"tip", "normal", "cmd", "object", "partner", "partner_velocity"}
    n = len(trace["mode"]) if "mode" in trace else None  # the controller's log sets N
    for key in keys:
        if key not in trace:
            raise TraceError(f"trace has no {key!r} (needed here)")
        a = np.asarray(trace[key])
        want = (len(a), 3) if key in vectors else (len(a),)
        n = len(a) if n is None else n
        if a.shape != want or len(a) != n:
            raise TraceError(
                f"trace {key!r} must be {'(N, 3)' if key in vectors else '(N,)'} with "
                f"N = {n} frames, got shape {a.shape}"
            )
    return int(n or 0)


def _modes(trace: Mapping[str, Any]) -> np.ndarray:
    return np.asarray(trace["mode"]).astype(str)


@dataclass(frozen=True)
class ExitTiming:
    """A plane trial's closed-loop timing (frames): from the exit's start to the first slip
    said (the controller's first stabilize frame), and the lead of that response on the true
    onset of sliding (positive: before the skin slid). None where a trial has no such event,
    and no lead when the skin first slid more than the longest horizon (20 frames) after the
    response: a later slide (while stabilizing) is not the one the response announced."""

    response: int | None
    lead: int | None


def exit_timing(modes: Sequence[str], slide_onset: int) -> ExitTiming:
    """The timing of one trial from its controller modes and the arm's `slide_onset` (-1:
    the skin never slid)."""
    modes = list(modes)
    said = modes.index("stabilize") if "stabilize" in modes else None
    start = modes.index("exit") if "exit" in modes else None
    response = said - start if said is not None and start is not None else None
    lead = slide_onset - said if said is not None and slide_onset >= 0 else None
    if lead is not None and lead > max(HORIZONS_FRAMES):
        lead = None
    return ExitTiming(response, lead)


def slip_bursts(slip: np.ndarray) -> list[int]:
    """Lengths (frames) of the runs of slip said, the first detection's run first."""
    starts, ends = runs(slip)
    return (ends - starts).tolist()


def bursts_sliding(slip: np.ndarray, sliding: np.ndarray) -> list[tuple[float, float]]:
    """Per run of slip said (slip_bursts' order): the skin's median true sliding speed over
    the object (m/s) and the share of the run's frames above SLIP_SPEED_THRESH_M_S (sliding
    by the label's rule); NaN for a run with a frame of unknown speed (a real rig, or a trace
    recorded before the speed was)."""
    slip, sliding = np.asarray(slip, bool), np.asarray(sliding, float)
    if slip.shape != sliding.shape:
        raise TraceError(f"slip {slip.shape} and sliding {sliding.shape} must be one per frame")
    slid = np.where(np.isfinite(sliding), sliding > SLIP_SPEED_THRESH_M_S, np.nan)
    starts, ends = runs(slip)
    return [(float(np.median(sliding[a:b])), float(np.mean(slid[a:b])))
            for a, b in zip(starts, ends, strict=True)]  # fmt: skip


def first_engaged(trace: Mapping[str, Any]) -> int | None:
    """The first frame in contact with the controller engaged (mode exit/stabilize), or None."""
    _frames(trace, "mode")
    hit = np.flatnonzero(np.isin(_modes(trace), ENGAGED))
    return int(hit[0]) if hit.size else None


def normal_axis(trace: Mapping[str, Any]) -> np.ndarray:
    """The trial's contact-normal axis (module doc): unit mean of the known normals over the
    engaged frames (all known rows if none); NaN (3,) when no normal is known."""
    _frames(trace, "normal", "mode")
    normal = np.asarray(trace["normal"], float)
    known = np.all(np.isfinite(normal), axis=1)
    engaged = known & np.isin(_modes(trace), ENGAGED)
    rows = normal[engaged if engaged.any() else known]
    mean = rows.mean(axis=0) if len(rows) else np.full(3, np.nan)
    norm = float(np.linalg.norm(mean))
    return mean / norm if norm > 1e-9 else np.full(3, np.nan)


def along_normal(trace: Mapping[str, Any], key: str) -> np.ndarray:
    """(N,) projection of an (N, 3) trace entry on the trial's normal axis."""
    _frames(trace, key)
    return np.asarray(trace[key], float) @ normal_axis(trace)


def tip_normal_velocity(trace: Mapping[str, Any]) -> np.ndarray:
    """(N,) fingertip velocity along the normal during frame k, (tip[k] - tip[k-1]) . n / dt;
    NaN at k = 0."""
    x = along_normal(trace, "tip")
    return np.concatenate([[np.nan], np.diff(x) / FRAME_DT])


@dataclass(frozen=True)
class Reactions:
    """Reaction times to the partner's moves: `onsets` considered, `times_s` (NaN = none)."""

    onsets: np.ndarray
    times_s: np.ndarray

    @property
    def median_s(self) -> float:
        """Median over the onsets that got a response; NaN when none did."""
        t = self.times_s[np.isfinite(self.times_s)]
        return float(np.median(t)) if t.size else math.nan

    @property
    def responded(self) -> float:
        """Fraction of the onsets that got a response (NaN without onsets)."""
        n = self.onsets.size
        return float(np.isfinite(self.times_s).sum() / n) if n else math.nan


def reaction_times(
    trace: Mapping[str, Any], source: str = "command", onsets: np.ndarray | None = None
) -> Reactions:
    """Time from each partner move onset to the robot's response along the normal.

    `onsets` replaces trace["onsets"] as the moments measured from (see `surrogate_onsets`);
    the partner's own onsets still end the search windows.

    Onset j counts when the controller was engaged as the move began (mode[j-1] is exit or
    stabilize) and, for source "motion", j >= 2. Response frame k >= j, searched before the
    next onset (of either list) and within REACTION_WINDOW_S and the trace:
    - "command": |c[k] - c[j-1]| > REACTION_CMD_MPS, c = cmd . n (the command in force when
      the move began is c[j-1]);
    - "motion": |x[k] - x[j-1] - v (k - j + 1) dt| > REACTION_MOVE_M, x = tip . n, v the
      finger's normal velocity during frame j-1 (deviation from its constant-velocity path).
    Reaction time = (k - j + 1) * FRAME_DT: from the start of frame j (the move starts) to the
    end of frame k (the answering command is issued / the finger has moved); >= one frame.
    """
    if source not in ("command", "motion"):
        raise ValueError(f"source must be 'command' or 'motion', got {source!r}")
    key = "cmd" if source == "command" else "tip"
    n = _frames(trace, key, "mode", "normal")
    if onsets is None and "onsets" not in trace:
        raise TraceError("trace has no 'onsets' (needed here)")
    own = np.asarray(trace.get("onsets", []), dtype=np.int64).ravel()
    onsets = np.unique(own if onsets is None else np.asarray(onsets, dtype=np.int64).ravel())
    bounds = np.union1d(own, onsets)
    modes = _modes(trace)
    first = 1 if source == "command" else 2
    inside = (onsets >= first) & (onsets < n)
    ok = np.zeros(onsets.size, bool)
    ok[inside] = np.isin(modes[onsets[inside] - 1], ENGAGED)
    j = onsets[ok]
    limit = np.minimum(np.append(bounds, n)[np.searchsorted(bounds, j, side="right")], n)
    width = round(REACTION_WINDOW_S / FRAME_DT)
    limit = np.minimum(limit, j + width)
    x = along_normal(trace, key)
    idx = j[:, None] + np.arange(width)[None, :]
    valid = idx < limit[:, None]
    xi = x[np.minimum(idx, n - 1)]
    if source == "command":
        moved = np.abs(xi - x[j - 1][:, None]) > REACTION_CMD_MPS
    else:
        v = x[j - 1] - x[j - 2]  # per frame
        path = x[j - 1][:, None] + v[:, None] * (np.arange(width) + 1)[None, :]
        moved = np.abs(xi - path) > REACTION_MOVE_M
    moved &= valid
    hit = moved.any(axis=1)
    times = np.where(hit, (np.argmax(moved, axis=1) + 1) * FRAME_DT, np.nan)
    return Reactions(onsets=j, times_s=times)


def surrogate_onsets(trace: Mapping[str, Any]) -> np.ndarray:
    """Midpoints between consecutive partner onsets: moments the partner did NOT change its
    motion. Reactions measured from them (windows end at the next real onset) give the chance
    level of a controller that switches on its own; their windows are half as long, so that
    level is an underestimate."""
    onsets = np.unique(np.asarray(trace["onsets"], dtype=np.int64).ravel())
    return (onsets[:-1] + onsets[1:]) // 2


def reaction_time_s(trace: Mapping[str, Any], source: str = "command") -> float:
    """Median reaction time (s) over the partner's move onsets; NaN if none got a response."""
    return reaction_times(trace, source).median_s


@dataclass(frozen=True)
class Oscillation:
    """Finger's normal velocity during stabilization: sign changes, press bursts, RMS."""

    sign_changes: int
    per_s: float  # sign changes per second of stabilization
    bursts: int  # runs of pressing (v > deadband)
    bursts_per_s: float
    rms_mps: float  # RMS of the normal velocity (not detrended), m/s
    duration_s: float  # frames moved under stabilize commands x FRAME_DT


def oscillation(trace: Mapping[str, Any]) -> Oscillation:
    """Oscillation along the normal while stabilizing (§3.7's "stability", measured).

    Frames k >= 1 whose motion a stabilize command drove (mode[k-1] == "stabilize"); velocity
    v = (tip[k] - tip[k-1]) . n / dt. Velocities with |v| <= OSCILLATION_DEADBAND_MPS carry no
    sign; a sign change is a flip between consecutive signed velocities (a sinusoid of f Hz
    well above the deadband gives 2 f per second). Eq. (11) only ever presses (+N) or holds,
    so its finger rarely reverses: the on/off switching shows as press bursts, maximal runs
    of frames with v > deadband. RMS over all those frames. NaN rates and RMS with no
    stabilization.
    """
    _frames(trace, "tip", "mode")
    v = tip_normal_velocity(trace)
    modes = _modes(trace)
    driven = np.concatenate([[False], modes[:-1] == "stabilize"])
    v = v[driven]
    duration = float(v.size * FRAME_DT)
    if v.size == 0 or not np.all(np.isfinite(v)):
        return Oscillation(0, math.nan, 0, math.nan, math.nan, duration)
    moving = np.abs(v) > OSCILLATION_DEADBAND_MPS
    signs = np.sign(v[moving])
    changes = int(np.count_nonzero(signs[1:] != signs[:-1]))
    pressing = v > OSCILLATION_DEADBAND_MPS
    bursts = int(np.count_nonzero(pressing[1:] & ~pressing[:-1]) + pressing[0])
    rms = float(np.sqrt(np.mean(v**2)))
    return Oscillation(changes, changes / duration, bursts, bursts / duration, rms, duration)


def object_displacement(trace: Mapping[str, Any]) -> dict[str, float]:
    """Object displacement (m) from its position at the first engaged frame k0 (contact):
    max and final Euclidean distance over frames >= k0, and the largest fall (z down, the
    world's gravity axis). NaN when the controller never engaged."""
    _frames(trace, "object", "mode")
    k0 = first_engaged(trace)
    if k0 is None:
        return {"max_m": math.nan, "final_m": math.nan, "fall_m": math.nan}
    obj = np.asarray(trace["object"], float)[k0:]
    d = np.linalg.norm(obj - obj[0], axis=1)
    return {
        "max_m": float(d.max()),
        "final_m": float(d[-1]),
        "fall_m": float(np.max(obj[0, 2] - obj[:, 2])),
    }


def partner_metrics(trace: Mapping[str, Any]) -> dict[str, float]:
    """All partner measures of one trial as flat scalars (keys: PARTNER_METRICS); store them
    in the trial's row so tables can be re-made from the rows alone."""
    command = reaction_times(trace, "command")
    chance = reaction_times(trace, "command", surrogate_onsets(trace))
    motion = reaction_times(trace, "motion")
    osc = oscillation(trace)
    disp = object_displacement(trace)
    return {
        "reaction_s": command.median_s,
        "reaction_motion_s": motion.median_s,
        "responded": command.responded,
        "responded_chance": chance.responded,
        "onsets": int(command.onsets.size),
        "oscillation_hz": osc.per_s,
        "bursts_per_s": osc.bursts_per_s,
        "oscillation_rms_mps": osc.rms_mps,
        "stabilize_s": osc.duration_s,
        "displacement_max_m": disp["max_m"],
        "displacement_final_m": disp["final_m"],
        "displacement_fall_m": disp["fall_m"],
    }


# --- partner tables -------------------------------------------------------------------------


def drop_rate(rows: Iterable[Mapping[str, Any]]) -> float:
    """Fraction of trials that dropped the object (NaN without trials)."""
    rows = _check_rows(rows)
    return sum(r["dropped"] for r in rows) / len(rows) if rows else math.nan


@dataclass(frozen=True)
class PartnerCell:
    """One (feature, tau, ramp) cell: trials, drop rate, metric means (NaN-skipping) and the
    number of trials each mean is over."""

    trials: int
    drop_rate: float
    means: dict[str, float]
    counts: dict[str, int]


# The object's displacement means over the sessions that held it: a dropped cup falls on (up
# to tens of metres in the trace), which would say nothing about how still the grip held it.
HELD_ONLY = frozenset({"displacement_max_m", "displacement_final_m", "displacement_fall_m"})


def partner_summary(
    rows: Iterable[Mapping[str, Any]],
) -> dict[tuple[str, int, float], PartnerCell]:
    """Per (feature, tau, ramp), the drop rate and the mean of each PARTNER_METRICS key over
    trials (rows must carry partner_metrics' keys; None, as JSON writes NaN, counts as NaN),
    the displacements over the held trials only (HELD_ONLY)."""
    rows = _check_rows(rows, extra=("ramp", *PARTNER_METRICS))
    groups: dict[tuple[str, int, float], list[Mapping]] = {}
    for r in rows:
        groups.setdefault((r["feature"], int(r["tau"]), float(r["ramp"])), []).append(r)
    order = feature_order(k[0] for k in groups)
    out = {}
    for key in sorted(groups, key=lambda k: (order.index(k[0]), k[1], k[2])):
        g = groups[key]
        means, counts = {}, {}
        for m in PARTNER_METRICS:
            over = [r for r in g if not r["dropped"]] if m in HELD_ONLY else g
            stat = _mean_std([math.nan if r[m] is None else float(r[m]) for r in over])
            means[m], counts[m] = stat.mean, stat.n
        out[key] = PartnerCell(len(g), drop_rate(g), means, counts)
    return out


def _num(x: float, scale: float, fmt: str) -> str:
    return "-" if not math.isfinite(x) else format(x * scale, fmt)


def partner_table_md(summary: Mapping[tuple[str, int, float], PartnerCell]) -> str:
    """A row per (feature, tau, ramp): trials, drop %, reaction (command / motion, ms),
    responded % (and at surrogate onsets: chance), sign changes and press bursts per s, RMS
    normal velocity (mm/s), object displacement (mm)."""
    body = []
    for (feature, tau, ramp), c in summary.items():
        m = c.means
        body.append([
            FEATURE_LABELS.get(feature, feature), str(tau),
            "constant" if ramp == 0 else f"ramp {ramp:g} m/s²", str(c.trials),
            _num(c.drop_rate, 100, ".0f"),
            _num(m["reaction_s"], 1e3, ".0f"), _num(m["reaction_motion_s"], 1e3, ".0f"),
            _num(m["responded"], 100, ".0f"), _num(m["responded_chance"], 100, ".0f"),
            _num(m["oscillation_hz"], 1, ".2f"),
            _num(m["bursts_per_s"], 1, ".2f"),
            _num(m["oscillation_rms_mps"], 1e3, ".1f"), _num(m["displacement_max_m"], 1e3, ".1f"),
            _num(m["displacement_final_m"], 1e3, ".1f"),
        ])  # fmt: skip
    header = ["feature", "tau_f", "delta", "trials", "dropped %", "reaction cmd ms",
              "reaction motion ms", "responded %", "chance %", "sign changes /s",
              "press bursts /s",
              "RMS v_n mm/s",
              "max disp. mm (held)", "final disp. mm (held)"]  # fmt: skip
    return _md(header, body)
