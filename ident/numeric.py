"""Small numeric helpers shared by every stage (the lowest module: imports only numpy).

- :func:`finite_or_none`: a float for JSON, or None (JSON has no NaN or infinity);
- :func:`is_positive_finite` / :func:`require_positive_finite`: the one test of a
  physical quantity that must be a finite number above zero (a mass, a time
  constant, a tick length).
"""

from __future__ import annotations

import math
from collections.abc import Callable

__all__ = ["finite_or_none", "is_positive_finite", "require_positive_finite"]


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
