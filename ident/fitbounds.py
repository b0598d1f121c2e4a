"""The identifiability of a fitted time constant: a value, only a bound, or nothing.

:func:`tau_profile_bounds` is the profile-likelihood interval of one time constant
(gains and initial states re-solved linearly, :func:`ident.fitstart.linear_solve`);
:func:`tau_estimate` decides from it and the standard error what to report. Both
are importable from :mod:`ident.fit`.
"""

from __future__ import annotations

import math

import numpy as np
from scipy import optimize, stats

from ident.estimate import Estimate
from ident.experiment import Experiment
from ident.fitresult import FitResult
from ident.fitstart import _linear_solve
from ident.response import Layout

__all__ = ["PROFILE_RTOL", "TAU_MIN", "tau_estimate", "tau_profile_bounds"]

#: Smallest time constant the fitter considers, s.
TAU_MIN = 1e-6
_TAU_MIN = TAU_MIN


#: Relative precision of the ends of :func:`tau_profile_bounds` (``brentq``'s ``xtol``
#: on ``ln tau``): each end is within this fraction of where the profile crosses.
PROFILE_RTOL = 1e-12


def tau_profile_bounds(
    ex: Experiment,
    result: FitResult,
    group: int,
    *,
    level: float = 0.95,
    sigma_floor: float = 0.0,
) -> tuple[float, float]:
    """Profile-likelihood interval of one time constant, s.

    The time constant ``group`` is moved from its estimate while gains and initial
    states are re-solved (dead times and other time constants held), until the sum of
    squares rises by ``chi2(level, 1) * s^2``. The lower end is 0 when even a vanishing
    time constant fits the data as well: the data then only bound tau from above.
    The upper end is bracketed by doubling tau from the estimate; each crossing is
    then found by Brent's method (``scipy.optimize.brentq``) on ``ln tau``, to
    :data:`PROFILE_RTOL` relative (about 10 profile evaluations per end).

    Returns
    -------
    (lower, upper) : float
        ``upper`` is ``inf`` when the data cannot bound tau from above.
    """
    prof = _Profile(ex, result, group, level, sigma_floor)
    return prof.lower(), prof.upper()


class _Profile:
    """The profile sum of squares of one time constant and its crossings of the limit.

    ``lower()`` and ``upper()`` are the ends of :func:`tau_profile_bounds`;
    ``lower_is_zero()`` and ``upper_is_finite()`` say only which side of 0 and of
    ``inf`` they fall (the same tests, without the root finding), which is all
    :func:`tau_estimate` needs when the interval turns out finite on both sides.
    """

    def __init__(
        self, ex: Experiment, result: FitResult, group: int, level: float, sigma_floor: float
    ) -> None:
        self.ex, self.result, self.group = ex, result, group
        self.lay = Layout(ex)
        self.mask = np.isfinite(ex.y)
        s2 = max(result.sigma, sigma_floor) ** 2
        self.limit = result.sse + stats.chi2.ppf(level, 1) * s2
        self.taus = result.tau_s.copy()
        self.shifts = result.shift_s
        self.root_rise = math.sqrt(max(self.limit - result.sse, 0.0))
        self.seen: dict[float, float] = {}
        self.tau_hat = self.taus[group]

    def sse_at(self, tau: float) -> float:
        """Sum of squares with this time constant at ``tau`` s, the linear rest re-solved."""
        if tau not in self.seen:
            tt = self.taus.copy()
            tt[self.group] = tau
            self.seen[tau] = _linear_solve(self.ex, self.lay, tt, self.shifts, self.mask)[1]
        return self.seen[tau]

    def crossing(self, a: float, b: float, above_at_b: bool) -> float:
        """Where the profile crosses the limit between ``a`` and ``b`` (s).

        ``above_at_b``: the sum of squares exceeds the limit at ``b`` (the upper end),
        else at ``a`` (the lower end). When it does not cross (exceeds at both ends,
        e.g. an estimate that is not a minimum of the profile), the geometric
        bisection of before, which ends at the inside end.
        """
        sse_at, limit = self.sse_at, self.limit
        fa, fb = sse_at(a) - limit, sse_at(b) - limit
        if (fa > 0) == (fb > 0):
            for _ in range(60):
                mid = math.sqrt(a * b)
                if (sse_at(mid) > limit) == above_at_b:
                    b = mid
                else:
                    a = mid
            return b

        sse_hat, root_rise = self.result.sse, self.root_rise

        def excess(log_tau: float) -> float:
            # the rise of the profile, square-rooted: near the minimum nearly linear
            # in tau (Brent's secant steps converge in a few), same sign and zero
            rise = max(sse_at(math.exp(log_tau)) - sse_hat, 0.0)
            return math.sqrt(rise) - root_rise

        root = optimize.brentq(
            excess, math.log(a), math.log(b), xtol=PROFILE_RTOL, rtol=4 * np.finfo(float).eps
        )
        return math.exp(root)

    def lower_is_zero(self) -> bool:
        """Whether the lower end is 0 (a vanishing time constant fits as well)."""
        return not self.sse_at(_TAU_MIN) > self.limit

    def lower(self) -> float:
        """The lower end, s (0: the data only bound tau from above)."""
        if self.lower_is_zero():
            return 0.0
        # bracketed by halving tau from the estimate, as the upper end by doubling
        a, b = max(0.5 * self.tau_hat, _TAU_MIN), self.tau_hat
        while a > _TAU_MIN and not self.sse_at(a) > self.limit:
            a, b = max(0.5 * a, _TAU_MIN), a
        return self.crossing(a, b, above_at_b=False)

    def _upper_bracket(self) -> tuple[float, float] | None:
        """``(a, b)`` around the upper crossing (tau doubled from the estimate), or None."""
        duration = float(np.ptp(self.ex.t)) or 1.0
        a, b = self.tau_hat, max(2.0 * self.tau_hat, 1e-3)
        while b < 1e4 * duration:
            if self.sse_at(b) > self.limit:
                return a, b
            a, b = b, b * 2.0
        return None

    def upper_is_finite(self) -> bool:
        """Whether the data bound tau from above."""
        return self._upper_bracket() is not None

    def upper(self) -> float:
        """The upper end, s (``inf``: the data cannot bound tau from above)."""
        bracket = self._upper_bracket()
        return math.inf if bracket is None else self.crossing(*bracket, above_at_b=True)


def tau_estimate(
    ex: Experiment, res: FitResult, group: int, floor: float, label: str
) -> tuple[Estimate, list[str]]:
    """The identifiability decision for one time constant: a value, a bound, or nothing.

    A time constant is reported with its standard error unless it is suspicious
    (no finite error, below three sample intervals, error above 30 %, or longer
    than half the record); then its profile-likelihood interval
    (:func:`tau_profile_bounds`) decides: only an upper bound when a vanishing tau
    fits as well, nothing when the data cannot bound it from above. An interval
    finite on both sides keeps the value, so then only its sides are tested (one
    profile evaluation at :data:`TAU_MIN`, the doubling above the estimate), not
    its ends found.

    Parameters
    ----------
    ex : Experiment
    res : FitResult
        The fit of ``ex``.
    group : int
        Time-constant group.
    floor : float
        Noise floor of the data (the residual sigma is taken at least this large),
        data units.
    label : str
        Name of the group for the notes.

    Returns
    -------
    estimate : Estimate
    notes : list of str
    """
    tau, se = float(res.tau_s[group]), float(res.tau_stderr[group])
    dt = float(np.median(np.diff(ex.t))) if ex.t.size > 1 else 1.0
    notes: list[str] = []
    suspicious = (
        not math.isfinite(se) or tau < 3.0 * dt or se > 0.3 * tau or tau > 0.5 * float(np.ptp(ex.t))
    )
    if not suspicious:
        return Estimate(tau, se), notes
    prof = _Profile(ex, res, group, 0.95, floor)
    if not prof.lower_is_zero() and prof.upper_is_finite() and math.isfinite(se):
        # the interval is finite on both sides: the value stands (the ends themselves,
        # a root finding each, would not be reported)
        return Estimate(tau, se), notes
    lower, upper = prof.lower(), prof.upper()  # (the sums of squares seen are reused)
    if lower <= 0.0 and math.isfinite(upper):
        notes.append(
            f"tau ({label}) far below the {dt:.3g} s sample interval: < {upper:.2g} s "
            "(the response completes between samples, so only an upper bound is supported)"
        )
        return Estimate(None, None, upper), notes
    if not math.isfinite(upper):
        notes.append(
            f"tau ({label}) cannot be bounded: the data show no settled response "
            "(longer segments or a step in the command needed)"
        )
        return Estimate(None), notes
    if not math.isfinite(se):
        notes.append(
            f"tau ({label}) not identified: the data do not determine it (a direction of "
            "the fit's parameters with no information)"
        )
        return Estimate(None), notes
    return Estimate(tau, se), notes
