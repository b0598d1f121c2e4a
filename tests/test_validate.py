"""validate: every check on good data and on the faults it exists to catch.

Data come from the project's own model (``ident.model``) and simulator, with known
parameters and seeded noise, and from the DaISy heating system (a real process that
is not first order). Expensive identifications are module-scoped fixtures.
"""

from __future__ import annotations

import dataclasses
import importlib.util
import json
import math
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from ident import model
from ident.errors import ConfigError, IdentError
from ident.pipeline import identify_entity, identify_table
from ident.read import read_log
from ident.results import FileResult, Identification
from ident.ships import Ship
from ident.simulate import simulate
from ident.validate import (
    CHECK_NAMES,
    Thresholds,
    fit_percent,
    load_thresholds,
    residual_acf,
    validate_entity,
    validate_identification,
)

ROOT = Path(__file__).resolve().parents[1]
RIFTER_ATTRS = {
    "type_name": "Rifter",
    "mass_kg": 1067000.0,
    "inertia_modifier": 2.15,
    "max_velocity_mps": 441.0,
}


# --------------------------------------------------------------------------- helpers


def tick_tables(actions, n_ticks, tau, vmax, *, tau2=None, scheme="exact", noise_v=0.0,
                noise_x=0.0, seed=0, attributes=None):  # fmt: skip
    """State and command tables of a 1 s-tick server, made with ``ident.model``.

    ``actions``: (t_issued_s, direction, fraction), acting from the next tick.
    ``tau2``: a second first-order lag in series (a second-order system).
    """
    rng = np.random.default_rng(seed)
    update = model.exact_update if scheme == "exact" else model.euler_update
    v, x, v1, x1 = np.zeros(3), np.zeros(3), np.zeros(3), np.zeros(3)
    V, X = [v], [x]
    u = np.zeros(3)
    rows = []
    for t_c, d, f in actions:
        d = np.asarray(d, float)
        n = np.linalg.norm(d)
        rows.append((t_c, *(d / n if n else d), f, "goto" if f else "stop"))
    for k in range(n_ticks):
        for t_c, *d, f, _ in rows:
            if math.ceil(t_c - 1e-9) == k:
                u = np.asarray(d) * f * vmax
        if tau2 is None:
            v, x = update(v, x, u, 1.0, tau)
        else:
            v1, x1 = model.exact_update(v1, x1, u, 1.0, tau)
            v, x = model.exact_update(v, x, v1, 1.0, tau2)
        V.append(v)
        X.append(x)
    V = np.array(V) + noise_v * rng.standard_normal((n_ticks + 1, 3))
    X = np.array(X) + noise_x * rng.standard_normal((n_ticks + 1, 3))
    states = pd.DataFrame(
        np.column_stack([np.arange(n_ticks + 1.0), V, X]),
        columns=["t_s", "vx", "vy", "vz", "x", "y", "z"],
    )
    commands = pd.DataFrame(rows, columns=["t_s", "dx", "dy", "dz", "speed_fraction", "mode"])
    modules = pd.DataFrame(
        columns=["t_s", "module", "active", "mass_addition_kg", "thrust_n", "speed_factor"]
    )
    return states, commands, modules, dict(attributes or {})


STEPS = [(0.3, (1, 0, 0), 1.0), (20.0, (0, 0, 0), 0.0), (39.3, (0, 0.6, 0.8), 0.5),
         (60.0, (0, 0, 0), 0.0)]  # fmt: skip


def simulated(tmp_path_factory, name, ship="Rifter", **kwargs):
    """(EntityResult, states) of the one entity of a simulated log, read back from MCAP."""
    path = tmp_path_factory.mktemp("logs") / f"{name}.mcap"
    simulate(path, ship, **kwargs)
    log = read_log(path)
    (entity, e), *_ = log.entities.items()
    er = identify_entity(entity, e.states, e.commands, e.modules, e.attributes)
    return er, e.states


def verdicts(validation):
    return {c.name: c.passed for c in validation.checks}


@pytest.fixture(scope="module")
def good(tmp_path_factory):
    return simulated(tmp_path_factory, "good", noise_v=5.0, noise_x=5.0, seed=11)


@pytest.fixture(scope="module")
def euler(tmp_path_factory):
    return simulated(tmp_path_factory, "euler", scheme="euler", noise_v=5.0, noise_x=5.0, seed=11)


@pytest.fixture(scope="module")
def plates(tmp_path_factory):
    return simulated(tmp_path_factory, "plates", plates_kg=300_000.0, noise_v=5.0, noise_x=5.0,
                     seed=12)  # fmt: skip


@pytest.fixture(scope="module")
def heating(data_dir):
    path = data_dir / "daisy" / "heating_system.csv"
    return identify_table(path, time="t", input="u", output="y")


# --------------------------------------------------------------------------- good data


def test_good_noisy_trace_passes_everything(good):
    er, states = good
    v = validate_entity(er, states=states)
    assert [c.name for c in v.checks] == list(CHECK_NAMES)
    assert v.passed, v.summary()
    # the default scenario exercises every check
    assert all(p is True for p in verdicts(v).values()), v.summary()
    assert "exact" in v.check("integration_scheme").detail


def test_noise_free_trace_passes_with_its_floors(tmp_path_factory):
    er, states = simulated(tmp_path_factory, "clean")
    assert er.fit.sigma < 1e-9
    v = validate_entity(er, states=states)
    assert all(p is True for p in verdicts(v).values()), v.summary()
    assert "noise-free" in v.check("whiteness").detail
    assert "noise-free" in v.check("model_order").detail


def test_model_helper_reproduces_the_fit(good, heating):
    from ident.validate import _stretch_response

    for er in (good[0], heating.entities[0]):
        ex, fit = er.experiment, er.fit
        out = _stretch_response(ex, fit, 0, ex.t)
        key = "x" if ex.measured == "position" else "v"
        np.testing.assert_allclose(out[key], fit.yhat, rtol=1e-10, atol=1e-9)


def test_without_positions_the_declared_tau_names_the_scheme(good, euler):
    def velocity_only(er):
        return dataclasses.replace(er, states=None)  # no raw states: positions unknown

    v = validate_entity(velocity_only(good[0]))
    assert v.check("integration_scheme").passed is True
    assert "per-tick factor" in v.check("integration_scheme").detail
    v = validate_entity(velocity_only(euler[0]))
    check = v.check("integration_scheme")
    assert check.passed is False and "Euler update detected" in check.detail


# --------------------------------------------------------------------------- faults


def test_euler_server_fails_integration_scheme(euler):
    er, states = euler
    v = validate_entity(er, states=states)
    check = v.check("integration_scheme")
    assert check.passed is False
    assert check.data["scheme"] == "euler"
    assert "positions" in check.detail
    assert not v.passed


def test_euler_velocity_only_without_declaration_is_not_applicable():
    st, cm, md, _ = tick_tables(STEPS, 80, 2.294, 441.0, scheme="euler", noise_v=3.0, seed=4)
    st = st.assign(x=np.nan, y=np.nan, z=np.nan)  # a velocity-only log
    check = validate_entity(identify_entity("e", st, cm, md)).check("integration_scheme")
    assert check.passed is None
    assert "geometric" in check.detail


def test_second_order_lag_is_rejected():
    st, cm, md, at = tick_tables(STEPS, 80, 2.0, 441.0, tau2=0.8, noise_v=3.0, noise_x=3.0,
                                 seed=2)  # fmt: skip
    er = identify_entity("lag2", st, cm, md, at)
    v = validate_entity(er, states=st)
    assert v.check("model_order").passed is False or v.check("whiteness").passed is False
    assert v.check("model_order").value > 10.0
    assert not v.passed


def test_first_order_tick_table_passes():
    st, cm, md, at = tick_tables(STEPS, 80, 2.294, 441.0, noise_v=3.0, noise_x=3.0, seed=2,
                                 attributes=RIFTER_ATTRS)  # fmt: skip
    v = validate_entity(identify_entity("s", st, cm, md, at), states=st)
    assert v.passed, v.summary()


def test_plates_with_bare_hull_declared_fail_declared_attributes(plates):
    er, states = plates
    v = validate_entity(er, states=states)
    check = v.check("declared_attributes")
    assert check.passed is False
    assert "tau (hull)" in check.detail
    # the motion itself is first order and self-consistent
    for name in ("whiteness", "module_mass_consistency", "integration_scheme", "symmetry"):
        assert v.check(name).passed is True, v.summary()


def test_asymmetric_acceleration_fails_symmetry():
    """A server with one time constant to speed up (2.3 s) and another to slow down (3 s)."""
    rng = np.random.default_rng(5)
    st, cm, md, _ = tick_tables(STEPS, 80, 2.3, 300.0)
    v, u, out = np.zeros(3), np.zeros(3), [np.zeros(3)]
    for k in range(80):
        for t_c, d, f in STEPS:
            if math.ceil(t_c - 1e-9) == k:
                d = np.asarray(d, float)
                u = d / (np.linalg.norm(d) or 1.0) * f * 300.0
        tau = 2.3 if np.linalg.norm(u) > np.linalg.norm(v) else 3.0
        v, _ = model.exact_update(v, np.zeros(3), u, 1.0, tau)
        out.append(v)
    st[["vx", "vy", "vz"]] = np.array(out) + 1.0 * rng.standard_normal((81, 3))
    check = validate_entity(identify_entity("asym", st, cm, md)).check("symmetry")
    assert check.passed is False, check.detail
    assert "accelerating" in check.detail


def test_shared_start_is_the_fit_model(good):
    """One simulation per entity: the split Jacobian gives the fit's own and each axis's."""
    from ident.checkrefit import FitModel
    from ident.response import Layout, simulate_experiment

    er, _ = good
    ex, fit = er.experiment, er.fit
    shared = FitModel(ex, fit)
    assert shared.split() is not None  # the scenario accelerates and decelerates
    y, J = shared.joint_output()
    y_ref, J_ref = simulate_experiment(ex, Layout(ex), np.array(fit.x, float), want_jac=True)
    np.testing.assert_array_equal(y, y_ref)
    np.testing.assert_allclose(J, J_ref, rtol=1e-12, atol=1e-12 * np.abs(J_ref).max())
    for a in range(ex.k):
        exa = dataclasses.replace(ex, y=ex.y[:, [a]], w=ex.w[:, [a]])
        theta_a, y_a, J_a = shared.axis_output(a)
        ya_ref, Ja_ref = simulate_experiment(exa, Layout(exa), theta_a, want_jac=True)
        np.testing.assert_allclose(y_a, ya_ref, rtol=1e-13, atol=1e-12)
        np.testing.assert_allclose(J_a, Ja_ref, rtol=1e-12, atol=1e-12 * np.abs(Ja_ref).max())


def test_refits_stop_at_the_full_tolerance_optimum(good, monkeypatch):
    """The Gauss--Newton stop lands within 1e-4 standard errors of the optimiser's own
    stop, in fewer evaluations."""
    from ident import checkrefit as cr

    er, _ = good
    ex, fit = er.experiment, er.fit
    shared = cr.FitModel(ex, fit)
    ex2, _, start = shared.split()
    problems = [(ex2, start, shared.split_output())]
    for a in range(ex.k):
        theta_a, y_a, J_a = shared.axis_output(a)
        problems.append((dataclasses.replace(ex, y=ex.y[:, [a]], w=ex.w[:, [a]]), theta_a,
                         (y_a, J_a)))  # fmt: skip
    quick = [cr.refit_from(e, th, st)[0] for e, th, st in problems]
    monkeypatch.setattr(cr, "_REFIT_GN_SE", -1.0)  # the optimiser's own tests only
    full = [cr.refit_from(e, th)[0] for e, th, _ in problems]
    stopped = ["Gauss-Newton" in q.message for q in quick]
    # the x axis alone barely informs the module configuration's tau (its standard
    # error is huge): that refit runs to the optimiser's own stop, the rest stop at
    # the Gauss--Newton test
    assert stopped == [True, False, True, True], [q.message for q in quick]
    for q, f, gn in zip(quick, full, stopped, strict=True):
        assert q.success and f.success
        if not gn:  # the same path as without a start
            np.testing.assert_array_equal(q.x, f.x)
            continue
        assert q.nfev < f.nfev
        se = np.asarray(f.tau_stderr)
        gap = np.abs(np.asarray(q.tau_s) - np.asarray(f.tau_s)) / se
        assert gap.max() < 2e-4, gap
        np.testing.assert_allclose(q.tau_stderr, f.tau_stderr, rtol=1e-4)


def test_gauss_newton_step_is_the_least_squares_solution():
    from ident.checkrefit import gauss_newton

    rng = np.random.default_rng(3)
    J = rng.standard_normal((500, 4)) * np.array([1e-3, 1.0, 1e3, 5.0])
    J = np.column_stack([J, np.zeros(500)])  # an all-zero column is left out
    r = rng.standard_normal(500) + J[:, :4] @ np.array([2.0, -1.0, 0.5, 3.0])
    x = np.linalg.lstsq(J[:, :4], r, rcond=None)[0]
    res = r - J[:, :4] @ x
    reduction, sse = gauss_newton(J, r, residual=True)
    assert sse == pytest.approx(res @ res, rel=1e-10)
    assert reduction == pytest.approx(r @ r - res @ res, rel=1e-10)
    assert math.isnan(gauss_newton(J * np.nan, r)[0])


def test_heating_system_is_rejected(heating):
    er = heating.entities[0]
    v = validate_entity(er)
    assert not v.passed
    assert v.check("whiteness").passed is False
    assert v.check("model_order").passed is False
    for name in ("symmetry", "module_mass_consistency", "declared_attributes",
                 "integration_scheme", "align_time"):  # fmt: skip
        assert v.check(name).passed is None
        assert "ship-only" in v.check(name).detail


# --------------------------------------------------------------------------- catalogue


def _ship(name="Rifter", mass=1067000.0, inertia=2.15, vmax=441.0):
    return Ship(name, mass, inertia, vmax)


def test_expected_catalogue_by_type_name(good):
    er, _ = good
    ident_ = Identification((FileResult("a.mcap", (er,)),))
    ok = validate_identification(ident_, expect=[_ship()])
    assert ok.passed, ok.summary()
    assert "catalogue Rifter" in ok.files[0].entities[0].checks[5].detail
    wrong = validate_identification(ident_, expect=[_ship(vmax=400.0)])
    assert not wrong.passed
    missing = validate_identification(ident_, expect=[_ship("Merlin")])
    check = missing.files[0].entities[0].checks[5]
    assert check.passed is False and "not in the expected catalogue" in check.detail


def test_catalogue_rounding_is_allowed():
    from ident.validate import _rounding_tol

    assert _rounding_tol(2.15) == pytest.approx(0.005 / 2.15)
    assert _rounding_tol(0.081) == pytest.approx(0.0005 / 0.081)
    assert _rounding_tol(1067000.0) == pytest.approx(0.5 / 1067000.0)
    assert _rounding_tol(8.6e-05) == pytest.approx(0.5e-6 / 8.6e-05)
    assert _rounding_tol(441.0) == pytest.approx(0.5 / 441.0)


# --------------------------------------------------------------------------- report forms


def test_report_json_junit_and_summary(good, euler, heating):
    files = (
        FileResult("good.mcap", (good[0],)),
        FileResult("euler.mcap", (euler[0],)),
        FileResult("heating.csv", heating.entities),
    )
    report = validate_identification(Identification(files))
    assert not report.passed
    d = report.to_dict()
    text = json.dumps(d, allow_nan=False)
    assert json.loads(text) == d
    assert set(d) == {"passed", "files"}
    for f in d["files"]:
        assert set(f) == {"path", "entities"}
        for e in f["entities"]:
            assert set(e) == {"entity", "passed", "checks"}
            assert [c["name"] for c in e["checks"]] == list(CHECK_NAMES)
            for c in e["checks"]:
                assert set(c) == {"name", "value", "threshold", "passed", "detail"}
                assert c["passed"] in (True, False, None)
    assert [f["entities"][0]["passed"] for f in d["files"]] == [True, False, False]

    root = ET.fromstring(report.to_junit())
    assert root.tag == "testsuites"
    suites = root.findall("testsuite")
    assert [s.get("name") for s in suites] == ["good.mcap", "euler.mcap", "heating.csv"]
    n_fail = n_skip = n_cases = 0
    for suite, fv in zip(suites, report.files, strict=True):
        cases = suite.findall("testcase")
        checks = [c for e in fv.entities for c in e.checks]
        assert len(cases) == len(checks) == int(suite.get("tests"))
        for case, c in zip(cases, checks, strict=True):
            assert case.get("name") == c.name
            assert (case.find("failure") is not None) == (c.passed is False)
            assert (case.find("skipped") is not None) == (c.passed is None)
        fails = sum(c.find("failure") is not None for c in cases)
        skips = sum(c.find("skipped") is not None for c in cases)
        assert int(suite.get("failures")) == fails and int(suite.get("skipped")) == skips
        assert suite.get("errors") == "0"
        n_fail, n_skip, n_cases = n_fail + fails, n_skip + skips, n_cases + len(cases)
    assert (int(root.get("failures")), int(root.get("skipped")), int(root.get("tests"))) == (
        n_fail,
        n_skip,
        n_cases,
    )
    assert (n_fail == 0) == report.passed
    failure = root.find(".//testcase[@name='integration_scheme']/failure")
    assert failure.get("type") == "ident.check.integration_scheme"
    assert "Euler" in failure.get("message")
    assert root.find(".//testcase[@name='integration_scheme']").get("classname") == "rifter-1"

    text = report.summary()
    assert "FAILED" in text and "integration_scheme" in text and "euler.mcap" in text
    assert str(report) == text


def test_unfitted_entity_fails_with_its_reason():
    from ident.pipeline import _empty_result

    er = _empty_result("ghost", "1 usable sample(s); at least 3 are needed", {})
    v = validate_entity(er)
    assert not v.passed
    assert v.check("fit_percent").passed is False
    assert "at least 3" in v.check("fit_percent").detail
    assert all(c.passed is None for c in v.checks[1:])


def test_a_check_that_crashes_is_an_internal_error_not_a_verdict(good, monkeypatch):
    import ident.validate as validate
    from ident.errors import InternalError

    def broken(*args):
        raise ZeroDivisionError("boom")

    monkeypatch.setattr(validate, "_check_align", broken)
    with pytest.raises(InternalError, match="check align_time crashed.*ZeroDivisionError: boom"):
        validate_entity(good[0], states=good[1])


def test_check_api_on_a_result_and_on_a_path(good, euler, tmp_path):
    from ident.validate import check

    er, _ = good
    result = check(er)
    assert result.passed and result.thresholds == Thresholds()
    with pytest.raises(dataclasses.FrozenInstanceError):
        result.files = ()
    frame = result.to_frame()
    assert list(frame.index.names) == ["file", "entity", "check"]
    assert list(frame.columns) == ["value", "threshold", "passed", "verdict", "detail"]
    assert len(frame) == len(CHECK_NAMES)
    assert frame.xs("rifter-1", level="entity").index.get_level_values("check").tolist() == list(
        CHECK_NAMES
    )
    assert set(frame["passed"]) <= {True, None}
    assert result.entity("rifter-1").check("whiteness") == result.files[0].entities[0].checks[1]
    assert len(repr(result)) < 200 and "passed" in repr(result)
    assert ET.fromstring(result.to_junit().split("\n", 1)[1]).get("failures") == "0"
    assert result.to_dict()["passed"] is True
    # thresholds as a mapping (dashes for underscores, as --threshold takes them)
    strict = check(euler[0], {"z-max": 3.5, "scheme_tol": 0.1})
    assert strict.passed is False
    assert strict.entity("rifter-1").check("integration_scheme").passed is False
    assert "FAILED" in repr(strict)
    # from paths, with the CLI's options
    path = tmp_path / "euler.mcap"
    simulate(path, "Rifter", scheme="euler", noise_v=5.0, noise_x=5.0, seed=11)
    by_path = check(path)
    assert by_path.files[0].path == str(path)
    assert by_path.entity("rifter-1", str(path)).check("integration_scheme").passed is False
    with pytest.raises(KeyError):
        by_path.entity("nobody")
    with pytest.raises(TypeError):
        check(42)
    with pytest.raises(TypeError):
        check(er, "z_max=3")
    with pytest.raises(ConfigError, match="unknown threshold 'zmax'"):
        check(er, {"zmax": 3})


def test_configurations_map_to_fit_groups_by_module_set(good):
    from ident.checkmodel import config_groups

    er, _ = good
    groups = config_groups(er, er.experiment)
    labels = {c.modules for c in er.configurations}
    assert set(groups) == labels and groups[()] == 0
    # the mapping is by label: it holds whatever the fitted numbers are
    shifted = dataclasses.replace(er.fit, x=er.fit.x * 1.5 + 1.0)
    assert config_groups(dataclasses.replace(er, fit=shifted), er.experiment) == groups
    (mod,) = [m for m in labels if m]
    assert groups[mod] == 1


def test_fit_percent_is_matlabs():
    y = np.array([0.0, 1.0, 2.0, 3.0])
    assert fit_percent(y, y) == 100.0
    assert fit_percent(y, np.full(4, y.mean())) == pytest.approx(0.0)
    assert fit_percent(y, y + 0.5) == pytest.approx(100 * (1 - 1.0 / math.sqrt(5.0)))
    assert fit_percent(np.c_[y, [np.nan, 1, 1, 2]], np.c_[y, [5, 1, 1, 2]]) == 100.0
    assert math.isnan(fit_percent(np.ones(3), np.ones(3)))


def test_residual_acf_for_the_figure():
    rng = np.random.default_rng(0)
    e = rng.standard_normal(400)
    lags, acf, bound = residual_acf(e)
    assert lags.tolist() == list(range(1, 26))
    assert acf.shape == (25,)
    assert bound == pytest.approx(2.58 / 20.0)
    lags, acf, bound = residual_acf(np.column_stack([e, np.r_[e[1:], e[0]]]), nlags=5)
    assert acf.shape == (5, 2) and bound.shape == (2,)
    ar = np.zeros(400)
    for i in range(1, 400):
        ar[i] = 0.9 * ar[i - 1] + e[i]
    assert residual_acf(ar, 1)[1][0] > 0.8


# --------------------------------------------------------------------------- thresholds


def test_default_thresholds_and_overrides(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    th = load_thresholds()
    assert th == Thresholds()
    th = load_thresholds(overrides=["z_max=4", "fit-percent-min=80", "whiteness_lags=20"])
    assert (th.z_max, th.fit_percent_min, th.whiteness_lags) == (4.0, 80.0, 20)
    assert isinstance(th.whiteness_lags, int)


def test_thresholds_from_pyproject(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "pyproject.toml").write_text(
        '[project]\nname = "server"\n\n[tool.ident.check]\nz_max = 4.5\nwhiteness_alpha = 0.001\n'
    )
    th = load_thresholds()
    assert (th.z_max, th.whiteness_alpha) == (4.5, 0.001)
    # overrides win over the file
    assert load_thresholds(overrides=["z_max=3"]).z_max == 3.0
    # a pyproject.toml without the table is simply not configuration
    (tmp_path / "pyproject.toml").write_text('[project]\nname = "ident-check"\n')
    assert load_thresholds() == Thresholds()


def test_thresholds_from_config_file(tmp_path):
    plain = tmp_path / "check.toml"
    plain.write_text("fit_percent_min = 75\n")
    assert load_thresholds(config=plain).fit_percent_min == 75.0
    pyproject = tmp_path / "other.toml"
    pyproject.write_text("[tool.ident.check]\nmodel_order_bic = 20\n")
    assert load_thresholds(config=pyproject).model_order_bic == 20.0


@pytest.mark.parametrize(
    ("content", "overrides", "match"),
    [
        ("[tool.ident.check]\nzmax = 3\n", [], r"\[tool.ident.check\].*unknown threshold 'zmax'"),
        ("[tool.ident.check]\nz_max = 'high'\n", [], r"z_max = 'high' is not a number"),
        ("[tool.ident.check]\nwhiteness_alpha = 2\n", [], r"whiteness_alpha.*\(0, 1\)"),
        ("[tool.other]\nx = 1\n", [], r"no \[tool.ident.check\] table"),
        ("z_max = [1\n", [], r"invalid TOML"),
        ("", ["nonsense=1"], r"--threshold nonsense=1: unknown threshold 'nonsense'"),
        ("", ["z_max"], r"expected NAME=VALUE"),
        ("", ["z_max=-1"], r"z_max: expected a positive number"),
        ("", ["whiteness_lags=2.5"], r"whole number"),
        ("", ["rel_floor=nan"], r"finite"),
    ],
)
def test_bad_thresholds_are_one_line_config_errors(tmp_path, content, overrides, match):
    config = tmp_path / "pyproject.toml"
    config.write_text(content)
    with pytest.raises(ConfigError, match=match) as info:
        load_thresholds(config=config, overrides=overrides)
    assert isinstance(info.value, IdentError)
    assert "\n" not in str(info.value)
    if content:
        assert str(config) in str(info.value)


def test_missing_config_file(tmp_path):
    with pytest.raises(ConfigError, match="cannot read the configuration"):
        load_thresholds(config=tmp_path / "absent.toml")


def test_thresholds_change_verdicts(good):
    er, states = good
    strict = Thresholds(fit_percent_min=99.9)
    v = validate_entity(er, strict, states=states)
    assert v.check("fit_percent").passed is False
    assert v.check("fit_percent").threshold == 99.9


# --------------------------------------------------------------------------- false alarms


def _benchmark():
    path = ROOT / "benchmarks" / "false_alarms.py"
    spec = importlib.util.spec_from_file_location("false_alarms", path)
    module = importlib.util.module_from_spec(spec)
    sys.modules.setdefault("false_alarms", module)
    spec.loader.exec_module(module)
    return module


@pytest.mark.slow
def test_false_alarms_on_good_ships():
    """A reduced run of benchmarks/false_alarms.py (the full one: >= 200 ships).

    At the target rate of 2 %, 4 or more failures among 40 ships happen with
    probability 0.8 %; the seed is fixed, so this guards against regressions.
    """
    bench = _benchmark()
    trials = bench.run(40, seed=2024)
    failed = [(t.ship, t.failed) for t in trials if t.failed]
    assert len(failed) <= 3, failed
