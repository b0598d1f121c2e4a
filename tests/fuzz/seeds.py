"""Sample logs for fuzzing (the seed corpus), and helpers to find and mutate MCAP records.

Nothing binary is committed: every seed is written here, from :class:`ident.write.LogWriter`
(ident's own writer) and from the mcap library's ``Writer`` with other options
(unchunked, no CRCs, no indexes), so that mutations reach past the chunk CRC into the
JSON decoder and the fit. Used by ``tests/test_fuzz.py`` (hypothesis) and
``tests/fuzz/fuzz_ident.py`` (atheris).

Each seed is small (a few kB) and identifiable: ``ident fit`` on it succeeds, so a
mutation that leaves it readable runs the whole pipeline.
"""

from __future__ import annotations

import io
import json
import math
import struct
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path

from mcap.writer import CompressionType, IndexType, Writer

from ident.logformat import (
    ATTRIBUTES_TOPIC,
    COMMAND_TOPIC,
    MODULE_TOPIC,
    SCHEMA_NAMES,
    STATE_TOPIC,
    schema_bytes,
)
from ident.write import LogWriter

__all__ = [
    "SEEDS",
    "Record",
    "flight",
    "records",
    "seed_bytes",
    "write_corpus",
    "write_raw",
]

MAGIC = b"\x89MCAP0\r\n"

#: one message of a log: (topic, log_time_ns, payload) with payload a dict (JSON-encoded
#: by the writer) or raw bytes (written as they are)
Message = tuple[str, int, "dict | bytes"]


# --------------------------------------------------------------------------- flights
def flight(
    entity: str = "rifter-1",
    *,
    tau_s: float = 2.29,
    vmax_mps: float = 441.0,
    rate_hz: float = 1.0,
    duration_s: float = 24.0,
    start_ns: int = 1_000_000_000,
    velocity: bool = True,
    position: bool = False,
    commands: bool = True,
    module_at_s: float | None = None,
    stop_s: float = 12.3,
    declare: bool = True,
) -> list[Message]:
    """A noise-free first-order flight on 1 s server ticks: full speed along x issued at
    1.3 s, stop issued at ``stop_s``; each command acts from the next whole second.

    With ``module_at_s`` a 1MN afterburner (0.5e6 kg, 1.5e6 N, g = 1.35) is switched on
    then, acting from the next whole second (VMAX and tau of the heavier ship after it).
    States every ``1 / rate_hz`` s, from the exact solution.
    """
    out: list[Message] = []
    ns = lambda t: start_ns + round(t * 1e9)  # noqa: E731
    if declare:
        out.append(
            (
                ATTRIBUTES_TOPIC,
                ns(0),
                {
                    "entity": entity,
                    "type_name": "Rifter",
                    "mass_kg": 1067000.0,
                    "inertia_modifier": 2.15,
                    "max_velocity_mps": vmax_mps,
                },
            )
        )
    mass_kg, inertia, m_mod, thrust, g = 1067000.0, tau_s * 1e6 / 1067000.0, 5e5, 1.5e6, 1.35
    steps = [
        (1.3, 2.0, 1.0, (1.0, 0.0, 0.0)),
        (stop_s, float(math.ceil(stop_s)), 0.0, (0.0, 0.0, 0.0)),
    ]
    if commands:
        for t_issue, _, fraction, direction in steps:
            out.append(
                (
                    COMMAND_TOPIC,
                    ns(t_issue),
                    {
                        "entity": entity,
                        "direction": list(direction),
                        "speed_fraction": fraction,
                        "mode": "goto" if fraction else "stop",
                    },
                )
            )
    if module_at_s is not None:
        out.append(
            (
                MODULE_TOPIC,
                ns(module_at_s),
                {
                    "entity": entity,
                    "module": "1MN Afterburner II",
                    "active": True,
                    "mass_addition_kg": 5e5,
                    "thrust_n": 1.5e6,
                    "speed_factor": 1.35,
                },
            )
        )
    n = int(round(duration_s * rate_hz)) + 1
    v = x = 0.0
    dt = 1.0 / rate_hz
    for i in range(n):
        t = i * dt
        msg: dict = {"entity": entity}
        if velocity:
            msg["velocity"] = [v, 0.0, 0.0]
        if position:
            msg["position"] = [x, 0.0, 0.0]
        out.append((STATE_TOPIC, ns(t), msg))
        # advance one sample with the command in force (tick boundaries on whole seconds)
        u, tau, vmax = 0.0, tau_s, vmax_mps
        if module_at_s is not None and t >= math.ceil(module_at_s):
            tau = inertia * (mass_kg + m_mod) / 1e6
            vmax = vmax_mps * (1 + g * thrust / (mass_kg + m_mod))
        for _, t_act, fraction, direction in steps:
            if t >= t_act:
                u = fraction * vmax * direction[0]
        k = math.exp(-dt / tau)
        x += u * dt - (u - v) * (1 - k) * tau
        v = u - (u - v) * k
    return out


def interleave(*flights: Iterable[Message]) -> list[Message]:
    """Messages of several flights merged in log-time order (stable)."""
    return sorted((m for f in flights for m in f), key=lambda m: m[1])


# --------------------------------------------------------------------------- writers
def write_ident(
    messages: Iterable[Message], *, compression: str = "zstd", chunk_size=1024
) -> bytes:
    """Bytes of a log written by ident's LogWriter (payloads must be dicts)."""
    buf = io.BytesIO()
    log = LogWriter(buf, compression=compression, chunk_size=chunk_size)
    for topic, t_ns, msg in messages:
        log.write(topic, t_ns, msg)
    log.close()
    return buf.getvalue()


def write_raw(
    messages: Iterable[Message],
    *,
    compression: str = "zstd",
    chunk_size: int = 1024,
    chunked: bool = True,
    crcs: bool = True,
    indexes: bool = True,
    schema_names: dict[str, str] | None = None,
    message_encoding: str = "json",
) -> bytes:
    """Bytes of an MCAP log written by the mcap library, with any payloads and options.

    Payloads may be dicts (``json.dumps`` with ``allow_nan=True``: NaN and Infinity
    come out as the non-standard tokens Python writes) or raw bytes.
    """
    names = dict(SCHEMA_NAMES, **(schema_names or {}))
    buf = io.BytesIO()
    w = Writer(
        buf,
        chunk_size=chunk_size,
        compression={
            "zstd": CompressionType.ZSTD,
            "lz4": CompressionType.LZ4,
            "none": CompressionType.NONE,
        }[compression],
        index_types=IndexType.ALL if indexes else IndexType.NONE,
        use_chunking=chunked,
        use_statistics=indexes,
        use_summary_offsets=indexes,
        enable_crcs=crcs,
        enable_data_crcs=crcs,
    )
    w.start(profile="ident", library="ident-fuzz-seeds")
    channels: dict[str, int] = {}
    for seq, (topic, t_ns, payload) in enumerate(messages, 1):
        cid = channels.get(topic)
        if cid is None:
            data = schema_bytes(topic) if topic in SCHEMA_NAMES else b"{}"
            sid = w.register_schema(names.get(topic, "other"), "jsonschema", data)
            cid = channels[topic] = w.register_channel(topic, message_encoding, sid)
        if not isinstance(payload, bytes):
            payload = json.dumps(payload, separators=(",", ":")).encode()
        w.add_message(cid, log_time=t_ns, data=payload, publish_time=t_ns, sequence=seq)
    w.finish()
    return buf.getvalue()


# --------------------------------------------------------------------------- the corpus
def _seeds() -> dict[str, Callable[[], bytes]]:
    one = flight()
    two = interleave(
        flight("rifter-1", rate_hz=2.0, module_at_s=10.0, stop_s=20.3, duration_s=30.0),
        flight("merlin-2", tau_s=2.35, vmax_mps=335.0, rate_hz=2.0, start_ns=1_000_000_000),
    )
    return {
        "tick_zstd": lambda: write_ident(one, compression="zstd"),
        "two_entities_lz4": lambda: write_ident(two, compression="lz4", chunk_size=2048),
        "position_only_none": lambda: write_ident(
            flight(velocity=False, position=True), compression="none"
        ),
        "velocity_and_position_zstd": lambda: write_ident(
            flight(position=True, rate_hz=2.0), compression="zstd", chunk_size=4096
        ),
        # no CRCs: mutations of the payloads reach the JSON decoder and the fit
        "no_crc_none": lambda: write_raw(one, compression="none", crcs=False),
        "no_crc_two_entities_none": lambda: write_raw(
            two, compression="none", crcs=False, chunk_size=4096
        ),
        "no_crc_lz4": lambda: write_raw(one, compression="lz4", crcs=False),
        "unchunked": lambda: write_raw(one, chunked=False, crcs=False),
        "unchunked_no_index": lambda: write_raw(one, chunked=False, crcs=False, indexes=False),
        "no_index_zstd": lambda: write_raw(one, indexes=False),
        "no_commands_none": lambda: write_raw(flight(commands=False), compression="none"),
        "integer_entity_none": lambda: write_raw(
            [(t, n, {**m, "entity": 7} if isinstance(m, dict) else m) for t, n, m in flight("7")],
            compression="none",
            crcs=False,
        ),
    }


#: seed name -> function returning the seed's bytes
SEEDS: dict[str, Callable[[], bytes]] = _seeds()
_CACHE: dict[str, bytes] = {}


def seed_bytes(name: str) -> bytes:
    """The bytes of seed ``name`` (built once)."""
    if name not in _CACHE:
        _CACHE[name] = SEEDS[name]()
    return _CACHE[name]


def write_corpus(directory: str | Path) -> list[Path]:
    """Write every seed to ``directory`` (created) as ``<name>.mcap``; returns the paths."""
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    paths = []
    for name in SEEDS:
        path = directory / f"{name}.mcap"
        path.write_bytes(seed_bytes(name))
        paths.append(path)
    return paths


# --------------------------------------------------------------------------- records
@dataclass(frozen=True)
class Record:
    """A top-level MCAP record: its offset, opcode and body length (the u64 at offset+1)."""

    offset: int
    opcode: int
    length: int

    @property
    def body(self) -> int:
        return self.offset + 9


def records(data: bytes) -> Iterator[Record]:
    """The top-level records of a well-formed MCAP file, in file order."""
    pos = len(MAGIC)
    while pos + 9 <= len(data) - len(MAGIC):
        op, length = struct.unpack_from("<BQ", data, pos)
        yield Record(pos, op, length)
        pos += 9 + length


CHUNK = 0x06

#: hostile values for a u64 length field
HOSTILE_U64 = (0, 1, 7, 8, 9, 21, 22, 23, 2**31 - 1, 2**32, 2**32 + 5, 2**60, 2**63, 2**64 - 1)


def length_fields(data: bytes) -> list[tuple[int, int, str]]:
    """(offset, width, what) of every length-like field of the top-level records.

    The record length of every record; for chunks also the uncompressed size, the
    compression string's length and the records length.
    """
    out = []
    for r in records(data):
        out.append((r.offset + 1, 8, f"length of record 0x{r.opcode:02x} at {r.offset}"))
        if r.opcode == CHUNK and r.length >= 32:
            out.append((r.body + 16, 8, f"uncompressed size of the chunk at {r.offset}"))
            out.append((r.body + 24, 4, f"crc of the chunk at {r.offset}"))
            (n,) = struct.unpack_from("<I", data, r.body + 28)
            out.append((r.body + 28, 4, f"compression length of the chunk at {r.offset}"))
            out.append((r.body + 32 + n, 8, f"records length of the chunk at {r.offset}"))
    return out


def set_field(data: bytes, offset: int, width: int, value: int) -> bytes:
    """``data`` with the little-endian ``width``-byte field at ``offset`` set to ``value``."""
    value %= 1 << (8 * width)
    return data[:offset] + value.to_bytes(width, "little") + data[offset + width :]
