"""Serving runtime: load and validate registry models, predict p(slip) per 100 Hz frame.

`load_model(dir)` checks, in order: the card decodes strictly (`ModelCardError`), the ONNX bytes
match its sha256 (`ModelIntegrityError`), they keep the guard's rules before onnxruntime sees
them (onnx_guard.py: size, no external data, allowed operators only), onnxruntime can load
them and they have the slip model outputs (`ModelFormatError`), the input is float32 (N, card
feature size) (`ModelInputError`), and a test inference on a rest frame's feature row is
finite and within the guard's time limit (`ModelFormatError`). Sessions run single-threaded
(intra/inter op threads = 1: one core per model is the budget at 100 Hz and thread hand-offs
cost more than a 200-tree forest).

Per frame, inference runs through an onnxruntime IO binding on preallocated buffers: the feature
row is copied into a float32 (1, size) array that the binding reads in place, and the outputs
land in preallocated arrays, so a frame allocates nothing in onnxruntime. `StreamingPredictor`
owns the feature streamers (one per distinct feature card, shared by every model reading that
feature) and maps a tared x_t to p(slip) of each model. The models of one feature card can be
fused (fused.py): one onnxruntime call then answers all of them, with the same probabilities.
`run_batched` answers the streams of a hand's fingers together: their rows in one batch, one
call per model or fused feature, each row's answer back in its stream's buffers.
"""

from __future__ import annotations

import json
import time
from collections.abc import Iterable, Sequence
from pathlib import Path

import msgspec
import numpy as np
import onnxruntime as ort
from cryptography.hazmat.primitives.asymmetric.ed25519 import Ed25519PublicKey

from slipguard.constants import FEATURE_SIZE
from slipguard.predictor.fused import FusedRun, fused_session, member_output
from slipguard.predictor.models import (
    CARD_FILE,
    LABEL_OUTPUT,
    MODEL_FILE,
    PROBA_OUTPUT,
    ModelCard,
    ModelCardError,
    ModelFormatError,
    ModelInputError,
    ModelIntegrityError,
    Registry,
    RegistryError,
    decode_card,
    sha256_hex,
)
from slipguard.predictor.onnx_guard import SELF_TEST_LIMIT_S, check_onnx
from slipguard.predictor.signing import SIG_FILE, check_signed
from slipguard.tactile.features import Feature, FeatureError, Streamer, feature_from_card


def session_options() -> ort.SessionOptions:
    """Single-threaded sequential sessions with full graph optimisation, quiet logs."""
    so = ort.SessionOptions()
    so.intra_op_num_threads = 1
    so.inter_op_num_threads = 1
    so.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
    so.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
    so.log_severity_level = 3
    return so


def open_session(onnx_bytes: bytes, source: str = "model") -> ort.InferenceSession:
    """An onnxruntime session on the CPU; ModelFormatError (one line) if the bytes do not load."""
    try:
        return ort.InferenceSession(
            onnx_bytes, session_options(), providers=["CPUExecutionProvider"]
        )
    except Exception as err:  # onnxruntime raises its own pybind classes (InvalidProtobuf, Fail)
        first = str(err).strip().splitlines()[0] if str(err).strip() else type(err).__name__
        raise ModelFormatError(f"{source}: not a loadable ONNX model ({first[:200]})") from None


def check_signature(session: ort.InferenceSession, size: int, source: str = "model") -> str:
    """The input name, after checking one float input (N, size) and the two slip outputs."""
    inputs = session.get_inputs()
    if len(inputs) != 1:
        raise ModelInputError(f"{source}: ONNX model has {len(inputs)} inputs, expected 1")
    inp = inputs[0]
    shape = list(inp.shape)
    if inp.type != "tensor(float)" or len(shape) != 2 or shape[1] != size:
        raise ModelInputError(
            f"{source}: ONNX input {inp.name!r} is {inp.type} {shape}, the card's feature needs "
            f"tensor(float) [N, {size}]"
        )
    outputs = {o.name: o.type for o in session.get_outputs()}
    want = {LABEL_OUTPUT: "tensor(int64)", PROBA_OUTPUT: "tensor(float)"}
    if any(outputs.get(k) != v for k, v in want.items()):
        raise ModelFormatError(f"{source}: ONNX outputs are {outputs}, expected {want}")
    return inp.name


class BoundSession:
    """A session's IO binding: reads a (1, size) float32 buffer in place, writes own outputs."""

    def __init__(self, session: ort.InferenceSession, input_name: str, x: np.ndarray) -> None:
        self.session = session
        self.input_name = input_name
        self.x = x
        self.prob = np.zeros((1, 2), dtype=np.float32)
        self.label = np.zeros(1, dtype=np.int64)
        self.binding = session.io_binding()
        # OrtValues wrap the numpy buffers without a copy: the binding sees every new row.
        self._values = [ort.OrtValue.ortvalue_from_numpy(a) for a in (x, self.prob, self.label)]
        self.binding.bind_ortvalue_input(input_name, self._values[0])
        self.binding.bind_ortvalue_output(PROBA_OUTPUT, self._values[1])
        self.binding.bind_ortvalue_output(LABEL_OUTPUT, self._values[2])

    def run(self) -> float:
        """Infer on the current content of `x`; p(slip)."""
        self.session.run_with_iobinding(self.binding)
        return float(self.prob[0, 1])


class SlipModel:
    """A validated registry model: its card, feature, onnxruntime session and bound buffers."""

    def __init__(
        self,
        card: ModelCard,
        onnx_bytes: bytes,
        source: str = "model",
        *,
        signature: bytes | None = None,
        trusted: Ed25519PublicKey | None = None,
    ) -> None:
        check_signed(card, signature, trusted, source)  # with a trusted key: signed cards only
        if sha256_hex(onnx_bytes) != card.onnx_sha256:
            raise ModelIntegrityError(
                f"{source}: sha256 of the ONNX bytes does not match the card (file changed or "
                "corrupt)"
            )
        try:
            self.feature: Feature = feature_from_card(msgspec_to_dict(card.feature))
        except FeatureError as err:
            raise ModelCardError(f"{source}: card feature: {err}") from None
        self.card = card
        self.source = source
        self.onnx = onnx_bytes
        check_onnx(onnx_bytes, source)
        self.session = open_session(onnx_bytes, source)
        self.input_name = check_signature(self.session, card.input_size, source)
        self._x = np.zeros((1, card.input_size), dtype=np.float32)
        self._bound = self.bind(self._x)
        self._self_test()

    @property
    def name(self) -> str:
        return self.card.name

    @property
    def size(self) -> int:
        return self.card.input_size

    def bind(self, x: np.ndarray) -> BoundSession:
        """An IO binding reading the float32 (1, size) buffer `x` (shared by a feature group)."""
        if x.dtype != np.float32 or x.shape != (1, self.size) or not x.flags.c_contiguous:
            raise ValueError(f"input buffer must be C-contiguous float32 (1, {self.size})")
        return BoundSession(self.session, self.input_name, x)

    def _self_test(self) -> None:
        """A test inference on the feature row of a rest frame: finite probabilities, a label."""
        row = self.feature.stream().push(np.zeros(FEATURE_SIZE))
        start = time.perf_counter()
        p = self.predict_row(row)
        took = time.perf_counter() - start
        if took > SELF_TEST_LIMIT_S:
            raise ModelFormatError(
                f"{self.source}: test inference took {took:.2f} s, above the "
                f"{SELF_TEST_LIMIT_S} s limit"
            )
        prob, label = self._bound.prob, self._bound.label
        finite = bool(np.isfinite(prob).all())
        if not (finite and 0.0 <= p <= 1.0 and abs(prob.sum() - 1.0) < 1e-4 and label[0] in (0, 1)):
            raise ModelFormatError(
                f"{self.source}: test inference gave probabilities {prob.tolist()}, label "
                f"{label.tolist()} (expected finite probabilities in [0, 1] summing to 1, label "
                "0 or 1)"
            )

    def predict_row(self, row: np.ndarray) -> float:
        """p(slip) of one feature row (size,), through the preallocated float32 buffer."""
        self._x[0] = row
        return self._bound.run()

    def predict(self, X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(labels (n,) int64, p(slip) (n,) float32) for feature rows X (n, size): batch use."""
        X = np.ascontiguousarray(X, dtype=np.float32)
        if X.ndim != 2 or X.shape[1] != self.size:
            raise ModelInputError(f"{self.source}: X must be (n, {self.size}), got {X.shape}")
        label, prob = self.session.run([LABEL_OUTPUT, PROBA_OUTPUT], {self.input_name: X})
        return label, prob[:, 1]

    def __repr__(self) -> str:
        return f"SlipModel({self.name!r}, feature={self.card.feature.name}, size={self.size})"


def msgspec_to_dict(struct: object) -> dict:
    """A msgspec Struct as plain builtins (dict/list), e.g. a FeatureCard for feature_from_card."""
    return msgspec.to_builtins(struct)


def load_model(model_dir: Path, trusted: Ed25519PublicKey | None = None) -> SlipModel:
    """Load and validate `<model_dir>/{card.json, model.onnx}` (see module docstring); with a
    `trusted` key, `card.sig` must be its signature of the card (signing.py)."""
    model_dir = Path(model_dir)
    card_path, onnx_path = model_dir / CARD_FILE, model_dir / MODEL_FILE
    try:
        card_bytes = card_path.read_bytes()
    except OSError as err:
        raise ModelCardError(f"{card_path}: cannot read model card ({err.strerror})") from None
    card = decode_card(card_bytes, str(card_path))
    try:
        onnx_bytes = onnx_path.read_bytes()
    except OSError as err:
        raise ModelFormatError(f"{onnx_path}: cannot read ONNX model ({err.strerror})") from None
    sig_path = model_dir / SIG_FILE
    signature = sig_path.read_bytes() if sig_path.is_file() else None
    return SlipModel(card, onnx_bytes, str(model_dir), signature=signature, trusted=trusted)


def load_registry(
    root: Path, names: Iterable[str] | None = None, trusted: Ed25519PublicKey | None = None
) -> list[SlipModel]:
    """Load models of a registry directory (all, or `names` in that order), signed by
    `trusted` if given."""
    registry = Registry(root)
    available = registry.names()
    names = available if names is None else list(names)
    if missing := [n for n in names if n not in available]:
        raise RegistryError(f"{root}: no model(s) {missing}; available: {available}")
    return [load_model(registry.model_dir(n), trusted) for n in names]


def feature_key(model: SlipModel) -> str:
    """Models with equal keys read the same feature and can share one streamer."""
    return json.dumps(msgspec_to_dict(model.card.feature), sort_keys=True)


class _Group:
    """One streamer and its float32 row buffer, shared by the models of one feature card; their
    fused run once built (None: each member runs its own session)."""

    def __init__(self, feature: Feature) -> None:
        self.feature = feature
        self.streamer: Streamer = feature.stream()
        self.x = np.zeros((1, feature.size), dtype=np.float32)
        self.members: list[tuple[str, BoundSession, bytes]] = []  # name, binding, ONNX bytes
        self.fused: FusedRun | None = None

    def bounds(self) -> tuple[BoundSession, ...]:
        return tuple(bound for _, bound, _ in self.members)

    def set_members(self, members: list[tuple[str, BoundSession, bytes]]) -> None:
        """A new served set on this feature: the fused run (built for the old one) is dropped."""
        self.members, self.fused = members, None

    def run(self) -> None:
        if self.fused is not None:
            self.fused.run()
            return
        for _, bound, _ in self.members:
            bound.session.run_with_iobinding(bound.binding)


class Fusion:
    """The fused runs of served sets' feature groups, built off the serving loop
    (`StreamingPredictor.fusion` snapshots what to build, `build` may run in any thread,
    `StreamingPredictor.adopt` installs each run whose group still serves the same models).
    Groups of the same models (every finger of a hand) share one fused session."""

    def __init__(self, groups: Iterable[_Group]) -> None:
        self._todo = [(g, g.bounds(), [onnx for _, _, onnx in g.members]) for g in groups]
        self.built: list[tuple[_Group, tuple[BoundSession, ...], FusedRun]] = []

    def __bool__(self) -> bool:
        return bool(self._todo)

    def __add__(self, other: Fusion) -> Fusion:
        both = Fusion(())
        both._todo = self._todo + other._todo
        return both

    def build(self) -> Fusion:
        """Open the fused sessions (the slow part: no loop state is read or written)."""
        sessions: dict[tuple[int, ...], ort.InferenceSession] = {}  # by the members' ONNX bytes
        for group, bounds, onnx in self._todo:
            key = tuple(map(id, onnx))  # the same bytes objects: the same models
            if key not in sessions:
                sessions[key] = fused_session(onnx)
            self.built.append((group, bounds, FusedRun(bounds, sessions[key], group.x)))
        return self


class StreamingPredictor:
    """Tared frames x_t in, p(slip) of every served model out; one streamer per feature card.

    `push(x_t)` returns a new (n_models,) float64 array in `names` order; `labels` holds the
    models' classes (the ONNX label: 1 when p(slip) > p(static)) for the last frame. Call
    `reset()` at the start of a trial (the features' history restarts, §2.3). `add` / `remove`
    change the served set between frames (hot swap); a model added mid-trial whose feature is
    new starts that feature's history at the next frame. `fuse()` (or `fusion().build()` off
    the loop, then `adopt`) answers each feature's models in one onnxruntime call; a change of
    the served set falls back to one call per model on that feature until fused again.
    """

    def __init__(self, models: Iterable[SlipModel] = ()) -> None:
        self._groups: dict[str, _Group] = {}
        self._order: list[tuple[str, _Group, BoundSession]] = []
        self.generation = 0  # counts changes of the served set
        for m in models:
            self.add(m)

    @property
    def names(self) -> list[str]:
        return [name for name, _, _ in self._order]

    @property
    def fused(self) -> int:
        """How many feature groups answer in one call now."""
        return sum(g.fused is not None for g in self._groups.values())

    def add(self, model: SlipModel) -> None:
        """Serve `model` too (its name must be new)."""
        if model.name in self.names:
            raise RegistryError(f"model {model.name!r} is already served")
        group = self._group_for(model)
        bound = model.bind(group.x)
        group.set_members([*group.members, (model.name, bound, model.onnx)])
        self._order.append((model.name, group, bound))
        self.generation += 1

    def _group_for(self, model: SlipModel) -> _Group:
        """The streamer group of the model's feature card (created if new)."""
        key = feature_key(model)
        if key not in self._groups:
            self._groups[key] = _Group(model.feature)
        return self._groups[key]

    def replace(self, model: SlipModel) -> None:
        """Serve `model` in place of the served model of the same name, at the same position.

        Feature histories carry on: if the new model reads a feature already streamed, it
        shares that streamer, so its first answer already has the full history.
        """
        names = self.names
        if model.name not in names:
            raise RegistryError(f"model {model.name!r} is not served; served: {names}")
        index = names.index(model.name)
        _, old_group, _ = self._order[index]
        old_group.set_members([m for m in old_group.members if m[0] != model.name])
        group = self._group_for(model)
        bound = model.bind(group.x)
        group.set_members([*group.members, (model.name, bound, model.onnx)])
        self._order[index] = (model.name, group, bound)
        self._drop_empty()
        self.generation += 1

    def remove(self, name: str) -> None:
        """Stop serving the model `name` (a streamer no model reads is dropped)."""
        if name not in self.names:
            raise RegistryError(f"model {name!r} is not served; served: {self.names}")
        self._order = [entry for entry in self._order if entry[0] != name]
        for group in self._groups.values():
            if any(m[0] == name for m in group.members):
                group.set_members([m for m in group.members if m[0] != name])
        self._drop_empty()
        self.generation += 1

    def _drop_empty(self) -> None:
        for key, group in list(self._groups.items()):
            if not group.members:
                del self._groups[key]

    def fusion(self) -> Fusion:
        """What `fuse` would build now: the groups of two or more models not yet fused."""
        return Fusion([g for g in self._groups.values()
                       if len(g.members) > 1 and g.fused is None])  # fmt: skip

    def adopt(self, fusion: Fusion) -> int:
        """Install the built runs whose groups still serve the models they were built for (a
        swap meanwhile makes a run stale: it is dropped); how many were installed."""
        served = list(self._groups.values())
        fresh = [(g, run) for g, bounds, run in fusion.built
                 if any(g is s for s in served) and g.bounds() == bounds]  # fmt: skip
        for group, run in fresh:
            group.fused = run
        return len(fresh)

    def fuse(self) -> int:
        """Fuse every feature group now (in the caller's thread); groups fused."""
        return self.adopt(self.fusion().build())

    def reset(self) -> None:
        """Start a new trial: every streamer forgets its history."""
        for group in self._groups.values():
            group.streamer.reset()

    def feed(self, x_t: np.ndarray) -> None:
        """Add the tared frame x_t (44,) to every feature's history without inference (real
        time: a newer frame is already waiting, so this one's answer would come too late)."""
        for group in self._groups.values():
            group.x[0] = group.streamer.push(x_t)

    def push(self, x_t: np.ndarray) -> np.ndarray:
        """p(slip) of each model (`names` order) for the tared frame x_t (44,)."""
        self.feed(x_t)
        self.run()
        return self.probabilities

    def run(self) -> None:
        """Infer every model on the rows of the last frame fed."""
        for group in self._groups.values():
            group.run()

    @property
    def probabilities(self) -> np.ndarray:
        """p(slip) of each model (`names` order) for the last frame answered."""
        return np.array([bound.prob[0, 1] for _, _, bound in self._order], dtype=np.float64)

    @property
    def labels(self) -> np.ndarray:
        """The models' 0/1 classes for the last pushed frame (`names` order)."""
        return np.array([bound.label[0] for _, _, bound in self._order], dtype=np.int64)


def run_batched(streams: Sequence[StreamingPredictor]) -> None:
    """Answer the row each stream was last fed, one onnxruntime call per model (or per fused
    feature group) for all streams together, each stream's answers landing in its own buffers
    as its `push` would write them. For the streams of a hand (every finger serves the same
    models); streams serving different models, or a single one, run one by one, and so does a
    feature group whose graph refuses a batch (its input's first dimension fixed at 1)."""
    if len(streams) < 2 or not _same_models(streams):
        for stream in streams:
            stream.run()
        return
    for key in streams[0]._groups:
        groups = [stream._groups[key] for stream in streams]
        try:
            _run_group(groups)
        except Exception:  # a graph that takes one row only (a fixed batch dimension)
            for group in groups:
                group.run()


def _run_group(groups: Sequence[_Group]) -> None:
    """The groups' rows as one batch through their shared fused session, or one call per
    member model."""
    X = np.concatenate([g.x for g in groups])
    runs = [g.fused for g in groups]
    if all(r is not None and r.session is runs[0].session for r in runs):
        _run_fused(runs, X)
        return
    for i in range(len(groups[0].members)):
        _scatter(groups[0].members[i][1].session, groups[0].members[i][1].input_name, X,
                 [g.members[i][1] for g in groups])  # fmt: skip


def _same_models(streams: Sequence[StreamingPredictor]) -> bool:
    """Whether the streams serve the same sessions in the same feature groups and order."""

    def layout(s: StreamingPredictor) -> tuple:
        return tuple((k, tuple(id(b.session) for b in g.bounds())) for k, g in s._groups.items())

    first = layout(streams[0])
    return all(layout(s) == first for s in streams[1:])


def _run_fused(runs: Sequence[FusedRun], X: np.ndarray) -> None:
    """The fused session shared by `runs` on every row of X at once; row j to runs[j]."""
    n = len(runs[0].members)
    names = [member_output(i, out) for i in range(n) for out in (LABEL_OUTPUT, PROBA_OUTPUT)]
    got = runs[0].session.run(names, {runs[0].input_name: X})
    for i in range(n):
        label, prob = got[2 * i], got[2 * i + 1]
        for j, run in enumerate(runs):
            run.members[i].label[0] = label[j]
            run.members[i].prob[0] = prob[j]


def _scatter(session: ort.InferenceSession, input_name: str, X: np.ndarray,
             bounds: Sequence[BoundSession]) -> None:  # fmt: skip
    """One model's session on every row of X; row j's answer into bounds[j]'s buffers."""
    label, prob = session.run([LABEL_OUTPUT, PROBA_OUTPUT], {input_name: X})
    for j, bound in enumerate(bounds):
        bound.label[0] = label[j]
        bound.prob[0] = prob[j]
