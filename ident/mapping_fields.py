"""Fields of a decoded message: dotted paths, numeric fields, the header stamp.

A decoded message is a dict (JSON), a protobuf message or a ROS 2 message object.
Field paths are dotted (``twist.twist.linear.x``), with ``[i]`` for an array element
(``velocity[0]``). A path that is not found as written is looked for as a suffix of
the message's numeric fields, so ``linear.x`` names ``twist.linear.x`` in a
``geometry_msgs/msg/TwistStamped`` and ``twist.twist.linear.x`` in a
``nav_msgs/msg/Odometry``; it must then match exactly one field.

This module imports neither mcap nor any decoder; :mod:`ident.mapping` decodes the
messages and re-exports :func:`get_field` and :func:`numeric_fields`.
"""

from __future__ import annotations

import re
from collections.abc import Iterable
from typing import Any

import numpy as np

from ident.errors import ConfigError, TopicNotFoundError

__all__ = ["get_field", "numeric_fields"]

_INDEX = re.compile(r"^([^\[\]]*)\[(\d+)\]$")


def _child(obj: Any, name: str) -> Any:
    if isinstance(obj, dict):
        return obj[name]
    if name.startswith("_") or not hasattr(obj, name):
        raise KeyError(name)
    return getattr(obj, name)


def get_field(msg: Any, path: str) -> Any:
    """The value at a dotted path (``a.b[2].c``) of a decoded message.

    Raises
    ------
    KeyError, IndexError
        The path does not exist in this message.
    """
    obj = msg
    for part in path.split("."):
        m = _INDEX.match(part)
        if m:
            name, index = m.group(1), int(m.group(2))
            if name:
                obj = _child(obj, name)
            obj = obj[index]
        else:
            obj = _child(obj, part)
    return obj


def _children(obj: Any) -> Iterable[tuple[str, Any]]:
    """(name, value) pairs of a decoded message: dict, protobuf or ROS 2 object."""
    if isinstance(obj, dict):
        return obj.items()
    descriptor = getattr(obj, "DESCRIPTOR", None)
    if descriptor is not None and hasattr(descriptor, "fields"):
        return ((f.name, getattr(obj, f.name)) for f in descriptor.fields)
    slots = getattr(type(obj), "__slots__", None)
    if slots:
        return ((s, getattr(obj, s)) for s in slots)
    if hasattr(obj, "__dict__"):
        return ((k, v) for k, v in vars(obj).items() if not k.startswith("_"))
    return ()


def _is_number(v: Any) -> bool:
    return isinstance(v, (int, float, np.integer, np.floating)) and not isinstance(v, bool)


def numeric_fields(msg: Any, prefix: str = "", depth: int = 0) -> list[str]:
    """Dotted paths of every numeric scalar (and first array element) in a message."""
    out: list[str] = []
    if depth > 12:
        return out
    for name, value in _children(msg):
        path = f"{prefix}{name}"
        if _is_number(value):
            out.append(path)
        elif isinstance(value, (str, bytes, bytearray)):
            continue
        elif isinstance(value, (list, tuple)) or (
            hasattr(value, "__len__") and hasattr(value, "__getitem__") and not _children(value)
        ):
            if len(value) and _is_number(value[0]):
                out.append(f"{path}[0]")
        else:
            out.extend(numeric_fields(value, path + ".", depth + 1))
    return out


def _resolve(msg: Any, path: str, where: str) -> str:
    """The full path a (possibly suffix) field path names in ``msg``."""
    try:
        get_field(msg, path)
        return path
    except (KeyError, IndexError, TypeError, AttributeError):
        pass
    fields = numeric_fields(msg)
    hits = [f for f in fields if f == path or f.endswith("." + path)]
    if len(hits) == 1:
        return hits[0]
    if len(hits) > 1:
        raise ConfigError(f"{where}: field {path!r} is ambiguous ({', '.join(hits)})")
    listing = ", ".join(fields[:24]) + (" ..." if len(fields) > 24 else "")
    raise TopicNotFoundError(f"{where}: no field {path!r} (numeric fields: {listing})")


def _stamp_ns(msg: Any) -> int | None:
    """``header.stamp`` (ROS 2: sec + nanosec) or ``timestamp`` (protobuf: seconds + nanos)."""
    for path in ("header.stamp", "timestamp", "stamp"):
        try:
            s = get_field(msg, path)
        except (KeyError, IndexError, TypeError, AttributeError):
            continue
        if isinstance(s, dict):
            sec, nsec = s.get("sec", s.get("seconds")), s.get("nanosec", s.get("nanos", 0))
        else:
            sec = getattr(s, "sec", getattr(s, "seconds", None))
            nsec = getattr(s, "nanosec", getattr(s, "nanos", 0))
        if sec is not None:
            return int(sec) * 1_000_000_000 + int(nsec or 0)
    return None
