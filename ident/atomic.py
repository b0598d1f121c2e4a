"""One atomic file writer: an output appears whole under its name, or not at all.

Data go to a temporary file in the destination's directory and the file is renamed
over the destination when complete (``os.replace`` is atomic on POSIX and Windows).
A failure removes the temporary file and raises :class:`ident.errors.OutputError`
naming the destination. :class:`AtomicFile` is the streaming form (the log writer
uses it); :func:`atomic_open` and :func:`write_atomic` the one-shot forms.
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import IO

from ident.errors import OutputError, UsageError

__all__ = ["AtomicFile", "atomic_open", "write_atomic"]


def _fail(path: Path, exc: OSError) -> OutputError:
    return OutputError(f"{path}: cannot write output ({exc.strerror or exc})")


class AtomicFile:
    """A temporary file that becomes ``path`` on :meth:`commit`.

    Parameters
    ----------
    path : str or PathLike
        Destination.
    mode : {"wb", "w"}
        Binary or text (UTF-8).

    Attributes
    ----------
    stream : file object
        Where to write.

    Raises
    ------
    OutputError
        When the temporary file cannot be created (a missing directory, no
        permission).
    """

    def __init__(self, path: str | os.PathLike, mode: str = "wb") -> None:
        if mode not in ("wb", "w"):
            raise UsageError(f"atomic_open mode must be 'wb' or 'w', got {mode!r}")
        self.path = Path(path)
        directory = self.path.parent if str(self.path.parent) else Path(".")
        try:
            fd, self._tmp = tempfile.mkstemp(
                prefix=f".{self.path.name}.", suffix=".partial", dir=directory
            )
        except OSError as exc:
            raise _fail(self.path, exc) from exc
        kwargs = {"encoding": "utf-8", "newline": ""} if mode == "w" else {}
        self.stream: IO = os.fdopen(fd, mode, **kwargs)
        self._done = False

    def commit(self) -> None:
        """Close the file and move it into place.

        Raises
        ------
        OutputError
            When it cannot be flushed or renamed; nothing is left behind.
        """
        if self._done:
            return
        self._done = True
        try:
            self.stream.close()
            os.chmod(self._tmp, 0o644)
            os.replace(self._tmp, self.path)
        except OSError as exc:
            with contextlib.suppress(OSError):
                os.unlink(self._tmp)
            raise _fail(self.path, exc) from exc

    def discard(self) -> None:
        """Close and delete the temporary file (nothing appears under ``path``)."""
        if self._done:
            return
        self._done = True
        with contextlib.suppress(OSError):
            self.stream.close()
        with contextlib.suppress(OSError):
            os.unlink(self._tmp)


@contextlib.contextmanager
def atomic_open(path: str | os.PathLike, mode: str = "wb") -> Iterator[IO]:
    """Open a temporary file that replaces ``path`` when the block ends cleanly.

    Parameters
    ----------
    path : str or PathLike
        Destination.
    mode : {"wb", "w"}
        Binary or text (UTF-8).

    Raises
    ------
    OutputError
        When the file cannot be created, written or moved into place; nothing is
        left under ``path`` or beside it. An exception raised inside the block
        also discards the file, and propagates unchanged.
    """
    f = AtomicFile(path, mode)
    try:
        yield f.stream
    except OSError as exc:
        f.discard()
        raise _fail(f.path, exc) from exc
    except BaseException:
        f.discard()
        raise
    f.commit()


def write_atomic(path: str | os.PathLike, data: str | bytes) -> None:
    """Write ``data`` (text as UTF-8, or bytes) to ``path`` atomically.

    Parameters
    ----------
    path : str or PathLike
    data : str or bytes

    Raises
    ------
    OutputError
        When the file cannot be written; nothing is left half-written.
    """
    with atomic_open(path, "wb" if isinstance(data, bytes) else "w") as fh:
        fh.write(data)
