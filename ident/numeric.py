"""Small numeric helpers shared by every stage (the lowest module: imports only numpy).

- :func:`finite_or_none`: a float for JSON, or None (JSON has no NaN or infinity);
- :func:`is_positive_finite` / :func:`require_positive_finite`: the one test of a
  physical quantity that must be a finite number above zero (a mass, a time
  constant, a tick length);
- :func:`all_rows`, :func:`finite_rows`, :func:`row_dots`, :func:`row_norms`,
  :func:`row_max`: numpy's reductions over the short last axis of
  an (n, k) array (a sample's axes), to the bit, a column at a time (numpy reduces a
  short last axis row by row, 10-60x slower than a few whole-column passes).
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
from numpy.typing import NDArray

__all__ = [
    "all_rows",
    "finite_or_none",
    "finite_rows",
    "is_positive_finite",
    "require_positive_finite",
    "row_dots",
    "row_max",
    "row_norms",
]

#: Widest last axis the column-at-a-time helpers handle themselves (numpy sums fewer
#: than 8 terms in order, so the column passes are its result to the bit).
_NARROW = 8


def finite_or_none(x: object) -> float | None:
    """``x`` as a float when it is a finite number, else None.

    Parameters
    ----------
    x : float, int or None

    Returns
    -------
    float or None
        None for None, NaN and infinities (JSON has no NaN or infinity).

    Examples
    --------
    >>> finite_or_none(2), finite_or_none(float("nan")), finite_or_none(None)
    (2.0, None, None)
    """
    if x is None:
        return None
    x = float(x)  # type: ignore[arg-type]
    return x if math.isfinite(x) else None


def is_positive_finite(value: object) -> bool:
    """Whether ``value`` is a real number (not a bool), finite and > 0.

    Examples
    --------
    >>> [is_positive_finite(v) for v in (1.5, 0, -1, float("inf"), True, "2")]
    [True, False, False, False, False, False]
    """
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        try:
            import numpy as np

            if not isinstance(value, (np.integer, np.floating)):
                return False
        except ImportError:  # pragma: no cover - numpy is a core dependency
            return False
    v = float(value)  # type: ignore[arg-type]
    return math.isfinite(v) and v > 0.0


def require_positive_finite(
    value: object, what: str, error: Callable[[str], Exception] | None = None
) -> float:
    """``value`` as a float, or raise when it is not a finite number above zero.

    Parameters
    ----------
    value : object
        The number to check.
    what : str
        What it is, with its unit and where it came from, for the message
        (``"mass_kg of 'rifter'"``).
    error : callable, optional
        Exception factory taking the message; default
        :class:`ident.errors.InvalidDataError`.

    Returns
    -------
    float

    Raises
    ------
    InvalidDataError
        (or what ``error`` makes) naming ``what`` and the offending value.
    """
    if is_positive_finite(value):
        return float(value)  # type: ignore[arg-type]
    if error is None:
        from ident.errors import InvalidDataError as error  # noqa: N813
    raise error(f"{what} must be a finite number > 0, got {value!r}")


# --------------------------------------------------------------------------- row reductions


def all_rows(m: NDArray) -> NDArray:
    """``np.all(m, axis=1)`` of a boolean (n, k) array, a column at a time (k small).

    Parameters
    ----------
    m : ndarray of bool, shape (n, k)

    Returns
    -------
    ndarray of bool, shape (n,)
    """
    if m.shape[1] == 0:
        return np.ones(m.shape[0], dtype=bool)
    out = m[:, 0].copy()
    for j in range(1, m.shape[1]):
        out &= m[:, j]
    return out


def finite_rows(*cols: NDArray) -> NDArray:
    """Rows (samples) where every column of every array (n, k) is finite, shape (n,)."""
    out = all_rows(np.isfinite(cols[0]))
    for c in cols[1:]:
        out &= all_rows(np.isfinite(c))
    return out


def row_dots(a: NDArray, b: NDArray) -> NDArray:
    """``np.sum(a * b, axis=1)`` of two (n, k) arrays, to the bit (k < 8: summed in order).

    Parameters
    ----------
    a, b : ndarray, shape (n, k)
        In any units; the result is in their product's.

    Returns
    -------
    ndarray, shape (n,)
    """
    k = a.shape[1]
    if not 0 < k < _NARROW:
        return np.sum(a * b, axis=1)
    out = a[:, 0] * b[:, 0]
    for j in range(1, k):
        out += a[:, j] * b[:, j]
    return out


def row_norms(x: NDArray) -> NDArray:
    """``np.linalg.norm(x, axis=1)`` of a float (n, k) array, to the bit (k < 8)."""
    k = x.shape[1]
    if not 0 < k < _NARROW:
        return np.linalg.norm(x, axis=1)
    with np.errstate(over="ignore", invalid="ignore"):
        out = row_dots(x, x)
        return np.sqrt(out, out=out)


def row_max(a: NDArray) -> NDArray:
    """``a.max(axis=1)`` of a float (n, k) array with k >= 1 (NaN propagates, as there)."""
    if a.shape[1] == 0:
        return a.max(axis=1)  # numpy's error for an empty reduction
    out = a[:, 0].copy()
    for j in range(1, a.shape[1]):
        np.maximum(out, a[:, j], out=out)
    return out
