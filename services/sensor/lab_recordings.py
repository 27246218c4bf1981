"""A lab's own recordings as trials: ROS 2 bags (rosbag2, MCAP or sqlite3) and a plain CSV.

- rosbag2 (read by rosbags): a `biotac_sensors/msg/BioTacHand` topic (one trial per finger,
  bt_position) and, optionally, a `geometry_msgs/msg/PoseStamped` end-effector topic. Frames are
  stamped by their header; the pose is interpolated onto those stamps (orientation
  renormalised; frames outside the pose's time span are "slip unknown"). Each topic is found by
  its type, or named when a bag has several.
- CSV (`LAB_CSV_COLUMNS`, a header row, one frame a row): `t` (s), raw counts `e1`..`e19`,
  `pac1`..`pac22`, `pdc`, `tdc`, `tac`, and optionally the end effector `x`, `y`, `z` (m).

Counts are raw; the rest baseline is the per-channel median of the first REST_BASELINE_FRAMES
(100) frames, checked to be contact-free. With a pose, frames are labelled by §3.3 (the paper's
end-effector motion over one 10 ms frame, from the recording's own stamps; `train --labels
tangential` can relabel from the stored orientation).
Without one, contact frames are "slip unknown". Every problem is a RecordingError naming the file.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from slipguard.constants import (
    DQ_THRESH_M,
    FEATURE_SIZE,
    FRAME_DT,
    LABEL_NO_CONTACT,
    LABEL_UNKNOWN,
    N_ELECTRODES,
    P_THRESH_COUNTS,
    PAC_PER_FRAME,
)
from slipguard.data import dataset
from slipguard.sensor.importers import (
    REST_BASELINE_FRAMES,
    RecordingError,
    base_meta,
    checked_counts,
    read_csv,
    resample,
    rest_baseline,
)
from slipguard.tactile.labels import label_from_displacement

ELECTRODE_COLUMNS = tuple(f"e{i}" for i in range(1, N_ELECTRODES + 1))
PAC_COLUMNS = tuple(f"pac{i}" for i in range(1, PAC_PER_FRAME + 1))
LAB_CSV_COLUMNS = ("t", *ELECTRODE_COLUMNS, *PAC_COLUMNS, "pdc", "tdc", "tac")
POSE_COLUMNS = ("x", "y", "z")
HAND, POSE = "biotac_sensors/msg/BioTacHand", "geometry_msgs/msg/PoseStamped"


def _trial(where: str, trial_id: str, source: str, stamps_s: np.ndarray, counts: np.ndarray,
           tip: np.ndarray | None, orientation: np.ndarray | None,
           extra: dict[str, Any]) -> dataset.Trial:  # fmt: skip
    """A Trial of raw counts (N, 44) in x_t order, labelled from `tip` when there is one."""
    n = len(counts)
    baseline = rest_baseline(counts.astype(np.float64), where)
    e, pac = counts[:, :N_ELECTRODES], counts[:, N_ELECTRODES : N_ELECTRODES + PAC_PER_FRAME]
    pdc, tdc, tac = (counts[:, i] for i in (-3, -2, -1))
    tared_pdc = pdc - baseline[-3]
    unknown = np.where(tared_pdc < P_THRESH_COUNTS, LABEL_NO_CONTACT, LABEL_UNKNOWN)
    if tip is None:
        label, labels = unknown, "-1 no contact, -2 contact (slip unknown)"
    else:  # §3.3 on the motion over one 10 ms frame, whatever the recording's own rate
        dt = np.diff(stamps_s, prepend=stamps_s[0] - FRAME_DT)
        step = np.linalg.norm(np.diff(tip, axis=0, prepend=tip[:1]), axis=1)
        dq = np.where(dt > 0, step * FRAME_DT / np.where(dt > 0, dt, 1.0), 0.0)
        label, labels = label_from_displacement(tared_pdc, dq), "paper"
        outside = extra.get("frames_outside_pose")
        if outside is not None:  # no pose there: the motion is not known
            label = np.where(outside, unknown, label)
            extra["frames_outside_pose"] = int(outside.sum())
    meta = base_meta(source, where, tared=False, rectified=False) | {
        "id": trial_id, "object": extra.pop("object", "unknown"), "labels": labels,
        "dq_thresh_m": DQ_THRESH_M if tip is not None else None,
        "baseline": f"median of the first {REST_BASELINE_FRAMES} frames (rest)",
        "duration_s": float(stamps_s[-1] - stamps_s[0]) if n else 0.0,
    } | extra  # fmt: skip
    return dataset.Trial(meta=meta, electrodes=e, pac=pac, pdc=pdc, tdc=tdc, tac=tac,
                         baseline=baseline,
                         tip_position=np.full((n, 3), np.nan) if tip is None else tip,
                         label=label.astype(np.int8),
                         tip_orientation=orientation)  # fmt: skip


# --- CSV --------------------------------------------------------------------------------------
def import_lab_csv(path: Path | str, object_name: str = "unknown") -> dataset.Trial:
    """One CSV recording (LAB_CSV_COLUMNS, optionally x, y, z) as a Trial."""
    path = Path(path)
    with_pose = _header(path)[-3:] == list(POSE_COLUMNS)
    data = read_csv(path, (*LAB_CSV_COLUMNS, *POSE_COLUMNS) if with_pose else LAB_CSV_COLUMNS)
    tip = data[:, -3:] if with_pose else None
    counts = checked_counts(data[:, 1 : 1 + FEATURE_SIZE], f"{path}")
    return _trial(str(path), f"csv/{path.stem}", "lab-csv", data[:, 0], counts, tip, None,
                  {"object": object_name})  # fmt: skip


def _header(path: Path) -> list[str]:
    """The column names of a CSV's first line ([] when it cannot be read: read_csv says why)."""
    try:
        with path.open() as f:
            return [name.strip() for name in f.readline().strip().split(",")]
    except (OSError, UnicodeDecodeError):
        return []


# --- rosbag2 ----------------------------------------------------------------------------------
def _topic(connections: list, msgtype: str, named: str | None, path: Path, need: bool) -> Any:
    found = [c for c in connections if c.msgtype == msgtype and (named is None or c.topic == named)]
    topics = sorted({c.topic for c in found})
    if len(topics) > 1:
        raise RecordingError(f"{path}: {len(topics)} {msgtype} topics ({', '.join(topics)}); "
                             "name one (--biotac-topic / --pose-topic)")  # fmt: skip
    if not found and need:
        what = f"topic {named!r}" if named else f"{msgtype} topic"
        raise RecordingError(f"{path}: no {what} in the bag")
    return found


def import_rosbag(
    path: Path | str,
    biotac_topic: str | None = None,
    pose_topic: str | None = None,
    object_name: str = "unknown",
) -> list[dataset.Trial]:
    """The trials of a rosbag2 directory (MCAP or sqlite3 storage): one per finger."""
    from rosbags.rosbag2 import Reader

    from slipguard.ros2.types import Ros2TypeError, decode, time_ns

    path = Path(path)
    try:
        reader = Reader(path)
        reader.open()
    except Exception as err:  # rosbags raises its own errors for a missing or broken bag
        raise RecordingError(
            f"{path}: not a readable rosbag2 ({type(err).__name__}: {err})"
        ) from None
    try:
        conns = list(reader.connections)
        hands = _topic(conns, HAND, biotac_topic, path, need=True)
        poses = _topic(conns, POSE, pose_topic, path, need=pose_topic is not None)
        frames: dict[int, list] = {}
        stamps: dict[int, list[int]] = {}
        pose_t, pose_p, pose_q = [], [], []
        messages = reader.messages(connections=hands + poses)
        while True:
            try:
                conn, _t, raw = next(messages)
            except StopIteration:
                break
            except Exception as err:  # a corrupt chunk or row: rosbags' own errors
                why = f"{type(err).__name__}: {err}"
                raise RecordingError(f"{path}: unreadable bag data ({why})") from None
            try:
                msg = decode(raw, conn.msgtype)
            except Ros2TypeError as err:
                raise RecordingError(f"{path}: {conn.topic}: {err}") from None
            ns = time_ns(msg.header.stamp)
            if conn.msgtype == POSE:
                p, q = msg.pose.position, msg.pose.orientation
                pose_t.append(ns)
                pose_p.append((p.x, p.y, p.z))
                pose_q.append((q.x, q.y, q.z, q.w))
                continue
            for d in msg.bt_data:
                row = [*d.electrode_data, *d.pac_data, d.pdc_data, d.tdc_data, d.tac_data]
                frames.setdefault(int(d.bt_position), []).append(row)
                stamps.setdefault(int(d.bt_position), []).append(ns)
    finally:
        reader.close()
    trials = []
    for position in sorted(frames):
        t = np.asarray(stamps[position], np.int64)
        order = np.argsort(t, kind="stable")
        t = t[order]
        counts = checked_counts(
            np.asarray(frames[position])[order], f"{path}: bt_position {position}"
        )
        tip = orientation = None
        extra = {"object": object_name, "bt_position": position,
                 "biotac_topic": hands[0].topic, "pose_topic": poses[0].topic if poses else None,
                 "start_ns": int(t[0])}  # fmt: skip
        if pose_t:  # seconds from the first frame: float64 keeps ns there, not at 1.7e9 s
            by_time = np.argsort(pose_t, kind="stable")  # log order need not be stamp order
            ts = (t - t[0]) / 1e9
            pt = (np.asarray(pose_t, np.int64)[by_time] - t[0]) / 1e9
            keep = np.concatenate([[True], np.diff(pt) > 0])  # one pose per stamp
            pt = pt[keep]
            tip = resample(ts, pt, np.asarray(pose_p)[by_time][keep], f"{path}: pose")
            q = resample(ts, pt, np.asarray(pose_q)[by_time][keep], f"{path}: pose")
            orientation = q / np.linalg.norm(q, axis=1, keepdims=True)
            extra["frames_outside_pose"] = (ts < pt[0]) | (ts > pt[-1])
        trial_id, seconds = f"rosbag/{path.name}/{position}", (t - t[0]) / 1e9
        trials.append(_trial(str(path), trial_id, "rosbag2", seconds, counts, tip, orientation,
                             extra))  # fmt: skip
    return trials
