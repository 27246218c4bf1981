"""The on-disk trial format: one deterministic .npz per trial plus a JSON manifest.

Layout of a dataset directory::

    manifest.json          format version, seed, thresholds, one entry per trial (+ sha256)
    trials/<trial_id>.npz  arrays of one trial (see `Trial`) and its metadata as JSON

The .npz files are plain zip archives that `numpy.load` opens, written with fixed timestamps so
that the same seed gives byte-identical files. Every write goes to a temporary file that is
renamed into place, so an interrupted collection never leaves a half-written trial.
"""

from __future__ import annotations

import hashlib
import io
import json
import os
import zipfile
from collections import Counter
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from slipguard.constants import N_ELECTRODES, PAC_PER_FRAME
from slipguard.errors import UserError

FORMAT_VERSION = 1
MANIFEST = "manifest.json"
_ZIP_DATE = (1980, 1, 1, 0, 0, 0)


class DatasetError(UserError, ValueError):
    """A dataset file that is missing, corrupt, truncated or of the wrong format."""


@dataclass
class Trial:
    """One recorded trial: raw BioTac counts, kinematics, labels and metadata.

    Arrays have one row per 10 ms frame. `slip_speed` and `normal_force` are simulation ground
    truth (NaN for real recordings); `tip_orientation` is NaN where a source has none (and in
    files written before it was stored). `label` is -1 (no contact, dropped), 0 (static) or
    1 (slip), under the scheme `meta["labels"]` names (`slipguard.tactile.labels`).
    """

    meta: dict[str, Any]
    electrodes: np.ndarray  # (N, 19) uint16
    pac: np.ndarray  # (N, 22) uint16
    pdc: np.ndarray  # (N,) uint16
    tdc: np.ndarray  # (N,) uint16
    tac: np.ndarray  # (N,) uint16
    baseline: np.ndarray  # (44,) float64, rest baseline in x_t order (eq. 2)
    tip_position: np.ndarray  # (N, 3) float64, m, world frame
    label: np.ndarray  # (N,) int8
    slip_speed: np.ndarray = field(default=None)  # (N,) float64, m/s
    normal_force: np.ndarray = field(default=None)  # (N,) float64, N
    tip_orientation: np.ndarray = field(default=None)  # (N, 4) float64, quaternion x y z w

    ARRAYS = ("electrodes", "pac", "pdc", "tdc", "tac", "baseline", "tip_position", "label",
              "slip_speed", "normal_force", "tip_orientation")  # fmt: skip
    OPTIONAL = ("tip_orientation",)  # absent from older files: read as NaN

    def __post_init__(self) -> None:
        n = len(self.pdc)
        nan = np.full(n, np.nan)
        self.slip_speed = nan if self.slip_speed is None else self.slip_speed
        self.normal_force = nan.copy() if self.normal_force is None else self.normal_force
        if self.tip_orientation is None:
            self.tip_orientation = np.full((n, 4), np.nan)
        shapes = {
            "electrodes": (n, N_ELECTRODES), "pac": (n, PAC_PER_FRAME), "pdc": (n,),
            "tdc": (n,), "tac": (n,), "baseline": (N_ELECTRODES + PAC_PER_FRAME + 3,),
            "tip_position": (n, 3), "label": (n,), "slip_speed": (n,), "normal_force": (n,),
            "tip_orientation": (n, 4),
        }  # fmt: skip
        for name, shape in shapes.items():
            got = np.shape(getattr(self, name))
            if got != shape:
                raise DatasetError(f"trial array {name!r} has shape {got}, expected {shape}")

    @property
    def n_frames(self) -> int:
        return len(self.pdc)

    def raw(self) -> np.ndarray:
        """x_t of eq. (2) for every frame, raw counts: (N, 44) float64."""
        return np.column_stack([self.electrodes, self.pac, self.pdc, self.tdc, self.tac]).astype(
            np.float64
        )

    def tared(self) -> np.ndarray:
        """x_t of eq. (2) relative to the rest baseline (§3.2): (N, 44) float64."""
        return self.raw() - self.baseline


def rectified_warning(trials: Iterable[Trial]) -> str | None:
    """One line naming the rectified sources among `trials` (None if none), for the commands
    that import them or compute features from them: such counts lost their sign."""
    sources = Counter(t.meta.get("source", "?") for t in trials if t.meta.get("rectified"))
    if not sources:
        return None
    named = ", ".join(f"{source} ({n} trials)" for source, n in sorted(sources.items()))
    return (
        f"warning: rectified counts from {named}: stored as |x - rest| (>= 0), so per-frame "
        "signed changes (delta features, electrodes falling or rising) are not comparable "
        "with signed data (simulated or raw recordings)"
    )


def sha256_file(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def atomic_write_bytes(path: Path, data: bytes) -> None:
    """Write `data` to `path` through a temporary file and a rename (never half-written)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp{os.getpid()}")
    with open(tmp, "wb") as f:
        f.write(data)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


def trial_bytes(trial: Trial) -> bytes:
    """Deterministic .npz bytes of a trial (fixed zip timestamps, sorted entries)."""
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", compression=zipfile.ZIP_DEFLATED) as zf:
        meta = json.dumps(trial.meta, sort_keys=True).encode()
        zf.writestr(zipfile.ZipInfo("meta.json", _ZIP_DATE), meta)
        for name in Trial.ARRAYS:
            arr = io.BytesIO()
            np.lib.format.write_array(arr, np.ascontiguousarray(getattr(trial, name)))
            info = zipfile.ZipInfo(f"{name}.npy", _ZIP_DATE)
            info.compress_type = zipfile.ZIP_DEFLATED
            zf.writestr(info, arr.getvalue())
    return buf.getvalue()


def write_trial(path: Path, trial: Trial) -> str:
    """Atomically write a trial file; returns its sha256."""
    data = trial_bytes(trial)
    atomic_write_bytes(path, data)
    return hashlib.sha256(data).hexdigest()


def read_trial(path: Path, sha256: str | None = None) -> Trial:
    """Read a trial file; raises DatasetError naming the file if it is missing or corrupt."""
    path = Path(path)
    try:
        data = path.read_bytes()
    except OSError as err:
        raise DatasetError(f"{path}: cannot read trial file ({err.strerror})") from None
    if sha256 is not None and hashlib.sha256(data).hexdigest() != sha256:
        raise DatasetError(f"{path}: checksum mismatch (file is corrupt or was changed)")
    try:
        with zipfile.ZipFile(io.BytesIO(data)) as zf:
            meta = json.loads(zf.read("meta.json"))
            stored = set(zf.namelist())
            arrays = {
                name: np.lib.format.read_array(io.BytesIO(zf.read(f"{name}.npy")))
                for name in Trial.ARRAYS
                if name not in Trial.OPTIONAL or f"{name}.npy" in stored
            }
    except (zipfile.BadZipFile, KeyError, ValueError, EOFError, OSError) as err:
        raise DatasetError(f"{path}: not a readable slipguard trial ({err})") from None
    if meta.get("format_version") != FORMAT_VERSION:
        raise DatasetError(
            f"{path}: trial format version {meta.get('format_version')!r}, "
            f"expected {FORMAT_VERSION}"
        )
    return Trial(meta=meta, **arrays)


def read_manifest(root: Path) -> dict[str, Any]:
    """The manifest of a dataset directory; DatasetError if missing or malformed."""
    path = Path(root) / MANIFEST
    try:
        manifest = json.loads(path.read_text())
    except OSError as err:
        raise DatasetError(f"{path}: cannot read manifest ({err.strerror})") from None
    except json.JSONDecodeError as err:
        raise DatasetError(f"{path}: manifest is not valid JSON ({err.msg})") from None
    if not isinstance(manifest, dict) or manifest.get("format_version") != FORMAT_VERSION:
        raise DatasetError(f"{path}: not a slipguard manifest of format {FORMAT_VERSION}")
    if not isinstance(manifest.get("trials"), list):
        raise DatasetError(f"{path}: manifest has no trial list")
    return manifest


def write_manifest(root: Path, manifest: dict[str, Any]) -> None:
    """Atomically write the manifest, trials sorted by id (deterministic bytes)."""
    manifest = dict(manifest, trials=sorted(manifest["trials"], key=lambda t: t["id"]))
    text = json.dumps(manifest, indent=1, sort_keys=True) + "\n"
    atomic_write_bytes(Path(root) / MANIFEST, text.encode())


def load_dataset(root: Path, verify: bool = True) -> list[Trial]:
    """All trials of a dataset directory in manifest order, checksums verified."""
    root = Path(root)
    manifest = read_manifest(root)
    return [
        read_trial(root / entry["file"], entry["sha256"] if verify else None)
        for entry in manifest["trials"]
    ]


def write_dataset(root: Path, trials: list[Trial], source: str) -> dict[str, Any]:
    """Write trials (each with a unique meta['id']) and their manifest into `root`."""
    root = Path(root)
    entries = []
    for trial in trials:
        rel = f"trials/{trial.meta['id']}.npz"
        entries.append(
            {
                "id": trial.meta["id"],
                "file": rel,
                "sha256": write_trial(root / rel, trial),
                "object": trial.meta.get("object"),
                "procedure": trial.meta.get("procedure"),
                "n_frames": trial.n_frames,
            }
        )
    manifest = {"format_version": FORMAT_VERSION, "source": source, "trials": entries}
    write_manifest(root, manifest)
    return manifest
