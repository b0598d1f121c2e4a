"""The first-order motion model, once.

Every other module calls these functions; none restates the equations.

Notes
-----
Velocity ``v`` follows the commanded velocity ``u`` with one time constant::

    dv/dt = (u - v) / tau,        u = f * VMAX * d,  |d| = 1,  0 <= f <= 1

For a command held constant from ``t0`` on::

    v(t) = u + (v0 - u) * exp(-(t - t0) / tau)
    x(t) = x0 + u (t - t0) + (v0 - u) * tau * (1 - exp(-(t - t0) / tau))

EVE's parameters (tau in s, mass M in kg, inertia modifier I in s per million kg)::

    tau = I * M / 1e6,   a_max = VMAX / tau,   drag = M / tau = 1e6 / I  (kg/s)
    thrust at full speed = drag * VMAX (N),    align time = tau * ln 4

A propulsion module (afterburner, microwarpdrive) of mass ``M_mod``, thrust ``F``
and speed factor ``g`` (a fraction) gives::

    VMAX_mod = VMAX_base * (1 + g * F / (M + M_mod)),   tau_mod = I * (M + M_mod) / 1e6
"""

from __future__ import annotations

import functools
import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "ALIGN_FRACTION",
    "LN4",
    "align_time",
    "align_time_ticks",
    "drag_coefficient",
    "euler_factor",
    "euler_update",
    "exact_factor",
    "exact_update",
    "inertia_from_module_taus",
    "inertia_from_tau",
    "mass_from_module_speeds",
    "mass_from_module_taus",
    "max_acceleration",
    "module_mass_ratio_from_speeds",
    "module_mass_ratio_from_taus",
    "piecewise_response",
    "propulsion_tau",
    "propulsion_vmax",
    "step_position",
    "step_velocity",
    "step_velocity_jacobian",
    "tau_from_factor",
    "tau_from_inertia",
    "thrust_at_full_speed",
]

#: Fraction of VMAX at which a ship may enter warp.
ALIGN_FRACTION = 0.75
#: ln 4: align time in units of tau (from rest to 75 % of VMAX).
LN4 = math.log(4.0)


# --------------------------------------------------------------------------- step responses


def step_velocity(t: ArrayLike, t0: float, v0: ArrayLike, u: ArrayLike, tau: float) -> NDArray:
    """Velocity after a command ``u`` held from ``t0``.

    Parameters
    ----------
    t : array_like, shape (n,)
        Sample times, s (>= t0 for the formula to mean a response).
    t0 : float
        Time the command takes effect, s.
    v0 : array_like, shape () or (k,)
        Velocity at ``t0``, m/s (a scalar or one value per axis).
    u : array_like, shape () or (k,)
        Commanded velocity, m/s.
    tau : float
        Time constant, s (> 0).

    Returns
    -------
    ndarray, shape (n,) or (n, k)

    Notes
    -----
    ``v(t) = u + (v0 - u) exp(-(t - t0)/tau)``.

    Examples
    --------
    >>> round(float(step_velocity([2.0], 0.0, 0.0, 100.0, 2.0)[0]), 6)  # one tau: 63.2 %
    63.212056
    """
    t = np.asarray(t, dtype=float)
    v0 = np.asarray(v0, dtype=float)
    u = np.asarray(u, dtype=float)
    e = np.exp(-(t - t0) / tau)
    if v0.ndim or u.ndim:
        e = e[:, None]
    return u + (v0 - u) * e


def step_position(
    t: ArrayLike, t0: float, x0: ArrayLike, v0: ArrayLike, u: ArrayLike, tau: float
) -> NDArray:
    """Position after a command ``u`` held from ``t0`` (see :func:`step_velocity`).

    ``x(t) = x0 + u (t - t0) + (v0 - u) tau (1 - exp(-(t - t0)/tau))``, m.
    """
    t = np.asarray(t, dtype=float)
    x0 = np.asarray(x0, dtype=float)
    v0 = np.asarray(v0, dtype=float)
    u = np.asarray(u, dtype=float)
    h = t - t0
    e = np.exp(-h / tau)
    if x0.ndim or v0.ndim or u.ndim:
        h = h[:, None]
        e = e[:, None]
    return x0 + u * h + (v0 - u) * tau * (1.0 - e)


def step_velocity_jacobian(t: ArrayLike, t0: float, v0: float, u: float, tau: float) -> NDArray:
    """Analytic Jacobian of the scalar velocity step response.

    Returns
    -------
    ndarray, shape (n, 3)
        Columns: dv/dtau (m/s per s), dv/du (1), dv/dv0 (1).

    Notes
    -----
    With ``e = exp(-(t - t0)/tau)``::

        dv/dtau = (v0 - u) e (t - t0) / tau**2,   dv/du = 1 - e,   dv/dv0 = e
    """
    t = np.asarray(t, dtype=float)
    h = t - t0
    e = np.exp(-h / tau)
    return np.column_stack([(v0 - u) * e * h / tau**2, 1.0 - e, e])


# --------------------------------------------------------------------------- server ticks


def exact_update(
    v: ArrayLike, x: ArrayLike, u: ArrayLike, dt: float, tau: float
) -> tuple[NDArray, NDArray]:
    """One server tick of the exact solution (what EVE's server does).

    Parameters
    ----------
    v, x, u : array_like, shape (k,)
        Velocity (m/s), position (m) and commanded velocity (m/s) at the tick start.
    dt : float
        Tick length, s.
    tau : float
        Time constant, s (> 0).

    Notes
    -----
    ``k = exp(-dt/tau)``, ``v' = u - (u - v) k``, ``x' = x + u dt - (u - v)(1 - k) tau``.
    """
    v = np.asarray(v, dtype=float)
    x = np.asarray(x, dtype=float)
    u = np.asarray(u, dtype=float)
    k = exact_factor(dt, tau)
    return u - (u - v) * k, x + u * dt - (u - v) * (1.0 - k) * tau


def euler_update(
    v: ArrayLike, x: ArrayLike, u: ArrayLike, dt: float, tau: float
) -> tuple[NDArray, NDArray]:
    """One tick of the (biased) forward-Euler update: ``v' = v + (u - v) dt / tau``.

    Position advances with the old velocity, ``x' = x + v dt``. This is not EVE's
    update; it exists to produce a faulty server's trace.
    """
    v = np.asarray(v, dtype=float)
    x = np.asarray(x, dtype=float)
    u = np.asarray(u, dtype=float)
    return v + (u - v) * (dt / tau), x + v * dt


def exact_factor(dt: float, tau: float) -> float:
    """Per-tick velocity factor of the exact update: ``k = exp(-dt / tau)``.

    The share of the gap to the command left after one tick of ``dt`` s; 0.647 for a
    Rifter (tau 2.294 s, 1 s ticks).
    """
    return math.exp(-dt / tau)


def euler_factor(dt: float, tau: float) -> float:
    """Per-tick velocity factor of the forward-Euler update: ``1 - dt / tau``.

    0.564 for a Rifter (tau 2.294 s, 1 s ticks); telling it from
    :func:`exact_factor` in a trace names an Euler-stepping server.
    """
    return 1.0 - dt / tau


def tau_from_factor(k: float, dt: float) -> float:
    """Time constant of an exact-update per-tick factor ``k``, s: ``-dt / ln k``."""
    return -dt / math.log(k)


# --------------------------------------------------------------------------- EVE formulas


def tau_from_inertia(inertia_modifier: float, mass_kg: float) -> float:
    """Time constant, s: ``tau = I * M / 1e6`` (I in s per million kg, M in kg)."""
    return inertia_modifier * mass_kg / 1e6


def inertia_from_tau(tau_s: float, mass_kg: float) -> float:
    """Inertia modifier, s per million kg: ``I = 1e6 * tau / M``."""
    return 1e6 * tau_s / mass_kg


def max_acceleration(vmax_mps: float, tau_s: float) -> float:
    """Acceleration from rest at full command, m/s^2: ``a_max = VMAX / tau``."""
    return vmax_mps / tau_s


def drag_coefficient(inertia_modifier: float) -> float:
    """Drag coefficient, kg/s: ``M / tau = 1e6 / I``."""
    return 1e6 / inertia_modifier


def thrust_at_full_speed(vmax_mps: float, inertia_modifier: float) -> float:
    """Thrust balancing drag at full speed, N: ``drag * VMAX``."""
    return drag_coefficient(inertia_modifier) * vmax_mps


def align_time(tau_s: float) -> float:
    """Time from rest to 75 % of VMAX, s: ``tau * ln 4``."""
    return tau_s * LN4


def align_time_ticks(tau_s: float, tick_s: float = 1.0) -> int:
    """Number of whole ticks from rest until speed reaches 75 % of VMAX.

    With the exact update, speed after ``n`` ticks is ``VMAX (1 - k**n)`` with
    ``k = exp(-tick/tau)``; warp starts on the first tick with ``k**n <= 1/4``,
    i.e. ``n = ceil(ln 4 * tau / tick)``. A Rifter (tau 2.294 s) aligns in 3.18 s
    and enters warp at tick 4.
    """
    ratio = LN4 * tau_s / tick_s
    n = math.ceil(ratio - 1e-9 * max(1.0, ratio))
    return max(n, 1)


def propulsion_vmax(
    vmax_base_mps: float,
    speed_factor: float,
    thrust_n: float,
    mass_kg: float,
    mass_addition_kg: float,
) -> float:
    """VMAX with a propulsion module active, m/s.

    ``VMAX_mod = VMAX_base * (1 + g * F / (M + M_mod))``; ``g`` is a fraction
    (EVE's speedFactor / 100), ``F`` in N, masses in kg.

    Examples
    --------
    >>> propulsion_vmax(300.0, 1.26, 15e6, 1e6, 5e6)  # the seed's 10MN example
    1245.0
    """
    return vmax_base_mps * (1.0 + speed_factor * thrust_n / (mass_kg + mass_addition_kg))


def propulsion_tau(inertia_modifier: float, mass_kg: float, mass_addition_kg: float) -> float:
    """Time constant with a propulsion module active, s: ``I (M + M_mod) / 1e6``."""
    return tau_from_inertia(inertia_modifier, mass_kg + mass_addition_kg)


def mass_from_module_taus(tau_base_s: float, tau_mod_s: float, mass_addition_kg: float) -> float:
    """Hull mass from the two time constants, kg: ``M_mod tau_base / (tau_mod - tau_base)``."""
    return mass_addition_kg * tau_base_s / (tau_mod_s - tau_base_s)


def inertia_from_module_taus(tau_base_s: float, tau_mod_s: float, mass_addition_kg: float) -> float:
    """Inertia modifier from the two time constants: ``1e6 (tau_mod - tau_base) / M_mod``."""
    return 1e6 * (tau_mod_s - tau_base_s) / mass_addition_kg


def mass_from_module_speeds(
    vmax_base_mps: float,
    vmax_mod_mps: float,
    speed_factor: float,
    thrust_n: float,
    mass_addition_kg: float,
) -> float:
    """Hull mass from the two terminal speeds, kg: ``g F / (VMAX_mod/VMAX_base - 1) - M_mod``."""
    return speed_factor * thrust_n / (vmax_mod_mps / vmax_base_mps - 1.0) - mass_addition_kg


def module_mass_ratio_from_taus(tau_base_s: float, tau_mod_s: float) -> float:
    """``M_mod / M`` from the two time constants: ``tau_mod / tau_base - 1``.

    Follows from ``tau_mod / tau_base = (M + M_mod) / M`` (inertia unchanged).
    """
    return tau_mod_s / tau_base_s - 1.0


def module_mass_ratio_from_speeds(
    vmax_base_mps: float,
    vmax_mod_mps: float,
    speed_factor: float,
    thrust_n: float,
    mass_addition_kg: float,
) -> float:
    """``M_mod / M`` from the two terminal speeds.

    With ``s = VMAX_mod / VMAX_base - 1 = g F / (M + M_mod)``:
    ``M_mod / M = M_mod s / (g F - M_mod s)``. Equal to
    :func:`module_mass_ratio_from_taus` when the model holds (the module check).
    """
    s = vmax_mod_mps / vmax_base_mps - 1.0
    return mass_addition_kg * s / (speed_factor * thrust_n - mass_addition_kg * s)


# --------------------------------------------------------------------------- piecewise commands


def piecewise_response(
    t: ArrayLike,
    change_times: ArrayLike,
    u: ArrayLike,
    tau: ArrayLike,
    v0: ArrayLike,
    x0: ArrayLike | None = None,
    *,
    sensitivities: dict[str, ArrayLike] | None = None,
) -> dict[str, NDArray]:
    """Response of the first-order model to a piecewise-constant command.

    The command ``u[j]`` and time constant ``tau[j]`` hold on
    ``[change_times[j], change_times[j+1])``; the last interval is open-ended.
    Velocity is continuous across changes (the state carries over), which is what
    lets per-tick commands such as an orbit be fitted.

    Parameters
    ----------
    t : array_like, shape (n,)
        Sample times, s, sorted, all ``>= change_times[0]``.
    change_times : array_like, shape (m,)
        Times the command (or time constant) changes, s, strictly increasing.
    u : array_like, shape (m, k)
        Commanded velocity per interval, m/s (k axes).
    tau : array_like, shape (m,)
        Time constant per interval, s (> 0).
    v0 : array_like, shape (k,)
        Velocity at ``change_times[0]``, m/s.
    x0 : array_like, shape (k,), optional
        Position at ``change_times[0]``, m; when given, positions are returned too.
    sensitivities : dict, optional
        Forward-mode derivatives to propagate. Keys (each optional):

        ``"u"``  : shape (m, k, p) -- du[j]/dparams
        ``"tau"``: shape (m, p)    -- dtau[j]/dparams
        ``"v0"`` : shape (k, p)    -- dv0/dparams
        ``"x0"`` : shape (k, p)    -- dx0/dparams
        ``"shift"``: shape (m, p)  -- d change_times[j]/dparams (for a dead time)

        All must share the same ``p``.

    Returns
    -------
    dict
        ``"v"``: shape (n, k); ``"x"`` if ``x0`` was given; ``"dv"`` (n, k, p) and
        ``"dx"`` if sensitivities were given.

    Notes
    -----
    Within interval j, with ``e = exp(-(t - T_j)/tau_j)``::

        v(t) = u_j + (v_j - u_j) e
        x(t) = x_j + u_j (t - T_j) + (v_j - u_j) tau_j (1 - e)

    Moving a change time ``T_j`` later by ``d`` changes the state just after it by
    ``d * (a_before - a_after)`` with ``a = (u - v)/tau`` the accelerations either
    side, a perturbation that then decays like any other.
    """
    t = np.asarray(t, dtype=float)
    T = np.asarray(change_times, dtype=float)
    U = np.asarray(u, dtype=float)
    TAU = np.asarray(tau, dtype=float)
    m, k = U.shape
    want_x = x0 is not None
    n = t.size
    sens = sensitivities is not None

    # the state at each change time T_j (V[j], X[j], and their sensitivities SV[j],
    # SX[j]): the exact update across each interval, all intervals at once
    H = T[1:] - T[:-1]
    E = np.exp(-H / TAU[:-1])
    blocks = _transfer_blocks(E)
    V = np.empty((m, k))
    V[0] = v0
    X = np.empty((m, k))
    X[0] = x0 if want_x else 0.0
    if sens:
        p = next(np.shape(s)[-1] for s in sensitivities.values())
        dU = np.asarray(sensitivities.get("u", np.zeros((m, k, p))), dtype=float)
        dTAU = np.asarray(sensitivities.get("tau", np.zeros((m, p))), dtype=float)
        dshift = np.asarray(sensitivities.get("shift", np.zeros((m, p))), dtype=float)
        SV = np.empty((m, k, p))
        SX = np.empty((m, k, p))
        SV[0] = sensitivities.get("v0", 0.0)
        SX[0] = sensitivities.get("x0", 0.0)
        # moving the first change time T_0 later with (v0, x0) held at T_0 moves the
        # whole first interval: dv = -a(T_0) dT_0 and dx = -v0 dT_0 at T_0
        a0 = (U[0] - V[0]) / TAU[0]
        SV[0] = SV[0] - a0[:, None] * dshift[0][None, :]
        SX[0] = SX[0] - V[0][:, None] * dshift[0][None, :]
    U0, TAU0 = U[:-1], TAU[:-1]
    OME = 1.0 - E
    # velocity: V[j+1] = e_j V[j] + (1 - e_j) u_j
    _propagate(blocks, V, OME[:, None] * U0)
    DVU = V[:-1] - U0  # (m - 1, k): v - u at the start of each interval
    if want_x:
        # X[j+1] = (X[j] + u_j h_j) + (v_j - u_j) tau_j (1 - e_j): a running sum
        steps = np.empty((2 * (m - 1) + 1, k))
        steps[0] = X[0]
        steps[1::2] = U0 * H[:, None]
        steps[2::2] = DVU * TAU0[:, None] * OME[:, None]
        X[:] = np.add.accumulate(steps, axis=0)[::2]
    if sens and m > 1:
        # de/dp = e h / tau^2 dtau/dp
        DE = (E * (H / (TAU0 * TAU0)))[:, None] * dTAU[:-1]
        # shifting T_{j+1}: state jump (a_before - a_after) * d T_{j+1}
        a_before = (U0 - V[1:]) / TAU0[:, None]
        a_after = (U[1:] - V[1:]) / TAU[1:, None]
        # SV[j+1] = e_j SV[j] + (dU_j (1 - e_j) + (v_j - u_j) de_j + jump_j)
        F = dU[:-1] * OME[:, None, None]
        F += DVU[:, :, None] * DE[:, None, :]
        F += (a_before - a_after)[:, :, None] * dshift[1:][:, None, :]
        _propagate(blocks, SV.reshape(m, k * p), F.reshape(m - 1, k * p))
        if want_x:
            # SX[j+1] = ((SX[j] + dU_j h_j) + (SV[j] - dU_j) tau_j (1 - e_j))
            #           + (v_j - u_j) ((1 - e_j) dtau_j - tau_j de_j): a running sum
            steps = np.empty((3 * (m - 1) + 1, k, p))
            steps[0] = SX[0]
            steps[1::3] = dU[:-1] * H[:, None, None]
            steps[2::3] = (SV[:-1] - dU[:-1]) * (TAU0 * OME)[:, None, None]
            steps[3::3] = (
                DVU[:, :, None] * (OME[:, None] * dTAU[:-1] - TAU0[:, None] * DE)[:, None, :]
            )
            SX[:] = np.add.accumulate(steps, axis=0)[::3]

    # every sample from the state at the start of its interval (a sample at a change
    # time belongs to the new interval; samples before T_0 to the first)
    edges = np.searchsorted(t, T, side="left")
    edges[0] = 0
    counts = np.empty(m, dtype=np.intp)
    np.subtract(edges[1:], edges[:-1], out=counts[:-1])
    counts[-1] = n - edges[-1]
    h = t - np.repeat(T, counts)
    tau_s = np.repeat(TAU, counts)
    e1 = np.exp(-h / tau_s)
    if not want_x:
        # axis-major (k or k p, n): the per-sample factors run along the long axis
        VU = V - U
        out_v = _gather_rows((U, VU), counts)
        out_v[1] *= e1
        out_v = np.ascontiguousarray((out_v[0] + out_v[1]).T)
        if sens:
            # dU (1 - e) + SV e + (v - u) de = dU + e ((SV - dU) + h (v - u) dtau / tau^2)
            C2 = (VU / (TAU * TAU)[:, None])[:, :, None] * dTAU[:, None, :]
            g = _gather_rows((C2, SV - dU, dU), counts)
            acc = g[0]
            acc *= h
            acc += g[1]
            acc *= e1
            acc += g[2]
            out_dv = np.ascontiguousarray(acc.T).reshape(n, k, p)
    else:
        J = np.repeat(np.arange(m), counts)
        tj = tau_s[:, None]
        e = e1[:, None]
        Uj = U[J]
        dvu = V[J] - Uj
        out_v = Uj + dvu * e
        out_x = X[J] + Uj * h[:, None] + dvu * tj * (1.0 - e)
        if sens:
            dUj, SVj = np.take(dU, J, axis=0), np.take(SV, J, axis=0)
            de = (e * (h[:, None] / tj**2))[:, :, None] * np.take(dTAU, J, axis=0)[:, None, :]
            out_dv = np.multiply(dUj, (1.0 - e)[:, :, None])
            buf = np.multiply(SVj, e[:, :, None])
            np.add(out_dv, buf, out=out_dv)
            np.add(out_dv, np.multiply(dvu[:, :, None], de, out=buf), out=out_dv)
            out_dx = (
                SX[J]
                + dUj * h[:, None, None]
                + (SVj - dUj) * (tj * (1.0 - e))[:, :, None]
                + dvu[:, :, None]
                * ((1.0 - e)[:, :, None] * dTAU[J][:, None, :] - tj[..., None] * de)
            )

    result = {"v": out_v}
    if want_x:
        result["x"] = out_x
    if sens:
        result["dv"] = out_dv
        if want_x:
            result["dx"] = out_dx
    return result


#: Largest number of intervals whose transfer matrix is formed at once (longer
#: command sequences are taken in blocks of this many, one block after the other).
_BLOCK = 128


def _transfer_blocks(E: NDArray) -> list[tuple[int, NDArray]]:
    """Transfer matrices of the recursion ``s[j+1] = E[j] s[j] + b[j]``, per block.

    Parameters
    ----------
    E : ndarray, shape (..., m - 1)
        The per-interval factors, each in [0, 1] (leading axes: independent
        recursions, e.g. candidates).

    Returns
    -------
    list of (start, L)
        For each block of states ``start .. start + B``, the lower-triangular
        ``L[..., r, i] = E[start + i] ... E[start + r - 1]`` (1 on the diagonal): the
        states are ``L @ [s[start], b[start], ..., b[start + B - 1]]``. Products of
        factors <= 1 only (no division, nothing to overflow).
    """
    out = []
    for start in range(0, E.shape[-1], _BLOCK):
        Eb = E[..., start : start + _BLOCK]
        b = Eb.shape[-1] + 1
        low, tri = _triangles(b)
        col = np.empty((*Eb.shape[:-1], b))
        col[..., 0] = 1.0
        col[..., 1:] = Eb
        L = np.multiply.accumulate(np.where(low, col[..., :, None], 1.0), axis=-2)
        L *= tri
        out.append((start, L))
    return out


def _propagate(blocks: list[tuple[int, NDArray]], S: NDArray, b: NDArray) -> None:
    """Fill ``S[..., 1:, :]`` from ``S[..., 0, :]`` by ``S[j+1] = E[j] S[j] + b[j]``.

    ``S`` has shape (..., m, w), ``b`` (..., m - 1, w) (leading axes broadcast
    against those of ``E``); ``blocks`` from :func:`_transfer_blocks`. A non-finite
    offset would reach the earlier states through the zeros of ``L`` (0 * inf);
    then the states are stepped one interval after the other instead.
    """
    w = S.shape[-1]
    if not blocks:
        return
    if not (np.all(np.isfinite(b)) and np.all(np.isfinite(S[..., 0, :]))):
        E = np.concatenate(
            [L[..., np.arange(1, L.shape[-1]), np.arange(L.shape[-1] - 1)] for _, L in blocks],
            axis=-1,
        )
        for j in range(S.shape[-2] - 1):
            S[..., j + 1, :] = E[..., j, None] * S[..., j, :] + b[..., j, :]
        return
    for start, L in blocks:
        nb = L.shape[-1] - 1
        c = np.empty((*S.shape[:-2], nb + 1, w))
        c[..., 0, :] = S[..., start, :]
        c[..., 1:, :] = b[..., start : start + nb, :]
        S[..., start + 1 : start + nb + 1, :] = L[..., 1:, :] @ c


def _affine_scan(E: NDArray, S: NDArray, b: NDArray) -> None:
    """:func:`_propagate` for many recursions at once, by a parallel-prefix scan.

    ``E`` (G, m - 1), ``S`` (G, m, w), ``b`` (G, m - 1, w). The composition of the
    maps ``s -> E[j] s + b[j]`` is associative, so all states follow in
    ``ceil(log2 m)`` whole-array steps (Hillis--Steele), from products of factors
    <= 1 only; faster than batched transfer matrices when ``G`` > 1.
    """
    m = S.shape[-2]
    c = S
    c[:, 1:] = b
    A = np.empty((E.shape[0], m))
    A[:, 0] = 0.0
    A[:, 1:] = E
    d = 1
    while d < m:
        c[:, d:] = c[:, d:] + A[:, d:, None] * c[:, :-d]
        A[:, d:] = A[:, d:] * A[:, :-d]
        d *= 2


@functools.lru_cache(maxsize=64)
def _triangles(b: int) -> tuple[NDArray, NDArray]:
    """Strictly lower (bool) and lower with diagonal (float) triangles of size ``b``."""
    low = np.tri(b, k=-1, dtype=bool)
    tri = np.tri(b)
    low.setflags(write=False)
    tri.setflags(write=False)
    return low, tri


def _gather_rows(arrays: tuple[NDArray, ...], counts: NDArray) -> NDArray:
    """Per-interval arrays (each (m, ...), same size), ``counts[j]`` times interval j.

    Returns shape (len(arrays), w, n): axis-major, one row per flattened trailing
    element, so per-sample factors broadcast along the contiguous axis.
    """
    m = arrays[0].shape[0]
    stack = np.empty((len(arrays), arrays[0].size // m, m))
    for i, a in enumerate(arrays):
        stack[i] = a.reshape(m, -1).T
    return np.repeat(stack, counts, axis=2)
