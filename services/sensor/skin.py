"""Skin mechanics of the BioTac: Hertz footprint, friction use, and electrode impedances.

Relations (docs/design.md §6):
- Hertz: contact radius a = (3 F R / 4 E*)^(1/3), indentation delta = a^2 / R
  (slipguard.skin_mechanics, shared with the arm's skin friction).
- Coulomb friction use r = |Ft| / (mu Fn); Cattaneo-Mindlin stick radius c = a (1 - r)^(1/3),
  so the slipping annulus covers 1 - (c/a)^2 = 1 - (1 - r)^(2/3) of the contact area.
- Shear: the core moves against the skin held by friction, so the loaded region shifts toward
  the leading side by the skin's shear: the arm's own skin state when the ContactState carries
  it (skin_shear), else inferred as the Cattaneo-Mindlin delta(|Ft|), at most the stick
  travel delta_max once it slides (the law the arm's skin friction follows).
- Electrode impedance grows as the skin closes the fluid gap over it: Z = Z0 g0 / (g0 - d)
  (a thinner conducting layer), and the reading is E = 4095 / (1 + Z / 10 kOhm) (manual).
"""

from __future__ import annotations

import numpy as np

from slipguard.constants import ADC_MAX, ELECTRODE_NORMALS, ELECTRODE_POSITIONS_MM, TIP_RADIUS_M
from slipguard.sensor.params import BioTacParams
from slipguard.skin_mechanics import hertz_radius, shear_deflection

ELECTRODE_POSITIONS_M = ELECTRODE_POSITIONS_MM * 1e-3
_INWARD = -ELECTRODE_NORMALS  # a contact normal (into the skin) aligned with these loads
_ONES3 = np.ones(3)
_GAP_CLOSE_MAX = 0.97  # the skin cannot pass through the electrode: d < 0.97 g0
_TINY = 1e-12


__all__ = [
    "hertz_radius", "friction_use", "slip_annulus_fraction", "shear_shift", "gap_closure",
    "skin_drag", "electrode_counts", "rest_impedance",
]  # fmt: skip


def friction_use(ft_mag: float, fn: float, mu: float) -> float:
    """Coulomb friction use r = |Ft| / (mu Fn) in [0, 1]; 1 where shear meets no capacity."""
    cap = mu * fn
    if cap > 0.0:
        return min(ft_mag / cap, 1.0)
    return 1.0 if ft_mag > 0.0 else 0.0


def slip_annulus_fraction(r: float) -> float:
    """Share of the contact area slipping under Cattaneo-Mindlin partial slip: 1 - (c/a)^2."""
    return 1.0 - (1.0 - min(max(r, 0.0), 1.0)) ** (2.0 / 3.0)


def shear_shift(ft: np.ndarray, fn: np.ndarray, mu: float) -> np.ndarray:
    """Shift (m) of the loaded skin region toward the leading side (opposite Ft), (K, 3):
    the Cattaneo-Mindlin shear of the skin under |Ft| (skin_mechanics.shear_deflection).

    ft is the tangential force of the object on the skin (ContactState: tangential part).
    """
    mag = np.sqrt((ft * ft) @ _ONES3)
    return ft * (shear_deflection(mag, fn, mu) * -1.0 / np.maximum(mag, _TINY))[:, None]


def gap_closure(
    point: np.ndarray,
    normal: np.ndarray,
    a: np.ndarray,
    shift: np.ndarray,
    p_fluid: np.ndarray,
    balloon: np.ndarray,
    p: BioTacParams,
) -> np.ndarray:
    """Closure d (m) of the fluid gap over each electrode; row i is electrode i at its sample.

    Three parts: the Hertz indentation a^2/R spread through skin and fluid (Gaussian in the
    distance from the electrode to the shifted contact centre, times the alignment of the
    electrode normal with the contact normal); a shear dipole under the contact (leading side
    closes, trailing side opens); and the skin ballooning outward with fluid pressure
    (negative closure). The skin's drag over the core (`skin_drag`) comes on top.
    """
    a2 = a * a
    align = np.maximum((_INWARD * normal) @ _ONES3, 0.0)  # unit normals: align <= 1
    rel = ELECTRODE_POSITIONS_M - point
    off = rel - shift
    spread = (off * off) @ _ONES3 / (a2 + p.electrode_kernel_m**2)
    press = np.exp(spread * -0.5) * a2 * (p.compress_gain / TIP_RADIUS_M)
    lead = (rel * shift) @ _ONES3  # > 0 on the leading side
    dip = np.exp((rel * rel) @ _ONES3 * (-0.5 / p.dipole_kernel_m**2))
    dip *= lead * (p.dipole_gain / p.dipole_kernel_m)
    press += dip
    press *= align
    return press - p_fluid * balloon * p.balloon_m_per_count


def skin_drag(point: np.ndarray, shift: np.ndarray, p_fluid: np.ndarray, p: BioTacParams
              ) -> np.ndarray:  # fmt: skip
    """Closure d (m) from the skin dragged over the core by the shear (row i: electrode i):
    the gap closes over every electrode whose normal points along the shift and opens where it
    points against it, fading with its distance from the contact (the finger's sides by the
    tip) and growing with the load below the Penn load (params.py `drag_*`); its instantaneous
    (elastic) part, which the sensor's creep follows (biotac.py)."""
    rel = ELECTRODE_POSITIONS_M - point
    drag = (ELECTRODE_NORMALS * shift) @ _ONES3 * p.drag_gain
    drag *= np.exp(np.sqrt((rel * rel) @ _ONES3) * (-1.0 / p.drag_length_m))
    drag *= np.clip(p_fluid * (1.0 / p.drag_pdc_ref), 0.0, 1.0) ** p.drag_pdc_exp
    return drag


def electrode_counts(z_rest: np.ndarray, closure: np.ndarray, p: BioTacParams) -> np.ndarray:
    """E = 4095 / (1 + Z/10k) with Z = Z0 g0 / (g0 - d); z_rest = Z0 / 10 kOhm (manual)."""
    g0 = p.electrode_gap_m
    d = np.minimum(closure, _GAP_CLOSE_MAX * g0)
    return ADC_MAX / (1.0 + z_rest * g0 / (g0 - d))


def rest_impedance(levels: np.ndarray) -> np.ndarray:
    """Z0 / 10 kOhm of electrodes reading `levels` counts at rest: Z = (4095/E - 1) 10 kOhm."""
    return ADC_MAX / np.asarray(levels, dtype=float) - 1.0
