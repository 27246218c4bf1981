"""Sim-to-real check (issue 12): models trained on simulated data only, run on real recordings.

The models are those `slipguard train` makes (`SIM_TO_REAL`: delta and complex_delta forests
and the spectral classifier, tau_f = 0 and 10 frames, S2), trained on a simulated dataset,
exported and loaded as the predictor serves them (`predictor.runtime.SlipModel`); their feature
rows come from the same `tactile.features` code on each real trial's tared frames.

Per file (a Penn trial group, both fingers pooled; a slide CSV sample) and model, two shares:

- false alarms: held frames called slip, the realism report's press and hold classes
  together (`frame_classes`). Penn: the squeeze-and-hold phase of `sensor.realism.penn_phases`,
  the squeeze included; slide CSVs: static frames of the velocity rule (§3.3) in runs of at
  least HOLD_MIN_RUN (not a speed dip mid-slide).
- hits: sliding frames called slip. Penn: the slide phase; slide CSVs: the slip frames.

A model of horizon tau answers for frame t + tau, so frame t counts when t + tau lies in the
phase. The slide CSVs are ~98% slip frames: an "always slip" classifier scores as well there,
so their hit rates are labelled "no evidence". The issue's targets are checked for the default
simulated-data detector (`DETECTOR`) on the Penn recordings only.
"""

from __future__ import annotations

import math
import tempfile
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from slipguard.constants import LABEL_SLIP
from slipguard.data.dataset import Trial
from slipguard.markdown import md_table
from slipguard.predictor.models import Registry
from slipguard.predictor.runtime import SlipModel, feature_key, load_registry
from slipguard.predictor.training.export import TrainingData, train_to_registry
from slipguard.predictor.training.frames import trial_features
from slipguard.predictor.training.train import ModelSpec, TrainConfig, plan_jobs
from slipguard.sensor.realism import PENN_SOURCE, frame_classes

HORIZONS = [0, 10]  # tau_f: the detector and a 100 ms predictor
SIM_TO_REAL = TrainConfig(
    models=[
        ModelSpec(feature="delta", horizons=HORIZONS),
        ModelSpec(feature="complex_delta", horizons=HORIZONS),
        ModelSpec(classifier="spectral", horizons=HORIZONS),
    ]
)
DETECTOR = "delta-forest-t00-S2"  # the `slipguard train` default detector (issue 12's targets)
FEW_TRIALS = 100  # below this a forest's sim-to-real figures swing between runs (12 trials:
# the default detector's Penn hold false alarms were 4-34% as the rig changed; 420: 90-95%)
HOLD_FA_MAX = 0.10  # target: at most 10% of Penn hold frames called slip
SLIDE_HIT_MIN = 0.70  # target: at least 70% of Penn slide frames called slip
PENN, SLIDE = PENN_SOURCE, "biotac-slide"


@dataclass
class Counts:
    """Frames called slip out of frames seen, for the hold and the slide frames of one file."""

    hold_called: int = 0
    hold: int = 0
    slide_called: int = 0
    slide: int = 0

    def add(self, calls: np.ndarray, hold: np.ndarray, slide: np.ndarray) -> None:
        """Count one trial's slip calls on its hold and slide masks."""
        self.hold_called += int(np.count_nonzero(calls & hold))
        self.hold += int(np.count_nonzero(hold))
        self.slide_called += int(np.count_nonzero(calls & slide))
        self.slide += int(np.count_nonzero(slide))

    @property
    def false_alarms(self) -> float:
        """Share of hold frames called slip (NaN without hold frames)."""
        return self.hold_called / self.hold if self.hold else math.nan

    @property
    def hits(self) -> float:
        """Share of slide frames called slip (NaN without slide frames)."""
        return self.slide_called / self.slide if self.slide else math.nan


@dataclass
class FileScore:
    """One real file's counts per model, and its share of slip frames (what always-slip scores)."""

    source: str
    file: str
    counts: dict[str, Counts] = field(default_factory=dict)
    slip_frames: int = 0
    known_frames: int = 0


# --- models -----------------------------------------------------------------------------------


def train_models(
    dataset: Path, registry: Path | None = None, seed: int = 0, n_jobs: int = 2
) -> list[SlipModel]:
    """Train `SIM_TO_REAL` on the simulated dataset as `slipguard train` does; the served models."""
    if registry is None:  # the loaded models keep their ONNX in memory: the files can go
        with tempfile.TemporaryDirectory(prefix="slipguard-sim2real-") as tmp:
            return train_models(dataset, Path(tmp), seed, n_jobs)
    data = TrainingData(dataset)
    jobs = plan_jobs(SIM_TO_REAL, data.objects)
    train_to_registry(jobs, data, Registry(registry), seed, n_jobs, progress=False)
    return load_registry(registry, [j.name for j in jobs])


# --- frames to judge --------------------------------------------------------------------------


def shift(mask: np.ndarray, tau: int) -> np.ndarray:
    """mask[t + tau] at t (False past the end): the frames whose target frame is in `mask`."""
    out = np.zeros_like(mask)
    out[: max(len(mask) - tau, 0)] = mask[tau:]
    return out


def judged_frames(
    trial: Trial, tau: int, classes: dict[str, np.ndarray] | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """(hold, slide) masks of the frames a horizon-tau model is judged on: the realism report's
    own classes (`frame_classes`: Penn phases; held runs and slip frames of the velocity rule;
    pass them when already found), the press with the hold, shifted by tau (module docstring)."""
    classes = frame_classes(trial) if classes is None else classes
    return shift(classes["press"] | classes["hold"], tau), shift(classes["slide"], tau)


def file_of(trial: Trial) -> str:
    """The file a trial is reported under: Penn `<file>:<group>`, a slide CSV sample's path."""
    meta = trial.meta
    return f"{meta['file']}:{meta['group']}" if "group" in meta else str(meta["file"])


def slip_calls(models: Sequence[SlipModel], trials: Sequence[Trial]) -> dict[str, list[np.ndarray]]:
    """Per model, each trial's slip labels (bool per frame); features computed once per card."""
    rows: dict[str, list[np.ndarray]] = {}
    calls: dict[str, list[np.ndarray]] = {}
    for model in models:
        key = feature_key(model)
        if key not in rows:
            rows[key] = trial_features(list(trials), model.feature)
        X = np.concatenate(rows[key])
        labels = model.predict(X)[0].astype(bool)
        calls[model.name] = np.split(labels, np.cumsum([len(r) for r in rows[key]])[:-1])
    return calls


def score_files(models: Sequence[SlipModel], trials: Sequence[Trial]) -> list[FileScore]:
    """Counts per real file and model (Penn fingers of one trial group pooled)."""
    calls = slip_calls(models, trials)
    files: dict[str, FileScore] = {}
    for i, trial in enumerate(trials):
        name = file_of(trial)
        score = files.setdefault(name, FileScore(str(trial.meta.get("source")), name))
        known = trial.label >= 0
        score.slip_frames += int(np.count_nonzero(trial.label == LABEL_SLIP))
        score.known_frames += int(np.count_nonzero(known))
        classes = frame_classes(trial)  # once per trial: the Penn phases are searched for
        for model in models:
            hold, slide = judged_frames(trial, model.card.horizon.frames, classes)
            score.counts.setdefault(model.name, Counts()).add(calls[model.name][i], hold, slide)
    return list(files.values())


# --- the report -------------------------------------------------------------------------------


def _pct(x: float) -> str:
    return "–" if not math.isfinite(x) else f"{100 * x:.1f}%"


def pooled(scores: Sequence[FileScore], model: str) -> Counts:
    """One model's counts summed over files."""
    total = Counts()
    for s in scores:
        c = s.counts[model]
        total.hold_called += c.hold_called
        total.hold += c.hold
        total.slide_called += c.slide_called
        total.slide += c.slide
    return total


def always_slip(scores: Sequence[FileScore]) -> float:
    """Accuracy of a classifier that always says slip: the share of labelled frames that slip."""
    known = sum(s.known_frames for s in scores)
    return sum(s.slip_frames for s in scores) / known if known else math.nan


def file_table(scores: Sequence[FileScore], models: Sequence[str]) -> str:
    """Markdown: one row per file, per model "false alarms / hits"."""
    header = ["file", "hold / slide frames (tau 0)", *(f"{m}: FA / hits" for m in models)]
    rows = []
    for s in scores:
        c0 = s.counts[models[0]]
        cells = [f"{_pct(s.counts[m].false_alarms)} / {_pct(s.counts[m].hits)}" for m in models]
        rows.append([s.file, f"{c0.hold} / {c0.slide}", *cells])
    return md_table(header, rows)


def _finite(values: Sequence[float]) -> np.ndarray:
    """The finite values (shares are NaN for a file or run without such frames)."""
    v = np.asarray(values, dtype=np.float64)
    return v[np.isfinite(v)]


def _file_range(scores: Sequence[FileScore], model: str, attr: str) -> str:
    values = _finite([getattr(s.counts[model], attr) for s in scores])
    return f"{_pct(values.min())}..{_pct(values.max())}" if len(values) else "–"


def summary_table(by_source: dict[str, list[FileScore]], models: Sequence[str]) -> str:
    """Markdown: per model and source, pooled false alarms and hits, with the per-file range."""
    header = ["model", "source", "false alarms (hold)", "per file", "hits (slide)", "per file"]
    rows = []
    for model in models:
        for source, scores in by_source.items():
            c = pooled(scores, model)
            hits = _pct(c.hits)
            if source == SLIDE:
                hits += f" (no evidence: always-slip scores {_pct(always_slip(scores))})"
            fa_range = _file_range(scores, model, "false_alarms")
            rows.append([model, source, _pct(c.false_alarms), fa_range, hits,
                         _file_range(scores, model, "hits")])  # fmt: skip
    return md_table(header, rows)


def _met(ok: bool) -> str:
    return "met" if ok else "NOT met"


def target_lines(penn: Sequence[FileScore], models: Sequence[str]) -> list[str]:
    """The issue's targets for the default detector on Penn, with the measured figures."""
    if DETECTOR not in models or not penn:
        return [f"Targets not checked: no {DETECTOR} model or no Penn recordings."]
    c = pooled(penn, DETECTOR)
    return _target_pair(c.false_alarms, c.hits)


def _target_pair(fa: float, hits: float) -> list[str]:
    """The two target lines for a false-alarm and a hit share."""
    return [
        f"- hold false alarms {_pct(fa)} (target <= {_pct(HOLD_FA_MAX)}): "
        f"**{_met(fa <= HOLD_FA_MAX)}**",
        f"- slide hits {_pct(hits)} (target >= {_pct(SLIDE_HIT_MIN)}): "
        f"**{_met(hits >= SLIDE_HIT_MIN)}**",
    ]


def _finite_median(values: Sequence[float]) -> float:
    """Median of the finite values (NaN if none; with two, their midpoint)."""
    v = _finite(values)
    return float(np.median(v)) if len(v) else math.nan


def _median_range(values: Sequence[float]) -> str:
    """The finite values' median [min, max] as percentages ("–" if none)."""
    v = _finite(values)
    if not len(v):
        return "–"
    return f"{_pct(_finite_median(v))} [{_pct(float(v.min()))}, {_pct(float(v.max()))}]"


def collection_figures(runs: Sequence[Sequence[FileScore]], model: str, source: str
                       ) -> tuple[list[float], list[float]]:  # fmt: skip
    """(false alarms, hits) of `model` on `source`, pooled over its files, one per run (a run:
    the models learnt from one simulated collection, scored on the real files)."""
    fa, hits = [], []
    for scores in runs:
        c = pooled([s for s in scores if s.source == source], model)
        fa.append(c.false_alarms)
        hits.append(c.hits)
    return fa, hits


def collection_table(runs: Sequence[Sequence[FileScore]], models: Sequence[str]) -> str:
    """Markdown: per model and source, the pooled false alarms and hits as median [min, max]
    over the runs."""
    sources = list(dict.fromkeys(s.source for s in runs[0]))
    header = ["model", "source", "false alarms (hold)", "hits (slide)"]
    rows = []
    for model in models:
        for source in sources:
            fa, hits = collection_figures(runs, model, source)
            rows.append([model, source, _median_range(fa), _median_range(hits)])
    return md_table(header, rows)


def collection_lines(runs: Sequence[Sequence[FileScore]], models: Sequence[str]) -> list[str]:
    """The issue's targets for the default detector on Penn, on the median over the runs."""
    if DETECTOR not in models:
        return [f"Targets not checked: no {DETECTOR} model."]
    if not any(s.source == PENN for scores in runs for s in scores):
        return ["Targets not checked: no Penn recordings."]
    fa, hits = (_finite_median(v) for v in collection_figures(runs, DETECTOR, PENN))
    return _target_pair(fa, hits)


def collection_markdown(runs: Sequence[Sequence[FileScore]], models: Sequence[str],
                        names: Sequence[str], how: str = "") -> str:  # fmt: skip
    """The section over several training datasets (`names`: one per run; `how`: how they
    differ, e.g. the seeds of one collection's settings)."""
    return "\n".join([
        f"### Over {len(runs)} simulated collections\n",
        f"The same models learnt from each of {', '.join(names)} in turn{how}, scored on the "
        "same real files. Cells: the pooled figure, median [min, max] over the collections. "
        "The figures of the one collection above are one draw of these.\n",
        f"Targets for {DETECTOR} on the Penn recordings, on the median:\n",
        *collection_lines(runs, models),
        "",
        collection_table(runs, models) + "\n",
    ])  # fmt: skip


def collections_payload(runs: Sequence[Sequence[FileScore]], models: Sequence[str],
                        names: Sequence[str]) -> list[dict]:  # fmt: skip
    """Machine-readable figures per run (sim_to_real_collections.json): pooled per source."""
    out = []
    for name, scores in zip(names, runs, strict=True):
        row: dict = {"collection": name}
        for model in models:
            row[model] = {}
            for source in dict.fromkeys(s.source for s in scores):
                c = pooled([s for s in scores if s.source == source], model)
                row[model][source] = {"false_alarms": c.false_alarms, "hits": c.hits}
        out.append(row)
    return out


def _dataset_note(models: Sequence[SlipModel], loads: Sequence[float] | None) -> str:
    card = models[0].card.training
    where = Path(card.dataset.path).name  # a name, not a machine's (temporary) path
    few = card.dataset.n_trials < FEW_TRIALS
    caveat = (
        (
            " Few trials: these figures move with the rig and the seed; for the default "
            "detector train on a `slipguard collect` dataset (--train-dataset)."
        )
        if few
        else ""
    )
    at = "" if not loads else f" at {', '.join(f'{x:g}' for x in loads)} tared counts"
    return (f"Models trained on {card.dataset.n_trials} simulated trials{at} (dataset {where}, "
            f"strategy {card.strategy}, seed {card.seed}).{caveat}")  # fmt: skip


def sim_to_real_markdown(
    models: Sequence[SlipModel],
    scores: Sequence[FileScore],
    loads: Sequence[float] | None = None,
    spread: str = "",
) -> str:
    """The report section: targets, the summary per model and source, and one table per source;
    `loads`, the training collection's target pressures, named in its first line; `spread`,
    the section over several collections (`collection_markdown`), after the summary."""
    names = [m.name for m in models]
    by_source: dict[str, list[FileScore]] = {}
    for s in scores:
        by_source.setdefault(s.source, []).append(s)
    parts = [
        "## Sim-to-real check\n",
        f"{_dataset_note(models, loads)} FA: share of held frames called slip (false alarms); "
        "hits: share of sliding frames called slip. Penn phases are found from the signals "
        "(`penn_phases`); slide CSV frames by the velocity rule. A horizon-tau model is judged "
        "on frame t when frame t + tau lies in the phase.\n",
        f"Targets for the default simulated-data detector ({DETECTOR}) on the Penn recordings:\n",
        *target_lines(by_source.get(PENN, []), names),
        "",
        summary_table(by_source, names) + "\n",
    ]
    if spread:
        parts.append(spread)
    for source, rows in by_source.items():
        note = " (no evidence: always-slip scores " + _pct(always_slip(rows)) + ")"
        parts += [f"### {source} per file{note if source == SLIDE else ''}\n",
                  file_table(rows, names) + "\n"]  # fmt: skip
    return "\n".join(parts)


def payload(scores: Sequence[FileScore]) -> dict:
    """Machine-readable figures (sim_to_real.json): shares per file and model."""
    return {
        s.file: {
            "source": s.source,
            **{
                m: {
                    "false_alarms": c.false_alarms,
                    "hits": c.hits,
                    "hold_frames": c.hold,
                    "slide_frames": c.slide,
                }
                for m, c in s.counts.items()
            },  # fmt: skip
        }
        for s in scores
    }
