"""The physics-based BioTac model (docs/design.md §6): ranges, determinism, physics, precursor.

Inputs are synthetic ContactStates (no pybullet). Frames are compared with the real ranges of
../shared/data/real/README.md; one test reads a Penn recording in place when it is present.
"""

from __future__ import annotations

import msgspec
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scipy import signal
from scipy.optimize import brentq

from slipguard.constants import ADC_MAX, ELECTRODE_POSITIONS_MM, PAC_HZ, PHYSICS_DT, SUBSTEPS
from slipguard.messages import BioTacFrame, ContactState, Material, decode, encode
from slipguard.sensor import lti, skin
from slipguard.sensor.biotac import BioTacModel, BioTacParams, ContactError

K = SUBSTEPS
CORK = Material(name="cork", friction=0.8, texture_wavelength_m=5e-4, roughness=1.0,
                effusivity=130.0)  # fmt: skip
STEEL = Material(name="steel", friction=0.5, texture_wavelength_m=1e-3, roughness=0.2,
                 effusivity=1.4e4)  # fmt: skip
PAD = (-0.003, 0.0, -0.007)  # skin point under electrode 17 (pad on -z, +x toward the tip)
TIP = (0.0045, 0.0, -0.0055)  # skin point by electrodes 7-10 at the tip
INTO_PAD = (0.0, 0.0, 1.0)  # contact normal pointing into the pad
E = {n: n - 1 for n in range(1, 20)}  # electrode number -> column


def contact(seq=0, fn=0.0, ft=(0.0, 0.0, 0.0), v=(0.0, 0.0, 0.0), motor=0.0, point=PAD,
            normal=INTO_PAD, material=CORK, shear=None) -> ContactState:  # fmt: skip
    """A ContactState with per-substep or constant values (sensor frame)."""
    fn = np.broadcast_to(np.asarray(fn, float), (K,))
    vec = {k: np.broadcast_to(np.asarray(x, float), (K, 3)).tolist()
           for k, x in (("ft", ft), ("v", v), ("p", point), ("n", normal))}  # fmt: skip
    return ContactState(
        seq=seq,
        stamp_ns=seq * 10_000_000,
        normal_force=fn.tolist(),
        tangential_force=vec["ft"],
        point=vec["p"],
        normal=vec["n"],
        slip_velocity=vec["v"],
        motor_speed=np.broadcast_to(np.asarray(motor, float), (K,)).tolist(),
        material=material if fn.max() > 0 else None,
        skin_shear=None if shear is None else np.broadcast_to(shear, (K, 3)).astype(float).tolist(),
    )


def run(model: BioTacModel, states) -> dict[str, np.ndarray]:
    """Frames of a state sequence as arrays: E (N, 19), pac (N, 22), pdc, tdc, tac (N,)."""
    frames = [model.frame(c) for c in states]
    return {
        "E": np.array([f.electrodes for f in frames], float),
        "pac": np.array([f.pac for f in frames], float),
        "pdc": np.array([f.pdc for f in frames], float),
        "tdc": np.array([f.tdc for f in frames], float),
        "tac": np.array([f.tac for f in frames], float),
    }


def frame_std(pac: np.ndarray) -> np.ndarray:
    """Standard deviation of the 22 Pac samples of each frame."""
    return pac.std(axis=1)


def rest(n: int, start: int = 0, motor: float = 0.0) -> list[ContactState]:
    return [contact(start + i, motor=motor) for i in range(n)]


# --- block filters -----------------------------------------------------------------------
def test_lifted_filters_match_lfilter_with_carried_state():
    rng = np.random.default_rng(0)
    ac = signal.butter(1, [10, 1040], "bandpass", fs=PAC_HZ)
    res = signal.iirpeak(110, 1.2, fs=PAC_HZ)
    system = lti.sum_into(lti.from_ba(*ac), [lti.gain(2.0), lti.from_ba(*res)])
    f = lti.Lifted(system, K)
    u = rng.standard_normal((2, 30 * K))
    x, out = f.zero_state(), []
    for k in range(30):
        y, x = f.run(x, u[:, k * K : (k + 1) * K])
        out.append(y[0])
    ref = signal.lfilter(*ac, 2.0 * u[0] + signal.lfilter(*res, u[1]))
    np.testing.assert_allclose(np.concatenate(out), ref, atol=1e-9)


# --- ranges, saturation, round trip ------------------------------------------------------
force = st.one_of(st.floats(0.0, 5.0), st.floats(0.0, 1e4), st.just(0.0))
comp = st.floats(-50.0, 50.0)
vec3 = st.tuples(comp, comp, comp)
unit = st.tuples(st.floats(-1, 1), st.floats(-1, 1), st.floats(0.1, 1))
state = st.fixed_dictionaries({
    "fn": st.lists(force, min_size=K, max_size=K),
    "ft": vec3,
    "v": st.tuples(st.floats(-1, 1), st.floats(-1, 1), st.floats(-1, 1)),
    "motor": st.floats(0.0, 5.0),
    "point": st.tuples(st.floats(-0.02, 0.01), st.floats(-0.01, 0.01), st.floats(-0.01, 0.0)),
    "normal": unit,
})  # fmt: skip


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 2**32), states=st.lists(state, min_size=1, max_size=4))
def test_random_contacts_give_12_bit_frames_that_round_trip(seed, states):
    model = BioTacModel(seed)
    for i, s in enumerate(states):
        frame = model.frame(contact(i, **s))
        values = [*frame.electrodes, *frame.pac, frame.pdc, frame.tdc, frame.tac]
        assert all(isinstance(x, int) and 0 <= x <= ADC_MAX for x in values)
        assert decode(BioTacFrame, encode(frame)) == frame


def test_huge_impact_saturates_without_overflow_and_recovers():
    model = BioTacModel(4)
    centre = model.rest_levels[19]
    states = rest(5) + [contact(5 + i, fn=1e4, ft=(3e3, 0, 0), v=(0.5, 0, 0)) for i in range(20)]
    states += rest(200, start=25)
    out = run(model, states)
    for arr in out.values():
        assert arr.min() >= 0 and arr.max() <= ADC_MAX
    pac = out["pac"]
    assert pac[5].min() == 0 or pac[5].max() == ADC_MAX  # the impact clips the ADC
    tared = out["pdc"][15:25] - model.rest_levels[41]  # after the fluid lag
    assert np.all(tared > 0.97 * BioTacParams().pdc_sat_counts)  # Pdc saturates, flat
    assert np.all(np.abs(pac[-50:].mean(axis=1) - centre) < 5)  # states stay finite: recovers


# --- determinism and sensor individuality ------------------------------------------------
def _sequence():
    return rest(5) + [contact(5 + i, fn=0.6, ft=(-0.3, 0.1, 0), v=(0.01, 0, 0), motor=0.1)
                      for i in range(30)]  # fmt: skip


def test_same_seed_gives_identical_frames():
    a = [BioTacModel(11).frame(c) for c in _sequence()[:1]]
    m1, m2 = BioTacModel(11), BioTacModel(11)
    assert [m1.frame(c) for c in _sequence()] == [m2.frame(c) for c in _sequence()]
    assert a[0] == BioTacModel(11).frame(_sequence()[0])


def test_different_seeds_give_different_sensors_and_noise():
    a, b = BioTacModel(1), BioTacModel(2)
    assert np.abs(a.rest_levels - b.rest_levels)[:19].max() > 5
    assert [a.frame(c) for c in _sequence()] != [b.frame(c) for c in _sequence()]
    # The same physical sensor with another trial's noise: same baselines, other frames.
    c, d = BioTacModel(1, noise_seed=7), BioTacModel(1, noise_seed=8)
    np.testing.assert_array_equal(c.rest_levels, a.rest_levels)
    assert [c.frame(x) for x in _sequence()] != [d.frame(x) for x in _sequence()]


def test_baselines_spread_like_real_sensors():
    levels = np.array([BioTacModel(s).rest_levels for s in range(40)])
    spread = levels[:, :19].std(axis=0)
    assert np.all((spread > 8) & (spread < 60))  # Penn finger_0 vs finger_1: up to ~90 apart
    assert np.all((levels[:, :19] > 3000) & (levels[:, :19] < 3800))
    assert np.all((levels[:, 41] >= 776) & (levels[:, 41] <= 864))  # Pdc rest
    assert np.all((levels[:, 19] >= 2025) & (levels[:, 19] <= 2060))  # Pac centre
    assert levels[:, 41].std() > 10 and levels[:, 19].std() > 4


# --- rest statistics against the real ranges ---------------------------------------------
def test_rest_statistics_within_real_ranges():
    model = BioTacModel(3)
    lv = model.rest_levels
    out = run(model, rest(400))
    assert 2.0 <= np.median(frame_std(out["pac"])) <= 3.5  # Penn rest: 2.6-3.3
    assert abs(out["pac"].mean() - lv[19]) < 1.5
    assert abs(out["pdc"].mean() - lv[41]) < 1.0 and out["pdc"].std() < 1.0
    assert np.all(np.abs(out["E"].mean(axis=0) - lv[:19]) < 1.0)
    assert np.all(out["E"].std(axis=0) < 1.5)  # Penn rest std 0.1-0.9
    assert out["tdc"].std() < 2.0 and abs(out["tdc"].mean() - lv[42]) < 3
    assert abs(out["tac"].mean() - lv[43]) < 5 and out["tac"].std() < 5


def test_rest_pac_noise_resembles_a_penn_recording(real_root):
    path = real_root / "penn-haptics" / "cork.h5"
    h5py = pytest.importorskip("h5py")
    with h5py.File(path, "r") as f:
        real = f["cork_pdc100_1cm_01/finger_0/pac"][:600].astype(float)
    sim = run(BioTacModel(5), rest(600))["pac"]
    ratio = np.median(frame_std(sim)) / np.median(frame_std(real))
    assert 0.75 < ratio < 1.35
    _, p_real = signal.welch(real.ravel() - real.mean(), fs=PAC_HZ, nperseg=512)
    fr, p_sim = signal.welch(sim.ravel() - sim.mean(), fs=PAC_HZ, nperseg=512)
    low, high = (fr > 10) & (fr < 150), fr > 300  # both: energy below 150 Hz, a flat floor
    assert p_real[low].mean() > 20 * p_real[high].mean()
    assert p_sim[low].mean() > 20 * p_sim[high].mean()


# --- Pdc ---------------------------------------------------------------------------------
def _settled_pdc(model: BioTacModel, fn: float) -> float:
    out = run(model, [contact(i, fn=fn) for i in range(40)])
    return float(out["pdc"][-15:].mean() - model.rest_levels[41])


def test_the_tanh_pdc_map_rises_with_force_matches_the_targets_and_saturates():
    forces = [0.05, 0.12, 0.3, 0.5, 1.0, 2.0, 3.0, 5.0]
    tanh = BioTacParams(pdc_law="tanh")
    tared = [_settled_pdc(BioTacModel(6, params=tanh), f) for f in forces]
    assert all(b > a for a, b in zip(tared, tared[1:], strict=False))
    assert 10 < tared[1] < 35 and 35 < tared[2] < 70 and 65 < tared[3] < 110  # 20/50/80 targets
    assert 230 < tared[5] < 350  # ~+300 near 2 N (Penn squeezes +100..+335)
    assert (tared[7] - tared[6]) / 2.0 < 0.5 * (tared[5] - tared[4])  # saturating (per N)


def test_the_fem_pdc_law_follows_the_fe_fluid_pressure_without_a_ceiling():
    """pdc_law "biotac-fem": tared Pdc over force has the shape of the FE model's fluid pressure
    (ratios, free of the sensor's gain), continues at its last slope past 1.54 N, and passes the
    tanh ceiling that the Penn squeezes pass too."""
    from slipguard.skin_mechanics import BIOTAC_FEM_FLUID_PA, BIOTAC_FEM_FORCE_N

    fem = BioTacParams(pdc_law="biotac-fem")
    forces = [0.2534, 0.7185, 1.5395, 3.0, 5.0]
    tared = [_settled_pdc(BioTacModel(6, params=fem), f) for f in forces]
    pa = dict(zip(BIOTAC_FEM_FORCE_N, BIOTAC_FEM_FLUID_PA, strict=True))
    assert tared[0] / tared[2] == pytest.approx(pa[0.2534] / pa[1.5395], abs=0.02)
    assert tared[1] / tared[2] == pytest.approx(pa[0.7185] / pa[1.5395], abs=0.02)
    last = (6300.0 - 5476.0) / (1.5395 - 1.3354)  # Pa per N, the source's last step
    assert (tared[4] - tared[3]) / 2.0 / tared[2] == pytest.approx(last / 6300.0, rel=0.05)
    assert tared[4] > BioTacParams().pdc_sat_counts  # no ceiling below the ADC's
    with pytest.raises(ValueError, match="pdc_law"):
        BioTacParams(pdc_law="linear")


@given(st.floats(3.0, 2000.0))
def test_the_fem_pdc_stiffness_is_the_slope_of_pdc_over_the_tips_indentation(pdc):
    """fem_pdc_stiffness, the gain the survey loop is designed on, against a central difference
    of the FE Pdc map over the FE tip law's force at neighbouring depths."""
    from slipguard.skin_mechanics import BIOTAC_FEM_TIP, fem_pdc_counts, fem_pdc_stiffness

    depth = float(brentq(lambda d: fem_pdc_counts(BIOTAC_FEM_TIP.force(d)) - pdc, 1e-7, 0.02))
    h = 1e-7  # m
    slope = (fem_pdc_counts(BIOTAC_FEM_TIP.force(depth + h))
             - fem_pdc_counts(BIOTAC_FEM_TIP.force(depth - h))) / (2 * h)  # fmt: skip
    assert fem_pdc_stiffness(pdc) == pytest.approx(float(slope), rel=0.02)


def test_pdc_step_reaches_63_percent_after_the_fluid_time_constant():
    model = BioTacModel(8)
    out = run(model, rest(3) + [contact(3 + i, fn=1.0) for i in range(40)])
    tared = out["pdc"][3:] - model.rest_levels[41]
    final = tared[-10:].mean()
    t = (np.arange(len(tared)) * K + 19 + 1) * PHYSICS_DT  # Pdc is read at substep 19
    t63 = np.interp(0.632 * final, tared[:15], t[:15])
    tau = BioTacParams().fluid_tau_s
    assert 0.8 * tau < t63 < 1.25 * tau


# --- electrodes --------------------------------------------------------------------------
def _tared_electrodes(model: BioTacModel, **kw) -> np.ndarray:
    out = run(model, [contact(i, **kw) for i in range(30)])
    return out["E"][-10:].mean(axis=0) - model.rest_levels[:19]


def test_electrodes_near_the_contact_respond_most():
    pad = _tared_electrodes(BioTacModel(9), fn=0.7, point=PAD)
    assert pad.argmin() == E[17]  # the electrode under the contact drops most
    # the Penn squeezes' pressed electrodes: -57..-11 (p10-p90), at twice this force
    assert -60 < pad[E[17]] < -10
    # the finger's sides rise as the skin balloons there (Penn holds: electrodes 1, 4, 6, 11,
    # 14, 16 rise 30-69 counts, about as much as the pressed ones fall); the far pad moves less
    assert min(pad[E[6]], pad[E[16]]) > 2 * max(pad[E[18]], pad[E[19]]) > 0
    assert abs(pad[E[19]]) < 0.5 * abs(pad[E[17]])
    tip_normal = (-0.5, 0.0, 0.866)  # facing electrodes 7-10 (their normals: 0.5, 0, -0.866)
    tip = _tared_electrodes(BioTacModel(9), fn=0.7, point=TIP, normal=tip_normal)
    assert tip.argmin() in (E[7], E[8], E[9], E[10])
    assert tip[E[7]] < tip[E[19]] - 15 and tip[E[19]] > pad[E[19]] - 5


def test_shear_loads_the_leading_side():
    base = _tared_electrodes(BioTacModel(10), fn=1.0)
    back = _tared_electrodes(BioTacModel(10), fn=1.0, ft=(-0.6, 0, 0))  # core pushed to +x
    fwd = _tared_electrodes(BioTacModel(10), fn=1.0, ft=(0.6, 0, 0))
    lead, trail = [E[7], E[8], E[9], E[10]], [E[18], E[19], E[5], E[15]]
    assert np.all(back[lead] < base[lead] - 5) and np.all(back[trail] > base[trail] + 4)
    assert np.all(fwd[lead] > base[lead] + 5) and np.all(fwd[trail] < base[trail] - 4)
    side = _tared_electrodes(BioTacModel(10), fn=1.0, ft=(0, -0.6, 0))  # leading side: +y
    plus_y = [n for n in range(1, 20) if ELECTRODE_POSITIONS_MM[n - 1, 1] > 3]
    minus_y = [n for n in range(1, 20) if ELECTRODE_POSITIONS_MM[n - 1, 1] < -3]
    assert np.mean(side[[E[n] for n in plus_y]]) < np.mean(side[[E[n] for n in minus_y]]) - 20


def test_a_lateral_shear_drags_the_skin_along_the_finger_sides():
    """The Penn slides' pattern (lateral, slide minus hold): the side electrodes by the tip move
    most, closing on the leading side (11: -258 counts) and opening on the trailing one (1:
    +128), less and less toward the base (14 / 4, 16 / 6); the facet and the pad barely move."""
    kw = {"fn": 1.2, "point": TIP, "normal": (-0.5, 0.0, 0.866)}
    held = _tared_electrodes(BioTacModel(9), shear=(0.0, 0.0, 0.0), **kw)
    moved = _tared_electrodes(BioTacModel(9), shear=(0.0, 0.23e-3, 0.0), **kw) - held
    lead, trail = moved[[E[n] for n in (11, 14, 16)]], moved[[E[n] for n in (1, 4, 6)]]
    assert lead[0] < -100 and trail[0] > 50  # Penn: -258 and +128
    assert lead[0] < lead[1] < lead[2] < 0 < trail[2] < trail[1] < trail[0]
    assert np.all(moved[[E[n] for n in range(12, 16)]] < 0)
    assert np.all(moved[[E[n] for n in range(2, 6)]] > 0)
    still = moved[[E[n] for n in (7, 10, 17, 18, 19)]]
    assert np.all(np.abs(still) < 0.2 * abs(lead[0]))


def test_a_light_slide_drags_the_sides_much_less_than_the_shear_alone_would():
    """Sliding laterally at the slide CSVs' load (~30 tared Pdc counts) the side electrodes 1
    and 11 move 26-28 counts (median of 30 slides), at the Penn load (~150) ~200: 7x less.
    The Mindlin shear alone (its stick travel ~Fn^(2/3)) shrinks them 2.7x at this contact,
    the fitted load law 4.2x (its exponent fitted where the CSV-like slides read 27)."""
    kw = {"point": TIP, "normal": (-0.5, 0.0, 0.866)}
    sides = []
    for fn in (0.35, 1.6):
        held = _tared_electrodes(BioTacModel(9), **kw, fn=fn)
        slid = _tared_electrodes(BioTacModel(9), **kw, fn=fn, ft=(0.0, -CORK.friction * fn, 0.0))
        sides.append(np.abs(slid - held)[[E[1], E[11]]].mean())
    assert 0.15 < sides[0] / sides[1] < 0.3  # no law: 0.37; exponent 1: 0.09


def test_a_sliding_skin_s_drag_creeps_on_as_through_the_penn_slides():
    """Through every Penn slide the side electrodes' drag jumps at the onset (~100 counts) and
    grows on by ~46 counts/s (0.45 of the jump per second, linear over 4 s). A stuck skin under
    the same shear keeps what it crept and creeps no further; a hold without shear does not
    creep; released, the crept skin relaxes."""
    kw = {"point": TIP, "normal": (-0.5, 0.0, 0.866), "fn": 1.4}
    shear, sliding = (0.0, 0.23e-3, 0.0), (0.0, 0.01, 0.0)
    model = BioTacModel(9)
    held = run(model, [contact(i, **kw) for i in range(230)])["E"]
    assert np.abs(held[-10:].mean(axis=0) - held[20:30].mean(axis=0)).max() < 2.0
    rest = held[-10:, E[11]].mean()
    slid = run(model, [contact(i, shear=shear, v=sliding, **kw) for i in range(230)])["E"]
    jump, grown = slid[20:30, E[11]].mean() - rest, slid[-10:, E[11]].mean() - rest
    assert jump < -50 and 0.5 < (grown - jump) / jump < 1.5  # 2 s: Penn 0.9
    stuck = run(model, [contact(i, shear=shear, **kw) for i in range(200)])["E"][:, E[11]]
    assert abs(stuck[-10:].mean() - stuck[:10].mean()) < 3.0 and stuck.mean() - rest < jump
    run(model, [contact(i) for i in range(3000)])  # 30 s out of contact
    back = run(model, [contact(i, shear=shear, **kw) for i in range(30)])["E"]
    again = back[20:30, E[11]].mean() - rest
    assert grown + 0.5 * (jump - grown) < again < 0.8 * jump  # relaxed, the most of it


def test_the_electrodes_follow_the_skin_shear_the_arm_reports():
    """Given the skin's own shear, the electrodes take it over the one inferred from |Ft|."""
    base = _tared_electrodes(BioTacModel(10), fn=1.0)
    back = _tared_electrodes(BioTacModel(10), fn=1.0, ft=(-0.6, 0, 0))
    unsheared = _tared_electrodes(BioTacModel(10), fn=1.0, ft=(-0.6, 0, 0), shear=(0, 0, 0))
    np.testing.assert_allclose(unsheared, base, atol=1e-9)  # the force alone shifts nothing
    shift = skin.shear_shift(np.array([[-0.6, 0.0, 0.0]]), np.array([1.0]), CORK.friction)[0]
    told = _tared_electrodes(BioTacModel(10), fn=1.0, ft=(-0.6, 0, 0), shear=shift)
    np.testing.assert_allclose(told, back, atol=1e-6)  # the same shear, the same electrodes
    with pytest.raises(ContactError, match="skin_shear"):
        BioTacModel(10).frame(msgspec.structs.replace(contact(fn=1.0), skin_shear=[[0.0] * 3]))


def test_strong_sliding_moves_electrodes_by_hundreds_of_counts():
    mu = CORK.friction
    slide = _tared_electrodes(BioTacModel(12), fn=2.0, ft=(-mu * 2.0, 0, 0), v=(0.02, 0, 0))
    assert 200 < -slide.min() < 600 and slide.max() > 50  # README: up to ~300-500


def test_each_electrode_is_read_at_its_own_substep():
    """SynTouch frame order: E1..E19 are read at substeps 0..18 of the frame."""
    released = np.r_[np.full(10, 1.0), np.zeros(K - 10)]  # contact during substeps 0-9 only
    a = run(BioTacModel(13), rest(3) + [contact(3, fn=released)])["E"][-1]
    b = run(BioTacModel(13), rest(3) + [contact(3, fn=1.0)])["E"][-1]
    np.testing.assert_array_equal(a[:10], b[:10])  # E1..E10: read while both still touched
    lv = BioTacModel(13).rest_levels[:19]
    assert b[E[17]] - lv[E[17]] < -10  # E17 (substep 16) sees the pad contact ...
    assert abs(a[E[17]] - lv[E[17]]) < 8  # ... unless released before its slot (fluid only)


# --- Pac ---------------------------------------------------------------------------------
def test_pac_sliding_exceeds_static_contact_which_is_near_rest():
    def median_std(states, seed=14):
        return np.median(frame_std(run(BioTacModel(seed), states)["pac"][20:]))

    at_rest = median_std(rest(220))
    static = median_std([contact(i, fn=1.0) for i in range(220)])
    mu = CORK.friction
    sliding = median_std([contact(i, fn=1.0, ft=(-mu, 0, 0), v=(0.02, 0, 0)) for i in range(220)])
    assert 0.85 * at_rest < static < 1.5 * at_rest
    # Penn: a slide's frame std 4.9 [3.6, 7.8] against its hold's 2.7 [2.2, 3.5] (1.8x); with
    # rubbing, stick-slip and wobble off this slide reads 1.4x
    assert 1.5 * static < sliding < 20.0


@pytest.mark.parametrize(("speed", "wavelength"), [(0.02, 5e-4), (0.03, 2e-4)])
def test_texture_frequency_is_speed_over_wavelength(speed, wavelength):
    mat = Material(name="ridges", friction=0.8, texture_wavelength_m=wavelength, roughness=1.0,
                   effusivity=300.0)  # fmt: skip
    states = [contact(i, fn=1.0, ft=(-0.8, 0, 0), v=(speed, 0, 0), material=mat)
              for i in range(220)]  # fmt: skip
    # the texture alone: the same draws without it take the wobble and the rubbing away
    quiet = BioTacModel(15, params=BioTacParams(texture_gain_counts=0.0))
    pac = (run(BioTacModel(15), states)["pac"] - run(quiet, states)["pac"])[20:].ravel()
    fr, pw = signal.welch(pac - pac.mean(), fs=PAC_HZ, nperseg=1024)
    peak = fr[np.argmax(np.where(fr > 15, pw, 0))]
    assert abs(peak - speed / wavelength) < 0.06 * speed / wavelength


def test_motor_vibration_appears_with_arm_motion_and_no_contact():
    quiet = run(BioTacModel(16), rest(220))["pac"][20:]
    moving = run(BioTacModel(16), rest(220, motor=0.1))["pac"][20:]
    assert np.median(frame_std(moving)) > 1.5 * np.median(frame_std(quiet))
    fr, pw = signal.welch(moving.ravel() - moving.mean(), fs=PAC_HZ, nperseg=1024)
    assert 60 <= fr[np.argmax(pw)] <= 300


def test_impact_burst_at_contact_onset_then_decay():
    model = BioTacModel(17)
    onset = np.r_[np.zeros(12), np.linspace(0.1, 0.5, 4), np.full(6, 0.5)]
    states = rest(20) + [contact(20, fn=onset)] + [contact(21 + i, fn=0.5) for i in range(60)]
    pac = run(model, states)["pac"]
    rest_std = np.median(frame_std(pac[:20]))
    assert np.ptp(pac[20]) > 300  # the burst (real taps saturate the ADC)
    assert np.median(frame_std(pac[-20:])) < 1.5 * rest_std


def _wobble_run(wobble: float, fn: float, speed: float, seed: int = 31) -> dict[str, np.ndarray]:
    """300 frames of a contact sliding at `speed` (m/s) under full friction, slide_wobble_counts
    `wobble`; every other input and the noise draws are the same whatever `wobble` is."""
    model = BioTacModel(seed, params=BioTacParams(slide_wobble_counts=wobble))
    ft = (-CORK.friction * fn, 0.0, 0.0)
    sliding = [contact(20 + i, fn=fn, ft=ft, v=(speed, 0, 0)) for i in range(300)]
    return run(model, rest(20) + sliding)


def test_the_slide_wobble_needs_sliding_stays_below_100_hz_and_follows_pdc():
    """params.py: the arm-object normal-pressure fluctuation while the skin slides, red below
    ~100 Hz, its level ~ tared Pdc^slide_wobble_pdc_exp."""
    p = BioTacParams()
    still = [_wobble_run(w, 1.0, 0.0)["pac"] for w in (p.slide_wobble_counts, 0.0)]
    np.testing.assert_array_equal(*still)  # a still contact: no wobble at all
    added, pdc = {}, {}
    for fn in (0.4, 1.6):
        on, off = (_wobble_run(w, fn, 0.01) for w in (p.slide_wobble_counts, 0.0))
        d = (on["pac"] - off["pac"])[40:].ravel()  # the wobble alone (and rounding)
        f, psd = signal.welch(d, fs=PAC_HZ, nperseg=1024)
        assert psd[(f >= 10) & (f < 100)].sum() > 0.8 * psd[f >= 10].sum()
        added[fn] = d.std()
        pdc[fn] = on["pdc"][40:].mean() - on["pdc"][:20].mean()
    assert 2.0 < added[1.6] < 20.0  # Penn's slides: 4.3 / 5.6 counts at 10-30 / 30-100 Hz
    expected = (pdc[1.6] / pdc[0.4]) ** p.slide_wobble_pdc_exp
    assert added[1.6] / added[0.4] == pytest.approx(expected, rel=0.2)


def test_precursor_pac_energy_rises_with_friction_use_before_any_slip():
    """r = |Ft| / (mu Fn) ramps 0.3 -> 0.95 with slip velocity 0: Pac energy must follow r."""
    mu, fn, n = CORK.friction, 1.0, 80
    r = np.linspace(0.3, 0.95, n)
    energy, band = [], []
    b, a = signal.butter(2, [30, 200], "bandpass", fs=PAC_HZ)  # the spectral detector's band
    for seed in (18, 19, 20):
        states = [contact(i, fn=fn, ft=(-0.3 * mu * fn, 0, 0)) for i in range(40)]
        states += [contact(40 + i, fn=fn, ft=(-ri * mu * fn, 0, 0)) for i, ri in enumerate(r)]
        pac = run(BioTacModel(seed), states)["pac"]
        energy.append(pac[40:].var(axis=1))
        y = signal.lfilter(b, a, pac.ravel() - pac.mean()).reshape(pac.shape)
        band.append((y[40:] ** 2).sum(axis=1))
    energy, band = np.mean(energy, axis=0), np.mean(band, axis=0)
    # between the ends of the ramp (a frame's energy is too noisy for a rank test: its Spearman
    # swung 0.24-0.55 between seed triples); with micro_gain_counts 0 these ratios read 0.8-1.2
    assert energy[r > 0.85].mean() > 1.5 * energy[r < 0.45].mean()
    assert band[r > 0.85].mean() > 1.3 * band[r < 0.45].mean()


def test_a_steady_tangential_load_adds_no_micro_vibration():
    """Under a steady load the Cattaneo-Mindlin annulus stands still: a hold at 60% friction
    use rings no more than rest (the Penn holds' Pac frame std is their rest's)."""
    steady = [contact(100 + i, fn=1.0, ft=(-0.6 * CORK.friction, 0, 0)) for i in range(200)]
    pac = run(BioTacModel(5), rest(100) + steady)["pac"]
    assert pac[150:].std(axis=1).mean() < 1.1 * pac[20:100].std(axis=1).mean()


# --- temperature -------------------------------------------------------------------------
def test_heat_flow_cools_cork_and_steel_alike_and_tac_marks_onset():
    """The Penn squeezes cool alike on cork and metal over seconds (params.py, the fit)."""

    def tared(material):
        model = BioTacModel(21)
        out = run(model, rest(50) + [contact(50 + i, fn=1.0, material=material)
                                     for i in range(500)])  # fmt: skip
        return out["tdc"] - model.rest_levels[42], out["tac"] - model.rest_levels[43]

    tdc_cork, tac_cork = tared(CORK)
    tdc_steel, tac_steel = tared(STEEL)
    assert abs(tdc_cork[:50].mean()) < 2 and abs(tdc_steel[:50].mean()) < 2
    assert abs(tdc_cork[50:110].mean()) < 0.2  # the thermistor lags: flat for ~a second
    assert tdc_cork[-20:].mean() < -1 and tdc_steel[-20:].mean() < -1  # then cools ...
    assert abs(tdc_steel[-20:].mean() - tdc_cork[-20:].mean()) < 1.5  # ... alike
    assert tac_cork[60:400].max() > 15 and tac_steel[60:400].max() > 15
    assert np.abs(np.diff(tdc_cork)).max() <= 3  # Tdc is slow


# --- bad input ---------------------------------------------------------------------------
def test_bad_contact_states_raise_one_line_errors():
    model = BioTacModel(22)
    good = contact(0, fn=0.5)
    cases = {
        "shape": good.__class__(**{**_fields(good), "normal_force": [0.5] * 5}),
        "negative": good.__class__(**{**_fields(good), "normal_force": [-0.1] * K}),
        "nan": good.__class__(**{**_fields(good), "point": [np.array([np.nan, 0, 0])] * K}),
        "material": good.__class__(**{**_fields(good), "material": None}),
        "normal": good.__class__(**{**_fields(good), "normal": [[0.0, 0.0, 0.0]] * K}),
        "ragged": good.__class__(**{**_fields(good), "slip_velocity": [[0.0, 0.0]] * K}),
    }
    for name, bad in cases.items():
        with pytest.raises(ContactError) as err:
            model.frame(bad)
        assert "\n" not in str(err.value), name
    with pytest.raises(ContactError, match="non-physical"):
        model.frame(contact(0, fn=0.5, material=Material(name="x", friction=-1.0,
                    texture_wavelength_m=1e-3, roughness=0.1, effusivity=1.0)))  # fmt: skip
    for seed in (-1, 1.5, True):
        with pytest.raises(ValueError, match="seed"):
            BioTacModel(seed)


def _fields(c: ContactState) -> dict:
    return {f: getattr(c, f) for f in c.__struct_fields__}


# --- the sensor model a store records -------------------------------------------------------
def test_the_recorded_sensor_model_is_the_digest_of_the_parameters():
    """constants.SENSOR_MODEL names BioTacParams' defaults: a parameter changed without it
    fails here, so a store of the old sensor cannot resume silently on the new one."""
    from dataclasses import replace

    from slipguard.constants import SENSOR_MODEL
    from slipguard.sensor.params import sensor_digest

    assert sensor_digest() == SENSOR_MODEL
    assert sensor_digest(replace(BioTacParams(), tac_gain=26.0)) != SENSOR_MODEL
    assert sensor_digest(replace(BioTacParams(), pdc_law="tanh")) == SENSOR_MODEL  # the rig's


def test_a_trial_for_another_sensor_model_is_refused_by_name():
    from slipguard.messages import RigPhysics, TrialSpec
    from slipguard.sensor.factory import SensorModelError, sensor_core

    spec = TrialSpec(trial=0, object="box", seed=1, model="", exit_velocity=[0.0] * 3,
                     physics=RigPhysics(sensor="unrecorded"))  # fmt: skip
    with pytest.raises(SensorModelError, match="names sensor model 'unrecorded', this sensor is"):
        sensor_core(spec)
    assert sensor_core(msgspec.structs.replace(spec, physics=RigPhysics())) is not None
