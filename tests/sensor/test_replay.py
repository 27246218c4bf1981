"""Replay sources of the sensor service: a quick simulated dataset, the real recordings (read
in place, a few frames checked against the raw files), MCAP recordings, and bad inputs.
"""

from __future__ import annotations

import csv
import itertools
import shutil
from pathlib import Path

import h5py
import numpy as np
import pytest

from slipguard.bus import Keys
from slipguard.constants import ADC_MAX, N_ELECTRODES, PAC_PER_FRAME
from slipguard.data.dataset import load_dataset, read_manifest
from slipguard.data.mcap import McapSink
from slipguard.messages import ArmState, BioTacFrame, encode
from slipguard.sensor import importers as im
from slipguard.sensor.replay import FRAME_PERIOD_NS, ReplayError, open_replay, to_counts

KEYS = Keys("slipguard/rep")
FEW = 5  # frames compared against the raw real files


@pytest.fixture(scope="module")
def quick(quick_dataset) -> Path:
    return quick_dataset


@pytest.fixture(scope="module")
def real(real_root: Path) -> Path:
    assert (real_root / im.PENN_DIR).is_dir() and (real_root / im.SLIDE_DIR).is_dir(), real_root
    return real_root


def frames_of(source, n: int | None = None) -> list[BioTacFrame]:
    out = []
    for f in source:
        if n is not None and len(out) == n:
            break
        out.append(f)
    return out


def check_sequence(frames: list[BioTacFrame]) -> None:
    """seq from 0, stamps every 10 ms, valid messages (they survive strict re-decoding)."""
    from slipguard.messages import decode

    assert [f.seq for f in frames] == list(range(len(frames)))
    assert [f.stamp_ns for f in frames] == [10_000_000 * s for s in range(len(frames))]
    for f in frames[:50]:
        assert decode(BioTacFrame, encode(f)) == f


# -- dataset ---------------------------------------------------------------------------------
def test_dataset_replays_its_first_trial_by_default_and_any_trial_by_id(quick):
    trials = load_dataset(quick)
    src = open_replay(quick)
    first = trials[0]
    assert (src.kind, src.name, src.n_frames) == ("dataset", first.meta["id"], first.n_frames)
    frames = list(src)
    check_sequence(frames)
    np.testing.assert_array_equal(np.array([f.vector() for f in frames]), first.raw())
    assert src.adjusted == 0 and src.meta["object"] == first.meta["object"]

    last = trials[-1]
    picked = open_replay(quick, last.meta["id"], sensor_id="bt-ff")
    assert picked.name == last.meta["id"] and picked.n_frames == last.n_frames
    np.testing.assert_array_equal(picked.frame(picked.n_frames - 1).vector(), last.raw()[-1])
    assert picked.frame(0).sensor_id == "bt-ff"


def test_unknown_trial_ids_and_broken_datasets_are_replay_errors(quick, tmp_path):
    with pytest.raises(ReplayError, match=r"no trial 'nope' \(12 trials: "):
        open_replay(quick, "nope")
    broken = tmp_path / "broken"
    shutil.copytree(quick, broken)
    entry = read_manifest(broken)["trials"][0]
    (broken / entry["file"]).write_bytes(b"truncated")
    with pytest.raises(ReplayError, match="checksum mismatch"):
        open_replay(broken)
    (broken / "manifest.json").write_text("{not json")
    with pytest.raises(ReplayError, match="not a readable dataset.*not valid JSON"):
        open_replay(broken)


# -- real recordings -------------------------------------------------------------------------
def test_the_real_root_replays_the_first_penn_trial_as_in_the_hdf5_file(real):
    src = open_replay(real)
    with h5py.File(real / im.PENN_DIR / "cork.h5", "r") as h5:
        group = sorted(h5)[0]
        raw = {k: h5[group]["finger_0"][k][:FEW] for k in ("electrodes", "pac", "pdc", "tdc")}
        tac = h5[group]["finger_0"]["tac"][:FEW]
        n = len(h5[group]["finger_0"]["pdc"])
    assert (src.kind, src.name, src.n_frames) == ("real", f"penn/{group}/finger_0", n)
    frames = frames_of(src, FEW)
    check_sequence(frames)
    assert [f.electrodes for f in frames] == raw["electrodes"].tolist()
    assert [f.pac for f in frames] == raw["pac"].tolist()
    assert [(f.pdc, f.tdc, f.tac) for f in frames] == list(
        zip(raw["pdc"].tolist(), raw["tdc"].tolist(), tac.tolist(), strict=True)
    )
    assert src.adjusted == 0


def _csv_rows(path: Path, n: int) -> list[dict[str, str]]:
    with open(path, newline="") as f:
        reader = csv.reader(f)
        header = [h.strip() for h in next(reader)]
        return [dict(zip(header, row, strict=False)) for row in itertools.islice(reader, n)]


@pytest.mark.parametrize("how", ["id", "file"])
def test_a_slide_sample_replays_the_counts_stored_in_its_csv(real, how):
    bio = real / im.SLIDE_DIR / "mat2" / "mat2_7_bio.csv"
    src = open_replay(real, "slide/mat2_7") if how == "id" else open_replay(bio)
    assert src.name == "slide/mat2_7" and src.meta["tared"] is True
    for f, row in zip(frames_of(src, FEW), _csv_rows(bio, FEW), strict=True):
        assert f.electrodes == [int(row[f"ele{i}"]) for i in range(1, N_ELECTRODES + 1)]
        assert f.pac == [int(row[f"pac{i}"]) for i in range(1, PAC_PER_FRAME + 1)]
        assert (f.pdc, f.tdc, f.tac) == (int(row["pdc"]), int(row["tdc"]), int(row["tac"]))


def test_a_penn_file_replays_the_trial_named_by_its_id(real):
    trial = "penn/metal_bar_pdc150_1cm_02/finger_1"
    src = open_replay(real / im.PENN_DIR / "metal_bar.h5", trial)
    with h5py.File(real / im.PENN_DIR / "metal_bar.h5", "r") as h5:
        pdc = h5["metal_bar_pdc150_1cm_02"]["finger_1"]["pdc"][()]
    assert src.name == trial and src.n_frames == len(pdc)
    assert [f.pdc for f in frames_of(src, FEW)] == pdc[:FEW].tolist()
    with pytest.raises(ReplayError, match="no trial 'penn/cork_pdc100_1cm_01/finger_0'"):
        open_replay(real / im.PENN_DIR / "metal_bar.h5", "penn/cork_pdc100_1cm_01/finger_0")
    with pytest.raises(ReplayError, match=r"no trial 'slide/mat7_1' \(30 trials: slide/mat1_1"):
        open_replay(real, "slide/mat7_1")


# -- mcap ------------------------------------------------------------------------------------
def _record_trial(path: Path, counts: np.ndarray, fingers=("ff", "mf")) -> None:
    """Frames of a trial on two frame keys, with seq offset and a gap, plus an arm stream."""
    sink = McapSink(path, KEYS.prefix)
    for i, row in enumerate(counts.astype(int).tolist()):
        seq = 500 + i + (i >= 10)  # a dropped frame at 10: replay re-sequences anyway
        for k, finger in enumerate(fingers):
            values = row if k == 0 else [ADC_MAX - v for v in row]
            frame = BioTacFrame(
                seq=seq, stamp_ns=seq * 10**7 + 3, electrodes=values[:19], pac=values[19:41],
                pdc=values[41], tdc=values[42], tac=values[43],
            )  # fmt: skip
            sink.write(KEYS.frame(finger), encode(frame), 10**9 + i)
        arm = ArmState(seq=seq, stamp_ns=seq, joints=[0.0] * 7, tip_position=[0.0] * 3,
                       tip_orientation=[0, 0, 0, 1.0], tip_velocity=[0.0] * 3)  # fmt: skip
        sink.write(KEYS.arm_state(), encode(arm), 10**9 + i)
    sink.close()


def test_an_mcap_recording_replays_one_frame_key_resequenced(quick, tmp_path):
    trial = load_dataset(quick)[0]
    raw = trial.raw()
    path = tmp_path / "trial.mcap"
    _record_trial(path, raw)
    src = open_replay(path)
    assert (src.kind, src.name) == ("mcap", KEYS.frame("ff"))
    assert src.meta["frame_keys"] == [KEYS.frame("ff"), KEYS.frame("mf")]
    frames = list(src)
    check_sequence(frames)
    np.testing.assert_array_equal(np.array([f.vector() for f in frames]), raw)
    for name in ("mf", "mf/frame", KEYS.frame("mf")):
        other = open_replay(path, name)
        assert other.name == KEYS.frame("mf")
        np.testing.assert_array_equal(other.counts, ADC_MAX - raw)
    with pytest.raises(ReplayError, match=r"no frame key 'th' \(frame keys: slipguard/rep/"):
        open_replay(path, "th")


def test_mcap_files_without_frames_or_broken_are_replay_errors(tmp_path):
    arm_only = tmp_path / "arm.mcap"
    sink = McapSink(arm_only, KEYS.prefix)
    arm = ArmState(seq=0, stamp_ns=0, joints=[0.0] * 7, tip_position=[0.0] * 3,
                   tip_orientation=[0, 0, 0, 1.0], tip_velocity=[0.0] * 3)  # fmt: skip
    sink.write(KEYS.arm_state(), encode(arm), 1)
    sink.close()
    with pytest.raises(ReplayError, match="arm.mcap: no BioTacFrame messages"):
        open_replay(arm_only)
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(b"\x89MCAQ" + b"\x00" * 64)
    with pytest.raises(ReplayError, match="junk.mcap: not an MCAP file"):
        open_replay(junk)


# -- counts and bad paths --------------------------------------------------------------------
def test_counts_are_rounded_to_whole_counts_and_clipped_to_12_bits():
    x = np.full((2, 44), 100.0)
    x[0, :4] = [4095.6, -0.3, 12.5, 7.49]
    x[1, 0] = 9000.0
    counts, adjusted = to_counts(x, "test")
    assert counts[0, :4].tolist() == [ADC_MAX, 0, 12, 7] and counts[1, 0] == ADC_MAX
    assert adjusted == 5 and counts.dtype == np.int64 and not counts.flags.writeable
    with pytest.raises(ReplayError, match="test: non-finite counts"):
        to_counts(np.full((1, 44), np.nan), "test")
    with pytest.raises(ReplayError, match=r"shape \(3, 43\)"):
        to_counts(np.zeros((3, 43)), "test")
    assert FRAME_PERIOD_NS == 10_000_000


def test_bad_paths_are_one_line_replay_errors(tmp_path):
    with pytest.raises(ReplayError, match="nowhere: no such file or directory"):
        open_replay(tmp_path / "nowhere")
    (tmp_path / "notes.txt").write_text("hello")
    with pytest.raises(ReplayError, match="notes.txt: not a replay source"):
        open_replay(tmp_path / "notes.txt")
    (tmp_path / "empty").mkdir()
    with pytest.raises(ReplayError, match="empty: no real recordings"):
        open_replay(tmp_path / "empty")
    (tmp_path / "bad.h5").write_bytes(b"\x89HDF\r\n\x1a\n" + b"\x00" * 40)
    with pytest.raises(ReplayError, match="bad.h5: not a readable HDF5 file"):
        open_replay(tmp_path / "bad.h5")
    (tmp_path / "x_1_bio.csv").write_text("timestamp,tdc\n1,2\n")
    with pytest.raises(ReplayError, match="x_1_bio.csv: missing columns"):
        open_replay(tmp_path / "x_1_bio.csv")
