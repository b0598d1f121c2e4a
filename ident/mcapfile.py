"""Walk an MCAP file's records: chunks, CRCs, cut-file recovery, corruption reports.

:func:`read_messages` reads every message of any MCAP file (any writer, chunked or
not, zstd / lz4 / uncompressed, any index layout). The file is memory-mapped and
walked record by record (a record is a 1-byte opcode, a uint64 length and a body);
a chunk's messages are located from its message index records where those check out
against the chunk's records (:func:`~ident.mcaprecords._walk_chunk_indexed`), else by
walking the chunk. In sink mode (:mod:`ident.columns`) each chunk's messages are
handed on as soon as the chunk is checked, and dropped.

Why a walker of its own, not ``mcap.reader``
--------------------------------------------
Measured by ``benchmarks/bench_read.py`` against mcap 1.6.0 (one run on a loaded
2-core machine; the coordinator re-measures):

- Conformance is not the reason: mcap's streaming ``NonSeekingReader`` reads all 416
  conformance files exactly, as ident does. Its indexed ``make_reader`` fails 112
  (files whose summary does not repeat the channels: ``KeyError``).
- Cut files (a crashed recorder; a 60 k-message log in 1 MiB zstd chunks, cut at 10
  points): ident returns 315,623 messages in all, every complete one including those
  in the complete part of the cut chunk, with a warning that says where the file
  ends and how much was lost. ``NonSeekingReader`` returns none in its default
  log-time order and 303,918 in file order, then raises ``EndOfFile`` with no offset;
  ``make_reader`` returns none (it reads the cut tail as a summary record of
  gigabytes: ``RecordLengthLimitExceeded``).
- Corrupt chunks (one flipped byte in each of 10 files): ident names the chunk's
  offset and topics in 10 of 10 errors and, with ``skip_corrupt``, returns the other
  544,894 of 600,000 messages; mcap raises ``CRCValidationError`` without an offset
  at the first bad chunk (254,324 messages before it in file order; none in
  log-time order).
- Bounded allocation: every length field is checked against the bytes present before
  it is used, and chunks are decompressed in 1 MiB pieces up to their declared size
  plus one byte, so a small hostile file cannot make the reader allocate more than
  its chunks really produce; mcap accepts any record length up to 4 GiB.
- Speed: the walk (``read_messages``, every message as columns) ran at 3.4x
  ``NonSeekingReader.iter_messages`` and 4.2x ``make_reader().iter_messages()``
  on a 200 k-message, 1000-entity zstd log. On the 2 M-message, 1000-entity zstd log
  (157 MiB, 64 KiB chunks; medians of 3 interleaved runs at load 6-13 on 2 cores):
  ``read_log`` (tables per entity) 10.6x the naive ``iter_messages`` + ``json.loads``
  + DataFrame path, peak RSS 569 MiB (205 of them the imports) against its 1989;
  ``read_messages`` 20.6x.
"""

from __future__ import annotations

import mmap
import os
import warnings
import zlib
from collections.abc import Callable

import numpy as np

from ident.errors import CorruptLogError, DataLossWarning, LogReadError
from ident.mcaprecords import (
    _CHANNEL,
    _CHUNK,
    _CHUNK_INDEX,
    _DATA_END,
    _FOOTER,
    _FOOTER_BODY,
    _FOOTER_SIZE,
    _MESSAGE,
    _MESSAGE_HEAD,
    _MESSAGE_HEAD_SIZE,
    _MESSAGE_INDEX,
    _OPCODE_NAMES,
    _RECORD_HEADER,
    _SCHEMA,
    _STATISTICS,
    _U16,
    _U32,
    _U64,
    MAGIC,
    ChannelInfo,
    Messages,
    _Bad,
    _heads,
    _indexed_offsets,
    _inflate,
    _inflate_and_crc,
    _load,
    _parse_channel,
    _parse_chunk_head,
    _parse_chunk_index,
    _parse_footer,
    _parse_schema,
    _parse_summary,
    _Part,
    _Problem,
    _Unsupported,
    _walk_chunk,
    _walk_chunk_indexed,
)
from ident.prefetch import _after_indexes, _Ahead

__all__ = ["read_messages"]


class _Walker:
    """One pass over an MCAP file held in memory."""

    def __init__(
        self,
        path: str,
        buf: bytes | mmap.mmap,
        skip_corrupt: bool,
        sink: Callable[[_Part], None] | None = None,
    ) -> None:
        self.path = path
        #: with a sink, each part (a chunk's messages, or a run of top-level messages)
        #: is handed to it in file order as soon as it is complete and then dropped
        self.sink = sink
        #: if set (:mod:`ident.columns`), the next chunk is decompressed in a thread
        self.ahead: _Ahead | None = None
        self.sunk = 0  # messages handed to the sink
        self.released = 0  # file pages before this offset were dropped (sink mode)
        self.buf = buf
        self.size = len(buf)
        #: where the walk stops (the file's end, or a chunk range's: :meth:`run_span`)
        self.limit = self.size
        self.span = False  # walking a chunk range (:meth:`run_span`)
        self.skip_corrupt = skip_corrupt
        self.schemas: dict[int, tuple[str, str]] = {}
        self.channels: dict[int, tuple[str, str, int]] = {}
        self.summary_schemas: dict[int, tuple[str, str]] = {}
        self.summary_channels: dict[int, tuple[str, str, int]] = {}
        self.channel_order: list[int] = []
        self.chunk_channels: dict[int, set[int]] = {}  # chunk offset -> channel ids
        self.chunk_index_offsets: set[int] = set()
        self.chunk_counts: dict[int, int] = {}  # chunk offset -> messages (message indexes)
        self.chunks_seen: set[int] = set()
        self.parts: list[_Part] = []
        self.top: _Part | None = None
        self.problems: list[_Problem] = []
        self.losses: list[str] = []
        self.last_chunk: int | None = None
        self.data_end: tuple[int, int] | None = None  # (offset, data section crc)
        self.footer: tuple[int, int, int, int] | None = None  # offset, start, ostart, crc
        self.statistics_count: int | None = None
        self.summary_read = False
        self.closed = False

    # -- registration
    def _add_part(self, part: _Part) -> None:
        self.parts.append(part)
        if self.sink is not None:
            self.flush()

    def flush(self) -> None:
        """Hand every complete part to the sink, in file order (sink mode only)."""
        sink, parts = self.sink, self.parts
        if sink is None:
            return
        self.parts = []
        for part in parts:
            self.sunk += len(part.bodies)
            sink(part)

    def _release(self, start: int, end: int) -> None:
        """Drop the mapped pages of ``[start, end)`` from this process's memory (sink
        mode: the chunks there and their message indexes have been handed on). They
        stay in the OS page cache, and are mapped again if anything reads them later."""
        buf = self.buf
        if not isinstance(buf, mmap.mmap) or not hasattr(mmap, "MADV_DONTNEED"):
            return
        first = -(-start // mmap.PAGESIZE) * mmap.PAGESIZE
        last = end // mmap.PAGESIZE * mmap.PAGESIZE
        if last > first:
            try:
                buf.madvise(mmap.MADV_DONTNEED, first, last - first)
            except (OSError, ValueError):
                pass  # only a memory hint

    def _add_channel(self, cid: int, value: tuple[str, str, int], summary: bool) -> None:
        target = self.summary_channels if summary else self.channels
        if cid not in target:
            target[cid] = value
            if cid not in self.channel_order:
                self.channel_order.append(cid)

    def _closed(self) -> tuple[int, int, int, int] | None:
        """The footer, if the file ends with a footer record and the magic."""
        return _parse_footer(self.buf, self.size)

    # -- the top-level walk
    def run(self) -> None:
        footer = self._closed()
        self.closed = footer is not None
        limit = footer[0] + _FOOTER_SIZE if footer else self.size
        pos = 8
        while True:
            pos, done = self._walk(pos, limit)
            if done:
                break
            if footer is None:
                self._cut(pos)
                break
            # a closed file whose records do not add up: corrupt framing
            if pos + 9 <= limit:
                op, length = _RECORD_HEADER.unpack_from(self.buf, pos)
            else:
                op, length = -1, 0
            if op == _FOOTER and length <= limit - pos - 9:
                what = "unexpected footer record before the end of the file"
            elif op >= 0:
                what = (
                    f"malformed {_OPCODE_NAMES.get(op, f'opcode 0x{op:02x}')} record "
                    f"(its length {length} runs past the end of the data)"
                )
            else:
                what = "malformed record (runs into the footer)"
            problem = _Problem(pos, what, kind="framing")
            self.problems.append(problem)
            if not self.skip_corrupt:
                break
            nxt = self._resync(pos)
            problem.resumed_at = nxt
            if nxt is None:
                break
            pos = nxt
        self._check_sections(footer)

    def run_span(self, start: int, end: int) -> None:
        """Walk only the records in ``[start, end)`` of a closed file: a chunk range
        (:mod:`ident.chunkranges`), which starts at a record and ends where the next
        range (or the data end record) starts. The summary's channels are known first;
        the file-wide checks (data section CRC, statistics, the chunk index against the
        chunks found) are the caller's, over all the ranges."""
        self.closed = self.span = True
        self.limit = end
        self._read_summary()
        pos, _ = self._walk(start, end)
        if pos < end:
            self.problems.append(_Problem(pos, "malformed record in a chunk range", kind="framing"))

    def _walk(self, pos: int, limit: int) -> tuple[int, bool]:
        buf = self.buf
        head = _RECORD_HEADER.unpack_from
        while pos + 9 <= limit:
            op, length = head(buf, pos)
            body = pos + 9
            if length > limit - body:
                return pos, False
            end = body + length
            if op == _MESSAGE:
                if length < _MESSAGE_HEAD_SIZE:
                    self.problems.append(_Problem(pos, "message record too short", kind="record"))
                else:
                    top = self.top
                    if top is None:
                        top = self.top = _Part(buf, [], [], [])
                        self.parts.append(top)
                    top.bodies.append(body)
                    top.data.append(buf[body + _MESSAGE_HEAD_SIZE : end])
                    top.offsets.append(pos)  # type: ignore[union-attr]
            elif op == _CHUNK:
                self.top = None
                if self.sink is not None:  # the records before this chunk are done with
                    self._release(self.released, pos)
                    self.released = pos
                self._chunk(pos, body, end)
            elif op == _MESSAGE_INDEX:
                if self.last_chunk is not None and length >= 6:
                    self.chunk_channels.setdefault(self.last_chunk, set()).add(_U16(buf, body)[0])
                    entries = min(_U32(buf, body + 2)[0], length - 6) // 16
                    counts = self.chunk_counts
                    counts[self.last_chunk] = counts.get(self.last_chunk, 0) + entries
            elif op == _SCHEMA or op == _CHANNEL:
                summary = self.data_end is not None
                try:
                    if op == _SCHEMA:
                        sid, name, encoding = _parse_schema(buf, body, end)
                        target = self.summary_schemas if summary else self.schemas
                        target.setdefault(sid, (name, encoding))
                    else:
                        cid, sid, topic, encoding = _parse_channel(buf, body, end)
                        self._add_channel(cid, (topic, encoding, sid), summary)
                except _Bad as exc:
                    kind = "summary" if summary else "data"
                    self.problems.append(_Problem(pos, f"{kind} section: {exc}", kind="record"))
            elif op == _CHUNK_INDEX:
                self._chunk_index(body, end)
            elif op == _STATISTICS:
                if length >= 8:
                    self.statistics_count = _U64(buf, body)[0]
            elif op == _DATA_END:
                if length >= 4:
                    self.data_end = (pos, _U32(buf, body)[0])
            elif op == _FOOTER:
                if buf[end : end + 8] == MAGIC and length >= _FOOTER_BODY.size:
                    self.footer = (pos, *_FOOTER_BODY.unpack_from(buf, body))
                    return end, True
                if self.closed:
                    return pos, False  # a stray footer before the real one: framing error
                if self.size - end < 8 and MAGIC.startswith(buf[end:]):
                    self.losses.append(
                        f"{self.path}: file is cut short in its closing magic; no messages lost"
                    )
                else:
                    self.problems.append(
                        _Problem(end, "no MCAP magic after the footer", kind="section")
                    )
                return end, True
            pos = end
        return pos, False

    def _chunk_index(self, body: int, end: int) -> None:
        try:
            offset, ids = _parse_chunk_index(self.buf, body, end)
        except _Bad:
            return  # the summary only helps name things; a broken one is ignored
        self.chunk_channels.setdefault(offset, set()).update(ids)
        self.chunk_index_offsets.add(offset)

    def _chunk(self, pos: int, body: int, end: int) -> None:
        self.last_chunk = pos
        self.chunks_seen.add(pos)
        if self.problems and not self.skip_corrupt:
            return  # going to raise anyway: only finish the framing walk
        schemas: dict = {}
        channels: dict = {}
        data = b""
        try:
            usize, compression, crc, rstart, rlen = _parse_chunk_head(self.buf, body, end)
            if rlen > end - rstart:
                raise _Bad(f"records length {rlen} runs past the end of the chunk")
            ahead = self.ahead.take(pos) if self.ahead is not None else None
            if self.ahead is not None:  # the next chunk is decompressed while this one is used
                self.ahead.submit(self.buf, self.limit, _after_indexes(self.buf, self.limit, end))
            if ahead is not None:
                data, actual = ahead.result()
            else:
                data, actual = _inflate_and_crc(
                    compression, self.buf[rstart : rstart + rlen], usize, crc
                )
            if len(data) != usize:
                more = "more than " if len(data) > usize else ""
                raise _Bad(
                    f"records inflate to {more}{len(data)} bytes, the chunk header says {usize}"
                )
            if crc != 0:
                if actual != crc:
                    raise _Bad(f"CRC mismatch (stored 0x{crc:08x}, computed 0x{actual:08x})")
            offsets = _indexed_offsets(self.buf, self.size, end)
            if offsets is not None:
                walked = _walk_chunk_indexed(data, schemas, channels, offsets)
                bodies, payloads, ends, error = walked
            else:
                _, bodies, payloads, error = _walk_chunk(data, schemas, channels)
                ends = None
            if error is not None:
                raise _Bad(error)
        except _Bad as exc:
            problem = _Problem(pos, str(exc))
            if isinstance(exc, _Unsupported):
                problem.error = LogReadError
            if data:  # name what it held, as far as it can be parsed
                schemas, channels = {}, {}
                _, bodies, _, error = _walk_chunk(data, schemas, channels, strict=False)
                problem.topics.update(v[0] for v in channels.values())
                if error is None:
                    problem.messages = len(bodies)
                if bodies:
                    ids = np.frombuffer(data, np.uint8)[np.asarray(bodies)[:, None] + [0, 1]]
                    problem.channel_ids.update(ids.view("<u2").ravel().tolist())
            self.problems.append(problem)
            return
        for sid, value in schemas.items():
            self.schemas.setdefault(sid, value)
        for cid, value in channels.items():
            self._add_channel(cid, value, summary=False)
        if len(bodies):
            self._add_part(_Part(data, bodies, payloads, pos, ends))

    def _read_summary(self) -> None:
        """Chunk indexes and channels from the summary (for naming and resyncing)."""
        if self.summary_read:
            return
        self.summary_read = True
        indexes, channels, schemas = _parse_summary(self.buf, self._closed())
        for offset, ids in indexes:
            self.chunk_channels.setdefault(offset, set()).update(ids)
            self.chunk_index_offsets.add(offset)
        for cid, value in channels:
            self._add_channel(cid, value, summary=True)
        for sid, value in schemas:
            self.summary_schemas.setdefault(sid, value)

    def _resync(self, pos: int) -> int | None:
        """The next chunk after ``pos`` that the summary's chunk index lists."""
        self._read_summary()
        later = sorted(o for o in self.chunk_index_offsets if o > pos)
        for offset in later:
            if offset + 9 <= self.size and self.buf[offset] == _CHUNK:
                return offset
        return None

    def _cut(self, pos: int) -> None:
        """The file ends without a footer at ``pos`` (an incomplete record or EOF)."""
        size, path = self.size, self.path
        if self.data_end is not None:
            self.losses.append(
                f"{path}: file is cut short at {size} bytes, in its summary section "
                f"(offset {pos}); no messages lost"
            )
            return
        remaining = size - pos
        if remaining == 0:
            self.losses.append(
                f"{path}: file is cut short at {size} bytes (no data end record or footer); "
                "it ends on a record boundary, but any messages the writer had not yet "
                "written are lost"
            )
            return
        op = self.buf[pos] if remaining >= 1 else None
        if op != _CHUNK or remaining < 9:
            kind = _OPCODE_NAMES.get(op, "unknown") if remaining >= 9 else "unreadable"
            self.losses.append(
                f"{path}: file is cut short at {size} bytes: lost the last {remaining} bytes "
                f"(an incomplete {kind} record at offset {pos}); messages lost: unknown"
            )
            return
        recovered, consumed, usize = 0, 0, None
        try:
            usize, compression, _, rstart, rlen = _parse_chunk_head(self.buf, pos + 9, size)
            raw = self.buf[rstart : min(size, rstart + rlen)]
            data = _inflate(compression, raw, usize, partial=True)[:usize]
            schemas: dict = {}
            channels: dict = {}
            consumed, bodies, payloads, _ = _walk_chunk(data, schemas, channels)
            for sid, value in schemas.items():
                self.schemas.setdefault(sid, value)
            for cid, value in channels.items():
                self._add_channel(cid, value, summary=False)
            if bodies:
                self._add_part(_Part(data, bodies, payloads, pos))
            recovered = len(bodies)
        except _Bad:
            pass  # the chunk header itself is cut: nothing in it can be recovered
        if usize is None:
            detail = "its header is incomplete, nothing in it can be recovered"
        else:
            detail = (
                f"recovered {recovered} complete messages from it; lost the other "
                f"{usize - consumed} of its {usize} uncompressed bytes"
            )
        self.losses.append(
            f"{path}: file is cut short at {size} bytes: the last {remaining} bytes, from "
            f"offset {pos}, are an incomplete chunk ({detail}); messages lost: unknown"
        )

    def _check_sections(self, footer: tuple[int, int, int, int] | None) -> None:
        """Data-section and summary CRCs, and the index against what was found."""
        buf = self.buf
        chunk_trouble = any(p.kind != "section" for p in self.problems)
        if self.data_end is not None and self.data_end[1] != 0 and not chunk_trouble:
            actual = zlib.crc32(memoryview(buf)[: self.data_end[0]])
            if actual != self.data_end[1]:
                self.problems.append(
                    _Problem(
                        0,
                        f"data section CRC mismatch (stored 0x{self.data_end[1]:08x}, "
                        f"computed 0x{actual:08x})",
                        kind="section",
                    )
                )
        if footer is not None and footer[3] != 0:
            start = footer[1] if 8 <= footer[1] < footer[0] else footer[0]
            actual = zlib.crc32(memoryview(buf)[start : footer[0] + 9 + 16])
            if actual != footer[3]:
                self.problems.append(
                    _Problem(
                        start,
                        f"summary section CRC mismatch (stored 0x{footer[3]:08x}, "
                        f"computed 0x{actual:08x}); its channels are not used",
                        kind="section",
                    )
                )
                self.summary_channels.clear()
                self.summary_schemas.clear()
        if not self.problems and footer is not None and self.statistics_count is not None:
            found = self.sunk + sum(len(part.bodies) for part in self.parts)
            if found != self.statistics_count:
                self.problems.append(
                    _Problem(
                        0,
                        f"the file holds {found} messages but its statistics record says "
                        f"{self.statistics_count}",
                        kind="section",
                    )
                )
        if not self.problems and footer is not None:
            missing = sorted(self.chunk_index_offsets - self.chunks_seen)
            if missing:
                self.problems.append(
                    _Problem(
                        missing[0],
                        f"the chunk index lists a chunk at offset {missing[0]} that the "
                        "data section does not contain where it says",
                        kind="section",
                    )
                )

    # -- results
    def _topics_of(self, problem: _Problem) -> str:
        ids = set(problem.channel_ids) | self.chunk_channels.get(problem.offset, set())
        topics = set(problem.topics)
        for cid in ids:
            value = self.channels.get(cid) or self.summary_channels.get(cid)
            topics.add(value[0] if value else f"channel {cid}")
        return ", ".join(sorted(topics)) if topics else "topics unknown"

    def describe(self, problem: _Problem, skipped: bool) -> str:
        path = self.path
        if problem.kind == "chunk":
            self._read_summary()
            verb = "skipped corrupt chunk" if skipped else "corrupt chunk"
            text = (
                f"{path}: {verb} at offset {problem.offset} ({self._topics_of(problem)}): "
                f"{problem.what}"
            )
            if skipped:
                n = self.chunk_counts.get(problem.offset, problem.messages)
                text += f"; {n} messages lost" if n is not None else "; messages lost: unknown"
            return text
        if problem.kind == "record":
            return f"{path}: {problem.what} at offset {problem.offset}" + (
                "; skipped it" if skipped else ""
            )
        if problem.kind == "messages":
            return f"{path}: {problem.what} (the first at offset {problem.offset})" + (
                "; skipped them" if skipped else ""
            )
        if problem.kind == "framing":
            text = f"{path}: {problem.what} at offset {problem.offset}"
            if skipped:
                if problem.resumed_at is not None:
                    text += (
                        f"; skipped {problem.resumed_at - problem.offset} bytes, "
                        f"resumed at the chunk at offset {problem.resumed_at}"
                    )
                else:
                    text += "; skipped the rest of the file"
            return text
        text = f"{path}: {problem.what}"
        return text + ("; read anyway" if skipped else "")

    def channel_map(self) -> dict[int, tuple[str, str, int]]:
        """Channel id -> (topic, encoding, schema id): data-section definitions win."""
        channels = dict(self.summary_channels)
        channels.update(self.channels)
        return channels

    def channel_table(self) -> tuple[ChannelInfo, ...]:
        """The channels, in order of first definition, with their schemas."""
        channels = self.channel_map()
        schemas = dict(self.summary_schemas)
        schemas.update(self.schemas)
        table = []
        for cid in self.channel_order:
            if cid in channels:
                topic, encoding, sid = channels[cid]
                name, sencoding = schemas.get(sid, ("", "")) if sid else ("", "")
                table.append(ChannelInfo(cid, topic, encoding, sid, name, sencoding))
        return tuple(table)

    def messages(self, strict: bool) -> Messages:
        # channel table: data-section definitions first, then the summary's
        channels = self.channel_map()

        heads, offsets, payloads = [], [], []
        for part in self.parts:
            heads.append(_heads(part.buffer, part.bodies))
            if isinstance(part.offsets, int):
                offsets.append(np.full(len(part.bodies), part.offsets, np.int64))
            else:
                offsets.append(np.asarray(part.offsets, np.int64))
            payloads.extend(part.payloads())
        head = np.concatenate(heads) if heads else np.empty(0, _MESSAGE_HEAD)
        offset = np.concatenate(offsets) if offsets else np.empty(0, np.int64)

        # messages on channels that no Channel record defines
        unknown = sorted(set(np.unique(head["channel_id"]).tolist()) - set(channels))
        if unknown:
            bad = np.isin(head["channel_id"], unknown)
            first = int(offset[np.argmax(bad)])
            self.problems.append(
                _Problem(
                    first,
                    f"{int(bad.sum())} messages refer to channel ids "
                    f"{', '.join(map(str, unknown))}, which no channel record defines",
                    kind="messages",
                )
            )
            if self.skip_corrupt:
                keep = ~bad
                head, offset = head[keep], offset[keep]
                payloads = [p for p, k in zip(payloads, keep.tolist(), strict=True) if k]

        lost = self._report(strict)

        order = np.argsort(head["log_time"], kind="stable")
        if not np.array_equal(order, np.arange(len(order))):
            head, offset = head[order], offset[order]
            payloads = [payloads[i] for i in order.tolist()]
        columns = []
        for name, dtype in (
            ("channel_id", np.uint16),
            ("sequence", np.uint32),
            ("log_time", np.uint64),
            ("publish_time", np.uint64),
        ):
            column = np.ascontiguousarray(head[name], dtype=dtype)
            column.flags.writeable = False
            columns.append(column)
        offset = np.ascontiguousarray(offset)
        offset.flags.writeable = False
        return Messages(
            path=self.path,
            channels=self.channel_table(),
            channel_id=columns[0],
            sequence=columns[1],
            log_time_ns=columns[2],
            publish_time_ns=columns[3],
            offset=offset,
            data=tuple(payloads),
            warnings=tuple(lost),
        )

    def _report(self, strict: bool, stacklevel: int = 4) -> list[str]:
        """Raise for problems, or warn about what was skipped and lost."""
        if self.problems and not self.skip_corrupt:
            problem = self.problems[0]
            raise problem.error(self.describe(problem, skipped=False))
        lost = [self.describe(p, skipped=True) for p in self.problems]
        for text in lost:
            if strict:
                raise CorruptLogError(text)
        for text in self.losses:
            if strict:
                raise LogReadError(text)
        lost += self.losses
        for text in lost:
            warnings.warn(DataLossWarning(text), stacklevel=stacklevel)
        return lost


def read_messages(
    path: str | os.PathLike, *, strict: bool = False, skip_corrupt: bool = False
) -> Messages:
    """Read every message of an MCAP file, as columns sorted by log time.

    Parameters
    ----------
    path : str or PathLike
        The MCAP file: any writer, chunked or not, zstd / lz4 / uncompressed chunks,
        with or without indexes and summary.
    strict : bool
        Raise instead of warning when anything is lost: a cut file raises
        :class:`~ident.errors.LogReadError`, a skipped chunk
        :class:`~ident.errors.CorruptLogError`.
    skip_corrupt : bool
        Skip a corrupt chunk or record (with a :class:`~ident.errors.DataLossWarning`)
        and read the rest, instead of raising :class:`~ident.errors.CorruptLogError`.

    Returns
    -------
    Messages
        The messages in log-time order (stable: equal times keep file order).

    Raises
    ------
    LogReadError
        The file is missing, empty, or not MCAP; or it is cut short and ``strict``.
    CorruptLogError
        A chunk fails its CRC or cannot be decompressed or parsed, a record is
        malformed, or a section CRC fails; the message names the file, the byte
        offset and the topics the chunk held.

    Warns
    -----
    DataLossWarning
        The file is cut short (a recorder that crashed): every complete message is
        returned, including those in the complete part of a cut chunk, and the
        warning says how many bytes were lost. Also for every chunk skipped with
        ``skip_corrupt``.

    Notes
    -----
    CRCs are checked where the writer stored them (chunk, data section, summary).
    Every length field is checked against the bytes present before it is used, and
    chunks are decompressed in bounded pieces, so a hostile file cannot make the
    reader allocate more than its chunks really decompress to.
    """
    path = os.fspath(path)
    buf = _load(path)
    if not buf:
        raise LogReadError(f"{path}: empty file")
    if buf[:8] != MAGIC:
        if len(buf) < 8 and MAGIC.startswith(bytes(buf)):
            walker = _Walker(path, buf, skip_corrupt)
            walker.losses.append(
                f"{path}: file is cut short at {len(buf)} bytes, inside its opening magic; "
                "it holds no messages"
            )
            return walker.messages(strict)
        raise LogReadError(f"{path}: not an MCAP file (invalid magic {bytes(buf[:8])!r})")
    walker = _Walker(path, buf, skip_corrupt)
    walker.run()
    return walker.messages(strict)
