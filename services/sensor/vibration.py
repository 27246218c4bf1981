"""Sources of the Pac vibration at 2.2 kHz, from the contact state and the fluid pressure
(docs/design.md §6).

Three kinds of output: excitations of the skin/fluid resonance (impacts dFn/dt, slip onsets,
stick-slip releases, rubbing while sliding, incipient-slip micro-vibration of the Cattaneo-Mindlin
annulus), direct pressure tones (texture at f = speed / wavelength, motor harmonics), and the
input of the arm-object system's low-frequency pressure fluctuation while sliding (the wobble).

Carriers are per substep (impacts, onsets, stick-slip events, noise, tone phases). Amplitude
envelopes follow the mechanics, which is slow next to 2.2 kHz: they are computed from the
frame-mean contact state and ramped linearly across the frame from the previous frame's value.
Phases, envelopes and the previous substep's values are explicit state carried between frames.
"""

from __future__ import annotations

import math

import numpy as np

from slipguard.constants import FRAME_DT, PHYSICS_DT, SUBSTEPS
from slipguard.sensor.params import BioTacParams
from slipguard.sensor.skin import friction_use, slip_annulus_fraction

_TWO_PI = 2.0 * np.pi
_ALIAS_HZ = 900.0  # texture tones fade out above the Pac band (no aliasing past 1.1 kHz)
_RAMP = np.arange(1, SUBSTEPS + 1) / SUBSTEPS  # envelope interpolation weights


def sliding_share(speed: float, p: BioTacParams) -> float:
    """How far the skin slides, 0..1: its mean slip speed (m/s) ramped in over
    texture_speed_onset (0.91 at 1 cm/s); gates the sliding sources and the skin's creep."""
    return speed / (speed + p.texture_speed_onset)


class VibrationSources:
    """Stateful generator of one frame's resonance excitation, direct tones and wobble input."""

    def __init__(self, p: BioTacParams, motor_phases: np.ndarray) -> None:
        self.p = p
        self.motor_phases = motor_phases  # per-harmonic phase offsets of this arm/sensor
        self.harm = np.arange(1, len(p.motor_harmonics) + 1, dtype=float)
        self.harm_w = np.asarray(p.motor_harmonics, dtype=float)
        self._steps = np.arange(1, SUBSTEPS + 1)[:, None] * self.harm  # (K, H) phase steps
        self._impact = np.zeros(SUBSTEPS)
        self.reset()

    def reset(self) -> None:
        """Rest state: no previous force, speed, envelope or phase."""
        self.fn_prev = 0.0  # last substep of the previous frame
        self.speed_prev = 0.0
        self.ft_mean_prev = (0.0, 0.0, 0.0)
        self.noise_env = 0.0  # previous frame's envelopes (counts)
        self.tex_env = 0.0
        self.wobble_env = 0.0
        self.tex_phase = 0.0
        self.motor_phase = 0.0

    def envelopes(self, fn: float, ft: np.ndarray, speed: float, mu: float, roughness: float,
                  wavelength: float) -> tuple[float, float]:  # fmt: skip
        """(broadband noise std, texture amplitude) of a frame from its mean contact state.

        fn: mean normal force (N); ft: (3,) mean tangential force; speed: mean slip speed (m/s).
        """
        p = self.p
        fx, fy, fz = ft.tolist()
        px, py, pz = self.ft_mean_prev
        self.ft_mean_prev = (fx, fy, fz)
        if fn <= 0.0:
            return 0.0, 0.0
        rate = math.hypot(fx - px, fy - py, fz - pz) / FRAME_DT  # frame-mean dFt/dt
        r = friction_use(math.hypot(fx, fy, fz), fn, mu)
        root_fn = math.sqrt(fn)
        # Incipient slip: micro-vibration grows with the annulus while the load changes (dFt/dt).
        loading = min(rate / p.micro_rate_ref_n_per_s, p.micro_rate_cap)
        micro = p.micro_gain_counts * slip_annulus_fraction(r) * root_fn * loading
        # Sliding: amplitudes grow with speed (ramping in over texture_speed_onset).
        moving = sliding_share(speed, p) * (speed / p.texture_speed_ref) ** p.texture_speed_exp
        rub = p.rub_gain_counts * (p.rub_smooth_floor + roughness) * root_fn * moving
        tex = p.texture_gain_counts * roughness * fn**p.texture_force_exp * moving
        alias = min(speed / wavelength / _ALIAS_HZ, 100.0) ** 8
        return math.hypot(micro, rub), tex / (1.0 + alias)

    def wobble(self, pdc: float, speed: float, z: np.ndarray) -> np.ndarray:
        """Input (K,) of the wobble's low-pass: white noise `z` (K,) at the frame's level, which
        follows the mean tared Pdc `pdc` while the skin slides at mean `speed` (m/s) and is
        ramped across the frame from the previous one's."""
        p = self.p
        load = max(pdc, 0.0) / p.slide_wobble_pdc_ref
        env = p.slide_wobble_counts * load**p.slide_wobble_pdc_exp * sliding_share(speed, p)
        out = (self.wobble_env + (env - self.wobble_env) * _RAMP) * z
        self.wobble_env = env
        return out

    def excitation(self, fn: np.ndarray, speed: np.ndarray, noise_env: float, mu: float,
                   z: np.ndarray, u: np.ndarray) -> np.ndarray:  # fmt: skip
        """Input of the skin resonance (K,): impacts, slip onsets, stick-slip, broadband noise.

        fn, speed: (K,) normal force (0 out of contact) and slip speed; z: (K,) standard normal;
        u: (2, K) uniform draws.
        """
        p = self.p
        d_fn = self._impact
        d_fn[0] = fn[0] - self.fn_prev
        np.subtract(fn[1:], fn[:-1], out=d_fn[1:])
        out = d_fn * p.impact_gain_counts_per_n  # dFn per substep: impacts and releases
        d_sp = np.maximum(speed[1:] - speed[:-1], 0.0)
        out[1:] += d_sp * fn[1:] * p.slip_onset_gain  # the skin snapping loose
        out[0] += max(float(speed[0]) - self.speed_prev, 0.0) * float(fn[0]) * p.slip_onset_gain
        # Stick-slip: release events every ~stickslip_length_m of sliding, size ~ mu Fn.
        events = u[0] < -np.expm1(speed * (-PHYSICS_DT / p.stickslip_length_m))
        out += events * (0.5 + u[1]) * fn * (p.stickslip_gain_counts * mu)
        out += (self.noise_env + (noise_env - self.noise_env) * _RAMP) * z
        self.noise_env = noise_env
        self.fn_prev, self.speed_prev = float(fn[-1]), float(speed[-1])
        return out

    def release(self) -> np.ndarray:
        """Excitation of a frame without contact: only the release step of Fn can remain."""
        out = np.zeros(SUBSTEPS)
        out[0] = -self.p.impact_gain_counts_per_n * self.fn_prev
        self.fn_prev = self.speed_prev = self.noise_env = self.tex_env = self.wobble_env = 0.0
        self.ft_mean_prev = (0.0, 0.0, 0.0)
        return out

    def texture(self, speed: np.ndarray, wavelength: float, tex_env: float,
                jitter: np.ndarray) -> np.ndarray:  # fmt: skip
        """Texture tone (K,) at f = speed / wavelength, non-sinusoidal, slightly irregular.

        jitter: (K,) phase noise (rad per substep); tex_env from `envelopes`.
        """
        step = speed * (_TWO_PI * PHYSICS_DT / wavelength) + jitter
        phase = step.cumsum()
        phase += self.tex_phase
        self.tex_phase = float(phase[-1] % _TWO_PI)
        amp = (tex_env - self.tex_env) * _RAMP
        amp += self.tex_env
        self.tex_env = tex_env
        return amp * (np.sin(phase) + self.p.texture_h2 * np.sin(phase * 2.0 + 1.0))

    def motor(self, w: np.ndarray) -> np.ndarray:
        """Motor/gear vibration (K,): harmonics of a speed-dependent fundamental (paper §4.1).

        w: (K,) joint-speed norm (rad/s); frequency and amplitude follow its frame mean (the
        arm's speed changes slowly next to 2.2 kHz), the phase runs on across frames.
        """
        p = self.p
        w_mean = float(w.sum()) / SUBSTEPS
        f1 = min(p.motor_f0_hz + p.motor_hz_per_rad_s * w_mean, p.motor_f_max_hz)
        inc = _TWO_PI * PHYSICS_DT * f1
        phases = self._steps * inc + self._harm_phase(self.motor_phase)
        self.motor_phase = (self.motor_phase + SUBSTEPS * inc) % _TWO_PI
        amp = p.motor_gain_counts * -math.expm1(-w_mean / p.motor_speed_ref)
        return np.sin(phases) @ (self.harm_w * amp)

    def _harm_phase(self, phase: float) -> np.ndarray:
        """Phase of each harmonic at substep 0 of the frame, before its own offset."""
        return self.harm * phase + self.motor_phases
