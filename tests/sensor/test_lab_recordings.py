"""A lab's own recordings: rosbag2 (MCAP and sqlite3, written with rosbags' writer) holding the
counts of a real Penn trial as BioTacHand messages and an end-effector pose, and the plain CSV.
Counts, stamps, baseline and labels are checked against the Penn importer and the pose the
test wrote."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
from rosbags.rosbag2 import StoragePlugin, Writer

from slipguard.constants import LABEL_NO_CONTACT, LABEL_SLIP, LABEL_STATIC, LABEL_UNKNOWN
from slipguard.data.dataset import load_dataset
from slipguard.ros2 import types as t
from slipguard.sensor import importers as im
from slipguard.sensor.lab_recordings import LAB_CSV_COLUMNS, import_lab_csv, import_rosbag

T0 = 1_700_000_000_000_000_000  # ns
SLIDE_FROM = 900  # frame from which the end effector moves 1 mm per frame along x


@pytest.fixture(scope="module")
def penn(real_root):
    """Both fingers of the first Penn trial group (raw counts, as a driver would send them)."""
    file = sorted((real_root / im.PENN_DIR).glob("*.h5"))[0]
    first, second = list(im.iter_penn(file))[:2]
    n = min(first.n_frames, second.n_frames, 1500)
    return first, second, n


def raw(trial, k: int) -> np.ndarray:
    return trial.raw()[k].astype(np.uint16)


def tip_at(k: int) -> tuple[float, float, float]:
    return (max(k - SLIDE_FROM, 0) * 1e-3, 0.0, 0.3)


def write_bag(path, penn, storage, *, pose=True, hand_topics=("/biotac_pub",), shuffle=False):
    """A bag of the Penn counts as BioTacHand at 100 Hz and a 50 Hz pose (`shuffle`: the poses
    logged in a random order, after the hands)."""
    first, second, n = penn
    store = t.typestore()
    late_poses = []
    with Writer(path, version=9, storage_plugin=storage) as w:
        hands = [w.add_connection(topic, t.BIOTAC_HAND, typestore=store) for topic in hand_topics]
        poses = w.add_connection("/ee_pose", t.POSE_STAMPED, typestore=store) if pose else None
        for k in range(n):
            ns = T0 + k * 10_000_000
            data = [
                t.msg(
                    t.BIOTAC_DATA,
                    bt_serial=s,
                    bt_position=pos,
                    tdc_data=int(x[42]),
                    tac_data=int(x[43]),
                    pdc_data=int(x[41]),
                    pac_data=x[19:41],
                    electrode_data=x[:19],
                )
                for pos, s, x in ((0, "A", raw(first, k)), (1, "B", raw(second, k)))
            ]
            time = t.msg(t.BIOTAC_TIME, frame_start_time=t.time_msg(ns),
                         frame_end_time=t.time_msg(ns), tdc_ns_offset=0, tac_ns_offset=0,
                         pdc_ns_offset=0, pac_ns_offset=np.zeros(22, np.uint32),
                         electrode_ns_offset=np.zeros(19, np.uint32))  # fmt: skip
            header = t.msg("std_msgs/msg/Header", stamp=t.time_msg(ns), frame_id="hand")
            hand = t.msg(t.BIOTAC_HAND, header=header, hand_id="h", bt_data=data, bt_time=time)
            for conn in hands:
                w.write(conn, ns, t.encode(hand, t.BIOTAC_HAND))
            if poses is not None and k % 2 == 0:  # a 50 Hz pose topic, interpolated onto frames
                x, y, z = tip_at(k)
                p = t.msg("geometry_msgs/msg/Pose",
                          position=t.msg("geometry_msgs/msg/Point", x=x, y=y, z=z),
                          orientation=t.msg("geometry_msgs/msg/Quaternion", x=0.0, y=0.0,
                                            z=0.0, w=1.0))  # fmt: skip
                msg = t.msg(t.POSE_STAMPED, header=header, pose=p)
                late_poses.append((ns, t.encode(msg, t.POSE_STAMPED)))
                if not shuffle:
                    w.write(poses, *late_poses.pop())
        order = np.random.default_rng(0).permutation(len(late_poses))
        for i in order:  # logged late and in any order: the header stamps tell the time
            w.write(poses, T0 + n * 10_000_000 + int(i), late_poses[i][1])
    return path


@pytest.mark.parametrize("storage", [StoragePlugin.MCAP, StoragePlugin.SQLITE3])
def test_a_bag_becomes_one_labelled_trial_per_finger(penn, tmp_path, storage):
    first, second, n = penn
    trials = import_rosbag(write_bag(tmp_path / "bag", penn, storage), object_name="cup")
    assert [tr.meta["bt_position"] for tr in trials] == [0, 1]
    for got, want in zip(trials, (first, second), strict=True):
        np.testing.assert_array_equal(got.raw(), want.raw()[:n])
        np.testing.assert_array_equal(got.baseline, want.baseline)  # the same rest median
        assert got.meta["object"] == "cup" and got.meta["start_ns"] == T0
    tip = np.array([tip_at(k) for k in range(n)])
    # the 50 Hz pose interpolated onto every frame (the last frame is past the last pose: held)
    np.testing.assert_allclose(trials[0].tip_position[:-1], tip[:-1], rtol=0, atol=1e-9)
    tared = trials[0].pdc.astype(float) - trials[0].baseline[-3]
    contact = tared >= im.P_THRESH_COUNTS
    inside = np.arange(n) < n - 1  # the last frame comes after the last pose: motion unknown
    moving = (np.arange(n) > SLIDE_FROM) & inside
    label = trials[0].label
    assert (label[~contact] == LABEL_NO_CONTACT).all()
    assert (label[contact & ~moving & inside] == LABEL_STATIC).all()
    assert (label[contact & moving] == LABEL_SLIP).all() and (contact & moving).any()
    assert label[-1] == (LABEL_UNKNOWN if contact[-1] else LABEL_NO_CONTACT)
    assert trials[0].meta["frames_outside_pose"] == 1


def test_without_a_pose_contact_is_slip_unknown_and_a_bad_bag_is_one_line(penn, tmp_path):
    trials = import_rosbag(write_bag(tmp_path / "bag", penn, StoragePlugin.MCAP, pose=False))
    contact = trials[0].pdc.astype(float) - trials[0].baseline[-3] >= im.P_THRESH_COUNTS
    assert (trials[0].label[contact] == LABEL_UNKNOWN).all() and contact.any()
    two = write_bag(tmp_path / "two", penn, StoragePlugin.MCAP, hand_topics=("/l", "/r"))
    with pytest.raises(
        im.RecordingError, match=r"2 biotac_sensors/msg/BioTacHand topics \(/l, /r\)"
    ):
        import_rosbag(two)
    assert len(import_rosbag(two, biotac_topic="/r")) == 2
    with pytest.raises(im.RecordingError, match="no topic '/nope' in the bag"):
        import_rosbag(two, biotac_topic="/nope")
    (tmp_path / "junk").mkdir()
    with pytest.raises(im.RecordingError, match="not a readable rosbag2"):
        import_rosbag(tmp_path / "junk")


def test_poses_logged_out_of_order_give_the_same_trial(penn, tmp_path):
    ordered = import_rosbag(write_bag(tmp_path / "a", penn, StoragePlugin.MCAP))
    shuffled = import_rosbag(write_bag(tmp_path / "b", penn, StoragePlugin.MCAP, shuffle=True))
    np.testing.assert_array_equal(shuffled[0].tip_position, ordered[0].tip_position)
    np.testing.assert_array_equal(shuffled[0].label, ordered[0].label)


def test_labels_use_the_motion_over_10_ms_whatever_the_recording_rate(penn, tmp_path):
    """At 200 Hz a row moves 40 um, under the paper's 50 um per frame: per 10 ms it is 80 um."""
    first, _, n = penn
    rows = [[k * 0.005, *raw(first, k), max(k - SLIDE_FROM, 0) * 4e-5, 0.0, 0.3]
            for k in range(n)]  # fmt: skip
    path = tmp_path / "fast.csv"
    path.write_text(",".join((*LAB_CSV_COLUMNS, "x", "y", "z")) + "\n"
                    + "\n".join(",".join(map(str, r)) for r in rows) + "\n")  # fmt: skip
    trial = import_lab_csv(path)
    contact = trial.pdc.astype(float) - trial.baseline[-3] >= im.P_THRESH_COUNTS
    moving = np.arange(n) > SLIDE_FROM
    assert (trial.label[contact & moving] == LABEL_SLIP).all() and (contact & moving).any()


def test_the_csv_layout_with_and_without_the_end_effector(penn, tmp_path):
    first, _, n = penn
    rows = [[k * 0.01, *raw(first, k), *tip_at(k)] for k in range(n)]
    with_pose, without = tmp_path / "a.csv", tmp_path / "b.csv"
    with_pose.write_text(",".join((*LAB_CSV_COLUMNS, "x", "y", "z")) + "\n"
                         + "\n".join(",".join(map(str, r)) for r in rows) + "\n")  # fmt: skip
    without.write_text(",".join(LAB_CSV_COLUMNS) + "\n"
                       + "\n".join(",".join(map(str, r[:-3])) for r in rows) + "\n")  # fmt: skip
    a, b = import_lab_csv(with_pose), import_lab_csv(without)
    np.testing.assert_array_equal(a.raw(), first.raw()[:n])
    np.testing.assert_array_equal(b.raw(), first.raw()[:n])
    assert (a.label == LABEL_SLIP).any() and not (b.label == LABEL_SLIP).any()
    bad = tmp_path / "c.csv"
    bad.write_text("t,e1\n0,1\n")
    with pytest.raises(im.RecordingError, match="missing columns"):
        import_lab_csv(bad)


def test_import_real_writes_a_bag_as_a_dataset(penn, tmp_path):
    bag = write_bag(tmp_path / "bag", penn, StoragePlugin.SQLITE3)
    out = tmp_path / "ds"
    cmd = ["import-real", "--rosbag", str(bag), "--object", "cup", "--out", str(out)]
    done = subprocess.run([sys.executable, "-m", "slipguard", *cmd], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    assert [tr.meta["id"] for tr in load_dataset(out)] == ["rosbag/bag/0", "rosbag/bag/1"]
