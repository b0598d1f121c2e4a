"""The command line: exit codes, one-line errors, info / ships / simulate output."""

from __future__ import annotations

import argparse
import dataclasses
import json
import re
import subprocess
import sys
import xml.etree.ElementTree as ET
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


# --------------------------------------------------------------------------- help


def _subparsers():
    from ident.cli import build_parser

    parser = build_parser()
    (sub,) = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
    return parser, sub.choices


SUBCOMMANDS = sorted(_subparsers()[1])


def test_subcommands_are_the_documented_ones():
    assert {"info", "ships", "simulate", "fit", "check", "report"} <= set(SUBCOMMANDS)


@pytest.mark.parametrize("command", SUBCOMMANDS)
def test_help_documents_every_option_and_ends_with_two_examples(command, capsys):
    with pytest.raises(SystemExit) as exc:
        main([command, "--help"])
    assert exc.value.code == 0
    out = capsys.readouterr().out
    _parser, choices = _subparsers()
    sub = choices[command]
    assert sub.description, command
    for action in sub._actions:
        if type(action).__name__ == "_Deprecated":  # old names, hidden for one release
            continue
        assert action.help and action.help != argparse.SUPPRESS, (command, action.dest)
        for opt in action.option_strings:
            assert opt in out, (command, opt)
    lines = out.rstrip("\n").splitlines()
    assert lines[-3] == "examples:", lines[-3:]
    assert all((line + " ").startswith(f"  ident {command} ") for line in lines[-2:]), lines[-2:]


def test_every_subcommand_has_a_one_line_help_in_the_overview(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["--help"])
    assert exc.value.code == 0
    out = capsys.readouterr().out
    parser, choices = _subparsers()
    (sub,) = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
    helps = {a.dest: a.help for a in sub._choices_actions}
    assert set(helps) == set(choices) and all(helps.values())
    lines = out.rstrip("\n").splitlines()
    assert lines[-3] == "examples:" and all(x.startswith("  ident ") for x in lines[-2:])


@pytest.mark.parametrize("command", ["check", "report"])
def test_threshold_help_names_every_threshold(command, capsys):
    from ident.validate import Thresholds

    with pytest.raises(SystemExit):
        main([command, "--help"])
    text = " ".join(capsys.readouterr().out.split())
    names = [f.name for f in dataclasses.fields(Thresholds)]
    assert len(names) >= 8
    for name in names:
        assert f"{name} (" in text, name


def test_check_and_report_share_the_check_options():
    _parser, choices = _subparsers()

    def opts(command):
        return {
            a.option_strings[0]: (a.help, a.metavar, a.dest)
            for a in choices[command]._actions
            if a.option_strings
        }

    check, rep = opts("check"), opts("report")
    for opt in ("--expect", "--threshold", "--config", "--junit"):
        assert check[opt] == rep[opt]


# --------------------------------------------------------------------------- exit codes


def _without_images(html: str) -> str:
    """The HTML without its embedded images (base64 can spell anything)."""
    return re.sub(r"data:image/png;base64,[A-Za-z0-9+/=]+", "data:", html)


@pytest.mark.parametrize(
    ("log", "extra", "code"),
    [
        ("rifter_ab.mcap", [], 0),
        ("euler_server.mcap", [], 1),
        ("rifter_ab.mcap", ["--threshold", "nonsense=1"], 2),
        ("rifter_ab.mcap", ["--threshold", "fit_percent_min=101"], 2),
    ],
)
def test_report_exits_as_check_does(logs_dir, tmp_path, capsys, log, extra, code):
    path = str(logs_dir / log)
    assert main(["check", "-q", path, *extra]) == code
    capsys.readouterr()
    html = tmp_path / "r.html"
    junit = tmp_path / "r.xml"
    assert main(["report", "-q", path, "-o", str(html), "--junit", str(junit), *extra]) == code
    err = capsys.readouterr().err
    if code == 2:
        assert err.count("\n") == 1 and "threshold" in err
        assert not html.exists() and not junit.exists()
    else:
        text = _without_images(html.read_text(encoding="utf-8"))
        assert ("FAIL" in text) == (code == 1)
        root = ET.parse(junit).getroot()
        assert (int(root.get("failures")) > 0) == (code == 1)
    if log == "euler_server.mcap":
        assert "integration_scheme" in text
        failed = {c.get("name") for c in root.iter("testcase") if c.find("failure") is not None}
        assert "integration_scheme" in failed


def test_report_threshold_turns_a_pass_into_a_failure(logs_dir, tmp_path, capsys):
    path = str(logs_dir / "rifter_ab.mcap")
    html = tmp_path / "r.html"
    # no comparison can pass with z_max that small: a check now fails, as it does in check
    tight = ["--threshold", "declared_rel_tol=0", "--threshold", "z_max=1e-12"]
    code_check = main(["check", "-q", path, *tight])
    code_report = main(["report", "-q", path, "-o", str(html), *tight])
    assert code_check == code_report == 1
    assert "FAIL" in _without_images(html.read_text(encoding="utf-8"))


# --------------------------------------------------------------------------- many files


@pytest.fixture()
def no_state(tmp_path):
    """A log with a command but no /ship/state: bad input."""
    from ident.write import LogWriter

    path = tmp_path / "no_state.mcap"
    with LogWriter(path) as log:
        log.command(0, "a", direction=(1, 0, 0), speed_fraction=1.0)
    return path


def test_check_reports_each_bad_file_and_keeps_the_good_ones(logs_dir, no_state, tmp_path, capsys):
    from ident.validate import CHECK_NAMES

    good = logs_dir / "rifter_ab.mcap"
    not_mcap = tmp_path / "text.mcap"
    not_mcap.write_bytes(b"this is not an mcap file")
    junit, out = tmp_path / "j.xml", tmp_path / "c.json"
    files = [str(no_state), str(good), str(not_mcap)]
    argv = ["check", "-q", *files, "--junit", str(junit), "--format", "json", "-o", str(out)]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 2 and "Traceback" not in err
    assert str(no_state) in err and "/ship/state" in err and str(not_mcap) in err
    d = json.loads(out.read_text())
    assert [f["path"] for f in d["files"]] == files
    assert [("error" in f) for f in d["files"]] == [True, False, True]
    assert d["passed"] is False
    (e,) = d["files"][1]["entities"]
    assert e["passed"] is True and len(e["checks"]) == len(CHECK_NAMES)
    root = ET.parse(junit).getroot()
    assert [s.get("name") for s in root.findall("testsuite")] == files
    errors = root.findall(".//testcase/error")
    assert len(errors) == 2 and root.get("errors") == "2"
    assert int(root.get("tests")) == len(CHECK_NAMES) + 2
    assert root.get("failures") == "0"
    assert not list(tmp_path.glob("*.partial"))


def test_check_worst_exit_code_with_a_failing_and_a_bad_file(logs_dir, no_state, capsys):
    euler = str(logs_dir / "euler_server.mcap")
    assert main(["check", "-q", euler]) == 1
    capsys.readouterr()
    assert main(["check", "-q", euler, str(no_state)]) == 2
    out, err = capsys.readouterr()
    assert err.count("\n") == 1
    assert "FAILED" in out and f"file {no_state}: error:" in out


def test_fit_reports_each_bad_file_and_fits_the_others(logs_dir, no_state, tmp_path, capsys):
    good = str(logs_dir / "rifter_ab.mcap")
    missing = str(tmp_path / "missing.mcap")
    assert main(["fit", "-q", good, str(no_state), missing, "--format", "json"]) == 2
    out, err = capsys.readouterr()
    assert err.count("\n") == 2 and str(no_state) in err and missing in err
    d = json.loads(out)
    assert [f["path"] for f in d["files"]] == [good, str(no_state), missing]
    assert sum("error" in f for f in d["files"]) == 2
    assert d["files"][0]["entities"][0]["entity"] == "rifter-1"
    assert d["files"][1]["error"]["type"] == "TopicNotFoundError"
    assert main(["fit", "-q", good, missing]) == 2
    out, err = capsys.readouterr()
    assert "rifter-1" in out and err.count("\n") == 1


def test_all_files_bad_writes_nothing(no_state, tmp_path, capsys):
    missing = tmp_path / "missing.mcap"
    junit = tmp_path / "j.xml"
    assert main(["check", str(no_state), str(missing), "--junit", str(junit)]) == 2
    out, err = capsys.readouterr()
    assert out == "" and err.count("\n") == 2
    assert not junit.exists() and not list(tmp_path.glob("*.partial"))


def test_report_with_a_bad_file_lists_it_and_exits_2(logs_dir, no_state, tmp_path, capsys):
    html = tmp_path / "r.html"
    good = str(logs_dir / "rifter_ab.mcap")
    assert main(["report", "-q", good, str(no_state), "-o", str(html)]) == 2
    assert capsys.readouterr().err.count("\n") == 1
    text = html.read_text(encoding="utf-8")
    assert "rifter-1" in text and f"{no_state}: not processed" in text
