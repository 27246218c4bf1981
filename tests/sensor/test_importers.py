"""Importers of the real BioTac recordings: the real files, broken copies, generated CSVs."""

from __future__ import annotations

import csv
import shutil
import tempfile
from pathlib import Path

import h5py
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from slipguard.constants import (
    DQ_THRESH_M,
    FEATURE_SIZE,
    FRAME_DT,
    LABEL_NO_CONTACT,
    LABEL_SLIP,
    LABEL_STATIC,
    LABEL_UNKNOWN,
    N_ELECTRODES,
    P_THRESH_COUNTS,
    PAC_PER_FRAME,
)
from slipguard.data import dataset
from slipguard.sensor import importers as im

PENN_FILES = ("cork.h5", "metal_bar.h5")
PENN_GROUPS_PER_FILE = 15
SLIDE_SAMPLES = [(m, n) for m in (1, 2, 3) for n in range(1, 11)]
# README "observed ranges" at rest, with slack for the "~": measured baselines span Pdc 786-864,
# Pac 2028-2058, electrodes 3050-3698 counts.
README_PDC_REST, README_PAC_REST, README_E_REST = (776, 860), (2030, 2055), (3100, 3700)
SLACK_PDC_PAC, SLACK_E = 10, 60


@pytest.fixture(scope="module")
def root(real_root: Path) -> Path:
    assert (real_root / im.PENN_DIR).is_dir() and (real_root / im.SLIDE_DIR).is_dir(), real_root
    return real_root


@pytest.fixture(scope="module")
def penn(root: Path) -> dict[str, list[dataset.Trial]]:
    return {name: im.import_penn(root / im.PENN_DIR / name) for name in PENN_FILES}


@pytest.fixture(scope="module")
def slide(root: Path) -> list[dataset.Trial]:
    return list(im.iter_slide(root / im.SLIDE_DIR))


def _bio_path(root: Path, material: int, sample: int) -> Path:
    return root / im.SLIDE_DIR / f"mat{material}" / f"mat{material}_{sample}_bio.csv"


# --- Penn HDF5 -------------------------------------------------------------------------------


def test_penn_one_trial_per_group_and_finger(penn: dict[str, list[dataset.Trial]]) -> None:
    for name, trials in penn.items():
        assert len(trials) == 2 * PENN_GROUPS_PER_FILE
        ids = {t.meta["id"] for t in trials}
        assert len(ids) == len(trials)
        assert {t.meta["finger"] for t in trials} == set(im.PENN_FINGERS)
        assert {t.meta["object"] for t in trials} == {name.removesuffix(".h5")}
        assert {t.meta["target_pdc"] for t in trials} == {100, 150, 200}


def test_penn_shapes_types_and_metadata(penn: dict[str, list[dataset.Trial]]) -> None:
    for trials in penn.values():
        for t in trials:
            assert 4000 <= t.n_frames <= 6500
            assert t.electrodes.shape == (t.n_frames, N_ELECTRODES)
            assert t.pac.shape == (t.n_frames, PAC_PER_FRAME)
            for arr in (t.electrodes, t.pac, t.pdc, t.tdc, t.tac):
                assert arr.dtype == np.uint16
            # 100 Hz frames against whole-second timestamps
            assert abs(t.n_frames * FRAME_DT - t.meta["duration_s"]) <= 2.0
            assert np.isnan(t.tip_position).all()
            assert t.meta["format_version"] == dataset.FORMAT_VERSION
            assert t.meta["source"] == "penn-haptics" and t.meta["procedure"] == "real"
            assert t.meta["p_thresh_counts"] == P_THRESH_COUNTS and t.meta["tared"] is False
            assert t.meta["file"].startswith("penn-haptics/") and t.meta["group"]


def test_penn_counts_match_the_hdf5_file(root: Path, penn: dict) -> None:
    trial = penn["metal_bar.h5"][7]  # second finger of the fourth group (sorted)
    with h5py.File(root / im.PENN_DIR / "metal_bar.h5", "r") as f:
        node = f[trial.meta["group"]][trial.meta["finger"]]
        assert trial.meta["finger"] == "finger_1"
        for key in ("electrodes", "pac", "pdc", "tdc", "tac"):
            np.testing.assert_array_equal(getattr(trial, key), node[key][()])


def test_penn_baseline_within_readme_rest_ranges(penn: dict) -> None:
    for trials in penn.values():
        for t in trials:
            b = t.baseline
            assert README_PDC_REST[0] - SLACK_PDC_PAC <= b[-3] <= README_PDC_REST[1] + SLACK_PDC_PAC
            pac = b[N_ELECTRODES : N_ELECTRODES + PAC_PER_FRAME]
            assert (pac >= README_PAC_REST[0] - SLACK_PDC_PAC).all()
            assert (pac <= README_PAC_REST[1] + SLACK_PDC_PAC).all()
            assert (b[:N_ELECTRODES] >= README_E_REST[0] - SLACK_E).all()
            assert (b[:N_ELECTRODES] <= README_E_REST[1] + SLACK_E).all()


def test_penn_labels_contact_unknown_and_squeeze_range(penn: dict) -> None:
    for trials in penn.values():
        for t in trials:
            assert set(np.unique(t.label)) == {LABEL_NO_CONTACT, LABEL_UNKNOWN}
            assert (t.label[: im.REST_BASELINE_FRAMES] == LABEL_NO_CONTACT).all()
            tared_pdc = t.tared()[:, -3]
            contact = t.label == LABEL_UNKNOWN
            assert (tared_pdc[contact] >= P_THRESH_COUNTS).all()
            assert (tared_pdc[~contact] < P_THRESH_COUNTS).all()
            # README: +100..+335 counts during squeezes
            assert 100 <= np.percentile(tared_pdc[contact], 95) <= 400


def test_trials_round_trip_through_the_dataset_format(penn: dict, slide: list, tmp_path) -> None:
    for trial in (penn["cork.h5"][0], slide[0]):
        path = tmp_path / "t.npz"
        sha = dataset.write_trial(path, trial)
        back = dataset.read_trial(path, sha)
        assert back.meta == trial.meta
        for name in dataset.Trial.ARRAYS:
            np.testing.assert_array_equal(getattr(back, name), getattr(trial, name))


# --- BioTac-slide CSV ------------------------------------------------------------------------


def test_slide_thirty_samples_with_metadata(slide: list[dataset.Trial]) -> None:
    assert [(t.meta["material"], t.meta["sample"]) for t in slide] == [
        (f"mat{m}", n) for m, n in SLIDE_SAMPLES
    ]
    for t in slide:
        assert 500 <= t.n_frames <= 900
        assert t.meta["source"] == "biotac-slide" and t.meta["procedure"] == "real"
        assert t.meta["tared"] is True and t.meta["format_version"] == dataset.FORMAT_VERSION
        assert t.meta["dq_thresh_m"] == DQ_THRESH_M
        assert t.meta["p_thresh_counts"] == P_THRESH_COUNTS
        np.testing.assert_array_equal(t.baseline, np.zeros(FEATURE_SIZE))
        assert np.isfinite(t.tip_position).all()
        # positions of an arm workspace in metres, the slide along x of ~0.1-0.2 m
        assert np.abs(t.tip_position).max() < 2.0
        assert 0.05 < np.ptp(t.tip_position[:, 0]) < 0.3


def test_slide_labels_mostly_slip(slide: list[dataset.Trial]) -> None:
    labels = np.concatenate([t.label for t in slide])
    assert set(np.unique(labels)) <= {LABEL_NO_CONTACT, LABEL_STATIC, LABEL_SLIP}
    assert np.mean(labels == LABEL_SLIP) > 0.8
    for t in slide:
        assert np.mean(t.label == LABEL_SLIP) > 0.5
        np.testing.assert_array_equal(t.label == LABEL_NO_CONTACT, t.pdc < P_THRESH_COUNTS)


def test_slide_counts_match_a_csv_module_parse(root: Path, slide: list) -> None:
    path = _bio_path(root, 2, 7)
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    header, body = rows[0], np.array([r[: len(rows[0])] for r in rows[1:]], dtype=float)
    trial = next(t for t in slide if t.meta["id"] == "slide/mat2_7")
    col = {name: i for i, name in enumerate(header)}
    np.testing.assert_array_equal(trial.pdc, body[:, col["pdc"]])
    np.testing.assert_array_equal(trial.tac, body[:, col["tac"]])
    np.testing.assert_array_equal(trial.pac[:, 21], body[:, col["pac22"]])
    np.testing.assert_array_equal(trial.electrodes[:, 0], body[:, col["ele1"]])
    np.testing.assert_array_equal(trial.electrodes[:, 18], body[:, col["ele19"]])


def test_import_real_reads_everything(root: Path) -> None:
    trials = im.import_real(root)
    sources = [t.meta["source"] for t in trials]
    assert sources.count("penn-haptics") == 2 * 2 * PENN_GROUPS_PER_FILE
    assert sources.count("biotac-slide") == len(SLIDE_SAMPLES)


# --- bad files -------------------------------------------------------------------------------


def _raises(fn, *args, match: str) -> str:
    with pytest.raises(im.RecordingError, match=match) as info:
        fn(*args)
    message = str(info.value)
    assert "\n" not in message
    return message


@pytest.mark.parametrize("fraction", [0.02, 0.5, 0.98])
def test_truncated_hdf5_is_a_clear_error(root: Path, tmp_path: Path, fraction: float) -> None:
    data = (root / im.PENN_DIR / "cork.h5").read_bytes()
    bad = tmp_path / "cork.h5"
    bad.write_bytes(data[: int(len(data) * fraction)])
    message = _raises(im.import_penn, bad, match="cork.h5")
    assert "HDF5" in message or "cannot read" in message


@pytest.mark.parametrize("where", [0.1, 0.5, 0.9])
def test_corrupt_hdf5_is_a_clear_error(root: Path, tmp_path: Path, where: float) -> None:
    data = bytearray((root / im.PENN_DIR / "cork.h5").read_bytes())
    start = int(len(data) * where)
    data[start : start + 50_000] = bytes(50_000)  # a zeroed block, same file size
    bad = tmp_path / "cork.h5"
    bad.write_bytes(bytes(data))
    _raises(im.import_penn, bad, match="cork.h5.*corrupt HDF5")


def test_not_an_hdf5_file_and_missing_paths(tmp_path: Path) -> None:
    text = tmp_path / "notes.h5"
    text.write_text("not hdf5\n")
    _raises(im.import_penn, text, match="not a readable HDF5 file")
    _raises(im.import_penn, tmp_path / "absent.h5", match="absent.h5: no such file")
    _raises(im.import_slide_sample, tmp_path / "mat1_1_bio.csv", match="no such file")
    _raises(im.import_real, tmp_path / "nowhere", match="no real recordings")
    _raises(im.import_slide_sample, tmp_path / "mat1_1_cp.csv", match="not a \\*_bio.csv")


def _write_penn(path: Path, pdc: np.ndarray, drop: str | None = None) -> None:
    """A one-group file in the Penn layout (finger_1 a copy of finger_0)."""
    n = len(pdc)
    with h5py.File(path, "w") as f:
        g = f.create_group("thing_pdc100_1cm_01")
        g["timestamps"] = 1_342_570_000 + np.arange(n) // 100
        for finger in im.PENN_FINGERS:
            h = g.create_group(finger)
            arrays = {
                "electrodes": np.full((n, N_ELECTRODES), 3400),
                "pac": np.full((n, PAC_PER_FRAME), 2048),
                "pdc": pdc,
                "tdc": np.full(n, 1900),
                "tac": np.full(n, 2040),
            }
            for key, value in arrays.items():
                if key != drop:
                    h[key] = np.asarray(value, dtype=np.int64)


def test_penn_layout_labels_and_baseline(tmp_path: Path) -> None:
    pdc = np.concatenate([np.full(150, 800), np.full(50, 900), np.full(30, 805)])
    pdc[10] = 806  # a rest glitch: the median ignores it
    _write_penn(tmp_path / "thing.h5", pdc)
    t0, t1 = im.import_penn(tmp_path / "thing.h5")
    assert t0.meta["object"] == "thing" and t1.meta["finger"] == "finger_1"
    assert t0.baseline[-3] == 800 and t0.baseline[0] == 3400 and t0.baseline[-1] == 2040
    expected = np.full(230, LABEL_NO_CONTACT)
    expected[150:200] = LABEL_UNKNOWN
    np.testing.assert_array_equal(t0.label, expected)


def test_penn_bad_contents(tmp_path: Path) -> None:
    path = tmp_path / "thing.h5"
    _write_penn(path, np.concatenate([np.full(150, 800), np.full(10, 5000)]))
    _raises(im.import_penn, path, match="outside the 12-bit range")
    _write_penn(path, np.full(150, 800), drop="tac")
    _raises(im.import_penn, path, match="has no 'tac' dataset")
    _write_penn(path, np.full(50, 800))
    _raises(im.import_penn, path, match="need 100")
    _write_penn(path, np.concatenate([np.full(50, 800), np.full(100, 900)]))
    _raises(im.import_penn, path, match="no rest")


def _copy_sample(root: Path, dest: Path, which: tuple[str, ...] = ("bio", "cp", "cv")) -> Path:
    for kind in which:
        shutil.copy(_bio_path(root, 1, 3).with_name(f"mat1_3_{kind}.csv"), dest)
    return dest / "mat1_3_bio.csv"


def test_csv_with_a_missing_column(root: Path, tmp_path: Path) -> None:
    bio = _copy_sample(root, tmp_path)
    rows = [line.split(",") for line in bio.read_text().splitlines()]
    drop = rows[0].index("pdc")
    bio.write_text("\n".join(",".join(r[:drop] + r[drop + 1 :]) for r in rows) + "\n")
    message = _raises(im.import_slide_sample, bio, match="missing columns \\['pdc'\\]")
    assert "mat1_3_bio.csv" in message


def test_csv_missing_sibling(root: Path, tmp_path: Path) -> None:
    bio = _copy_sample(root, tmp_path, ("bio", "cp"))
    _raises(im.import_slide_sample, bio, match="mat1_3_cv.csv: no such file")
    (tmp_path / "mat1_3_cp.csv").unlink()
    _raises(im.import_slide_sample, bio, match="mat1_3_cp.csv: no such file")


def test_truncated_csv(root: Path, tmp_path: Path) -> None:
    bio = _copy_sample(root, tmp_path)
    data = bio.read_text()
    bio.write_text(data[: len(data) - 60])  # cuts the last row in the middle
    _raises(im.import_slide_sample, bio, match="mat1_3_bio.csv: malformed or truncated")
    bio.write_text(data.splitlines()[0] + "\n")
    _raises(im.import_slide_sample, bio, match="no data rows")


def test_csv_bad_values(root: Path, tmp_path: Path) -> None:
    bio = _copy_sample(root, tmp_path)
    lines = bio.read_text().splitlines()
    fields = lines[5].split(",")
    fields[3] = "5000"
    bio.write_text("\n".join([*lines[:5], ",".join(fields), *lines[6:]]) + "\n")
    _raises(im.import_slide_sample, bio, match="outside the 12-bit range")
    fields[3] = "7"
    lines[5], lines[6] = lines[6], ",".join(fields)  # timestamps out of order
    bio.write_text("\n".join(lines) + "\n")
    _raises(im.import_slide_sample, bio, match="not strictly increasing")


# --- property test on generated CSVs ---------------------------------------------------------

_T0 = 1_581_072_654.0


@st.composite
def slide_sample(draw):
    """Small bio/cp/cv tables with the quirks of the real files; cv at a constant velocity."""
    n_bio, n_cp, n_cv = (draw(st.integers(1, 25)) for _ in range(3))
    dts = st.floats(0.002, 0.02, allow_nan=False)
    stamps = [
        np.cumsum(draw(st.lists(dts, min_size=k, max_size=k))) + _T0 + draw(dts)
        for k in (n_bio, n_cp, n_cv)
    ]
    # tdc, tac, pdc anywhere in 12 bits; Pac and electrodes as low as tared counts must be
    row = st.tuples(
        st.lists(st.integers(0, 4095), min_size=3, max_size=3),
        st.lists(st.integers(0, im.UNTARED_MEDIAN_COUNTS), min_size=41, max_size=41),
    ).map(lambda parts: parts[0] + parts[1])
    counts = np.array(draw(st.lists(row, min_size=n_bio, max_size=n_bio)))
    pos = np.array(
        draw(
            st.lists(
                st.lists(st.floats(-1, 1), min_size=3, max_size=3), min_size=n_cp, max_size=n_cp
            )
        )
    )
    speed = draw(st.sampled_from([0.0, 0.001, 0.0049, 0.0051, 0.02, 0.05]))
    direction = draw(st.sampled_from([(1, 0, 0), (0, -1, 0), (0.6, 0, 0.8)]))
    return stamps, counts, pos, speed * np.asarray(direction)


def _rows(*columns) -> str:
    """CSV body: one row per element of the columns (exact repr of every float)."""
    return "".join(",".join(map(repr, row)) + "\n" for row in zip(*columns, strict=True))


def _write_sample(folder: Path, stamps, counts, pos, velocity) -> Path:
    """bio rows end in a comma, the cp header has ' ow', cv angular parts are -nan."""
    t_bio, t_cp, t_cv = (s.tolist() for s in stamps)
    bio = folder / "mat9_4_bio.csv"
    body = _rows(t_bio, *counts.T.tolist()).replace("\n", ",\n")
    bio.write_text(",".join(im.BIO_COLUMNS) + "\n" + body)
    quat = [[0.0, 0.7071, 0.0, 0.7071]] * len(t_cp)
    cp_body = _rows(t_cp, *pos.T.tolist(), *np.array(quat).T.tolist())
    (folder / "mat9_4_cp.csv").write_text("timestamp,posx,posy,posz,ox,oy,oz, ow\n" + cp_body)
    vel = [velocity.tolist()] * len(t_cv)
    cv_body = _rows(t_cv, *np.array(vel).T.tolist()).replace("\n", ",-nan,-nan,nan\n")
    (folder / "mat9_4_cv.csv").write_text("timestamp,x,y,z,a,b,c\n" + cv_body)
    return bio


@settings(max_examples=60, deadline=None)
@given(slide_sample())
def test_csv_parsing_and_resampling_property(sample) -> None:
    stamps, counts, pos, velocity = sample
    with tempfile.TemporaryDirectory() as tmp:
        trial = im.import_slide_sample(_write_sample(Path(tmp), stamps, counts, pos, velocity))
    n = len(counts)
    assert trial.n_frames == n and trial.meta["material"] == "mat9" and trial.meta["sample"] == 4
    np.testing.assert_array_equal(trial.tdc, counts[:, 0])
    np.testing.assert_array_equal(trial.tac, counts[:, 1])
    np.testing.assert_array_equal(trial.pdc, counts[:, 2])
    np.testing.assert_array_equal(trial.pac, counts[:, 3 : 3 + PAC_PER_FRAME])
    np.testing.assert_array_equal(trial.electrodes, counts[:, 3 + PAC_PER_FRAME :])
    # linear resampling stays within the cp positions and holds the ends outside their span
    t_bio, t_cp, _ = stamps
    assert (trial.tip_position >= pos.min(axis=0) - 1e-12).all()
    assert (trial.tip_position <= pos.max(axis=0) + 1e-12).all()
    np.testing.assert_array_equal(
        trial.tip_position[t_bio <= t_cp[0]],
        np.broadcast_to(pos[0], (np.count_nonzero(t_bio <= t_cp[0]), 3)),
    )
    np.testing.assert_array_equal(
        trial.tip_position[t_bio >= t_cp[-1]],
        np.broadcast_to(pos[-1], (np.count_nonzero(t_bio >= t_cp[-1]), 3)),
    )
    # constant cv velocity: every contact frame is slip iff |v| dt exceeds the §3.3 threshold
    moving = np.linalg.norm(velocity) * FRAME_DT > DQ_THRESH_M
    expected = np.where(
        counts[:, 2] < P_THRESH_COUNTS, LABEL_NO_CONTACT, LABEL_SLIP if moving else LABEL_STATIC
    )
    np.testing.assert_array_equal(trial.label, expected)


# --- where the recordings are: a folder of both, of one format, or one file -----------------
def test_the_real_recordings_are_found_in_every_form_a_path_can_name(root: Path, tmp_path: Path):
    penn, slide = im.locate_real(root)
    assert [p.name for p in penn] == sorted(PENN_FILES) and len(slide) == len(SLIDE_SAMPLES)
    assert im.locate_real(root / im.PENN_DIR) == (penn, [])
    assert im.locate_real(root / im.SLIDE_DIR) == ([], slide)
    assert im.locate_real(penn[0]) == ([penn[0]], [])
    assert im.locate_real(slide[0]) == ([], [slide[0]])
    assert len(im.import_real(slide[0])) == 1
    assert len(im.import_real(penn[0])) == len(im.import_penn(penn[0])) > 0
    with pytest.raises(im.RecordingError, match="--real PATH"):
        im.locate_real(tmp_path)  # nothing there: the message says what to give
    (tmp_path / "notes.txt").write_text("x")
    with pytest.raises(im.RecordingError, match="neither a Penn"):
        im.locate_real(tmp_path / "notes.txt")


# --- untared counts in the tared slide format -----------------------------------------------
# CSV column order of the counts (tdc, tac, pdc, pac1..22, ele1..19) as indices into x_t (eq. 2)
_CSV_FROM_X = [N_ELECTRODES + PAC_PER_FRAME + 1, N_ELECTRODES + PAC_PER_FRAME + 2,
               N_ELECTRODES + PAC_PER_FRAME, *range(N_ELECTRODES, N_ELECTRODES + PAC_PER_FRAME),
               *range(N_ELECTRODES)]  # fmt: skip


def _penn_rest(root: Path) -> np.ndarray:
    """A real rest baseline in x_t order: the first Penn trial's."""
    return next(im.iter_penn(root / im.PENN_DIR / "cork.h5")).baseline


def _untare(bio: Path, rest: np.ndarray, channels: slice = slice(None)) -> None:
    """Rewrite a slide bio CSV as raw counts: rest levels added back to (some) count columns."""
    add = np.zeros(FEATURE_SIZE)
    add[channels] = np.rint(rest[channels])
    add = add[_CSV_FROM_X]
    lines = bio.read_text().splitlines()
    out = [lines[0]]
    for line in lines[1:]:
        stamp, *values = line.removesuffix(",").split(",")
        raw = np.minimum(np.array(values, dtype=float) + add, 4095).astype(int)
        out.append(",".join([stamp, *map(str, raw)]) + ",")
    bio.write_text("\n".join(out) + "\n")


def test_untared_threshold_sits_between_real_tared_and_raw_levels(slide: list, root: Path):
    tared = max(max(np.median(t.electrodes), np.median(t.pac)) for t in slide)
    rest = _penn_rest(root)[: N_ELECTRODES + PAC_PER_FRAME]
    assert 10 * tared < im.UNTARED_MEDIAN_COUNTS < rest.min() / 2


def test_raw_counts_in_a_slide_csv_are_refused(root: Path, tmp_path: Path) -> None:
    bio = _copy_sample(root, tmp_path)
    assert im.import_slide_sample(bio).meta["tared"] is True  # the tared copy is accepted
    _untare(bio, _penn_rest(root))
    message = _raises(im.import_slide_sample, bio, match="untared raw counts")
    assert str(bio) in message and "electrode median" in message and "Pac median" in message
    electrode_median = float(message.split("electrode median ")[1].split(",")[0])
    assert README_E_REST[0] - SLACK_E <= electrode_median <= README_E_REST[1] + SLACK_E


def test_untared_pac_alone_is_refused_and_named(root: Path, tmp_path: Path) -> None:
    bio = _copy_sample(root, tmp_path)
    _untare(bio, _penn_rest(root), slice(N_ELECTRODES, N_ELECTRODES + PAC_PER_FRAME))
    message = _raises(im.import_slide_sample, bio, match="untared raw counts")
    assert "Pac median" in message and "electrode median" not in message


def test_import_real_refuses_a_raw_csv_and_keeps_what_it_wrote(
    root: Path, tmp_path: Path, capsys: pytest.CaptureFixture
) -> None:
    from slipguard import cli

    good, mixed, out = tmp_path / "good" / "mat1", tmp_path / "mixed" / "mat1", tmp_path / "out"
    good.mkdir(parents=True)
    mixed.mkdir(parents=True)
    _copy_sample(root, good)
    for kind in ("bio", "cp", "cv"):  # mat1_2 (good), then mat1_3 (raw): read in that order
        shutil.copy(_bio_path(root, 1, 2).with_name(f"mat1_2_{kind}.csv"), mixed)
    _untare(_copy_sample(root, mixed), _penn_rest(root))
    assert cli.main(["import-real", "--real", str(good.parent), "--out", str(out)]) == 0
    before = {p: p.read_bytes() for p in out.rglob("*") if p.is_file()}
    capsys.readouterr()
    assert cli.main(["import-real", "--real", str(mixed.parent), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "error:" in err and "mat1_3_bio.csv: untared raw counts" in err
    assert {p: p.read_bytes() for p in out.rglob("*") if p.is_file()} == before
    assert [t.meta["id"] for t in dataset.load_dataset(out)] == ["slide/mat1_3"]


# --- the rectified flag, from the import to the features ------------------------------------


def test_rectified_flag_in_every_real_trial_and_its_warning(penn: dict, slide: list) -> None:
    trials = penn["cork.h5"]
    assert all(t.meta["rectified"] is False for t in trials)
    assert all(t.meta["rectified"] is True for t in slide)
    assert dataset.rectified_warning(trials) is None
    note = dataset.rectified_warning([*trials, *slide])
    assert note is not None and "\n" not in note
    assert f"biotac-slide ({len(slide)} trials)" in note and "penn-haptics (" not in note
    assert "per-frame signed changes" in note and "not comparable" in note


def test_import_real_says_a_source_is_rectified(
    root: Path, tmp_path: Path, capsys: pytest.CaptureFixture
) -> None:
    from slipguard import cli

    out = tmp_path / "out"
    assert cli.main(["import-real", "--real", str(root / im.SLIDE_DIR), "--out", str(out)]) == 0
    err = capsys.readouterr().err.strip()
    assert err.startswith("slipguard import-real: warning:") and "\n" not in err
    assert f"biotac-slide ({len(SLIDE_SAMPLES)} trials)" in err
    assert all(t.meta["rectified"] for t in dataset.load_dataset(out))  # stored with the data
    penn_file = str(root / im.PENN_DIR / "cork.h5")
    assert cli.main(["import-real", "--real", penn_file, "--out", str(tmp_path / "p")]) == 0
    assert capsys.readouterr().err == ""


def test_train_on_imported_slide_trials_says_they_are_rectified(
    slide: list, tmp_path: Path, capsys: pytest.CaptureFixture
) -> None:
    from dataclasses import replace

    from slipguard import cli

    trials = [
        replace(t, meta=t.meta | {"split": "test" if t.meta["sample"] > 7 else "train"})
        for t in slide
        if t.meta["material"] == "mat1"
    ]
    dataset.write_dataset(tmp_path / "d", trials, source="real")
    argv = ["train", "--dataset", str(tmp_path / "d"), "--registry", str(tmp_path / "r"), "--quick"]
    assert cli.main(argv) == 0
    err = capsys.readouterr().err
    assert "slipguard train: warning: rectified counts from biotac-slide (10 trials)" in err
    assert len(list((tmp_path / "r").glob("*/model.onnx"))) == 4  # features computed, models fit


def test_training_on_real_recordings_is_a_one_line_error(
    root: Path, tmp_path: Path, capsys: pytest.CaptureFixture
) -> None:
    """import-real output has no train/test split: train and evaluate say so in one line, no
    traceback; evaluate warns first that the counts are rectified (the features path)."""
    from slipguard import cli

    data = tmp_path / "d"
    assert cli.main(["import-real", "--real", str(root / im.SLIDE_DIR), "--out", str(data)]) == 0
    capsys.readouterr()
    for argv in (
        ["train", "--dataset", str(data), "--registry", str(tmp_path / "r"), "--quick"],
        ["evaluate", "--dataset", str(data), "--out", str(tmp_path / "e"), "--quick"],
    ):
        assert cli.main(argv) == 2
        err = capsys.readouterr().err
        if argv[0] == "evaluate":  # it loads the trials itself, so it warns before it refuses
            assert "slipguard evaluate: warning: rectified counts from biotac-slide" in err
        lines = [line for line in err.splitlines() if "warning" not in line]
        assert len(lines) == 1 and "not a training dataset" in lines[0], lines
    assert not (tmp_path / "e").exists()  # nothing written
