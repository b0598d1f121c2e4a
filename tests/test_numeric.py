"""numeric: the shared finite / positive-finite helpers."""

from __future__ import annotations

import math

import numpy as np
import pytest

from ident.errors import CatalogueError, InvalidDataError
from ident.numeric import finite_or_none, is_positive_finite, require_positive_finite


def test_finite_or_none():
    assert finite_or_none(3) == 3.0 and isinstance(finite_or_none(3), float)
    assert finite_or_none(np.float32(1.5)) == 1.5
    for bad in (None, math.nan, math.inf, -math.inf):
        assert finite_or_none(bad) is None


@pytest.mark.parametrize(
    ("value", "ok"),
    [
        (1.0, True),
        (7, True),
        (np.float64(2.5), True),
        (np.int64(3), True),
        (1e-300, True),
        (0.0, False),
        (-1.0, False),
        (math.nan, False),
        (math.inf, False),
        (True, False),
        ("2", False),
        (None, False),
    ],
)
def test_is_positive_finite(value, ok):
    assert is_positive_finite(value) is ok


def test_require_positive_finite_names_the_value():
    assert require_positive_finite(2, "mass_kg") == 2.0
    with pytest.raises(InvalidDataError, match=r"mass_kg of 'rifter' must be .* got -1"):
        require_positive_finite(-1, "mass_kg of 'rifter'")
    with pytest.raises(CatalogueError, match="got nan"):
        require_positive_finite(math.nan, "tau_s", CatalogueError)


def test_row_reductions_equal_numpy_to_the_bit():
    # the per-sample masks, dot products, norms and maxima taken a column at a time are numpy's
    # results exactly, NaN, infinities and overflow included, for every width
    from ident.numeric import all_rows, finite_rows, row_dots, row_max, row_norms

    rng = np.random.default_rng(11)
    for k in range(0, 10):
        x = rng.standard_normal((300, k)) * np.exp(4.0 * rng.standard_normal((300, k)))
        y = rng.standard_normal((300, k))
        if k:
            x[rng.integers(300, size=5), rng.integers(k, size=5)] = np.nan
            x[7, 0] = 1e200  # squares to inf
            y[9, k - 1] = -np.inf
        with np.errstate(over="ignore", invalid="ignore"):
            np.testing.assert_array_equal(row_norms(x), np.linalg.norm(x, axis=1))
            np.testing.assert_array_equal(row_dots(x, y), np.sum(x * y, axis=1))
        np.testing.assert_array_equal(finite_rows(x), np.all(np.isfinite(x), axis=1))
        np.testing.assert_array_equal(finite_rows(x, y), np.all(np.isfinite(x + y), axis=1))
        b = x > 0.0
        np.testing.assert_array_equal(all_rows(b), np.all(b, axis=1))
        if k:
            np.testing.assert_array_equal(row_max(x), x.max(axis=1))
            np.testing.assert_array_equal(row_max(y), y.max(axis=1))
