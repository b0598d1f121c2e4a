"""Write ident logs (SPEC section 4) to MCAP.

Used by :mod:`ident.simulate`; a game server's own recorder can use it too::

    with LogWriter("flight.mcap") as log:
        log.attributes(0, "rifter-1", type_name="Rifter", mass_kg=1067000.0)
        log.command(0, "rifter-1", direction=(1, 0, 0), speed_fraction=1.0)
        log.state(1_000_000_000, "rifter-1", velocity=(171.0, 0, 0))

Times are MCAP ``log_time`` in integer nanoseconds.
"""

from __future__ import annotations

import json
import os
from collections.abc import Sequence
from pathlib import Path
from typing import IO

from mcap.writer import CompressionType, Writer

from ident import __version__
from ident.logformat import (
    ATTRIBUTES_TOPIC,
    COMMAND_TOPIC,
    MODULE_TOPIC,
    PROFILE,
    SCHEMAS,
    STATE_TOPIC,
    schema_bytes,
)

__all__ = ["LogWriter"]

_COMPRESSION = {
    "zstd": CompressionType.ZSTD,
    "lz4": CompressionType.LZ4,
    "none": CompressionType.NONE,
}


def _vec(values: Sequence[float]) -> list[float]:
    out = [float(v) for v in values]
    if len(out) != 3:
        raise ValueError(f"expected a 3-vector, got {len(out)} values")
    return out


class LogWriter:
    """Writes an ident log, atomically: the file appears only when closed cleanly.

    Parameters
    ----------
    path : str or Path or binary stream
        Destination. A path is written to ``path + ".partial"`` and renamed on close,
        so an interrupted run leaves nothing half-written under the final name.
    compression : {"zstd", "lz4", "none"}
        Chunk compression.
    chunk_size : int
        Target chunk size, bytes.
    """

    def __init__(
        self,
        path: str | os.PathLike | IO[bytes],
        *,
        compression: str = "zstd",
        chunk_size: int = 64 * 1024,
    ) -> None:
        if isinstance(path, (str, os.PathLike)):
            self._final = Path(path)
            self._tmp = self._final.with_name(self._final.name + ".partial")
            self._stream = open(self._tmp, "wb")  # noqa: SIM115 - closed in close()
        else:
            self._final = self._tmp = None
            self._stream = path
        self._writer = Writer(
            self._stream, compression=_COMPRESSION[compression], chunk_size=chunk_size
        )
        self._writer.start(profile=PROFILE, library=f"ident/{__version__}")
        self._channels: dict[str, int] = {}
        self._sequence = 0
        self._closed = False

    # -- channels
    def _channel(self, topic: str) -> int:
        cid = self._channels.get(topic)
        if cid is None:
            name, _ = SCHEMAS[topic]
            sid = self._writer.register_schema(
                name=name, encoding="jsonschema", data=schema_bytes(topic)
            )
            cid = self._writer.register_channel(topic=topic, message_encoding="json", schema_id=sid)
            self._channels[topic] = cid
        return cid

    def write(self, topic: str, log_time_ns: int, message: dict) -> None:
        """Write one JSON message on ``topic`` at ``log_time_ns``."""
        self._sequence += 1
        self._writer.add_message(
            channel_id=self._channel(topic),
            log_time=int(log_time_ns),
            publish_time=int(log_time_ns),
            sequence=self._sequence,
            data=json.dumps(message, separators=(",", ":")).encode(),
        )

    # -- the four topics
    def state(
        self,
        log_time_ns: int,
        entity: str,
        *,
        velocity: Sequence[float] | None = None,
        position: Sequence[float] | None = None,
        tick: int | None = None,
    ) -> None:
        """A state sample: velocity (m/s) and/or position (m); ``tick``: server tick number."""
        if velocity is None and position is None:
            raise ValueError("a state needs velocity or position")
        msg: dict = {"entity": str(entity)}
        if velocity is not None:
            msg["velocity"] = _vec(velocity)
        if position is not None:
            msg["position"] = _vec(position)
        if tick is not None:
            msg["tick"] = int(tick)
        self.write(STATE_TOPIC, log_time_ns, msg)

    def command(
        self,
        log_time_ns: int,
        entity: str,
        *,
        direction: Sequence[float],
        speed_fraction: float,
        mode: str | None = None,
    ) -> None:
        """A movement command: direction (any length; zero = stop) and fraction in [0, 1]."""
        msg: dict = {
            "entity": str(entity),
            "direction": _vec(direction),
            "speed_fraction": float(speed_fraction),
        }
        if mode is not None:
            msg["mode"] = mode
        self.write(COMMAND_TOPIC, log_time_ns, msg)

    def module(
        self,
        log_time_ns: int,
        entity: str,
        *,
        module: str,
        active: bool,
        mass_addition_kg: float,
        thrust_n: float,
        speed_factor: float,
    ) -> None:
        """A propulsion-module event (activation or deactivation)."""
        self.write(
            MODULE_TOPIC,
            log_time_ns,
            {
                "entity": str(entity),
                "module": module,
                "active": bool(active),
                "mass_addition_kg": float(mass_addition_kg),
                "thrust_n": float(thrust_n),
                "speed_factor": float(speed_factor),
            },
        )

    def attributes(self, log_time_ns: int, entity: str, **declared: object) -> None:
        """Declared ship attributes: type_name, mass_kg, inertia_modifier, max_velocity_mps."""
        msg: dict = {"entity": str(entity)}
        msg.update({k: v for k, v in declared.items() if v is not None})
        self.write(ATTRIBUTES_TOPIC, log_time_ns, msg)

    # -- lifecycle
    def close(self) -> None:
        """Finish the MCAP file and move it into place."""
        if self._closed:
            return
        self._closed = True
        self._writer.finish()
        if self._tmp is not None:
            self._stream.close()
            os.replace(self._tmp, self._final)

    def abort(self) -> None:
        """Discard the output (nothing is left under the final name)."""
        if self._closed:
            return
        self._closed = True
        if self._tmp is not None:
            self._stream.close()
            self._tmp.unlink(missing_ok=True)

    def __enter__(self) -> LogWriter:
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is None:
            self.close()
        else:
            self.abort()
