"""Fingertip contact: pybullet contact points grouped per touched body, and skin friction.

Why the friction is not pybullet's: the tip is a link of a position-controlled multibody, and
between it and a fixed (or squeezed) object pybullet's rigid friction rows are statically
indeterminate; the solver leaves them near the cone (|Ft| ~ mu Fn with nothing moving, even
when pressing straight down). Real fingertips resolve this by compliance: the skin shears.
So the tip has lateralFriction 0 in pybullet and `SkinFriction` applies the friction as an
elastic-plastic bristle (Dahl/LuGre-style; DESIGN §6 Coulomb, the skin's tangential
compliance): while the skin sticks its shear d grows with the relative motion and carries
|Ft| = k_t |d| <= mu Fn; at the cone the skin slides. The forces are applied explicitly, one
1/2200 s substep after they are computed, to the tip and (equal and opposite) to the body.

Frames: pybullet's `getContactPoints(bodyA=arm, linkIndexA=tip)` gives per point the normal on
B pointing from B toward A, i.e. into the skin, and the normal force; positions on A lie on the
skin. `reduce_patches` returns everything in the sensor frame (the tip link frame).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from slipguard.constants import PHYSICS_DT
from slipguard.geometry import cross

DEFAULT_NORMAL = np.array([0.0, 0.0, 1.0])  # into a pad (-z) contact, reported when untouched
SKIN_SHEAR_STIFFNESS_N_PER_M = 2000.0  # BioTac skin over fluid: ~2 N/mm of tangential shear
SKIN_SHEAR_DAMPING_N_S_PER_M = 4.0  # stable explicitly for objects down to a few grams

# Field indices of a pybullet contact-point tuple.
_BODY_B, _POS_A, _NORMAL_B, _FN = 2, 5, 7, 9


@dataclass
class Kinematics:
    """Pose and twist of a rigid body (its origin is its centre of mass), world frame."""

    position: np.ndarray
    rotation: np.ndarray  # 3x3, body -> world
    velocity: np.ndarray
    angular_velocity: np.ndarray

    def point_velocity(self, p: np.ndarray) -> np.ndarray:
        """Velocity of the body's material point now at world position p."""
        return self.velocity + cross(self.angular_velocity, p - self.position)


STATIC = Kinematics(np.zeros(3), np.eye(3), np.zeros(3), np.zeros(3))


@dataclass
class Patch:
    """The tip's contact with one body in one substep (world frame)."""

    body: int
    normal_force: float  # N, sum over the body's contact points
    point: np.ndarray  # force-weighted contact point on the skin
    normal: np.ndarray  # unit, from the body into the skin
    friction: np.ndarray  # force of the body on the skin, tangential (set by SkinFriction)
    slip_velocity: np.ndarray  # skin surface relative to the body's surface (0 while stuck)


def patches(points: Sequence[tuple]) -> list[Patch]:
    """Group contact points by touched body; points without normal force are dropped."""
    by_body: dict[int, list[tuple]] = {}
    for c in points:
        if c[_FN] > 0.0:
            by_body.setdefault(c[_BODY_B], []).append(c)
    out = []
    for body, pts in sorted(by_body.items()):
        if len(pts) == 1:  # the common case (a capsule on a convex body): no weighting
            c = pts[0]
            out.append(
                Patch(
                    body,
                    c[_FN],
                    np.array(c[_POS_A]),
                    np.array(c[_NORMAL_B]),
                    np.zeros(3),
                    np.zeros(3),
                )
            )
            continue
        fn = np.array([c[_FN] for c in pts])
        w = fn / fn.sum()
        normal = w @ np.array([c[_NORMAL_B] for c in pts])
        normal /= max(float(np.linalg.norm(normal)), 1e-12)
        point = w @ np.array([c[_POS_A] for c in pts])
        out.append(Patch(body, float(fn.sum()), point, normal, np.zeros(3), np.zeros(3)))
    return out


def _tangential(v: np.ndarray, n: np.ndarray) -> np.ndarray:
    return v - float(v @ n) * n


class SkinFriction:
    """Elastic-plastic skin shear per touched body; state: the shear deflection per body.

    The deflection d (world frame, in the contact's tangent plane) integrates the relative
    tangential velocity of the two material points at the contact, so rolling without
    slipping shears nothing and sliding at the cone keeps |k_t d| = mu Fn.
    """

    def __init__(
        self,
        stiffness: float = SKIN_SHEAR_STIFFNESS_N_PER_M,
        damping: float = SKIN_SHEAR_DAMPING_N_S_PER_M,
        dt: float = PHYSICS_DT,
    ) -> None:
        self.stiffness, self.damping, self.dt = stiffness, damping, dt
        self._shear: dict[int, np.ndarray] = {}

    def reset(self) -> None:
        """Forget all shear (after a teleport)."""
        self._shear.clear()

    def update(
        self,
        contacts: list[Patch],
        tip: Kinematics,
        motion: Callable[[int], Kinematics],
        mu: Callable[[int], float],
    ) -> None:
        """Fill `friction` and `slip_velocity` of each patch; advance the shear by one step."""
        shear: dict[int, np.ndarray] = {}
        for c in contacts:  # a body touched anew starts unsheared; one let go is forgotten
            body = motion(c.body)
            rel = _tangential(tip.point_velocity(c.point) - body.point_velocity(c.point), c.normal)
            d = _tangential(self._shear.get(c.body, np.zeros(3)), c.normal) + rel * self.dt
            force = -self.stiffness * d - self.damping * rel
            limit = mu(c.body) * c.normal_force
            size = float(np.sqrt(force @ force))
            if size > limit:  # gross slip: the cone caps the force, the skin slides along
                force *= limit / size
                d = -force / self.stiffness
                c.slip_velocity = rel
            else:
                c.slip_velocity = np.zeros(3)  # stuck: only the skin's shear changes
            c.friction = force
            shear[c.body] = d
        self._shear = shear


@dataclass
class SubstepContact:
    """One substep of fingertip contact in the sensor frame (fields of ContactState)."""

    normal_force: float
    tangential_force: np.ndarray
    point: np.ndarray
    normal: np.ndarray
    slip_velocity: np.ndarray


def reduce_patches(contacts: list[Patch], tip: Kinematics) -> SubstepContact:
    """Totals over all touched bodies, force-weighted point/normal/slip, in the sensor frame."""
    if not contacts:
        return SubstepContact(0.0, np.zeros(3), np.zeros(3), DEFAULT_NORMAL.copy(), np.zeros(3))
    r_t = tip.rotation.T  # world -> sensor
    if len(contacts) == 1:
        c = contacts[0]
        return SubstepContact(
            c.normal_force,
            r_t @ c.friction,
            r_t @ (c.point - tip.position),
            r_t @ c.normal,
            r_t @ c.slip_velocity,
        )
    fn = np.array([c.normal_force for c in contacts])
    w = fn / fn.sum()
    normal = w @ np.array([c.normal for c in contacts])
    size = float(np.linalg.norm(normal))
    return SubstepContact(
        normal_force=float(fn.sum()),
        tangential_force=r_t @ np.sum([c.friction for c in contacts], axis=0),
        point=r_t @ (w @ np.array([c.point for c in contacts]) - tip.position),
        normal=r_t @ normal / size if size > 1e-9 else DEFAULT_NORMAL.copy(),  # pinched
        slip_velocity=r_t @ (w @ np.array([c.slip_velocity for c in contacts])),
    )
