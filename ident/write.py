"""Write ident logs (docs/log-format.md) to MCAP.

Used by :mod:`ident.simulate`; a game server's own recorder can use it too::

    with LogWriter("flight.mcap") as log:
        log.attributes(0, "rifter-1", type_name="Rifter", mass_kg=1067000.0)
        log.command(0, "rifter-1", direction=(1, 0, 0), speed_fraction=1.0)
        log.state(1_000_000_000, "rifter-1", velocity=(171.0, 0, 0))

Times are MCAP ``log_time`` in integer nanoseconds. A value the log format cannot
hold (an unknown topic, a vector that is not 3 numbers) raises
:class:`ident.errors.SchemaMismatchError`; a file that cannot be written raises
:class:`ident.errors.OutputError`, and nothing is left under its name.
"""

from __future__ import annotations

import json
import os
from collections.abc import Sequence
from typing import IO

from mcap.writer import CompressionType, Writer

from ident import __version__
from ident.atomic import AtomicFile
from ident.errors import OutputError, SchemaMismatchError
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


def _vec(values: Sequence[float], what: str) -> list[float]:
    try:
        out = [float(v) for v in values]
    except (TypeError, ValueError) as exc:
        raise SchemaMismatchError(f"{what}: expected 3 numbers, got {values!r}") from exc
    if len(out) != 3:
        raise SchemaMismatchError(f"{what}: expected a 3-vector, got {len(out)} values")
    return out


def _num(value: object, what: str) -> float:
    try:
        return float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError) as exc:
        raise SchemaMismatchError(f"{what}: expected a number, got {value!r}") from exc


class LogWriter:
    """Writes an ident log, atomically: the file appears only when closed cleanly.

    Parameters
    ----------
    path : str or Path or binary stream
        Destination. A path is written to a temporary file beside it and renamed on
        close (:class:`ident.atomic.AtomicFile`), so an interrupted run leaves
        nothing half-written under the final name.
    compression : {"zstd", "lz4", "none"}
        Chunk compression.
    chunk_size : int
        Target chunk size, bytes.

    Raises
    ------
    OutputError
        When the file cannot be created or written.
    UsageError
        An unknown compression.
    """

    def __init__(
        self,
        path: str | os.PathLike | IO[bytes],
        *,
        compression: str = "zstd",
        chunk_size: int = 64 * 1024,
    ) -> None:
        if compression not in _COMPRESSION:
            from ident.errors import UsageError

            raise UsageError(
                f"unknown compression {compression!r} (known: {', '.join(_COMPRESSION)})"
            )
        self._file: AtomicFile | None = None
        self._closed = False
        self._name = str(path) if isinstance(path, (str, os.PathLike)) else "<stream>"
        if isinstance(path, (str, os.PathLike)):
            self._file = AtomicFile(path, "wb")
            self._stream = self._file.stream
        else:
            self._stream = path
        self._writer = Writer(
            self._stream, compression=_COMPRESSION[compression], chunk_size=chunk_size
        )
        self._io(lambda: self._writer.start(profile=PROFILE, library=f"ident/{__version__}"))
        self._channels: dict[str, int] = {}
        self._sequence = 0
        self._closed = False

    def _io(self, action):
        """Run a write; an OSError discards the output and becomes an OutputError."""
        try:
            return action()
        except OSError as exc:
            self.abort()
            raise OutputError(f"{self._name}: cannot write output ({exc.strerror or exc})") from exc

    # -- channels
    def _channel(self, topic: str) -> int:
        cid = self._channels.get(topic)
        if cid is None:
            if topic not in SCHEMAS:
                raise SchemaMismatchError(
                    f"{self._name}: unknown topic {topic!r} (known: {', '.join(SCHEMAS)})"
                )
            name, _ = SCHEMAS[topic]
            sid = self._writer.register_schema(
                name=name, encoding="jsonschema", data=schema_bytes(topic)
            )
            cid = self._writer.register_channel(topic=topic, message_encoding="json", schema_id=sid)
            self._channels[topic] = cid
        return cid

    def write(self, topic: str, log_time_ns: int, message: dict) -> None:
        """Write one JSON message on ``topic`` at ``log_time_ns``.

        Raises
        ------
        SchemaMismatchError
            An unknown topic, a time that is not an integer, or a message JSON
            cannot hold.
        OutputError
            The file cannot be written (the output is discarded).
        """
        if isinstance(log_time_ns, bool) or not isinstance(log_time_ns, (int, float)):
            raise SchemaMismatchError(
                f"{self._name}: log_time_ns must be an integer, got {log_time_ns!r}"
            )
        try:
            data = json.dumps(message, separators=(",", ":")).encode()
        except (TypeError, ValueError) as exc:
            raise SchemaMismatchError(f"{self._name}: {topic}: {exc}") from exc
        channel = self._channel(topic)
        self._sequence += 1
        self._io(
            lambda: self._writer.add_message(
                channel_id=channel,
                log_time=int(log_time_ns),
                publish_time=int(log_time_ns),
                sequence=self._sequence,
                data=data,
            )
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
            raise SchemaMismatchError(f"{self._name}: a state needs velocity or position")
        msg: dict = {"entity": str(entity)}
        if velocity is not None:
            msg["velocity"] = _vec(velocity, f"{self._name}: velocity")
        if position is not None:
            msg["position"] = _vec(position, f"{self._name}: position")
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
            "direction": _vec(direction, f"{self._name}: direction"),
            "speed_fraction": _num(speed_fraction, f"{self._name}: speed_fraction"),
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
                "mass_addition_kg": _num(mass_addition_kg, f"{self._name}: mass_addition_kg"),
                "thrust_n": _num(thrust_n, f"{self._name}: thrust_n"),
                "speed_factor": _num(speed_factor, f"{self._name}: speed_factor"),
            },
        )

    def attributes(self, log_time_ns: int, entity: str, **declared: object) -> None:
        """Declared ship attributes: type_name, mass_kg, inertia_modifier, max_velocity_mps."""
        msg: dict = {"entity": str(entity)}
        msg.update({k: v for k, v in declared.items() if v is not None})
        self.write(ATTRIBUTES_TOPIC, log_time_ns, msg)

    # -- lifecycle
    def close(self) -> None:
        """Finish the MCAP file and move it into place.

        Raises
        ------
        OutputError
            When the file cannot be finished or renamed (nothing is left).
        """
        if self._closed:
            return
        self._io(self._writer.finish)
        self._closed = True
        if self._file is not None:
            self._file.commit()

    def abort(self) -> None:
        """Discard the output (nothing is left under the final name)."""
        if self._closed:
            return
        self._closed = True
        if self._file is not None:
            self._file.discard()

    def __enter__(self) -> LogWriter:
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is None:
            self.close()
        else:
            self.abort()
