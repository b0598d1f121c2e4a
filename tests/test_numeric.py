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
