"""Realism statistics, table, plots and report: a hand-built trial and the real recordings."""

from __future__ import annotations

import dataclasses
import json
import math
import re
import struct
from pathlib import Path

import numpy as np
import pytest

from slipguard.constants import (
    FRAME_DT,
    LABEL_NO_CONTACT,
    LABEL_SLIP,
    LABEL_STATIC,
    LABEL_UNKNOWN,
    N_ELECTRODES,
    PAC_HZ,
    PAC_PER_FRAME,
    TIP_RADIUS_M,
)
from slipguard.data import dataset
from slipguard.sensor import importers as im
from slipguard.sensor import realism as rz
from slipguard.skin_mechanics import SKIN_E_EFFECTIVE_PA

REST, HOLD, SLIDE = 120, 90, 90  # frames of the synthetic trial's three phases
PRESS = 20  # the hold's first frames: tared Pdc 2, 4, ..., 40, then 50 (settled at 0.9 x 50)
PRESS_PAC = -0.5 * np.array([0.0] + [200.0] * 18 + [600.0])  # -0.5 s x the press's Pdc rate
E_REST = 3300.0 + 10.0 * np.arange(N_ELECTRODES)  # electrode rest levels 3300..3480


def synthetic_trial(rest: int = REST, hold: int = HOLD, slide: int = SLIDE) -> dataset.Trial:
    """Rest, static contact, slide; every channel a pattern whose statistics are known exactly."""
    n = rest + hold + slide
    phase = np.repeat([0, 1, 2], [rest, hold, slide])
    odd = np.arange(n) % 2 == 1
    sign = np.where(odd, 1.0, -1.0)
    electrodes = np.tile(E_REST, (n, 1))
    electrodes[phase == 0] += sign[phase == 0, None]  # +-1 noise at rest
    electrodes[np.ix_(phase == 1, np.arange(10))] -= 40  # pressed electrodes fall
    electrodes[np.ix_(phase == 1, np.arange(10, 19))] += 19  # the others rise
    electrodes[np.ix_(phase == 2, np.arange(5))] -= 100
    alternate = np.where(np.arange(PAC_PER_FRAME) % 2 == 1, 1.0, -1.0)
    pac_amp = np.choose(phase, [3.0, 5.0, 20.0])
    pac_mid = np.choose(phase, [2048.0, 2052.0, 2048.0])
    pac = pac_mid[:, None] + pac_amp[:, None] * alternate
    pdc = np.choose(phase, [800.0, 850.0, 830.0]) + np.where((phase == 0) & odd, 2.0, 0.0)
    pdc[rz.REST_WINDOW : rest] = 804  # still no contact, but past the rest window
    press = min(PRESS, hold)  # the ramp's rate (np.gradient): 0 at its first frame (804 before
    pdc[rest : rest + press] = 800.0 + 2.0 * np.arange(1, press + 1)  # it), 6/frame at its last
    pac[rest : rest + press] += PRESS_PAC[:press, None] - 4.0  # about 2048, not the hold's 2052
    tdc = np.choose(phase, [2000.0, 2010.0, 2010.0])
    tac = np.choose(phase, [2050.0, 2045.0, 2045.0]) + np.where((phase == 0) & odd, 4.0, 0.0)
    tip = np.zeros((n, 3))
    tip[phase == 2, 0] = 0.02 * FRAME_DT * np.arange(1, slide + 1)  # 0.02 m/s along x
    label = np.choose(phase, [LABEL_NO_CONTACT, LABEL_STATIC, LABEL_SLIP]).astype(np.int8)
    baseline = np.concatenate([E_REST, np.full(PAC_PER_FRAME, 2048.0), [800.0, 2000.0, 2050.0]])
    meta = {"format_version": dataset.FORMAT_VERSION, "source": "synthetic", "id": "syn"}
    return dataset.Trial(
        meta=meta,
        electrodes=electrodes.astype(np.uint16),
        pac=pac.astype(np.uint16),
        pdc=pdc.astype(np.uint16),
        tdc=tdc.astype(np.uint16),
        tac=tac.astype(np.uint16),
        baseline=baseline,
        tip_position=tip,
        label=label,
    )


EXPECTED = {
    "pdc_rest_level": 801.0,  # 800/802 alternating over the 100-frame rest window (not 804)
    "pdc_rest_std": 1.0,
    "electrode_rest_level": 3390.0,  # median of 3300..3480
    "electrode_rest_min": 3300.0,
    "electrode_rest_max": 3480.0,
    "electrode_rest_std": 1.0,
    "pac_rest_level": 2048.0,
    "pac_rest_frame_std": 3.0,
    "pac_rest_rms": 3.0,
    "tdc_rest_level": 2000.0,
    "tdc_rest_std": 0.0,
    "tac_rest_level": 2052.0,
    "tac_rest_std": 2.0,
    "pdc_contact_median": 30.0,  # 20 press frames at +2..+40, 70 at +50, 90 at +30
    "pdc_contact_p95": 50.0,
    "pdc_slide_median": 30.0,
    "pdc_press_rate": 200.0,  # 2 counts a frame
    "pac_press_ramp_gain": -0.5,
    "electrode_hold_mean_change": (-40 * 10 + 19 * 9) / 19,
    "electrode_hold_min_change": -40.0,
    "electrode_hold_max_change": 19.0,
    "electrode_hold_mean_abs": (40 * 10 + 19 * 9) / 19,
    "electrode_hold_max_abs": 40.0,
    "electrode_hold_mean_abs_per_pdc": (40 * 10 + 19 * 9) / 19 / 50.0,  # held at +50 counts
    "electrode_hold_max_abs_per_pdc": 40.0 / 50.0,
    "electrode_slide_mean_abs": 100 * 5 / 19,
    "electrode_slide_max_abs": 100.0,
    "pac_hold_frame_std": 5.0,
    "pac_hold_rms": math.sqrt((9**2 + 1**2) / 2),  # 2057/2047 about the 2048 baseline
    "pac_slide_frame_std": 20.0,
    "pac_slide_rms": 20.0,
    "pac_slide_band_10_30": 0.0,  # the slide's Pac alternates +-20 sample by sample: 1,100 Hz
    "pac_slide_band_30_100": 0.0,
    "pac_slide_band_100_300": 0.0,
    "pac_slide_band_300_1100": 20.0,
    "pdc_slide_rate_rms": 1000.0 / math.sqrt(SLIDE),  # one frame at -10 counts/frame (50 -> 30)
    "tdc_range": 10.0,
    "tac_range": 9.0,  # 2045..2054
    "tdc_contact_abs": 10.0,
    "tdc_contact_rate": 0.0,  # tared Tdc a constant +10 in contact
    "tac_contact_abs": 5.0,
    "tac_contact_rise": -5.0,  # tared Tac a constant -5 in contact
    "tip_speed_slide": 0.02,
}


@pytest.fixture(scope="module")
def real(real_root: Path) -> list[dataset.Trial]:
    return im.import_real(real_root)


def test_expected_covers_every_statistic() -> None:
    assert set(EXPECTED) == {s.name for s in rz.STATS}


def test_stats_of_the_synthetic_trial() -> None:
    stats = rz.trial_stats(synthetic_trial())
    for name, value in EXPECTED.items():
        assert stats[name] == pytest.approx(value, rel=1e-9, abs=1e-9), name


@pytest.mark.parametrize("hz", [20.0, 60.0, 180.0, 600.0])
def test_a_slide_s_pac_tone_lands_in_its_band(hz: float) -> None:
    """A tone of amplitude 12 counts in the slide's Pac samples (in time order, 22 a frame)
    gives its RMS, 12 / sqrt(2), in the band that holds it and next to nothing in the others:
    where a real slide's Pac power lies (10-100 Hz) and the simulated one's does not."""
    trial = synthetic_trial()
    slide = trial.label == LABEL_SLIP
    t = np.arange(slide.sum() * PAC_PER_FRAME) / PAC_HZ
    pac = trial.pac.astype(float)
    pac[slide] = 2048.0 + 12.0 * np.sin(2 * np.pi * hz * t).reshape(-1, PAC_PER_FRAME)
    stats = rz.trial_stats(dataclasses.replace(trial, pac=np.round(pac).astype(np.uint16)))
    for lo, hi in rz.PAC_BANDS_HZ:
        got = stats[f"pac_slide_band_{lo:g}_{hi:g}"]
        if lo <= hz < hi:
            assert got == pytest.approx(12.0 / math.sqrt(2), rel=0.03), (lo, hi)
        else:
            assert got < 0.5, (lo, hi, got)


def test_the_cooling_rate_is_the_contact_s_first_second() -> None:
    """Tdc falls 3 counts/s for the contact's first second, then stays: the rate is -3, not
    the shallower slope a whole-contact fit would give (the real squeezes last ~16 s)."""
    trial = synthetic_trial(hold=300)
    contact = np.flatnonzero(rz.frame_classes(trial)["contact"])
    first, later = contact[: rz.COOLING_FRAMES], contact[rz.COOLING_FRAMES :]
    trial.tdc = trial.tdc.astype(float)
    trial.tdc[first] -= 3.0 * np.arange(len(first)) / 100.0
    trial.tdc[later] = trial.tdc[first[-1]]
    assert len(later) > len(first)
    assert rz.trial_stats(trial)["tdc_contact_rate"] == pytest.approx(-3.0)


def test_frame_classes() -> None:
    masks = rz.frame_classes(synthetic_trial())
    assert masks["rest"].sum() == 100 and masks["rest"][:100].all()  # 1 s, as the baseline
    assert masks["contact"].sum() == HOLD + SLIDE
    assert masks["hold"].sum() == HOLD - PRESS and masks["slide"].sum() == SLIDE
    assert masks["press"].sum() == PRESS and masks["press"][REST : REST + PRESS].all()
    quarter, first_slide = 23, REST + HOLD  # a quarter of the 90-frame slide, rounded up
    steady = np.flatnonzero(masks["steady_slide"])  # the slide's middle: no onset, no release
    assert steady.tolist() == list(range(first_slide + quarter, first_slide + SLIDE - quarter))
    two_runs = (np.arange(100) < 10) | (np.arange(100) >= 60)  # the longer run's middle half
    assert np.flatnonzero(rz.steady(two_runs)).tolist() == list(range(70, 90))
    odd = np.arange(100) >= 10  # 90 frames: 22.5 from each end rounds up, 44 kept, not 46
    assert np.flatnonzero(rz.steady(odd)).tolist() == list(range(33, 77))
    assert not rz.steady(np.zeros(30, dtype=bool)).any()
    short = rz.frame_classes(synthetic_trial(rest=30))
    assert short["rest"].sum() == 30  # the leading rest run only
    slip = synthetic_trial()
    slip.meta["procedure"] = "slip"  # a collection's slip trial: its ramp sticks, never holds
    slipping = rz.frame_classes(slip)
    assert not slipping["hold"].any() and slipping["press"].sum() == PRESS
    assert (slipping["slide"] == masks["slide"]).all()


def test_tared_rectified_and_short_classes_are_undefined() -> None:
    trial = synthetic_trial(slide=rz.MIN_FRAMES - 1)
    trial.meta.update(tared=True, rectified=True)
    stats = rz.trial_stats(trial)
    by_name = {s.name: s for s in rz.STATS}
    for name, value in stats.items():
        stat = by_name[name]
        undefined = stat.frames in ("rest", "slide") or stat.sign_sensitive
        assert math.isnan(value) == undefined, name
    assert stats["electrode_hold_mean_abs"] == pytest.approx(EXPECTED["electrode_hold_mean_abs"])


def test_channel_stats_summarise_over_trials() -> None:
    trials = [synthetic_trial(), synthetic_trial(), synthetic_trial()]
    trials[1].pdc[:] += 10  # levels shift, tared values (baseline fixed) follow
    trials[2].pdc[:] += 40
    trials[2].meta["tared"] = True  # no rest statistics from this one
    stats = rz.channel_stats(trials)
    assert stats["pdc_rest_level"] == pytest.approx(
        {
            "median": 806.0,
            "min": 801.0,
            "max": 811.0,
            "n_trials": 2,
            "class_frames": float(rz.REST_WINDOW),  # the two untared trials' 100 rest frames
            "frames": "rest",
            "unit": "counts",
        }
    )
    assert stats["pdc_contact_median"]["median"] == pytest.approx(
        EXPECTED["pdc_contact_median"] + 10
    )
    assert stats["pdc_contact_median"]["n_trials"] == 3
    empty = rz.channel_stats([])
    assert all(s["n_trials"] == 0 and math.isnan(s["median"]) for s in empty.values())


def _table_rows(table: str) -> dict[str, list[str]]:
    rows = [line.strip("|").split("|") for line in table.strip().splitlines()[2:]]
    return {cells[0].strip(): [c.strip() for c in cells] for cells in rows}


def _sensors(*trials: dataset.Trial) -> list[dataset.Trial]:
    """The trials as recorded by one sensor each (a finger name apiece)."""
    for i, t in enumerate(trials):
        t.meta["finger"] = f"finger_{i}"
    return list(trials)


def test_table_has_every_statistic_and_verdicts() -> None:
    sim = rz.channel_stats([synthetic_trial()])
    low, high = synthetic_trial(), synthetic_trial()
    low.pdc[:] -= 5
    high.pdc[:] += 5
    trials = _sensors(low, high, *(synthetic_trial() for _ in range(rz.MIN_SENSORS - 2)))
    table, verdicts = rz.source_table(sim, rz.channel_stats(trials), trials)
    rows = _table_rows(table)
    assert list(rows) == [s.name for s in rz.STATS] == list(verdicts)
    assert all(len(cells) == 7 for cells in rows.values())
    assert rows["pdc_rest_level"][5] == "within"  # 801 within 796..806
    assert rows["pac_slide_rms"][5] == "within" and rows["pdc_rest_level"][6] == "–"
    highs = _sensors(*(synthetic_trial() for _ in range(rz.MIN_SENSORS)))
    for t in highs:
        t.pdc[:] += 5
    shifted = rz.channel_stats(highs)
    assert rz.source_table(sim, shifted, highs)[1]["pdc_rest_level"] == "low"
    assert rz.source_table(shifted, sim, highs)[1]["pdc_rest_level"] == "high"
    assert "n/a: no trial has" in rz.source_table(sim, rz.channel_stats([]), [])[1]["pdc_rest_std"]
    line = rz.summary_line("synthetic", verdicts)
    judged = len(verdicts) - sum(bool(s.procedure) for s in rz.STATS)  # the press rate
    assert f"{judged} of {judged} comparable" in line and f"({len(verdicts) - judged} of" in line


def test_not_comparable_reasons_are_argued() -> None:
    """Tared, rectified and unlabelled sources get the reason that applies, in words."""
    sim = rz.channel_stats([synthetic_trial()])
    slide = synthetic_trial(rest=0, hold=0)
    slide.meta.update(tared=True, rectified=True)
    unlabelled = synthetic_trial()
    unlabelled.label[unlabelled.label == LABEL_SLIP] = LABEL_UNKNOWN
    unlabelled.tip_position[:] = np.nan
    v_slide = rz.source_table(sim, rz.channel_stats([slide]), [slide])[1]
    v_penn = rz.source_table(sim, rz.channel_stats([unlabelled]), [unlabelled])[1]
    assert "no rest" in v_slide["pdc_rest_level"] and "no rest" in v_slide["pac_rest_rms"]
    assert "rectified" in v_slide["pac_slide_frame_std"] and "rectified" in v_slide["tdc_range"]
    assert "held" in v_slide["electrode_hold_mean_abs"]
    assert v_slide["pac_slide_rms"] == "within"  # RMS survives rectification
    assert (
        "no slip labels" in v_penn["tip_speed_slide"]
        and "no slip labels" in v_penn["pdc_slide_median"]
    )
    assert all(v.startswith(("within", "low", "high", "n/a: ")) for v in v_penn.values())


def test_a_sensor_s_rest_offsets_are_compared_only_against_enough_real_sensors() -> None:
    """Two real sensors (the Penn gripper's) give a range of two offsets, not of sensors: the
    rest levels are not compared there, while the rest noise and every tared statistic are."""
    sim = rz.channel_stats([synthetic_trial()])
    two = _sensors(synthetic_trial(), synthetic_trial())
    for t in two:
        t.pdc[:] += 5  # both real sensors sit above the simulated one
    verdicts = rz.source_table(sim, rz.channel_stats(two), two)[1]
    levels = [s.name for s in rz.STATS if s.per_sensor]
    assert levels == [s.name for s in rz.STATS if s.frames == "rest" and s.needs_raw]
    for name in levels:
        assert (
            verdicts[name].startswith("n/a: a sensor's own offset") and "2 real" in verdicts[name]
        )
    assert verdicts["pdc_rest_std"] == "within" and verdicts["pac_hold_rms"] == "within"
    many = _sensors(*(synthetic_trial() for _ in range(rz.MIN_SENSORS)))
    for t in many:
        t.pdc[:] += 5
    assert rz.source_table(sim, rz.channel_stats(many), many)[1]["pdc_rest_level"] == "low"


def test_a_statistic_the_procedure_sets_is_shown_and_not_judged() -> None:
    """The press rate is how fast the finger presses: half the simulated rate is no verdict
    on the rig, and the report says why."""
    sim = rz.channel_stats([synthetic_trial()])
    slow = synthetic_trial()
    slow.pdc[REST : REST + PRESS] = 800.0 + 1.0 * np.arange(1, PRESS + 1)
    real = rz.channel_stats([slow])
    assert real["pdc_press_rate"]["median"] == pytest.approx(sim["pdc_press_rate"]["median"] / 2)
    verdict = rz.source_table(sim, real, [slow])[1]["pdc_press_rate"]
    assert verdict.startswith("n/a: how fast the finger presses is the procedure's choice")


def test_change_since_baseline() -> None:
    assert rz.change(52.4, 40.1) == "+12.3 (was 40.1)"
    assert rz.change(1.0, 3.0) == "-2 (was 3)"
    assert rz.change(1.0, None) == "new" and rz.change(1.0, math.nan) == "was n/a"
    assert rz.change(math.nan, 2.0) == "n/a (was 2)" and rz.change(1.0, 2.0, False) == "–"


def test_baseline_round_trip_and_errors(tmp_path: Path) -> None:
    sim = rz.channel_stats([synthetic_trial()])
    path = tmp_path / "realism.json"
    path.write_text(json.dumps(rz.json_safe({"sim": sim})))
    baseline = rz.load_baseline(path)
    assert baseline["pdc_rest_level"] == pytest.approx(801.0)
    assert math.isnan(rz.load_baseline(path)["pac_slide_frame_std"]) is False
    table, _ = rz.source_table(sim, sim, [synthetic_trial()], baseline)
    assert _table_rows(table)["pdc_rest_level"][6] == "+0 (was 801)"
    with pytest.raises(rz.BaselineError, match="no such baseline"):
        rz.load_baseline(tmp_path / "missing.json")
    for bad in ("{not json", '{"real": {}}', '{"sim": {"x": {"median": "many"}}}', "[]"):
        path.write_text(bad)
        with pytest.raises(rz.BaselineError) as err:
            rz.load_baseline(path)
        assert str(path) in str(err.value) and "\n" not in str(err.value)


def test_a_baseline_is_read_once_so_a_pipe_serves(tmp_path: Path) -> None:
    """`--baseline <(git show REV:docs/report/realism/realism.json)`: a pipe gives its bytes
    once, and every source's medians come from that one read."""
    import os
    import threading

    text = json.dumps(rz.json_safe({"sim": rz.channel_stats([synthetic_trial()])}))
    fifo = tmp_path / "baseline.fifo"
    os.mkfifo(fifo)
    out: dict = {}
    reader = threading.Thread(  # a second read would wait on the pipe for ever
        target=lambda: out.update(rz.load_baselines(fifo, ["penn-haptics", "biotac-slide"])),
        daemon=True,
    )
    reader.start()
    fifo.write_text(text)  # returns once the reader has opened the pipe
    reader.join(timeout=60)
    assert not reader.is_alive(), "the baseline was read twice: the pipe had nothing left"
    both = out
    assert both["penn-haptics"]["pdc_rest_level"] == pytest.approx(801.0)
    assert both["biotac-slide"] == both["penn-haptics"]  # an old file: its overall medians


def _png_size(path: Path) -> tuple[int, int]:
    data = path.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and data[12:16] == b"IHDR"
    assert data[-8:-4] == b"IEND"
    return struct.unpack(">II", data[16:24])


def test_plots_are_valid_pngs(real: list[dataset.Trial], tmp_path: Path) -> None:
    penn = next(t for t in real if t.meta["source"] == "penn-haptics")
    slide = next(t for t in real if t.meta["source"] == "biotac-slide")
    w, h = _png_size(rz.plot_traces(synthetic_trial(), tmp_path / "syn.png", "synthetic"))
    assert w >= 800 and h >= 800
    assert _png_size(rz.plot_traces(penn, tmp_path / "penn.png")) == (w, h)
    assert _png_size(rz.plot_traces(slide, tmp_path / "slide.png")) == (w, h)
    cw, ch = _png_size(rz.plot_comparison(synthetic_trial(), penn, tmp_path / "cmp.png"))
    assert cw > w and ch == h


def test_the_comparison_shows_both_on_one_span_with_the_shading_explained(real):
    penn = next(t for t in real if t.meta["source"] == "penn-haptics")
    sim = synthetic_trial()
    assert penn.n_frames != sim.n_frames  # unlike lengths: the window has to make them alike
    fig = rz.comparison_figure(sim, penn)
    axes = fig.axes
    spans = {round(ax.get_xlim()[1] - ax.get_xlim()[0], 6) for ax in axes}
    assert spans == {min(sim.n_frames, penn.n_frames) / rz.FRAME_HZ}
    (legend,) = fig.legends
    assert [t.get_text() for t in legend.get_texts()][0] == rz.SLIP_SHADE
    for trial in (sim, penn):  # the window starts before first contact and stays in the trial
        a, b = rz.contact_window(trial, 2.0)
        first = np.flatnonzero(trial.label != rz.LABEL_NO_CONTACT)
        assert (
            a >= 0 and b <= max(trial.n_frames / rz.FRAME_HZ, 2.0) and b - a == pytest.approx(2.0)
        )
        if first.size and first[0] / rz.FRAME_HZ < trial.n_frames / rz.FRAME_HZ - 2.0:
            assert a <= first[0] / rz.FRAME_HZ


def test_write_report(real: list[dataset.Trial], tmp_path: Path) -> None:
    subset = [real[0], real[1], real[-1]]  # two Penn fingers and one slide sample
    path = rz.write_report([synthetic_trial()], subset, tmp_path / "out")
    text = path.read_text()
    assert path.name == "realism.md"
    for stat in rz.STATS:
        assert text.count(f"| {stat.name} |") == 2 and f"`{stat.name}`" in text  # per source
    assert "## penn-haptics (2 trials)" in text and "## biotac-slide (1 trials)" in text
    assert "- **biotac-slide:" in text and "No baseline" in text
    images = re.findall(r"!\[[^]]*\]\(([^)]+)\)", text)
    assert len(images) == 6  # sim traces, per source: traces + comparison; the tip laws
    laws = text[text.index("## The fingertip's force-indentation law") :]
    hertz = 4.0 / 3.0 * SKIN_E_EFFECTIVE_PA * TIP_RADIUS_M**0.5 * 1e-3**1.5  # Johnson eq. 4.23
    assert f"| 1.0 | 0.719 | {hertz:.3f} | 0.719 |" in laws  # the FE source's point, both laws
    for name in images:
        _png_size(path.parent / name)
    payload = json.loads((path.parent / "realism.json").read_text())
    assert set(payload["sim"]) == set(payload["real"]) == set(EXPECTED)
    assert (
        set(payload["real_by_source"])
        == set(payload["verdicts"])
        == {"penn-haptics", "biotac-slide"}
    )
    assert rz.load_baseline(path.parent / "realism.json").keys() == EXPECTED.keys()
    assert set(payload["sim_by_source"]) == {"penn-haptics", "biotac-slide"}
    assert rz.load_baseline(path.parent / "realism.json", "another-source") == {}  # all "new"
    again = rz.write_report(
        [synthetic_trial()],
        subset,
        tmp_path / "again",
        rz.load_baselines(path.parent / "realism.json", ["penn-haptics", "biotac-slide"]),
        "before",
        "## Extra\n",
    )
    assert "(was 801)" in again.read_text() and "## Extra" in again.read_text()
    with pytest.raises(ValueError, match="0 simulated"):
        rz.write_report([], subset, tmp_path / "none")


def test_each_source_meets_the_simulated_trials_of_its_load(real: list[dataset.Trial]) -> None:
    """Penn squeezes (~150 counts) meet the 150-count trials, the slide CSVs (~34) the 35 ones."""
    low, high = synthetic_trial(), synthetic_trial()
    low.meta["target_pdc"], high.meta["target_pdc"] = 35.0, 150.0
    penn = [t for t in real if t.meta["source"] == "penn-haptics"]
    slide = [t for t in real if t.meta["source"] == "biotac-slide"]
    assert 100 < rz.contact_pdc(penn) < 250 and 20 < rz.contact_pdc(slide) < 50
    assert rz.matched_sim([low, high], penn) == ([high], 150.0)
    assert rz.matched_sim([low, high], slide) == ([low], 35.0)
    assert rz.matched_sim([low], penn) == ([low], None)  # one target: all of them


def test_a_source_meets_the_collection_made_for_it_not_the_nearest_load(real) -> None:
    """The report's own collections (REALISM_COLLECTS) pair by the source they were made for:
    here deliberately at the other source's load, which the nearest-load rule would swap."""
    for_penn, for_slide = synthetic_trial(), synthetic_trial()
    for_penn.meta |= {"target_pdc": 35.0, rz.COLLECTED_FOR: "penn-haptics"}
    for_slide.meta |= {"target_pdc": 150.0, rz.COLLECTED_FOR: "biotac-slide"}
    penn = [t for t in real if t.meta["source"] == "penn-haptics"]
    slide = [t for t in real if t.meta["source"] == "biotac-slide"]
    assert rz.matched_sim([for_penn, for_slide], penn) == ([for_penn], 35.0)
    assert rz.matched_sim([for_penn, for_slide], slide) == ([for_slide], 150.0)
    untagged_low, untagged_high = synthetic_trial(), synthetic_trial()
    untagged_low.meta["target_pdc"], untagged_high.meta["target_pdc"] = 35.0, 150.0
    no_source = synthetic_trial()  # real trials without a source meet the nearest load
    del no_source.meta["source"]
    assert rz.matched_sim([untagged_low, untagged_high], [no_source]) == ([untagged_low], 35.0)
    line = rz._load_line([for_penn], 35.0, penn)
    assert line.startswith("Compared with the 1 simulated trials collected for this source at")


def test_real_statistics_agree_with_the_readme(real: list[dataset.Trial]) -> None:
    """The definitions reproduce the README's observed ranges on the real recordings."""
    stats = rz.channel_stats(real)
    assert stats["pac_rest_frame_std"]["n_trials"] == 60  # rest: Penn only
    assert 2.0 <= stats["pac_rest_frame_std"]["median"] <= 3.0  # "~2-3 counts at rest"
    assert stats["pdc_rest_level"]["min"] >= 776 and stats["pdc_rest_level"]["max"] <= 870
    assert 2030 <= stats["pac_rest_level"]["median"] <= 2055
    # slide: the labelled slide set and the Penn slide phases (penn_phases) of 60 fingers
    assert stats["pac_slide_rms"]["n_trials"] == 90
    assert stats["pac_slide_frame_std"]["n_trials"] == 60  # the slide set is rectified: Penn
    assert 100 <= stats["pdc_contact_p95"]["max"] <= 400  # "+100..+335 during squeezes"
    assert 0.01 <= stats["tip_speed_slide"]["median"] <= 0.03  # "~0.02-0.03 m/s"


def test_hold_needs_a_run_of_frames() -> None:
    mask = np.array([1, 1, 0, 1, 1, 1, 0, 0, 1, 1, 1, 1], dtype=bool)
    np.testing.assert_array_equal(rz.long_runs(mask, 3), [0, 0, 0, 1, 1, 1, 0, 0, 1, 1, 1, 1])
    assert not rz.long_runs(mask, 5).any()
    trial = synthetic_trial()
    trial.label[REST + HOLD + 40 : REST + HOLD + 43] = LABEL_STATIC  # a 3-frame speed dip
    masks = rz.frame_classes(trial)
    assert masks["hold"].sum() == HOLD - PRESS and masks["contact"].sum() == HOLD + SLIDE


def test_the_press_splits_from_the_hold_where_pdc_settles() -> None:
    """A hold run's frames before tared Pdc reaches SETTLED_FRACTION of its held level are the
    press; a run already at its level has none."""
    pdc = np.array([0, 10, 20, 30, 40, 46, 50, 50, 50, 50, 0, 50, 50], dtype=float)
    held = np.array([0, 1, 1, 1, 1, 1, 1, 1, 1, 1, 0, 1, 1], dtype=bool)
    press, hold = rz.settle(held, pdc)
    np.testing.assert_array_equal(np.flatnonzero(press), [1, 2, 3, 4])  # 46 >= 0.9 x 50
    np.testing.assert_array_equal(np.flatnonzero(hold), [5, 6, 7, 8, 9, 11, 12])


def test_simulated_presses_answer_a_ramp_as_the_penn_presses_do(real) -> None:
    """The Pac gain's calibration (params.PAC_RAMP_CALIBRATION): simulated presses of the
    realism collection and the Penn squeezes' presses, the same statistic on both."""
    from slipguard.config.files import REALISM_COLLECTS
    from slipguard.experiments.collect import collect_trial, plan_trials

    config = REALISM_COLLECTS[rz.PENN_SOURCE]
    specs = [s for s in plan_trials(config, 0) if s.target_pdc == 150.0][:2]
    sim = rz.channel_stats([collect_trial(s, 0, config) for s in specs])
    penn = rz.channel_stats([t for t in real if t.meta["source"] == rz.PENN_SOURCE])
    gain = "pac_press_ramp_gain"
    assert sim[gain]["n_trials"] == 2 and penn[gain]["n_trials"] >= 50
    assert penn[gain]["min"] <= sim[gain]["median"] <= penn[gain]["max"]
    assert penn[gain]["max"] < 0  # Pac falls while Pdc rises, on the real sensor too


def test_the_tip_law_section_names_the_rigs_default_law(tmp_path) -> None:
    """The report said the default tip was Hertz long after the FE tip became the rig's."""
    from slipguard.messages import RigPhysics

    text = rz.tip_law_section(tmp_path)
    assert f"(`{RigPhysics().tip_law}`, the default)" in text
    assert (tmp_path / "tip_law.png").stat().st_size > 0
