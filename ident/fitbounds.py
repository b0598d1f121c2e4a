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
    lay = Layout(ex)
    mask = np.isfinite(ex.y)
    s2 = max(result.sigma, sigma_floor) ** 2
    limit = result.sse + stats.chi2.ppf(level, 1) * s2
    taus = result.tau_s.copy()
    shifts = result.shift_s

    root_rise = math.sqrt(max(limit - result.sse, 0.0))
    seen: dict[float, float] = {}

    def sse_at(tau: float) -> float:
        if tau not in seen:
            tt = taus.copy()
            tt[group] = tau
            seen[tau] = _linear_solve(ex, lay, tt, shifts, mask)[1]
        return seen[tau]

    def crossing(a: float, b: float, above_at_b: bool) -> float:
        """Where the profile crosses ``limit`` between ``a`` and ``b`` (s).

        ``above_at_b``: the sum of squares exceeds the limit at ``b`` (the upper end),
        else at ``a`` (the lower end). When it does not cross (exceeds at both ends,
        e.g. an estimate that is not a minimum of the profile), the geometric
        bisection of before, which ends at the inside end.
        """
        fa, fb = sse_at(a) - limit, sse_at(b) - limit
        if (fa > 0) == (fb > 0):
            for _ in range(60):
                mid = math.sqrt(a * b)
                if (sse_at(mid) > limit) == above_at_b:
                    b = mid
                else:
                    a = mid
            return b

        def excess(log_tau: float) -> float:
            # the rise of the profile, square-rooted: near the minimum nearly linear
            # in tau (Brent's secant steps converge in a few), same sign and zero
            rise = max(sse_at(math.exp(log_tau)) - result.sse, 0.0)
            return math.sqrt(rise) - root_rise

        root = optimize.brentq(
            excess, math.log(a), math.log(b), xtol=PROFILE_RTOL, rtol=4 * np.finfo(float).eps
        )
        return math.exp(root)

    tau_hat = taus[group]
    # lower end
    lower = 0.0
    if sse_at(_TAU_MIN) > limit:
        # bracketed by halving tau from the estimate, as the upper end by doubling
        a, b = max(0.5 * tau_hat, _TAU_MIN), tau_hat
        while a > _TAU_MIN and not sse_at(a) > limit:
            a, b = max(0.5 * a, _TAU_MIN), a
        lower = crossing(a, b, above_at_b=False)
    # upper end
    duration = float(np.ptp(ex.t)) or 1.0
    a, b = tau_hat, max(2.0 * tau_hat, 1e-3)
    upper = math.inf
    while b < 1e4 * duration:
        if sse_at(b) > limit:
            upper = crossing(a, b, above_at_b=True)
            break
        a, b = b, b * 2.0
    return lower, upper


def tau_estimate(
    ex: Experiment, res: FitResult, group: int, floor: float, label: str
) -> tuple[Estimate, list[str]]:
    """The identifiability decision for one time constant: a value, a bound, or nothing.

    A time constant is reported with its standard error unless it is suspicious
    (no finite error, below three sample intervals, error above 30 %, or longer
    than half the record); then its profile-likelihood interval
    (:func:`tau_profile_bounds`) decides: only an upper bound when a vanishing tau
    fits as well, nothing when the data cannot bound it from above.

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
    lower, upper = tau_profile_bounds(ex, res, group, sigma_floor=floor)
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
