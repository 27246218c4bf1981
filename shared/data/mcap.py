"""MCAP files of slipguard messages: the format Foxglove opens (`slipguard record` writes it,
the sensor's replay reads it).

One channel per concrete key, messages re-encoded as JSON (message encoding "json") with a JSON
Schema per message type (schema encoding "jsonschema", from `msgspec.json.schema`). Payloads are
decoded strictly first (the key's message type, docs/design.md §4): rejected payloads and keys
with no known message type are counted and skipped, never written. The writer does not chunk
and flushes after every message, so a killed writer leaves a file whose every complete record
is readable; `read_mcap` reads such a file (no footer, no summary) as well as a complete one.
"""

from __future__ import annotations

import io
import json
import os
import struct
from collections import Counter
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from importlib.metadata import version
from pathlib import Path
from typing import Any, NamedTuple

import msgspec
from mcap.data_stream import ReadDataStream
from mcap.exceptions import McapError
from mcap.opcode import Opcode
from mcap.records import Channel, Chunk, Message, Metadata, Schema
from mcap.stream_reader import breakup_chunk
from mcap.writer import CompressionType, Writer

from slipguard.bus.keys import STREAM_TYPES, check_prefix, message_type, resolve_type
from slipguard.errors import UserError
from slipguard.messages import MessageError, decode

MAGIC = b"\x89MCAP0\r\n"
MESSAGE_ENCODING = "json"
SCHEMA_ENCODING = "jsonschema"
JSON_SCHEMA_DIALECT = "https://json-schema.org/draft/2020-12/schema"
_RECORD_HEAD = struct.Struct("<BQ")  # opcode, record length (MCAP spec)


class RecordError(UserError, ValueError):
    """An output file that cannot be written, or a recorder used the wrong way (one line)."""


class McapFileError(UserError, ValueError):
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
    """Every stream key expression of docs/design.md §4 under `prefix` (the recorder's default)."""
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
    if opcode == Opcode.METADATA:
        return [Metadata.read(stream)]
    return []


def _records(path: Path, ended: list[bool] | None = None) -> Iterator[Any]:
    """Schema, Channel, Message and Metadata records of the data section, up to the first
    truncated one; `ended` (if given) gets True when the data section ended properly."""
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
                if ended is not None:
                    ended.append(True)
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
    yield from _messages(_records(path), path)


def _messages(records: Iterable[Any], path: Path) -> Iterator[RawMessage]:
    """The RawMessages of a stream of records (iter_mcap)."""
    schemas: dict[int, str] = {0: ""}
    channels: dict[int, tuple[str, str, str]] = {}
    for record in records:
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


# -- what a file holds, and a killed recorder's file made whole ---------------------------------
@dataclass
class TopicInfo:
    """One channel of a file: its message type, how many messages, their log time span."""

    type_name: str
    count: int = 0
    first_ns: int = 0
    last_ns: int = 0


@dataclass
class McapInfo:
    """What `slipguard info` prints: channels, counts, time range, and whether it is whole."""

    path: Path
    size: int
    complete: bool  # the data section ends with its DataEnd record (a finished recording)
    topics: dict[str, TopicInfo] = field(default_factory=dict)

    @property
    def messages(self) -> int:
        return sum(t.count for t in self.topics.values())

    @property
    def span_ns(self) -> tuple[int, int] | None:
        if not self.messages:
            return None
        return (min(t.first_ns for t in self.topics.values() if t.count),
                max(t.last_ns for t in self.topics.values() if t.count))  # fmt: skip


def mcap_info(path: Path | str) -> McapInfo:
    """Channels, counts and time range of every complete message of an MCAP file."""
    path = Path(path)
    ended: list[bool] = []
    topics: dict[str, TopicInfo] = {}
    for raw in _messages(_records(path, ended), path):
        t = topics.setdefault(raw.topic, TopicInfo(raw.type_name, 0, raw.log_time, raw.log_time))
        t.count += 1
        t.first_ns, t.last_ns = min(t.first_ns, raw.log_time), max(t.last_ns, raw.log_time)
    return McapInfo(path, path.stat().st_size, bool(ended), topics)


def recover_mcap(src: Path | str, out: Path | str, *, force: bool = False) -> int:
    """Rewrite every complete record of `src` (a killed recorder's file) into a finished MCAP
    file `out`, summary and footer included, so any MCAP reader opens it; `src` is untouched.
    Returns the messages written."""
    return rewrite_mcap([src], out, force=force, library="slipguard record --recover")


DEDUPE_S = 5.0  # merging: the same message seen twice within this much log time is one


def merge_mcap(sources: list[Path | str], out: Path | str, *, force: bool = False) -> int:
    """One finished MCAP file of several recordings (several machines, or a killed recorder's
    pieces), messages in log-time order (wall clock); a message recorded on two machines (the
    same bytes on the same topic, within DEDUPE_S) is kept once. Returns the messages written."""
    if len(sources) < 2:
        raise RecordError("merging needs at least two recordings")
    return rewrite_mcap(sources, out, force=force, library="slipguard record --merge")


def rewrite_mcap(sources: list[Path | str], out: Path | str, *, force: bool = False,
                 library: str = "slipguard record") -> int:  # fmt: skip
    """Every complete message of `sources`, merged by log time, into a finished file `out`
    (schemas and channels once per name and topic, metadata kept); the sources are untouched."""
    paths, out = [Path(p) for p in sources], Path(out)
    if any(p.resolve() == out.resolve() for p in paths):
        raise RecordError(f"--out {out}: the new file must not overwrite a file it reads")
    check_out(out, force)
    tmp = out.with_name(f".{out.name}.part")
    try:
        n = _rewrite(paths, tmp, library)
    except BaseException:
        tmp.unlink(missing_ok=True)  # a bad source leaves nothing behind
        raise
    tmp.replace(out)
    return n


def _rewrite(paths: list[Path], tmp: Path, library: str) -> int:
    """rewrite_mcap's work: the sources merged into `tmp`; the messages written."""
    import heapq
    from collections import deque

    n = 0
    with open(tmp, "wb") as f:
        writer = Writer(f, use_chunking=False, compression=CompressionType.NONE)
        writer.start(library=f"{library} (mcap {version('mcap')})")
        schema_ids: dict[tuple[str, str, bytes], int] = {}
        channel_ids: dict[tuple[str, int], int] = {}
        metadata: list[Metadata] = []
        streams = [_tagged(path, i, metadata) for i, path in enumerate(paths)]
        recent: deque[tuple[int, tuple]] = deque()
        seen: dict[tuple, int] = {}  # (channel, data) -> the source it came from first
        for log_time, source, _, channel, schema, message in heapq.merge(*streams):
            sid = schema_ids.get((schema.name, schema.encoding, schema.data))
            if sid is None:
                sid = writer.register_schema(schema.name, schema.encoding, schema.data)
                schema_ids[(schema.name, schema.encoding, schema.data)] = sid
            cid = channel_ids.get((channel.topic, sid))
            if cid is None:
                cid = writer.register_channel(channel.topic, channel.message_encoding, sid,
                                              dict(channel.metadata))  # fmt: skip
                channel_ids[(channel.topic, sid)] = cid
            while recent and recent[0][0] < log_time - DEDUPE_S * 1e9:
                seen.pop(recent.popleft()[1], None)
            key = (cid, message.data)
            if seen.get(key, source) != source:
                continue  # the same message, recorded on another machine too
            if key not in seen:
                seen[key] = source
                recent.append((log_time, key))
            writer.add_message(cid, log_time, message.data, message.publish_time,
                               message.sequence)  # fmt: skip
            n += 1
        kept = {(r.name, tuple(sorted(r.metadata.items()))) for r in metadata}
        for name, items in sorted(kept):  # each distinct record once
            writer.add_metadata(name, dict(items))
        writer.finish()
    return n


def _tagged(path: Path, index: int, metadata: list) -> Iterator[tuple]:
    """(log time, source, n, channel, schema, message) of a file's messages, for heapq.merge
    (source and n break ties, so records themselves are never compared)."""
    schemas: dict[int, Schema] = {0: Schema(id=0, name="", encoding="", data=b"")}
    channels: dict[int, Channel] = {}
    for n, record in enumerate(_records(path)):
        if isinstance(record, Schema):
            schemas[record.id] = record
        elif isinstance(record, Channel):
            if record.schema_id not in schemas:
                raise McapFileError(f"{path}: channel {record.topic} has unknown schema id")
            channels[record.id] = record
        elif isinstance(record, Message):
            if record.channel_id not in channels:
                raise McapFileError(f"{path}: message on unknown channel id {record.channel_id}")
            channel = channels[record.channel_id]
            yield (record.log_time, index, n, channel, schemas[channel.schema_id], record)
        elif isinstance(record, Metadata):
            metadata.append(record)
