"""chunkranges: a large file read in chunk ranges gives exactly the whole file's tables.

The ranges of :mod:`ident.chunkranges` (one Dask task each, :mod:`ident.distread`)
are read here in one process, against :func:`ident.read.read_log` of the whole file;
and everything that could make them differ must send the file back to one
whole-file read: a small file, a cut one, a corrupt chunk, a data CRC that does not
match.
"""

from __future__ import annotations

import importlib.util
import struct
import warnings
import zlib

import pytest
from conftest import require

from ident.chunkranges import (
    entity_order,
    join_pieces,
    plan_ranges,
    ranges_agree,
    read_range,
)
from ident.read import read_log


@pytest.fixture(scope="module")
def fleet_log(tmp_path_factory):
    """Six ships with ticks (format 1.1), noisy, in 64 KiB zstd chunks."""
    from ident.simulate import simulate

    path = tmp_path_factory.mktemp("ranges") / "fleet.mcap"
    names = ["Rifter", "Thorax", "Ferox", "Omen", "Incursus", "Merlin"]
    simulate(path, ships=names, noise_v=1.0, noise_x=5.0, seed=3, tick_field=True)
    return path


def _read_all(plan):
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a clean range warns about nothing
        return [read_range(plan, k) for k in range(len(plan.spans))]


def _assert_same(reads, whole):
    names = entity_order(reads)
    assert names == list(whole.entities)
    for name in names:
        joined = join_pieces(name, [r.log.entities[name] for r in reads if name in r.names])
        local = whole.entities[name]
        for table in ("states", "commands", "modules"):
            a, b = getattr(joined, table), getattr(local, table)
            assert list(a.columns) == list(b.columns), (name, table)
            assert a.dtypes.tolist() == b.dtypes.tolist(), (name, table)
            assert a.index.equals(b.index) and a.equals(b), (name, table)
        assert joined.attributes == local.attributes


def test_ranges_give_the_whole_files_tables(fleet_log):
    size = fleet_log.stat().st_size
    plan = plan_ranges(fleet_log, range_bytes=size // 6)
    assert plan is not None and len(plan.spans) >= 4
    # the ranges tile the data section: from after the magic to the data end record
    assert plan.spans[0][0] == 8 and plan.spans[-1][1] == plan.data_end
    assert all(a[1] == b[0] for a, b in zip(plan.spans, plan.spans[1:], strict=False))
    whole = read_log(fleet_log)
    assert plan.t0_ns == whole.t0_ns
    reads = _read_all(plan)
    assert all(r.clean for r in reads) and ranges_agree(plan, reads)
    assert sum(r.messages for r in reads) == sum(t.messages for t in whole.topics)
    assert all("tick" in e.states.columns for e in whole.entities.values())
    _assert_same(reads, whole)


def test_small_cut_and_foreign_files_are_read_whole(fleet_log, tmp_path):
    size = fleet_log.stat().st_size
    assert plan_ranges(fleet_log, range_bytes=size // 2 + 1) is None  # not two ranges
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(fleet_log.read_bytes()[: size // 2])  # no footer, no summary
    assert plan_ranges(cut, range_bytes=1000) is None
    foreign = tmp_path / "foreign.mcap"
    foreign.write_bytes(b"not an mcap file" * 1000)
    assert plan_ranges(foreign, range_bytes=1000) is None
    assert plan_ranges(tmp_path / "missing.mcap", range_bytes=1000) is None


def test_a_corrupt_chunk_makes_the_ranges_disagree(fleet_log, tmp_path):
    size = fleet_log.stat().st_size
    plan = plan_ranges(fleet_log, range_bytes=size // 6)
    data = bytearray(fleet_log.read_bytes())
    chunk = plan.chunks[len(plan.chunks) // 2]
    data[chunk + 200] ^= 0xFF  # inside its compressed records
    bad = tmp_path / "corrupt.mcap"
    bad.write_bytes(bytes(data))
    plan = plan_ranges(bad, range_bytes=size // 6)
    assert plan is not None  # the summary is intact: planned
    reads = [read_range(plan, k) for k in range(len(plan.spans))]
    assert sum(not r.clean for r in reads) == 1
    assert not ranges_agree(plan, reads)  # so it is read whole, which names the chunk


def _with_data_crc(src, dst, delta: int = 0):
    """``src`` with its data end record holding the data section's CRC (plus ``delta``)."""
    data = bytearray(src.read_bytes())
    plan = plan_ranges(src, range_bytes=len(data) // 6)
    crc = (zlib.crc32(bytes(data[: plan.data_end])) + delta) & 0xFFFFFFFF
    struct.pack_into("<I", data, plan.data_end + 9, crc)
    dst.write_bytes(bytes(data))
    return dst


def test_a_stored_data_crc_is_checked_over_the_ranges(fleet_log, tmp_path):
    require(
        importlib.util.find_spec("zlib_ng") is not None,
        "a stored data CRC over chunk ranges needs zlib-ng: pip install -e '.[dask]'",
    )
    size = fleet_log.stat().st_size
    good = _with_data_crc(fleet_log, tmp_path / "crc.mcap")
    plan = plan_ranges(good, range_bytes=size // 6)
    assert plan is not None and plan.data_crc != 0
    reads = _read_all(plan)
    assert ranges_agree(plan, reads)  # combined from the ranges' CRCs
    _assert_same(reads, read_log(good))
    wrong = _with_data_crc(fleet_log, tmp_path / "wrong.mcap", delta=1)
    plan = plan_ranges(wrong, range_bytes=size // 6)
    assert not ranges_agree(plan, _read_all(plan))
