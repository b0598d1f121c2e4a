"""``Estimate``: a value with its standard error, or only a bound (a low module).

Every stage from fit on reports its numbers as :class:`Estimate`; it lives here,
below them all, so that no stage has to import a later one to use it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from ident.numeric import finite_or_none

__all__ = ["Estimate", "finite_or_none"]


@dataclass(frozen=True, slots=True)
class Estimate:
    """A value with its standard error, or only a bound when that is all the data give.

    Attributes
    ----------
    value : float or None
        None when the quantity is not identifiable.
    stderr : float or None
        Standard error, in the value's unit (None when not available).
    upper_bound : float or None
        Set (with ``value=None``) when the data bound the quantity only from above.
    lower_bound : float or None
        Set (with ``value=None``) when the data bound the quantity only from below
        (a terminal speed the response never approached).

    Examples
    --------
    >>> format(Estimate(2.294, 0.0213), ".4g")
    '2.294 ± 0.021'
    """

    value: float | None
    stderr: float | None = None
    upper_bound: float | None = None
    lower_bound: float | None = None

    def to_dict(self) -> dict:
        """JSON-safe dict: ``value`` and ``stderr``, or ``value: None`` and a bound.

        A value whose standard error is not finite is not a supported number: it is
        written as ``{"value": None, "stderr": None}`` (not identified).
        """
        if self.value is None and self.upper_bound is not None:
            return {"value": None, "upper_bound": finite_or_none(self.upper_bound)}
        if self.value is None and self.lower_bound is not None:
            return {"value": None, "lower_bound": finite_or_none(self.lower_bound)}
        se = finite_or_none(self.stderr)
        if se is None and self.stderr is not None:
            return {"value": None, "stderr": None}
        return {"value": finite_or_none(self.value), "stderr": se}

    def __format__(self, spec: str) -> str:
        if self.value is None:
            if self.upper_bound is not None:
                return f"< {self.upper_bound:{spec or '.4g'}}"
            if self.lower_bound is not None:
                return f"> {self.lower_bound:{spec or '.4g'}}"
            return "n/a"
        if self.stderr is not None and not math.isfinite(self.stderr):
            return "n/a"
        s = f"{self.value:{spec or '.6g'}}"
        if self.stderr is not None and math.isfinite(self.stderr):
            s += f" ± {self.stderr:.2g}"
        return s

    def short(self) -> str:
        """Compact ``value±stderr`` with the error's two significant digits."""
        if self.value is None:
            if self.upper_bound is not None:
                return f"<{self.upper_bound:.3g}"
            return f">{self.lower_bound:.3g}" if self.lower_bound is not None else "n/a"
        se = self.stderr
        if se is not None and not math.isfinite(se):
            return "n/a"
        if se is None or not math.isfinite(se) or se <= 0:
            return f"{self.value:.4g}"
        digits = max(0, 1 - int(math.floor(math.log10(se))))
        return f"{self.value:.{digits}f}±{se:.2g}" if digits < 8 else f"{self.value:.6g}±{se:.2g}"
