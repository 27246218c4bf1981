"""Physics-based BioTac signal model: a ContactState of 22 substeps in, one raw frame out.

docs/design.md §6 (the relations live in skin.py, vibration.py, thermal.py). Per frame:
- Pdc: fluid pressure over normal force by `pdc_law`: P = F / A_eff with tanh saturation
  (skin reaching the core near 2 N), or the FE model's fluid pressure (params.py); through a
  first-order fluid lag; read at its word slot (substep 19) of the frame.
- Pac (22 samples, 2.2 kHz): the same lagged pressure at the Pac gain, plus the skin resonance
  excited by impacts, slip onsets, rubbing, stick-slip and incipient-slip micro-vibration, plus
  texture and motor tones, rest vibration and the arm-object wobble while sliding, through the
  10-1040 Hz AC coupling; plus noise.
- Electrodes: Hertz footprint shifted by the skin's shear (ContactState.skin_shear, the arm's
  skin state; inferred from the tangential force when absent), the skin dragged over the core
  by it (the finger's sides) and creeping on while the skin slides, ballooning with fluid
  pressure, impedance to counts; electrode i is read at substep i (SynTouch frame order:
  E1..E19, Pdc, Tac, Tdc).
- Tdc/Tac: the fluid cooling in contact, alike on every object over seconds, through the
  thermistor's lag (thermal.py).
Counts are rounded and clipped to 0..4095 (saturation). Nothing here sees a slip label.
"""

from __future__ import annotations

import math
import zlib

import numpy as np
from scipy import signal

from slipguard.constants import (
    ADC_MAX,
    ELECTRODE_NORMALS,
    FEATURE_SIZE,
    FRAME_DT,
    N_ELECTRODES,
    PAC_HZ,
    PAC_PER_FRAME,
    PHYSICS_DT,
    SUBSTEPS,
)
from slipguard.errors import UserError
from slipguard.messages import BioTacFrame, ContactState, Material
from slipguard.sensor import lti, skin
from slipguard.sensor.params import BioTacParams
from slipguard.sensor.thermal import Thermal
from slipguard.sensor.vibration import VibrationSources, sliding_share
from slipguard.skin_mechanics import fem_pdc_counts

__all__ = ["BioTacModel", "BioTacParams", "ContactError"]

K = SUBSTEPS
NE = N_ELECTRODES
PDC_SLOT = NE  # the Pdc word follows E19 in the frame (SynTouch biotac.h order)
# Normal draws per frame, laid out so that the tail adds onto the output vector: resonance,
# rest vibration, texture jitter, wobble (K each), then E (19), Pac (22), Pdc, Tdc, Tac noise,
# and the ambient random walk.
_TAIL_START = 4 * K
_N_DRAWS = _TAIL_START + NE + K + 3 + 1
_VECTORS = ("tangential_force", "point", "normal", "slip_velocity")
_SCALARS = ("normal_force", "motor_speed")
_ONES3 = np.ones(3)
# Inputs are clamped to bounds far beyond any real contact (where every channel is saturated
# anyway) so that absurd values cannot overflow the filter states: Fn, motor speed; and the
# components of Ft (N), point (m), normal, slip velocity (m/s).
_SCALAR_LIMIT = np.array([[1e4], [1e3]])
_VECTOR_LIMIT = np.array([1e4, 1.0, 1e3, 1e3])[:, None, None]


class ContactError(UserError, ValueError):
    """A ContactState the sensor model cannot turn into a frame (shape, sign, finiteness)."""


def _unit_gain(b: np.ndarray, a: np.ndarray, n: int = 4096) -> np.ndarray:
    """Scale b so that unit white noise in gives unit standard deviation out."""
    impulse = np.zeros(n)
    impulse[0] = 1.0
    h = signal.lfilter(b, a, impulse)
    return np.asarray(b) / np.sqrt(np.sum(h * h))


DEFAULT_PARAMS = BioTacParams()


class BioTacModel:
    """One simulated BioTac: per-sensor baselines from `seed`, explicit state across frames."""

    def __init__(
        self,
        seed: int,
        sensor_id: str = "biotac0",
        params: BioTacParams = DEFAULT_PARAMS,
        noise_seed: int | None = None,
    ) -> None:
        """`seed` (with `sensor_id`) makes the physical sensor: baselines, gains, noise levels.

        `noise_seed` optionally seeds the per-frame noise separately (the same sensor in many
        trials, each with its own noise); by default the noise also follows `seed`.
        """
        for name, value in (("seed", seed), ("noise_seed", noise_seed)):
            if value is None and name == "noise_seed":
                continue
            if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < 0:
                raise ValueError(f"BioTacModel {name} must be a non-negative int, got {value!r}")
        self.p = params
        self.sensor_id = sensor_id
        self.serial = f"SIM{int(seed):010d}"
        tag = zlib.crc32(sensor_id.encode())
        sensor_seq, noise_seq = np.random.SeedSequence([int(seed), tag]).spawn(2)
        if noise_seed is not None:
            noise_seq = np.random.SeedSequence([int(noise_seed), tag, 1])
        self._draw_sensor(np.random.default_rng(sensor_seq))
        self._rng = np.random.default_rng(noise_seq)  # all per-frame randomness
        self._build_filters()
        self._derive()
        self._thermal = Thermal(params)
        self._vib = VibrationSources(params, self._motor_phases)

    # --- construction -----------------------------------------------------------------------
    def _draw_sensor(self, rng: np.random.Generator) -> None:
        """This sensor's rest levels, gains and noise levels (spread as between real sensors)."""
        p = self.p
        e_rest = np.asarray(p.electrode_rest) + rng.normal(0.0, p.electrode_rest_spread, NE)
        self._e_rest = np.clip(e_rest, 1000.0, 4000.0)
        self._z_rest = skin.rest_impedance(self._e_rest)
        side = np.abs(ELECTRODE_NORMALS[:NE, 1]) ** p.balloon_side_exp  # the finger's sides
        shape = p.balloon_floor + (1.0 - p.balloon_floor) * side
        self._balloon = shape * np.maximum(1.0 + p.balloon_spread * rng.standard_normal(NE), 0.0)
        self._pdc_rest = rng.uniform(*p.pdc_rest_range)
        self._pdc_gain = p.pdc_gain_counts_per_n * (1.0 + p.pdc_gain_spread * rng.standard_normal())
        self._pac_centre = rng.uniform(*p.pac_centre_range)
        spread = 1.0 + p.pac_noise_spread * rng.standard_normal(2)
        self._pac_white, self._pac_coloured = p.pac_white_counts * spread[0], spread[1]
        self._tdc_rest = p.tdc_rest_mean + p.tdc_rest_spread * rng.standard_normal()
        self._tac_centre = rng.uniform(*p.tac_centre_range)
        self._motor_phases = rng.uniform(0.0, 2.0 * np.pi, len(p.motor_harmonics))
        self._rest_scalars = np.array([self._pdc_rest, self._tdc_rest, self._tac_centre])

    def _build_filters(self) -> None:
        """Fluid lag (Pdc path); Pac = AC coupling of (direct + resonance + rest vibration +
        sliding wobble)."""
        p = self.p
        fluid = np.exp(-PHYSICS_DT / p.fluid_tau_s)
        self._stage1 = lti.Lifted(lti.from_ba([1.0 - fluid], [1.0, -fluid]), K)  # Pdc path
        ac = lti.from_ba(*signal.butter(1, p.pac_band_hz, "bandpass", fs=PAC_HZ))
        b, a = signal.iirpeak(p.skin_res_hz, p.skin_res_q, fs=PAC_HZ)
        resonance = lti.from_ba(_unit_gain(b, a), a)
        b, a = signal.butter(2, p.pac_coloured_hz, fs=PAC_HZ)
        rest = lti.from_ba(_unit_gain(b, a) * (p.pac_coloured_counts * self._pac_coloured), a)
        b, a = signal.butter(p.slide_wobble_order, p.slide_wobble_hz, fs=PAC_HZ)
        wobble = lti.from_ba(_unit_gain(b, a), a)
        self._stage2 = lti.Lifted(lti.sum_into(ac, [lti.gain(), resonance, rest, wobble]), K)
        self._x1 = self._stage1.zero_state()
        self._x2 = self._stage2.zero_state()
        self._creep = np.zeros(NE)  # the skin's crept drag (closure, m)

    def _derive(self) -> None:
        """Per-frame constants and buffers (hoisted out of `frame` for speed)."""
        p = self.p
        self._pdc_map = self._pdc_law()
        self._pac_gain = p.pac_sign * p.pac_per_pdc
        self._balloon_rest = -p.balloon_m_per_count * self._balloon  # closure per Pdc count
        self._creep_keep = float(np.exp(-FRAME_DT / p.drag_creep_tau_s))
        self._creep_gain = p.drag_creep_per_s * p.drag_creep_tau_s
        area_1n = np.pi * float(skin.hertz_radius(1.0)) ** 2
        self._area_scale = np.pi / K / area_1n  # sum(a^2) -> mean area / area at 1 N
        self._out_offset = self.rest_levels  # rest levels of everything but the electrodes
        self._out_offset[:NE] = 0.0
        self._noise_scale = np.concatenate([
            np.ones(2 * K), np.full(K, p.texture_phase_jitter), np.ones(K),
            np.full(NE, p.electrode_noise_counts), np.full(K, self._pac_white),
            [p.pdc_noise_counts, p.tdc_noise_counts, p.tac_noise_counts, 1.0],
        ])  # fmt: skip
        self._stage2_in = np.zeros((4, K))  # rows: direct pressure, resonance, rest, wobble
        self._out = np.empty(FEATURE_SIZE)

    def _pdc_law(self):
        """Tared Pdc counts of the fluid pressure at normal force fn (N), by `pdc_law`: a tanh
        ceiling, or the FE model's pressure continued at its last slope (params.py)."""
        p = self.p
        if p.pdc_law == "tanh":
            slope = self._pdc_gain / p.pdc_sat_counts
            return lambda fn: np.tanh(fn * slope) * p.pdc_sat_counts
        scale = self._pdc_gain / p.pdc_gain_counts_per_n / p.pdc_pa_per_count  # counts per Pa
        return lambda fn: fem_pdc_counts(fn, scale)

    # --- public API -------------------------------------------------------------------------
    @property
    def rest_levels(self) -> np.ndarray:
        """(44,) this sensor's no-contact mean in x_t order [E(19), Pac(22), Pdc, Tdc, Tac]."""
        out = np.empty(FEATURE_SIZE)
        out[:NE] = self._e_rest
        out[NE : NE + PAC_PER_FRAME] = self._pac_centre
        out[-3:] = self._rest_scalars
        return out

    def frame(self, contact: ContactState) -> BioTacFrame:
        """Simulate one 10 ms frame from the contact of its 22 substeps (stateful)."""
        fn, motor, ft, point, normal, slip_v = _arrays(contact, self.p.force_eps_n)
        shear = _shear(contact, fn) if ft is not None else None
        touching = bool(fn.max() > 0.0)
        mat = _checked_material(contact.material) if touching else None
        noise = self._rng.standard_normal(_N_DRAWS) * self._noise_scale
        uni = self._rng.random((2, K))
        static = self._pdc_map(fn)  # fluid pressure, tared Pdc counts
        lagged, self._x1 = self._stage1.run(self._x1, static)
        p_fluid = lagged[0]  # Pdc counts above rest, after the fluid lag
        s2 = self._stage2_in  # rows: direct pressure, resonance input, rest vibration, wobble
        s2[0] = p_fluid * self._pac_gain
        s2[2] = noise[K : 2 * K]
        if touching:
            closure, temps = self._touch(fn, ft, point, normal, slip_v, shear, mat, p_fluid,
                                         noise, uni)  # fmt: skip
        else:
            s2[1] = self._vib.release()
            s2[3] = 0.0
            closure = p_fluid[:NE] * self._balloon_rest
            self._creep *= self._creep_keep  # released, the crept skin relaxes back
            temps = self._thermal.step(0.0, 0.0, 0.0, 0.0, noise[-1])
        if motor.any():  # arm moving (at rest there is no motor vibration)
            s2[0] += self._vib.motor(motor)
        pac, self._x2 = self._stage2.run(self._x2, s2)

        out = self._out
        out[:NE] = skin.electrode_counts(self._z_rest, closure, self.p)
        out[NE : NE + K] = pac[0]
        out[NE + K :] = (p_fluid[PDC_SLOT], *temps)
        out += self._out_offset
        out += noise[_TAIL_START:-1]
        return self._message(contact, out)

    def _touch(self, fn: np.ndarray, ft: np.ndarray, point: np.ndarray, normal: np.ndarray,
               slip_v: np.ndarray, shear: np.ndarray | None, mat: Material, p_fluid: np.ndarray,
               noise: np.ndarray, uni: np.ndarray
               ) -> tuple[np.ndarray, tuple[float, float]]:  # fmt: skip
        """Contact frame: vibration sources into stage-2 inputs; electrode closure; heat flow."""
        p, vib, s2 = self.p, self._vib, self._stage2_in
        mu, wavelength = mat.friction, mat.texture_wavelength_m
        speed = np.sqrt((slip_v * slip_v) @ _ONES3)
        mean_speed = float(speed.sum()) / K
        noise_env, tex_env = vib.envelopes(
            float(fn.sum()) / K, ft.sum(axis=0) / K, mean_speed, mu, mat.roughness, wavelength
        )
        s2[1] = vib.excitation(fn, speed, noise_env, mu, noise[:K], uni)
        s2[0] += vib.texture(speed, wavelength, tex_env, noise[2 * K : 3 * K])
        s2[3] = vib.wobble(float(p_fluid.sum()) / K, mean_speed, noise[3 * K : _TAIL_START])
        a = skin.hertz_radius(fn)
        e_fn = fn[:NE]  # electrode i is read at substep i
        shift = skin.shear_shift(ft[:NE], e_fn, mu) if shear is None else shear[:NE]
        nrm = _unit_normals(normal[:NE], e_fn)
        closure = skin.gap_closure(point[:NE], nrm, a[:NE], shift, p_fluid[:NE], self._balloon, p)
        drag = skin.skin_drag(point[:NE], shift, p_fluid[:NE], p)
        closure += self._drag(drag, sliding_share(mean_speed, p))
        area = float((a * a).sum()) * self._area_scale
        temps = self._thermal.step(area, mat.effusivity, mean_speed, float(a.max()), noise[-1])
        return closure, temps

    def _drag(self, elastic: np.ndarray, moving: float) -> np.ndarray:
        """The skin's drag with its creep while the skin slides (`moving` 0..1, the texture's
        speed ramp): a first-order lag of the elastic drag (time constant drag_creep_tau_s)
        added at drag_creep_per_s x tau, so that through a steady slide it grows by
        drag_creep_per_s of the elastic part per second at first (params.py). A stuck skin
        keeps what it crept; out of contact the creep relaxes."""
        rate = (1.0 - self._creep_keep) * moving
        self._creep += rate * (elastic - self._creep)
        return elastic + self._creep_gain * self._creep

    def _message(self, contact: ContactState, out: np.ndarray) -> BioTacFrame:
        """Round and clip to 12-bit counts (ADC saturation) and wrap as a BioTacFrame."""
        counts = np.minimum(np.maximum(np.rint(out), 0.0), ADC_MAX).astype(np.int64).tolist()
        return BioTacFrame(
            seq=contact.seq,
            stamp_ns=contact.stamp_ns,
            sensor_id=self.sensor_id,
            serial=self.serial,
            electrodes=counts[:NE],
            pac=counts[NE : NE + K],
            pdc=counts[-3],
            tdc=counts[-2],
            tac=counts[-1],
        )


def _checked_material(mat: Material | None) -> Material:
    """The touched material; contact without one, or non-physical values, is an error."""
    if mat is None:
        raise ContactError("ContactState has normal force but no material")
    if not (
        mat.texture_wavelength_m > 0.0 and min(mat.friction, mat.roughness, mat.effusivity) >= 0.0
    ):
        raise ContactError(f"Material {mat.name!r} has a non-physical property")
    return mat


def _arrays(c: ContactState, eps: float) -> tuple[np.ndarray, ...]:
    """ContactState lists as float arrays (fn, motor, Ft, point, normal, slip velocity).

    Checked for shape, finiteness and sign. Substeps with fn <= eps count as no contact (their
    Fn, Ft and slip velocity are zeroed); without any contact the vector fields are not
    converted (they are unused) and None is returned for them.
    """
    try:
        sc = np.array([c.normal_force, c.motor_speed], dtype=float)
        lengths_ok = all(len(getattr(c, n)) == K for n in _VECTORS)
    except (TypeError, ValueError):
        sc, lengths_ok = None, False
    if sc is None or sc.shape != (2, K) or not lengths_ok:
        raise ContactError(_shape_problem(c))
    if not math.isfinite(float(sc.sum())) and not np.isfinite(sc).all():
        raise ContactError("ContactState holds a non-finite number")
    if sc.min() < 0.0:
        name = "normal_force" if sc[0].min() < 0.0 else "motor_speed"
        raise ContactError(f"ContactState.{name} is negative")
    sc = np.minimum(sc, _SCALAR_LIMIT)
    fn = sc[0]
    on = fn > eps
    if not on.any():
        return np.zeros(K), sc[1], None, None, None, None
    try:
        vec = np.array([c.tangential_force, c.point, c.normal, c.slip_velocity], dtype=float)
    except (TypeError, ValueError):
        vec = None
    if vec is None or vec.shape != (4, K, 3):
        raise ContactError(_shape_problem(c))
    if not math.isfinite(float(vec.sum())) and not np.isfinite(vec).all():
        raise ContactError("ContactState holds a non-finite number")
    ft, point, normal, slip_v = np.minimum(np.maximum(vec, -_VECTOR_LIMIT), _VECTOR_LIMIT)
    if on.all():
        return fn, sc[1], ft, point, normal, slip_v
    mask = on * 1.0
    return fn * mask, sc[1], ft * mask[:, None], point, normal, slip_v * mask[:, None]


_SHEAR_LIMIT = 0.01  # m: a skin sheared further than its own size is clamped (no overflow)


def _shear(c: ContactState, fn: np.ndarray) -> np.ndarray | None:
    """The skin's elastic shear (K, 3) from the ContactState, zero where there is no contact;
    None when the producer gave none (the electrodes then infer it from the force)."""
    if c.skin_shear is None:
        return None
    try:
        shear = np.array(c.skin_shear, dtype=float)
    except (TypeError, ValueError):
        shear = None
    if shear is None or shear.shape != (K, 3):
        raise ContactError(f"ContactState.skin_shear has shape {np.shape(c.skin_shear)}, "
                           f"expected {(K, 3)}")  # fmt: skip
    if not np.isfinite(shear).all():
        raise ContactError("ContactState holds a non-finite number")
    return np.clip(shear, -_SHEAR_LIMIT, _SHEAR_LIMIT) * (fn > 0.0)[:, None]


def _unit_normals(normal: np.ndarray, fn: np.ndarray) -> np.ndarray:
    """Normalised contact normals; a zero normal where there is force is an error."""
    length = np.sqrt((normal * normal) @ _ONES3)
    if (length < 1e-6).any() and (fn[length < 1e-6] > 0.0).any():
        raise ContactError("ContactState.normal is zero at a substep with normal force")
    return normal * (1.0 / np.maximum(length, 1e-9))[:, None]


def _shape_problem(c: ContactState) -> str:
    """One line naming the first ContactState field of the wrong shape or type."""
    for name, shape in [(n, (K,)) for n in _SCALARS] + [(n, (K, 3)) for n in _VECTORS]:
        try:
            got = np.asarray(getattr(c, name), dtype=float).shape
        except (TypeError, ValueError) as err:
            return f"ContactState.{name} is not a numeric array: {err}"
        if got != shape:
            return f"ContactState.{name} has shape {got}, expected {shape}"
    return "ContactState arrays have inconsistent shapes"
