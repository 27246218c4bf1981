"""The predictor's model queryables: list, inspect, swap, roll back (docs/design.md §4).

Keys (notes/stack.md, "Models queryable"):

- `<prefix>/predictor/models` (no payload): the served cards as one JSON array, serving order;
- `<prefix>/predictor/models/<name>` (no payload, or `?op=inspect`): that model's card JSON;
- `.../models/<name>?op=swap`, payload `ModelSwap(card, onnx)`: validate and serve it under
  `<name>` (the card must name `<name>`); the new card JSON;
- `.../models/<name>?op=rollback`: serve the version the last swap replaced; its card JSON;
- `.../models/<name>?op=remove`: stop serving `<name>`; its card JSON.

The handlers run in the predictor shell's loop (`ServiceShell.queryable`, not inline), the
thread that also calls `PredictorCore.on_frame`, so a swap lands between two frames. A swap's
validation runs off the loop (`Deferred`): first in a child process with a hard time limit
(validate.py), then the model is built in a worker thread, and only its installation runs in
the loop, so no model, however slow or broken, holds up the frames. Every
failure raises and the shell turns it into reply_err with the one-line message; a refused swap
or rollback leaves the served set as it was. Accepted swaps and rollbacks are counted
`received`, refused ones `rejected`, on the counter keys `<prefix>/predictor/models?op=swap`
and `?op=rollback` of the shell (they show in `slipguard status --keys`).
"""

from __future__ import annotations

import logging
import threading
from typing import TYPE_CHECKING

import msgspec

from slipguard.bus.keys import Keys
from slipguard.bus.shell import Deferred, QueryRequest
from slipguard.errors import UserError
from slipguard.messages import MessageError, ModelSwap, decode
from slipguard.predictor.models import (
    ModelCard,
    RegistryError,
    decode_card,
    encode_card,
    sha256_hex,
)

if TYPE_CHECKING:
    from slipguard.bus.health import Counters
    from slipguard.bus.shell import ServiceShell
    from slipguard.predictor.core import PredictorCore
    from slipguard.predictor.hand import HandCore

log = logging.getLogger(__name__)

MODEL_OPS = ("inspect", "swap", "rollback", "remove")
SHA_SHOWN = 12  # hex digits of a sha256 in log lines (and the CLI's tables)


class ModelQueryError(UserError, ValueError):
    """A models query that cannot be answered: bad key, unknown op or parameter, a payload where
    none belongs, or a swapped card naming another model than the key."""


def encode_cards(cards: list[ModelCard]) -> bytes:
    """The list reply: a JSON array of cards, each as `encode_card` writes it (sorted keys)."""
    return msgspec.json.format(msgspec.json.encode(cards, order="sorted"), indent=1) + b"\n"


def short_sha(sha: str | None) -> str:
    """The first SHA_SHOWN hex digits of a sha256, for people ('-' for none)."""
    return sha[:SHA_SHOWN] if sha else "-"


class ModelService:
    """Answers the models queryables of the predictor on top of its `PredictorCore` (or the
    `HandCore` of several fingers: the same model API)."""

    def __init__(
        self,
        core: PredictorCore | HandCore,
        keys: Keys | None = None,
        counters: Counters | None = None,
        *,
        isolate: bool = True,
    ) -> None:
        self.core = core
        self.isolate = isolate  # swaps load first in a child process (validate.py)
        self._swapping = threading.Event()  # one swap validates at a time (memory, processes)
        self.keys = keys or Keys()
        self.counters = counters

    def declare(self, shell: ServiceShell) -> None:
        """Declare `<prefix>/predictor/models` and `.../models/*` on `shell` (its loop answers)."""
        self.keys = shell.keys
        self.counters = shell.counters
        shell.queryable(self.keys.models(), self.handle)
        shell.queryable(self.keys.models() + "/*", self.handle)

    def handle(self, req: QueryRequest) -> bytes | Deferred:
        """Answer one models query (either key); raises with a one-line reason on any failure.
        A swap answers later (Deferred): its validation never holds up the loop."""
        name, op = self._route(req)
        if op == "swap":
            return self._swap(name, req.payload)
        if req.payload:
            raise ModelQueryError(f"op {op} takes no payload ({len(req.payload)} bytes given)")
        if op == "list":
            return encode_cards(list(self.core.cards().values()))
        if op == "inspect":
            return encode_card(self._served(name))
        if op == "remove":
            return self._remove(name)
        return self._rollback(name)

    # -- routing -----------------------------------------------------------------------------
    def _route(self, req: QueryRequest) -> tuple[str, str]:
        """(model name or '', op) of a query on the models keys."""
        base = self.keys.models()
        params = {k: v for k, v in req.params.items() if not k.startswith("_")}  # _: zenoh's
        op = params.pop("op", None)
        if params:
            raise ModelQueryError(
                f"unknown parameter(s) {', '.join(sorted(params))}: models queries take op= only"
            )
        if req.key == base:
            if op not in (None, "list"):
                raise ModelQueryError(
                    f"op {op!r} on {base}: only list is answered here; inspect, swap and "
                    f"rollback go to {base}/<name>"
                )
            return "", "list"
        name = req.key[len(base) + 1 :] if req.key.startswith(base + "/") else ""
        if not name or "/" in name or "*" in name or "$" in name:
            raise ModelQueryError(f"{req.key} is not {base} or {base}/<one model name>")
        op = op or "inspect"
        if op not in MODEL_OPS:
            raise ModelQueryError(
                f"unknown op {op!r} on {req.key}; ops: {', '.join(MODEL_OPS)} (or none: inspect)"
            )
        return name, op

    def _served(self, name: str) -> ModelCard:
        """The served card of `name`; RegistryError 'no model <name>' naming the served ones."""
        cards = self.core.cards()
        if name not in cards:
            raise RegistryError(f"no model {name}; served: {', '.join(cards) or 'none'}")
        return cards[name]

    # -- swap and rollback -------------------------------------------------------------------
    def _swap(self, name: str, payload: bytes | None) -> Deferred:
        """Validate the offered model off the loop (in a child process when `isolate`), then
        serve it under `name` between two frames; counted and logged either way."""
        if self._swapping.is_set():
            self._count("swap", "rejected")
            raise ModelQueryError("another swap is being validated; offer this one after it")
        self._swapping.set()
        old = self.core.cards().get(name)
        offered: list[str | None] = [None]

        def refused(err: Exception) -> None:
            self._count("swap", "rejected")
            log.warning(
                "refused swap of model %s (offered onnx sha256 %s, serving %s): %s",
                name, short_sha(offered[0]), short_sha(old and old.onnx_sha256), err,
            )  # fmt: skip

        def work():
            try:
                if not payload:
                    raise MessageError("swap needs a ModelSwap payload (card JSON + ONNX bytes)")
                swap = decode(ModelSwap, payload)
                offered[0] = sha256_hex(swap.onnx)
                card = decode_card(swap.card, f"swap {name}")
                if card.name != name:
                    raise ModelQueryError(f"the card names model {card.name!r}, the key {name!r}")
                return self.core.prepare(swap.card, swap.onnx, swap.signature,
                                         isolate=self.isolate)  # fmt: skip
            except Exception as err:
                refused(err)
                self._swapping.clear()
                raise

        def finish(model) -> bytes:
            try:
                new = self.core.install(model)
            except Exception as err:
                refused(err)
                raise
            finally:
                self._swapping.clear()
            self._count("swap", "received")
            log.info(
                "swapped model %s: sha256 %s -> %s", name,
                short_sha(old.onnx_sha256) if old else "(new model)", short_sha(new.onnx_sha256),
            )  # fmt: skip
            return encode_card(new)

        return Deferred(work, finish)

    def _rollback(self, name: str) -> bytes:
        """Serve the version of `name` the last swap replaced; counted and logged either way."""
        old = self.core.cards().get(name)
        try:
            self._served(name)
            card = self.core.rollback(name)
        except Exception as err:
            self._count("rollback", "rejected")
            log.warning(
                "refused rollback of model %s (serving %s): %s",
                name, short_sha(old and old.onnx_sha256), err,
            )  # fmt: skip
            raise
        self._count("rollback", "received")
        log.info(
            "rolled back model %s: sha256 %s -> %s",
            name, short_sha(old.onnx_sha256 if old else None), short_sha(card.onnx_sha256),
        )  # fmt: skip
        return encode_card(card)

    def _remove(self, name: str) -> bytes:
        """Stop serving `name`; counted and logged either way."""
        try:
            card = self.core.remove(name)
        except Exception as err:
            self._count("remove", "rejected")
            log.warning("refused removal of model %s: %s", name, err)
            raise
        self._count("remove", "received")
        log.info("removed model %s (sha256 %s)", name, short_sha(card.onnx_sha256))
        return encode_card(card)

    def counter_key(self, op: str) -> str:
        """The shell counter key of swaps or rollbacks: `<prefix>/predictor/models?op=<op>`."""
        return f"{self.keys.models()}?op={op}"

    def _count(self, op: str, kind: str) -> None:
        if self.counters is not None:
            self.counters.add(self.counter_key(op), kind)
