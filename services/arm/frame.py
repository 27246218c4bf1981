"""Collect the 22 substeps of one 10 ms frame into the wire messages (docs/design.md §4-5)."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from slipguard.arm.contact import Patch, SubstepContact
from slipguard.arm.pa10 import N_JOINTS
from slipguard.constants import FRAME_DT, SUBSTEPS
from slipguard.messages import ArmState, ContactState, Material

NS_PER_FRAME = round(FRAME_DT * 1e9)
DEFAULT_NORMAL = (0.0, 0.0, 1.0)  # sensor frame: into a pad (-z) contact, reported untouched


class FrameRecorder:
    """Per-substep contact of one frame in the world frame, with the tip's pose at each
    substep, plus the normal force per touched body; `contact_state` turns all substeps
    into the sensor frame at once."""

    def __init__(self, n: int = SUBSTEPS) -> None:
        self.normal_force = np.zeros(n)
        self.tangential_force = np.zeros((n, 3))
        self.point = np.zeros((n, 3))
        self.normal = np.zeros((n, 3))
        self.slip_velocity = np.zeros((n, 3))
        self.shear = np.zeros((n, 3))
        self.has_normal = np.zeros(n, bool)
        self.tip_position = np.zeros((n, 3))
        self.tip_rotation = np.zeros((n, 9))  # row-major body -> world, as pybullet gives it
        self.joint_velocity = np.zeros((n, N_JOINTS))
        self.force_by_body: dict[int, float] = {}

    def add(
        self,
        k: int,
        contact: SubstepContact | None,
        touched: list[Patch],
        tip_position: Sequence[float],
        tip_rotation: Sequence[float],
        qd: Sequence[float],
    ) -> None:
        """Record substep k: its contact (None: untouched), the patches behind it, the tip's
        pose and the joint velocities."""
        self.tip_position[k] = tip_position
        self.tip_rotation[k] = tip_rotation
        self.joint_velocity[k] = qd
        if contact is None:
            return
        self.normal_force[k] = contact.normal_force
        self.tangential_force[k] = contact.tangential_force
        self.point[k] = contact.point
        self.slip_velocity[k] = contact.slip_velocity
        self.shear[k] = contact.shear
        if contact.normal is not None:
            self.normal[k], self.has_normal[k] = contact.normal, True
        for c in touched:
            self.force_by_body[c.body] = self.force_by_body.get(c.body, 0.0) + c.normal_force

    def contact_state(self, seq: int, materials: dict[int, Material]) -> ContactState:
        """The frame's ContactState in the sensor frame; its material is that of the body
        pressed hardest. Untouched substeps: zeros and the default normal."""
        by_body = self.force_by_body
        material = materials.get(max(by_body, key=by_body.__getitem__)) if by_body else None
        rotation = self.tip_rotation.reshape(-1, 3, 3)

        def to_sensor(v: np.ndarray) -> np.ndarray:  # R^T v per substep
            return np.einsum("kji,kj->ki", rotation, v)

        touched = (self.normal_force > 0.0)[:, None]
        point = np.where(touched, to_sensor(self.point - self.tip_position), 0.0)
        normal = np.where(self.has_normal[:, None], to_sensor(self.normal), DEFAULT_NORMAL)
        return ContactState(
            seq=seq,
            stamp_ns=seq * NS_PER_FRAME,
            normal_force=self.normal_force.tolist(),
            tangential_force=to_sensor(self.tangential_force).tolist(),
            point=point.tolist(),
            normal=normal.tolist(),
            slip_velocity=to_sensor(self.slip_velocity).tolist(),
            skin_shear=to_sensor(self.shear).tolist(),
            motor_speed=np.linalg.norm(self.joint_velocity, axis=1).tolist(),
            material=material,
        )


def arm_state(
    seq: int,
    joints: Sequence[float],
    tip_position: Sequence[float],
    tip_orientation: Sequence[float],
    tip_velocity: Sequence[float],
    object_position: Sequence[float] | None,
    sliding_speed: float,
) -> ArmState:
    """The ArmState message at the end of frame `seq` (world frame); `sliding_speed` is the
    simulation's truth (labels.frame_sliding_speed), for the campaigns' traces."""
    return ArmState(
        seq=seq,
        stamp_ns=seq * NS_PER_FRAME,
        joints=[float(v) for v in joints],
        tip_position=[float(v) for v in tip_position],
        tip_orientation=[float(v) for v in tip_orientation],
        tip_velocity=[float(v) for v in tip_velocity],
        object_position=None if object_position is None else [float(v) for v in object_position],
        sliding_speed=sliding_speed,
    )
