"""Data collection (§3.2), labelling (§3.3) and the dataset directory.

Each trial is a "collect" TrialSpec, run by the cores every service builds for it: the arm
(pybullet stand-in) steps a frame under the velocity command, the BioTac model turns the
frame's contact state into raw counts, and the controller's collection procedure (eq. 10)
reads the counts and commands the next frame. In-process the cores are composed directly and
trials run in parallel worker processes; `slipguard collect --connect` runs the same specs one
after another through the services of a running stack (a lab's own arm, or the simulated
stack, where the same seed gives the same trials). Every finished trial is written atomically
and recorded in the manifest, so an interrupted collection resumes where it stopped and the
same seed gives a byte-identical dataset.
"""

from __future__ import annotations

import os
from collections import Counter
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import msgspec
import numpy as np
from tqdm import tqdm

from slipguard.config.files import CollectConfig, ConfigError
from slipguard.constants import (
    FRAME_HZ,
    LABEL_NO_CONTACT,
    LABEL_SLIP,
    LABEL_STATIC,
    SETTLE_FRAMES,
    SURVEY_S,
    X_ELECTRODES,
    X_PAC,
    X_PDC,
    X_TAC,
    X_TDC,
)
from slipguard.controller.procedures import PD_LOOP, ProcedurePlan, survey_loop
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
from slipguard.data.trace import Trace
from slipguard.messages import (
    BioTacFrame,
    CollectionPlan,
    ContactState,
    RigPhysics,
    SensorBaseline,
    SlipPrediction,
    TrialSpec,
    decode_stored,
)
from slipguard.pool import spawn_map
from slipguard.tactile.labels import LABEL_SCHEMES, frame_sliding_speed, trial_labels

if TYPE_CHECKING:
    from slipguard.stack.driver import StackDriver

MAX_TRIAL_S = 8.0  # hard cap on a trial's length with the default slide (SURVEY_S)
SURVEY_BAND = 0.5  # a survey frame within this share of the target counts as held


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


def collection_spec(spec: CollectionTrial, seed: int, config: CollectConfig) -> TrialSpec:
    """The TrialSpec of one §3.2 trial: its random draws (Fig. 5a's rotations, the survey's
    speed and direction, the start offset, a random settle) from the trial seed."""
    tseed = trial_seed(seed, spec)
    rng = np.random.default_rng(tseed)
    rolls = rng.uniform(-config.tilt_deg, config.tilt_deg, size=2)
    speed = float(rng.uniform(config.survey_speed_min, config.survey_speed_max))
    angle = float(rng.uniform(0.0, 2 * np.pi))
    offset = rng.uniform(-0.004, 0.004, size=2)
    settle = SETTLE_FRAMES
    if config.settle_frames_max > SETTLE_FRAMES:  # drawn last: the default draws nothing more
        settle = int(rng.integers(SETTLE_FRAMES, config.settle_frames_max + 1))
    plan = CollectionPlan(procedure=spec.procedure, target_pdc=float(spec.target_pdc),
                          survey_speed=speed, survey_angle=angle, settle_frames=settle,
                          survey_s=config.survey_s,
                          start_offset=offset.tolist(), rotations_deg=rolls.tolist())  # fmt: skip
    cap_s = MAX_TRIAL_S + config.survey_s - SURVEY_S  # a longer slide, a longer trial
    return TrialSpec(trial=0, scenario="collect", object=spec.object, seed=tseed, model="",
                     exit_velocity=[0.0, 0.0, 0.0], max_frames=round(cap_s * FRAME_HZ),
                     collection=plan, physics=config.physics)  # fmt: skip


class _NoPredictor:
    """A collection follows no model."""

    def reset(self) -> None: ...
    def on_baseline(self, baseline: SensorBaseline) -> None: ...
    def on_frame(self, frame: BioTacFrame) -> list[SlipPrediction]:
        return []


class _Felt:
    """The sensor core, keeping every contact state it is given (the simulator's truth)."""

    def __init__(self, sensor: Any) -> None:
        self.sensor, self.contacts = sensor, []

    def on_contact(self, contact: ContactState) -> list:
        self.contacts.append(contact)
        return self.sensor.on_contact(contact)


def collect_trial(spec: CollectionTrial, seed: int, config: CollectConfig) -> Trial:
    """Simulate one §3.2 trial in-process and label it (§3.3); deterministic for (seed, spec).
    The cores every service builds for its "collect" TrialSpec, composed directly (the same
    loop as `slipguard collect --connect` runs through the services)."""
    from slipguard.arm.factory import arm_core
    from slipguard.controller.factory import controller_core
    from slipguard.sensor.factory import sensor_core
    from slipguard.stack.runner import run_loop

    tspec = collection_spec(spec, seed, config)
    arm = arm_core(tspec)
    try:
        sensor = _Felt(sensor_core(tspec, sensor_seed=seed))
        trace = run_loop(arm, sensor, _NoPredictor(), controller_core(tspec), tspec.max_frames)
    finally:
        arm.close()
    return recorded_trial(spec, seed, config, tspec, trace, sensor.contacts)


def recorded_trial(
    spec: CollectionTrial,
    seed: int,
    config: CollectConfig,
    tspec: TrialSpec,
    trace: Trace,
    contacts: list[ContactState] | None,
) -> Trial:
    """The labelled dataset trial of a collection trial's trace (frames, arm states and
    commands by frame); `contacts`, the simulator's truth per frame, gives the sliding speed
    and normal force (None on a real rig: NaN, and the sliding labels cannot be made)."""
    n = len(trace.commands)
    frames, arm = _by_seq(trace.frames, n, "frame"), _by_seq(trace.arm, n, "arm state")
    raw = np.array([f.vector() for f in frames])
    plan = tspec.collection
    meta = {
        "format_version": FORMAT_VERSION,
        "source": "sim" if contacts is not None else "rig",
        "id": spec.id,
        "object": spec.object,
        "procedure": spec.procedure,
        "target_pdc": spec.target_pdc,
        "rep": spec.rep,
        "split": spec.split,
        "seed": seed,
        "trial_seed": tspec.seed,
        "labels": config.labels,
        "thresholds": {
            "p_thresh": config.p_thresh,
            "dq_thresh": config.dq_thresh,
            "slip_speed_thresh": config.slip_speed_thresh,
        },
        "survey_speed": plan.survey_speed,
        "survey_angle": plan.survey_angle,
        "survey_s": plan.survey_s,
        "rotations_deg": list(plan.rotations_deg),
        "settle_frames": plan.settle_frames,
        "reached_target": any(c.mode == "survey" for c in trace.commands),
    }
    truth = {}
    if contacts is not None:
        felt = _by_seq(contacts, n, "contact state")
        truth = {
            "slip_speed": np.array([frame_sliding_speed(np.asarray(c.normal_force),
                                                        c.slip_velocity) for c in felt]),
            "normal_force": np.array([float(np.mean(c.normal_force)) for c in felt]),
        }  # fmt: skip
    elif config.labels == "sliding":
        raise DatasetError(f"trial {spec.id}: sliding labels need the simulator's sliding speed "
                           "(arm/contact), which this rig does not publish; collect with "
                           "labels = \"tangential\" (or \"paper\")")  # fmt: skip
    u16 = raw.round().astype(np.uint16)
    rest = ProcedurePlan.rest_frames
    trial = Trial(
        meta=meta,
        electrodes=u16[:, X_ELECTRODES],
        pac=u16[:, X_PAC],
        pdc=u16[:, X_PDC],
        tdc=u16[:, X_TDC],
        tac=u16[:, X_TAC],
        baseline=np.mean(raw[:rest] if len(raw) >= rest else raw, axis=0),  # the procedure's
        tip_position=np.array([a.tip_position for a in arm]),
        label=np.zeros(n, np.int8),
        tip_orientation=np.array([a.tip_orientation for a in arm]),
        **truth,
    )
    trial.label = trial_labels(trial, config.labels)
    modes = {c.seq: c.mode for c in trace.commands}  # by frame, as the frames are matched
    trial.meta.update(survey_contact(trial, [modes.get(k) == "survey" for k in range(n)]))
    return trial


def survey_contact(trial: Trial, survey: list[bool]) -> dict[str, int]:
    """How the pressure loop held the survey (the slide, or a static trial's hold): its frames,
    those in contact within +-SURVEY_BAND of the target tared Pdc, and those out of contact
    (the two apart even where the band reaches below the contact threshold, a target under 16)."""
    pdc = trial.tared()[np.asarray(survey, dtype=bool), X_PDC]
    target = float(trial.meta["target_pdc"])
    touching = pdc >= trial.meta["thresholds"]["p_thresh"]
    return {
        "survey_frames": len(pdc),
        "survey_in_band": int(np.sum(touching & (np.abs(pdc - target) < SURVEY_BAND * target))),
        "survey_no_contact": int(np.sum(~touching)),
    }


def _by_seq(messages: list, n: int, what: str) -> list:
    """Frames 0..n-1 of a stream, one message each (the newest of a seq), or DatasetError."""
    by = {m.seq: m for m in messages}
    missing = [k for k in range(n) if k not in by]
    if missing:
        raise DatasetError(f"{len(missing)} of {n} frames have no {what} (first: {missing[0]})")
    return [by[k] for k in range(n)]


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


def stack_trial(driver: StackDriver, spec: CollectionTrial, seed: int,
                config: CollectConfig) -> Trial:  # fmt: skip
    """One §3.2 trial through the services of a running stack (`slipguard collect --connect`):
    the controller runs the procedure, the arm moves, the driver records the trial. On the
    simulated stack the same seed gives the trial `collect_trial` gives in-process."""
    from slipguard.stack.driver import TrialError

    result = driver.run(collection_spec(spec, seed, config))
    if result.end not in ("done", "max_frames"):
        raise TrialError(f"collection trial {spec.id}: {result.end}")
    contacts = driver.contacts or None  # none: a real rig, without the simulator's truth
    return recorded_trial(spec, seed, config, driver.spec, driver.trace, contacts)


def _collect_one(args: tuple[CollectionTrial, int, CollectConfig, str]) -> dict[str, Any]:
    """Worker: simulate, write atomically, return the manifest entry."""
    spec, seed, config, out = args
    return _written(spec, collect_trial(spec, seed, config), out)


def _written(spec: CollectionTrial, trial: Trial, out: str) -> dict[str, Any]:
    """Write the trial atomically; its manifest entry."""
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
        "survey": {key: trial.meta[f"survey_{key}"] for key in ("frames", "in_band", "no_contact")},
    }


def summarize(entries: list[dict[str, Any]]) -> dict[str, Any]:
    """Label counts per scheme, the stored labels' disagreement with sliding, and how the
    pressure loop held the surveys (survey_contact), per procedure."""
    out: dict[str, Any] = {}
    for procedure in sorted({e["procedure"] for e in entries}):
        chosen = [e for e in entries if e["procedure"] == procedure]
        total, survey = Counter(), Counter()
        for e in chosen:
            total.update(e["labels"])
            survey.update(e.get("survey", {}))  # absent from trials written before it
        contact = max(total["contact"], 1)
        out[procedure] = {
            "trials": len(chosen),
            "frames": sum(e["n_frames"] for e in chosen),
            **dict(sorted(total.items())),
            "reached_target": sum(e["reached_target"] for e in chosen),
            "disagreement": round(
                (total["slip_not_sliding"] + total["static_but_sliding"]) / contact, 4
            ),
            **{f"survey_{key}": survey[key] for key in ("frames", "in_band", "no_contact")},
        }
    return out


def _check_resumable(manifest: dict[str, Any], seed: int, config: CollectConfig) -> None:
    """The stored config is read as a CollectConfig (messages.decode_stored: a key added since
    resumes at its default; a dataset collected before `physics` existed ran on LEGACY_PHYSICS),
    and an unfinished one must have run the survey loop this version runs on the rig
    (procedures.survey_loop): a finished one mixes nothing and is read as it is."""
    try:
        same = decode_stored(manifest["config"], CollectConfig) == config
    except msgspec.ValidationError:
        same = False
    if manifest["seed"] != seed or not same:
        raise DatasetError(
            f"the directory holds a dataset of seed {manifest['seed']} with another config; "
            "use another --out or the same seed and config to resume"
        )
    stored = manifest.get("survey_loop", PD_LOOP)  # what every dataset before the key ran
    if not manifest.get("complete") and stored != survey_loop(config.physics):
        raise DatasetError(f"the directory holds an unfinished dataset collected with the "
                           f"{stored} survey loop, this version runs the "
                           f"{survey_loop(config.physics)} one on its rig: finish it with the "
                           "version that started it, or use another --out")  # fmt: skip


def dataset_physics(root: Path) -> RigPhysics:
    """The rig a dataset was collected on (its manifest's config; messages.decode_stored fills
    in what older datasets ran): what a campaign or the demo compares with its own rig."""
    try:
        return decode_stored(read_manifest(root)["config"], CollectConfig).physics
    except (msgspec.ValidationError, KeyError, TypeError) as err:
        raise ConfigError(f"{root}: its manifest's config is not a collection's ({err})") from None


def collect(
    out: Path,
    seed: int = 0,
    config: CollectConfig | None = None,
    workers: int | None = None,
    progress: bool = True,
    driver: StackDriver | None = None,
) -> dict[str, Any]:
    """Collect (or resume) a dataset in `out`; returns the manifest. With `driver`, the trials
    run one after another through the services of the stack it drives, not in-process."""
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
        "source": "sim" if driver is None else "stack",
        "seed": seed,
        "config": msgspec.to_builtins(config),
        "survey_loop": survey_loop(config.physics),
        "complete": False,
        "trials": list(done.values()),
    }
    write_manifest(out, manifest)
    pending = [s for s in specs if s.id not in done]
    workers = max(1, min(workers or os.cpu_count() or 1, len(pending) or 1))
    bar = tqdm(total=len(specs), initial=len(done), unit="trial", disable=not progress,
               desc="collect")  # fmt: skip
    jobs = [(s, seed, config, str(out)) for s in pending]
    if driver is not None:
        entries = (_written(s, stack_trial(driver, s, seed, config), str(out)) for s in pending)
        manifest["stack"] = driver.keys.prefix  # the trials' own meta say "sim" or "rig"
    else:
        entries = _run_jobs(jobs, workers)
    try:
        for entry in entries:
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
