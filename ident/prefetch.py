"""Decompress the chunks ahead of the walk, in a background thread.

:class:`_Ahead` serves :class:`ident.mcapfile._Walker` in sink mode
(:mod:`ident.columns`): while the caller decodes one chunk, the next
:data:`AHEAD_CHUNKS` are decompressed and CRC'd in a thread (zstd, lz4 and zlib's
CRC release the GIL, so on two cores that costs little wall time). The compressed
bytes are handed over as a view of the mapped file, so reading them in (page
faults) is done in the thread too. One chunk ahead is the default: on the 2 M-message
log of ``benchmarks/bench_read.py`` (1 MiB chunks), 2 or 4 ahead read no faster on a
shared 2-core machine (load 3-4; in-process, interleaved: wall +3 % and +8 %),
though the caller waited for the thread less.
"""

from __future__ import annotations

from collections import deque
from concurrent.futures import Future, ThreadPoolExecutor

from ident.mcaprecords import (
    _CHUNK,
    _MESSAGE_INDEX,
    _U64,
    _Bad,
    _inflate_and_crc,
    _parse_chunk_head,
)

__all__ = ["AHEAD_BYTES", "AHEAD_CHUNKS"]

#: chunks decompressed ahead of the one the caller is on, at most ...
AHEAD_CHUNKS = 1
#: ... and no more than this many decompressed bytes among them (at least one chunk)
AHEAD_BYTES = 16 << 20


class _Ahead:
    """Decompresses (and CRCs) the chunks after the caller's in a background thread.

    Up to :data:`AHEAD_CHUNKS` consecutive chunk records (separated only by message
    indexes) and :data:`AHEAD_BYTES` of declared uncompressed size are in flight;
    each result is exactly what :func:`~ident.mcaprecords._inflate_and_crc` gives in
    the caller's thread, exceptions included, raised where the caller asks for that
    chunk. Chunks whose header does not parse are left to the caller.
    """

    def __init__(self) -> None:
        self.pool: ThreadPoolExecutor | None = None
        #: (chunk offset, declared uncompressed size, future), in file order
        self.queue: deque[tuple[int, int, Future]] = deque()
        self.next: int | None = None  # the record after the last chunk queued
        self.nbytes = 0  # declared uncompressed bytes queued

    def submit(self, buf, size: int, pos: int) -> None:
        """Keep chunks from the record at ``pos`` on (the one after the caller's
        chunk and its message indexes) in flight."""
        if self.queue and self.queue[0][0] != pos:
            self._drop()  # not where the caller goes next
        if self.queue:
            pos = self.next
        while len(self.queue) < AHEAD_CHUNKS and (not self.queue or self.nbytes < AHEAD_BYTES):
            found = self._chunk_at(buf, size, pos)
            if found is None:
                break
            usize, compression, crc, rstart, rlen, end = found
            if self.pool is None:
                self.pool = ThreadPoolExecutor(1, thread_name_prefix="ident-inflate")
            # compressed: a view of the file, read in by the thread as it inflates
            raw = (
                memoryview(buf)[rstart : rstart + rlen]
                if compression
                else buf[rstart : rstart + rlen]
            )
            future = self.pool.submit(_inflate_and_crc, compression, raw, usize, crc)
            self.queue.append((pos, usize, future))
            self.nbytes += usize
            pos = _after_indexes(buf, size, end)
        self.next = pos

    @staticmethod
    def _chunk_at(buf, size: int, pos: int) -> tuple | None:
        """The parsed header of a whole chunk record at ``pos``, with its end; None if
        there is none."""
        if pos + 9 > size or buf[pos] != _CHUNK:
            return None
        (length,) = _U64(buf, pos + 1)
        if length > size - pos - 9:
            return None
        end = pos + 9 + length
        try:
            usize, compression, crc, rstart, rlen = _parse_chunk_head(buf, pos + 9, end)
        except _Bad:
            return None
        if rlen > end - rstart or compression not in ("zstd", "lz4", ""):
            return None
        return usize, compression, crc, rstart, rlen, end

    def take(self, pos: int) -> Future | None:
        """The work started for the chunk at ``pos``, if any (then it is handed over)."""
        if self.queue and self.queue[0][0] == pos:
            _, usize, future = self.queue.popleft()
            self.nbytes -= usize
            return future
        self._drop()
        return None

    def _drop(self) -> None:
        for _, _, future in self.queue:
            future.cancel()
        self.queue.clear()
        self.nbytes = 0
        self.next = None

    def close(self) -> None:
        self._drop()
        if self.pool is not None:
            self.pool.shutdown(wait=True)
            self.pool = None


def _after_indexes(buf, size: int, pos: int) -> int:
    """The first record at or after ``pos`` that is not a message index."""
    while pos + 9 <= size and buf[pos] == _MESSAGE_INDEX:
        (length,) = _U64(buf, pos + 1)
        if length > size - pos - 9:
            break
        pos += 9 + length
    return pos
