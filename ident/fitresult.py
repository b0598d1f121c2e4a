"""``FitResult``: the outcome of one least-squares fit, in the statsmodels manner.

Named parameters (:attr:`FitResult.params`, :attr:`~FitResult.bse`,
:attr:`~FitResult.cov` as pandas objects), ``conf_int``, residuals, fitted values,
``predict``, AIC/BIC, ``summary()`` and ``to_dict()``. Arrays are read-only and each
number is held once (in ``x`` and ``cov_array``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd
from numpy.typing import NDArray
from scipy import stats

from ident import stats as information
from ident.errors import UsageError
from ident.experiment import Experiment
from ident.numeric import finite_or_none
from ident.response import Layout, simulate_experiment
from ident.summary import Section, Summary, Table

__all__ = ["FitResult"]


def _ro(a: NDArray) -> NDArray:
    """A read-only float copy of ``a``."""
    out = np.array(a, dtype=float)
    out.setflags(write=False)
    return out


def _idx(*parts) -> tuple[int, ...]:
    return tuple(int(i) for p in parts for i in np.arange(p.start, p.stop))


@dataclass(frozen=True, slots=True, repr=False)
class FitResult:
    """Outcome of one least-squares fit (a failed fit is data, not an exception).

    The parameters are held once, in ``x`` (named by ``names``, covariance
    ``cov_array`` in the same order); ``tau_s``, ``gain`` and the other per-kind
    views are read-only arrays taken from it. Follows the statsmodels results
    pattern: :attr:`params`, :attr:`bse`, :attr:`cov` are pandas objects labelled by
    parameter name (see :meth:`ident.experiment.Experiment.parameter_names`).

    Attributes
    ----------
    experiment : Experiment
        What was fitted (the model: times, data, command, groups).
    x : ndarray, shape (p,)
        Parameter vector, in the order of ``names``.
    names : tuple of str
        Parameter names: ``tau_s[hull]``, ``vmax_mps[hull]``, ``dead_time_s``,
        ``v0[s0,x]`` ...
    cov_array : ndarray, shape (p, p)
        Parameter covariance ``s^2 (J^T J)^-1`` in the order of ``names``.
    yhat, residuals : ndarray, shape (n, k)
        Model output and ``y - yhat`` at the samples (data units).
    sigma : float
        Residual standard deviation, ``sqrt(SSE / (N - p))``, data units.
    sse : float
        Sum of squared residuals.
    n_obs, n_params : int
        Number of scalar residuals used and of free parameters.
    success : bool
        Whether the optimiser converged.
    message : str
        The optimiser's message.
    nfev : int
        Model evaluations.
    tau_index, gain_index, shift_index, initial_index, mix_index : tuple of int
        Positions in ``x`` of each kind of parameter. ``mix_index`` (the mixing
        weights ``c`` of a second-order fit) is empty for a first-order fit.
    order : int
        1, or 2 for :func:`fit_second_order`.
    stderr_method : {"jacobian", "newey_west"}
        How ``cov_array`` was computed: ``s^2 (J^T J)^-1`` (white residuals), or the
        Newey--West HAC sandwich (the residuals failed the Ljung--Box test; see
        :mod:`ident.covariance`). Either way a parameter the data do not determine
        has variance ``inf``.
    hac_bandwidth : float or None
        With ``newey_west``: the Bartlett bandwidth, samples.
    """

    experiment: Experiment
    x: NDArray
    names: tuple[str, ...]
    cov_array: NDArray
    yhat: NDArray
    residuals: NDArray
    sigma: float
    sse: float
    n_obs: int
    n_params: int
    success: bool
    message: str
    tau_index: tuple[int, ...]
    gain_index: tuple[int, ...]
    shift_index: tuple[int, ...]
    initial_index: tuple[int, ...]
    mix_index: tuple[int, ...] = ()
    nfev: int = 0
    order: int = 1
    stderr_method: str = "jacobian"
    hac_bandwidth: float | None = None

    # ---------------------------------------------------------------- raw views
    def _take(self, idx: tuple[int, ...], se: bool = False) -> NDArray:
        src = self._se() if se else self.x
        out = src[list(idx)] if idx else np.zeros(0)
        out.setflags(write=False)
        return out

    def _se(self) -> NDArray:
        d = np.diag(self.cov_array) if self.cov_array.size else np.zeros(0)
        return np.sqrt(np.clip(d, 0.0, None))

    @property
    def tau_s(self) -> NDArray:
        """Time constants, s, one per group (second order: ``[tau1..., tau2...]``)."""
        return self._take(self.tau_index)

    @property
    def tau_stderr(self) -> NDArray:
        """Standard errors of :attr:`tau_s`, s."""
        return self._take(self.tau_index, se=True)

    @property
    def gain(self) -> NDArray:
        """Gains, one per group (VMAX in m/s for a ship, K for a process)."""
        return self._take(self.gain_index)

    @property
    def gain_stderr(self) -> NDArray:
        """Standard errors of :attr:`gain`."""
        return self._take(self.gain_index, se=True)

    @property
    def shift_s(self) -> NDArray:
        """Dead times, s."""
        return self._take(self.shift_index)

    @property
    def shift_stderr(self) -> NDArray:
        """Standard errors of :attr:`shift_s`, s."""
        return self._take(self.shift_index, se=True)

    @property
    def initial(self) -> NDArray:
        """Initial states (and offsets), data units."""
        return self._take(self.initial_index)

    @property
    def mix(self) -> NDArray:
        """Mixing weights ``c`` of a second-order fit (empty for first order)."""
        return self._take(self.mix_index)

    @property
    def mix_stderr(self) -> NDArray:
        """Standard errors of :attr:`mix`."""
        return self._take(self.mix_index, se=True)

    # ---------------------------------------------------------------- statsmodels-style
    @property
    def params(self) -> pd.Series:
        """Estimates labelled by parameter name."""
        return pd.Series(np.array(self.x), index=list(self.names), name="params")

    @property
    def bse(self) -> pd.Series:
        """Standard errors labelled by parameter name."""
        return pd.Series(self._se(), index=list(self.names), name="bse")

    @property
    def cov(self) -> pd.DataFrame:
        """Parameter covariance labelled by parameter name."""
        names = list(self.names)
        return pd.DataFrame(np.array(self.cov_array), index=names, columns=names)

    def index_of(self, name: str) -> int:
        """Position of parameter ``name`` in :attr:`x`.

        Raises
        ------
        UsageError
            When the fit has no parameter of that name.
        """
        try:
            return self.names.index(name)
        except ValueError:
            raise UsageError(
                f"no parameter {name!r} (parameters: {', '.join(self.names[:8])}"
                + (" ..." if len(self.names) > 8 else "")
                + ")"
            ) from None

    def conf_int(self, alpha: float = 0.05) -> pd.DataFrame:
        """Two-sided ``1 - alpha`` confidence intervals (Student t, ``N - p`` dof).

        Parameters
        ----------
        alpha : float
            Significance level, 0 < alpha < 1.

        Returns
        -------
        DataFrame
            Columns ``lower`` and ``upper``, indexed by parameter name.
        """
        if not (isinstance(alpha, (int, float)) and 0.0 < float(alpha) < 1.0):
            raise UsageError(f"conf_int: alpha must be in (0, 1), got {alpha!r}")
        q = float(stats.t.ppf(1.0 - alpha / 2.0, max(self.n_obs - self.n_params, 1)))
        se = self._se()
        return pd.DataFrame(
            {"lower": self.x - q * se, "upper": self.x + q * se}, index=list(self.names)
        )

    @property
    def resid(self) -> NDArray:
        """Residuals ``y - yhat``, shape (n, k) (alias of :attr:`residuals`)."""
        return self.residuals

    @property
    def fittedvalues(self) -> NDArray:
        """Model output at the samples, shape (n, k) (alias of :attr:`yhat`)."""
        return self.yhat

    @property
    def nobs(self) -> int:
        """Number of scalar residuals (alias of :attr:`n_obs`)."""
        return self.n_obs

    @property
    def aic(self) -> float:
        """Akaike information criterion of the Gaussian likelihood."""
        return information.aic(self.sse, self.n_obs, self.n_params)

    @property
    def bic(self) -> float:
        """Bayesian information criterion of the Gaussian likelihood."""
        return information.bic(self.sse, self.n_obs, self.n_params)

    def predict(
        self,
        t: NDArray | None = None,
        commands: pd.DataFrame | None = None,
        *,
        initial: NDArray | None = None,
        input_offset: float | None = None,
    ) -> NDArray:
        """The fitted model's output at times ``t`` under ``commands``.

        Parameters
        ----------
        t : ndarray, shape (n,), optional
            Times, s, sorted. Without ``t`` and ``commands``: :attr:`fittedvalues`.
        commands : DataFrame
            Piecewise-constant input from ``t_s`` on. A ship: ``dx, dy, dz,
            speed_fraction`` (the direction is normalised); a process: ``u``. An
            optional integer ``group`` column picks the configuration (default 0).
            The last command at or before ``t[0]`` holds from ``t[0]``.
        initial : array_like, optional
            Initial state at ``t[0]``: velocity (and then position) per axis for a
            ship, the output's rest level for a process. Default: the fit's first
            stretch.
        input_offset : float, optional
            A process's input operating point ``u0`` (default: the fitted one).

        Returns
        -------
        ndarray, shape (n, k)

        Raises
        ------
        UsageError
            A second-order fit, missing columns, or commands that start after ``t[0]``.
        """
        if t is None and commands is None:
            return self.yhat
        if self.order != 1:
            raise UsageError("predict: only a first-order fit can predict")
        if t is None or commands is None:
            raise UsageError("predict needs both t and commands")
        if not isinstance(commands, pd.DataFrame):
            raise TypeError(f"commands must be a pandas DataFrame, got {type(commands).__name__}")
        ex0 = self.experiment
        t = np.asarray(t, dtype=float).ravel()
        if t.size == 0 or not np.all(np.isfinite(t)) or np.any(np.diff(t) < 0):
            raise UsageError("predict: t must be a non-empty sorted array of finite times")
        cols = ["u"] if ex0.offset else ["dx", "dy", "dz", "speed_fraction"]
        missing = [c for c in ["t_s", *cols] if c not in commands.columns]
        if missing:
            raise UsageError(f"predict: commands lack column(s) {', '.join(missing)}")
        cmd = commands.sort_values("t_s", kind="stable")
        tc = cmd["t_s"].to_numpy(dtype=float)
        first = np.searchsorted(tc, t[0], side="right") - 1
        if first < 0:
            raise UsageError(f"predict: the first command (t={tc[0]:.6g} s) is after t[0]")
        cmd = cmd.iloc[first:]
        tc = cmd["t_s"].to_numpy(dtype=float)
        if ex0.offset:
            u = cmd["u"].to_numpy(dtype=float)
            u0 = ex0.input_offset if input_offset is None else float(input_offset)
            w = (u - u0)[:, None]
        else:
            d = cmd[["dx", "dy", "dz"]].to_numpy(dtype=float)
            norm = np.linalg.norm(d, axis=1, keepdims=True)
            d = np.divide(d, norm, out=np.zeros_like(d), where=norm > 0)
            w = d * cmd["speed_fraction"].to_numpy(dtype=float)[:, None]
            if ex0.k != 3:
                raise UsageError("predict: ship commands need a 3-axis fit")
        group = (
            cmd["group"].to_numpy(dtype=int) if "group" in cmd.columns else np.zeros(tc.size, int)
        )
        if np.any(group < 0) or np.any(group >= max(len(self.tau_index), 1)):
            raise UsageError(f"predict: group must be in 0..{len(self.tau_index) - 1}")
        m = tc.size
        shift_group = np.full(m, -1)
        if self.shift_index and ex0.n_shift == 1:
            shift_group[1:] = 0
        ex = Experiment(
            t=t,
            y=np.full((t.size, ex0.k), np.nan),
            measured=ex0.measured,
            sample_stretch=np.zeros(t.size, dtype=int),
            change_times=tc,
            interval_stretch=np.zeros(m, dtype=int),
            w=w,
            tau_group=group,
            gain_group=group,
            shift_group=shift_group,
            shift_bounds=ex0.shift_bounds[:1]
            if shift_group.max(initial=-1) >= 0
            else np.zeros((0, 2)),
            offset=ex0.offset,
            free_initial=False,
        )
        lay = Layout(ex)
        if initial is None:
            init = self.initial[: lay.n_init]
        else:
            init = np.asarray(initial, dtype=float).ravel()
            if init.size != lay.n_init:
                raise UsageError(f"predict: initial needs {lay.n_init} value(s), got {init.size}")
        theta = np.r_[
            self.tau_s[: ex.n_tau],
            self.gain[: ex.n_gain],
            self.shift_s[: ex.n_shift],
            init,
        ]
        with np.errstate(over="ignore", invalid="ignore"):
            return simulate_experiment(ex, lay, theta, want_jac=False)[0]

    def summary(self) -> Summary:
        """Parameters with standard errors and 95 % intervals, and fit statistics."""
        ci = self.conf_int()
        se = self._se()
        rows = tuple(
            (n, f"{v:.6g}", f"{s:.3g}", f"{lo:.6g}", f"{hi:.6g}")
            for n, v, s, lo, hi in zip(
                self.names, self.x, se, ci["lower"], ci["upper"], strict=True
            )
            if not n.startswith(("v0[", "x0[", "state0["))
        )
        n_init = len(self.initial_index)
        lines = (
            f"{'converged' if self.success else 'NOT converged'}: {self.message}",
            f"nobs {self.n_obs}, parameters {self.n_params} ({n_init} initial states not "
            f"shown), residual sigma {self.sigma:.4g}, AIC {self.aic:.2f}, BIC {self.bic:.2f}",
        )
        return Section(
            title="first-order fit" if self.order == 1 else "second-order fit",
            lines=lines,
            tables=(Table(("parameter", "estimate", "std err", "[0.025", "0.975]"), rows),),
        ).summary()

    def to_dict(self) -> dict:
        """JSON-safe dict: parameters and standard errors by name, fit statistics."""
        se = self._se()
        f = finite_or_none
        return {
            "order": self.order,
            "params": {n: f(v) for n, v in zip(self.names, self.x, strict=True)},
            "stderr": {n: f(v) for n, v in zip(self.names, se, strict=True)},
            "sigma": f(self.sigma),
            "sse": f(self.sse),
            "nobs": self.n_obs,
            "n_params": self.n_params,
            "aic": f(self.aic) if self.n_obs else None,
            "bic": f(self.bic) if self.n_obs else None,
            "success": self.success,
            "message": self.message,
            "nfev": self.nfev,
            "stderr_method": self.stderr_method,
            "hac_bandwidth": f(self.hac_bandwidth),
        }

    def __repr__(self) -> str:
        taus = ", ".join(f"{self.names[i]}={self.x[i]:.4g}" for i in self.tau_index[:3]) + (
            " ..." if len(self.tau_index) > 3 else ""
        )
        return (
            f"<FitResult order {self.order}: {taus}; {self.n_params} params, "
            f"nobs {self.n_obs}, sigma {self.sigma:.3g}, success={self.success}>"
        )
