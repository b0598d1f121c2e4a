"""The command line: exit codes, one-line errors, info / ships / simulate output."""

from __future__ import annotations

import json
import subprocess
import sys
from collections import Counter

import pytest
from mcap.reader import make_reader

from ident import __version__
from ident.cli import main


def run(argv, capsys):
    code = main(argv)
    out, err = capsys.readouterr()
    return code, out, err


def test_version(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["--version"])
    assert exc.value.code == 0
    assert capsys.readouterr().out.strip() == f"ident {__version__}"


def test_python_dash_m_ident():
    proc = subprocess.run(
        [sys.executable, "-m", "ident", "--version"], capture_output=True, text=True, check=False
    )
    assert proc.returncode == 0 and proc.stdout.strip() == f"ident {__version__}"


def test_no_command_is_usage_error(capsys):
    code, _, err = run([], capsys)
    assert code == 2 and "usage" in err


def test_unknown_option_is_one_line(capsys):
    code, _, err = run(["fit", "--bogus", "x.mcap"], capsys)
    assert code == 2
    assert err.count("\n") == 1 and "Traceback" not in err


def test_simulated_log_reads_back_identically_through_info_and_mcap(tmp_path, capsys):
    path = tmp_path / "sim.mcap"
    code, _, err = run(
        ["simulate", "-o", str(path), "--ships", "Rifter,Thorax", "--noise-v", "2", "--seed", "4"],
        capsys,
    )
    assert code == 0, err
    code, out, _ = run(["info", "--format", "json", str(path)], capsys)
    assert code == 0
    (info,) = json.loads(out)["files"]
    assert info["path"] == str(path)
    with open(path, "rb") as fh:
        reader = make_reader(fh)
        counts = Counter()
        schemas = {}
        per_entity = Counter()
        times: dict[str, list[int]] = {}
        first = None
        for schema, channel, message in reader.iter_messages(log_time_order=True):
            counts[channel.topic] += 1
            schemas[channel.topic] = schema.name
            first = message.log_time if first is None else min(first, message.log_time)
            if channel.topic == "/ship/state":
                entity = json.loads(message.data)["entity"]
                per_entity[entity] += 1
                times.setdefault(entity, []).append(message.log_time)
    assert {t["topic"]: t["messages"] for t in info["topics"]} == dict(counts)
    assert {t["topic"]: t["schema"] for t in info["topics"]} == schemas
    assert {e["entity"]: e["samples"] for e in info["entities"]} == dict(per_entity)
    for e in info["entities"]:
        assert e["t_start_s"] == pytest.approx((min(times[e["entity"]]) - first) / 1e9)
        assert e["t_end_s"] == pytest.approx((max(times[e["entity"]]) - first) / 1e9)
    code, text, _ = run(["info", str(path)], capsys)
    assert code == 0 and "rifter-1" in text and "/ship/state" in text


def test_simulate_is_deterministic(tmp_path, capsys):
    a, b = tmp_path / "a.mcap", tmp_path / "b.mcap"
    for p in (a, b):
        assert run(["simulate", "-o", str(p), "--noise-v", "3", "--seed", "9"], capsys)[0] == 0
    assert a.read_bytes() == b.read_bytes()


@pytest.mark.parametrize(
    "content, problem",
    [
        (None, "no such file"),
        (b"", "empty"),
        (b"this is not an mcap file at all", "not an MCAP file"),
    ],
)
def test_info_bad_input(tmp_path, capsys, content, problem):
    path = tmp_path / "bad.mcap"
    if content is not None:
        path.write_bytes(content)
    code, out, err = run(["info", str(path)], capsys)
    assert code == 2 and out == ""
    assert err.count("\n") == 1 and str(path) in err and problem in err
    assert "Traceback" not in err


def test_info_on_other_writers_files(data_dir, capsys):
    path = data_dir / "ros2" / "cmd_vel_only_2.mcap"
    code, out, _ = run(["info", "--format", "json", str(path)], capsys)
    assert code == 0
    (info,) = json.loads(out)["files"]
    assert {t["topic"]: t["messages"] for t in info["topics"]} == {
        "/scaled/cmd_vel": 50,
        "/vehicle/cmd_vel": 50,
    }
    assert info["entities"] == []


def test_info_keeps_file_order(logs_dir, capsys):
    files = [str(logs_dir / "orbit.mcap"), str(logs_dir / "rifter_ab.mcap")]
    code, out, _ = run(["info", "--format", "json", *files], capsys)
    assert code == 0
    assert [f["path"] for f in json.loads(out)["files"]] == files


def test_ships_json_and_text(capsys):
    code, out, _ = run(["ships", "--format", "json"], capsys)
    assert code == 0
    ships = json.loads(out)
    assert len(ships) == 20
    keys = {"name", "mass_kg", "inertia_modifier", "max_velocity_mps", "tau_s"}
    keys |= {"max_accel_mps2", "align_time_s", "flags"}
    assert all(keys <= set(s) for s in ships)
    flagged = {s["name"]: s["flags"] for s in ships if s["flags"]}
    assert set(flagged) == {"Harbinger", "Incursus", "Armageddon"}
    assert any("5.94" in f and "6.41" in f for f in flagged["Harbinger"])
    code, text, _ = run(["ships"], capsys)
    assert code == 0 and "Rifter" in text and "Harbinger" in text


def test_ships_user_catalogue(tmp_path, capsys):
    cat = tmp_path / "cat.csv"
    cat.write_text(
        "name,mass_kg,inertia_modifier,max_velocity_mps,fitting\nProbe,1100000,3.0,300,nano\n"
    )
    code, out, _ = run(["ships", "--format", "json", "--catalogue", str(cat)], capsys)
    assert code == 0
    (ship,) = json.loads(out)
    assert ship["tau_s"] == pytest.approx(3.3)
    bad = tmp_path / "bad.csv"
    bad.write_text("name,mass_kg\nProbe,1\n")
    code, _, err = run(["ships", "--catalogue", str(bad)], capsys)
    assert code == 2 and str(bad) in err and err.count("\n") == 1


def test_simulate_bad_plan(tmp_path, capsys):
    plan = tmp_path / "plan.json"
    plan.write_text('{"entities": [{"ship": "NoSuchShip", "actions": []}]}')
    code, _, err = run(["simulate", "-o", str(tmp_path / "x.mcap"), "--plan", str(plan)], capsys)
    assert code == 2 and str(plan) in err and err.count("\n") == 1
    assert not (tmp_path / "x.mcap").exists()
    assert not list(tmp_path.glob("*.partial"))
