"""A lab's check set: labelled trials a swapped model must score on before it is served.

A card's test F-score is written by whoever sends the model, so it proves nothing (issue 14: a
model that always says "no slip" came with a card claiming F 0.946). With `[predictor]
check_set`, the predictor scores every swapped model on the lab's own trials (any dataset
directory: a collection, or the lab's labelled recordings from `import-real`), with the
model's feature and horizon and the trials' stored labels (the lab's truth, not a scheme the
card picks; the code training uses, `training/frames.py`), and refuses it below
`check_min_f1`. Slow work: it runs in the validation child (validate.py).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path

from slipguard.constants import LABEL_SLIP, LABEL_STATIC
from slipguard.data.dataset import Trial, load_dataset, read_manifest
from slipguard.errors import UserError
from slipguard.predictor.models import ModelQualityError
from slipguard.predictor.runtime import SlipModel, msgspec_to_dict
from slipguard.predictor.scores import scores_of
from slipguard.predictor.training.frames import build_frames, trial_features
from slipguard.tactile.features import feature_from_card


@dataclass(frozen=True)
class CheckScore:
    """A model's slip-class F-score on the check set's frames at its horizon."""

    f1: float
    n_frames: int
    n_slip: int


def _as_check(trial: Trial) -> Trial:
    """A trial as check data: its stored labels are the lab's truth (the card does not choose
    the scheme it is scored on); any dataset will do, an imported recording too."""
    meta = {"object": "unknown", "split": "check", "id": "?"} | trial.meta
    return dataclasses.replace(trial, meta=meta)


@dataclass(frozen=True)
class CheckSet:
    """A `slipguard collect` dataset directory (object, split and labels per trial) and the
    F-score a swapped model must reach on all of its frames."""

    root: Path
    min_f1: float  # [predictor] check_min_f1

    def __post_init__(self) -> None:
        if not 0.0 <= self.min_f1 <= 1.0:
            raise UserError(f"check_min_f1 {self.min_f1}: must be in [0, 1]")
        try:
            read_manifest(self.root)
        except (ValueError, OSError) as err:  # DatasetError is a ValueError
            raise UserError(f"check set {self.root}: {err}") from None

    def score(self, model: SlipModel) -> CheckScore:
        """F-score of `model` on every check frame with a target at its horizon (§3.3)."""
        card, tau = model.card, model.card.horizon.frames
        try:
            trials = [_as_check(t) for t in load_dataset(self.root)]
            feature = feature_from_card(msgspec_to_dict(card.feature))
        except (ValueError, UserError, OSError) as err:  # features: ValueError
            why = f"{model.source}: cannot score on the check set: {err}"
            raise ModelQualityError(why) from None
        if not any(((t.label == LABEL_STATIC) | (t.label == LABEL_SLIP)).any() for t in trials):
            raise ModelQualityError(
                f"{model.source}: the check set {self.root} has no frame with a slip label "
                "(static or slip): it cannot score the model"
            )
        frames = build_frames(trials, trial_features(trials, feature), tau)
        label = model.predict(frames.X)[0] if len(frames.y) else frames.y
        return CheckScore(scores_of(frames.y, label)["f1"], len(frames.y), int(frames.y.sum()))

    def check(self, model: SlipModel) -> CheckScore:
        """The score, or ModelQualityError naming it when below the bar (or unscorable)."""
        s = self.score(model)
        tau = model.card.horizon.frames
        if s.n_slip == 0:
            raise ModelQualityError(
                f"{model.source}: the check set {self.root} has no slip frame at tau_f {tau}: "
                "it cannot score the model"
            )
        if not s.f1 >= self.min_f1:  # NaN (never says slip on a set with slip) fails too
            claim = model.card.test.f1
            raise ModelQualityError(
                f"{model.source}: F-score {s.f1:.3f} on the check set {self.root} ({s.n_frames} "
                f"frames, {s.n_slip} slip, tau_f {tau}) is below check_min_f1 {self.min_f1:g}; "
                f"its card claims {'none' if claim is None else f'{claim:.3f}'}"
            )
        return s
