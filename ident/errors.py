"""Exceptions and warnings raised by ident.

Every failure caused by what a user handed the tool is an :class:`IdentError`;
each subclass also inherits the built-in exception it narrows, so callers that
already catch ``OSError`` or ``ValueError`` keep working::

    IdentError
     ├── LogReadError(IdentError, OSError)          file missing, empty, not MCAP, truncated
     │    └── CorruptLogError(LogReadError)          CRC mismatch or malformed record
     ├── OutputError(IdentError, OSError)           an output file cannot be written
     ├── TopicNotFoundError(IdentError, KeyError)   a required topic is absent
     ├── EntityNotFoundError(IdentError, KeyError)  --entity names no entity in the log
     ├── SchemaMismatchError(IdentError, ValueError) a message does not match its schema
     ├── InvalidDataError(IdentError, ValueError)    NaN/inf, time going backwards, duplicates
     ├── InsufficientDataError(IdentError, ValueError) too little data or no excitation
     ├── CatalogueError(IdentError, ValueError)      a ship catalogue or flight plan is malformed
     ├── ConfigError(IdentError, ValueError)         bad thresholds or command-line usage
     ├── UsageError(IdentError, ValueError)          an API call with unusable values
     │                                              (a result of the wrong kind, a
     │                                              parameter vector of the wrong size)
     └── InternalError(IdentError, RuntimeError)     a bug in ident (e.g. inside a check):
                                                    exit 3, never a failed check

    IdentWarning(UserWarning)
     └── DataLossWarning(IdentWarning)              a cut log: messages were lost

Besides these, the public API raises only ``TypeError`` (an argument of the wrong
type); any other exception is a bug in ident.
"""

from __future__ import annotations

__all__ = [
    "CatalogueError",
    "ConfigError",
    "CorruptLogError",
    "DataLossWarning",
    "EntityNotFoundError",
    "IdentError",
    "IdentWarning",
    "InsufficientDataError",
    "InternalError",
    "InvalidDataError",
    "LogReadError",
    "OutputError",
    "SchemaMismatchError",
    "TopicNotFoundError",
    "UsageError",
]


class IdentError(Exception):
    """Root of every error ident raises for bad input."""

    def __str__(self) -> str:  # KeyError quotes its message; we never want that
        return str(self.args[0]) if self.args else ""


class LogReadError(IdentError, OSError):
    """A log file cannot be read: missing, empty, not MCAP, or cut short."""


class CorruptLogError(LogReadError):
    """A record of the log fails its CRC or cannot be parsed."""


class OutputError(IdentError, OSError):
    """An output (log, report, JSON, JUnit) cannot be written where it was asked."""


class TopicNotFoundError(IdentError, KeyError):
    """A topic that the command needs is absent from the log."""


class EntityNotFoundError(IdentError, KeyError):
    """The requested entity does not appear in the log."""


class SchemaMismatchError(IdentError, ValueError):
    """A message does not carry the fields its schema promises."""


class InvalidDataError(IdentError, ValueError):
    """Samples are not finite, or timestamps repeat or go backwards."""


class InsufficientDataError(IdentError, ValueError):
    """There is too little data, or no excitation, to estimate what was asked."""


class CatalogueError(IdentError, ValueError):
    """A ship catalogue or flight-plan file is malformed."""


class ConfigError(IdentError, ValueError):
    """A threshold, option or configuration file is invalid."""


class UsageError(IdentError, ValueError):
    """An API call got values it cannot use (wrong argument *types* raise TypeError)."""


class IdentWarning(UserWarning):
    """Root of ident's warnings."""


class DataLossWarning(IdentWarning):
    """Part of a log could not be recovered (a cut or corrupt file)."""


class InternalError(IdentError, RuntimeError):
    """A bug in ident itself (e.g. an exception inside a check): exit 3, never a verdict."""


def open_error(path: str, exc: OSError) -> LogReadError | None:
    """The :class:`LogReadError` for opening ``path`` failing with ``exc`` (a missing
    file, a directory, no permission), or None for any other error."""
    if isinstance(exc, FileNotFoundError):
        return LogReadError(f"{path}: no such file")
    if isinstance(exc, IsADirectoryError):
        return LogReadError(f"{path}: is a directory, not a file")
    if isinstance(exc, PermissionError):
        return LogReadError(f"{path}: permission denied")
    return None
