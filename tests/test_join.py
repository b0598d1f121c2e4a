"""join: a recording rotated into several files is one recording, joined per entity."""

from __future__ import annotations

import xml.etree.ElementTree as ET

import pytest

import ident
from ident.cli import main
from ident.simulate import simulate
from ident.write import LogWriter

SHIPS = ["Rifter", "Tempest", "Catalyst", "Thorax"]


@pytest.fixture(scope="module")
def rotated(tmp_path_factory):
    d = tmp_path_factory.mktemp("rot")
    truth = simulate(d / "r.mcap", ships=SHIPS, noise_v=1.0, noise_x=1.0, seed=5, rotate_s=150)
    paths = [str(d / f["path"]) for f in truth.files]
    assert len(paths) == 3
    return truth, paths


def test_three_files_give_one_calibrated_result_per_ship(rotated):
    truth, paths = rotated
    (f,) = ident.identify(paths).files
    assert f.files == tuple(paths) and f.path == "+".join(paths)
    assert sorted(e.entity for e in f.entities) == sorted(truth.entities)
    for e in f.entities:
        tau_true, vmax_true = truth.entities[e.entity].configurations[()]
        hull = e.hull
        assert abs(hull.tau_s.value - tau_true) < 4 * hull.tau_s.stderr, e.entity
        assert abs(hull.vmax_mps.value - vmax_true) < 4 * hull.vmax_mps.stderr, e.entity
    d = f.to_dict()
    assert d["files"] == paths and len(d["entities"]) == len(SHIPS)


def test_separate_keeps_per_file_results(rotated):
    _, paths = rotated
    files = ident.identify(paths, separate=True).files
    assert [f.path for f in files] == paths
    assert all(f.files == () for f in files)


def test_unrelated_files_stay_separate(tmp_path):
    a, b = tmp_path / "a.mcap", tmp_path / "b.mcap"
    simulate(a, ships=["Rifter"], noise_v=1.0, seed=1)
    simulate(b, ships=["Rifter"], noise_v=1.0, seed=2, start_ns=10**12)  # 1000 s later
    files = ident.identify([a, b]).files
    assert [f.path for f in files] == [str(a), str(b)]


def test_conflicting_attributes_are_noted(rotated, tmp_path):
    _, paths = rotated
    extra = tmp_path / "late.mcap"
    # one more state of the Rifter just after the last file, declaring another mass
    truth = rotated[0]
    last_ns = truth.start_ns + round(truth.entities["rifter-1"].end_s * 1e9)
    with LogWriter(extra) as w:
        w.attributes(last_ns + 10**9, "rifter-1", mass_kg=2e6)
        for k in range(6):
            w.state(last_ns + (k + 1) * 10**9, "rifter-1", velocity=[0.0, 0.0, 0.0])
    (f,) = ident.identify([*paths, extra]).files
    (e,) = [e for e in f.entities if e.entity == "rifter-1"]
    assert any("declared mass_kg" in n and "late.mcap" in n for n in e.notes), e.notes


def test_a_bad_file_among_rotated_ones(rotated, tmp_path):
    _, paths = rotated
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(b"not an mcap file at all")
    junit = tmp_path / "j.xml"
    code = main(["check", *paths, str(bad), "--junit", str(junit)])
    assert code == 2
    root = ET.parse(junit).getroot()
    errors = [c for c in root.iter("testcase") if c.find("error") is not None]
    assert len(errors) == 1 and errors[0].get("classname") == str(bad)
    assert len(list(root.iter("testsuite"))) >= 2
