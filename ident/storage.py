"""Logs anywhere fsspec reaches: ``s3://``, ``gs://``, ``az://``, ``https://``, ``memory://``, ``file://``.

A path with a protocol (``s3://bucket/day/a.mcap``) is a URL: it is opened with
fsspec, and a glob in it (``s3://bucket/day/*.mcap``) is expanded by the backend
(:func:`expand`). Plain paths keep the local reader's fast path (the file is
memory-mapped in place); nothing here is imported for them.

How a URL is read
-----------------
The MCAP walker (:mod:`ident.mcapfile`) needs random access to the file's bytes
(it checks the footer, then walks the records; the summary is read for naming and
resyncing). A remote file is therefore streamed once, in 8 MiB blocks from the
backend's seekable file object, into an anonymous temporary file on the local disk
of the process reading it (a Dask worker, or this process), memory-mapped, and the
temporary file is unlinked at once (the mapping keeps it until the read ends). The
walk then runs exactly as for a local file, with the URL as its name in every
message and result: same tables, same errors, and memory bounded as locally (pages
are dropped as the walk passes them), not the whole file held in memory.

Backends are extras of ident (:data:`EXTRAS`); a protocol whose backend is not
installed is a :class:`~ident.errors.ConfigError` naming the install command.
"""

from __future__ import annotations

import mmap
import re
import tempfile
from collections.abc import Sequence

from ident._dist import install_hint
from ident.errors import ConfigError, LogReadError, open_error

__all__ = ["EXTRAS", "expand", "is_url", "load_url", "protocol"]

#: The extra of ident that brings each protocol's fsspec backend.
EXTRAS = {
    "s3": "s3",
    "s3a": "s3",
    "gs": "gcs",
    "gcs": "gcs",
    "az": "azure",
    "abfs": "azure",
    "abfss": "azure",
    "adl": "azure",
    "http": "http",
    "https": "http",
}

_URL = re.compile(r"^(?P<protocol>[A-Za-z][A-Za-z0-9+.-]+)://")
_GLOB = re.compile(r"[*?\[]")
_BLOCK = 8 << 20  # bytes copied per read from the backend


def protocol(path: object) -> str | None:
    """The protocol of a URL (``"s3"`` for ``s3://b/k``), else None (a local path)."""
    if not isinstance(path, str):
        return None
    m = _URL.match(path)
    return m.group("protocol").lower() if m else None


def is_url(path: object) -> bool:
    """Whether ``path`` is a URL with a protocol (and not a local path)."""
    return protocol(path) is not None


def _filesystem(url: str):
    """The fsspec filesystem of ``url`` and the path within it."""
    proto = protocol(url)
    try:
        import fsspec
    except ImportError as exc:
        raise ConfigError(
            f"{url}: reading a URL needs fsspec: "
            + (install_hint(EXTRAS[proto]) if proto in EXTRAS else "pip install fsspec")
        ) from exc
    try:
        fs, path = fsspec.core.url_to_fs(url)
    except ImportError as exc:
        extra = EXTRAS.get(proto)
        how = install_hint(extra) if extra else f"install fsspec's backend for {proto}://"
        raise ConfigError(f"{url}: {proto}:// needs its fsspec backend: {how}") from exc
    except ValueError as exc:
        raise ConfigError(f"{url}: unknown protocol {proto}:// ({exc})") from exc
    return fs, path


def _unprotocol(fs, url: str, path: str) -> str:
    """``path`` (as the filesystem names it) as a URL of ``url``'s protocol."""
    proto = protocol(url)
    return path if protocol(path) else f"{proto}://{path.lstrip('/') if proto != 'file' else path}"


def expand(paths: Sequence[str]) -> list[str]:
    """The paths with each URL glob replaced by the URLs it matches (sorted).

    Local paths and URLs without a glob are kept as given (a glob on a local path is
    the shell's). A URL glob that matches nothing is a :class:`LogReadError`.
    """
    out: list[str] = []
    for p in paths:
        if not is_url(p) or not _GLOB.search(p):
            out.append(p)
            continue
        fs, path = _filesystem(p)
        try:
            found = sorted(fs.glob(path))
        except (OSError, ValueError) as exc:
            raise LogReadError(f"{p}: cannot list ({exc})") from exc
        if not found:
            raise LogReadError(f"{p}: no file matches")
        out += [_unprotocol(fs, p, f) for f in found]
    return out


def load_url(url: str, spans: Sequence[tuple[int, int | None]] | None = None) -> mmap.mmap | bytes:
    """The bytes of the file at ``url``, for :mod:`ident.mcapfile`'s walker.

    Streamed into an unlinked temporary file and memory-mapped (see the module's
    notes); an empty file is ``b""``. With ``spans`` (``(start, end)`` byte ranges; a
    negative start counts from the end of the file, an end of None is the end), only
    those bytes are fetched, into a sparse temporary file of the file's size (the
    rest reads as zeros): a chunk range of a large file (:mod:`ident.chunkranges`).

    Raises
    ------
    LogReadError
        No such file, a directory, access denied, or the backend failed (named).
    ConfigError
        The protocol's backend is not installed, or the protocol is unknown.
    """
    fs, path = _filesystem(url)
    try:
        if fs.isdir(path):
            raise LogReadError(f"{url}: is a directory, not a file")
        with fs.open(path, "rb") as src:
            tmp = tempfile.TemporaryFile(prefix="ident-")
            with tmp:
                if spans is None:
                    _copy(src, tmp, None)
                else:
                    size = src.seek(0, 2)
                    tmp.truncate(size)
                    for start, end in spans:
                        start = max(0, size + start if start < 0 else start)
                        end = size if end is None else min(end, size)
                        if end > start:
                            src.seek(start)
                            tmp.seek(start)
                            _copy(src, tmp, end - start)
                    tmp.seek(0, 2)
                tmp.flush()
                if tmp.tell() == 0:
                    return b""
                return mmap.mmap(tmp.fileno(), 0, access=mmap.ACCESS_READ)
    except LogReadError:
        raise
    except Exception as exc:  # the backend's own errors (network, credentials): named
        known = open_error(url, exc) if isinstance(exc, OSError) else None
        raise known or LogReadError(f"{url}: cannot read ({type(exc).__name__}: {exc})") from exc


def _copy(src, dst, n: int | None) -> None:
    """Copy ``n`` bytes (None: to the end) from ``src`` to ``dst`` in bounded blocks."""
    while n is None or n > 0:
        block = src.read(_BLOCK if n is None else min(_BLOCK, n))
        if not block:
            break
        dst.write(block)
        if n is not None:
            n -= len(block)
