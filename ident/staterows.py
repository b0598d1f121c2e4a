"""The ``/ship/state`` rows of a streamed log, gathered per entity as they are decoded.

:mod:`ident.columns` decodes the states in batches (file order) into rows of seven
float64 values -- the log time (its uint64 bits, until the file's first time is
known), then ``vx vy vz x y z`` -- and hands each batch to :class:`StateRows`. Every
:data:`GROUP` rows, the rows are sorted by entity (a stable radix sort: file order is
kept within an entity) and each entity's rows are copied into that entity's list of
blocks; the batch is then dropped. At the end each entity's blocks are joined into
one (k, 7) array that its table is a view of, the times sorted (stable) where they
were not in order and turned into float seconds in place. So memory holds the
output rows, one group, and one entity's join; no table-wide sort or scatter.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from ident.logdata import _STATE_COLUMNS

__all__ = ["GROUP", "StateRows"]

#: rows gathered before they are sorted out to their entities
GROUP = 1 << 18

_COLUMNS = pd.Index(_STATE_COLUMNS)
_NO_TIME = np.iinfo(np.uint64).max
_NO_POSITION = np.iinfo(np.int64).max


class StateRows:
    """Per-entity ``/ship/state`` rows (see the module docstring)."""

    def __init__(self) -> None:
        self.blocks: dict[int, list[np.ndarray]] = {}  # entity code -> (k, 7) blocks
        self.ticks: dict[int, list[np.ndarray | None]] = {}  # aligned with blocks
        self.ticked = False  # some state carries the optional tick (format 1.1)
        #: per entity code: log time and file position of its first state
        self.first_time = np.full(0, _NO_TIME, np.uint64)
        self.first_position = np.full(0, _NO_POSITION, np.int64)
        #: the queued rows, written in place (:meth:`reserve`): one group's worth,
        #: reused from group to group (fresh memory for each would cost page faults)
        self.buffer: np.ndarray | None = None
        self.n_pending = 0  # rows of the buffer in use
        self.pending: list[tuple] = []  # (codes, positions, ticks or None) per batch

    def reserve(self, n: int) -> np.ndarray:
        """Where the next batch's ``n`` rows are to be written (then :meth:`add`)."""
        if self.buffer is None or self.n_pending + n > len(self.buffer):
            self.group()
            if self.buffer is None or n > len(self.buffer):
                self.buffer = np.empty((max(n, GROUP), 7))
        return self.buffer[self.n_pending : self.n_pending + n]

    def add(
        self, rows: np.ndarray, codes: np.ndarray, position: np.ndarray, tick: np.ndarray | None
    ) -> None:
        """Queue a decoded batch: ``rows`` (n, 7) float64 with the log time's bits in
        column 0 (the array :meth:`reserve` gave, filled; anything else is copied
        there), the entity ``codes``, the messages' file ``position`` and the
        ``tick`` column (None where no message of the batch has one)."""
        n = len(rows)
        at = self.reserve(n)
        if not (at.base is rows.base is self.buffer and at.ctypes.data == rows.ctypes.data):
            at[...] = rows
        self.pending.append((codes, position, tick))
        self.n_pending += n
        if tick is not None:
            self.ticked = True
        if self.n_pending >= GROUP:
            self.group()

    def add_grouped(self, codes: np.ndarray, fields: dict) -> None:
        """Take a batch a worker sorted by entity (:func:`ident.jsonbatch.decode_pieces`):
        ``fields["rows"]`` holds the rows of entity ``codes[i]`` up to
        ``fields["ends"][i]``. Its rows are handed out as views (no copy; the batch
        stays in memory until the tables are made)."""
        self.group()  # anything queued goes first: file order
        self._grow(int(codes.max()) + 1 if len(codes) else 0)
        rows, ends, tick = fields["rows"], fields["ends"].tolist(), fields["tick"]
        if tick is not None:
            self.ticked = True
        blocks, ticks = self.blocks, self.ticks
        a = 0
        for code, b in zip(codes.tolist(), ends, strict=True):
            if code in blocks:
                blocks[code].append(rows[a:b])
                ticks[code].append(None if tick is None else tick[a:b])
            else:
                blocks[code] = [rows[a:b]]
                ticks[code] = [None if tick is None else tick[a:b]]
            a = b
        self._firsts(codes, fields["earliest"], fields["first"])

    def _grow(self, n_codes: int) -> None:
        if n_codes > len(self.first_time):
            grow = n_codes - len(self.first_time)
            self.first_time = np.concatenate([self.first_time, np.full(grow, _NO_TIME, np.uint64)])
            self.first_position = np.concatenate(
                [self.first_position, np.full(grow, _NO_POSITION, np.int64)]
            )

    def _firsts(self, present: np.ndarray, earliest: np.ndarray, first: np.ndarray) -> None:
        """Keep each entity's first state: its earliest time, first in the file."""
        known_time, known_position = self.first_time[present], self.first_position[present]
        better = (earliest < known_time) | ((earliest == known_time) & (first < known_position))
        self.first_time[present[better]] = earliest[better]
        self.first_position[present[better]] = first[better]

    def group(self) -> None:
        """Sort the queued rows out to their entities."""
        if not self.pending:
            return
        pending, self.pending = self.pending, []
        rows, self.n_pending = self.buffer[: self.n_pending], 0
        if len(pending) == 1:
            codes, position, tick = pending[0]
        else:
            codes = np.concatenate([p[0] for p in pending])
            position = np.concatenate([p[1] for p in pending])
            if any(p[2] is not None for p in pending):
                tick = np.concatenate(
                    [np.full(len(p[0]), np.nan) if p[2] is None else p[2] for p in pending]
                )
            else:
                tick = None
        del pending
        n_codes = int(codes.max()) + 1
        self._grow(n_codes)
        keys = codes.astype(np.uint16) if n_codes <= 1 << 16 else codes
        order = np.argsort(keys, kind="stable")
        counts = np.bincount(codes, minlength=n_codes)
        present = np.flatnonzero(counts)
        ends = np.cumsum(counts[present])
        starts = ends - counts[present]
        # each entity's first state here: its earliest time, the first row with it
        times = rows.view(np.uint64)[:, 0].take(order)
        earliest = np.minimum.reduceat(times, starts)
        at = np.flatnonzero(times == np.repeat(earliest, counts[present]))
        at = at[np.searchsorted(at, starts)]
        self._firsts(present, earliest, position.take(order[at]))
        # each entity's rows gathered straight into a block of its own (the group
        # goes when this ends); take is 2-3x faster than fancy indexing for (n, 7)
        for code, a, b in zip(present.tolist(), starts.tolist(), ends.tolist(), strict=True):
            rows_of = order[a:b]
            self.blocks.setdefault(code, []).append(rows.take(rows_of, axis=0))
            self.ticks.setdefault(code, []).append(None if tick is None else tick.take(rows_of))

    def tables(self, t0_ns: int) -> dict[int, pd.DataFrame]:
        """Each entity's state table (uses the rows up: each entity's blocks go as its
        table is made), times in float s from ``t0_ns``."""
        self.group()
        self.buffer = None
        t0 = np.uint64(t0_ns)
        out = {}
        for code in sorted(self.blocks):
            blocks = self.blocks.pop(code)
            lengths = [len(b) for b in blocks]
            rows = np.concatenate(blocks) if len(blocks) > 1 else blocks[0].copy()
            del blocks
            times = rows.view(np.uint64)[:, 0]
            order = None
            if len(rows) > 1 and bool((times[1:] < times[:-1]).any()):
                order = np.argsort(times, kind="stable")
                rows = rows.take(order, axis=0)
                times = rows.view(np.uint64)[:, 0]
            rows[:, 0] = (times - t0).astype(np.float64) / 1e9
            frame = pd.DataFrame(rows, columns=_COLUMNS, copy=False)
            ticks = self.ticks.pop(code)
            if self.ticked:  # format 1.1's optional server tick, NaN where absent
                tick = np.concatenate(
                    [
                        np.full(k, np.nan) if t is None else t
                        for k, t in zip(lengths, ticks, strict=True)
                    ]
                )
                frame["tick"] = tick if order is None else tick[order]
            out[code] = frame
        return out
