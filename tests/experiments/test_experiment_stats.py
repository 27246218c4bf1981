"""Campaign analysis (slipguard.experiments.stats) and its plots on synthetic rows and traces."""

from __future__ import annotations

import math
import struct

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from slipguard.constants import FRAME_DT, OBJECTS
from slipguard.experiments import plots
from slipguard.experiments import stats as es
from slipguard.sensor.params import BioTacParams

TRIALS = 10


def _rows(rates: dict[tuple[str, int, str], float], **extra) -> list[dict]:
    """Rows whose per-(feature, tau, object) success rate is `rate` over TRIALS trials."""
    rows = []
    for (feature, tau, obj), rate in rates.items():
        held = round(rate * TRIALS)
        for i in range(TRIALS):
            rows.append({"trial": len(rows), "scenario": "plane", "object": obj,
                         "feature": feature, "tau": tau, "model": f"{feature}-{tau}-{obj}",
                         "seed": 0, "ramp": 0.0, "dropped": i >= held, "end": "done",
                         "frames": 500, **extra})  # fmt: skip
    return rows


# --- Kruskal-Wallis, checked by hand -------------------------------------------------------


def _textbook_h(groups: list[list[float]]) -> float:
    """H = [12 / (N (N + 1)) sum R_i^2 / n_i - 3 (N + 1)] / [1 - sum (t^3 - t) / (N^3 - N)],
    average ranks for ties (Kruskal & Wallis 1952), ranks computed here by sorting."""
    pooled = sorted(v for g in groups for v in g)
    n = len(pooled)
    rank = {}
    ties = 0.0
    i = 0
    while i < n:
        j = i
        while j < n and pooled[j] == pooled[i]:
            j += 1
        rank[pooled[i]] = (i + 1 + j) / 2  # mean of ranks i+1 .. j
        t = j - i
        ties += t**3 - t
        i = j
    s = sum(sum(rank[v] for v in g) ** 2 / len(g) for g in groups)
    h = 12.0 / (n * (n + 1)) * s - 3.0 * (n + 1)
    return h / (1.0 - ties / (n**3 - n))


def _chi2_sf_even(x: float, df: int) -> float:
    """Chi-square survival function for even df: exp(-x/2) sum_{i < df/2} (x/2)^i / i!."""
    return math.exp(-x / 2) * sum((x / 2) ** i / math.factorial(i) for i in range(df // 2))


def _by_tau(values: dict[int, list[float]], feature: str = "delta") -> list[dict]:
    objects = OBJECTS[: max(len(v) for v in values.values())]
    return _rows({(feature, tau, objects[i]): v for tau, vs in values.items()
                  for i, v in enumerate(vs)})  # fmt: skip


def test_kruskal_with_ties_matches_the_hand_computation():
    # pooled: 0.2 (rank 1), 0.4 x3 (ranks 2-4 -> 3), 0.6 (5), 0.8 x3 (6-8 -> 7), 1.0 (9)
    # R = 7, 15, 23; H_raw = 12/90 * (49 + 225 + 529)/3 - 30 = 256/45;
    # ties: 1 - (24 + 24)/720 = 14/15 -> H = 128/21; df = 2 -> p = exp(-64/21)
    values = {0: [0.2, 0.4, 0.4], 5: [0.4, 0.6, 0.8], 10: [0.8, 0.8, 1.0]}
    result = es.kruskal_by_feature(_by_tau(values))["delta"]
    assert _textbook_h(list(values.values())) == pytest.approx(128 / 21, rel=1e-12)
    assert result.h == pytest.approx(128 / 21, rel=1e-9)
    assert result.p == pytest.approx(math.exp(-64 / 21), rel=1e-9)
    assert result.sizes == {0: 3, 5: 3, 10: 3}
    assert result.degenerate == ""


def test_kruskal_without_ties_over_five_horizons_matches_the_hand_computation():
    # ranks 1..10 in value order; R = 4, 7, 11, 15, 18; H = 12/110 * 735/2 - 33 = 78/11;
    # df = 4 -> p = exp(-39/11) (1 + 39/11)
    values = {0: [0.1, 0.3], 5: [0.2, 0.5], 10: [0.4, 0.7], 15: [0.6, 0.9], 20: [0.8, 1.0]}
    result = es.kruskal_by_feature(_by_tau(values))["delta"]
    assert _textbook_h(list(values.values())) == pytest.approx(78 / 11, rel=1e-12)
    assert result.h == pytest.approx(78 / 11, rel=1e-9)
    assert result.p == pytest.approx(math.exp(-39 / 11) * (1 + 39 / 11), rel=1e-9)


@settings(max_examples=30, deadline=None)
@given(
    st.lists(
        st.lists(st.integers(0, TRIALS), min_size=1, max_size=7), min_size=2, max_size=5
    ).filter(lambda gs: len({v for g in gs for v in g}) > 1)
)
def test_kruskal_equals_the_textbook_formula_on_success_rates(groups):
    values = {5 * i: [held / TRIALS for held in g] for i, g in enumerate(groups)}
    result = es.kruskal_groups("single", values)
    h = _textbook_h(list(values.values()))
    assert result.h == pytest.approx(h, rel=1e-9, abs=1e-12)
    if (len(groups) - 1) % 2 == 0:
        assert result.p == pytest.approx(_chi2_sf_even(h, len(groups) - 1), rel=1e-7, abs=1e-12)
    assert 0.0 <= result.p <= 1.0


def test_kruskal_degenerate_cases_follow_the_stated_rules():
    same = es.kruskal_by_feature(_by_tau({0: [1.0, 1.0], 5: [1.0, 1.0], 10: [1.0]}, "spectral"))
    r = same["spectral"]
    assert (r.h, r.p, r.degenerate) == (0.0, 1.0, "all values identical")
    assert r.sizes == {0: 2, 5: 2, 10: 1}
    one = es.kruskal_groups("delta", {10: [0.1, 0.5]})
    assert math.isnan(one.h) and math.isnan(one.p) and one.degenerate == "fewer than 2 horizons"
    table = es.kruskal_table_md(same)
    assert "all values identical" in table and "| 0.000 | 1 |" in table


# --- success rates -------------------------------------------------------------------------


@pytest.fixture(scope="module")
def campaign() -> list[dict]:
    """All five features x five horizons x seven objects with varied rates."""
    rng = np.random.default_rng(3)
    rates = {(f, t, o): float(rng.integers(0, TRIALS + 1)) / TRIALS
             for f in es.FEATURES for t in es.TAUS for o in OBJECTS}  # fmt: skip
    return _rows(rates)


def test_success_rates_and_the_mean_over_objects():
    rows = _rows({("delta", 10, "ball"): 0.8, ("delta", 10, "box"): 0.3,
                  ("delta", 10, "cup"): 1.0, ("single", 0, "ball"): 0.0})  # fmt: skip
    rows += _rows({("single", 0, "ball"): 1.0})[:5]  # five more, all held: 5 / 15
    rates = es.success_rates(rows)
    assert rates[("delta", 10, "ball")] == es.Rate(8, 10)
    assert rates[("single", 0, "ball")] == es.Rate(5, 15)
    assert rates[("single", 0, "ball")].rate == pytest.approx(1 / 3)
    summary = es.mean_std_over_objects(rates)
    d = summary[("delta", 10)]
    assert d.mean == pytest.approx(0.7) and d.n == 3
    assert d.std == pytest.approx(math.sqrt((0.01 + 0.16 + 0.09) / 2))  # sample std
    assert summary[("single", 0)].n == 1 and math.isnan(summary[("single", 0)].std)


def test_markdown_tables_show_each_cell(campaign):
    rates = es.success_rates(campaign)
    table = es.success_table_md(rates)
    lines = table.strip().splitlines()
    assert len(lines) == 2 + len(es.FEATURES) * len(es.TAUS)
    assert lines[0] == "| feature | tau_f | " + " | ".join(OBJECTS) + " | mean |"
    r = rates[("complex", 15, "tape")]
    row = next(li for li in lines if li.startswith("| complex single | 15 |"))
    assert f"{100 * r.rate:.0f} ({r.successes}/10)" in row.split("|")[3 + OBJECTS.index("tape")]
    summary = es.mean_std_over_objects(rates)
    mean_table = es.mean_std_table_md(summary).splitlines()
    s = summary[("delta", 20)]
    delta_row = next(li for li in mean_table if li.startswith("| delta |"))
    assert delta_row.split("|")[-2].strip() == f"{100 * s.mean:.0f} ± {100 * s.std:.0f}"


def test_bad_rows_are_refused_with_a_clear_error():
    rows = _rows({("delta", 10, "ball"): 0.5})
    with pytest.raises(es.StatsError, match="'tau' must be an int"):
        es.success_rates([*rows, {**rows[0], "tau": "10"}])
    with pytest.raises(es.StatsError, match="'dropped' must be a bool"):
        es.success_rates([{**rows[0], "dropped": None}])
    with pytest.raises(es.StatsError, match="mix scenario"):
        es.success_rates([*rows, {**rows[0], "scenario": "partner"}])
    with pytest.raises(es.StatsError, match="mix ramp"):
        es.success_rates([*rows, {**rows[0], "ramp": 0.1}])
    with pytest.raises(es.StatsError, match="missing 'reaction_s'"):
        es.partner_summary(rows)


# --- partner traces ------------------------------------------------------------------------

N = 300
ENGAGE, STABILIZE = 20, 30


def _partner_trace(cmd_n: np.ndarray, onsets, axis=(1.0, 0.0, 0.0), seed: int = 0) -> dict:
    """A partner trace whose finger follows cmd . n one frame later (tip[k+1] = tip[k] +
    cmd[k] dt), with tangential drift, noisy normal estimates and unknown normals at first."""
    rng = np.random.default_rng(seed)
    n = len(cmd_n)
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    cmd = cmd_n[:, None] * axis
    tangent = np.cross(axis, [0.0, 0.0, 1.0] if abs(axis[2]) < 0.9 else [1.0, 0.0, 0.0])
    tangent /= np.linalg.norm(tangent)
    tip = np.vstack([np.zeros(3), np.cumsum(cmd[:-1] * FRAME_DT, axis=0)])
    tip += 0.003 * np.sin(np.arange(n) * 0.2)[:, None] * tangent  # tangential only
    normal = axis + rng.normal(0.0, 0.03, (n, 3))
    normal /= np.linalg.norm(normal, axis=1, keepdims=True)
    normal[:ENGAGE] = np.nan
    mode = np.array(["waiting"] * ENGAGE + ["exit"] * (STABILIZE - ENGAGE)
                    + ["stabilize"] * (n - STABILIZE))  # fmt: skip
    return {"pdc": np.linspace(0, 50, n), "tip": tip, "normal": normal, "cmd": cmd,
            "mode": mode, "probability": rng.random(n), "slip": rng.random(n) < 0.3,
            "object": np.zeros((n, 3)), "partner": np.zeros((n, 3)),
            "partner_velocity": np.zeros((n, 3)), "onsets": np.asarray(onsets)}  # fmt: skip


def _responding() -> dict:
    cmd_n = np.zeros(N)
    cmd_n[56:80] = 0.02  # answers the onset at 50 in frame 56: 7 frames
    cmd_n[122:150] = 0.02  # answers the onset at 120 in frame 122: 3 frames
    return _partner_trace(cmd_n, onsets=[10, 50, 120, 200])  # 10: not engaged; 200: no answer


def test_reaction_time_to_the_command_with_known_delays():
    reactions = es.reaction_times(_responding())
    assert reactions.onsets.tolist() == [50, 120, 200]
    assert reactions.times_s[:2] == pytest.approx([7 * FRAME_DT, 3 * FRAME_DT])
    assert math.isnan(reactions.times_s[2])
    assert reactions.responded == pytest.approx(2 / 3)
    assert es.reaction_time_s(_responding()) == pytest.approx(5 * FRAME_DT)


def test_reaction_time_of_the_finger_motion_with_known_delays():
    # the finger moves 0.2 mm per frame from the frame after the command: 0.6 mm > 0.5 mm
    # after three frames -> 50: frame 59 (10 frames); 120: frame 125 (6 frames)
    reactions = es.reaction_times(_responding(), source="motion")
    assert reactions.times_s[:2] == pytest.approx([10 * FRAME_DT, 6 * FRAME_DT])
    assert math.isnan(reactions.times_s[2])
    assert es.reaction_time_s(_responding(), "motion") == pytest.approx(8 * FRAME_DT)


def test_surrogate_onsets_replace_the_trace_ones():
    reactions = es.reaction_times(_responding(), onsets=np.array([53, 121]))
    assert reactions.onsets.tolist() == [53, 121]
    assert reactions.times_s == pytest.approx([4 * FRAME_DT, 2 * FRAME_DT])
    # midpoints 30, 85, 160; the real onsets end their windows: 85..119 and 160..199 hold no
    # change, 30..49 neither (the command is 0 until 56)
    assert es.surrogate_onsets(_responding()).tolist() == [30, 85, 160]
    chance = es.reaction_times(_responding(), onsets=es.surrogate_onsets(_responding()))
    assert chance.responded == 0.0
    late = es.reaction_times(_responding(), onsets=np.array([45]))
    assert math.isnan(late.times_s[0])  # the change at 56 follows the real onset at 50


def test_a_response_after_the_next_onset_is_not_counted():
    cmd_n = np.zeros(N)
    cmd_n[110:] = 0.02
    reactions = es.reaction_times(_partner_trace(cmd_n, onsets=[50, 100]))
    assert math.isnan(reactions.times_s[0])  # answered only after the move at 100 began
    assert reactions.times_s[1] == pytest.approx(11 * FRAME_DT)


@settings(max_examples=40, deadline=None)
@given(
    delay=st.integers(1, 60),
    onset=st.integers(STABILIZE + 2, 200),
    before=st.sampled_from([0.0, 0.02]),
    axis=st.tuples(st.floats(0.2, 1.0), st.floats(-1.0, 1.0), st.floats(-1.0, 1.0)),
)
def test_reaction_time_equals_the_delay_built_in(delay, onset, before, axis):
    cmd_n = np.full(N, before)
    cmd_n[onset + delay - 1 :] = 0.02 - before  # a change of 0.02 m/s, `delay` frames late
    trace = _partner_trace(cmd_n, onsets=[onset], axis=axis)
    assert es.reaction_time_s(trace) == pytest.approx(delay * FRAME_DT)


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 10_000), n_onsets=st.integers(0, 12))
def test_reaction_times_are_never_negative_nor_beyond_the_window(seed, n_onsets):
    rng = np.random.default_rng(seed)
    cmd_n = rng.choice([0.0, 0.02, 0.04], N) * (rng.random(N) < 0.5)
    onsets = rng.integers(-5, N + 5, n_onsets)
    trace = _partner_trace(cmd_n, onsets, seed=seed)
    trace["mode"] = rng.choice(["idle", "exit", "stabilize", "safe"], N)
    for source in ("command", "motion"):
        r = es.reaction_times(trace, source)
        t = r.times_s[np.isfinite(r.times_s)]
        assert np.all(t >= FRAME_DT - 1e-12) and np.all(t <= es.REACTION_WINDOW_S + 1e-12)
        assert np.all((r.onsets >= 1) & (r.onsets < N))


def _sinusoid_trace(amplitude: float, hz: float, phase: float) -> dict:
    n = 450
    t = np.arange(n) * FRAME_DT
    trace = _partner_trace(np.zeros(n), onsets=[])
    axis = np.array([0.0, 0.6, 0.8])  # any axis: the normal estimates define it
    trace["normal"] = np.tile(axis, (n, 1))
    tangent = np.array([1.0, 0.0, 0.0])
    trace["tip"] = (amplitude * np.sin(2 * np.pi * hz * t + phase)[:, None] * axis
                    + 0.004 * np.sin(2 * np.pi * 5.0 * t)[:, None] * tangent)  # fmt: skip
    trace["mode"] = np.array(["exit"] * 100 + ["stabilize"] * 300 + ["done"] * 50)
    return trace


def test_oscillation_of_a_sinusoid():
    # frames 101..400 move under stabilize commands: 3 s, six periods of 2 Hz -> 12 changes
    a, hz = 0.002, 2.0
    osc = es.oscillation(_sinusoid_trace(a, hz, phase=0.3))
    assert osc.duration_s == pytest.approx(3.0)
    assert osc.sign_changes == 12
    assert osc.per_s == pytest.approx(4.0)
    w = 2 * np.pi * hz
    discrete = 2 * a / FRAME_DT * np.sin(w * FRAME_DT / 2) / np.sqrt(2)  # differences' RMS
    assert osc.rms_mps == pytest.approx(discrete, rel=1e-9)
    assert osc.rms_mps == pytest.approx(a * w / np.sqrt(2), rel=1e-3)  # the continuous one


def test_press_bursts_of_an_on_off_controller():
    # eq. (11) presses or holds: three presses of 5, 1 and 10 frames, never a reversal
    cmd_n = np.zeros(N)
    for a, b in ((40, 45), (100, 101), (200, 210)):
        cmd_n[a:b] = 0.02
    trace = _partner_trace(cmd_n, onsets=[])
    trace["normal"] = np.tile([1.0, 0.0, 0.0], (N, 1))  # exact axis: no tangential leak
    osc = es.oscillation(trace)
    assert (osc.bursts, osc.sign_changes) == (3, 0)
    assert osc.bursts_per_s == pytest.approx(3 / ((N - STABILIZE - 1) * FRAME_DT))
    assert osc.rms_mps == pytest.approx(0.02 * np.sqrt(16 / (N - STABILIZE - 1)), rel=1e-6)


def test_oscillation_below_the_deadband_has_no_sign_changes():
    osc = es.oscillation(_sinusoid_trace(1e-6, 2.0, phase=0.3))  # ~1e-5 m/s: still
    assert osc.sign_changes == 0 and osc.rms_mps < es.OSCILLATION_DEADBAND_MPS


@settings(max_examples=40, deadline=None)
@given(
    v=st.floats(-0.1, 0.1),
    axis=st.tuples(st.floats(-1, 1), st.floats(-1, 1), st.floats(0.1, 1)),
)
def test_oscillation_of_a_constant_velocity_is_zero_sign_changes(v, axis):
    assume(abs(v - es.OSCILLATION_DEADBAND_MPS) > 1e-9)  # at the deadband, rounding decides
    trace = _partner_trace(np.full(N, v), onsets=[], axis=axis)
    trace["normal"] = np.tile(np.asarray(axis) / np.linalg.norm(axis), (N, 1))
    osc = es.oscillation(trace)
    assert osc.sign_changes == 0 and osc.per_s == 0.0
    assert osc.bursts == (v > es.OSCILLATION_DEADBAND_MPS)
    assert osc.rms_mps == pytest.approx(abs(v), rel=1e-6, abs=1e-12)
    # frames k >= 31 moved under the stabilize commands of frames 30 .. N - 2
    assert osc.duration_s == pytest.approx((N - STABILIZE - 1) * FRAME_DT)


def test_oscillation_without_stabilization_is_nan():
    trace = _partner_trace(np.zeros(N), onsets=[])
    trace["mode"] = np.array(["exit"] * N)
    osc = es.oscillation(trace)
    assert osc.duration_s == 0.0 and math.isnan(osc.per_s) and math.isnan(osc.rms_mps)


def test_object_displacement_from_the_first_contact_frame():
    trace = _partner_trace(np.zeros(N), onsets=[])
    obj = np.tile([0.5, 0.1, 0.3], (N, 1))
    obj[:ENGAGE] = [0.4, 0.0, 0.2]  # before contact: ignored
    k = np.arange(ENGAGE, N)
    obj[ENGAGE:, 2] -= 0.003 * np.sin(np.pi * (k - ENGAGE) / (N - ENGAGE - 1)) ** 2  # dip 3 mm
    obj[ENGAGE + 100 :, 1] += 0.004  # a 4 mm sideways shift, kept
    trace["object"] = obj
    d = es.object_displacement(trace)
    assert d["final_m"] == pytest.approx(0.004, abs=1e-12)
    assert d["fall_m"] == pytest.approx(0.003, rel=1e-3)
    expected_max = np.max(np.hypot(0.003 * np.sin(np.pi * (k - ENGAGE) / (N - ENGAGE - 1)) ** 2,
                                   0.004 * (k >= ENGAGE + 100)))  # fmt: skip
    assert d["max_m"] == pytest.approx(expected_max)
    trace["mode"] = np.array(["waiting"] * N)
    assert all(math.isnan(v) for v in es.object_displacement(trace).values())


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 10_000))
def test_displacement_is_nonnegative_and_final_at_most_max(seed):
    rng = np.random.default_rng(seed)
    trace = _partner_trace(np.zeros(N), onsets=[])
    trace["object"] = np.cumsum(rng.normal(0, 1e-3, (N, 3)), axis=0)
    d = es.object_displacement(trace)
    assert 0.0 <= d["final_m"] <= d["max_m"] and d["fall_m"] >= 0.0


def test_traces_with_missing_or_misshaped_entries_are_refused():
    trace = _responding()
    with pytest.raises(es.TraceError, match="no 'onsets'"):
        es.reaction_times({k: v for k, v in trace.items() if k != "onsets"})
    with pytest.raises(es.TraceError, match="'tip' must be \\(N, 3\\)"):
        es.oscillation({**trace, "tip": trace["tip"][:-1]})
    with pytest.raises(ValueError, match="source must be"):
        es.reaction_times(trace, "guess")


def test_partner_metrics_and_their_table():
    metrics = es.partner_metrics(_responding())
    assert tuple(metrics) == es.PARTNER_METRICS
    assert metrics["reaction_s"] == pytest.approx(0.05)
    assert metrics["onsets"] == 3
    base = {"trial": 0, "scenario": "partner", "object": "plastic_cup", "model": "m",
            "seed": 0, "end": "done", "frames": N}  # fmt: skip
    rows = []
    for i, (feature, tau, ramp, dropped) in enumerate([
        ("delta", 10, 0.0, False), ("delta", 10, 0.0, True), ("delta", 10, 0.2, False),
        ("spectral", 0, 0.0, True),
    ]):  # fmt: skip
        m = dict(metrics, reaction_s=0.02 * (i + 1)) if i != 1 else dict(metrics, reaction_s=None)
        m["displacement_max_m"] = 50.0 if dropped else 0.001 * (i + 1)  # a dropped cup falls on
        rows.append({**base, **m, "trial": i, "feature": feature, "tau": tau, "ramp": ramp,
                     "dropped": dropped})  # fmt: skip
    summary = es.partner_summary(rows)
    assert list(summary) == [("delta", 10, 0.0), ("delta", 10, 0.2), ("spectral", 0, 0.0)]
    cell = summary[("delta", 10, 0.0)]
    assert cell.trials == 2 and cell.drop_rate == 0.5
    assert cell.means["reaction_s"] == pytest.approx(0.02) and cell.counts["reaction_s"] == 1
    assert cell.means["displacement_max_m"] == pytest.approx(0.001)  # the held session's only
    assert cell.counts["displacement_max_m"] == 1
    assert math.isnan(summary[("spectral", 0, 0.0)].means["displacement_max_m"])  # none held
    assert es.drop_rate(rows) == 0.5
    table = es.partner_table_md(summary).splitlines()
    assert len(table) == 5
    assert table[2].startswith("| delta | 10 | constant | 2 | 50 | 20 |")
    assert "ramp 0.2" in table[3]


# --- plots ---------------------------------------------------------------------------------


def _png_size(path) -> tuple[int, int]:
    data = path.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and data[12:16] == b"IHDR"
    return struct.unpack(">II", data[16:24])


def test_plots_write_valid_pngs(tmp_path, campaign):
    rates = es.success_rates(campaign)
    summary = es.mean_std_over_objects(rates)
    metrics = es.partner_metrics(_responding())
    rows = [{"trial": i, "feature": f, "tau": t, "object": "plastic_cup", "ramp": r,
             "dropped": bool(i % 3 == 0), **metrics}
            for i, (f, t, r) in enumerate((f, t, r) for f in es.FEATURES for t in es.TAUS
                                          for r in (0.0, 0.2))]  # fmt: skip
    paths = [
        plots.plot_success_per_object(rates, tmp_path / "fig11.png"),
        plots.plot_success_mean_std(summary, tmp_path / "fig13.png"),
        plots.plot_trial_trace(_responding(), tmp_path / "sub" / "fig12.png", title="delta"),
        plots.plot_partner_summary(es.partner_summary(rows), tmp_path / "partner.png"),
    ]
    for path in paths:
        assert path.stat().st_size > 0
        width, height = _png_size(path)
        assert width > 100 and height > 100


def test_exit_timing_counts_from_the_exit_and_leads_only_on_the_announced_slide():
    modes = ["waiting"] * 3 + ["settle"] * 2 + ["exit"] * 4 + ["stabilize"] * 30
    said = modes.index("stabilize")  # frame 9: four exit frames
    t = es.exit_timing(modes, slide_onset=said + 2)
    assert (t.response, t.lead) == (4, 2)  # pressed two frames before the skin slid
    assert es.exit_timing(modes, slide_onset=said - 3).lead == -3  # late
    assert es.exit_timing(modes, slide_onset=said + 200).lead is None  # a later slide
    assert es.exit_timing(modes, slide_onset=-1).lead is None  # never slid
    quiet = es.exit_timing(["waiting", "exit", "exit", "done"], slide_onset=2)
    assert (quiet.response, quiet.lead) == (None, None)  # slip never said


def test_slip_bursts_are_the_runs_of_slip_said():
    assert es.slip_bursts(np.array([0, 1, 1, 0, 0, 1, 0, 1, 1, 1], bool)) == [2, 1, 3]
    assert es.slip_bursts(np.zeros(4, bool)) == []


def test_the_plane_why_names_the_campaign_s_rig(tmp_path):
    """The report's explanation follows the stored campaign's physics, not the default rig's."""
    import msgspec

    from slipguard.experiments.campaigns import PlaneCampaign
    from slipguard.experiments.report import plane_why, stored_physics
    from slipguard.messages import LEGACY_PHYSICS, RigPhysics

    rows = [{"end": "done", "frames": 300}, {"end": "dropped", "frames": 120}]
    delays = {("delta", 0): [1, 2]}
    assert stored_physics(tmp_path) == RigPhysics()  # no campaign.json: the default rig
    default = plane_why(rows, delays)
    assert "50 ms servo lag" in default and "biotac-fem tip, secant 0.4-1.8 kN/m" in default
    (tmp_path / "campaign.json").write_bytes(
        msgspec.json.encode(PlaneCampaign(physics=LEGACY_PHYSICS))
    )
    text = plane_why(rows, delays, stored_physics(tmp_path))
    assert "a random step of the arm's velocity" in text and "50 ms servo lag" not in text


def test_the_full_length_table_splits_trials_at_the_pdc_ceiling():
    """Which trials stabilize for the whole trial: per object, and near the ceiling or not."""
    from slipguard.experiments.report import full_length_md

    def cell(obj, pdc, full, said):
        return {"object": obj, "pinned": 7.0 if obj == "box" else 1.0, "pdc_exit": pdc,
                "full_length": full, "said_share": said}  # fmt: skip

    cells = [cell("box", 446.0, True, 1.0), cell("box", 449.0, True, 0.9),
             cell("box", 440.0, False, 0.2), cell("ball", 150.0, False, 0.1),
             cell("ball", 160.0, True, 0.3), cell("ball", None, False, None)]  # fmt: skip
    text = full_length_md(cells, ceiling=450.0)
    assert "| box | 7.00 | 446.00 | 2/3 | 0.95 |" in text
    assert "| ball | 1.00 | 155.00 | 1/3 | 0.30 |" in text
    assert "(450 counts) before the exit, 2/3 (67%) trials ran the whole trial" in text
    assert "below it, 1/2 (50%)" in text
    assert "a median 90% of the frames after their first press (20% below it)" in text
    free = full_length_md(cells, ceiling=None)  # the FE Pdc map: no ceiling to split at
    assert "no ceiling below the ADC's" in free and "3/5 (60%) trials ran the whole trial" in free
    assert "a median 30% of the frames" in free and "within 5%" not in free


def test_only_the_tanh_pdc_map_has_a_ceiling():
    from slipguard.experiments.report import pdc_ceiling
    from slipguard.messages import RigPhysics

    assert pdc_ceiling(RigPhysics(pdc_law="tanh")) == BioTacParams().pdc_sat_counts
    assert pdc_ceiling(RigPhysics(pdc_law="biotac-fem")) is None


def test_the_horizon_delays_are_the_learned_models_medians_per_tau():
    from slipguard.experiments.report import horizon_delays

    delays = {("delta", 0): [3, 4, 5], ("complex_delta", 0): [1], ("spectral", 0): [1, 1, 1],
              ("delta", 20): [1, 1], ("complex_delta", 20): [2]}  # fmt: skip
    assert horizon_delays(delays) == {0: 3.5, 20: 1.0}  # the spectral classifier left out


def test_the_checks_count_the_trials_whose_exit_never_ran():
    """A slip said during the settle starts stabilizing before the exit: nothing can drop, so
    such a trial is no test of the controller, and the checks say how many there are."""
    from slipguard.experiments.report import plane_checks

    def cell(obj, exited, held=True):
        return {"object": obj, "feature": "delta", "tau": 0, "response": 1 if exited else None,
                "full_length": False, "bursts": [], "toward": False, "held": held,
                "exited": exited}  # fmt: skip

    cells = [cell("box", False), cell("box", False), cell("can", False), cell("cup", True, False)]
    row = next(c for c in plane_checks([], cells) if "runs its exit" in c[0])
    assert row[1] == "3/4 never exited (box 2, can 1), 3 of them counted as held"
    assert row[2] == "does not agree"
    ok = next(c for c in plane_checks([], [cell("cup", True)]) if "runs its exit" in c[0])
    assert ok[1] == "0/1 never exited" and ok[2] == "agrees"


def test_success_over_the_quiet_trials_leaves_the_alarmed_and_unexited_out():
    from slipguard.experiments.report import quiet_success_md

    def cell(obj, tau, exited, held, alarmed=False):
        return {"object": obj, "feature": "delta", "tau": tau, "exited": exited, "held": held,
                "alarmed": alarmed}  # fmt: skip

    cells = [cell("box", 0, False, True, True), cell("box", 0, True, True, True),
             cell("box", 0, True, False), cell("cup", 0, True, True),
             cell("box", 20, True, True), cell("cup", 20, True, True)]  # fmt: skip
    text = quiet_success_md(cells)
    assert "| feature | tau_f = 0 | tau_f = 20 |" in text
    assert "| delta | 50 (2) | 100 (0) |" in text  # box 0/1 and cup 1/1 at tau_f 0


def test_the_delay_check_shows_the_trials_quiet_as_the_exit_began_too():
    """A model already saying slip at the pin "reacts" on the exit's second frame; the check
    keeps its verdict on every trial and shows the quiet trials' delay beside it."""
    from slipguard.experiments.report import plane_checks

    def cell(response, alarmed):
        return {"object": "box", "feature": "delta", "tau": 0, "response": response,
                "alarmed": alarmed, "exited": True, "full_length": False, "bursts": [],
                "toward": False, "held": True, "settle_said": None}  # fmt: skip

    cells = [cell(1, True), cell(1, True), cell(1, True), cell(4, False), cell(6, False)]
    row = next(c for c in plane_checks([], cells) if c[0].endswith(": box"))
    assert row[1] == "1 frames (n = 5); quiet as the exit began: 5 frames (n = 2)"
    assert row[2] == "does not agree"


def test_the_alarm_check_counts_slip_said_on_the_pinned_object():
    from slipguard.experiments.report import alarm_check

    def cell(obj, alarmed, settle, held=True):
        return {"object": obj, "alarmed": alarmed, "settle_said": settle, "held": held}

    name, measured, verdict = alarm_check(
        [cell("box", True, 0.8), cell("box", True, 0.6, held=False), cell("can", True, 1.0),
         cell("cup", False, 0.0)])  # fmt: skip
    assert measured == ("3/4 trials said slip as the exit began (box 2, can 1; 2 held); "
                        "slip said on a mean 60% of a trial's settle frames")  # fmt: skip
    assert verdict == "measured" and "pinned object" in name
    assert alarm_check([cell("cup", False, None)])[1] == "0/1 trials said slip as the exit began"


def test_closed_loop_reads_the_pinned_alarm_from_the_traces_and_the_delays_leave_it_out(
    tmp_path,
):
    """From real stored traces: a trial whose model said slip on the exit's first frame is
    alarmed (and so is an old store's trial that went from the settle straight to stabilizing);
    the exit delays count only the trials whose model was quiet there."""
    from slipguard.experiments.report import closed_loop, exit_delays
    from slipguard.experiments.store import ResultStore

    store = ResultStore(tmp_path / "plane")
    runs = {  # modes and slip said per frame
        0: (["waiting", "settle", "settle", "exit", "exit", "exit", "stabilize"],
            [0, 1, 0, 0, 0, 0, 1]),  # quiet at the exit: reacts 3 frames in
        1: (["waiting", "settle", "settle", "exit", "stabilize", "stabilize"],
            [0, 1, 1, 1, 1, 1]),  # alarmed: said slip on the exit's first frame
        2: (["waiting", "settle", "settle", "stabilize", "stabilize"],
            [0, 1, 1, 1, 1]),  # an old store's trial that never exited
    }  # fmt: skip
    rows = []
    for trial, (modes, slip) in runs.items():
        n = len(modes)
        row = {"trial": trial, "feature": "delta", "tau": 0, "object": "box",
               "dropped": False, "slide_onset": -1, "exit_velocity": [0.0, 0.0, 0.05],
               "pinned_force": 7.0}  # fmt: skip
        store.add(row, {"mode": np.array(modes), "slip": np.array(slip, bool),
                        "pdc": np.full(n, 100.0)})  # fmt: skip
        rows.append(row)
    cells = closed_loop(store, rows)
    assert [c["alarmed"] for c in cells] == [False, True, True]
    assert [c["exited"] for c in cells] == [True, True, False]
    assert [c["settle_said"] for c in cells] == [0.5, 1.0, 1.0]
    assert exit_delays(cells) == {("delta", 0): [3]}


def test_bursts_sliding_is_each_burst_s_median_speed_and_share_above_the_label():
    thresh = es.SLIP_SPEED_THRESH_M_S
    slip = np.array([0, 1, 1, 0, 1, 1, 1, 1, 0, 1], bool)
    speed = np.array([9, 2, 0, 9, 2, 2, 0, 0.5, 9, np.nan]) * thresh  # 9: sliding, said nothing
    got = es.bursts_sliding(slip, speed)
    assert got[:2] == [(1.0 * thresh, 0.5), (1.25 * thresh, 0.5)]
    assert all(math.isnan(v) for v in got[2])  # no speed known: a real rig
    assert es.bursts_sliding(np.zeros(3, bool), np.zeros(3)) == []
    with pytest.raises(es.TraceError, match="one per frame"):
        es.bursts_sliding(slip, speed[:-1])


def test_the_burst_sliding_check_splits_long_and_short_bursts():
    from slipguard.experiments.report import burst_sliding_check

    mm = 1e-3
    cells = [{"feature": "spectral", "bursts": [6, 2, 1],
              "burst_slid": [(3 * mm, 0.5), (0.0, 0.0), (1 * mm, 1.0)]},
             {"feature": "spectral", "bursts": [5], "burst_slid": [(5 * mm, 1.0)]},
             {"feature": "delta", "bursts": [9], "burst_slid": [(9 * mm, 0.0)]}]  # fmt: skip
    name, measured, verdict = burst_sliding_check(cells)
    assert measured == (
        "long (2 bursts): 4 mm/s, 73% of 11 frames above the label's 5 mm/s; "
        "short (2 bursts): 0.5 mm/s, 33% of 3 frames above the label's 5 mm/s"
    )
    assert verdict == "measured"  # 73% = (3 + 5) / 11 frames; 4 = median of 3 and 5 mm/s
    old = [{"feature": "spectral", "bursts": [3], "burst_slid": [(math.nan, math.nan)]}]
    assert burst_sliding_check(old)[2] == "n/a"


def test_closed_loop_reads_the_bursts_true_sliding_from_the_traces(tmp_path):
    from slipguard.experiments.report import closed_loop
    from slipguard.experiments.store import ResultStore

    store = ResultStore(tmp_path / "plane")
    modes = ["waiting", "settle", "exit", "stabilize", "stabilize", "stabilize", "stabilize"]
    slip = np.array([0, 0, 0, 1, 1, 0, 1], bool)
    fast = 2 * es.SLIP_SPEED_THRESH_M_S
    row = {"trial": 0, "feature": "spectral", "tau": 0, "object": "box", "dropped": False,
           "slide_onset": 3, "exit_velocity": [0.0, 0.0, 0.05], "pinned_force": 7.0}  # fmt: skip
    store.add(row, {"mode": np.array(modes), "slip": slip, "pdc": np.full(7, 100.0),
                    "sliding": np.array([fast, 0, 0, fast, 0, fast, 0])})  # fmt: skip
    cell = closed_loop(store, [row])[0]
    assert cell["bursts"] == [2, 1] and cell["burst_slid"] == [(fast / 2, 0.5), (0.0, 0.0)]


def test_closed_loop_measures_how_far_off_the_wall_s_normal_eq_11_pushes(tmp_path):
    """From real stored traces: the command's angle from the wall's normal (into the wall, +x)
    over the stabilizing frames, the estimate's over the settle (unknown normals left out);
    the check reports both, held and dropped apart, and says how N was taken."""
    import json

    from slipguard.experiments.report import closed_loop, press_check
    from slipguard.experiments.store import ResultStore

    store = ResultStore(tmp_path / "plane")
    (store.root / "campaign.json").write_text(json.dumps({"press_normal": "exit"}))
    modes = ["waiting", "settle", "settle", "settle", "exit", "stabilize", "stabilize", "stabilize"]
    t30 = np.radians(30.0)
    cmd = np.array(
        [
            [0, 0, 0],
            [0, 0, 0],
            [0, 0, 0],
            [0, 0, 0],
            [-0.05, 0, 0.02],  # the exit: not a press
            [0.02 * np.cos(t30), 0.02 * np.sin(t30), 0],  # 30 deg off
            [0.02, 0, 0],  # on the normal
            [0, 0, 0],  # a zero command: no press
        ]
    )
    normal = np.array(
        [[1, 0, 0], [1, 0, 0], [np.cos(0.1), 0, np.sin(0.1)], [np.nan] * 3, *[[1, 0, 0]] * 4]
    )  # the settle's unknown normal is left out: the median of 0 and 0.1 rad
    rows = []
    for trial, dropped in enumerate((True, False)):
        row = {"trial": trial, "feature": "delta", "tau": 0, "object": "box",
               "dropped": dropped, "slide_onset": -1, "exit_velocity": [-0.05, 0.0, 0.0],
               "pinned_force": 7.0}  # fmt: skip
        arrays = {"mode": np.array(modes), "slip": np.zeros(8, bool), "pdc": np.full(8, 100.0),
                  "normal": normal}  # fmt: skip
        store.add(row, arrays | ({"cmd": cmd} if dropped else {}))  # the held one: no commands
        rows.append(row)
    dropped, held = closed_loop(store, rows)
    assert dropped["press_deg"] == pytest.approx(15.0)  # the median of 30 and 0
    assert dropped["still_deg"] == pytest.approx(np.degrees(0.1) / 2)
    assert held["press_deg"] is None and held["still_deg"] == pytest.approx(np.degrees(0.1) / 2)
    name, measured, verdict = press_check([dropped, held])
    assert "held from the exit's start" in name and verdict == "measured"
    assert measured.startswith("median 15 deg [p10 15, p90 15] over 1 trials")
    assert "dropped 15 deg (1)" in measured and "held " not in measured  # none held pressed
    assert measured.endswith("the estimate on the pinned, still contact: 3 deg")
    assert press_check([held]) is None  # no commands stored: no row
