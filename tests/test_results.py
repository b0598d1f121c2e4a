"""results and the fit result: named parameters, one copy of each number, short reprs."""

from __future__ import annotations

import json
import math

import numpy as np
import pandas as pd
import pytest

import ident
from ident import model
from ident.derive import propagate
from ident.errors import UsageError


@pytest.fixture(scope="module")
def rifter(logs_dir):
    return ident.identify(logs_dir / "rifter_ab.mcap")


def entity(result):
    ((_, e),) = result.entities()
    return e


def test_parameters_are_named_and_labelled(rifter):
    fit = entity(rifter).fit
    names = list(fit.params.index)
    assert names[:4] == [
        "tau_s[hull]",
        "tau_s[1MN Afterburner II]",
        "vmax_mps[hull]",
        "vmax_mps[1MN Afterburner II]",
    ]
    assert names[4:7] == ["v0[s0,x]", "v0[s0,y]", "v0[s0,z]"]
    assert fit.params["tau_s[hull]"] == pytest.approx(2.29405, rel=1e-5)
    assert fit.params["vmax_mps[hull]"] == pytest.approx(441.0, rel=1e-6)
    assert list(fit.bse.index) == names
    assert list(fit.cov.index) == names and list(fit.cov.columns) == names
    assert fit.cov.loc["tau_s[hull]", "tau_s[hull]"] == pytest.approx(fit.bse["tau_s[hull]"] ** 2)
    ci = fit.conf_int(0.05)
    assert list(ci.columns) == ["lower", "upper"]
    assert (ci["lower"] <= fit.params).all() and (fit.params <= ci["upper"]).all()
    assert fit.nobs == fit.n_obs == 369
    assert fit.aic < fit.bic  # log(369) > 2
    assert fit.resid is fit.residuals and fit.fittedvalues is fit.yhat
    assert fit.success is True and isinstance(fit.message, str)
    with pytest.raises(UsageError, match="alpha"):
        fit.conf_int(1.5)
    with pytest.raises(UsageError, match="no parameter 'tau'"):
        fit.index_of("tau")


def test_arrays_are_read_only_and_there_is_one_copy(rifter):
    e = entity(rifter)
    fit = e.fit
    for arr in (fit.x, fit.tau_s, fit.gain, fit.yhat, fit.residuals, fit.cov_array, fit.initial):
        assert not arr.flags.writeable
        with pytest.raises(ValueError, match="read-only"):
            arr[0] = 1.0
    assert not e.sample_segment.flags.writeable
    # the configuration reads its numbers from the fit, at explicit indices
    hull = e.hull
    assert hull.group == 0 and fit.names[hull.tau_index] == "tau_s[hull]"
    assert fit.names[hull.gain_index] == "vmax_mps[hull]"
    assert hull.tau_s.value == fit.x[hull.tau_index]
    assert e.to_dict()["configurations"][0]["tau_s"]["value"] == fit.x[hull.tau_index]
    assert e.experiment is fit.experiment


def test_a_max_uses_the_covariance(tmp_path):
    truth = ident.simulate(tmp_path / "n.mcap", "Rifter", noise_v=4.0, seed=3)
    e = entity(ident.identify(tmp_path / "n.mcap"))
    c = e.hull
    fit = e.fit
    idx = [c.tau_index, c.gain_index]
    value, se = propagate(
        lambda p: model.max_acceleration(p[1], p[0]), fit.x[idx], fit.cov_array[np.ix_(idx, idx)]
    )
    acc = c.max_accel_mps2
    assert acc.value == pytest.approx(value) and acc.stderr == pytest.approx(se)
    # tau and VMAX are correlated: ignoring it gives a different error
    t, v = c.tau_s, c.vmax_mps
    naive = math.hypot(v.stderr / t.value, v.value * t.stderr / t.value**2)
    assert abs(naive - se) > 1e-3 * se
    assert truth is not None


def test_predict_reproduces_the_fit_and_extrapolates(rifter):
    e = entity(rifter)
    fit = e.fit
    assert fit.predict() is fit.yhat
    # a fresh step from rest: the model's own step response
    t = np.linspace(0.0, 20.0, 41)
    cmd = pd.DataFrame(
        {"t_s": [0.0], "dx": [1.0], "dy": [0.0], "dz": [0.0], "speed_fraction": [1.0]}
    )
    v = fit.predict(t, cmd, initial=[0.0, 0.0, 0.0])
    tau, vmax = fit.params["tau_s[hull]"], fit.params["vmax_mps[hull]"]
    np.testing.assert_allclose(v[:, 0], model.step_velocity(t, 0.0, 0.0, vmax, tau), rtol=1e-9)
    np.testing.assert_allclose(v[:, 1:], 0.0, atol=1e-9)
    cmd["group"] = 1  # the afterburner configuration
    v_ab = fit.predict(t, cmd, initial=[0.0, 0.0, 0.0])
    ab = "1MN Afterburner II"
    expected = model.step_velocity(
        t, 0.0, 0.0, fit.params[f"vmax_mps[{ab}]"], fit.params[f"tau_s[{ab}]"]
    )
    np.testing.assert_allclose(v_ab[:, 0], expected, rtol=1e-9)
    with pytest.raises(UsageError, match="after t"):
        fit.predict(t - 1.0, cmd)
    with pytest.raises(UsageError, match="lack column"):
        fit.predict(t, cmd.drop(columns="dx"))
    with pytest.raises(TypeError):
        fit.predict(t, {"t_s": [0.0]})


def test_summary_and_to_dict(rifter):
    fit = entity(rifter).fit
    s = fit.summary()
    assert "tau_s[hull]" in s and "AIC" in s
    assert "<table>" in s._repr_html_()
    d = fit.to_dict()
    json.dumps(d, allow_nan=False)
    assert d["params"]["tau_s[hull]"] == pytest.approx(2.29405, rel=1e-5)
    assert set(d["params"]) == set(fit.names)


def test_reprs_are_one_line_per_entity(rifter, logs_dir):
    e = entity(rifter)
    r = repr(e)
    assert r.startswith("<EntityResult rifter-1: tau 2.294") and "\n" not in r
    assert "VMAX 441" in r and "2 configurations" in r
    fleet = ident.identify(logs_dir / "seed_fleet.mcap")
    text = repr(fleet)
    assert len(text) < 3000
    n = len(fleet.entities())
    assert text.count("<EntityResult") == min(n, 20)
    assert "array(" not in text and "DataFrame" not in text
    assert len(repr(e.fit).splitlines()) == 1 and len(repr(e.hull).splitlines()) == 1


def test_to_frame_has_every_estimate_with_its_error(rifter):
    df = rifter.to_frame()
    assert df.index.names == ["file", "entity", "configuration"]
    path = rifter.files[0].path
    assert list(df.index) == [
        (path, "rifter-1", "hull"),
        (path, "rifter-1", "1MN Afterburner II"),
    ]
    for col in (
        "tau_s",
        "vmax_mps",
        "max_accel_mps2",
        "dead_time_s",
        "inertia_modifier",
        "mass_kg",
        "mass_kg_from_speed",
    ):
        assert col in df.columns and col + "_stderr" in df.columns
    row = df.loc[(path, "rifter-1", "hull")]
    assert row["mass_kg"] == pytest.approx(1067000.0, rel=1e-6)
    assert row["mass_kg_from_speed"] == pytest.approx(1067000.0, rel=1e-6)
    assert row["inertia_modifier"] == pytest.approx(2.15, rel=1e-6)
    assert row["dead_time_s"] == pytest.approx(0.416667, rel=1e-5)
    assert entity(rifter).to_frame().shape[0] == 2


def test_summary_renders_as_html(rifter):
    s = rifter.summary()
    assert isinstance(s, str) and "entity rifter-1" in s
    html = rifter._repr_html_()
    assert html.count("<table>") >= 2 and "rifter-1" in html


def test_plot_returns_a_figure(rifter, tmp_path):
    from matplotlib.figure import Figure

    fig = entity(rifter).plot()
    assert isinstance(fig, Figure)
    fig.savefig(tmp_path / "fit.png")
    assert (tmp_path / "fit.png").stat().st_size > 1000


def test_table_result_names(data_dir):
    r = ident.identify_table(
        data_dir / "tclab/initial_models.csv", time="Time", input="H1", output="T1"
    )
    fit = r.entities[0].fit
    assert list(fit.params.index) == ["tau_s[T1]", "gain[T1]", "dead_time_s", "offset[T1]"]
    c = r.entities[0].configurations[0]
    assert c.gain.value == fit.params["gain[T1]"] and c.vmax_mps is None
    assert c.dead_time_s.value == fit.params["dead_time_s"]
