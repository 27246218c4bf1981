"""The predictor service's pure core: frames in, one SlipPrediction per served model out.

A frame out of contact (tared Pdc under the labels' contact threshold) is never slip: its
predictions say `contact=False`, `slip=False`, probability 0, whatever the model computed.

Models are swapped and rolled back between two frames (the shell calls `swap` from the same
loop that calls `on_frame`), so no frame is missed or answered twice. A candidate model is
validated by `SlipModel` before it replaces anything (card, sha256, the ONNX guard, input
size, a finite test inference; the signature and the lab's check set when configured); a
refused one leaves the served set as it was. Memory is
bounded: at most MAX_SERVED models are served and MAX_HISTORY earlier versions of each kept
for rollback (the oldest is forgotten); `remove` stops serving a model.
"""

from __future__ import annotations

import numpy as np
from cryptography.hazmat.primitives.asymmetric.ed25519 import Ed25519PublicKey

from slipguard.constants import P_THRESH_COUNTS, X_PDC
from slipguard.messages import BioTacFrame, ModelSwap, SensorBaseline, SlipPrediction
from slipguard.predictor.check_set import CheckSet
from slipguard.predictor.models import ModelCard, RegistryError, decode_card
from slipguard.predictor.runtime import Fusion, SlipModel, StreamingPredictor
from slipguard.predictor.signing import check_signed
from slipguard.predictor.validate import validate_in_child

MAX_SERVED = 16  # models served at once (a 100 Hz loop runs every one per frame)
MAX_HISTORY = 3  # earlier versions kept per model for rollback


class PredictorCore:
    """Tares frames with the sensor's baseline and runs every served model on each frame."""

    def __init__(
        self,
        models: list[SlipModel],
        trusted: Ed25519PublicKey | None = None,
        check: CheckSet | None = None,
        *,
        fuse: bool = True,
    ) -> None:
        self.trusted = trusted  # a swap must be signed by this key (None: no signing required)
        self.check = check  # a swap must score on these trials (None: no check)
        self.fuse = fuse  # fuse in serve_only (False: the shell fuses beside its loop)
        self._served_sets = 0
        self._served_horizons: tuple[tuple[int, int] | None, list[tuple[str, int]]] = (None, [])
        self.serve_only(models)
        self.baseline: np.ndarray | None = None
        self.run = 0  # the baseline's trial attempt, carried by every prediction

    def serve_only(self, models: list[SlipModel]) -> None:
        """Serve exactly `models` from now on (history and rollback versions forgotten); with
        `fuse`, the models of each feature answer in one onnxruntime call (fused.py)."""
        self._models: dict[str, SlipModel] = {}
        self._history: dict[str, list[SlipModel]] = {}  # earlier versions, for rollback
        self._stream = StreamingPredictor()
        self._served_sets += 1
        for model in models:
            self._serve(model)
        if self.fuse:
            self._stream.fuse()

    def fusion(self) -> Fusion:
        """The feature groups to fuse after a change of the served set; build it off the loop,
        then `adopt` it in the loop (runtime.StreamingPredictor)."""
        return self._stream.fusion()

    def adopt(self, fusion: Fusion) -> int:
        """Install a built fusion (between two frames); how many of its runs were still fresh."""
        return self._stream.adopt(fusion)

    @property
    def fused(self) -> int:
        """The features whose models answer in one onnxruntime call now."""
        return self._stream.fused

    @property
    def generation(self) -> tuple[int, int]:
        """Changes with every change of the served set (serve_only, swap, rollback, removal)."""
        return self._served_sets, self._stream.generation

    @property
    def names(self) -> list[str]:
        return self._stream.names

    def cards(self) -> dict[str, ModelCard]:
        return {name: self._models[name].card for name in self.names}

    def reset(self) -> None:
        """A new trial: forget the baseline (no predictions until the next one) and history."""
        self.baseline = None
        self._stream.reset()

    def on_baseline(self, baseline: SensorBaseline) -> None:
        """A new baseline starts a new trial: the features' history restarts (§2.3)."""
        self.baseline = np.asarray(baseline.values, float)
        self.run = baseline.run
        self._stream.reset()

    def on_frame(self, frame: BioTacFrame, *, infer: bool = True) -> list[SlipPrediction]:
        """p(slip) of every model for this frame; nothing until the baseline is known. With
        `infer=False` the frame only enters the features' history (a superseded frame)."""
        tared = self.stage(frame)
        if tared is None or not infer:
            return []
        self._stream.run()
        return self.answer(frame, tared)

    def stage(self, frame: BioTacFrame) -> np.ndarray | None:
        """The frame into the features' history and the models' input rows, not yet inferred
        (`on_frame`, or a hand's batched run, infers; then `answer`); its tared counts, or
        None before the baseline is known."""
        if self.baseline is None:
            return None
        tared = frame.vector() - self.baseline
        self._stream.feed(tared)
        return tared

    @property
    def stream(self) -> StreamingPredictor:
        """The served models' streamer (for a hand's batched inference, runtime.run_batched)."""
        return self._stream

    def answer(self, frame: BioTacFrame, tared: np.ndarray) -> list[SlipPrediction]:
        """The predictions of the staged and inferred frame, one per served model."""
        contact = bool(tared[X_PDC] >= P_THRESH_COUNTS)  # as the labels define contact
        probs = np.clip(self._stream.probabilities, 0.0, 1.0).tolist() if contact else None
        labels = self._stream.labels.tolist()
        return [
            SlipPrediction(
                seq=frame.seq,
                stamp_ns=frame.stamp_ns,
                model=name,
                horizon_frames=horizon,
                probability=probs[i] if probs is not None else 0.0,
                slip=labels[i] == 1 and contact,
                contact=contact,
                run=self.run,
            )
            for i, (name, horizon) in enumerate(self._horizons())
        ]

    def _horizons(self) -> list[tuple[str, int]]:
        """(name, horizon in frames) of the served models, in `names` order (cached per set)."""
        if self._served_horizons[0] != self.generation:
            pairs = [(n, self._models[n].card.horizon.frames) for n in self.names]
            self._served_horizons = (self.generation, pairs)
        return self._served_horizons[1]

    def swap(self, card_bytes: bytes, onnx_bytes: bytes, signature: bytes = b"") -> ModelCard:
        """Validate a model and serve it under its card's name (replacing that name's model)."""
        return self.install(self.prepare(card_bytes, onnx_bytes, signature))

    def prepare(
        self, card_bytes: bytes, onnx_bytes: bytes, signature: bytes = b"", *, isolate: bool = False
    ) -> SlipModel:
        """The validated model of a swap, not yet served; safe to call off the loop (it reads
        the served names only). `isolate`: load it first in a child process with a hard time
        limit (validate.py), so nothing the model does reaches this process."""
        card = decode_card(card_bytes, "swap")
        self._check_room(card.name)
        source = f"swap {card.name}"
        check_signed(card, signature, self.trusted, source)
        if isolate:
            validate_in_child(ModelSwap(card=card_bytes, onnx=onnx_bytes), source, self.check)
        model = SlipModel(card, onnx_bytes, source=source, signature=signature,
                          trusted=self.trusted)  # fmt: skip
        if self.check is not None and not isolate:
            self.check.check(model)
        return model

    def install(self, model: SlipModel) -> ModelCard:
        """Serve a prepared model under its name, between two frames (in the loop)."""
        self._check_room(model.name)
        if model.name in self._models:
            history = self._history.setdefault(model.name, [])
            history.append(self._models[model.name])
            del history[:-MAX_HISTORY]
            self._stream.replace(model)
            self._models[model.name] = model
        else:
            self._serve(model)
        return model.card

    def _check_room(self, name: str) -> None:
        if name not in self._models and len(self._models) >= MAX_SERVED:
            raise RegistryError(
                f"swap {name}: {len(self._models)} models served, the limit; remove one first"
            )

    def rollback(self, name: str) -> ModelCard:
        """Serve the version of `name` that the last swap replaced."""
        earlier = self._history.get(name)
        if not earlier:
            raise RegistryError(f"model {name!r} has no earlier version to roll back to")
        model = earlier.pop()
        self._stream.replace(model)
        self._models[name] = model
        return model.card

    def remove(self, name: str) -> ModelCard:
        """Stop serving `name` and forget its earlier versions; its card."""
        if name not in self._models:
            raise RegistryError(f"no model {name}; served: {', '.join(self.names) or 'none'}")
        self._stream.remove(name)
        self._history.pop(name, None)
        return self._models.pop(name).card

    def _serve(self, model: SlipModel) -> None:
        self._stream.add(model)
        self._models[model.name] = model
