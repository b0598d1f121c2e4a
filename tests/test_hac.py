"""covariance: rank-deficient fits are unidentified, correlated residuals widen errors."""

from __future__ import annotations

import math

import numpy as np
import pytest

from ident import covariance as cm
from ident.fit import Experiment, fit_experiment
from ident.model import piecewise_response
from ident.pipeline import identify_table


def test_duplicate_columns_are_unidentified_and_the_rest_exact():
    rng = np.random.default_rng(0)
    a = rng.normal(size=200)
    c = rng.normal(size=200)
    c -= a * (a @ c) / (a @ a)  # orthogonal to the null direction
    J = np.c_[a, a, c]
    cov = cm.jacobian_covariance(J, 2.0)
    assert np.isinf(cov[0, 0]) and np.isinf(cov[1, 1])  # pinv would give a finite value
    assert cov[2, 2] == pytest.approx(4.0 / (c @ c), rel=1e-10)
    assert cov[0, 2] == 0.0


def test_a_column_that_changes_nothing_is_unidentified():
    J = np.c_[np.ones(10), np.zeros(10)]
    cov = cm.jacobian_covariance(J, 1.0)
    assert np.isinf(cov[1, 1]) and cov[0, 0] == pytest.approx(0.1)


def test_ill_conditioned_below_float_precision_is_unidentified():
    rng = np.random.default_rng(1)
    a = rng.normal(size=100)
    J = np.c_[a, a * (1 + 1e-13) + 1e-13 * rng.normal(size=100), rng.normal(size=100)]
    assert np.isinf(np.diag(cm.jacobian_covariance(J, 1.0))[:2]).all()
    # a merely correlated design (singular ratio far above sqrt(eps)) keeps exact errors
    J2 = np.c_[a, a + 1e-3 * rng.normal(size=100)]
    assert np.allclose(cm.jacobian_covariance(J2, 1.0), np.linalg.inv(J2.T @ J2), rtol=1e-8)


def test_fewer_residuals_than_parameters():
    J = np.arange(6.0).reshape(2, 3) + 1.0
    assert np.isinf(np.diag(cm.jacobian_covariance(J, 1.0))).all()


def test_a_gain_never_commanded_is_unidentified_in_a_fit():
    # two configurations, the second only ever commanded to stop: its gain is free
    t = np.arange(0.0, 40.0, 0.5)
    T = np.array([0.0, 2.0, 20.0])
    W = np.array([[0, 0, 0], [1, 0, 0], [0, 0, 0]], dtype=float)
    g = np.array([0, 0, 1])
    y = piecewise_response(t, T, W * 441.0, np.full(3, 2.3), np.zeros(3))["v"]
    y = y + np.random.default_rng(2).normal(0, 1.0, y.shape)
    ex = Experiment(
        t=t,
        y=y,
        measured="velocity",
        sample_stretch=np.zeros(t.size, dtype=int),
        change_times=T,
        interval_stretch=np.zeros(3, dtype=int),
        w=W,
        tau_group=np.zeros(3, dtype=int),
        gain_group=g,
        shift_group=np.full(3, -1),
        shift_bounds=np.zeros((0, 2)),
    )
    r = fit_experiment(ex)
    assert r.success
    assert math.isinf(r.gain_stderr[1])  # pinv: about 0, an exact-looking number
    assert 0 < r.gain_stderr[0] < 2 and abs(r.gain[0] - 441.0) < 5 * r.gain_stderr[0]


def _ar1(rng, n, rho, reps):
    e = np.empty((reps, n))
    e[:, 0] = rng.normal(size=reps) / math.sqrt(1 - rho**2)
    z = rng.normal(size=(reps, n))
    for i in range(1, n):
        e[:, i] = rho * e[:, i - 1] + z[:, i]
    return e


def test_newey_west_restores_coverage_under_ar1_noise():
    # linear model y = 1 + 2 x with AR(1) errors and a persistent regressor
    rng = np.random.default_rng(3)
    n, reps, rho = 400, 400, 0.8
    x = np.cumsum(rng.normal(size=n)) / 10
    J = np.c_[np.ones(n), x]
    e = _ar1(rng, n, rho, reps)
    hit_nw = hit_plain = 0
    groups = [np.arange(n)]
    for k in range(reps):
        y = 1 + 2 * x + e[k]
        beta, *_ = np.linalg.lstsq(J, y, rcond=None)
        r = y - J @ beta
        s = math.sqrt(r @ r / (n - 2))
        se_plain = math.sqrt(cm.jacobian_covariance(J, s)[1, 1])
        cov, L = cm.newey_west_covariance(J, r, groups)
        se_nw = math.sqrt(cov[1, 1])
        hit_plain += abs(beta[1] - 2) < 1.96 * se_plain
        hit_nw += abs(beta[1] - 2) < 1.96 * se_nw
    assert hit_plain / reps < 0.80  # white-noise errors are far too small
    # measured 0.88: much closer to 0.95, short of it (the Bartlett kernel's known
    # small-sample bias, one reason the segment jackknife is the default)
    assert hit_nw / reps > 0.85


def test_white_residuals_keep_the_plain_errors():
    rng = np.random.default_rng(4)
    r = rng.normal(size=600)
    assert not cm.residual_whiteness(r, [np.arange(600)])[2]
    assert cm.andrews_bandwidth(r, [np.arange(600)]) < 3


@pytest.mark.parametrize("name", ["initial_models.csv", "validation.csv"])
def test_tclab_errors_are_widened_and_say_so(name):
    fr = identify_table(f"tests/data/tclab/{name}", time="Time", input="H1", output="T1")  # noqa: E501
    e = fr.entities[0]
    assert e.fit.stderr_method == "segment_jackknife"
    assert e.to_dict()["stderr_method"] == "segment_jackknife"
    assert any("standard errors widened" in n for n in e.notes)


def test_tclab_runs_agree_within_their_intervals():
    taus = []
    for name in ("initial_models.csv", "validation.csv"):
        fr = identify_table(f"tests/data/tclab/{name}", time="Time", input="H1", output="T1")
        taus.append(fr.entities[0].hull.tau_s)
    (a, b) = taus
    assert a.value == pytest.approx(175.5, abs=1.0) and b.value == pytest.approx(162.6, abs=1.0)
    # the difference is within its 95 % interval (and each interval holds the other's
    # value's neighbourhood): before widening it was 14 standard errors
    z = abs(a.value - b.value) / math.hypot(a.stderr, b.stderr)
    assert z < 1.96
