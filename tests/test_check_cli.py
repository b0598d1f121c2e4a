"""`ident check` through ``main(argv)``: exit codes 0/1/2, JSON, JUnit, --expect, config."""

from __future__ import annotations

import json
import xml.etree.ElementTree as ET

import pytest

from ident.cli import main
from ident.validate import CHECK_NAMES


@pytest.fixture(scope="module")
def logs(tmp_path_factory):
    """A good noisy Rifter log from `ident simulate`, and its Euler-server twin."""
    d = tmp_path_factory.mktemp("check")
    common = ["--ships", "Rifter", "--noise-v", "5", "--noise-x", "5", "--seed", "11"]
    good, euler = d / "good.mcap", d / "euler.mcap"
    assert main(["simulate", "-o", str(good), *common]) == 0
    assert main(["simulate", "-o", str(euler), "--scheme", "euler", *common]) == 0
    return good, euler


def _json(capsys):
    return json.loads(capsys.readouterr().out)


def test_good_trace_exits_0_with_a_clean_junit(logs, tmp_path, capsys):
    good, _ = logs
    junit = tmp_path / "ok.xml"
    assert main(["check", str(good), "--junit", str(junit), "-q"]) == 0
    out = capsys.readouterr().out
    assert "ident check: passed" in out
    for name in CHECK_NAMES:
        assert name in out
    root = ET.parse(junit).getroot()
    assert root.get("failures") == "0" and not root.findall(".//failure")
    assert int(root.get("tests")) == len(CHECK_NAMES)


def test_json_output_shape(logs, capsys):
    good, _ = logs
    assert main(["check", str(good), "--format", "json", "-q"]) == 0
    d = _json(capsys)
    assert d["passed"] is True
    (f,) = d["files"]
    assert f["path"] == str(good)
    (e,) = f["entities"]
    assert e["entity"] == "rifter-1" and e["passed"] is True
    assert [c["name"] for c in e["checks"]] == list(CHECK_NAMES)
    for c in e["checks"]:
        assert set(c) == {"name", "value", "threshold", "passed", "detail"}
        assert c["passed"] in (True, None)


def test_euler_twin_exits_1_and_junit_matches(logs, tmp_path, capsys):
    good, euler = logs
    junit, out = tmp_path / "ident.xml", tmp_path / "report.json"
    argv = ["check", str(good), str(euler), "--format", "json", "-o", str(out)]
    assert main([*argv, "--junit", str(junit), "-q"]) == 1
    assert capsys.readouterr().out == ""
    d = json.loads(out.read_text())
    assert d["passed"] is False
    assert [f["entities"][0]["passed"] for f in d["files"]] == [True, False]
    checks = {c["name"]: c for c in d["files"][1]["entities"][0]["checks"]}
    assert checks["integration_scheme"]["passed"] is False
    assert "Euler" in checks["integration_scheme"]["detail"]
    failed = {name for name, c in checks.items() if c["passed"] is False}

    root = ET.parse(junit).getroot()
    good_suite, euler_suite = root.findall("testsuite")
    assert good_suite.get("name") == str(good) and good_suite.get("failures") == "0"
    cases = euler_suite.findall("testcase")
    assert {tc.get("name") for tc in cases if tc.find("failure") is not None} == failed
    assert {tc.get("classname") for tc in cases} == {"rifter-1"}
    assert int(root.get("failures")) == len(root.findall(".//testcase/failure")) == len(failed)


def test_heating_system_table_exits_1(data_dir, capsys):
    path = data_dir / "daisy" / "heating_system.csv"
    code = main(["check", str(path), "--time-col", "t", "--input-col", "u", "--output-col", "y",
                 "--format", "json"])  # fmt: skip
    assert code == 1
    checks = {c["name"]: c for c in _json(capsys)["files"][0]["entities"][0]["checks"]}
    assert checks["whiteness"]["passed"] is False
    assert checks["model_order"]["passed"] is False
    assert checks["declared_attributes"]["passed"] is None


def test_expect_catalogue(logs, tmp_path, capsys):
    good, _ = logs
    ok = tmp_path / "fleet.csv"
    ok.write_text("name,mass_kg,inertia_modifier,max_velocity_mps\nRifter,1067000,2.15,441\n")
    assert main(["check", str(good), "--expect", str(ok), "-q"]) == 0
    assert "catalogue Rifter" in capsys.readouterr().out
    other = tmp_path / "other.csv"
    other.write_text("name,mass_kg,inertia_modifier,max_velocity_mps\nMerlin,997000,2.36,335\n")
    assert main(["check", str(good), "--expect", str(other), "--format", "json", "-q"]) == 1
    checks = {c["name"]: c for c in _json(capsys)["files"][0]["entities"][0]["checks"]}
    assert "not in the expected catalogue" in checks["declared_attributes"]["detail"]


def test_threshold_flags_and_config(logs, tmp_path, capsys):
    good, _ = logs
    config = tmp_path / "pyproject.toml"
    config.write_text("[tool.ident.check]\nfit_percent_min = 99.9\n")
    assert main(["check", str(good), "--config", str(config), "-q"]) == 1
    capsys.readouterr()
    assert main(["check", str(good), "--config", str(config),
                 "--threshold", "fit_percent_min=50", "-q"]) == 0  # fmt: skip


@pytest.mark.parametrize(
    ("extra", "match"),
    [
        (["--threshold", "z_max=abc"], "z_max = 'abc' is not a number"),
        (["--threshold", "bogus=1"], "unknown threshold 'bogus'"),
        (["--config", "/nonexistent/pyproject.toml"], "cannot read the configuration"),
        (["--format", "yaml"], "invalid choice"),
    ],
)
def test_bad_usage_exits_2(logs, capsys, extra, match):
    good, _ = logs
    assert main(["check", str(good), *extra]) == 2
    err = capsys.readouterr().err
    assert match in err
    assert err.count("\n") == 1 and "Traceback" not in err


def test_bad_input_exits_2_and_writes_nothing(tmp_path, capsys):
    junit = tmp_path / "ident.xml"
    missing = tmp_path / "missing.mcap"
    assert main(["check", str(missing), "--junit", str(junit)]) == 2
    assert str(missing) in capsys.readouterr().err
    assert not junit.exists()
    empty = tmp_path / "empty.mcap"
    empty.write_bytes(b"")
    assert main(["check", str(empty)]) == 2


def test_a_crash_inside_a_check_exits_3_with_one_line(logs, monkeypatch, capsys):
    import ident.validate as validate

    good, _ = logs

    def broken(*args):
        raise IndexError("injected fault")

    monkeypatch.setattr(validate, "_check_whiteness", broken)
    assert main(["check", str(good), "-q"]) == 3
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err
    assert "internal error" in err and "whiteness" in err and "injected fault" in err
    assert main(["--debug", "check", str(good), "-q"]) == 3
    err = capsys.readouterr().err
    assert "Traceback" in err and "IndexError: injected fault" in err


def test_a_state_at_the_end_of_time_is_not_an_internal_error(tmp_path, capsys):
    """Regression (found by the fuzz test once crashes stopped passing as failed checks):
    one state logged at 2**64 - 1 ns made the scheme check build 1.8e10 ticks."""
    import importlib.util
    import sys
    from pathlib import Path

    fuzz = Path(__file__).resolve().parent / "fuzz" / "seeds.py"
    spec = importlib.util.spec_from_file_location("ident_fuzz_seeds_cli", fuzz)
    seeds = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = seeds
    spec.loader.exec_module(seeds)
    messages = seeds.flight(position=True)
    i = next(j for j, m in enumerate(messages) if m[0] == "/ship/state")
    messages[i] = (messages[i][0], 2**64 - 1, messages[i][2])
    path = tmp_path / "late.mcap"
    path.write_bytes(seeds.write_raw(messages))
    assert main(["check", str(path), "-q"]) in (0, 1)
    assert "internal error" not in capsys.readouterr().err
