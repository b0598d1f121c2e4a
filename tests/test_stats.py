"""Tests of ident.stats: the statistical formulas shared by every stage."""

from __future__ import annotations

import math

import numpy as np
import pytest

from ident import stats


def test_information_criteria_are_the_gaussian_profile_likelihood():
    # n ln(SSE/n) + 2k and + k ln n, computed by hand for SSE = 8, n = 4, k = 3
    assert stats.aic(8.0, 4, 3) == pytest.approx(4 * math.log(2.0) + 6)
    assert stats.bic(8.0, 4, 3) == pytest.approx(4 * math.log(2.0) + 3 * math.log(4))
    assert stats.information_criteria(8.0, 4, 3) == (stats.aic(8.0, 4, 3), stats.bic(8.0, 4, 3))
    # the floor: two noise-free fits differ by their penalties only
    a1 = stats.bic(1e-30, 100, 3, sse_floor=1e-12)
    a2 = stats.bic(1e-25, 100, 5, sse_floor=1e-12)
    assert a2 - a1 == pytest.approx(2 * math.log(100))
    assert math.isfinite(stats.aic(0.0, 10, 1))
    with pytest.raises(ValueError):
        stats.aic(1.0, 0, 1)


def test_ljung_box_closed_form_of_an_alternating_series():
    # e = +1, -1, ... (N even): mean 0, R(0) = N, R(k) = (-1)^k (N - k), so
    # Q = N (N + 2) sum_k ((N - k)/N)^2 / (N - k) = (N + 2)/N * sum_k (N - k).
    # N = 10, lags 1..3: 1.2 * (9 + 8 + 7) = 28.8 (derived by hand, independent of code).
    e = np.tile([1.0, -1.0], 5)
    assert stats.ljung_box(e, 3) == pytest.approx(28.8, rel=1e-12)
    np.testing.assert_allclose(stats.acf(e, 3), [-0.9, 0.8, -0.7])


def test_ljung_box_matches_a_plain_transcription_of_the_1978_formula():
    rng = np.random.default_rng(3)
    e = rng.standard_normal(57) + 4.0
    n, h = e.size, 10
    d = e - e.mean()
    q = 0.0
    for k in range(1, h + 1):
        rk = sum(d[t] * d[t + k] for t in range(n - k)) / sum(x * x for x in d)
        q += rk * rk / (n - k)
    assert stats.ljung_box(e, h) == pytest.approx(n * (n + 2) * q, rel=1e-12)


def test_ljung_box_pvalue_against_the_chi_square_table():
    # Published chi-square table (e.g. NIST/SEMATECH e-Handbook, table 1.3.6.7.4):
    # upper 5 % points 18.307 (10 dof) and 37.652 (25 dof); upper 1 %: 44.314 (25 dof).
    assert stats.ljung_box_pvalue(18.307, 10) == pytest.approx(0.05, abs=2e-5)
    assert stats.ljung_box_pvalue(37.652, 25) == pytest.approx(0.05, abs=2e-5)
    assert stats.ljung_box_critical(0.01, 25) == pytest.approx(44.314, abs=1e-3)


def test_ljung_box_level_on_white_noise():
    # 2000 white series of 200: Q over 25 lags exceeds its 5 % point about 5 % of the time
    rng = np.random.default_rng(0)
    crit = stats.ljung_box_critical(0.05, 25)
    rate = np.mean([stats.ljung_box(rng.standard_normal(200), 25) > crit for _ in range(2000)])
    assert 0.03 < rate < 0.08  # the chi-square approximation is slightly liberal at N=200


def test_ljung_box_needs_more_values_than_lags():
    with pytest.raises(ValueError, match="more than 25"):
        stats.ljung_box(np.ones(25), 25)


def test_signal_scale_and_noise_floor():
    y = np.c_[[0.0, 2.0, np.nan, 4.0], [1.0, 1.0, 1.0, 1.0]]
    # column 0: deviations -2, 0, 2; column 1: zeros; over 7 finite entries
    assert stats.signal_scale(y) == pytest.approx(math.sqrt(8.0 / 7.0))
    assert stats.signal_scale(np.full(5, 3.0)) == 3.0  # constant: RMS about zero
    assert stats.signal_scale(np.zeros(4)) == 1.0
    assert stats.signal_scale(np.full(3, np.nan)) == 1.0
    assert stats.noise_floor(y) == pytest.approx(1e-6 * math.sqrt(8.0 / 7.0))


def test_is_noise_free_is_the_relative_floor():
    y = np.linspace(0.0, 441.0, 50)
    floor = 1e-6 * stats.signal_scale(y)
    assert stats.is_noise_free(floor, y)
    assert not stats.is_noise_free(floor * 1.01, y)
    assert stats.is_noise_free(0.0, y)
    assert not stats.is_noise_free(1e-3, y, rel=1e-9)


def test_robust_scale_is_normal_consistent_and_resists_outliers():
    rng = np.random.default_rng(1)
    x = rng.normal(5.0, 2.0, 200_000)
    assert stats.robust_scale(x) == pytest.approx(2.0, rel=0.01)
    x[:40_000] = 1e9  # a fifth outliers
    assert stats.robust_scale(x) < 4.0
    assert stats.robust_scale([1.0, -1.0, 3.0], center=False) == pytest.approx(stats.MAD_TO_SIGMA)
    assert math.isnan(stats.robust_scale([np.nan]))
