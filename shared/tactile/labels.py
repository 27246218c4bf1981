"""Autonomous slip labelling of §3.3, from kinematics and pressure only.

Frames whose tared Pdc is under the contact threshold are dropped (label -1); contact frames
are slip (1) when the end effector moved more than `dq_thresh` since the previous frame, else
static (0). No tactile channel other than the contact test enters the label.
"""

from __future__ import annotations

import numpy as np

from slipguard.constants import (
    DQ_THRESH_M,
    FRAME_DT,
    LABEL_NO_CONTACT,
    LABEL_SLIP,
    LABEL_STATIC,
    P_THRESH_COUNTS,
)


def displacement_per_frame(tip_position: np.ndarray) -> np.ndarray:
    """Delta q_t = |p_t - p_{t-1}| in metres; 0 for the first frame."""
    step = np.linalg.norm(np.diff(tip_position, axis=0), axis=1)
    return np.concatenate([[0.0], step])


def label_frames(
    tared_pdc: np.ndarray,
    tip_position: np.ndarray,
    p_thresh: float = P_THRESH_COUNTS,
    dq_thresh: float = DQ_THRESH_M,
) -> np.ndarray:
    """Labels of §3.3 for one trial: -1 no contact, 0 static, 1 slip (int8, one per frame)."""
    return label_from_displacement(tared_pdc, displacement_per_frame(tip_position), p_thresh,
                                   dq_thresh)  # fmt: skip


def label_from_displacement(
    tared_pdc: np.ndarray,
    dq: np.ndarray,
    p_thresh: float = P_THRESH_COUNTS,
    dq_thresh: float = DQ_THRESH_M,
) -> np.ndarray:
    """Labels of §3.3 given the per-frame end-effector displacement `dq` (m)."""
    labels = np.where(dq > dq_thresh, LABEL_SLIP, LABEL_STATIC).astype(np.int8)
    labels[tared_pdc < p_thresh] = LABEL_NO_CONTACT
    return labels


def label_from_velocity(
    tared_pdc: np.ndarray,
    speed: np.ndarray,
    p_thresh: float = P_THRESH_COUNTS,
    dq_thresh: float = DQ_THRESH_M,
) -> np.ndarray:
    """Labels of §3.3 from an end-effector speed (m/s), as displacement over one frame."""
    return label_from_displacement(tared_pdc, np.asarray(speed) * FRAME_DT, p_thresh, dq_thresh)
