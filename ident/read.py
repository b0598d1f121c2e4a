"""Read MCAP logs (SPEC section 4) and generic tables into columnar data.

Three levels, each built on the one before:

- :func:`read_messages` -- every message of any MCAP file as columnar arrays, in
  log-time order. Chunked or not, zstd / lz4 / uncompressed, any index layout; CRCs
  checked; a file cut short yields every complete message and a
  :class:`~ident.errors.DataLossWarning`; a corrupt chunk is named (offset, topics)
  and, with ``skip_corrupt=True``, skipped.
- :func:`read_log` -- an ident log as one table per entity (states, commands,
  module events, declared attributes), times in float seconds from the first message.
- :func:`inspect` -- what ``ident info`` prints: topics with message counts, entities
  with sample counts and time spans. Works on any MCAP file (ROS 2, Foxglove, ...).

:func:`read_table` reads a generic input/output table (CSV or anything pandas reads).

Notes
-----
The reader walks the file's records itself (an MCAP record is a 1-byte opcode, a
uint64 length and a body) instead of going through ``mcap.reader``: the library's
indexed reader fails on valid files whose summary does not repeat the channels
(112 of the 416 conformance files), its streaming reader stops at the first bad
byte without saying where, and neither can recover the messages of a cut chunk.
Walking the records also lets every length field be checked against the bytes that
are really there before anything is allocated, so a hostile file cannot make the
reader allocate more than the decompressed size its chunks actually produce.
"""

from __future__ import annotations

import json
import math
import os
import struct
import warnings
import zlib
from dataclasses import dataclass, field
from pathlib import Path

import lz4.frame
import numpy as np
import pandas as pd
import zstandard
from mcap.opcode import Opcode

from ident.errors import (
    CorruptLogError,
    DataLossWarning,
    EntityNotFoundError,
    LogReadError,
    SchemaMismatchError,
    TopicNotFoundError,
)
from ident.logformat import (
    ATTRIBUTES_TOPIC,
    COMMAND_TOPIC,
    MODULE_TOPIC,
    SCHEMA_NAMES,
    STATE_TOPIC,
)

__all__ = [
    "ChannelInfo",
    "EntityInfo",
    "EntityLog",
    "Log",
    "LogInfo",
    "Messages",
    "TopicInfo",
    "inspect",
    "read_log",
    "read_messages",
    "read_table",
    "require_topic",
    "topic_infos",
]

MAGIC = b"\x89MCAP0\r\n"

# opcodes as plain ints: compared once per record in the hot loops
_FOOTER = int(Opcode.FOOTER)
_SCHEMA = int(Opcode.SCHEMA)
_CHANNEL = int(Opcode.CHANNEL)
_MESSAGE = int(Opcode.MESSAGE)
_CHUNK = int(Opcode.CHUNK)
_MESSAGE_INDEX = int(Opcode.MESSAGE_INDEX)
_CHUNK_INDEX = int(Opcode.CHUNK_INDEX)
_STATISTICS = int(Opcode.STATISTICS)
_DATA_END = int(Opcode.DATA_END)

_RECORD_HEADER = struct.Struct("<BQ")  # opcode, body length
_U16 = struct.Struct("<H").unpack_from
_U32 = struct.Struct("<I").unpack_from
_U64 = struct.Struct("<Q").unpack_from
_CHUNK_HEAD = struct.Struct("<QQQI")  # start time, end time, uncompressed size, crc
_FOOTER_BODY = struct.Struct("<QQI")  # summary start, summary offset start, summary crc
_FOOTER_SIZE = 9 + _FOOTER_BODY.size  # the footer record, opcode and length included
#: the fixed part of a Message record body: channel_id u16, sequence u32, log_time u64,
#: publish_time u64; the rest of the body is the payload
_MESSAGE_HEAD = np.dtype(
    [("channel_id", "<u2"), ("sequence", "<u4"), ("log_time", "<u8"), ("publish_time", "<u8")]
)
_MESSAGE_HEAD_SIZE = _MESSAGE_HEAD.itemsize  # 22

_PIECE = 1 << 20  # decompress in pieces of at most this many bytes
#: a chunk that claims to inflate beyond this ratio (and 16 MiB) is treated as corrupt:
#: it bounds what a small hostile file can make the reader allocate
_MAX_RATIO = 2000

_OPCODE_NAMES = {int(op): op.name.lower().replace("_", " ") for op in Opcode}


# --------------------------------------------------------------------------- results
@dataclass(frozen=True, slots=True)
class ChannelInfo:
    """One MCAP channel.

    Attributes
    ----------
    id : int
        Channel id (uint16).
    topic : str
        Topic name.
    message_encoding : str
        Encoding of the channel's messages (``"json"``, ``"cdr"``, ...).
    schema_id : int
        Schema id; 0 for a schemaless channel.
    schema_name : str
        Name of the schema (``""`` when schemaless or unknown).
    schema_encoding : str
        Encoding of the schema (``"jsonschema"``, ``"ros2msg"``, ...; ``""`` if none).
    """

    id: int
    topic: str
    message_encoding: str
    schema_id: int = 0
    schema_name: str = ""
    schema_encoding: str = ""


@dataclass(frozen=True, slots=True, eq=False)
class Messages:
    """Every message of an MCAP file, as columns, sorted by log time (stable).

    The arrays are read-only and all have length ``n`` (the number of messages).

    Attributes
    ----------
    path : str
        The file read.
    channels : tuple of ChannelInfo
        The channel table, in the order the channels first appear in the file.
    channel_id : ndarray of uint16, shape (n,)
        Channel of each message.
    sequence : ndarray of uint32, shape (n,)
        Writer-assigned sequence number of each message.
    log_time_ns : ndarray of uint64, shape (n,)
        Log time, integer ns (MCAP ``log_time``).
    publish_time_ns : ndarray of uint64, shape (n,)
        Publish time, integer ns.
    offset : ndarray of int64, shape (n,)
        Byte offset in the file of the chunk holding each message (or of the
        message record itself when it is not in a chunk).
    data : tuple of bytes, length n
        The payloads, undecoded.
    warnings : tuple of str
        What was lost (a cut file, skipped corrupt chunks); empty for a sound file.
    """

    path: str
    channels: tuple[ChannelInfo, ...]
    channel_id: np.ndarray
    sequence: np.ndarray
    log_time_ns: np.ndarray
    publish_time_ns: np.ndarray
    offset: np.ndarray
    data: tuple[bytes, ...]
    warnings: tuple[str, ...] = ()

    def __len__(self) -> int:
        return len(self.data)

    def channel(self, channel_id: int) -> ChannelInfo:
        """The channel with id ``channel_id`` (KeyError if there is none)."""
        for info in self.channels:
            if info.id == channel_id:
                return info
        raise KeyError(channel_id)

    def _per_message(self, attribute: str) -> np.ndarray:
        if not len(self.channel_id):
            return np.empty(0, dtype=object)
        table = np.full(int(self.channel_id.max()) + 1, "", dtype=object)
        for info in self.channels:
            if info.id < len(table):
                table[info.id] = getattr(info, attribute)
        return table[self.channel_id]

    @property
    def topic(self) -> np.ndarray:
        """Topic of each message, ndarray of str (object), shape (n,)."""
        return self._per_message("topic")

    @property
    def schema_name(self) -> np.ndarray:
        """Schema name of each message's channel, ndarray of str (object), shape (n,)."""
        return self._per_message("schema_name")

    @property
    def message_encoding(self) -> np.ndarray:
        """Message encoding of each message, ndarray of str (object), shape (n,)."""
        return self._per_message("message_encoding")


@dataclass(frozen=True, slots=True)
class TopicInfo:
    """A topic of a log: its schema name and how many messages it holds."""

    topic: str
    schema: str
    messages: int

    def to_dict(self) -> dict:
        """``{"topic": ..., "schema": ..., "messages": N}``."""
        return {"topic": self.topic, "schema": self.schema, "messages": self.messages}


@dataclass(frozen=True, slots=True, eq=False)
class EntityLog:
    """Everything an ident log records about one entity, one table per topic.

    Times ``t_s`` are float seconds from the first message of the file
    (:attr:`Log.t0_ns`). Every table is sorted by time (stable: messages with equal
    times keep their order in the file). Nothing is filtered: NaN or infinite values
    and repeated or backwards timestamps are kept for the fit stage to report.

    Attributes
    ----------
    entity : str
        Entity id (an integer id is given as its decimal string).
    states : pandas.DataFrame
        ``/ship/state``: columns ``t_s`` (s), ``vx, vy, vz`` (m/s), ``x, y, z`` (m);
        NaN where a message lacks velocity or position.
    commands : pandas.DataFrame
        ``/ship/command``: columns ``t_s`` (s), ``dx, dy, dz`` (the commanded direction,
        normalised to unit length; a zero direction stays zero and means stop),
        ``speed_fraction`` (f in [0, 1] as recorded), ``mode`` (str, or None where the
        message has none).
    modules : pandas.DataFrame
        ``/ship/module``: columns ``t_s`` (s), ``module`` (str), ``active`` (bool),
        ``mass_addition_kg`` (kg), ``thrust_n`` (N), ``speed_factor`` (fraction).
    attributes : dict
        Declared attributes from ``/ship/attributes``: any of ``type_name`` (str),
        ``mass_kg`` (kg), ``inertia_modifier`` (s per million kg), ``max_velocity_mps``
        (m/s). Where several messages declare a field, the last one wins.
    """

    entity: str
    states: pd.DataFrame
    commands: pd.DataFrame
    modules: pd.DataFrame
    attributes: dict = field(default_factory=dict)


@dataclass(frozen=True, slots=True, eq=False)
class Log:
    """An ident log, read into per-entity tables (see :func:`read_log`).

    Attributes
    ----------
    path : str
        The file read.
    t0_ns : int
        Log time of the earliest message in the file, integer ns (0 for a file without
        messages). Every ``t_s`` column counts seconds from it.
    topics : tuple of TopicInfo
        Every topic in the file, ident's or not, with its message count.
    entities : dict of str to EntityLog
        One entry per entity, in order of first appearance (by log time).
    warnings : tuple of str
        Data loss (cut file, skipped chunks) and format notes (e.g. an unexpected
        schema name); empty for a sound ident log.
    """

    path: str
    t0_ns: int
    topics: tuple[TopicInfo, ...]
    entities: dict[str, EntityLog]
    warnings: tuple[str, ...] = ()

    def entity(self, entity: str) -> EntityLog:
        """The tables of ``entity``; :class:`~ident.errors.EntityNotFoundError` if absent."""
        try:
            return self.entities[str(entity)]
        except KeyError:
            known = ", ".join(repr(e) for e in self.entities) or "none"
            raise EntityNotFoundError(
                f"{self.path}: no entity {str(entity)!r} (entities: {known})"
            ) from None


@dataclass(frozen=True, slots=True)
class EntityInfo:
    """An entity of a log: number of state samples and their time span (s)."""

    entity: str
    samples: int
    t_start_s: float | None
    t_end_s: float | None

    def to_dict(self) -> dict:
        """``{"entity", "samples", "t_start_s", "t_end_s"}`` (times None without samples)."""
        return {
            "entity": self.entity,
            "samples": self.samples,
            "t_start_s": self.t_start_s,
            "t_end_s": self.t_end_s,
        }


@dataclass(frozen=True, slots=True)
class LogInfo:
    """What ``ident info`` reports about a log (see :func:`inspect`).

    Attributes
    ----------
    path : str
        The file read.
    topics : tuple of TopicInfo
        Every topic with its schema name and message count.
    entities : tuple of EntityInfo
        The entities of an ident log (none for other MCAP files), in order of first
        appearance, with the number of ``/ship/state`` samples and their time span
        in s from the first message of the file.
    warnings : tuple of str
        Data loss and format notes.
    """

    path: str
    topics: tuple[TopicInfo, ...]
    entities: tuple[EntityInfo, ...]
    warnings: tuple[str, ...] = ()

    def to_dict(self) -> dict:
        """JSON-safe: ``{"path", "topics": [...], "entities": [...]}``."""
        return {
            "path": self.path,
            "topics": [t.to_dict() for t in self.topics],
            "entities": [e.to_dict() for e in self.entities],
        }

    def summary(self) -> str:
        """A readable text block: topics with counts, entities with spans, warnings."""
        lines = [f"log: {self.path}"]
        n = sum(t.messages for t in self.topics)
        lines.append(f"topics: {len(self.topics)} ({n} messages)")
        width = max((len(t.topic) for t in self.topics), default=0)
        swidth = max((len(t.schema or "-") for t in self.topics), default=0)
        for t in self.topics:
            lines.append(f"  {t.topic:<{width}}  {t.schema or '-':<{swidth}}  {t.messages:>8d}")
        lines.append(f"entities: {len(self.entities)}")
        width = max((len(e.entity) for e in self.entities), default=0)
        for e in self.entities:
            if e.samples:
                span = f"{e.t_start_s:10.3f} s .. {e.t_end_s:10.3f} s"
            else:
                span = "no state samples"
            lines.append(f"  {e.entity:<{width}}  {e.samples:>8d} samples  {span}")
        for i, w in enumerate(self.warnings, 1):
            lines.append(f"warning {i}: {w}")
        return "\n".join(lines)

    def __str__(self) -> str:
        return self.summary()


# --------------------------------------------------------------------------- the walk
class _Bad(Exception):
    """A record that cannot be parsed (internal; becomes a problem or a CorruptLogError)."""


class _Unsupported(_Bad):
    """A chunk compressed with something this reader cannot decompress."""


@dataclass(slots=True)
class _Problem:
    offset: int
    what: str
    kind: str = "chunk"  # chunk | framing | record | messages | section
    channel_ids: set[int] = field(default_factory=set)
    topics: set[str] = field(default_factory=set)
    resumed_at: int | None = None
    messages: int | None = None  # how many the chunk held, where known
    error: type[LogReadError] = CorruptLogError


@dataclass(slots=True)
class _Part:
    """Messages found in one buffer: the file itself, or a decompressed chunk."""

    buffer: bytes
    bodies: list[int]
    data: list[bytes]
    offsets: list[int] | int  # per message (top level) or the chunk's offset


def _string(buf: bytes, p: int, end: int) -> tuple[str, int]:
    if p + 4 > end:
        raise _Bad("string length runs past the end of its record")
    (n,) = _U32(buf, p)
    p += 4
    if n > end - p:
        raise _Bad(f"string of {n} bytes runs past the end of its record")
    try:
        return buf[p : p + n].decode("utf-8"), p + n
    except UnicodeDecodeError as exc:
        raise _Bad(f"string is not UTF-8 ({exc.reason})") from exc


def _parse_schema(buf: bytes, body: int, end: int) -> tuple[int, str, str]:
    if body + 2 > end:
        raise _Bad("schema record too short")
    (sid,) = _U16(buf, body)
    name, p = _string(buf, body + 2, end)
    encoding, p = _string(buf, p, end)
    if p + 4 > end or _U32(buf, p)[0] > end - p - 4:
        raise _Bad(f"schema {sid} data runs past the end of its record")
    return sid, name, encoding


def _parse_channel(buf: bytes, body: int, end: int) -> tuple[int, int, str, str]:
    if body + 4 > end:
        raise _Bad("channel record too short")
    cid, sid = struct.unpack_from("<HH", buf, body)
    topic, p = _string(buf, body + 4, end)
    encoding, p = _string(buf, p, end)
    if p + 4 > end or _U32(buf, p)[0] > end - p - 4:
        raise _Bad(f"channel {cid} metadata runs past the end of its record")
    return cid, sid, topic, encoding


def _parse_chunk_head(buf: bytes, body: int, end: int) -> tuple[int, str, int, int, int]:
    """(uncompressed size, compression, crc, records start, records length)."""
    if body + _CHUNK_HEAD.size > end:
        raise _Bad("chunk header runs past the end of the data")
    _, _, usize, crc = _CHUNK_HEAD.unpack_from(buf, body)
    compression, p = _string(buf, body + _CHUNK_HEAD.size, end)
    if p + 8 > end:
        raise _Bad("chunk header runs past the end of the data")
    (rlen,) = _U64(buf, p)
    return usize, compression, crc, p + 8, rlen


def _walk_chunk(
    data: bytes, schemas: dict, channels: dict, strict: bool = True
) -> tuple[int, list[int], list[bytes], str | None]:
    """Walk the records of a decompressed chunk.

    Returns (bytes consumed, message body offsets, payloads, error). Walking stops at
    the first incomplete or malformed record; ``error`` says why (None at a clean end).
    """
    bodies: list[int] = []
    payloads: list[bytes] = []
    head = _RECORD_HEADER.unpack_from
    n = len(data)
    pos = 0
    while pos + 9 <= n:
        op, length = head(data, pos)
        body = pos + 9
        if op == 0:  # reserved by the MCAP specification: never written, so damage
            return pos, bodies, payloads, f"reserved opcode 0x00 at byte {pos} of the chunk"
        if length > n - body:
            return (
                pos,
                bodies,
                payloads,
                (
                    f"record at byte {pos} of the chunk claims {length} bytes, "
                    f"only {n - body} remain"
                ),
            )
        end = body + length
        if op == _MESSAGE:
            if length < _MESSAGE_HEAD_SIZE:
                return pos, bodies, payloads, f"message record at byte {pos} too short"
            bodies.append(body)
            payloads.append(data[body + _MESSAGE_HEAD_SIZE : end])
        elif op == _SCHEMA or op == _CHANNEL:
            try:
                if op == _SCHEMA:
                    sid, name, encoding = _parse_schema(data, body, end)
                    schemas.setdefault(sid, (name, encoding))
                else:
                    cid, sid, topic, encoding = _parse_channel(data, body, end)
                    channels.setdefault(cid, (topic, encoding, sid))
            except _Bad as exc:
                if strict:
                    return pos, bodies, payloads, f"byte {pos} of the chunk: {exc}"
        pos = end
    if pos != n:
        return pos, bodies, payloads, f"{n - pos} stray bytes at the end of the chunk"
    return pos, bodies, payloads, None


def _heads(buffer: bytes, bodies: list[int]) -> np.ndarray:
    """The fixed message fields at each body offset, as a structured array."""
    raw = np.frombuffer(buffer, np.uint8)
    steps = np.arange(_MESSAGE_HEAD_SIZE)
    out = np.empty(len(bodies), _MESSAGE_HEAD)
    block = 1 << 16  # bounds the (block, 22) index temporary
    for start in range(0, len(bodies), block):
        at = np.asarray(bodies[start : start + block], np.int64)
        out[start : start + len(at)] = raw[at[:, None] + steps].view(_MESSAGE_HEAD).ravel()
    return out


def _inflate(compression: str, raw: bytes, usize: int, *, partial: bool) -> bytes:
    """Decompress chunk records, never producing more than ``usize`` (+1) bytes.

    With ``partial`` (a cut chunk), return whatever a streaming decompressor yields
    from the bytes present and never raise for truncation.
    """
    if compression == "":
        return raw
    if compression not in ("zstd", "lz4"):
        raise _Unsupported(f"unsupported compression {compression!r}")
    if usize > (16 << 20) and usize > _MAX_RATIO * max(len(raw), 1):
        raise _Bad(f"claims {usize} uncompressed bytes from {len(raw)} compressed")
    cap = usize + 1  # one byte more than promised reveals a lying header
    out = bytearray()
    try:
        if compression == "zstd":
            # a decompressor per chunk (~20 us): instances are not thread-safe
            reader = zstandard.ZstdDecompressor().stream_reader(raw, read_across_frames=True)
            while len(out) < cap:
                piece = reader.read(min(_PIECE, cap - len(out)))
                if not piece:
                    break
                out += piece
        else:
            dec = lz4.frame.LZ4FrameDecompressor()
            feed = raw
            while len(out) < cap and not dec.eof:
                piece = dec.decompress(feed, max_length=min(_PIECE, cap - len(out)))
                feed = b""
                if not piece:
                    break
                out += piece
    except (zstandard.ZstdError, RuntimeError, ValueError, MemoryError) as exc:
        if not partial:
            raise _Bad(f"cannot decompress {compression} data ({exc})") from exc
    return bytes(out)


class _Walker:
    """One pass over an MCAP file held in memory."""

    def __init__(self, path: str, buf: bytes, skip_corrupt: bool) -> None:
        self.path = path
        self.buf = buf
        self.size = len(buf)
        self.skip_corrupt = skip_corrupt
        self.schemas: dict[int, tuple[str, str]] = {}
        self.channels: dict[int, tuple[str, str, int]] = {}
        self.summary_schemas: dict[int, tuple[str, str]] = {}
        self.summary_channels: dict[int, tuple[str, str, int]] = {}
        self.channel_order: list[int] = []
        self.chunk_channels: dict[int, set[int]] = {}  # chunk offset -> channel ids
        self.chunk_index_offsets: set[int] = set()
        self.chunk_counts: dict[int, int] = {}  # chunk offset -> messages (message indexes)
        self.chunks_seen: set[int] = set()
        self.parts: list[_Part] = []
        self.top: _Part | None = None
        self.problems: list[_Problem] = []
        self.losses: list[str] = []
        self.last_chunk: int | None = None
        self.data_end: tuple[int, int] | None = None  # (offset, data section crc)
        self.footer: tuple[int, int, int, int] | None = None  # offset, start, ostart, crc
        self.statistics_count: int | None = None
        self.summary_read = False
        self.closed = False

    # -- registration
    def _add_channel(self, cid: int, value: tuple[str, str, int], summary: bool) -> None:
        target = self.summary_channels if summary else self.channels
        if cid not in target:
            target[cid] = value
            if cid not in self.channel_order:
                self.channel_order.append(cid)

    def _closed(self) -> tuple[int, int, int, int] | None:
        """The footer, if the file ends with a footer record and the magic."""
        buf, size = self.buf, self.size
        at = size - 8 - _FOOTER_SIZE
        if at < 8 or buf[size - 8 :] != MAGIC:
            return None
        op, length = _RECORD_HEADER.unpack_from(buf, at)
        if op != _FOOTER or length != _FOOTER_BODY.size:
            return None
        return (at, *_FOOTER_BODY.unpack_from(buf, at + 9))

    # -- the top-level walk
    def run(self) -> None:
        footer = self._closed()
        self.closed = footer is not None
        limit = footer[0] + _FOOTER_SIZE if footer else self.size
        pos = 8
        while True:
            pos, done = self._walk(pos, limit)
            if done:
                break
            if footer is None:
                self._cut(pos)
                break
            # a closed file whose records do not add up: corrupt framing
            if pos + 9 <= limit:
                op, length = _RECORD_HEADER.unpack_from(self.buf, pos)
            else:
                op, length = -1, 0
            if op == _FOOTER and length <= limit - pos - 9:
                what = "unexpected footer record before the end of the file"
            elif op >= 0:
                what = (
                    f"malformed {_OPCODE_NAMES.get(op, f'opcode 0x{op:02x}')} record "
                    f"(its length {length} runs past the end of the data)"
                )
            else:
                what = "malformed record (runs into the footer)"
            problem = _Problem(pos, what, kind="framing")
            self.problems.append(problem)
            if not self.skip_corrupt:
                break
            nxt = self._resync(pos)
            problem.resumed_at = nxt
            if nxt is None:
                break
            pos = nxt
        self._check_sections(footer)

    def _walk(self, pos: int, limit: int) -> tuple[int, bool]:
        buf = self.buf
        head = _RECORD_HEADER.unpack_from
        while pos + 9 <= limit:
            op, length = head(buf, pos)
            body = pos + 9
            if length > limit - body:
                return pos, False
            end = body + length
            if op == _MESSAGE:
                if length < _MESSAGE_HEAD_SIZE:
                    self.problems.append(_Problem(pos, "message record too short", kind="record"))
                else:
                    top = self.top
                    if top is None:
                        top = self.top = _Part(buf, [], [], [])
                        self.parts.append(top)
                    top.bodies.append(body)
                    top.data.append(buf[body + _MESSAGE_HEAD_SIZE : end])
                    top.offsets.append(pos)  # type: ignore[union-attr]
            elif op == _CHUNK:
                self.top = None
                self._chunk(pos, body, end)
            elif op == _MESSAGE_INDEX:
                if self.last_chunk is not None and length >= 6:
                    self.chunk_channels.setdefault(self.last_chunk, set()).add(_U16(buf, body)[0])
                    entries = min(_U32(buf, body + 2)[0], length - 6) // 16
                    counts = self.chunk_counts
                    counts[self.last_chunk] = counts.get(self.last_chunk, 0) + entries
            elif op == _SCHEMA or op == _CHANNEL:
                summary = self.data_end is not None
                try:
                    if op == _SCHEMA:
                        sid, name, encoding = _parse_schema(buf, body, end)
                        target = self.summary_schemas if summary else self.schemas
                        target.setdefault(sid, (name, encoding))
                    else:
                        cid, sid, topic, encoding = _parse_channel(buf, body, end)
                        self._add_channel(cid, (topic, encoding, sid), summary)
                except _Bad as exc:
                    kind = "summary" if summary else "data"
                    self.problems.append(_Problem(pos, f"{kind} section: {exc}", kind="record"))
            elif op == _CHUNK_INDEX:
                self._chunk_index(body, end)
            elif op == _STATISTICS:
                if length >= 8:
                    self.statistics_count = _U64(buf, body)[0]
            elif op == _DATA_END:
                if length >= 4:
                    self.data_end = (pos, _U32(buf, body)[0])
            elif op == _FOOTER:
                if buf[end : end + 8] == MAGIC and length >= _FOOTER_BODY.size:
                    self.footer = (pos, *_FOOTER_BODY.unpack_from(buf, body))
                    return end, True
                if self.closed:
                    return pos, False  # a stray footer before the real one: framing error
                if self.size - end < 8 and MAGIC.startswith(buf[end:]):
                    self.losses.append(
                        f"{self.path}: file is cut short in its closing magic; no messages lost"
                    )
                else:
                    self.problems.append(
                        _Problem(end, "no MCAP magic after the footer", kind="section")
                    )
                return end, True
            pos = end
        return pos, False

    def _chunk_index(self, body: int, end: int) -> None:
        buf = self.buf
        try:
            if body + 36 > end:
                raise _Bad("short")
            (offset,) = _U64(buf, body + 16)
            (n,) = _U32(buf, body + 32)
            p, stop = body + 36, body + 36 + n
            if stop > end:
                raise _Bad("short")
            ids = self.chunk_channels.setdefault(offset, set())
            while p + 10 <= stop:
                ids.add(_U16(buf, p)[0])
                p += 10
            self.chunk_index_offsets.add(offset)
        except _Bad:
            pass  # the summary only helps name things; a broken one is ignored

    def _chunk(self, pos: int, body: int, end: int) -> None:
        self.last_chunk = pos
        self.chunks_seen.add(pos)
        if self.problems and not self.skip_corrupt:
            return  # going to raise anyway: only finish the framing walk
        schemas: dict = {}
        channels: dict = {}
        data = b""
        try:
            usize, compression, crc, rstart, rlen = _parse_chunk_head(self.buf, body, end)
            if rlen > end - rstart:
                raise _Bad(f"records length {rlen} runs past the end of the chunk")
            data = _inflate(compression, self.buf[rstart : rstart + rlen], usize, partial=False)
            if len(data) != usize:
                more = "more than " if len(data) > usize else ""
                raise _Bad(
                    f"records inflate to {more}{len(data)} bytes, the chunk header says {usize}"
                )
            if crc != 0:
                actual = zlib.crc32(data)
                if actual != crc:
                    raise _Bad(f"CRC mismatch (stored 0x{crc:08x}, computed 0x{actual:08x})")
            _, bodies, payloads, error = _walk_chunk(data, schemas, channels)
            if error is not None:
                raise _Bad(error)
        except _Bad as exc:
            problem = _Problem(pos, str(exc))
            if isinstance(exc, _Unsupported):
                problem.error = LogReadError
            if data:  # name what it held, as far as it can be parsed
                schemas, channels = {}, {}
                _, bodies, _, error = _walk_chunk(data, schemas, channels, strict=False)
                problem.topics.update(v[0] for v in channels.values())
                if error is None:
                    problem.messages = len(bodies)
                if bodies:
                    ids = np.frombuffer(data, np.uint8)[np.asarray(bodies)[:, None] + [0, 1]]
                    problem.channel_ids.update(ids.view("<u2").ravel().tolist())
            self.problems.append(problem)
            return
        for sid, value in schemas.items():
            self.schemas.setdefault(sid, value)
        for cid, value in channels.items():
            self._add_channel(cid, value, summary=False)
        if bodies:
            self.parts.append(_Part(data, bodies, payloads, pos))

    def _read_summary(self) -> None:
        """Chunk indexes and channels from the summary (for naming and resyncing)."""
        if self.summary_read:
            return
        self.summary_read = True
        footer = self._closed()
        if footer is None or not (8 <= footer[1] < footer[0]):
            return
        buf, head = self.buf, _RECORD_HEADER.unpack_from
        pos, limit = footer[1], footer[0]
        while pos + 9 <= limit:
            op, length = head(buf, pos)
            body = pos + 9
            if length > limit - body:
                return
            end = body + length
            try:
                if op == _CHUNK_INDEX:
                    self._chunk_index(body, end)
                elif op == _CHANNEL:
                    cid, sid, topic, encoding = _parse_channel(buf, body, end)
                    self._add_channel(cid, (topic, encoding, sid), summary=True)
                elif op == _SCHEMA:
                    sid, name, encoding = _parse_schema(buf, body, end)
                    self.summary_schemas.setdefault(sid, (name, encoding))
            except _Bad:
                return
            pos = end

    def _resync(self, pos: int) -> int | None:
        """The next chunk after ``pos`` that the summary's chunk index lists."""
        self._read_summary()
        later = sorted(o for o in self.chunk_index_offsets if o > pos)
        for offset in later:
            if offset + 9 <= self.size and self.buf[offset] == _CHUNK:
                return offset
        return None

    def _cut(self, pos: int) -> None:
        """The file ends without a footer at ``pos`` (an incomplete record or EOF)."""
        size, path = self.size, self.path
        if self.data_end is not None:
            self.losses.append(
                f"{path}: file is cut short at {size} bytes, in its summary section "
                f"(offset {pos}); no messages lost"
            )
            return
        remaining = size - pos
        if remaining == 0:
            self.losses.append(
                f"{path}: file is cut short at {size} bytes (no data end record or footer); "
                "it ends on a record boundary, but any messages the writer had not yet "
                "written are lost"
            )
            return
        op = self.buf[pos] if remaining >= 1 else None
        if op != _CHUNK or remaining < 9:
            kind = _OPCODE_NAMES.get(op, "unknown") if remaining >= 9 else "unreadable"
            self.losses.append(
                f"{path}: file is cut short at {size} bytes: lost the last {remaining} bytes "
                f"(an incomplete {kind} record at offset {pos}); messages lost: unknown"
            )
            return
        recovered, consumed, usize = 0, 0, None
        try:
            usize, compression, _, rstart, rlen = _parse_chunk_head(self.buf, pos + 9, size)
            raw = self.buf[rstart : min(size, rstart + rlen)]
            data = _inflate(compression, raw, usize, partial=True)[:usize]
            schemas: dict = {}
            channels: dict = {}
            consumed, bodies, payloads, _ = _walk_chunk(data, schemas, channels)
            for sid, value in schemas.items():
                self.schemas.setdefault(sid, value)
            for cid, value in channels.items():
                self._add_channel(cid, value, summary=False)
            if bodies:
                self.parts.append(_Part(data, bodies, payloads, pos))
            recovered = len(bodies)
        except _Bad:
            pass  # the chunk header itself is cut: nothing in it can be recovered
        if usize is None:
            detail = "its header is incomplete, nothing in it can be recovered"
        else:
            detail = (
                f"recovered {recovered} complete messages from it; lost the other "
                f"{usize - consumed} of its {usize} uncompressed bytes"
            )
        self.losses.append(
            f"{path}: file is cut short at {size} bytes: the last {remaining} bytes, from "
            f"offset {pos}, are an incomplete chunk ({detail}); messages lost: unknown"
        )

    def _check_sections(self, footer: tuple[int, int, int, int] | None) -> None:
        """Data-section and summary CRCs, and the index against what was found."""
        buf = self.buf
        chunk_trouble = any(p.kind != "section" for p in self.problems)
        if self.data_end is not None and self.data_end[1] != 0 and not chunk_trouble:
            actual = zlib.crc32(memoryview(buf)[: self.data_end[0]])
            if actual != self.data_end[1]:
                self.problems.append(
                    _Problem(
                        0,
                        f"data section CRC mismatch (stored 0x{self.data_end[1]:08x}, "
                        f"computed 0x{actual:08x})",
                        kind="section",
                    )
                )
        if footer is not None and footer[3] != 0:
            start = footer[1] if 8 <= footer[1] < footer[0] else footer[0]
            actual = zlib.crc32(memoryview(buf)[start : footer[0] + 9 + 16])
            if actual != footer[3]:
                self.problems.append(
                    _Problem(
                        start,
                        f"summary section CRC mismatch (stored 0x{footer[3]:08x}, "
                        f"computed 0x{actual:08x}); its channels are not used",
                        kind="section",
                    )
                )
                self.summary_channels.clear()
                self.summary_schemas.clear()
        if not self.problems and footer is not None and self.statistics_count is not None:
            found = sum(len(part.bodies) for part in self.parts)
            if found != self.statistics_count:
                self.problems.append(
                    _Problem(
                        0,
                        f"the file holds {found} messages but its statistics record says "
                        f"{self.statistics_count}",
                        kind="section",
                    )
                )
        if not self.problems and footer is not None:
            missing = sorted(self.chunk_index_offsets - self.chunks_seen)
            if missing:
                self.problems.append(
                    _Problem(
                        missing[0],
                        f"the chunk index lists a chunk at offset {missing[0]} that the "
                        "data section does not contain where it says",
                        kind="section",
                    )
                )

    # -- results
    def _topics_of(self, problem: _Problem) -> str:
        ids = set(problem.channel_ids) | self.chunk_channels.get(problem.offset, set())
        topics = set(problem.topics)
        for cid in ids:
            value = self.channels.get(cid) or self.summary_channels.get(cid)
            topics.add(value[0] if value else f"channel {cid}")
        return ", ".join(sorted(topics)) if topics else "topics unknown"

    def describe(self, problem: _Problem, skipped: bool) -> str:
        path = self.path
        if problem.kind == "chunk":
            self._read_summary()
            verb = "skipped corrupt chunk" if skipped else "corrupt chunk"
            text = (
                f"{path}: {verb} at offset {problem.offset} ({self._topics_of(problem)}): "
                f"{problem.what}"
            )
            if skipped:
                n = self.chunk_counts.get(problem.offset, problem.messages)
                text += f"; {n} messages lost" if n is not None else "; messages lost: unknown"
            return text
        if problem.kind == "record":
            return f"{path}: {problem.what} at offset {problem.offset}" + (
                "; skipped it" if skipped else ""
            )
        if problem.kind == "messages":
            return f"{path}: {problem.what} (the first at offset {problem.offset})" + (
                "; skipped them" if skipped else ""
            )
        if problem.kind == "framing":
            text = f"{path}: {problem.what} at offset {problem.offset}"
            if skipped:
                if problem.resumed_at is not None:
                    text += (
                        f"; skipped {problem.resumed_at - problem.offset} bytes, "
                        f"resumed at the chunk at offset {problem.resumed_at}"
                    )
                else:
                    text += "; skipped the rest of the file"
            return text
        text = f"{path}: {problem.what}"
        return text + ("; read anyway" if skipped else "")

    def messages(self, strict: bool) -> Messages:
        # channel table: data-section definitions first, then the summary's
        channels = dict(self.summary_channels)
        channels.update(self.channels)
        schemas = dict(self.summary_schemas)
        schemas.update(self.schemas)

        heads, offsets, payloads = [], [], []
        for part in self.parts:
            heads.append(_heads(part.buffer, part.bodies))
            if isinstance(part.offsets, int):
                offsets.append(np.full(len(part.bodies), part.offsets, np.int64))
            else:
                offsets.append(np.asarray(part.offsets, np.int64))
            payloads.extend(part.data)
        head = np.concatenate(heads) if heads else np.empty(0, _MESSAGE_HEAD)
        offset = np.concatenate(offsets) if offsets else np.empty(0, np.int64)

        # messages on channels that no Channel record defines
        unknown = sorted(set(np.unique(head["channel_id"]).tolist()) - set(channels))
        if unknown:
            bad = np.isin(head["channel_id"], unknown)
            first = int(offset[np.argmax(bad)])
            self.problems.append(
                _Problem(
                    first,
                    f"{int(bad.sum())} messages refer to channel ids "
                    f"{', '.join(map(str, unknown))}, which no channel record defines",
                    kind="messages",
                )
            )
            if self.skip_corrupt:
                keep = ~bad
                head, offset = head[keep], offset[keep]
                payloads = [p for p, k in zip(payloads, keep.tolist(), strict=True) if k]

        lost = self._report(strict)

        order = np.argsort(head["log_time"], kind="stable")
        if not np.array_equal(order, np.arange(len(order))):
            head, offset = head[order], offset[order]
            payloads = [payloads[i] for i in order.tolist()]
        table = []
        for cid in self.channel_order:
            if cid in channels:
                topic, encoding, sid = channels[cid]
                name, sencoding = schemas.get(sid, ("", "")) if sid else ("", "")
                table.append(ChannelInfo(cid, topic, encoding, sid, name, sencoding))
        columns = []
        for name, dtype in (
            ("channel_id", np.uint16),
            ("sequence", np.uint32),
            ("log_time", np.uint64),
            ("publish_time", np.uint64),
        ):
            column = np.ascontiguousarray(head[name], dtype=dtype)
            column.flags.writeable = False
            columns.append(column)
        offset = np.ascontiguousarray(offset)
        offset.flags.writeable = False
        return Messages(
            path=self.path,
            channels=tuple(table),
            channel_id=columns[0],
            sequence=columns[1],
            log_time_ns=columns[2],
            publish_time_ns=columns[3],
            offset=offset,
            data=tuple(payloads),
            warnings=tuple(lost),
        )

    def _report(self, strict: bool) -> list[str]:
        """Raise for problems, or warn about what was skipped and lost."""
        if self.problems and not self.skip_corrupt:
            problem = self.problems[0]
            raise problem.error(self.describe(problem, skipped=False))
        lost = [self.describe(p, skipped=True) for p in self.problems]
        for text in lost:
            if strict:
                raise CorruptLogError(text)
        for text in self.losses:
            if strict:
                raise LogReadError(text)
        lost += self.losses
        for text in lost:
            warnings.warn(DataLossWarning(text), stacklevel=4)
        return lost


def _load(path: str | os.PathLike) -> bytes:
    try:
        with open(path, "rb") as f:
            return f.read()
    except FileNotFoundError as exc:
        raise LogReadError(f"{path}: no such file") from exc
    except IsADirectoryError as exc:
        raise LogReadError(f"{path}: is a directory, not a file") from exc
    except PermissionError as exc:
        raise LogReadError(f"{path}: permission denied") from exc
    except OSError as exc:
        raise LogReadError(f"{path}: cannot read ({exc.strerror or exc})") from exc


def read_messages(
    path: str | os.PathLike, *, strict: bool = False, skip_corrupt: bool = False
) -> Messages:
    """Read every message of an MCAP file, as columns sorted by log time.

    Parameters
    ----------
    path : str or PathLike
        The MCAP file: any writer, chunked or not, zstd / lz4 / uncompressed chunks,
        with or without indexes and summary.
    strict : bool
        Raise instead of warning when anything is lost: a cut file raises
        :class:`~ident.errors.LogReadError`, a skipped chunk
        :class:`~ident.errors.CorruptLogError`.
    skip_corrupt : bool
        Skip a corrupt chunk or record (with a :class:`~ident.errors.DataLossWarning`)
        and read the rest, instead of raising :class:`~ident.errors.CorruptLogError`.

    Returns
    -------
    Messages
        The messages in log-time order (stable: equal times keep file order).

    Raises
    ------
    LogReadError
        The file is missing, empty, or not MCAP; or it is cut short and ``strict``.
    CorruptLogError
        A chunk fails its CRC or cannot be decompressed or parsed, a record is
        malformed, or a section CRC fails; the message names the file, the byte
        offset and the topics the chunk held.

    Warns
    -----
    DataLossWarning
        The file is cut short (a recorder that crashed): every complete message is
        returned, including those in the complete part of a cut chunk, and the
        warning says how many bytes were lost. Also for every chunk skipped with
        ``skip_corrupt``.

    Notes
    -----
    CRCs are checked where the writer stored them (chunk, data section, summary).
    Every length field is checked against the bytes present before it is used, and
    chunks are decompressed in bounded pieces, so a hostile file cannot make the
    reader allocate more than its chunks really decompress to.
    """
    path = os.fspath(path)
    buf = _load(path)
    if not buf:
        raise LogReadError(f"{path}: empty file")
    if buf[:8] != MAGIC:
        if len(buf) < 8 and MAGIC.startswith(buf):
            walker = _Walker(path, buf, skip_corrupt)
            walker.losses.append(
                f"{path}: file is cut short at {len(buf)} bytes, inside its opening magic; "
                "it holds no messages"
            )
            return walker.messages(strict)
        raise LogReadError(f"{path}: not an MCAP file (invalid magic {bytes(buf[:8])!r})")
    walker = _Walker(path, buf, skip_corrupt)
    walker.run()
    return walker.messages(strict)


def topic_infos(messages: Messages) -> tuple[TopicInfo, ...]:
    """Per-topic schema names and message counts, in order of first channel definition.

    Several channels with one topic are counted together; a schemaless channel has
    schema ``""``.
    """
    counts = np.bincount(messages.channel_id, minlength=65536) if len(messages) else None
    by_topic: dict[str, list] = {}
    for info in messages.channels:
        n = int(counts[info.id]) if counts is not None else 0
        entry = by_topic.setdefault(info.topic, [[], 0])
        if info.schema_name not in entry[0]:
            entry[0].append(info.schema_name)
        entry[1] += n
    return tuple(
        TopicInfo(topic, ", ".join(schemas), n) for topic, (schemas, n) in by_topic.items()
    )


# --------------------------------------------------------------------------- ident logs
class _Topic:
    """The decoded messages of one ident topic, and where to point when one is wrong."""

    def __init__(self, path: str, topic: str, messages: Messages, rows: np.ndarray) -> None:
        self.path = path
        self.topic = topic
        self.rows = rows  # indices into messages, in log-time order
        self.log_time = messages.log_time_ns[rows]
        self.sequence = messages.sequence[rows]
        payloads = [messages.data[i] for i in rows.tolist()]
        self.objs, self.blob = self._decode(payloads)
        # JSON true/false anywhere means numeric columns must be checked for booleans
        self.has_bools = b"true" in self.blob or b"false" in self.blob

    def where(self, i: int) -> str:
        return (
            f"{self.path}: {self.topic} message {i} "
            f"(log_time {int(self.log_time[i])} ns, sequence {int(self.sequence[i])})"
        )

    def fail(self, i: int, what: str) -> SchemaMismatchError:
        return SchemaMismatchError(f"{self.where(i)}: {what}")

    def _decode(self, payloads: list[bytes]) -> tuple[list[dict], bytes]:
        blob = b"[" + b",".join(payloads) + b"]"
        try:
            objs = json.loads(blob)
            if len(objs) == len(payloads) and all(type(o) is dict for o in objs):
                return objs, blob
        except (ValueError, RecursionError):
            pass
        # locate the bad message
        objs = []
        for i, payload in enumerate(payloads):
            try:
                obj = json.loads(payload)
            except (ValueError, RecursionError) as exc:
                raise self.fail(i, f"not valid JSON ({exc})") from exc
            if type(obj) is not dict:
                raise self.fail(i, f"not a JSON object ({type(obj).__name__})")
            objs.append(obj)
        return objs, blob

    # -- columns
    def values(self, name: str) -> list:
        return [o.get(name) for o in self.objs]

    def groups(self) -> dict[str, np.ndarray]:
        """Rows of each entity, in order of first appearance (time order kept within)."""
        values = self.values("entity")
        if not values:
            return {}
        if not set(map(type, values)) <= {str, int}:
            for i, v in enumerate(values):
                if v is None:
                    raise self.fail(i, "lacks the required field 'entity'")
                if type(v) not in (str, int):
                    raise self.fail(i, f"'entity' must be a string or an integer, not {_short(v)}")
        codes, uniques = pd.factorize(np.array(values, dtype=object))
        names = [u if type(u) is str else str(u) for u in uniques.tolist()]
        if len(set(names)) < len(names):  # 7 and "7" are one entity
            merged, names = pd.factorize(np.array(names, dtype=object))
            codes, names = merged[codes], names.tolist()
        order = np.argsort(codes, kind="stable")
        bounds = np.cumsum(np.bincount(codes, minlength=len(names)))
        return {
            name: order[(bounds[k - 1] if k else 0) : bounds[k]] for k, name in enumerate(names)
        }

    def vectors(self, name: str, required: bool) -> tuple[np.ndarray, np.ndarray]:
        """(n, 3) float array (NaN where absent) and the presence mask."""
        values = self.values(name)
        n = len(values)
        present = [v for v in values if v is not None]
        out = np.full((n, 3), np.nan)
        if len(present) == n:
            mask = np.ones(n, dtype=bool)
        else:
            mask = np.fromiter((v is not None for v in values), dtype=bool, count=n)
            if required:
                raise self.fail(int(np.argmin(mask)), f"lacks the required field {name!r}")
        if not present:
            return out, mask
        arr = None
        try:
            arr = np.array(present)
        except (ValueError, TypeError, OverflowError):
            pass
        if (
            arr is None
            or arr.ndim != 2
            or arr.shape[1] != 3
            or arr.dtype.kind not in "iuf"
            or (self.has_bools and any(type(x) is bool for v in present for x in v))
        ):
            rows = []
            for i, v in enumerate(values):
                if v is None:
                    continue
                if (
                    type(v) is not list
                    or len(v) != 3
                    or not all(type(x) in (int, float) for x in v)
                ):
                    raise self.fail(i, f"{name!r} is not 3 numbers: {_short(v)}")
                rows.append([_float(x) for x in v])
            arr = np.array(rows, dtype=float)
        out[mask] = arr
        return out, mask

    def numbers(self, name: str, required: bool) -> np.ndarray:
        values = self.values(name)
        arr = None
        try:
            arr = np.array(values)
        except (ValueError, TypeError, OverflowError):
            pass
        if (
            arr is not None
            and arr.ndim == 1
            and arr.dtype.kind in "iuf"
            and not (self.has_bools and any(type(v) is bool for v in values))
        ):
            return arr.astype(float)
        out = np.empty(len(values))
        for i, v in enumerate(values):
            if v is None:
                if required:
                    raise self.fail(i, f"lacks the required field {name!r}")
                out[i] = np.nan
            elif type(v) in (int, float):
                out[i] = _float(v)
            else:
                raise self.fail(i, f"{name!r} is not a number: {_short(v)}")
        return out

    def strings(self, name: str, required: bool) -> list:
        values = self.values(name)
        if all(type(v) is str for v in values):
            return values
        for i, v in enumerate(values):
            if v is None and required:
                raise self.fail(i, f"lacks the required field {name!r}")
            if v is not None and type(v) is not str:
                raise self.fail(i, f"{name!r} is not a string: {_short(v)}")
        return values

    def booleans(self, name: str) -> np.ndarray:
        values = self.values(name)
        if not all(type(v) is bool for v in values):
            for i, v in enumerate(values):
                if v is None:
                    raise self.fail(i, f"lacks the required field {name!r}")
                if type(v) is not bool:
                    raise self.fail(i, f"{name!r} is not true or false: {_short(v)}")
        return np.array(values, dtype=bool)


def _float(x: int | float) -> float:
    """A JSON number as a float; an integer beyond the float range becomes +-inf, as
    the same number written with an exponent (``1e400``) does."""
    try:
        return float(x)
    except OverflowError:
        return math.inf if x > 0 else -math.inf


def _unit_rows(direction: np.ndarray) -> np.ndarray:
    """Each row scaled to unit length; a zero row stays zero (stop), NaN stays NaN.

    Rows are divided by their largest component first, so directions like
    ``[1e308, 1e308, 0]`` normalise instead of overflowing.
    """
    with np.errstate(invalid="ignore", over="ignore"):  # inf components: NaN, for the fit
        scale = np.max(np.abs(direction), axis=1)
        scaled = direction / np.where(scale > 0, scale, 1.0)[:, None]
        norm = np.sqrt(np.sum(scaled * scaled, axis=1))
        return scaled / np.where(norm > 0, norm, 1.0)[:, None]


def _short(value: object) -> str:
    text = json.dumps(value) if not isinstance(value, bytes) else repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


_STATE_COLUMNS = ("t_s", "vx", "vy", "vz", "x", "y", "z")
_COMMAND_COLUMNS = ("t_s", "dx", "dy", "dz", "speed_fraction", "mode")
_MODULE_COLUMNS = ("t_s", "module", "active", "mass_addition_kg", "thrust_n", "speed_factor")
_ATTRIBUTE_FIELDS = ("type_name", "mass_kg", "inertia_modifier", "max_velocity_mps")


def _empty(columns: tuple[str, ...]) -> pd.DataFrame:
    dtypes = {"mode": object, "module": object, "active": bool}
    return pd.DataFrame({c: pd.Series([], dtype=dtypes.get(c, float)) for c in columns})


def read_log(path: str | os.PathLike, *, strict: bool = False, skip_corrupt: bool = False) -> Log:
    """Read an ident log (SPEC section 4) into one set of tables per entity.

    Parameters
    ----------
    path : str or PathLike
        MCAP file with ident's JSON topics (``/ship/state``, ``/ship/command``,
        ``/ship/module``, ``/ship/attributes``). Other topics are listed in
        :attr:`Log.topics` and otherwise ignored; a file without ident topics (a ROS 2
        bag, say) gives a Log without entities (see :func:`require_topic`).
    strict, skip_corrupt : bool
        As for :func:`read_messages`.

    Returns
    -------
    Log
        Per-entity tables with times in float seconds from the file's first message.

    Raises
    ------
    LogReadError, CorruptLogError
        As for :func:`read_messages`.
    SchemaMismatchError
        An ident topic is not JSON-encoded, or one of its messages is not a JSON
        object, lacks a required field, or has a vector that is not 3 numbers; the
        message names the file, the topic, and the message (index within the topic,
        log time and sequence number).

    Notes
    -----
    Each topic's payloads are decoded in one ``json.loads`` call over the joined
    payloads; only when that fails (or does not give one object per message) is each
    message decoded alone, to name the bad one. Python's JSON reader accepts the
    non-standard ``NaN`` and ``Infinity``; they are kept as float nan / inf.
    """
    messages = read_messages(path, strict=strict, skip_corrupt=skip_corrupt)
    return _log_from_messages(messages)


def _log_from_messages(messages: Messages) -> Log:
    path = messages.path
    topics = topic_infos(messages)
    notes = list(messages.warnings)
    t0 = messages.log_time_ns[0] if len(messages) else np.uint64(0)
    t_all = (messages.log_time_ns - t0).astype(np.float64) / 1e9

    by_topic: dict[str, list[ChannelInfo]] = {}
    for info in messages.channels:
        by_topic.setdefault(info.topic, []).append(info)
    decoded: dict[str, _Topic] = {}
    for topic in (STATE_TOPIC, COMMAND_TOPIC, MODULE_TOPIC, ATTRIBUTES_TOPIC):
        infos = by_topic.get(topic)
        if not infos:
            continue
        for info in infos:
            if info.message_encoding != "json":
                raise SchemaMismatchError(
                    f"{path}: topic {topic} has message encoding "
                    f"{info.message_encoding!r}; ident logs use 'json'"
                )
            expected = SCHEMA_NAMES[topic]
            if info.schema_name not in (expected, ""):
                notes.append(
                    f"{path}: topic {topic} has schema {info.schema_name!r}, "
                    f"expected {expected!r}; read as {expected}"
                )
        ids = [info.id for info in infos]
        rows = np.flatnonzero(np.isin(messages.channel_id, ids))
        if len(rows):
            decoded[topic] = _Topic(path, topic, messages, rows)

    tables: dict[str, dict] = {}
    first_row: dict[str, int] = {}

    def groups_of(topic: _Topic) -> dict[str, np.ndarray]:
        groups = topic.groups()
        for name, rows in groups.items():
            row = int(topic.rows[rows[0]])
            if row < first_row.get(name, row + 1):
                first_row[name] = row
            tables.setdefault(name, {})
        return groups

    if STATE_TOPIC in decoded:
        d = decoded[STATE_TOPIC]
        groups = groups_of(d)
        vel, vmask = d.vectors("velocity", required=False)
        pos, pmask = d.vectors("position", required=False)
        neither = ~(vmask | pmask)
        if neither.any():
            raise d.fail(int(np.argmax(neither)), "has neither 'velocity' nor 'position'")
        t = t_all[d.rows]
        for name, rows in groups.items():
            tables[name]["states"] = pd.DataFrame(
                {
                    "t_s": t[rows],
                    "vx": vel[rows, 0],
                    "vy": vel[rows, 1],
                    "vz": vel[rows, 2],
                    "x": pos[rows, 0],
                    "y": pos[rows, 1],
                    "z": pos[rows, 2],
                }
            )
    if COMMAND_TOPIC in decoded:
        d = decoded[COMMAND_TOPIC]
        groups = groups_of(d)
        direction, _ = d.vectors("direction", required=True)
        fraction = d.numbers("speed_fraction", required=True)
        mode = np.array(d.strings("mode", required=False), dtype=object)
        unit = _unit_rows(direction)
        t = t_all[d.rows]
        for name, rows in groups.items():
            tables[name]["commands"] = pd.DataFrame(
                {
                    "t_s": t[rows],
                    "dx": unit[rows, 0],
                    "dy": unit[rows, 1],
                    "dz": unit[rows, 2],
                    "speed_fraction": fraction[rows],
                    "mode": pd.Series(mode[rows], dtype=object),
                }
            )
    if MODULE_TOPIC in decoded:
        d = decoded[MODULE_TOPIC]
        groups = groups_of(d)
        module = np.array(d.strings("module", required=True), dtype=object)
        active = d.booleans("active")
        mass = d.numbers("mass_addition_kg", required=True)
        thrust = d.numbers("thrust_n", required=True)
        factor = d.numbers("speed_factor", required=True)
        t = t_all[d.rows]
        for name, rows in groups.items():
            tables[name]["modules"] = pd.DataFrame(
                {
                    "t_s": t[rows],
                    "module": pd.Series(module[rows], dtype=object),
                    "active": active[rows],
                    "mass_addition_kg": mass[rows],
                    "thrust_n": thrust[rows],
                    "speed_factor": factor[rows],
                }
            )
    if ATTRIBUTES_TOPIC in decoded:
        d = decoded[ATTRIBUTES_TOPIC]
        groups = groups_of(d)
        for name, rows in groups.items():
            declared: dict = {}
            for i in rows.tolist():
                obj = d.objs[i]
                for key in _ATTRIBUTE_FIELDS:
                    value = obj.get(key)
                    if value is None:
                        continue
                    if key == "type_name":
                        if type(value) is not str:
                            raise d.fail(i, f"'type_name' is not a string: {_short(value)}")
                    elif type(value) not in (int, float):
                        raise d.fail(i, f"{key!r} is not a number: {_short(value)}")
                    else:
                        value = _float(value)
                    declared[key] = value
            tables[name]["attributes"] = declared

    entities = {}
    for name in sorted(tables, key=first_row.__getitem__):
        parts = tables[name]
        entities[name] = EntityLog(
            entity=name,
            states=parts.get("states", _empty(_STATE_COLUMNS)),
            commands=parts.get("commands", _empty(_COMMAND_COLUMNS)),
            modules=parts.get("modules", _empty(_MODULE_COLUMNS)),
            attributes=parts.get("attributes", {}),
        )
    return Log(
        path=path,
        t0_ns=int(t0),
        topics=topics,
        entities=entities,
        warnings=tuple(notes),
    )


def require_topic(log: Log | LogInfo, topic: str) -> TopicInfo:
    """The :class:`TopicInfo` of ``topic``; :class:`~ident.errors.TopicNotFoundError` if
    the log has no messages on it.

    Examples
    --------
    >>> require_topic(log, "/ship/state")  # doctest: +SKIP
    TopicInfo(topic='/ship/state', schema='ident.ShipState', messages=6000)
    """
    for info in log.topics:
        if info.topic == topic and info.messages > 0:
            return info
    listing = ", ".join(f"{t.topic} ({t.messages})" for t in log.topics) or "none"
    raise TopicNotFoundError(f"{log.path}: no {topic!r} topic (topics: {listing})")


def inspect(
    path: str | os.PathLike, *, strict: bool = False, skip_corrupt: bool = False
) -> LogInfo:
    """Summarise any MCAP file for ``ident info``: topics, counts, entities.

    Parameters
    ----------
    path : str or PathLike
        Any MCAP file. For an ident log the entities are listed too.
    strict, skip_corrupt : bool
        As for :func:`read_messages`.

    Returns
    -------
    LogInfo
        Topics with schema names and message counts; entities with the number of
        ``/ship/state`` samples and the first and last sample time (s from the file's
        first message). If the ident topics cannot be decoded, the entities are left
        out and the reason is the last of :attr:`LogInfo.warnings`.

    Raises
    ------
    LogReadError, CorruptLogError
        As for :func:`read_messages`.
    """
    messages = read_messages(path, strict=strict, skip_corrupt=skip_corrupt)
    try:
        log = _log_from_messages(messages)
    except SchemaMismatchError as exc:
        return LogInfo(
            path=messages.path,
            topics=topic_infos(messages),
            entities=(),
            warnings=(*messages.warnings, f"entities not listed: {exc}"),
        )
    entities = []
    for name, entity in log.entities.items():
        t = entity.states["t_s"].to_numpy()
        entities.append(
            EntityInfo(
                entity=name,
                samples=len(t),
                t_start_s=float(t[0]) if len(t) else None,
                t_end_s=float(t[-1]) if len(t) else None,
            )
        )
    return LogInfo(
        path=log.path, topics=log.topics, entities=tuple(entities), warnings=log.warnings
    )


# --------------------------------------------------------------------------- tables
def _read_any(path: str, suffix: str) -> pd.DataFrame:
    if suffix in (".parquet", ".pq"):
        return pd.read_parquet(path)
    if suffix in (".feather",):
        return pd.read_feather(path)
    if suffix in (".json", ".jsonl", ".ndjson"):
        return pd.read_json(path, lines=suffix != ".json")
    if suffix in (".xlsx", ".xls", ".xlsm", ".ods"):
        return pd.read_excel(path)
    if suffix in (".tsv", ".tab"):
        sep = "\t"
    elif suffix in (".txt", ".dat"):
        sep = r"\s+"
    else:
        sep = ","
    frame = pd.read_csv(path, sep=sep)
    # a table without a header row: its first row became the column names
    if len(frame.columns) and all(_is_number(c) for c in frame.columns):
        frame = pd.read_csv(path, sep=sep, header=None)
        frame.columns = [str(c) for c in frame.columns]
    return frame


def _is_number(text: object) -> bool:
    try:
        float(str(text))
    except ValueError:
        return False
    return True


def read_table(path: str | os.PathLike, *, time: str, input: str, output: str) -> pd.DataFrame:
    """Read a generic input/output table (SPEC section 4, last paragraph).

    Parameters
    ----------
    path : str or PathLike
        CSV (or TSV; whitespace-separated ``.txt`` / ``.dat``; ``.json``,
        ``.parquet``, ``.feather``, Excel, by extension). A file without a header row
        has columns named ``"0"``, ``"1"``, ...
    time : str
        Name of the time column, s.
    input : str
        Name of the input column u (any unit).
    output : str
        Name of the output column y (any unit).

    Returns
    -------
    pandas.DataFrame
        Columns ``t_s``, ``u``, ``y`` (float), in file order. Rows with NaN are kept
        (the fit stage reports them).

    Raises
    ------
    LogReadError
        The file is missing, empty or cannot be parsed.
    TopicNotFoundError
        A named column is absent (the message lists the columns there are).
    SchemaMismatchError
        A named column holds something that is not a number (row and value named).
    """
    path = os.fspath(path)
    p = Path(path)
    if not p.exists():
        raise LogReadError(f"{path}: no such file")
    if p.is_dir():
        raise LogReadError(f"{path}: is a directory, not a file")
    if p.stat().st_size == 0:
        raise LogReadError(f"{path}: empty file")
    try:
        frame = _read_any(path, p.suffix.lower())
    except pd.errors.EmptyDataError as exc:
        raise LogReadError(f"{path}: empty file (no columns)") from exc
    except ImportError as exc:
        raise LogReadError(f"{path}: cannot read {p.suffix} files ({exc})") from exc
    except (OSError, ValueError, pd.errors.ParserError, UnicodeDecodeError) as exc:
        reason = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise LogReadError(f"{path}: cannot parse as a table ({reason})") from exc
    except Exception as exc:  # pandas' readers raise many things; none may escape raw
        raise LogReadError(
            f"{path}: cannot parse as a table ({type(exc).__name__}: {exc})"
        ) from exc
    frame.columns = [str(c).strip() for c in frame.columns]
    out = {}
    for role, name, key in (("time", time, "t_s"), ("input", input, "u"), ("output", output, "y")):
        if name not in frame.columns:
            listing = ", ".join(repr(c) for c in frame.columns)
            raise TopicNotFoundError(f"{path}: no {role} column {name!r} (columns: {listing})")
        column = frame[name]
        values = pd.to_numeric(column, errors="coerce")
        bad = values.isna() & column.notna()
        if bad.any():
            i = int(np.argmax(bad.to_numpy()))
            raise SchemaMismatchError(
                f"{path}: column {name!r}, data row {i + 1}: {column.iloc[i]!r} is not a number"
            )
        out[key] = values.to_numpy(dtype=float)
    if not len(frame):
        raise LogReadError(f"{path}: no data rows")
    return pd.DataFrame(out)
