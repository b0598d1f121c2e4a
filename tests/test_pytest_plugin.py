"""The pytest plugin (pytest --ident-logs) and ident.testing.assert_first_order."""

from __future__ import annotations

import importlib
import math
import shutil
import sys
from pathlib import Path

import pytest

from ident.testing import assert_first_order

pytest_plugins = ["pytester"]

ROOT = Path(__file__).resolve().parents[1]
LOGS = ROOT / "logs"
#: The plugin is named explicitly: the pytest11 entry point exists only once the
#: package is reinstalled, and its name is the module's, so both load one plugin.
PLUGIN = ("-p", "ident.pytest_plugin", "-p", "no:cacheprovider")


def _flights(pytester: pytest.Pytester, *, bad: bool = False) -> Path:
    flights = pytester.mkdir("flights")
    shutil.copy(LOGS / "rifter_ab.mcap", flights / "rifter_ab.mcap")
    shutil.copy(LOGS / "euler_server.mcap", flights / "euler_server.mcap")
    if bad:
        (flights / "broken.mcap").write_bytes(b"this is not an MCAP file\n")
    return flights


def test_good_and_euler_recordings_become_one_item_per_entity_and_check(pytester):
    _flights(pytester)
    result = pytester.runpytest_subprocess(*PLUGIN, "--ident-logs", "flights", "-rA")
    # rifter_ab: 8 checks pass; euler_server: 5 pass, 3 fail (the Euler update biases
    # tau, so the module masses and the declared attributes disagree too)
    result.assert_outcomes(passed=13, failed=3)
    assert result.ret == pytest.ExitCode.TESTS_FAILED
    result.stdout.fnmatch_lines_random(
        [
            "PASSED flights/rifter_ab.mcap::rifter-1::integration_scheme",
            "PASSED flights/euler_server.mcap::rifter-1::fit_percent",
            "FAILED flights/euler_server.mcap::rifter-1::integration_scheme*",
            "FAILED flights/euler_server.mcap::rifter-1::declared_attributes*",
            "FAILED flights/euler_server.mcap::rifter-1::module_mass_consistency*",
        ]
    )
    # the failure shows the check's detail: verdict line, value, threshold, file
    result.stdout.fnmatch_lines(
        [
            "*integration_scheme FAILED for entity 'rifter-1': Euler update detected*",
            "  value:     900000",
            "  threshold: 3.5",
            "  file:      flights/euler_server.mcap",
        ]
    )
    assert "Traceback" not in result.stdout.str()


def test_bad_file_is_one_failing_item_naming_it_and_ini_options_apply(pytester):
    _flights(pytester, bad=True)
    # an expected catalogue without the Rifter: declared_attributes fails for both
    # recordings; z_max 1e6 accepts the Euler recording's z-tests and leaves both
    # integration schemes undecided (skipped, with the reason)
    (pytester.path / "ships.csv").write_text(
        "name,mass_kg,inertia_modifier,max_velocity_mps\nMerlin,997000,2.36,335\n"
    )
    # the recordings lie outside testpaths: they are collected all the same
    pytester.makeini(
        "[pytest]\ntestpaths = tests\nident_logs = flights\nident_expect = ships.csv\n"
        "ident_thresholds =\n    z_max=1e6\n"
    )
    pytester.mkdir("tests")
    (pytester.path / "tests" / "test_server.py").write_text("def test_server():\n    pass\n")
    result = pytester.runpytest_subprocess(*PLUGIN, "-rA")
    result.assert_outcomes(passed=13, failed=3, skipped=2)
    result.stdout.fnmatch_lines_random(
        [
            "FAILED flights/broken.mcap::log*",
            "FAILED flights/rifter_ab.mcap::rifter-1::declared_attributes*",
            "FAILED flights/euler_server.mcap::rifter-1::declared_attributes*",
            "SKIPPED [[]1[]] flights/euler_server.mcap*: integration_scheme does not apply*",
            "SKIPPED [[]1[]] flights/rifter_ab.mcap*: integration_scheme does not apply*",
            "ident cannot check this recording: *broken.mcap: not an MCAP file*",
            "*declared_attributes FAILED for entity 'rifter-1':*'Rifter' is not in the expected*",
        ]
    )
    # the command line comes after the ini file: the default z_max fails the Euler log
    # as without the ini (and the catalogue still fails the good one)
    result = pytester.runpytest_subprocess(*PLUGIN, "--ident-threshold", "z_max=3.5")
    result.assert_outcomes(passed=13, failed=5)


def test_explicit_paths_select_what_runs(pytester):
    _flights(pytester)
    pytester.makepyfile(test_unit="def test_unit():\n    pass\n")
    # a recording named on the command line runs alone
    result = pytester.runpytest_subprocess(
        *PLUGIN, "flights/rifter_ab.mcap", "--ident-logs", "flights"
    )
    result.assert_outcomes(passed=8)
    # with only the ini option, running one test file does not run the recordings
    pytester.makeini("[pytest]\nident_logs = flights\n")
    result = pytester.runpytest_subprocess(*PLUGIN, "test_unit.py")
    result.assert_outcomes(passed=1)


def test_plugin_is_inert_without_logs(pytester):
    _flights(pytester)
    pytester.makepyfile(
        test_inert="""
        import sys

        def test_nothing_of_ident_is_imported():
            assert "ident.validate" not in sys.modules
            assert "ident.thresholds" not in sys.modules
        """
    )
    result = pytester.runpytest_subprocess(*PLUGIN, "-W", "error")
    result.assert_outcomes(passed=1)
    result.stdout.fnmatch_lines(["collected 1 item"])
    assert "ident:" not in result.stdout.str()


def test_usage_errors_are_one_line_and_exit_4(pytester):
    _flights(pytester)
    result = pytester.runpytest_subprocess(*PLUGIN, "--ident-logs", "nowhere")
    assert result.ret == pytest.ExitCode.USAGE_ERROR
    result.stderr.fnmatch_lines(["*--ident-logs: no such file or folder: *nowhere*"])
    result = pytester.runpytest_subprocess(
        *PLUGIN, "--ident-logs", "flights", "--ident-threshold", "z_mx=4"
    )
    assert result.ret == pytest.ExitCode.USAGE_ERROR
    result.stderr.fnmatch_lines(["*unknown threshold 'z_mx'*"])


def test_entry_point_is_declared_in_pyproject():
    if sys.version_info >= (3, 11):
        import tomllib
    else:  # pragma: no cover - Python 3.10
        tomllib = pytest.importorskip("tomli")
    data = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))
    entry_points = data["project"]["entry-points"]["pytest11"]
    assert entry_points == {"ident.pytest_plugin": "ident.pytest_plugin"}
    module = importlib.import_module(entry_points["ident.pytest_plugin"])
    assert callable(module.pytest_addoption) and callable(module.pytest_configure)


# --------------------------------------------------------------------------- assert_first_order


def test_assert_first_order_passes_with_expected_values():
    report = assert_first_order(
        LOGS / "rifter_ab.mcap",
        tau_s=2.294,
        vmax_mps=(441.0, 0.5),
        inertia_modifier=2.15,
        mass_kg=1.067e6,
    )
    assert report.passed
    # the afterburner configuration: tau = 2.15 * (1.067e6 + 0.5e6) / 1e6 = 3.369 s
    assert_first_order(LOGS / "rifter_ab.mcap", modules="1MN Afterburner II", tau_s=(3.369, 0.001))


def test_assert_first_order_lists_every_failed_check():
    with pytest.raises(AssertionError) as info:
        assert_first_order(LOGS / "euler_server.mcap")
    msg = str(info.value)
    assert "(3 problem(s))" in msg
    assert "entity rifter-1: integration_scheme FAILED (value 900000, threshold 3.5)" in msg
    assert "Euler update detected" in msg
    assert "module_mass_consistency FAILED" in msg and "declared_attributes FAILED" in msg
    assert "whiteness" not in msg


def test_assert_first_order_reports_a_value_off_its_tolerance():
    # an Euler server steps v by the factor 1 - dt/tau per tick, which the exact model
    # reads as tau' = -dt / ln(1 - dt/tau): 1.7466 s for the Rifter's 2.294 s
    tau_true = 1.067e6 * 2.15 / 1e6
    tau_euler = -1.0 / math.log(1.0 - 1.0 / tau_true)
    failed = ["integration_scheme", "declared_attributes", "module_mass_consistency"]
    with pytest.raises(AssertionError) as info:
        assert_first_order(LOGS / "euler_server.mcap", ignore=failed, tau_s=2.294)
    msg = str(info.value)
    assert "(1 problem(s))" in msg
    assert "tau_s (hull): fitted 1.7466" in msg and "expected 2.294 ± 0.0229" in msg
    # ignoring those checks and expecting the biased value passes
    assert_first_order(LOGS / "euler_server.mcap", ignore=failed, tau_s=(tau_euler, 1e-6))
    # thresholds are keywords too: a huge z_max accepts the Euler log's z-tests
    assert_first_order(LOGS / "euler_server.mcap", z_max=1e6)


def test_assert_first_order_rejects_unknown_keywords_and_configurations():
    with pytest.raises(TypeError, match="unknown keyword.*tua_s"):
        assert_first_order(LOGS / "rifter_ab.mcap", tua_s=2.294)
    with pytest.raises(TypeError, match="unknown check"):
        assert_first_order(LOGS / "rifter_ab.mcap", ignore=["whitenes"])
    with pytest.raises(AssertionError, match=r"no such configuration.*hull, 1MN Afterburner II"):
        assert_first_order(LOGS / "rifter_ab.mcap", modules="100MN Afterburner", tau_s=3.0)


def test_assert_first_order_on_a_table(data_dir):
    # TCLab heater: published FOPDT fit K 0.920, tau 175 s, dead time 15.6 s. A real
    # heater (heater block and sensor in series) is not first order: whiteness and model
    # order reject the model, and only those two checks apply to a table
    from ident.pipeline import identify

    result = identify(data_dir / "tclab/initial_models.csv", time="Time", input="H1", output="T1")
    expected = dict(gain=(0.920, 0.03), tau_s=(175.18, 9.0), dead_time_s=(15.62, 2.0))
    with pytest.raises(AssertionError) as info:
        assert_first_order(result, **expected)
    msg = str(info.value)
    assert "(2 problem(s))" in msg
    assert "entity T1: whiteness FAILED" in msg and "entity T1: model_order FAILED" in msg
    report = assert_first_order(result, ignore=["whiteness", "model_order"], **expected)
    assert report.entity("T1").check("fit_percent").passed
