"""Importers for the real BioTac recordings in ``../shared/data/real`` (read in place).

Two formats (see ``data/real/README.md``), both turned into `slipguard.data.dataset.Trial`s:

- Penn haptics HDF5 (``penn-haptics/<object>.h5``): one Trial per (trial group, finger). Raw
  12-bit counts; the rest baseline is the per-channel median of the first
  `REST_BASELINE_FRAMES` frames, checked to be contact-free. No kinematics: tip_position is
  NaN and contact frames get `LABEL_UNKNOWN` (no slip label can be derived).
- BioTac-slide CSV (``biotac-slide/matX/matX_N_{bio,cp,cv}.csv``): counts already tared by the
  dataset authors (and rectified: |x - rest|, so all >= 0), stored with baseline 0. The cp
  positions and cv velocities are resampled onto the bio timestamps (linear interpolation,
  held constant outside their time span); frames are labelled by §3.3 from the cv speed.
  A file of untared raw counts is refused (`UNTARED_MEDIAN_COUNTS`).

Every trial's meta says `tared` and `rectified`; `slipguard.data.dataset.rectified_warning`
is the line that import-real, train and evaluate print for rectified trials.

Every problem with a file (missing, truncated, corrupt, wrong columns, counts out of 12-bit
range, untared counts in the tared slide format) raises `RecordingError` with one line naming
the file and the problem.
"""

from __future__ import annotations

import re
from collections.abc import Iterator
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from slipguard.constants import (
    ADC_MAX,
    DQ_THRESH_M,
    FEATURE_SIZE,
    LABEL_NO_CONTACT,
    LABEL_UNKNOWN,
    N_ELECTRODES,
    P_THRESH_COUNTS,
    PAC_PER_FRAME,
)
from slipguard.data import dataset
from slipguard.data.paths import ENV_REAL_DATA, real_data_dir
from slipguard.errors import UserError
from slipguard.extras import need

if TYPE_CHECKING:
    import h5py
from slipguard.tactile.labels import label_from_velocity

PENN_DIR, SLIDE_DIR = "penn-haptics", "biotac-slide"
PENN_FINGERS = ("finger_0", "finger_1")
PENN_CHANNELS = {
    "electrodes": (N_ELECTRODES,),
    "pac": (PAC_PER_FRAME,),
    "pdc": (),
    "tdc": (),
    "tac": (),
}
# Rest baseline of a raw recording (Penn, a lab's bag or CSV): the median of its first frames
# (1 s at 100 Hz). Every trial
# starts with the finger in the air for several seconds (README: the first tap is near frame
# 750), and the median ignores the odd glitch. `rest_baseline` rejects a window that is not rest.
REST_BASELINE_FRAMES = 100
# Largest median (over a file's frames) of the electrode and of the Pac counts that a tared slide
# file can hold. Tared counts are deviations from rest: the 30 real files have medians of
# 2-9 counts (electrodes) and 52-88 (Pac, rectified sliding), and the largest tared electrode
# change on a real BioTac is ~300-500 counts (strong sliding contact, README). Untared 12-bit
# counts sit at rest levels instead: electrodes ~3100-3700, Pac ~2030-2055 (the AC channel's
# mid-scale). 1000 is over 10x any real tared median and under half of any raw rest level.
UNTARED_MEDIAN_COUNTS = 1000

BIO_COLUMNS = (
    "timestamp",
    "tdc",
    "tac",
    "pdc",
    *(f"pac{i}" for i in range(1, PAC_PER_FRAME + 1)),
    *(f"ele{i}" for i in range(1, N_ELECTRODES + 1)),
)

CP_COLUMNS = ("timestamp", "posx", "posy", "posz", "ox", "oy", "oz", "ow")
CV_COLUMNS = ("timestamp", "x", "y", "z", "a", "b", "c")
_PENN_GROUP = re.compile(r"^(?P<object>.+)_pdc(?P<pdc>\d+)_(?P<dist>[^_]+)_(?P<rep>\d+)$")
_SLIDE_NAME = re.compile(r"^(?P<material>[^_]+)_(?P<sample>\d+)_bio\.csv$")


class RecordingError(UserError, ValueError):
    """A real recording that is missing, truncated, corrupt or not in the expected layout."""


# --- shared helpers -------------------------------------------------------------------------


def checked_counts(values: np.ndarray, where: str) -> np.ndarray:
    """Raw counts as uint16 after checking they are whole numbers within 0..ADC_MAX."""
    values = np.asarray(values)
    if values.size == 0:
        return values.astype(np.uint16)
    if values.dtype.kind == "f" and not np.array_equal(values, np.round(values)):
        raise RecordingError(f"{where}: counts are not whole numbers (or not finite)")
    lo, hi = values.min(), values.max()
    if lo < 0 or hi > ADC_MAX:
        raise RecordingError(
            f"{where}: counts {lo:.0f}..{hi:.0f} outside the 12-bit range 0..{ADC_MAX}"
        )
    return values.astype(np.uint16)


def _first_line(err: BaseException) -> str:
    """First line of an exception's message (KeyError's without its quotes)."""
    text = str(err.args[0] if err.args else "").strip()
    return text.splitlines()[0] if text else type(err).__name__


def base_meta(source: str, file: str, tared: bool, rectified: bool) -> dict[str, Any]:
    return {
        "format_version": dataset.FORMAT_VERSION,
        "source": source,
        "procedure": "real",
        "file": file,
        "tared": tared,
        "rectified": rectified,
        "p_thresh_counts": P_THRESH_COUNTS,
    }


# --- Penn haptics HDF5 ----------------------------------------------------------------------


_H5_ERRORS = (OSError, KeyError, RuntimeError, ValueError)  # what h5py raises on corrupt files


def _h5py():
    """h5py, imported when a Penn file is read (the `data` extra)."""
    need("h5py", "data", "reading the Penn HDF5 recordings")
    import h5py

    return h5py


def _read_penn_array(group: h5py.Group, key: str, where: str) -> np.ndarray:
    if key not in group:
        raise RecordingError(f"{where}: has no {key!r} dataset")
    node = group[key]
    if not isinstance(node, _h5py().Dataset):
        raise RecordingError(f"{where}/{key}: is not a dataset")
    return node[()]


def _read_penn_group(h5: h5py.File, group: str, path: Path) -> tuple[np.ndarray, dict]:
    """(timestamps, {finger: {channel: array}}) of one trial group; h5py errors pass through."""
    node = h5[group]
    stamps = _read_penn_array(node, "timestamps", f"{path}:{group}")
    fingers = {}
    for finger in PENN_FINGERS:
        if finger not in node:
            raise RecordingError(f"{path}:{group}: has no {finger!r} group")
        where = f"{path}:{group}/{finger}"
        fingers[finger] = {k: _read_penn_array(node[finger], k, where) for k in PENN_CHANNELS}
    return stamps, fingers


def rest_baseline(x: np.ndarray, where: str) -> np.ndarray:
    """Per-channel median of the first REST_BASELINE_FRAMES rows of x_t (eq. 2 order), if rest."""
    if len(x) < REST_BASELINE_FRAMES:
        raise RecordingError(
            f"{where}: only {len(x)} frames, need {REST_BASELINE_FRAMES} for the rest baseline"
        )
    window = x[:REST_BASELINE_FRAMES]
    baseline = np.median(window, axis=0)
    swing = np.abs(window[:, -3] - baseline[-3]).max()
    if swing >= P_THRESH_COUNTS:
        raise RecordingError(
            f"{where}: Pdc moves {swing:.0f} counts in the first "
            f"{REST_BASELINE_FRAMES} frames, no rest to take a baseline from"
        )
    return baseline


def _penn_trial(
    path: Path, group: str, finger: str, arrays: dict[str, np.ndarray], stamps: np.ndarray
) -> dataset.Trial:
    """One finger of one Penn trial group as a Trial (labels: no contact / unknown)."""
    file, where = f"{path.parent.name}/{path.name}", f"{path}:{group}/{finger}"
    n = len(arrays["pdc"])
    for key, tail in PENN_CHANNELS.items():
        if arrays[key].shape != (n, *tail):
            raise RecordingError(f"{where}/{key}: shape {arrays[key].shape}, expected {(n, *tail)}")
    if stamps.shape != (n,):
        raise RecordingError(f"{where}: {len(stamps)} timestamps for {n} frames")
    counts = {key: checked_counts(arrays[key], f"{where}/{key}") for key in PENN_CHANNELS}
    x = np.column_stack([counts[k] for k in ("electrodes", "pac", "pdc", "tdc", "tac")])
    baseline = rest_baseline(x.astype(np.float64), where)
    tared_pdc = counts["pdc"] - baseline[-3]
    label = np.where(tared_pdc < P_THRESH_COUNTS, LABEL_NO_CONTACT, LABEL_UNKNOWN).astype(np.int8)
    parsed = _PENN_GROUP.match(group)
    meta = base_meta("penn-haptics", file, tared=False, rectified=False) | {
        "id": f"penn/{group}/{finger}",
        "group": group,
        "finger": finger,
        "object": parsed["object"] if parsed else Path(file).stem,
        "target_pdc": int(parsed["pdc"]) if parsed else None,
        "baseline": f"median of the first {REST_BASELINE_FRAMES} frames (rest)",
        "dq_thresh_m": None,
        "labels": "-1 no contact, -2 contact (slip unknown)",
        "start_unix_s": int(stamps[0]) if n else None,
        "duration_s": int(stamps[-1] - stamps[0]) if n else None,
        "timestamp_resolution_s": 1.0,
    }
    return dataset.Trial(
        meta=meta, **counts, baseline=baseline, tip_position=np.full((n, 3), np.nan), label=label
    )


def iter_penn(path: Path | str) -> Iterator[dataset.Trial]:
    """Trials of one Penn haptics HDF5 file, group by group (sorted), finger_0 then finger_1."""
    path = Path(path)
    h5py = _h5py()
    try:
        h5 = h5py.File(path, "r")
    except FileNotFoundError:
        raise RecordingError(f"{path}: no such file") from None
    except OSError as err:
        raise RecordingError(f"{path}: not a readable HDF5 file ({_first_line(err)})") from None
    with h5:
        try:
            groups = sorted(k for k in h5 if isinstance(h5[k], h5py.Group))
        except _H5_ERRORS as err:
            raise RecordingError(f"{path}: corrupt HDF5 file ({_first_line(err)})") from None
        if not groups:
            raise RecordingError(f"{path}: no trial groups in the file")
        for group in groups:
            try:
                stamps, fingers = _read_penn_group(h5, group, path)
            except RecordingError:
                raise
            except _H5_ERRORS as err:
                raise RecordingError(
                    f"{path}:{group}: corrupt HDF5 data ({_first_line(err)})"
                ) from None
            for finger, arrays in fingers.items():
                yield _penn_trial(path, group, finger, arrays, stamps)


def import_penn(path: Path | str) -> list[dataset.Trial]:
    """All trials of one Penn haptics HDF5 file (2 per trial group: one per finger)."""
    return list(iter_penn(path))


# --- BioTac-slide CSV -----------------------------------------------------------------------


def read_csv(path: Path | str, columns: tuple[str, ...]) -> np.ndarray:
    """Numeric body of a slide CSV as float64 (rows, len(columns)), header checked.

    Quirks of the files: header names may carry spaces (``" ow"``), data rows of the bio files
    end in a trailing comma, and the cv angular columns hold ``-nan``.
    """
    path = Path(path)
    try:
        lines = path.read_text().splitlines()
    except FileNotFoundError:
        raise RecordingError(f"{path}: no such file") from None
    except (OSError, UnicodeDecodeError) as err:
        raise RecordingError(f"{path}: cannot read ({_first_line(err)})") from None
    if not lines:
        raise RecordingError(f"{path}: empty file")
    header = [name.strip() for name in lines[0].strip().removesuffix(",").split(",")]
    if header != list(columns):
        missing = [c for c in columns if c not in header]
        extra = [c for c in header if c not in columns]
        problem = (
            f"missing columns {missing}"
            if missing
            else f"unexpected columns {extra}"
            if extra
            else "columns out of order"
        )
        raise RecordingError(f"{path}: {problem} (expected {','.join(columns)})")
    body = [line.strip().removesuffix(",") for line in lines[1:] if line.strip()]
    if not body:
        raise RecordingError(f"{path}: no data rows")
    try:
        data = np.loadtxt(body, delimiter=",", dtype=np.float64, ndmin=2)
    except ValueError as err:
        raise RecordingError(f"{path}: malformed or truncated data ({_first_line(err)})") from None
    if data.shape[1] != len(columns):
        raise RecordingError(f"{path}: rows have {data.shape[1]} values, expected {len(columns)}")
    if np.any(np.diff(data[:, 0]) <= 0) or not np.all(np.isfinite(data[:, 0])):
        raise RecordingError(f"{path}: timestamps are not strictly increasing")
    return data


def resample(t: np.ndarray, stamps: np.ndarray, values: np.ndarray, where: str) -> np.ndarray:
    """values (rows, k) sampled at `stamps`, linearly interpolated onto `t` (edges held)."""
    if not np.all(np.isfinite(values)):
        raise RecordingError(f"{where}: non-finite values in the kinematic columns")
    return np.column_stack([np.interp(t, stamps, values[:, k]) for k in range(values.shape[1])])


def _outside(t: np.ndarray, stamps: np.ndarray) -> int:
    return int(np.count_nonzero((t < stamps[0]) | (t > stamps[-1])))


def slide_siblings(bio_csv: Path | str) -> tuple[Path, Path]:
    """The cp and cv files recorded with a ``*_bio.csv`` file."""
    bio = Path(bio_csv)
    if not bio.name.endswith("_bio.csv"):
        raise RecordingError(f"{bio}: not a *_bio.csv file of the BioTac-slide set")
    stem = bio.name.removesuffix("_bio.csv")
    return bio.with_name(f"{stem}_cp.csv"), bio.with_name(f"{stem}_cv.csv")


def _check_tared(electrodes: np.ndarray, pac: np.ndarray, where: str) -> None:
    """Refuse untared raw counts in the tared slide format (they would all count as contact)."""
    medians = {"electrode": np.median(electrodes), "Pac": np.median(pac)}
    high = [f"{name} median {m:.0f}" for name, m in medians.items() if m > UNTARED_MEDIAN_COUNTS]
    if high:
        raise RecordingError(
            f"{where}: untared raw counts ({', '.join(high)}); the slide format holds tared "
            f"deviations from rest (medians <= {UNTARED_MEDIAN_COUNTS}): tare the file first"
        )


def import_slide_sample(bio_csv: Path | str) -> dataset.Trial:
    """One BioTac-slide sample (bio + its cp/cv siblings) as a labelled Trial (§3.3)."""
    bio_path = Path(bio_csv)
    cp_path, cv_path = slide_siblings(bio_path)
    bio = read_csv(bio_path, BIO_COLUMNS)
    cp, cv = read_csv(cp_path, CP_COLUMNS), read_csv(cv_path, CV_COLUMNS)
    t = bio[:, 0]
    counts = checked_counts(bio[:, 1:], f"{bio_path}")
    tdc, tac, pdc = counts[:, 0], counts[:, 1], counts[:, 2]
    pac, electrodes = counts[:, 3 : 3 + PAC_PER_FRAME], counts[:, 3 + PAC_PER_FRAME :]
    _check_tared(electrodes, pac, f"{bio_path}")
    tip = resample(t, cp[:, 0], cp[:, 1:4], f"{cp_path}")
    speed = np.linalg.norm(resample(t, cv[:, 0], cv[:, 1:4], f"{cv_path}"), axis=1)
    label = label_from_velocity(pdc.astype(np.float64), speed)
    parsed = _SLIDE_NAME.match(bio_path.name)
    material = parsed["material"] if parsed else bio_path.name.split("_")[0]
    parts = bio_path.parts[-3:]
    meta = base_meta("biotac-slide", "/".join(parts), tared=True, rectified=True) | {
        "id": f"slide/{bio_path.name.removesuffix('_bio.csv')}",
        "object": material,
        "material": material,
        "sample": int(parsed["sample"]) if parsed else None,
        "cp_file": cp_path.name,
        "cv_file": cv_path.name,
        "dq_thresh_m": DQ_THRESH_M,
        "baseline": "zero: counts are already tared |x - rest| (>= 0)",
        "labels": "paper",
        "label_source": "§3.3 from the cv linear speed resampled onto the bio timestamps",
        "frames_outside_cp": _outside(t, cp[:, 0]),
        "frames_outside_cv": _outside(t, cv[:, 0]),
        "duration_s": float(t[-1] - t[0]),
    }
    return dataset.Trial(
        meta=meta,
        electrodes=electrodes,
        pac=pac,
        pdc=pdc,
        tdc=tdc,
        tac=tac,
        baseline=np.zeros(FEATURE_SIZE),
        tip_position=tip,
        label=label,
    )


def _slide_key(path: Path) -> tuple[int, str, int]:
    """Sort key: material number, then sample number (mat2 before mat10, 2 before 10)."""
    parsed = _SLIDE_NAME.match(path.name)
    if not parsed:
        return (0, path.name, 0)
    digits = re.sub(r"\D", "", parsed["material"])
    return (int(digits) if digits else 0, parsed["material"], int(parsed["sample"]))


def slide_samples(root: Path | str) -> list[Path]:
    """The ``*_bio.csv`` files of a BioTac-slide directory, sorted by material and sample."""
    root = Path(root)
    if not root.is_dir():
        raise RecordingError(f"{root}: no such directory")
    return sorted(root.glob("*/*_bio.csv"), key=_slide_key)


def iter_slide(root: Path | str) -> Iterator[dataset.Trial]:
    """Trials of every sample under a BioTac-slide directory (``matX/matX_N_bio.csv``)."""
    for bio in slide_samples(root):
        yield import_slide_sample(bio)


# --- everything -----------------------------------------------------------------------------


def locate_real(path: Path | str | None = None) -> tuple[list[Path], list[Path]]:
    """(Penn *.h5 files, slide *_bio.csv files) at `path`: the recordings' folder (default
    `slipguard.data.paths.real_data_dir()`), its penn-haptics/ or biotac-slide/ folder, or one
    file of either format."""
    path = real_data_dir() if path is None else Path(path)
    if path.is_file():
        penn, slide = ([path], []) if path.suffix == ".h5" else ([], [path])
        if path.suffix != ".h5" and not path.name.endswith("_bio.csv"):
            raise RecordingError(f"{path}: neither a Penn .h5 file nor a slide *_bio.csv")
        return penn, slide
    penn_dir = path / PENN_DIR if (path / PENN_DIR).is_dir() else path
    slide_dir = path / SLIDE_DIR if (path / SLIDE_DIR).is_dir() else path
    penn = sorted(penn_dir.glob("*.h5")) if penn_dir.is_dir() else []
    slide = slide_samples(slide_dir) if slide_dir.is_dir() else []
    if not penn and not slide:
        raise RecordingError(
            f"{path}: no real recordings ({PENN_DIR}/*.h5, {SLIDE_DIR}/*/*_bio.csv, or one such "
            f"file); give --real PATH (or set ${ENV_REAL_DATA})"
        )
    return penn, slide


def iter_real(path: Path | str | None = None) -> Iterator[dataset.Trial]:
    """Every real trial at `path` (see `locate_real`): the Penn files (sorted), then the
    BioTac-slide samples."""
    penn, slide = locate_real(path)
    for file in penn:
        yield from iter_penn(file)
    for bio in slide:
        yield import_slide_sample(bio)


def import_real(path: Path | str | None = None) -> list[dataset.Trial]:
    """All real trials at `path` (a folder of the recordings, of one format, or one file)."""
    return list(iter_real(path))
