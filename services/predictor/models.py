"""Model cards and the model registry: what a served slip model is, and where it lives on disk.

Registry layout (one directory per model; the directory name is the model name)::

    <registry>/
        <model-name>/
            model.onnx      the classifier as an ONNX graph: input "x" float32 (N, input_size),
                            outputs "label" int64 (N,) and "probabilities" float32 (N, 2) =
                            [p(static), p(slip)] (no ZipMap)
            card.json       the `ModelCard` (strict JSON, sorted keys)

Model names are `<feature>-<classifier>-t<tau, 2 digits>-<strategy>[-<object>]` by default
(e.g. `delta-forest-t05-S2`, `complex_delta-forest-t10-S3-ball`), where <object> is the S1
object or the S3 held-out object. A model is written into a hidden temporary directory and
renamed into place, so a reader (the predictor service hot-swapping) never sees half a model.
The card records what the runtime needs to rebuild the feature exactly (name, version,
params; `slipguard.tactile.features.feature_from_card`) and what a person needs to trust the model:
horizon (frames and ms, 100 Hz), classifier and parameters, training objects and strategy
(§3.4), test F-score on the fixed test split (`frames.py`), ONNX parity against scikit-learn
and the sha256 of the ONNX bytes.
"""

from __future__ import annotations

import hashlib
import os
import re
import shutil
import tempfile
from pathlib import Path
from typing import Annotated, Any, Literal

import msgspec
from msgspec import Meta

from slipguard.constants import FRAME_DT
from slipguard.errors import UserError

CARD_FORMAT = 1
MODEL_FILE = "model.onnx"
CARD_FILE = "card.json"
INPUT_NAME = "x"
LABEL_OUTPUT = "label"
PROBA_OUTPUT = "probabilities"
NAME_RE = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.+-]{0,127}")

Unit = Annotated[float, Meta(ge=0.0, le=1.0)]
Count = Annotated[int, Meta(ge=0)]


class ModelError(UserError, ValueError):
    """Base of every model and registry error (a ValueError: the CLI prints it on one line)."""


class ModelCardError(ModelError):
    """A card that is missing, not JSON, has an unknown or missing key, or a bad value."""


class ModelIntegrityError(ModelError):
    """The ONNX bytes do not match the card's sha256 (file changed or corrupt)."""


class ModelFormatError(ModelError):
    """An ONNX file that onnxruntime cannot load, or whose outputs are not those of a slip model."""


class ModelInputError(ModelError):
    """The ONNX input does not match the card's feature size."""


class ModelQualityError(ModelError):
    """A swapped model that scores below the bar on the predictor's check set (check_set.py)."""


class RegistryError(ModelError):
    """A bad model name, a missing model, or a registry directory that cannot be written."""


class _Strict(msgspec.Struct, forbid_unknown_fields=True, frozen=True, kw_only=True):
    """Strict card section: unknown keys are errors."""


class FeatureCard(_Strict):
    """The feature of §2.3 the model reads (`Feature.card()`)."""

    name: str
    version: Annotated[int, Meta(ge=1)]
    params: dict[str, Any]
    size: Annotated[int, Meta(ge=1)]


class HorizonCard(_Strict):
    """Prediction horizon tau_f: c_{t+tau_f} is predicted (0 = detection; docs/design.md §7)."""

    frames: Count
    ms: Annotated[float, Meta(ge=0.0)]

    def __post_init__(self) -> None:
        if abs(self.ms - self.frames * FRAME_DT * 1000.0) > 1e-6:
            raise ValueError(f"horizon ms {self.ms} does not match {self.frames} frames at 100 Hz")


class ClassifierCard(_Strict):
    """Classifier name and the full parameters it was built with; `fitted` holds size etc."""

    name: str
    params: dict[str, Any]
    fitted: dict[str, Any] = msgspec.field(default_factory=dict)


class DatasetCard(_Strict):
    """Which dataset the model was trained on (the manifest's sha256 identifies it)."""

    path: str
    manifest_sha256: str
    seed: int | None
    n_trials: Count
    labels: str = "paper"  # label scheme trained on (slipguard.tactile.labels); older cards: paper


class TrainingCard(_Strict):
    """Strategy of §3.4 and the frames it trained on."""

    strategy: Literal["S1", "S2", "S3"]
    test_object: str | None  # S1: the object; S3: the held-out object; S2: None (all objects)
    objects: list[str]  # objects whose training trials were used
    seed: int
    n_frames: Count
    slip_fraction: Unit
    dataset: DatasetCard

    def __post_init__(self) -> None:
        if (self.strategy == "S2") != (self.test_object is None):
            raise ValueError("test_object must be null for S2 and an object for S1/S3")
        if self.strategy == "S3" and self.test_object in self.objects:
            raise ValueError(f"S3 model trained on its held-out object {self.test_object!r}")


class ScoreCard(_Strict):
    """Slip-class scores of the exported (ONNX) model on the fixed test split."""

    f1: Unit | None  # None: undefined (no slip frame among the test frames)
    precision: Unit | None
    recall: Unit | None
    n_frames: Count
    objects: list[str]


class ParityCard(_Strict):
    """ONNX against scikit-learn on the frames of the parity check (export fails below bounds)."""

    label_agreement: Unit
    max_abs_prob_diff: Annotated[float, Meta(ge=0.0)]
    n_frames: Count


class ModelCard(_Strict, kw_only=True):
    """Everything known about one exported slip model (stored as card.json beside model.onnx)."""

    format: int = CARD_FORMAT
    name: str
    feature: FeatureCard
    horizon: HorizonCard
    classifier: ClassifierCard
    training: TrainingCard
    test: ScoreCard
    parity: ParityCard
    input_size: Annotated[int, Meta(ge=1)]
    onnx_sha256: str
    onnx_bytes: Count
    slipguard_version: str

    def __post_init__(self) -> None:
        if self.format != CARD_FORMAT:
            raise ValueError(f"card format {self.format}, this code reads {CARD_FORMAT}")
        check_name(self.name, ValueError)
        if self.input_size != self.feature.size:
            raise ValueError(
                f"input_size {self.input_size} differs from feature size {self.feature.size}"
            )
        if not re.fullmatch(r"[0-9a-f]{64}", self.onnx_sha256):
            raise ValueError("onnx_sha256 must be 64 lowercase hex digits")


def check_name(name: str, error: type[Exception] = RegistryError) -> str:
    """`name` if it is a safe model directory name, else `error` naming it."""
    if not isinstance(name, str) or not NAME_RE.fullmatch(name):
        raise error(f"bad model name {name!r}: use letters, digits and _.+- (max 128)")
    return name


def sha256_hex(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def encode_card(card: ModelCard) -> bytes:
    """Deterministic JSON of a card (sorted keys, indented, trailing newline)."""
    return msgspec.json.format(msgspec.json.encode(card, order="sorted"), indent=1) + b"\n"


def decode_card(data: bytes, source: str = "card") -> ModelCard:
    """Strictly decode card JSON; ModelCardError naming `source` and the problem."""
    try:
        return msgspec.json.decode(data, type=ModelCard)
    except (msgspec.DecodeError, msgspec.ValidationError) as err:
        raise ModelCardError(f"{source}: invalid model card ({err})") from None


def read_card(model_dir: Path) -> ModelCard:
    """The card of a model directory; ModelCardError if missing or invalid."""
    path = Path(model_dir) / CARD_FILE
    try:
        data = path.read_bytes()
    except OSError as err:
        raise ModelCardError(f"{path}: cannot read model card ({err.strerror})") from None
    return decode_card(data, str(path))


class Registry:
    """A directory of models, `<root>/<name>/{model.onnx, card.json}` (see module docstring)."""

    def __init__(self, root: Path) -> None:
        self.root = Path(root)

    def model_dir(self, name: str) -> Path:
        return self.root / check_name(name)

    def names(self) -> list[str]:
        """Names of the models present (directories holding a card), sorted."""
        if not self.root.is_dir():
            return []
        return sorted(
            p.name
            for p in self.root.iterdir()
            if p.is_dir() and not p.name.startswith(".") and (p / CARD_FILE).is_file()
        )

    def cards(self) -> list[ModelCard]:
        """Every model's card, in name order (strictly decoded)."""
        return [read_card(self.root / n) for n in self.names()]

    def write(self, card: ModelCard, onnx_bytes: bytes) -> Path:
        """Store a model (replacing one of the same name) through a temporary dir and a rename."""
        if sha256_hex(onnx_bytes) != card.onnx_sha256 or len(onnx_bytes) != card.onnx_bytes:
            raise ModelIntegrityError(f"model {card.name!r}: card sha256/size do not match bytes")
        final = self.model_dir(card.name)
        try:
            self.root.mkdir(parents=True, exist_ok=True)
            tmp = Path(tempfile.mkdtemp(prefix=f".{card.name}.", dir=self.root))
            for fname, data in ((MODEL_FILE, onnx_bytes), (CARD_FILE, encode_card(card))):
                with open(tmp / fname, "wb") as f:
                    f.write(data)
                    f.flush()
                    os.fsync(f.fileno())
            os.chmod(tmp, 0o755)
            old = None
            if final.exists():
                old = final.with_name(f".{card.name}.old{os.getpid()}")
                os.replace(final, old)
            os.replace(tmp, final)
            if old is not None:
                shutil.rmtree(old)
        except OSError as err:
            raise RegistryError(f"{final}: cannot write model ({err.strerror})") from None
        return final
