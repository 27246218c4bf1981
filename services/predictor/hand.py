"""The predictor core of a hand: one PredictorCore per finger, the served models shared.

A lab streams several BioTacs at once (`[predictor] fingers`). Each finger keeps its own
baseline, trial attempt and feature history (a finger's frames never enter another's
features), while the models are validated once and served to every finger: each finger binds
its own buffers to the same onnxruntime sessions, and the fused session of a feature (fused.py)
is built once for the whole hand. Swaps, rollbacks and removals apply to every finger between
two frames, so all fingers always answer with the same models. The API is PredictorCore's with
a `finger` argument where state is per finger, so ModelService serves a hand unchanged;
`on_frames` answers the frames of several fingers with one inference call per model.
"""

from __future__ import annotations

from cryptography.hazmat.primitives.asymmetric.ed25519 import Ed25519PublicKey

from slipguard.messages import BioTacFrame, SensorBaseline, SlipPrediction
from slipguard.predictor.check_set import CheckSet
from slipguard.predictor.core import PredictorCore
from slipguard.predictor.models import ModelCard
from slipguard.predictor.runtime import Fusion, SlipModel, run_batched


class HandCore:
    """Frames of every finger in, each finger's SlipPredictions out; models shared."""

    def __init__(
        self,
        fingers: list[str],
        models: list[SlipModel],
        trusted: Ed25519PublicKey | None = None,
        check: CheckSet | None = None,
        *,
        fuse: bool = True,
    ) -> None:
        if not fingers or len(set(fingers)) != len(fingers):
            raise ValueError(f"a hand needs distinct finger names, got {fingers}")
        self.fingers = list(fingers)
        self.fuse = fuse  # fuse in serve_only too (False: the shell fuses beside its loop)
        self.cores = {f: PredictorCore(models, trusted, check, fuse=False) for f in fingers}
        self._first = self.cores[self.fingers[0]]
        if fuse:
            self.adopt(self.fusion().build())

    # -- per finger ------------------------------------------------------------------------
    def on_baseline(self, finger: str, baseline: SensorBaseline) -> None:
        """That finger's new baseline: its trial and feature history restart (§2.3)."""
        self.cores[finger].on_baseline(baseline)

    def on_frame(self, finger: str, frame: BioTacFrame, *, infer: bool = True
                 ) -> list[SlipPrediction]:  # fmt: skip
        """p(slip) of every model for that finger's frame (PredictorCore.on_frame)."""
        return self.cores[finger].on_frame(frame, infer=infer)

    def on_frames(self, frames: list[tuple[str, BioTacFrame]]) -> list[list[SlipPrediction]]:
        """Frames of distinct fingers (one tick of the hand) in, each one's predictions out (as
        `on_frame` gives them), with one inference call per model or fused feature for all of
        them (runtime.run_batched): a hand's onnxruntime overhead is paid once a tick."""
        fingers = [finger for finger, _ in frames]
        if len(set(fingers)) != len(fingers):
            raise ValueError(f"one frame per finger in a batch, got {fingers}")
        staged = [(self.cores[f], frame, self.cores[f].stage(frame)) for f, frame in frames]
        run_batched([core.stream for core, _, tared in staged if tared is not None])
        return [[] if tared is None else core.answer(frame, tared) for core, frame, tared in staged]

    def has_baseline(self, finger: str) -> bool:
        return self.cores[finger].baseline is not None

    def reset(self) -> None:
        """A new trial: every finger forgets its baseline and history."""
        for core in self.cores.values():
            core.reset()

    # -- the served models, the same on every finger -----------------------------------------
    @property
    def names(self) -> list[str]:
        return self._first.names

    def cards(self) -> dict[str, ModelCard]:
        return self._first.cards()

    def serve_only(self, models: list[SlipModel]) -> None:
        for core in self.cores.values():
            core.serve_only(models)
        if self.fuse:
            self.adopt(self.fusion().build())

    def prepare(self, card_bytes: bytes, onnx_bytes: bytes, signature: bytes = b"", *,
                isolate: bool = False) -> SlipModel:  # fmt: skip
        """The validated model of a swap, once for the hand (PredictorCore.prepare)."""
        return self._first.prepare(card_bytes, onnx_bytes, signature, isolate=isolate)

    # Every finger serves the same models with the same history, so a refusal comes from the
    # first finger, before any finger has changed.
    def install(self, model: SlipModel) -> ModelCard:
        """Serve a prepared model on every finger."""
        return [core.install(model) for core in self.cores.values()][0]

    def rollback(self, name: str) -> ModelCard:
        return [core.rollback(name) for core in self.cores.values()][0]

    def remove(self, name: str) -> ModelCard:
        return [core.remove(name) for core in self.cores.values()][0]

    # -- fusion (fused.py): one session per feature for the whole hand ----------------------
    def fusion(self) -> Fusion:
        fusion = Fusion(())
        for core in self.cores.values():
            fusion = fusion + core.fusion()
        return fusion

    def adopt(self, fusion: Fusion) -> int:
        return sum(core.adopt(fusion) for core in self.cores.values())

    @property
    def fused(self) -> int:
        """Feature groups answering in one call, over every finger."""
        return sum(core.fused for core in self.cores.values())

    @property
    def generation(self) -> tuple[int, int]:
        """Changes with every change of the served set (which every finger makes together, so
        the first finger's count stands for the hand: read on every frame, it costs O(1))."""
        return self._first.generation
