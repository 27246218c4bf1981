"""The BioTac skin's contact mechanics, shared by the arm (skin friction) and the sensor
(electrode footprint), so that both see the same skin.

Material: the skin-and-fluid layer of NVlabs/biotac_sim (Narang et al., ICRA 2021, the FE
model fitted to measured BioTac deformations): E = 1.55 MPa, nu = 0.316, over a rigid core;
the fingertip is a sphere of TIP_RADIUS_M on a rigid flat object.

- Hertz (Johnson, Contact Mechanics 1985, §4.2): contact radius a = (3 F R / 4 E*)^(1/3) and
  the fingertip's force-indentation law F = (4/3) E* R^(1/2) delta^(3/2): soft at first contact
  and stiffening as the footprint grows (secant stiffness F / delta ~1.6 kN/m at 0.1 N, ~3.3 at
  1 N, ~4.8 at 3 N). The arm's tip follows it with `physics.tip_law = "hertz"` (World sets
  pybullet's contactStiffness to the tip law's secant at the current force every physics
  step). Not modelled:
  the stiffening once the skin bottoms out on the core (the pad's skin-and-fluid layer is
  ~2.95 mm thick in the NVlabs mesh; Hertz puts that depth at ~30 N, beyond the rig's
  forces), nor the thin-layer correction as the footprint a grows toward that thickness
  (a = 2.5 mm at 5 N), for want of a source reachable here.
- Cattaneo-Mindlin (Johnson §7.2, eq. 7.42, rigid counter-surface): under a tangential
  load Q the skin shears by delta(Q) = delta_max [1 - (1 - Q / (mu F))^(2/3)] while an
  annulus of partial slip grows inward from the edge; at Q = mu F the stick zone is gone and
  the skin slides (gross slip). delta_max = 3 mu F (2 - nu) / (16 G a) is the whole stick
  phase's travel: ~0.1 mm at 0.3 N and ~0.2 mm at 1 N for mu 0.6. The initial tangential
  stiffness is 8 G a / (2 - nu).
- The FE BioTac (BIOTAC_FEM_TIP, `physics.tip_law = "biotac-fem"`, the default since issue 12;
  stores older than the key ran on Hertz, messages.LEGACY_PHYSICS): force-indentation points
  of a COMSOL model with its fluid layer, 6-9x softer than Hertz at the same depth (source at
  BIOTAC_FEM_DEPTH_MM). Only the arm's normal contact follows it: the footprint a (the
  electrodes) and the Mindlin stick travel stay Hertz's under either law. Past the source's
  1.5 mm the law is extrapolated, and at the plane's pinning forces (3x the hold force) it
  reaches 3-5 mm, past the 2.95 mm layer, where the core would stiffen it (not modelled).
The elastic (virgin-curve) law is used both ways; Mindlin-Deresiewicz unloading hysteresis
is left out.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from slipguard.constants import PDC_PA_PER_COUNT, TIP_RADIUS_M

SKIN_YOUNG_PA = 1.55e6  # NVlabs/biotac_sim sim_biotac.py: elastic modulus 1.55223093e6 Pa
SKIN_POISSON = 0.316  # ditto: Poisson's ratio 0.316454280
SKIN_E_EFFECTIVE_PA = SKIN_YOUNG_PA / (1.0 - SKIN_POISSON**2)  # E* against a rigid flat
SKIN_SHEAR_PA = SKIN_YOUNG_PA / (2.0 * (1.0 + SKIN_POISSON))  # G
_MINDLIN = 3.0 * (2.0 - SKIN_POISSON) / (16.0 * SKIN_SHEAR_PA)
_A3_PER_N = 3.0 * TIP_RADIUS_M / (4.0 * SKIN_E_EFFECTIVE_PA)  # Hertz: a^3 per newton
_HERTZ = 4.0 / 3.0 * SKIN_E_EFFECTIVE_PA * math.sqrt(TIP_RADIUS_M)  # F = _HERTZ delta^1.5
TIP_FORCE_FLOOR_N = 0.01  # below this the secant stiffness is held (first touch, no contact)


@dataclass(frozen=True)
class TipLaw:
    """A fingertip's force-indentation law F(delta): a power law through each pair of
    neighbouring points (log-log linear), and each end point's exponent beyond the points."""

    name: str
    depth_m: tuple[float, ...]  # increasing
    force_n: tuple[float, ...]  # increasing
    low_exponent: float  # F ~ delta^n below the first point
    high_exponent: float  # and above the last

    def __post_init__(self) -> None:
        points = np.asarray([self.depth_m, self.force_n], dtype=float)
        if (points.ndim != 2 or points.shape[1] < 1 or not np.all(points > 0)
                or np.any(np.diff(points, axis=1) <= 0)
                or not (self.low_exponent > 0 and self.high_exponent > 0)):  # fmt: skip
            raise ValueError(f"tip law {self.name}: points must be positive and increasing in "
                             "depth and force, the end exponents positive")  # fmt: skip
        d, f = np.log(points)
        slopes = np.diff(f) / np.diff(d) if len(d) > 1 else np.empty(0)
        object.__setattr__(
            self, "_log", (d, f, np.r_[self.low_exponent, slopes, self.high_exponent])
        )

    def _segment(self, x: np.ndarray, knots: np.ndarray) -> np.ndarray:
        return np.searchsorted(knots, x, side="right")  # 0: below the first point

    def force(self, delta: np.ndarray | float) -> np.ndarray:
        """Normal force (N) at indentation delta (m) into a rigid flat."""
        d, f, n = self._log
        x = np.log(np.maximum(np.asarray(delta, dtype=float), 1e-12))
        i = self._segment(x, d)
        anchor = np.clip(i - 1, 0, len(d) - 1)
        return np.where(np.asarray(delta) > 0.0, np.exp(f[anchor] + n[i] * (x - d[anchor])), 0.0)

    def indentation(self, fn: np.ndarray | float) -> np.ndarray:
        """Indentation (m) under normal force fn (N): the inverse of `force`."""
        d, f, n = self._log
        y = np.log(np.maximum(np.asarray(fn, dtype=float), 1e-300))
        i = self._segment(y, f)
        anchor = np.clip(i - 1, 0, len(f) - 1)
        return np.where(np.asarray(fn) > 0.0, np.exp(d[anchor] + (y - f[anchor]) / n[i]), 0.0)

    def secant(self, fn: float) -> float:
        """F / delta (N/m) at force fn, held below TIP_FORCE_FLOOR_N: the contactStiffness that
        makes pybullet's linear contact carry fn at the law's depth."""
        fn = max(fn, TIP_FORCE_FLOOR_N)
        return fn / float(self.indentation(fn))

    def tangent(self, fn: float) -> float:
        """dF / d delta (N/m) at force fn: the local exponent times the secant."""
        fn = max(fn, TIP_FORCE_FLOOR_N)
        d, f, n = self._log
        return float(n[self._segment(np.log(fn), f)]) * self.secant(fn)


@dataclass(frozen=True)
class PowerLawTip:
    """F = coefficient delta^exponent, in closed form (TipLaw's interface): Hertz's tip."""

    name: str
    coefficient: float  # N / m^exponent
    exponent: float

    def force(self, delta: np.ndarray | float) -> np.ndarray:
        """Normal force (N) at indentation delta (m) into a rigid flat."""
        return self.coefficient * np.maximum(np.asarray(delta, dtype=float), 0.0) ** self.exponent

    def indentation(self, fn: np.ndarray | float) -> np.ndarray:
        """Indentation (m) under normal force fn (N): the inverse of `force`."""
        fn = np.maximum(np.asarray(fn, dtype=float), 0.0)
        return (fn / self.coefficient) ** (1.0 / self.exponent)

    def secant(self, fn: float) -> float:
        """F / delta (N/m) at force fn, held below TIP_FORCE_FLOOR_N."""
        n = self.exponent
        return self.coefficient ** (1.0 / n) * max(fn, TIP_FORCE_FLOOR_N) ** ((n - 1.0) / n)

    def tangent(self, fn: float) -> float:
        """dF / d delta (N/m) at force fn: the exponent times the secant."""
        return self.exponent * self.secant(fn)


# bsadr/biotac on GitHub, comsol/results/001/forces_001.csv (commit cb1f339, "force results
# added"): a COMSOL finite-element model of the BioTac SP (Mooney-Rivlin skin, Shore A 35,
# c10 = 0.1203 and c01 = 0.0305 MPa, over its fluid at 1,750 Pa and the rigid core) pressed by a
# flat indenter along the pad's normal in 0.1 mm steps from first contact (z0 = -10.35 mm,
# comsol/results/001/config.csv); the force is the contact's normal traction integrated
# (comsol/model/biotac.m). A student model, not checked here against a measured sensor; it
# covers 1.5 mm. Beyond, the law keeps the exponent of a least-squares fit to its last five
# points; below 0.1 mm, that of its first step.
BIOTAC_FEM_DEPTH_MM = tuple(round(0.1 * k, 1) for k in range(1, 16))
BIOTAC_FEM_FORCE_N = (0.0334, 0.0783, 0.1298, 0.1879, 0.2534, 0.3270, 0.4092, 0.5008, 0.6037,
                      0.7185, 0.8470, 0.9916, 1.1529, 1.3354, 1.5395)  # fmt: skip


def _fem_law() -> TipLaw:
    d, f = np.log(BIOTAC_FEM_DEPTH_MM), np.log(BIOTAC_FEM_FORCE_N)
    low = float((f[1] - f[0]) / (d[1] - d[0]))
    high = float(np.polyfit(d[-5:], f[-5:], 1)[0])
    depth_m = tuple(1e-3 * x for x in BIOTAC_FEM_DEPTH_MM)
    return TipLaw("biotac-fem", depth_m, BIOTAC_FEM_FORCE_N, low, high)


# The same COMSOL run's fluid pressure above its fill (the Lagrange multiplier of the enclosed
# volume, comsol/model/biotac.m "ge1") at each depth of BIOTAC_FEM_DEPTH_MM: bsadr/biotac,
# comsol/outputs/"a-35-fine mesh-noraml-dir-pressure.png" (commit 744826d, "modeling images for
# report"), digitized from its gridlines. Its sibling force plot, read the same way, matches
# forces_001.csv within 0.01 N. From 11,763 Pa at first contact the pressure rises
# 3.0-4.1 kPa per N of contact force, with no sign of saturation up to the source's 1.54 N.
BIOTAC_FEM_FLUID_PA = (100.0, 250.0, 429.0, 641.0, 886.0, 1178.0, 1510.0, 1893.0, 2330.0,
                       2821.0, 3370.0, 3990.0, 4689.0, 5476.0, 6300.0)  # fmt: skip
# The sensor's Pdc map (physics.pdc_law): "biotac-fem", the fluid pressure above (the default:
# the Penn squeezes reach +526 counts, past the tanh ceiling), or "tanh", 170 counts/N with a
# tanh ceiling at 450 counts (services/sensor/params.py), the rig of stores made before.
PDC_LAWS = ("tanh", "biotac-fem")
DEFAULT_PDC_LAW = "biotac-fem"
_FEM_FORCE = np.array((0.0, *BIOTAC_FEM_FORCE_N))
_FEM_PA = np.array((0.0, *BIOTAC_FEM_FLUID_PA))
_FEM_PA_PER_N = (_FEM_PA[-1] - _FEM_PA[-2]) / (_FEM_FORCE[-1] - _FEM_FORCE[-2])  # past 1.54 N


def fem_pdc_counts(fn: np.ndarray | float, counts_per_pa: float = 1 / PDC_PA_PER_COUNT):
    """Tared Pdc counts of the FE model's fluid pressure at normal force fn (N), continued past
    the source's 1.54 N at its last slope (pdc_law "biotac-fem")."""
    fn = np.asarray(fn, dtype=float)
    pa = np.interp(fn, _FEM_FORCE, _FEM_PA) + _FEM_PA_PER_N * np.maximum(fn - _FEM_FORCE[-1], 0)
    return counts_per_pa * pa


def fem_pdc_stiffness(pdc: float) -> float:
    """d Pdc / d indentation (counts per m) of the nominal FE BioTac (its tip law and its Pdc
    map) at tared Pdc `pdc`: the gain from the finger's motion along the normal to Pdc that
    the surveying loop closes around (controller/survey.py). 66 counts/mm at 20 counts, 147 at
    80, 234 at the FE table's end (173 counts), beyond it the tip law's and the map's end slopes
    (220 just past it, 511 at 1,000); below the tip law's force floor (0.01 N, 3 counts) flat."""
    pa = max(float(pdc), 0.0) * PDC_PA_PER_COUNT
    if pa <= _FEM_PA[-1]:
        fn = float(np.interp(pa, _FEM_PA, _FEM_FORCE))
        k = min(int(np.searchsorted(_FEM_PA, pa, side="right")), len(_FEM_PA) - 1)
        pa_per_n = (_FEM_PA[k] - _FEM_PA[k - 1]) / (_FEM_FORCE[k] - _FEM_FORCE[k - 1])
    else:
        fn = _FEM_FORCE[-1] + (pa - _FEM_PA[-1]) / _FEM_PA_PER_N
        pa_per_n = _FEM_PA_PER_N
    return pa_per_n / PDC_PA_PER_COUNT * BIOTAC_FEM_TIP.tangent(fn)


HERTZ_TIP = PowerLawTip("hertz", _HERTZ, 1.5)
BIOTAC_FEM_TIP = _fem_law()
TIP_LAWS = {law.name: law for law in (HERTZ_TIP, BIOTAC_FEM_TIP)}  # a trial's `tip_law`
DEFAULT_TIP_LAW = BIOTAC_FEM_TIP.name


def hertz_radius(fn: np.ndarray | float) -> np.ndarray:
    """Hertz contact radius a (m) of the tip on a flat, per normal force (N) >= 0."""
    return np.cbrt(np.asarray(fn, dtype=float) * _A3_PER_N)


def stick_travel(fn: np.ndarray | float, mu: float) -> np.ndarray:
    """delta_max (m): how far the skin shears before it slides, 3 mu F (2 - nu) / (16 G a)."""
    fn = np.asarray(fn, dtype=float)
    a = hertz_radius(fn)
    return np.where(a > 0.0, _MINDLIN * mu * fn / np.maximum(a, 1e-12), 0.0)


def shear_deflection(q: np.ndarray | float, fn: np.ndarray | float, mu: float) -> np.ndarray:
    """Skin shear delta (m) under tangential load q (N) >= 0; delta_max once q >= mu F."""
    cap = mu * np.asarray(fn, dtype=float)
    use = np.clip(np.asarray(q, dtype=float) / np.maximum(cap, 1e-12), 0.0, 1.0)
    return stick_travel(fn, mu) * (1.0 - (1.0 - use) ** (2.0 / 3.0))


def stick_travel_scalar(fn: float, mu: float) -> float:
    """`stick_travel` for one float (the arm's per-substep path, where numpy costs most)."""
    if fn <= 0.0:
        return 0.0
    return _MINDLIN * mu * fn / math.cbrt(fn * _A3_PER_N)


def shear_load(delta: float, fn: float, mu: float, travel: float | None = None) -> float:
    """Tangential load Q (N) that shears the stuck skin by delta (m): the inverse of
    `shear_deflection`; mu F at and beyond delta_max (scalar: the arm's per-substep path,
    which passes the stick travel it has already computed)."""
    travel = stick_travel_scalar(fn, mu) if travel is None else travel
    if travel <= 0.0:
        return 0.0
    if delta >= travel:
        return mu * fn
    return mu * fn * (1.0 - (1.0 - delta / travel) ** 1.5)
