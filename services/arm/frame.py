"""Collect the 22 substeps of one 10 ms frame into the wire messages (DESIGN §4-5)."""

from __future__ import annotations

import numpy as np

from slipguard.arm.contact import Patch, SubstepContact
from slipguard.constants import FRAME_DT, SUBSTEPS
from slipguard.messages import ArmState, ContactState, Material

NS_PER_FRAME = round(FRAME_DT * 1e9)


class FrameRecorder:
    """Per-substep contact arrays of one frame, plus the normal force per touched body."""

    def __init__(self, n: int = SUBSTEPS) -> None:
        self.normal_force = np.zeros(n)
        self.tangential_force = np.zeros((n, 3))
        self.point = np.zeros((n, 3))
        self.normal = np.zeros((n, 3))
        self.slip_velocity = np.zeros((n, 3))
        self.motor_speed = np.zeros(n)
        self.force_by_body: dict[int, float] = {}

    def add(self, k: int, contact: SubstepContact, touched: list[Patch], qd: np.ndarray) -> None:
        """Record substep k: its contact, the patches behind it and the joint velocities."""
        self.normal_force[k] = contact.normal_force
        self.tangential_force[k] = contact.tangential_force
        self.point[k] = contact.point
        self.normal[k] = contact.normal
        self.slip_velocity[k] = contact.slip_velocity
        self.motor_speed[k] = float(np.sqrt(qd @ qd))
        for c in touched:
            self.force_by_body[c.body] = self.force_by_body.get(c.body, 0.0) + c.normal_force

    def contact_state(self, seq: int, materials: dict[int, Material]) -> ContactState:
        """The frame's ContactState; its material is that of the body pressed hardest."""
        by_body = self.force_by_body
        material = materials.get(max(by_body, key=by_body.__getitem__)) if by_body else None
        return ContactState(
            seq=seq,
            stamp_ns=seq * NS_PER_FRAME,
            normal_force=self.normal_force.tolist(),
            tangential_force=self.tangential_force.tolist(),
            point=self.point.tolist(),
            normal=self.normal.tolist(),
            slip_velocity=self.slip_velocity.tolist(),
            motor_speed=self.motor_speed.tolist(),
            material=material,
        )


def arm_state(
    seq: int,
    joints: np.ndarray,
    tip_position: np.ndarray,
    tip_orientation: np.ndarray,
    tip_velocity: np.ndarray,
    object_position: np.ndarray | None,
) -> ArmState:
    """The ArmState message at the end of frame `seq` (world frame)."""
    return ArmState(
        seq=seq,
        stamp_ns=seq * NS_PER_FRAME,
        joints=[float(v) for v in joints],
        tip_position=[float(v) for v in tip_position],
        tip_orientation=[float(v) for v in tip_orientation],
        tip_velocity=[float(v) for v in tip_velocity],
        object_position=None if object_position is None else [float(v) for v in object_position],
    )
