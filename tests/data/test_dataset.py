"""Trial file format, manifest, labels and split: determinism and clear errors."""

import json

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from slipguard.constants import LABEL_NO_CONTACT, LABEL_SLIP, LABEL_STATIC
from slipguard.data.dataset import (
    FORMAT_VERSION,
    DatasetError,
    Trial,
    load_dataset,
    read_manifest,
    read_trial,
    trial_bytes,
    write_dataset,
    write_trial,
)
from slipguard.data.split import held_out_repetitions
from slipguard.tactile.labels import displacement_per_frame, label_frames


def make_trial(n=50, seed=0, trial_id="t0"):
    rng = np.random.default_rng(seed)
    return Trial(
        meta={"format_version": FORMAT_VERSION, "id": trial_id, "object": "box"},
        electrodes=rng.integers(3000, 3700, (n, 19)).astype(np.uint16),
        pac=rng.integers(2000, 2100, (n, 22)).astype(np.uint16),
        pdc=rng.integers(800, 900, n).astype(np.uint16),
        tdc=rng.integers(1900, 1950, n).astype(np.uint16),
        tac=rng.integers(2000, 2100, n).astype(np.uint16),
        baseline=rng.normal(2000, 10, 44),
        tip_position=rng.normal(0, 0.01, (n, 3)),
        label=rng.integers(-1, 2, n).astype(np.int8),
        slip_speed=rng.random(n),
    )


def test_round_trip_and_determinism(tmp_path):
    trial = make_trial()
    sha_a = write_trial(tmp_path / "a.npz", trial)
    sha_b = write_trial(tmp_path / "b.npz", make_trial())
    assert sha_a == sha_b
    assert (tmp_path / "a.npz").read_bytes() == (tmp_path / "b.npz").read_bytes()
    back = read_trial(tmp_path / "a.npz", sha_a)
    for name in Trial.ARRAYS:
        np.testing.assert_array_equal(getattr(back, name), getattr(trial, name))
    assert back.meta == trial.meta
    assert np.isnan(back.normal_force).all()  # real/unknown ground truth stays NaN


def test_npz_opens_with_numpy(tmp_path):
    write_trial(tmp_path / "a.npz", make_trial())
    with np.load(tmp_path / "a.npz") as z:
        assert z["electrodes"].shape == (50, 19)


def test_tared_is_raw_minus_baseline():
    trial = make_trial()
    raw = trial.raw()
    assert raw.shape == (50, 44)
    np.testing.assert_array_equal(raw[:, :19], trial.electrodes)
    np.testing.assert_array_equal(raw[:, 41], trial.pdc)
    np.testing.assert_allclose(trial.tared()[:, 43], trial.tac - trial.baseline[43])


def test_wrong_shape_rejected():
    with pytest.raises(DatasetError, match="electrodes"):
        t = make_trial()
        Trial(**{**t.__dict__, "electrodes": t.electrodes[:, :18]})


@pytest.mark.parametrize("cut", [0, 10, 200, -30])
def test_truncated_file_gives_clear_error(tmp_path, cut):
    data = trial_bytes(make_trial())
    (tmp_path / "t.npz").write_bytes(data[:cut])
    with pytest.raises(DatasetError, match="t.npz"):
        read_trial(tmp_path / "t.npz")


def test_checksum_mismatch_and_missing_file(tmp_path):
    sha = write_trial(tmp_path / "t.npz", make_trial())
    data = bytearray((tmp_path / "t.npz").read_bytes())
    data[len(data) // 2] ^= 0xFF
    (tmp_path / "t.npz").write_bytes(bytes(data))
    with pytest.raises(DatasetError, match="checksum"):
        read_trial(tmp_path / "t.npz", sha)
    with pytest.raises(DatasetError, match="cannot read"):
        read_trial(tmp_path / "missing.npz")


def test_manifest_errors(tmp_path):
    with pytest.raises(DatasetError, match="manifest"):
        read_manifest(tmp_path)
    (tmp_path / "manifest.json").write_text("{not json")
    with pytest.raises(DatasetError, match="JSON"):
        read_manifest(tmp_path)
    (tmp_path / "manifest.json").write_text(json.dumps({"format_version": 99, "trials": []}))
    with pytest.raises(DatasetError, match="format"):
        read_manifest(tmp_path)


def test_write_and_load_dataset(tmp_path):
    trials = [make_trial(seed=i, trial_id=f"t{i}") for i in range(3)]
    write_dataset(tmp_path, trials, source="test")
    loaded = load_dataset(tmp_path)
    assert [t.meta["id"] for t in loaded] == ["t0", "t1", "t2"]
    np.testing.assert_array_equal(loaded[2].pac, trials[2].pac)


def test_labels_hand_computed():
    pdc = np.array([0.0, 10.0, 10.0, 20.0, 3.0, 30.0])
    pos = np.zeros((6, 3))
    pos[2, 0] = 1e-4  # moved 0.1 mm between frames 1 and 2, then back at frame 3
    pos[5, 1] = 1e-5  # a 10 um move: below 5e-5 m
    labels = label_frames(pdc, pos)
    expected = [LABEL_NO_CONTACT, LABEL_STATIC, LABEL_SLIP, LABEL_SLIP, LABEL_NO_CONTACT,
                LABEL_STATIC]  # fmt: skip
    assert labels.tolist() == expected


@given(st.lists(st.tuples(st.floats(-1, 1), st.floats(-1, 1), st.floats(-1, 1)), min_size=1,
                max_size=40))  # fmt: skip
def test_displacement_properties(points):
    pos = np.array(points)
    dq = displacement_per_frame(pos)
    assert dq.shape == (len(pos),) and dq[0] == 0 and (dq >= 0).all()
    # moving the whole path rigidly changes nothing
    np.testing.assert_allclose(displacement_per_frame(pos + 3.0), dq, atol=1e-9)


def test_split_is_seeded_and_sized():
    a = held_out_repetitions(0, "box-slip-p050", 10)
    assert len(a) == 3 and a <= set(range(10))
    assert a == held_out_repetitions(0, "box-slip-p050", 10)
    others = {frozenset(held_out_repetitions(s, "box-slip-p050", 10)) for s in range(1, 8)}
    groups = {frozenset(held_out_repetitions(0, f"box-slip-p{p:03d}", 10)) for p in (20, 50, 80)}
    assert len(others | {frozenset(a)}) > 1 and len(groups) > 1
