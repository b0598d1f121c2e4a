"""atomic: outputs appear whole or not at all."""

from __future__ import annotations

import pytest

from ident.atomic import atomic_open, write_atomic
from ident.errors import IdentError, OutputError


def test_writes_text_and_bytes(tmp_path):
    p = tmp_path / "out.txt"
    write_atomic(p, "héllo\n")
    assert p.read_text(encoding="utf-8") == "héllo\n"
    write_atomic(p, b"\x00\x01")
    assert p.read_bytes() == b"\x00\x01"
    assert sorted(x.name for x in tmp_path.iterdir()) == ["out.txt"]


def test_a_failure_inside_leaves_the_old_file_and_no_temporary(tmp_path):
    p = tmp_path / "out.bin"
    p.write_bytes(b"old")
    with pytest.raises(ZeroDivisionError), atomic_open(p) as fh:
        fh.write(b"new, half")
        1 / 0  # noqa: B018
    assert p.read_bytes() == b"old"
    assert sorted(x.name for x in tmp_path.iterdir()) == ["out.bin"]


def test_an_unwritable_place_is_an_output_error(tmp_path):
    target = tmp_path / "missing-dir" / "out.json"
    with pytest.raises(OutputError, match="missing-dir.*cannot write output") as info:
        write_atomic(target, "{}")
    assert isinstance(info.value, IdentError) and isinstance(info.value, OSError)
    assert not target.parent.exists()


def test_mode_is_checked(tmp_path):
    with pytest.raises(ValueError, match="mode"), atomic_open(tmp_path / "x", "a"):
        pass
