"""Which Pac source makes a model say slip while the skin is still? (issue 13)

A plane trial (§3.6) is run in process with its model, recording the contact the arm gives the
sensor frame by frame. The sensor is then re-simulated on that same contact (open loop: the
finger moves as in the closed loop), with the Pac sources of `sensor/vibration.py` and the
pressure's AC coupling switched off or left on alone, and the same model answers the new
frames. Counting its slip calls on the frames after the first press, split by what the skin
does there (still, at the arm's press limit, sliding), tells which source it hears. With no
source switched off the replay must give the closed loop's answers exactly (`same` counts it).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass

import msgspec
import numpy as np

from slipguard.arm.factory import arm_core
from slipguard.constants import PRESS_LIMIT_N, SLIP_SPEED_THRESH_M_S
from slipguard.controller.factory import controller_core
from slipguard.markdown import md_table
from slipguard.messages import ContactState, SensorBaseline, TrialSpec
from slipguard.predictor.core import PredictorCore
from slipguard.predictor.runtime import SlipModel
from slipguard.sensor.factory import sensor_core
from slipguard.stack.runner import run_loop

# BioTacParams fields that switch each Pac source off (sensor/params.py, sensor/vibration.py)
SOURCES: dict[str, dict[str, float]] = {
    "motor": {"motor_gain_counts": 0.0},
    "impacts (dFn)": {"impact_gain_counts_per_n": 0.0},
    "incipient slip (dFt)": {"micro_gain_counts": 0.0},
    "pressure (Pdc's AC coupling)": {"pac_per_pdc": 0.0},
    "sliding (onset, rubbing, stick-slip, texture, wobble)": {
        "slip_onset_gain": 0.0, "rub_gain_counts": 0.0, "stickslip_gain_counts": 0.0,
        "texture_gain_counts": 0.0, "slide_wobble_counts": 0.0,
    },
}  # fmt: skip
ALL_OFF = {k: v for off in SOURCES.values() for k, v in off.items()}
LIMIT_BAND_N = 0.5  # a frame "at the press limit": mean normal force within this of the limit


def variants() -> dict[str, dict[str, float]]:
    """Name: BioTacParams changes of every replay: the rig, each source off, each alone, none."""
    out: dict[str, dict[str, float]] = {"every source (the rig)": {}}
    out.update({f"without {name}": off for name, off in SOURCES.items()})
    out.update({f"only {name}": {k: v for k, v in ALL_OFF.items() if k not in off}
                for name, off in SOURCES.items()})  # fmt: skip
    out["rest noise only"] = ALL_OFF
    return out


@dataclass(frozen=True)
class Recorded:
    """A closed-loop trial: the contact of every frame, the model's slip call per frame seq,
    whether the command after each frame asked eq. (11) to move, and the first frame the
    controller stabilized on (its first "slip" acted on, moving or not)."""

    contacts: list[ContactState]
    said: dict[int, bool]
    pressing: np.ndarray  # (frames,) bool: the command answering frame k asked to move
    first: int | None  # None: the controller never stabilized


def closed_loop_trial(spec: TrialSpec, model: SlipModel, sensor_seed: int = 0) -> Recorded:
    """The trial in process, recording what the arm gives the sensor."""
    arm, contacts = arm_core(spec), []
    try:
        sensor, controller = sensor_core(spec, sensor_seed), controller_core(spec)
        on_contact = sensor.on_contact
        sensor.on_contact = lambda c: (contacts.append(c), on_contact(c))[1]
        predictor = PredictorCore([model])
        trace = run_loop(arm, sensor, predictor, controller, spec.max_frames, spec.end_on_drop)
    finally:
        arm.close()
    stabilize = np.array([cmd.mode == "stabilize" for cmd in trace.commands])
    moving = np.array([any(cmd.linear) for cmd in trace.commands])
    first = np.flatnonzero(stabilize)
    return Recorded(contacts, {p.seq: p.slip for p in trace.predictions}, stabilize & moving,
                    int(first[0]) if len(first) else None)  # fmt: skip


def limit_jitter(rec: Recorded, at_limit: np.ndarray) -> dict[str, list[float]]:
    """At the press limit, split by whether the frame before asked to press: per frame, the
    largest change of Fn over one physics substep (N) and whether the closed loop said slip."""
    fn = np.array([c.normal_force for c in rec.contacts])
    prev = np.concatenate([fn[:1, -1], fn[:-1, -1]])  # the last substep of the frame before
    step = np.abs(np.diff(np.column_stack([prev, fn]), axis=1)).max(axis=1)
    said = np.array([rec.said.get(c.seq, False) for c in rec.contacts])
    asked = np.concatenate([[False], rec.pressing[: len(fn) - 1]])
    out: dict[str, list[float]] = {}
    for name, k in (("pressing asked", at_limit & asked), ("nothing asked", at_limit & ~asked)):
        out[f"{name} dFn"] = step[k].tolist()
        out[f"{name} said"] = said[k].astype(float).tolist()
    return out


def replayed(spec: TrialSpec, model: SlipModel, contacts: Sequence[ContactState],
             changes: Mapping[str, float], sensor_seed: int = 0) -> dict[int, bool]:  # fmt: skip
    """The model's slip call per frame seq on the sensor re-simulated with `changes`."""
    sensor = sensor_core(spec, sensor_seed, changes=changes)
    predictor, said = PredictorCore([model]), {}
    for contact in contacts:
        for msg in sensor.on_contact(contact):
            if isinstance(msg, SensorBaseline):
                predictor.on_baseline(msg)
                continue
            said.update((p.seq, p.slip) for p in predictor.on_frame(msg))
    return said


def frame_kinds(contacts: Sequence[ContactState], first: int) -> dict[str, np.ndarray]:
    """Masks over the frames from `first` on, in contact: skin still (true sliding speed below
    the slip label's threshold) or sliding; still frames at or below the press limit."""
    fn = np.array([c.normal_force for c in contacts])  # (frames, substeps)
    v = np.linalg.norm(np.array([c.slip_velocity for c in contacts]), axis=2).mean(axis=1)
    after = (np.arange(len(contacts)) >= first) & (fn.max(axis=1) > 0.0)
    still = after & (v < SLIP_SPEED_THRESH_M_S)
    at_limit = still & (fn.mean(axis=1) > PRESS_LIMIT_N - LIMIT_BAND_N)
    return {"still": still, "at_limit": at_limit, "below_limit": still & ~at_limit,
            "sliding": after & ~still}  # fmt: skip


class SourceRow(msgspec.Struct, frozen=True):
    """Slip calls over frames of each kind: [said slip, frames]."""

    variant: str
    counts: dict[str, list[int]]


def source_table(trials: Sequence[TrialSpec], model_of: Callable[[str], SlipModel],
                 sensor_seed: int = 0, progress: Callable[[str], None] = print
                 ) -> tuple[list[SourceRow], dict[str, list[float]], int, int]:  # fmt: skip
    """Every variant's slip calls summed over `trials`; (rows, `limit_jitter` over the trials,
    closed-loop calls the plain replay reproduced, closed-loop calls)."""
    kinds = ("still", "at_limit", "below_limit", "sliding")
    totals = {name: {k: [0, 0] for k in kinds} for name in variants()}
    same = total = 0
    jitter: dict[str, list[float]] = {}
    for spec in trials:
        model = model_of(spec.model)
        rec = closed_loop_trial(spec, model, sensor_seed)
        if rec.first is None:
            progress(f"{spec.trial}: never pressed, left out")
            continue
        contacts, closed = rec.contacts, rec.said
        masks = frame_kinds(contacts, rec.first)
        for key, values in limit_jitter(rec, masks["at_limit"]).items():
            jitter.setdefault(key, []).extend(values)
        seqs = [c.seq for c in contacts]
        for name, changes in variants().items():
            said = replayed(spec, model, contacts, changes, sensor_seed)
            calls = np.array([said.get(s, False) for s in seqs])
            if not changes:
                same += sum(said.get(s) == slip for s, slip in closed.items())
                total += len(closed)
            for k in kinds:
                totals[name][k][0] += int(calls[masks[k]].sum())
                totals[name][k][1] += int(masks[k].sum())
        progress(f"{spec.trial} {spec.object}: {int(masks['still'].sum())} still frames, "
                 f"{int(masks['at_limit'].sum())} at the press limit")  # fmt: skip
    return [SourceRow(n, c) for n, c in totals.items()], jitter, same, total


def render(rows: Sequence[SourceRow], jitter: Mapping[str, list[float]], same: int, total: int,
           title: str) -> str:  # fmt: skip
    """Markdown: the share of frames said slip per variant and kind of frame, and the force's
    jitter at the press limit."""

    def cell(said_frames: list[int]) -> str:
        said, frames = said_frames
        return f"{said}/{frames} ({said / frames:.0%})" if frames else "-"

    head = ["Pac sources", "skin still", f"still, Fn within {LIMIT_BAND_N:g} N of the "
            f"{PRESS_LIMIT_N:g} N press limit", "still, below it", "skin sliding"]  # fmt: skip
    body = [[r.variant] + [cell(r.counts[k]) for k in ("still", "at_limit", "below_limit",
                                                      "sliding")] for r in rows]  # fmt: skip
    limit = []
    for name in ("pressing asked", "nothing asked"):
        step, said = jitter.get(f"{name} dFn", []), jitter.get(f"{name} said", [])
        if step:
            q = np.percentile(np.asarray(step) * 1e3, [25, 50, 75])
            limit.append([name, len(step), f"{q[1]:.1f} [{q[0]:.1f}, {q[2]:.1f}]",
                          f"{np.mean(said):.0%}"])  # fmt: skip
    limit_head = ["the frame before", "frames", "largest Fn change in one substep, mN: median "
                  "[quartiles]", "said slip (closed loop)"]  # fmt: skip
    return (
        f"{title}\n\nFrames said slip after the first press. The plain replay gave the "
        f"closed loop's call on {same} of {total} frames.\n\n{md_table(head, body)}\n\n"
        f"Still frames at the press limit, by what the controller asked the frame before:\n\n"
        f"{md_table(limit_head, limit)}\n"
    )


def pick(trials: Sequence[TrialSpec], per_object: int) -> list[TrialSpec]:
    """The first `per_object` trials of each object, in campaign order."""
    seen: dict[str, int] = {}
    out = []
    for spec in trials:
        if seen.get(spec.object, 0) < per_object:
            seen[spec.object] = seen.get(spec.object, 0) + 1
            out.append(spec)
    return out


def run(args) -> int:
    """`slipguard experiment pac-sources`: the table for a plane campaign's trials of one
    feature and horizon, with the campaign's models."""
    from slipguard.config.files import ConfigError, load_config
    from slipguard.experiments.campaigns import PlaneCampaign, plane_trials
    from slipguard.predictor.runtime import load_registry

    c = load_config(PlaneCampaign, args.config)
    trials = [p.spec for p in plane_trials(c) if p.feature == args.feature and p.tau == args.tau]
    if not trials:
        raise ConfigError(f"the campaign has no {args.feature} trials at tau_f {args.tau} "
                          f"(features {c.features}, horizons {c.horizons})")  # fmt: skip
    models: dict[str, SlipModel] = {}

    def model_of(name: str) -> SlipModel:
        if name not in models:
            models[name] = load_registry(args.models, [name])[0]
        return models[name]

    picked = pick(trials, args.per_object)
    rows, jitter, same, total = source_table(picked, model_of, args.sensor_seed)
    title = (f"{args.feature}, tau_f {args.tau}: {len(picked)} plane trials "
             f"({args.per_object} per object), the campaign's models")  # fmt: skip
    text = render(rows, jitter, same, total, title)
    print(text)
    if args.out:
        args.out.write_text(text)
    return 0
