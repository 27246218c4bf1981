"""Replay sources for the sensor service (`--source replay PATH`): recorded frames, no zenoh.

`open_replay(path, trial)` reads one recorded trial and gives its BioTac frames again:

- a slipguard dataset directory (manifest.json): the trial with that meta id (default the
  first in the manifest); only that trial's file is read;
- the real recordings (`slipguard.data.paths.real_data_dir()`, see the README in
  ../shared/data/real): the root, its
  `penn-haptics/` or `biotac-slide/` folder, one Penn HDF5 file or one slide `*_bio.csv`,
  converted by `slipguard.sensor.importers` and read lazily up to the trial asked for;
  ids are `penn/<group>/<finger>` and `slide/<matX_N>`, default the first trial;
- an .mcap file written by `slipguard record`: the BioTacFrame messages of one frame key
  (the full key, its tail `ff/frame`, or the finger `ff`; default the first frame key).

Frames are re-sequenced: seq 0, 1, 2 ... and stamp_ns = seq * 10 ms (FRAME_HZ), whatever the
recording's own stamps or gaps were. Counts are raw 12-bit ints as stored: values are rounded
to the nearest integer and clipped to 0..ADC_MAX (`ReplaySource.adjusted` says how many values
that changed; the importers already refuse fractional or out-of-range real counts, so it is 0
for every file in the recordings). The biotac-slide CSVs store counts already tared by their
authors (|x - rest|), and are replayed as stored. Pacing is the caller's job.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from slipguard.constants import ADC_MAX, FEATURE_SIZE, FRAME_HZ, N_ELECTRODES, PAC_PER_FRAME
from slipguard.data import dataset
from slipguard.data.mcap import McapFileError, decode_raw, iter_mcap
from slipguard.errors import UserError
from slipguard.messages import BioTacFrame
from slipguard.sensor import importers

FRAME_PERIOD_NS = 10**9 // FRAME_HZ  # 10 ms
_PAC_END = N_ELECTRODES + PAC_PER_FRAME
_SHOWN_IDS = 5  # ids listed in an "unknown trial" error
MCAP_SUFFIX = ".mcap"
H5_SUFFIXES = (".h5", ".hdf5")


class ReplayError(UserError, ValueError):
    """A replay path, trial id or file that cannot be replayed (one line naming the problem)."""


@dataclass(frozen=True, eq=False)
class ReplaySource:
    """The frames of one recorded trial, (N, 44) raw counts in x_t order (eq. 2)."""

    name: str  # trial id (dataset, real) or frame key (mcap)
    kind: str  # "dataset", "real" or "mcap"
    path: Path
    counts: np.ndarray  # (N, 44) int64, 0..ADC_MAX, read-only
    sensor_id: str = "biotac0"
    adjusted: int = 0  # values changed by rounding to whole counts or clipping to 0..ADC_MAX
    meta: dict[str, Any] = field(default_factory=dict)

    @property
    def n_frames(self) -> int:
        return len(self.counts)

    def __len__(self) -> int:
        return self.n_frames

    def _frame(self, seq: int, row: list[int]) -> BioTacFrame:
        return BioTacFrame(
            seq=seq,
            stamp_ns=seq * FRAME_PERIOD_NS,
            sensor_id=self.sensor_id,
            electrodes=row[:N_ELECTRODES],
            pac=row[N_ELECTRODES:_PAC_END],
            pdc=row[_PAC_END],
            tdc=row[_PAC_END + 1],
            tac=row[_PAC_END + 2],
        )

    def frame(self, seq: int) -> BioTacFrame:
        """Frame `seq` (0-based)."""
        if not 0 <= seq < self.n_frames:
            raise IndexError(f"frame {seq} of {self.name}: it has {self.n_frames} frames")
        return self._frame(seq, self.counts[seq].tolist())

    def __iter__(self) -> Iterator[BioTacFrame]:
        for seq, row in enumerate(self.counts.tolist()):
            yield self._frame(seq, row)


def to_counts(x: np.ndarray, where: str) -> tuple[np.ndarray, int]:
    """(N, 44) values as whole 12-bit counts (rounded, clipped) and how many that changed."""
    x = np.asarray(x, dtype=np.float64)
    if x.ndim != 2 or x.shape[1] != FEATURE_SIZE:
        raise ReplayError(f"{where}: frames of shape {x.shape}, expected (N, {FEATURE_SIZE})")
    if not np.all(np.isfinite(x)):
        raise ReplayError(f"{where}: non-finite counts")
    counts = np.clip(np.rint(x), 0, ADC_MAX)
    adjusted = int(np.count_nonzero(counts != x))
    counts = counts.astype(np.int64)
    counts.setflags(write=False)
    return counts, adjusted


def _source(name: str, kind: str, path: Path, x: np.ndarray, sensor_id: str, meta: dict):
    if len(x) == 0:
        raise ReplayError(f"{path}: {name} has no frames")
    counts, adjusted = to_counts(x, f"{path}: {name}")
    return ReplaySource(name, kind, path, counts, sensor_id, adjusted, meta)


def _unknown(where: Path, trial: str, ids: list[str], total: int | None = None) -> ReplayError:
    shown = ", ".join(ids[:_SHOWN_IDS]) + (", ..." if len(ids) > _SHOWN_IDS else "")
    count = total if total is not None else len(ids)
    return ReplayError(f"{where}: no trial {trial!r} ({count} trials: {shown})")


# -- dataset ---------------------------------------------------------------------------------
def _from_dataset(root: Path, trial: str | None, sensor_id: str) -> ReplaySource:
    try:
        manifest = dataset.read_manifest(root)
        entries = manifest["trials"]
        if not entries:
            raise ReplayError(f"{root}: the dataset has no trials")
        ids = [str(e.get("id")) for e in entries]
        if trial is not None and trial not in ids:
            raise _unknown(root, trial, ids)
        entry = entries[0 if trial is None else ids.index(trial)]
        t = dataset.read_trial(root / entry["file"], entry.get("sha256"))
    except (dataset.DatasetError, KeyError, TypeError) as err:
        raise ReplayError(f"{root}: not a readable dataset ({err})") from None
    if t.meta.get("id") != entry["id"]:
        raise ReplayError(f"{root}: trial file {entry['file']} holds id {t.meta.get('id')!r}")
    meta = {"object": t.meta.get("object"), "split": t.meta.get("split"), "source": "sim"}
    return _source(entry["id"], "dataset", root, t.raw(), sensor_id, meta)


# -- real recordings -------------------------------------------------------------------------
def _penn_files(folder: Path, trial: str | None) -> list[Path]:
    """Penn files of a folder; for a `penn/<object>_pdc...` id, that object's file first."""
    files = sorted(folder.glob("*.h5"))
    if trial and trial.startswith("penn/"):
        group = trial.split("/")[1]
        files.sort(key=lambda p: not group.startswith(f"{p.stem}_pdc"))
    return files


def _real_trials(path: Path, trial: str | None) -> Iterator[dataset.Trial]:
    """The real trials under `path` (root, a set's folder, or one file), lazily."""
    if path.is_file():
        if path.suffix.lower() in H5_SUFFIXES:
            yield from importers.iter_penn(path)
        else:
            yield importers.import_slide_sample(path)
        return
    penn = path / importers.PENN_DIR if (path / importers.PENN_DIR).is_dir() else None
    slide = path / importers.SLIDE_DIR if (path / importers.SLIDE_DIR).is_dir() else None
    if penn is None and slide is None:  # the penn-haptics or biotac-slide folder itself
        penn, slide = (path, None) if any(path.glob("*.h5")) else (None, path)
    if trial and trial.startswith("slide/") and slide is not None:
        stem = trial.removeprefix("slide/")
        bio = slide / stem.rsplit("_", 1)[0] / f"{stem}_bio.csv"
        if bio.is_file():
            yield importers.import_slide_sample(bio)
            return
    wants = trial.split("/", 1)[0] if trial else None  # "penn" or "slide": skip the other set
    if penn is not None and wants != "slide":
        for file in _penn_files(penn, trial):
            yield from importers.iter_penn(file)
    if slide is not None and wants != "penn":
        yield from importers.iter_slide(slide)


def _from_real(path: Path, trial: str | None, sensor_id: str) -> ReplaySource:
    seen: list[str] = []
    try:
        for t in _real_trials(path, trial):
            if trial is None or t.meta["id"] == trial:
                meta = {k: t.meta.get(k) for k in ("source", "object", "file", "tared")}
                return _source(t.meta["id"], "real", path, t.raw(), sensor_id, meta)
            seen.append(t.meta["id"])
    except importers.RecordingError as err:
        raise ReplayError(str(err)) from None
    if not seen:
        raise ReplayError(f"{path}: no real recordings (Penn *.h5 files or slide *_bio.csv)")
    raise _unknown(path, trial or "", seen)


# -- mcap ------------------------------------------------------------------------------------
def _topic_matches(topic: str, trial: str) -> bool:
    """A frame key named by itself, by its tail (`ff/frame`) or by its finger (`ff`)."""
    parts = topic.split("/")
    return topic == trial or topic.endswith(f"/{trial}") or parts[-2:] == [trial, "frame"]


def _from_mcap(path: Path, trial: str | None, sensor_id: str) -> ReplaySource:
    topics: list[str] = []
    chosen: str | None = None
    rows = []
    try:
        for raw in iter_mcap(path):
            if raw.type_name != BioTacFrame.__name__:
                continue
            if raw.topic not in topics:
                topics.append(raw.topic)
                if chosen is None and (trial is None or _topic_matches(raw.topic, trial)):
                    chosen = raw.topic
            if raw.topic == chosen:
                rows.append(decode_raw(path, raw).vector())
    except McapFileError as err:
        raise ReplayError(str(err)) from None
    if not topics:
        raise ReplayError(f"{path}: no BioTacFrame messages in the file")
    if chosen is None:
        raise ReplayError(f"{path}: no frame key {trial!r} (frame keys: {', '.join(topics)})")
    meta = {"frame_keys": topics, "source": "mcap"}
    return _source(chosen, "mcap", path, np.array(rows), sensor_id, meta)


# -- entry -----------------------------------------------------------------------------------
def open_replay(
    path: Path | str, trial: str | None = None, *, sensor_id: str = "biotac0"
) -> ReplaySource:
    """The frames of one trial of a dataset dir, the real recordings or an .mcap recording."""
    path = Path(path)
    if not path.exists():
        raise ReplayError(f"{path}: no such file or directory")
    if path.is_dir():
        if (path / dataset.MANIFEST).is_file():
            return _from_dataset(path, trial, sensor_id)
        return _from_real(path, trial, sensor_id)
    suffix = path.suffix.lower()
    if suffix == MCAP_SUFFIX:
        return _from_mcap(path, trial, sensor_id)
    if suffix in H5_SUFFIXES or path.name.endswith("_bio.csv"):
        return _from_real(path, trial, sensor_id)
    raise ReplayError(
        f"{path}: not a replay source (a dataset directory, the real recordings, a Penn .h5, "
        "a slide *_bio.csv or an .mcap recording)"
    )
