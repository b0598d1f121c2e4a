"""MCAP records: the byte layout, the parsers of single records, chunk decompression.

The lowest level of the reader (docs/log-format.md): what one MCAP record looks like (a
1-byte opcode, a uint64 body length and a body), how a Schema, Channel, Chunk or
Message record is parsed with every length checked against the bytes that are really
there, how a chunk's records are decompressed in bounded pieces, how the footer and the
summary section (chunk indexes, channels, schemas) are parsed, and the columnar
results (:class:`ChannelInfo`, :class:`Messages`). The walk over a whole file is in
:mod:`ident.mcapfile`; ident logs are assembled in :mod:`ident.read`.
"""

from __future__ import annotations

import mmap
import os
import struct
import threading
import zlib
from dataclasses import dataclass, field

import lz4.frame
import numpy as np
import zstandard
from mcap.opcode import Opcode

from ident.errors import CorruptLogError, LogReadError, open_error

__all__ = ["MAGIC", "ChannelInfo", "Messages", "TopicInfo", "topic_infos", "topic_infos_of"]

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


def topic_infos(messages: Messages) -> tuple[TopicInfo, ...]:
    """Per-topic schema names and message counts, in order of first channel definition.

    Several channels with one topic are counted together; a schemaless channel has
    schema ``""``.
    """
    counts = np.bincount(messages.channel_id, minlength=65536) if len(messages) else None
    per_channel = {
        info.id: int(counts[info.id]) if counts is not None else 0 for info in messages.channels
    }
    return topic_infos_of(messages.channels, per_channel)


def topic_infos_of(
    channels: tuple[ChannelInfo, ...], counts: dict[int, int]
) -> tuple[TopicInfo, ...]:
    """As :func:`topic_infos`, from a channel table and message counts per channel id."""
    by_topic: dict[str, list] = {}
    for info in channels:
        n = counts.get(info.id, 0)
        entry = by_topic.setdefault(info.topic, [[], 0])
        if info.schema_name not in entry[0]:
            entry[0].append(info.schema_name)
        entry[1] += n
    return tuple(
        TopicInfo(topic, ", ".join(schemas), n) for topic, (schemas, n) in by_topic.items()
    )


# --------------------------------------------------------------------------- records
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
    bodies: list[int] | np.ndarray
    data: list[bytes] | None  # None: sliced from ``ends`` when first asked for
    offsets: list[int] | int  # per message (top level) or the chunk's offset
    ends: np.ndarray | None = None  # where each message record ends (int64), if known

    def payloads(self) -> list[bytes]:
        """The payloads, one bytes object per message."""
        if self.data is None:
            buf, ends = self.buffer, self.ends
            starts = np.asarray(self.bodies, np.int64) + _MESSAGE_HEAD_SIZE
            self.data = [buf[p:e] for p, e in zip(starts.tolist(), ends.tolist(), strict=True)]
        return self.data

    def payload_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """(start, end) of each payload in :attr:`buffer`, int64 arrays."""
        starts = np.asarray(self.bodies, np.int64) + _MESSAGE_HEAD_SIZE
        if self.ends is not None:
            return starts, self.ends
        lengths = np.fromiter(map(len, self.data), np.int64, count=len(self.data))
        return starts, starts + lengths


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


def _walk_chunk_indexed(
    data: bytes, schemas: dict, channels: dict, offsets: np.ndarray
) -> tuple[list[int] | np.ndarray, list[bytes] | None, np.ndarray | None, str | None]:
    """:func:`_walk_chunk` with the message offsets of the chunk's message indexes.

    The listed offsets are checked, not trusted: every one must start a message
    record (opcode, length >= 22), and the message records together with the other
    records between them (schemas, channels, walked one by one as
    :func:`_walk_chunk` walks them) must tile the chunk exactly. Then the records are
    the ones a full walk finds, in the same order, and the message bodies and record
    ends are returned without a Python step per record (payloads None: the caller
    slices them if it needs them); otherwise (a broken or incomplete index, a damaged
    chunk) the full walk decides, with its error messages. Returns (message body
    offsets, payloads or None, record ends or None, error).
    """
    n = len(data)
    starts = np.sort(offsets, kind="stable")  # sorted runs, one per channel's index
    if len(starts) > 1:
        repeated = starts[1:] == starts[:-1]
        if repeated.any():
            starts = starts[np.concatenate(([True], ~repeated))]
    if not len(starts) or int(starts[-1]) > n - 9 - _MESSAGE_HEAD_SIZE:
        return _full_walk(data, schemas, channels)
    starts = starts.astype(np.int64)
    raw = np.frombuffer(data, np.uint8)
    lengths = _unaligned(data, "<u8", 1)[starts]
    if (raw[starts] != _MESSAGE).any() or (lengths < _MESSAGE_HEAD_SIZE).any():
        return _full_walk(data, schemas, channels)
    if (lengths > np.uint64(n)).any():
        return _full_walk(data, schemas, channels)
    ends = starts + 9 + lengths.astype(np.int64)
    if int(ends[-1]) > n:
        return _full_walk(data, schemas, channels)
    gaps = np.flatnonzero(ends[:-1] != starts[1:])
    # the stretches that are not message records: before the first, between, after
    stretches = [(0, int(starts[0]))]
    stretches += [(int(ends[i]), int(starts[i + 1])) for i in gaps.tolist()]
    stretches.append((int(ends[-1]), n))
    found_schemas: dict = {}
    found_channels: dict = {}
    for a, b in stretches:
        if a == b:
            continue
        if a > b:  # records overlap: the index is wrong
            return _full_walk(data, schemas, channels)
        consumed, bodies, _, error = _walk_chunk(data[a:b], found_schemas, found_channels)
        if error is not None or bodies or consumed != b - a:
            return _full_walk(data, schemas, channels)
    for sid, value in found_schemas.items():
        schemas.setdefault(sid, value)
    for cid, value in found_channels.items():
        channels.setdefault(cid, value)
    return starts + 9, None, ends, None


def _full_walk(data: bytes, schemas: dict, channels: dict) -> tuple:
    _, bodies, payloads, error = _walk_chunk(data, schemas, channels)
    return bodies, payloads, None, error


def _indexed_offsets(buf: bytes, size: int, pos: int) -> np.ndarray | None:
    """Message offsets listed by the message index records right after a chunk.

    Only a hint for :func:`_walk_chunk_indexed`, which checks it against the
    chunk's records; None where there are none (or they look broken).
    """
    found = []
    while pos + 15 <= size and buf[pos] == _MESSAGE_INDEX:
        (length,) = _U64(buf, pos + 1)
        if length < 6 or length > size - pos - 9:
            break
        (nbytes,) = _U32(buf, pos + 11)
        n = min(nbytes, length - 6) // 16
        if n:
            pairs = np.frombuffer(buf, "<u8", count=2 * n, offset=pos + 15)
            found.append(pairs[1::2])
        pos += 9 + length
    if not found:
        return None
    return np.concatenate(found)


# --------------------------------------------------------------------------- the summary
def _parse_footer(buf: bytes, size: int) -> tuple[int, int, int, int] | None:
    """The footer record, if the file ends with one and the magic.

    Returns ``(offset of the footer record, summary start, summary offset start,
    summary crc)``, or None.
    """
    at = size - 8 - _FOOTER_SIZE
    if at < 8 or buf[size - 8 :] != MAGIC:
        return None
    op, length = _RECORD_HEADER.unpack_from(buf, at)
    if op != _FOOTER or length != _FOOTER_BODY.size:
        return None
    return (at, *_FOOTER_BODY.unpack_from(buf, at + 9))


def _parse_chunk_index(buf: bytes, body: int, end: int) -> tuple[int, set[int]]:
    """A Chunk Index record: the chunk's offset and the channel ids it holds.

    Raises :class:`_Bad` where the record is too short for what it declares.
    """
    if body + 36 > end:
        raise _Bad("short")
    (offset,) = _U64(buf, body + 16)
    (n,) = _U32(buf, body + 32)
    p, stop = body + 36, body + 36 + n
    if stop > end:
        raise _Bad("short")
    ids: set[int] = set()
    while p + 10 <= stop:
        ids.add(_U16(buf, p)[0])
        p += 10
    return offset, ids


def _parse_summary(buf: bytes, footer: tuple[int, int, int, int] | None) -> tuple:
    """The chunk indexes, channels and schemas of the summary section, in file order.

    Returns ``(chunk_indexes, channels, schemas)``: lists of ``(offset, channel ids)``,
    ``(channel id, (topic, encoding, schema id))`` and ``(schema id, (name,
    encoding))``. The summary only helps name things and resync: a broken chunk index
    is passed over, and the walk stops (keeping what it found) at the first record
    that runs past the summary or does not parse.
    """
    indexes: list[tuple[int, set[int]]] = []
    channels: list[tuple[int, tuple[str, str, int]]] = []
    schemas: list[tuple[int, tuple[str, str]]] = []
    if footer is None or not (8 <= footer[1] < footer[0]):
        return indexes, channels, schemas
    head = _RECORD_HEADER.unpack_from
    pos, limit = footer[1], footer[0]
    while pos + 9 <= limit:
        op, length = head(buf, pos)
        body = pos + 9
        if length > limit - body:
            break
        end = body + length
        try:
            if op == _CHUNK_INDEX:
                try:
                    indexes.append(_parse_chunk_index(buf, body, end))
                except _Bad:
                    pass
            elif op == _CHANNEL:
                cid, sid, topic, encoding = _parse_channel(buf, body, end)
                channels.append((cid, (topic, encoding, sid)))
            elif op == _SCHEMA:
                sid, name, encoding = _parse_schema(buf, body, end)
                schemas.append((sid, (name, encoding)))
        except _Bad:
            break
        pos = end
    return indexes, channels, schemas


def _load(path: str | os.PathLike, spans=None) -> bytes | mmap.mmap:
    """The file's bytes: memory-mapped (the OS pages it in and out), or read for an
    empty file or one that cannot be mapped (a pipe). A URL (``s3://...``) is read
    through fsspec (:func:`ident.storage.load_url`); ``spans``: only those byte
    ranges of a URL are needed (a local file is mapped whole: only what is read is
    paged in)."""
    if isinstance(path, str) and "://" in path:
        from ident.storage import is_url, load_url

        if is_url(path):
            return load_url(path, spans)
    try:
        with open(path, "rb") as f:
            try:
                return mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ)
            except (ValueError, OSError):  # empty, or not a regular file
                return f.read()
    except OSError as exc:
        known = open_error(path, exc)
        raise known or LogReadError(f"{path}: cannot read ({exc.strerror or exc})") from exc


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


def _unaligned(buffer, dtype: str, offset: int = 0) -> np.ndarray:
    """A view of ``buffer`` whose element i is the ``dtype`` value (little-endian
    integer) at byte ``offset + i``: gathering it at a list of offsets reads each value
    in one piece (not one index per byte)."""
    size = np.dtype(dtype).itemsize
    n = max(len(buffer) - offset - size + 1, 0)
    if not n:
        return np.empty(0, dtype)
    return np.ndarray((n,), dtype, buffer=buffer, offset=offset, strides=(1,))


def _channels_and_times(buffer: bytes, bodies: list[int] | np.ndarray) -> tuple:
    """(channel_id uint16, log_time uint64) at each body offset: :func:`_heads` for
    the two fields a reader of the ident topics needs (bytes 0-1 and 6-13)."""
    at = np.asarray(bodies, np.int64)
    return _unaligned(buffer, "<u2")[at], _unaligned(buffer, "<u8", 6)[at]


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
    if not partial:
        # the common case in one call, no copies: a sound chunk that inflates to exactly
        # its declared size; anything else is decided by the bounded streaming path
        whole = _inflate_whole(compression, raw, usize)
        if whole is not None:
            return whole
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


_LOCAL = threading.local()


def _zstd() -> zstandard.ZstdDecompressor:
    """This thread's zstd decompression context (~20 us to make one; not thread-safe)."""
    dctx = getattr(_LOCAL, "zstd", None)
    if dctx is None:
        dctx = _LOCAL.zstd = zstandard.ZstdDecompressor()
    return dctx


def _inflate_whole(compression: str, raw: bytes, usize: int) -> bytes | None:
    """The chunk's records in one decompression call, or None where that does not give
    exactly ``usize`` bytes without error (several frames, a lying header, damage)."""
    try:
        if compression == "zstd":
            if zstandard.get_frame_parameters(raw).content_size != usize:
                return None  # unknown (a streamed frame) or not what the chunk says
            dec = _zstd().decompressobj()
        else:
            if lz4.frame.get_frame_info(raw)["content_size"] != usize:
                return None
            dec = lz4.frame.LZ4FrameDecompressor()
        out = dec.decompress(raw)  # at most usize bytes: the frame declares its size
        if not dec.eof or dec.unused_data:
            return None  # more frames or trailing bytes
    except (zstandard.ZstdError, RuntimeError, ValueError, MemoryError, KeyError):
        return None
    return out if len(out) == usize else None


def _inflate_and_crc(compression: str, raw: bytes, usize: int, crc: int) -> tuple[bytes, int]:
    """:func:`_inflate` of a whole chunk and the CRC-32 of what it gave (0 unless the
    chunk stores one)."""
    data = _inflate(compression, raw, usize, partial=False)
    return data, zlib.crc32(data) if crc != 0 else 0
