"""Decode one batch of ident payloads (a JSON array text) into numpy columns.

The compiled step of :func:`ident.read.read_log`'s streaming path
(:mod:`ident.columns`): msgspec decodes the batch into typed structs in one call
(strict about types; unknown fields skipped) and the structs' fields become arrays.
:func:`decode_batch` is a pure function of the text, so it runs in this process or,
for ``--jobs N`` (:func:`ident.parallel.read_log`), in a worker process while the
reader walks on; its result (:class:`Batch`) pickles as a few arrays.

Anything the strict decoder refuses -- a payload that is not such an object, the
non-standard ``NaN`` / ``Infinity``, a number beyond the float range, a missing
required field -- raises :class:`Fallback`, and the general path reads the file.
"""

from __future__ import annotations

import itertools
import operator
from dataclasses import dataclass, field
from typing import Annotated

import msgspec
import numpy as np

from ident.logdata import _ATTRIBUTE_FIELDS
from ident.logformat import ATTRIBUTES_TOPIC, COMMAND_TOPIC, MODULE_TOPIC, STATE_TOPIC

__all__ = ["Batch", "Fallback", "TOPICS", "build_text", "decode_batch", "decode_pieces"]


class Fallback(Exception):
    """The file needs the general reader (internal; never reaches a user)."""


_NAN3 = (float("nan"),) * 3
_ENTITY = operator.attrgetter("entity")
_VELOCITY = operator.attrgetter("velocity")
_POSITION = operator.attrgetter("position")
_VELOCITY_POSITION = operator.attrgetter("velocity", "position")
_TICK = operator.attrgetter("tick")


# the four topics as msgspec structs: absent or null optional fields are None;
# gc=False: a struct of scalars holds no references the collector must follow
class _State(msgspec.Struct, gc=False):
    entity: str | int
    velocity: tuple[float, float, float] | None = None
    position: tuple[float, float, float] | None = None
    tick: Annotated[int, msgspec.Meta(ge=0, le=1 << 53)] | None = None


class _Command(msgspec.Struct, gc=False):
    entity: str | int
    direction: tuple[float, float, float] | None = None
    speed_fraction: float | None = None
    mode: str | None = None


class _Module(msgspec.Struct, gc=False):
    entity: str | int
    module: str | None = None
    active: bool | None = None
    mass_addition_kg: float | None = None
    thrust_n: float | None = None
    speed_factor: float | None = None


class _Attributes(msgspec.Struct, gc=False):
    entity: str | int
    type_name: str | None = None
    mass_kg: float | None = None
    inertia_modifier: float | None = None
    max_velocity_mps: float | None = None


_DECODERS = {
    STATE_TOPIC: msgspec.json.Decoder(list[_State]),
    COMMAND_TOPIC: msgspec.json.Decoder(list[_Command]),
    MODULE_TOPIC: msgspec.json.Decoder(list[_Module]),
    ATTRIBUTES_TOPIC: msgspec.json.Decoder(list[_Attributes]),
}
#: the topics :func:`decode_batch` reads
TOPICS = tuple(_DECODERS)


@dataclass(slots=True, eq=False)
class Batch:
    """A decoded batch: each message's entity as a code into ``keys`` (the distinct
    ``entity`` values as decoded, str or int, in order of first appearance), and the
    topic's fields (see :func:`decode_batch`)."""

    keys: list
    codes: np.ndarray
    fields: dict[str, np.ndarray]
    declared: list[dict] = field(default_factory=list)


def decode_batch(topic: str, text, n: int, rows: np.ndarray | None = None) -> Batch:
    """Decode ``text``, a JSON array of ``n`` payloads of ``topic``.

    Parameters
    ----------
    topic : str
        One of :data:`TOPICS`.
    text : bytes-like
        The payloads as one JSON array.
    n : int
        How many payloads it holds.
    rows : ndarray, optional
        ``/ship/state`` only: the (n, 7) float64 array to write the rows into
        (:meth:`ident.staterows.StateRows.reserve`); a new one by default.

    Returns
    -------
    Batch
        ``/ship/state``: ``rows`` (n, 7) float64 with column 0 left for the caller
        (the log time) and ``vx vy vz x y z`` (m/s, m; NaN where a vector is
        absent), and ``tick`` (float, NaN where absent) only where some message has
        one. ``/ship/command``: ``direction`` (n, 3), ``speed_fraction``, ``mode``
        (object). ``/ship/module``: ``module`` (object), ``active`` (bool),
        ``mass_addition_kg``, ``thrust_n``, ``speed_factor``. ``/ship/attributes``:
        ``declared``, one dict of the declared fields per message.

    Raises
    ------
    Fallback
        The batch needs the general reader.
    """
    try:
        objs = _DECODERS[topic].decode(text)
    except msgspec.MsgspecError as exc:
        raise Fallback(f"{topic}: {exc}") from None
    if len(objs) != n:
        raise Fallback(f"{topic}: payloads do not decode one object each")
    codes, keys = _entity_codes(objs, n)
    fields: dict[str, np.ndarray] = {}
    declared: list[dict] = []
    if topic == STATE_TOPIC:
        # one row per state as its table holds it: column 0 for the time, then
        # vx vy vz, x y z
        if rows is None:
            rows = np.empty((n, 7))
        fields["rows"] = rows
        # mostly every state has both vectors and none has a tick (the first one tells)
        if n and objs[0].tick is None and _packed_vectors(objs, n, rows, with_tick=True):
            return Batch(keys, codes, fields, declared)
        if not _packed_vectors(objs, n, rows, with_tick=False):  # a None among them
            velocity = list(map(_VELOCITY, objs))
            position = list(map(_POSITION, objs))
            if any(v is None and p is None for v, p in zip(velocity, position, strict=True)):
                raise Fallback("a state has neither velocity nor position")
            rows[:, 1:4] = _vectors([_NAN3 if v is None else v for v in velocity], n)
            rows[:, 4:7] = _vectors([_NAN3 if p is None else p for p in position], n)
        # the optional tick (format 1.1), kept only where some message has one
        ticks = list(map(_TICK, objs))
        if ticks.count(None) != n:
            fields["tick"] = np.array([np.nan if k is None else k for k in ticks], float)
    elif topic == COMMAND_TOPIC:
        direction = [o.direction for o in objs]
        fraction = [o.speed_fraction for o in objs]
        if direction.count(None) or fraction.count(None):
            raise Fallback("a command lacks a required field")
        fields["direction"] = _vectors(direction, n)
        fields["speed_fraction"] = np.array(fraction, dtype=float)
        fields["mode"] = np.array([o.mode for o in objs], dtype=object)
    elif topic == MODULE_TOPIC:
        values = {
            name: [getattr(o, name) for o in objs]
            for name in ("module", "active", "mass_addition_kg", "thrust_n", "speed_factor")
        }
        if any(v.count(None) for v in values.values()):
            raise Fallback("a module event lacks a required field")
        fields["module"] = np.array(values.pop("module"), dtype=object)
        fields["active"] = np.array(values.pop("active"), dtype=bool)
        for name, v in values.items():
            fields[name] = np.array(v, dtype=float)
    else:
        for o in objs:
            declared.append(
                {k: getattr(o, k) for k in _ATTRIBUTE_FIELDS if getattr(o, k) is not None}
            )
    return Batch(keys, codes, fields, declared)


def _entity_codes(objs: list, n: int) -> tuple[np.ndarray, list]:
    """Each message's entity as a code (int32) into the distinct ``entity`` values in
    order of first appearance, and those values. One dict lookup per message: each
    value is first mapped to the index of the first message with it (``setdefault``
    with a counter), and those indices (ascending) are then renumbered 0, 1, ..."""
    first_of: dict = {}
    first = np.fromiter(
        map(first_of.setdefault, map(_ENTITY, objs), itertools.count()), np.int64, count=n
    )
    renumber = np.zeros(n, np.int32)
    renumber[np.fromiter(first_of.values(), np.int64, count=len(first_of))] = np.arange(
        len(first_of), dtype=np.int32
    )
    return renumber[first], list(first_of)


_SPACE, _OPEN, _COMMA, _CLOSE = b" [,]"
#: between the payloads of adjacent message records: the record header (opcode and
#: length, 9 bytes) and the message's fixed fields (22 bytes)
_HEADER = 9 + 22
#: what such a gap becomes: spaces, and the comma before the next payload
_HEADER_GAP = np.frombuffer(b" " * (_HEADER - 1) + b",", np.uint8)


def _joined(raw: np.ndarray, starts: np.ndarray, ends: np.ndarray, out: np.ndarray) -> None:
    """Write the payloads ``raw[starts[i]:ends[i]]`` (in order, not overlapping, each
    with at least one byte before it) into ``out`` (``ends[-1] - starts[0] + 1``
    bytes) as JSON array elements, without a Python step per payload: the span from
    the first to the last is copied once, everything between payloads becomes
    spaces, and the byte before each payload a comma; ``out[0]`` is left for the
    caller (``[`` or ``,``). The same text as ``b",".join(payloads)`` up to
    whitespace between the elements, which JSON ignores."""
    lo, hi = int(starts[0]) - 1, int(ends[-1])
    out[1:] = raw[lo + 1 : hi]
    gap_starts = ends[:-1] - lo
    gap_lengths = starts[1:] - ends[:-1]
    if not len(gap_lengths):
        return
    # mostly the header of the next message record: each such gap is a row of a
    # (len - 30, 31) view of ``out`` (overlapping rows, one per byte), written whole
    header = gap_lengths == _HEADER
    if header.any():
        rows = np.lib.stride_tricks.as_strided(out, (len(out) - _HEADER + 1, _HEADER), (1, 1))
        if header.all():
            rows[gap_starts] = _HEADER_GAP
            return
        rows[gap_starts[header]] = _HEADER_GAP
    gap_starts, gap_lengths = gap_starts[~header], gap_lengths[~header]
    # every byte of the other gaps: each gap's start repeated, plus a ramp
    total = int(gap_lengths.sum())
    first = np.repeat(gap_starts - np.cumsum(gap_lengths) + gap_lengths, gap_lengths)
    out[first + np.arange(total)] = _SPACE
    out[gap_starts + gap_lengths - 1] = _COMMA


def build_text(pieces: list[tuple], out: np.ndarray) -> None:
    """Write queued payloads into ``out`` (uint8, exactly their size) as one JSON
    array: each piece is (bytes as uint8, payload starts, payload ends), joined by
    :func:`_joined`, or (a bytes object of payloads already joined by commas,)."""
    at = 0
    for piece in pieces:
        if len(piece) == 3:
            raw, s, e = piece
            stop = at + int(e[-1] - s[0]) + 1
            _joined(raw, s, e, out[at:stop])
        else:
            stop = at + len(piece[0]) + 1
            out[at + 1 : stop] = np.frombuffer(piece[0], np.uint8)
        out[at] = _COMMA if at else _OPEN
        at = stop
    out[at] = _CLOSE


_SCRATCH = bytearray()  # a worker's text buffer, reused


def decode_pieces(
    topic: str, pieces: list[tuple], size: int, n: int, log_time: np.ndarray, position
) -> Batch:
    """:func:`build_text` and :func:`decode_batch` in a worker process; the states
    come back sorted by entity (fields ``rows``, with the log time's bits in column
    0, file order kept within an entity; ``ends``, where each key's rows end;
    ``tick`` or None; ``earliest`` and ``first``: per key, its earliest log time and
    the file position of the first row with it), the other topics with
    ``log_time_back``."""
    global _SCRATCH
    if len(_SCRATCH) < size:
        _SCRATCH = bytearray(max(size, 2 * len(_SCRATCH)))
    text = memoryview(_SCRATCH)[:size]
    build_text(pieces, np.frombuffer(text, np.uint8))
    batch = decode_batch(topic, text, n)
    del text
    if topic != STATE_TOPIC:
        batch.fields["log_time_back"] = log_time
        return batch
    rows = batch.fields.pop("rows")
    tick = batch.fields.pop("tick", None)
    rows.view(np.uint64)[:, 0] = log_time
    order = np.argsort(batch.codes, kind="stable")
    counts = np.bincount(batch.codes, minlength=len(batch.keys))
    ends = np.cumsum(counts)
    starts = ends - counts
    rows, position = rows.take(order, axis=0), position[order]
    times = rows.view(np.uint64)[:, 0]
    earliest = np.minimum.reduceat(times, starts)
    at = np.flatnonzero(times == np.repeat(earliest, counts))
    at = at[np.searchsorted(at, starts)]
    batch.fields = {
        "rows": rows,
        "ends": ends,
        "tick": None if tick is None else tick[order],
        "earliest": earliest,
        "first": position[at],
    }
    batch.codes = np.empty(0, np.int32)
    return batch


_VECTORS_TICK = operator.attrgetter("velocity", "position", "tick")
_PACKER = msgspec.msgpack.Encoder()
#: a packed float: its type byte (0xcb) and the big-endian value
_PACKED_FLOAT = np.dtype([("code", "u1"), ("value", ">f8")])
_ARRAY_OF_3, _NIL = 0x93, 0xC0


def _packed_vectors(objs: list, n: int, rows: np.ndarray, with_tick: bool) -> bool:
    """Write every state's velocity and position into ``rows[:, 1:7]``, or return
    False (nothing written) where some state lacks one -- or, ``with_tick``, has a
    tick.

    Each state's (velocity, position) -- or (velocity, position, tick) -- is packed
    by msgspec's msgpack encoder (C, no Python step per float) and the floats are
    read back from its output by one strided numpy copy. Every vector is 3 Python
    floats (the decoder's type), each packed as a float64 (9 bytes), so a state
    with both vectors (and a tick of None: 1 byte) packs to 57 (58) bytes: where
    the output has that size for every state and each state's vectors and tick
    are where they must be (checked; a state before them that is not so would
    move them), the floats are those of every state. The same floats as
    ``np.fromiter`` over the tuples gives, in fewer instructions (valgrind, per
    state: the whole decode 8.1 k instead of 9.4 k).
    """
    packed = _PACKER.encode(list(map(_VECTORS_TICK if with_tick else _VELOCITY_POSITION, objs)))
    size = 58 if with_tick else 57  # one state's bytes
    head = 1 if n < 16 else 3 if n < 1 << 16 else 5  # the list's header
    if len(packed) != head + size * n:
        return False
    states = np.frombuffer(packed, np.uint8, offset=head).reshape(n, size)
    if not (
        (states[:, 0] == _ARRAY_OF_3 - 1 + with_tick).all()
        and (states[:, 1] == _ARRAY_OF_3).all()
        and (states[:, 29] == _ARRAY_OF_3).all()
        and (not with_tick or (states[:, 57] == _NIL).all())
    ):
        return False
    velocity = states[:, 2:29].view(_PACKED_FLOAT)
    position = states[:, 30:57].view(_PACKED_FLOAT)
    if not ((velocity["code"] == 0xCB).all() and (position["code"] == 0xCB).all()):
        return False  # not float64s (cannot happen; checked anyway)
    rows[:, 1:4] = velocity["value"]
    rows[:, 4:7] = position["value"]
    return True


def _vectors(rows, n: int) -> np.ndarray:
    """n 3-tuples of floats as an (n, 3) float array."""
    return np.fromiter(itertools.chain.from_iterable(rows), dtype=float, count=3 * n).reshape(n, 3)
