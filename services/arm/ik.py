"""Plain pybullet IK of the fingertip pose on a kinematic shadow copy of the arm.

pybullet 3.2.7 `calculateInverseKinematics(..., currentPositions=...)` ignores the base pose
(its answer is off by the base position plus the base's inertial offset), and without
`currentPositions` it starts from the body's joint state, which `resetJointState` cannot set
mid-simulation without zeroing velocities. So the solver owns a second DIRECT client holding
only the arm, sets the seed there and runs plain (no null-space) IK, which converges
(docs/design.md §5: null-space IK leaves mm errors).
"""

from __future__ import annotations

import os
import tempfile

import numpy as np

from slipguard.arm.bullet import p
from slipguard.arm.pa10 import JOINT_LIMITS, N_JOINTS, TIP_LINK, pa10_urdf
from slipguard.geometry import quat_angle

IK_ITERATIONS = 20  # pybullet's internal refinement steps per call
IK_THRESHOLD_M = 1e-9  # position residual at which pybullet stops refining
IK_DAMPING = 1e-3  # DLS damping; pybullet's default (0.1) converges ~10x slower per iteration
_REFINE_CALLS = 4  # outer calls (re-seeded) at most, for the orientation to converge too


def load_arm(client: int, base_position: np.ndarray) -> int:
    """Load the PA-10 + BioTac URDF into `client` with a fixed base; returns the body id."""
    with tempfile.NamedTemporaryFile("w", suffix=".urdf", delete=False) as f:
        f.write(pa10_urdf())
    try:
        return p.loadURDF(
            f.name,
            basePosition=[float(v) for v in base_position],
            useFixedBase=True,
            flags=p.URDF_USE_INERTIA_FROM_FILE,
            physicsClientId=client,
        )
    finally:
        os.unlink(f.name)


class IkSolver:
    """Fingertip-pose IK on a private kinematic copy of the arm (its own DIRECT client)."""

    def __init__(self, base_position: np.ndarray) -> None:
        self._client = p.connect(p.DIRECT)
        self._arm = load_arm(self._client, base_position)

    def close(self) -> None:
        """Disconnect the shadow client (idempotent)."""
        if self._client >= 0:
            p.disconnect(physicsClientId=self._client)
            self._client = -1

    def _set(self, q: np.ndarray) -> None:
        for j in range(N_JOINTS):
            p.resetJointState(self._arm, j, float(q[j]), physicsClientId=self._client)

    def _tip(self) -> tuple[np.ndarray, np.ndarray]:
        s = p.getLinkState(
            self._arm, TIP_LINK, computeForwardKinematics=True, physicsClientId=self._client
        )
        return np.array(s[4]), np.array(s[5])

    def solve(
        self,
        position: np.ndarray,
        orientation: np.ndarray,
        seed: np.ndarray,
        tol_m: float = 1e-6,
        tol_rad: float = 1e-5,
    ) -> np.ndarray:
        """Joint angles (rad) putting the sensor frame at the pose, started from `seed`.

        Angles are wrapped to the nearest equivalent of the seed and clipped to the joint
        limits (the simulated joints stop there too).
        """
        target_p = [float(v) for v in position]
        target_q = [float(v) for v in orientation]
        q = np.asarray(seed, dtype=float)
        for _ in range(_REFINE_CALLS):
            self._set(q)
            sol = p.calculateInverseKinematics(
                self._arm,
                TIP_LINK,
                target_p,
                target_q,
                maxNumIterations=IK_ITERATIONS,
                jointDamping=[IK_DAMPING] * N_JOINTS,
                residualThreshold=IK_THRESHOLD_M,
                physicsClientId=self._client,
            )
            sol = np.asarray(sol[:N_JOINTS])
            q = seed + (sol - seed + np.pi) % (2.0 * np.pi) - np.pi
            q = np.clip(q, -JOINT_LIMITS, JOINT_LIMITS)
            self._set(q)
            pos, orn = self._tip()
            if (
                np.linalg.norm(pos - position) < tol_m
                and quat_angle(orn, np.asarray(orientation)) < tol_rad
            ):
                break
        return q
