"""`slipguard record`: every sample on chosen keys of a running stack into an MCAP file.

Foxglove Studio opens the file as it is: one channel per concrete key, messages re-encoded as
JSON (message encoding "json") with a JSON Schema per message type (schema encoding
"jsonschema", from `msgspec.json.schema`). Payloads are first decoded strictly with
`slipguard.messages.decode` (the key's message type, DESIGN §4): rejected payloads and keys
with no known message type are counted and skipped, never written.

The file is written without chunking and flushed after every message, so a recorder killed
with SIGKILL leaves a file whose every complete record is readable; `read_mcap` reads such a
file (no footer, no summary) as well as a complete one. SIGINT/SIGTERM finish it properly.
"""

from __future__ import annotations

import argparse
import io
import json
import os
import queue
import signal
import struct
import sys
import threading
import time
from collections import Counter
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from importlib.metadata import version
from pathlib import Path
from typing import Any, NamedTuple

import msgspec
import zenoh
from mcap.data_stream import ReadDataStream
from mcap.exceptions import McapError
from mcap.opcode import Opcode
from mcap.records import Channel, Chunk, Message, Schema
from mcap.stream_reader import breakup_chunk
from mcap.writer import CompressionType, Writer

from slipguard.bus.keys import (
    STREAM_TYPES,
    check_prefix,
    message_type,
    prefix_for,
    resolve_type,
)
from slipguard.messages import MessageError, decode
from slipguard.ops import _add_tool_bus, _prefix, absolute_key, tool_session

MAGIC = b"\x89MCAP0\r\n"
MESSAGE_ENCODING = "json"
SCHEMA_ENCODING = "jsonschema"
JSON_SCHEMA_DIALECT = "https://json-schema.org/draft/2020-12/schema"
_RECORD_HEAD = struct.Struct("<BQ")  # opcode, record length (MCAP spec)
_POLL_S = 0.2  # how often the CLI loop looks at its stop flag


class RecordError(ValueError):
    """An output file that cannot be written, or a recorder used the wrong way (one line)."""


class McapFileError(ValueError):
    """An MCAP file that is missing, not MCAP, corrupt, or holds messages we cannot decode."""


# -- writing ---------------------------------------------------------------------------------
def json_schema(kind: type) -> bytes:
    """JSON Schema of a message type with `"type": "object"` at the top, as Foxglove wants.

    `msgspec.json.schema` returns `{"$ref": "#/$defs/Name", "$defs": ...}`; the referenced
    definition is hoisted to the root and `$defs` kept there, so internal refs still resolve.
    """
    raw = msgspec.json.schema(kind)
    defs = raw.get("$defs", {})
    ref = raw.get("$ref")
    top = dict(defs[ref.rsplit("/", 1)[-1]]) if ref else dict(raw)
    top.pop("$defs", None)
    schema: dict[str, Any] = {"$schema": JSON_SCHEMA_DIALECT, **top}
    if defs:
        schema["$defs"] = defs
    return json.dumps(schema, sort_keys=True).encode()


def stream_keys(prefix: str) -> list[str]:
    """Every stream key expression of DESIGN §4 under `prefix` (the recorder's default)."""
    return [f"{check_prefix(prefix)}/{pattern}" for pattern, _ in STREAM_TYPES]


def _message_class(key: str, encoding: str, prefix: str) -> type | None:
    """The key's message type, else the type a publisher declared (`application/msgpack;X`)."""
    kind = message_type(key, prefix)
    if kind is None and ";" in encoding:
        kind = resolve_type(encoding.split(";", 1)[1])
    return kind if isinstance(kind, type) and issubclass(kind, msgspec.Struct) else None


@dataclass
class RecordStats:
    """What a recording wrote and skipped, per concrete key."""

    written: Counter = field(default_factory=Counter)
    rejected: Counter = field(default_factory=Counter)  # failed strict decoding
    unknown: Counter = field(default_factory=Counter)  # no known message type
    duplicates: int = 0  # samples seen by two overlapping --key subscriptions, kept once
    last_error: str = ""

    @property
    def total(self) -> int:
        return sum(self.written.values())

    def copy(self) -> RecordStats:
        return RecordStats(
            Counter(self.written), Counter(self.rejected), Counter(self.unknown),
            self.duplicates, self.last_error,
        )  # fmt: skip


def check_out(path: Path, force: bool) -> None:
    """Refuse to overwrite an existing recording unless `force`."""
    if path.exists() and not force:
        raise RecordError(f"{path}: already exists (pass --force to overwrite)")


class McapSink:
    """An MCAP file being written: one channel per key, JSON messages, JSON Schema per type.

    Not thread-safe: one writer thread (the Recorder's) calls `write`.
    """

    def __init__(
        self,
        path: Path | str,
        prefix: str,
        *,
        force: bool = False,
        metadata: dict[str, str] | None = None,
    ) -> None:
        self.path = Path(path)
        self.prefix = check_prefix(prefix)
        check_out(self.path, force)
        try:
            self._file = open(self.path, "wb")  # noqa: SIM115 - closed in close()
        except OSError as err:
            raise RecordError(f"cannot write {self.path}: {err.strerror}") from None
        self._writer = Writer(self._file, use_chunking=False, compression=CompressionType.NONE)
        self._writer.start(library=f"slipguard record (mcap {version('mcap')})")
        if metadata:
            self._writer.add_metadata("slipguard", metadata)
        self._writer.flush()
        self._kinds: dict[tuple[str, str], type | None] = {}
        self._schemas: dict[type, int] = {}
        self._channels: dict[str, int] = {}
        self.stats = RecordStats()
        self.closed = False

    def _channel(self, key: str, kind: type) -> int:
        channel = self._channels.get(key)
        if channel is None:
            schema = self._schemas.get(kind)
            if schema is None:
                schema = self._writer.register_schema(
                    kind.__name__, SCHEMA_ENCODING, json_schema(kind)
                )
                self._schemas[kind] = schema
            meta = {"zenoh_key": key, "prefix": self.prefix}
            channel = self._writer.register_channel(key, MESSAGE_ENCODING, schema, meta)
            self._channels[key] = channel
        return channel

    def write(self, key: str, payload: bytes, log_time_ns: int, encoding: str = "") -> str:
        """Decode one sample strictly and append it: returns written, rejected or unknown."""
        kind = self._kinds.get((key, encoding), ...)
        if kind is ...:
            kind = self._kinds[(key, encoding)] = _message_class(key, encoding, self.prefix)
        if kind is None:
            self.stats.unknown[key] += 1
            return "unknown"
        try:
            message = decode(kind, payload)
        except MessageError as err:
            self.stats.rejected[key] += 1
            self.stats.last_error = f"{key}: {err}"
            return "rejected"
        stamp = getattr(message, "stamp_ns", None)
        self._writer.add_message(
            self._channel(key, kind),
            log_time=log_time_ns,
            data=msgspec.json.encode(message),
            publish_time=log_time_ns if stamp is None else stamp,
            sequence=getattr(message, "seq", 0) & 0xFFFFFFFF,
        )
        self._writer.flush()  # every complete message reaches the OS: SIGKILL-safe
        self.stats.written[key] += 1
        return "written"

    def close(self) -> None:
        """Write the summary and footer (a file readable by any MCAP reader) and close."""
        if self.closed:
            return
        self.closed = True
        try:
            self._writer.finish()
        finally:
            self._file.close()


class Recorder:
    """Subscribe to key expressions and write every sample to an MCAP file (see McapSink).

    Give either an open `session` (the CLI's tool session) or a zenoh `config` (the recorder
    opens and closes its own session). Zenoh callbacks only enqueue; one thread writes.
    """

    def __init__(
        self,
        out: Path | str,
        prefix: str | None = None,
        keys: Iterable[str] | None = None,
        *,
        session: zenoh.Session | None = None,
        config: zenoh.Config | None = None,
        force: bool = False,
    ) -> None:
        if (session is None) == (config is None):
            raise RecordError("Recorder needs exactly one of session= or config=")
        self.out = Path(out)
        self.prefix = check_prefix(prefix or prefix_for())
        self.keys = [absolute_key(k, self.prefix) for k in keys] if keys else []
        self.keys = self.keys or stream_keys(self.prefix)
        self._session, self._config, self._force = session, config, force
        self._own_session: zenoh.Session | None = None
        self._queue: queue.SimpleQueue = queue.SimpleQueue()
        self._cond = threading.Condition()
        self._subs: list[Any] = []
        self._first: dict[tuple[int, str], bool] = {}
        self._sink: McapSink | None = None
        self._thread: threading.Thread | None = None
        self._error: str = ""
        self.started_ns = 0
        self.stopped_ns = 0

    def __enter__(self) -> Recorder:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def start(self) -> Recorder:
        """Create the file, open the session if needed, declare one subscriber per key."""
        if self._sink is not None:
            raise RecordError("recorder already started")
        meta = {"prefix": self.prefix, "keys": " ".join(self.keys)}
        self._sink = McapSink(self.out, self.prefix, force=self._force, metadata=meta)
        session = self._session
        if session is None:
            try:
                session = self._own_session = zenoh.open(self._config)
            except zenoh.ZError as err:
                self._sink.close()
                raise RecordError(f"cannot open a zenoh session: {err}") from None
        self.started_ns = time.time_ns()
        self._thread = threading.Thread(target=self._drain, name="slipguard-record", daemon=True)
        self._thread.start()
        for i, key in enumerate(self.keys):
            self._subs.append(session.declare_subscriber(key, self._callback(i)))
        return self

    def _callback(self, index: int):
        put = self._queue.put

        def on_sample(s: zenoh.Sample) -> None:
            put((index, str(s.key_expr), s.payload.to_bytes(), str(s.encoding), time.time_ns()))

        return on_sample

    def _is_first(self, index: int, key: str) -> bool:
        """Is subscription `index` the first whose key expression covers `key`? (dedupe)"""
        first = self._first.get((index, key))
        if first is None:
            concrete = zenoh.KeyExpr(key)
            covers = [zenoh.KeyExpr(k).includes(concrete) for k in self.keys[:index]]
            first = self._first[(index, key)] = not any(covers)
        return first

    def _drain(self) -> None:
        assert self._sink is not None
        while (item := self._queue.get()) is not None:
            index, key, payload, encoding, log_time = item
            with self._cond:
                if self._error:
                    continue
                if not self._is_first(index, key):
                    self._sink.stats.duplicates += 1
                    continue
                try:
                    self._sink.write(key, payload, log_time, encoding)
                except (OSError, ValueError) as err:
                    self._error = f"writing {self.out}: {err}"
                self._cond.notify_all()

    def stats(self) -> RecordStats:
        """A snapshot of the counts so far."""
        with self._cond:
            return self._sink.stats.copy() if self._sink else RecordStats()

    def wait_for(self, total: int, timeout: float) -> bool:
        """Block until `total` messages are written (True) or `timeout` seconds pass (False)."""
        with self._cond:
            return self._cond.wait_for(
                lambda: self._sink is not None and self._sink.stats.total >= total, timeout
            )

    def stop(self) -> RecordStats:
        """Undeclare, write what is queued, finish the file (footer); idempotent."""
        if self._sink is None or self._sink.closed:
            return self.stats()
        for sub in self._subs:
            sub.undeclare()
        self._subs.clear()
        self._queue.put(None)
        if self._thread is not None:
            self._thread.join()
        self.stopped_ns = time.time_ns()
        try:
            self._sink.close()
        finally:
            if self._own_session is not None:
                self._own_session.close()
                self._own_session = None
        if self._error:
            raise RecordError(self._error)
        return self.stats()


def summary_line(stats: RecordStats, out: Path, seconds: float, prefix: str) -> str:
    """One line: messages per key (relative to the prefix), then what was skipped."""
    head = f"{prefix}/"

    def short(counts: Counter) -> str:
        return ", ".join(f"{k.removeprefix(head)} {n}" for k, n in sorted(counts.items()))

    line = f"recorded {stats.total} messages in {seconds:.1f} s to {out}"
    line += f": {short(stats.written)}" if stats.written else ""
    skipped = [
        f"rejected {sum(stats.rejected.values())} ({short(stats.rejected)})" if stats.rejected
        else "",
        f"unknown type {sum(stats.unknown.values())} ({short(stats.unknown)})" if stats.unknown
        else "",
        f"duplicates {stats.duplicates}" if stats.duplicates else "",
    ]  # fmt: skip
    return "; ".join([line, *(s for s in skipped if s)])


# -- reading ---------------------------------------------------------------------------------
class RawMessage(NamedTuple):
    """One message record with its channel's topic and schema name, data undecoded."""

    topic: str
    type_name: str
    message_encoding: str
    data: bytes
    log_time: int
    publish_time: int
    sequence: int


def _parse(opcode: int, body: bytes) -> list[Any]:
    """The records inside one record body (a chunk holds several)."""
    stream = ReadDataStream(io.BytesIO(body))
    if opcode == Opcode.SCHEMA:
        return [Schema.read(stream)]
    if opcode == Opcode.CHANNEL:
        return [Channel.read(stream)]
    if opcode == Opcode.MESSAGE:
        return [Message.read(stream, len(body))]
    if opcode == Opcode.CHUNK:
        return breakup_chunk(Chunk.read(stream), validate_crc=True)
    return []


def _records(path: Path) -> Iterator[Any]:
    """Schema, Channel and Message records of the data section, up to the first truncated one."""
    try:
        f = open(path, "rb")  # noqa: SIM115 - closed below
    except OSError as err:
        raise McapFileError(f"{path}: cannot read ({err.strerror})") from None
    with f:
        if f.read(len(MAGIC)) != MAGIC:
            raise McapFileError(f"{path}: not an MCAP file (bad magic)")
        size = os.fstat(f.fileno()).st_size
        while True:
            offset = f.tell()
            head = f.read(_RECORD_HEAD.size)
            if len(head) < _RECORD_HEAD.size:
                return  # end of the written data (a killed recorder)
            opcode, length = _RECORD_HEAD.unpack(head)
            if opcode in (Opcode.DATA_END, Opcode.FOOTER):
                return
            if length > size - f.tell():
                return  # the last record was cut short
            body = f.read(length)
            try:
                yield from _parse(opcode, body)
            except (McapError, struct.error, UnicodeDecodeError, ValueError) as err:
                name = Opcode(opcode).name if opcode in Opcode._value2member_map_ else opcode
                raise McapFileError(
                    f"{path}: corrupt {name} record at byte {offset} ({err or type(err).__name__})"
                ) from None


def iter_mcap(path: Path | str) -> Iterator[RawMessage]:
    """Every complete message of an MCAP file, in file order, data undecoded.

    Reads complete files and files without footer or summary (a killed recorder): it stops at
    the data end, or at the first record cut short.
    """
    path = Path(path)
    schemas: dict[int, str] = {0: ""}
    channels: dict[int, tuple[str, str, str]] = {}
    for record in _records(path):
        if isinstance(record, Schema):
            schemas[record.id] = record.name
        elif isinstance(record, Channel):
            if record.schema_id not in schemas:
                raise McapFileError(f"{path}: channel {record.topic} has unknown schema id")
            channels[record.id] = (
                record.topic, schemas[record.schema_id], record.message_encoding
            )  # fmt: skip
        elif isinstance(record, Message):
            if record.channel_id not in channels:
                raise McapFileError(f"{path}: message on unknown channel id {record.channel_id}")
            topic, type_name, encoding = channels[record.channel_id]
            yield RawMessage(
                topic, type_name, encoding, record.data, record.log_time, record.publish_time,
                record.sequence,
            )  # fmt: skip


def decode_raw(path: Path | str, raw: RawMessage) -> msgspec.Struct:
    """A RawMessage decoded strictly into the msgspec type its schema names."""
    kind = resolve_type(raw.type_name) if raw.type_name else None
    if not (isinstance(kind, type) and issubclass(kind, msgspec.Struct)):
        raise McapFileError(f"{path}: {raw.topic}: unknown message type {raw.type_name!r}")
    if raw.message_encoding != MESSAGE_ENCODING:
        raise McapFileError(
            f"{path}: {raw.topic}: message encoding {raw.message_encoding!r}, expected json"
        )
    try:
        return msgspec.json.decode(raw.data, type=kind)
    except (msgspec.DecodeError, msgspec.ValidationError) as err:
        raise McapFileError(f"{path}: {raw.topic}: bad {raw.type_name} message ({err})") from None


def read_mcap(
    path: Path | str, keys: Iterable[str] | None = None
) -> Iterator[tuple[str, msgspec.Struct]]:
    """(key, message) for every complete message (only those on `keys`, if given)."""
    wanted = None if keys is None else set(keys)
    for raw in iter_mcap(path):
        if wanted is None or raw.topic in wanted:
            yield raw.topic, decode_raw(path, raw)


# -- command line ----------------------------------------------------------------------------
def _run_record(args: argparse.Namespace) -> int:
    if args.duration is not None and not args.duration > 0:
        raise ValueError(f"--duration {args.duration}: must be > 0 seconds")
    prefix = _prefix(args)
    keys = [absolute_key(k, prefix) for k in args.key or []]  # KeyExprError is a ValueError
    check_out(args.out, args.force)  # before connecting: fail fast
    stop = threading.Event()
    previous = {s: signal.signal(s, lambda *_: stop.set()) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        with tool_session(args) as session:
            rec = Recorder(args.out, prefix, keys, session=session, force=args.force).start()
            shown = ", ".join(rec.keys) if keys else f"every stream under {prefix}"
            print(f"recording {shown} to {args.out}", file=sys.stderr, flush=True)
            end = None if args.duration is None else time.monotonic() + args.duration
            try:
                while not stop.is_set() and (end is None or time.monotonic() < end):
                    stop.wait(_POLL_S if end is None else min(_POLL_S, end - time.monotonic()))
            finally:
                stats = rec.stop()
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)
    seconds = (rec.stopped_ns - rec.started_ns) / 1e9
    print(summary_line(stats, args.out, seconds, prefix), flush=True)
    return 0


def add_subcommand(sub: argparse._SubParsersAction) -> None:
    """`slipguard record`."""
    p = sub.add_parser(
        "record",
        help="record streams of a running stack into an MCAP file (opens in Foxglove Studio)",
        description=(
            "Subscribes to key expressions (default: every stream of DESIGN §4 under the "
            "prefix) and writes every sample to an MCAP file: one channel per concrete key, "
            "messages as JSON with a JSON Schema per message type. Payloads that fail strict "
            "decoding, and keys with no known message type, are counted and skipped. The file "
            "is flushed after every message, so a killed recorder leaves a readable file; "
            "Ctrl-C / SIGTERM (or --duration) finish it properly. Prints a one-line summary."
        ),
    )
    p.add_argument("--out", type=Path, required=True, metavar="FILE.mcap", help="file to write")
    p.add_argument(
        "--key",
        action="append",
        metavar="KEYEXPR",
        help="key expression, relative to the prefix (sensor/*/frame) or absolute; repeatable",
    )
    p.add_argument("--duration", type=float, metavar="S", help="stop after S seconds")
    p.add_argument("--force", action="store_true", help="overwrite an existing --out file")
    _add_tool_bus(p)
    p.set_defaults(run=_run_record)


def main(argv: list[str] | None = None) -> int:
    """`python -m slipguard.record ...` (same options as `slipguard record`)."""
    parser = argparse.ArgumentParser(prog="slipguard")
    add_subcommand(parser.add_subparsers(dest="command", required=True))
    args = parser.parse_args(["record", *(sys.argv[1:] if argv is None else argv)])
    try:
        return args.run(args)
    except (ValueError, OSError) as err:
        print(f"slipguard record: error: {err}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
