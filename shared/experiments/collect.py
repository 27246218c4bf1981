"""Simulated data collection (§3.2), labelling (§3.3) and the dataset directory, in-process.

Each trial composes the cores directly: the pybullet arm stand-in steps a frame under the
velocity command, the BioTac model turns the frame's contact state into raw counts, and the
collection procedure (eq. 10 controller) reads the counts and commands the next frame. Trials
run in parallel worker processes; every finished trial is written atomically and recorded in the
manifest, so an interrupted collection resumes where it stopped and the same seed gives a
byte-identical dataset.
"""

from __future__ import annotations

import dataclasses
import os
from collections import Counter
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import msgspec
import numpy as np
from tqdm import tqdm

from slipguard.config.files import CollectConfig
from slipguard.constants import (
    FRAME_HZ,
    LABEL_NO_CONTACT,
    LABEL_SLIP,
    LABEL_STATIC,
    SETTLE_FRAMES,
    SURVEY_SPEED_MAX,
    TIP_RADIUS_M,
    X_ELECTRODES,
    X_PAC,
    X_PDC,
    X_TAC,
    X_TDC,
)
from slipguard.data.dataset import (
    FORMAT_VERSION,
    DatasetError,
    Trial,
    read_manifest,
    sha256_file,
    write_manifest,
    write_trial,
)
from slipguard.data.split import held_out_repetitions
from slipguard.pool import spawn_map
from slipguard.tactile.labels import LABEL_SCHEMES, frame_sliding_speed, trial_labels

APPROACH_GAP_M = 0.004  # start this far above the surface: a short, untouched descent
MAX_TRIAL_S = 8.0  # hard cap on a trial's length


@dataclass(frozen=True)
class CollectionTrial:
    """Which trial: object, procedure, target pressure, repetition, and its split."""

    object: str
    procedure: str
    target_pdc: float
    rep: int
    split: str

    @property
    def id(self) -> str:
        return f"{self.object}-{self.procedure}-p{self.target_pdc:03.0f}-r{self.rep:02d}"

    @property
    def group(self) -> str:
        return f"{self.object}-{self.procedure}-p{self.target_pdc:03.0f}"


def plan_trials(config: CollectConfig, seed: int) -> list[CollectionTrial]:
    """Every trial of a collection, in a fixed order, each with its train/test split."""
    specs = []
    for obj in config.objects:
        for procedure in config.procedures:
            for pdc in config.target_pdc:
                probe = CollectionTrial(obj, procedure, pdc, 0, "")
                test = held_out_repetitions(seed, probe.group, config.repetitions)
                for rep in range(config.repetitions):
                    split = "test" if rep in test else "train"
                    specs.append(CollectionTrial(obj, procedure, pdc, rep, split))
    return specs


def trial_seed(seed: int, spec: CollectionTrial) -> int:
    """A per-trial seed from the dataset seed and the trial's identity (order-independent)."""
    words = [seed, *spec.id.encode()]
    return int(np.random.SeedSequence(words).generate_state(1)[0])


def start_orientation(roll_x_deg: float, roll_y_deg: float) -> np.ndarray:
    """The nominal table pose of the tip (pad down) turned by the two random rotations of
    Fig. 5a about the world x and y axes; a quaternion (x, y, z, w)."""
    from scipy.spatial.transform import Rotation

    from slipguard.arm.scene import table_orientation

    turn = Rotation.from_euler("xy", [roll_x_deg, roll_y_deg], degrees=True)
    return (turn * Rotation.from_quat(table_orientation())).as_quat()


def collect_trial(spec: CollectionTrial, seed: int, config: CollectConfig) -> Trial:
    """Simulate one §3.2 trial and label it (§3.3); deterministic for (seed, spec)."""
    from slipguard.arm.world import World
    from slipguard.controller.procedures import CollectionProcedure, ProcedurePlan
    from slipguard.sensor.biotac import BioTacModel

    tseed = trial_seed(seed, spec)
    rng = np.random.default_rng(tseed)
    rolls = rng.uniform(-config.tilt_deg, config.tilt_deg, size=2)
    plan = ProcedurePlan(
        procedure=spec.procedure,
        target_pdc=spec.target_pdc,
        survey_speed=float(rng.uniform(config.survey_speed_min, SURVEY_SPEED_MAX)),
        survey_angle=float(rng.uniform(0.0, 2 * np.pi)),
    )
    offset = rng.uniform(-0.004, 0.004, size=2)
    if config.settle_frames_max > SETTLE_FRAMES:  # drawn last: the default draws nothing more
        settle = int(rng.integers(SETTLE_FRAMES, config.settle_frames_max + 1))
        plan = dataclasses.replace(plan, settle_frames=settle)
    procedure = CollectionProcedure(plan)
    sensor = BioTacModel(seed=seed, noise_seed=tseed)
    rows, tips, turns, slip_speed, normal_force = [], [], [], [], []
    with World(spec.object, scene="table", fixed_object=True, seed=tseed) as world:
        world.reset_tip(_start_position(world, offset), start_orientation(*rolls))
        velocity = np.zeros(3)
        for seq in range(int(MAX_TRIAL_S * FRAME_HZ)):
            arm, contact = world.step(velocity, seq=seq)
            frame = sensor.frame(contact)
            raw = np.array([*frame.electrodes, *frame.pac, frame.pdc, frame.tdc, frame.tac], float)
            rows.append(raw)
            tips.append(arm.tip_position)
            turns.append(arm.tip_orientation)
            fn = np.asarray(contact.normal_force)
            slip_speed.append(frame_sliding_speed(fn, contact.slip_velocity))
            normal_force.append(float(fn.mean()))
            velocity = procedure.step(raw, np.asarray(arm.tip_orientation))
            if procedure.done:
                break
    raw = np.array(rows)
    baseline = procedure.baseline if procedure.baseline is not None else raw.mean(axis=0)
    meta = {
        "format_version": FORMAT_VERSION,
        "source": "sim",
        "id": spec.id,
        "object": spec.object,
        "procedure": spec.procedure,
        "target_pdc": spec.target_pdc,
        "rep": spec.rep,
        "split": spec.split,
        "seed": seed,
        "trial_seed": tseed,
        "labels": config.labels,
        "thresholds": {
            "p_thresh": config.p_thresh,
            "dq_thresh": config.dq_thresh,
            "slip_speed_thresh": config.slip_speed_thresh,
        },
        "survey_speed": plan.survey_speed,
        "survey_angle": plan.survey_angle,
        "rotations_deg": [float(r) for r in rolls],
        "settle_frames": plan.settle_frames,
        "reached_target": bool(procedure.reached_target),
    }
    u16 = raw.round().astype(np.uint16)
    trial = Trial(
        meta=meta,
        electrodes=u16[:, X_ELECTRODES],
        pac=u16[:, X_PAC],
        pdc=u16[:, X_PDC],
        tdc=u16[:, X_TDC],
        tac=u16[:, X_TAC],
        baseline=baseline,
        tip_position=np.array(tips),
        label=np.zeros(len(raw), np.int8),
        slip_speed=np.array(slip_speed),
        normal_force=np.array(normal_force),
        tip_orientation=np.array(turns),
    )
    trial.label = trial_labels(trial, config.labels)
    return trial


def _start_position(world: Any, offset: np.ndarray) -> np.ndarray:
    """Tip cap centre above the object's top at a small random offset, gap below the cap."""
    x, y = world.object_xy() + offset
    return np.array([x, y, world.top_height(x, y) + TIP_RADIUS_M + APPROACH_GAP_M])


def label_agreement(trial: Trial) -> dict[str, int]:
    """Contact frames, the stored labels, and the slip frames of every label scheme; the
    stored labels' disagreement with the skin's true sliding counted both ways."""
    contact = trial.label != LABEL_NO_CONTACT
    kin = trial.label == LABEL_SLIP
    counts = {
        "contact": int(contact.sum()),
        "slip": int(kin.sum()),
        "static": int((trial.label == LABEL_STATIC).sum()),
    }
    by_scheme = {s: trial_labels(trial, s) == LABEL_SLIP for s in LABEL_SCHEMES}
    counts |= {f"slip_{s}": int((slip & contact).sum()) for s, slip in by_scheme.items()}
    truth = by_scheme["sliding"]
    counts["slip_not_sliding"] = int((kin & ~truth & contact).sum())
    counts["static_but_sliding"] = int((~kin & truth & contact).sum())
    return counts


def _collect_one(args: tuple[CollectionTrial, int, CollectConfig, str]) -> dict[str, Any]:
    """Worker: simulate, write atomically, return the manifest entry."""
    spec, seed, config, out = args
    trial = collect_trial(spec, seed, config)
    rel = f"trials/{spec.id}.npz"
    sha = write_trial(Path(out) / rel, trial)
    return {
        "id": spec.id,
        "file": rel,
        "sha256": sha,
        "object": spec.object,
        "procedure": spec.procedure,
        "target_pdc": spec.target_pdc,
        "rep": spec.rep,
        "split": spec.split,
        "n_frames": trial.n_frames,
        "reached_target": trial.meta["reached_target"],
        "labels": label_agreement(trial),
    }


def summarize(entries: list[dict[str, Any]]) -> dict[str, Any]:
    """Label counts per scheme and the stored labels' disagreement with sliding, per procedure."""
    out: dict[str, Any] = {}
    for procedure in sorted({e["procedure"] for e in entries}):
        chosen = [e for e in entries if e["procedure"] == procedure]
        total = Counter()
        for e in chosen:
            total.update(e["labels"])
        contact = max(total["contact"], 1)
        out[procedure] = {
            "trials": len(chosen),
            "frames": sum(e["n_frames"] for e in chosen),
            **dict(sorted(total.items())),
            "reached_target": sum(e["reached_target"] for e in chosen),
            "disagreement": round(
                (total["slip_not_sliding"] + total["static_but_sliding"]) / contact, 4
            ),
        }
    return out


def _check_resumable(manifest: dict[str, Any], seed: int, config: CollectConfig) -> None:
    if manifest["seed"] != seed or manifest["config"] != msgspec.to_builtins(config):
        raise DatasetError(
            f"the directory holds a dataset of seed {manifest['seed']} with another config; "
            "use another --out or the same seed and config to resume"
        )


def collect(
    out: Path,
    seed: int = 0,
    config: CollectConfig | None = None,
    workers: int | None = None,
    progress: bool = True,
) -> dict[str, Any]:
    """Collect (or resume) a dataset in `out`; returns the manifest."""
    out = Path(out)
    config = config or CollectConfig()
    specs = plan_trials(config, seed)
    done: dict[str, dict[str, Any]] = {}
    if (out / "manifest.json").exists():
        manifest = read_manifest(out)
        _check_resumable(manifest, seed, config)
        for e in manifest["trials"]:
            path = out / e["file"]
            if path.exists() and sha256_file(path) == e["sha256"]:
                done[e["id"]] = e
    manifest = {
        "format_version": FORMAT_VERSION,
        "source": "sim",
        "seed": seed,
        "config": msgspec.to_builtins(config),
        "complete": False,
        "trials": list(done.values()),
    }
    write_manifest(out, manifest)
    pending = [s for s in specs if s.id not in done]
    workers = max(1, min(workers or os.cpu_count() or 1, len(pending) or 1))
    bar = tqdm(total=len(specs), initial=len(done), unit="trial", disable=not progress,
               desc="collect")  # fmt: skip
    jobs = [(s, seed, config, str(out)) for s in pending]
    try:
        for entry in _run_jobs(jobs, workers):
            done[entry["id"]] = entry
            manifest["trials"] = list(done.values())
            write_manifest(out, manifest)
            bar.update(1)
    finally:
        bar.close()
    manifest["complete"] = True
    manifest["summary"] = summarize(manifest["trials"])
    write_manifest(out, manifest)
    return read_manifest(out)


def _run_jobs(jobs: list[tuple], workers: int):
    """Yield manifest entries as trials finish, in worker processes when workers > 1."""
    return spawn_map(_collect_one, jobs, workers)
