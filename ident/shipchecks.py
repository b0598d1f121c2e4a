"""shipchecks: the checks that only a ship has (docs/checks.md).

``symmetry`` (accelerating against decelerating, axis against axis),
``module_mass_consistency``, ``declared_attributes``, ``integration_scheme`` and
``align_time``; see :mod:`ident.validate` for what each one tests.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
from numpy.typing import NDArray
from scipy import stats

from ident import model
from ident.checkmodel import (
    _config_group,
    _config_labels,
    _identified,
    _moving_axes,
    _sigma_eff,
    _stretch_inputs,
    _stretch_response,
    _zstat,
)
from ident.checkrefit import FitModel, info_se, refit_from
from ident.checkreport import Check
from ident.derive import propagate
from ident.fit import Experiment, FitResult
from ident.thresholds import Thresholds


def _check_symmetry(
    er, ex: Experiment, fit: FitResult, th: Thresholds, shared: FitModel | None = None
) -> Check:
    name = "symmetry"
    labels = _config_labels(er, ex)
    comparisons: list[tuple[str, float, float, float]] = []  # label, a, b, z
    parts: list[str] = []
    shared = shared if shared is not None else FitModel(ex, fit)

    # accelerating against decelerating intervals, per configuration
    split = shared.split()
    if split is not None:
        # from the first-order fit: each direction starts at its configuration's tau
        ex2, keys, start = split
        f2, info = refit_from(ex2, start, shared.split_output())
        se_info = info_se(info, _sigma_eff(f2, ex2, th))
        se_cov = np.sqrt(np.clip(np.diag(f2.cov_array)[: ex2.n_tau], 0, None))
        by_cfg: dict[int, dict[int, int]] = {}
        for i, (g, d) in enumerate(keys):
            by_cfg.setdefault(int(g), {})[int(d)] = i
        for g, dd in by_cfg.items():
            if 1 not in dd or -1 not in dd:
                continue
            ia, idd = dd[1], dd[-1]
            ta, td = float(f2.tau_s[ia]), float(f2.tau_s[idd])
            ok_a, se_a = _identified(ta, se_cov[ia], se_info[ia])
            ok_d, se_d = _identified(td, se_cov[idd], se_info[idd])
            if not (ok_a and ok_d):
                continue
            var = se_a**2 + se_d**2 - 2.0 * float(f2.cov_array[ia, idd])
            var = max(var, 0.25 * (se_a**2 + se_d**2))
            z = _zstat(ta - td, math.sqrt(var), th.rel_floor * max(ta, td))
            comparisons.append((f"{labels.get(g, g)} accel/decel", ta, td, z))
            parts.append(
                f"{labels.get(g, g)}: accelerating {ta:.4g} ± {se_a:.2g} s, "
                f"decelerating {td:.4g} ± {se_d:.2g} s (z = {z:.2f})"
            )

    # each axis alone
    axes = _moving_axes(ex, fit, th) if ex.k > 1 else []
    if len(axes) > 1:
        per_axis: dict[int, list[tuple[int, float, float]]] = {}
        for a in axes:
            exa = dataclasses.replace(ex, y=ex.y[:, [a]], w=ex.w[:, [a]])
            # the joint fit's parameters, with this axis's initial states only (and
            # the joint model's output and Jacobian there, this axis's part)
            theta_a, y_a, J_a = shared.axis_output(a)
            fa, info = refit_from(exa, theta_a, (y_a, J_a))
            se_info = info_se(info, _sigma_eff(fa, exa, th))
            se_cov = np.sqrt(np.clip(np.diag(fa.cov_array)[: exa.n_tau], 0, None))
            for g in range(exa.n_tau):
                if not np.any(exa.tau_group == g):
                    continue
                t_g = float(fa.tau_s[g])
                ok, se = _identified(t_g, se_cov[g], se_info[g])
                if ok:
                    per_axis.setdefault(g, []).append((a, t_g, se))
        axis_names = "xyz"
        for g, lst in per_axis.items():
            if len(lst) < 2:
                continue
            parts.append(
                f"{labels.get(g, g)} per axis: "
                + ", ".join(f"{axis_names[a]} {t:.4g} ± {se:.2g} s" for a, t, se in lst)
            )
            # homogeneity of the axes' estimates: one chi-square test per configuration
            taus = np.array([t for _, t, _ in lst])
            var = np.array([se**2 + (th.rel_floor * t) ** 2 for _, t, se in lst])
            mean = float(np.sum(taus / var) / np.sum(1.0 / var))
            q = float(np.sum((taus - mean) ** 2 / var))
            p = float(stats.chi2.sf(q, len(lst) - 1))
            z = float(stats.norm.isf(p / 2.0)) if p > 0 else math.inf
            lo, hi = int(np.argmin(taus)), int(np.argmax(taus))
            pair = f"{axis_names[lst[hi][0]]}/{axis_names[lst[lo][0]]}"
            comparisons.append((f"{labels.get(g, g)} {pair}", taus[hi], taus[lo], z))
            parts[-1] += f" (chi2({len(lst) - 1}) = {q:.2f}, p = {p:.2g}, z = {z:.2f})"
    if not comparisons:
        return Check(
            name,
            None,
            th.z_max,
            None,
            "nothing to compare: no configuration has both accelerating and decelerating "
            "steps, or more than one moving axis, that pin tau",
        )
    worst = max(comparisons, key=lambda c: c[3])
    passed = worst[3] <= th.z_max
    detail = "; ".join(parts)
    if not passed:
        detail = f"tau differs ({worst[0]}: {worst[1]:.4g} vs {worst[2]:.4g} s): " + detail
    return Check(name, worst[3], th.z_max, passed, detail)


def _check_module_mass(er, ex: Experiment, fit: FitResult, th: Thresholds) -> Check:
    name = "module_mass_consistency"
    configs = list(getattr(er, "configurations", ()) or ())
    hull = next((c for c in configs if not c.modules), None)
    mods = [
        c
        for c in configs
        if len(c.modules) == 1 and c.mass_addition_kg > 0 and c.thrust_n > 0 and c.speed_factor > 0
    ]
    if hull is None or not mods:
        return Check(name, None, th.z_max, None, "no propulsion-module segment (with the hull's)")
    gb = _config_group(er, ex, hull)
    parts, zs = [], []
    for c in mods:
        gm = _config_group(er, ex, c)
        if gb is None or gm is None:
            continue
        idx = [fit.tau_index[gb], fit.tau_index[gm], fit.gain_index[gb], fit.gain_index[gm]]
        x = np.array([fit.tau_s[gb], fit.tau_s[gm], fit.gain[gb], fit.gain[gm]], dtype=float)
        cov = fit.cov_array[np.ix_(idx, idx)]
        m_mod, g, force = c.mass_addition_kg, c.speed_factor, c.thrust_n
        if not np.all(np.isfinite(x)) or x[0] <= 0 or x[2] <= 0:
            continue

        # M_mod / M, once from the time constants and once from the terminal speeds
        # (docs/model.md); equal means tau_mod / tau_base = (M + M_mod) / M
        def q_tau(p):
            return model.module_mass_ratio_from_taus(p[0], p[1])

        def q_speed(p, m_mod=m_mod, g=g, force=force):
            return model.module_mass_ratio_from_speeds(p[2], p[3], g, force, m_mod)

        with np.errstate(divide="ignore", invalid="ignore"):
            diff, se = propagate(lambda p: q_tau(p) - q_speed(p), x, cov)
            qt, qs = float(q_tau(x)), float(q_speed(x))
        z = _zstat(diff, se, th.rel_floor * max(abs(qt), abs(qs), 1e-12))
        if not math.isfinite(z):
            continue
        zs.append(z)
        label = c.modules[0]
        mt = er.mass_kg
        ms = er.mass_kg_from_speed
        m_tau = m_mod / qt if qt > 0 else math.inf
        m_speed = m_mod / qs if qs > 0 else math.inf
        _, se_ratio = propagate(lambda p: p[1] / p[0], x, cov)
        with np.errstate(divide="ignore", invalid="ignore"):
            _, se_pred = propagate(lambda p: 1.0 + q_speed(p), x, cov)
        txt = (
            f"{label}: M from taus {m_tau:.5g} kg, from speeds {m_speed:.5g} kg; "
            f"tau_mod/tau_base {x[1] / x[0]:.5g} ± {se_ratio:.2g} against "
            f"(M + M_mod)/M {1.0 + qs:.5g} ± {se_pred:.2g} (z = {z:.2f})"
        )
        if mt is not None and ms is not None and mt.value is not None and ms.value is not None:
            txt += f" [derive: {mt.value:.5g} ± {mt.stderr or 0:.2g} and {ms.value:.5g} ± {ms.stderr or 0:.2g} kg]"
        parts.append(txt)
    if not zs:
        return Check(name, None, th.z_max, None, "module configuration not identified in the fit")
    worst = max(zs)
    passed = worst <= th.z_max
    detail = "; ".join(parts)
    if not passed:
        detail = "the two mass estimates disagree: " + detail
    return Check(name, worst, th.z_max, passed, detail)


def _rounding_tol(value: float) -> float:
    """Relative half-unit of the last decimal of a value's shortest representation.

    ``2.15`` may stand for anything in [2.145, 2.155): 0.23 %. Whole numbers count
    to the unit (their trailing zeros are ambiguous; :attr:`Thresholds.declared_rel_tol`
    covers a mass rounded to thousands of kg).
    """
    if not (value and math.isfinite(value)):
        return 0.0
    text = repr(float(abs(value))).lower()
    mant, _, exp = text.partition("e")
    decimals = len(mant.partition(".")[2].rstrip("0")) - (int(exp) if exp else 0)
    unit = 10.0 ** (-max(decimals, 0))
    return 0.5 * unit / abs(value)


def _expected_sources(er, expected_ship) -> tuple[list[tuple[str, dict]], list[str]]:
    """(label, {mass_kg, inertia_modifier, max_velocity_mps}) to compare with, and notes.

    A declared value that is not a positive finite number is left out, with a note.
    """
    out, notes = [], []
    attrs = dict(getattr(er, "attributes", {}) or {})
    declared = {}
    for k in ("mass_kg", "inertia_modifier", "max_velocity_mps"):
        v = attrs.get(k)
        if v is None:
            continue
        if isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) and v > 0:
            declared[k] = float(v)
        else:
            notes.append(f"declared {k} {v!r} is not a positive number: ignored")
    if declared:
        out.append(("declared", declared))
    if expected_ship is not None:
        out.append(
            (
                f"catalogue {expected_ship.name}",
                {
                    "mass_kg": expected_ship.mass_kg,
                    "inertia_modifier": expected_ship.inertia_modifier,
                    "max_velocity_mps": expected_ship.max_velocity_mps,
                },
            )
        )
    return out, notes


def _check_declared(
    er, ex, fit, th: Thresholds, expected_ship, catalogue_miss: str | None
) -> Check:
    name = "declared_attributes"
    if catalogue_miss:
        return Check(name, None, th.z_max, False, catalogue_miss)
    sources, bad_values = _expected_sources(er, expected_ship)
    if sources and getattr(er, "timing", "") == "blind":
        return Check(
            name,
            None,
            th.z_max,
            None,
            "no command topic: which segments are full-speed hull ones is unknown, so the "
            "fitted values cannot be set against the declaration",
        )
    if not sources:
        why = "; ".join(bad_values) or "no declared attributes (/ship/attributes)"
        return Check(name, None, th.z_max, None, why)
    rows: list[tuple[str, float, float, float, float, float]] = []  # label, fit, se, decl, tol, z
    notes: list[str] = list(bad_values)

    def compare(label: str, est_value, est_se, decl: float, tol_rel: float) -> None:
        if est_value is None or not math.isfinite(est_value):
            notes.append(f"{label}: not identified")
            return
        se = est_se if est_se is not None and math.isfinite(est_se) else math.inf
        if not math.isfinite(decl):
            rows.append((label, float(est_value), se, decl, math.inf, math.inf))
            return
        tol = max(th.declared_rel_tol, tol_rel) * abs(decl)
        excess = max(abs(est_value - decl) - tol, 0.0)
        z = _zstat(excess, se, th.rel_floor * abs(decl)) if excess > 0 else 0.0
        rows.append((label, float(est_value), se, decl, tol, z))

    configs = list(getattr(er, "configurations", ()) or ())
    mass_from_data = er.mass_kg is not None and er.mass_kg.value is not None
    for src, vals in sources:
        m, i_mod, vmax = (vals.get(k) for k in ("mass_kg", "inertia_modifier", "max_velocity_mps"))
        for c in configs:
            lab = ", ".join(c.modules) or "hull"
            m_mod = c.mass_addition_kg if c.modules else 0.0
            if m is not None and i_mod is not None:
                tau_decl = model.tau_from_inertia(i_mod, m + m_mod)
                compare(
                    f"{src} tau ({lab})",
                    c.tau_s.value,
                    c.tau_s.stderr,
                    tau_decl,
                    _rounding_tol(i_mod) + _rounding_tol(m),
                )
            if vmax is not None and c.vmax_mps is not None:
                if not c.modules:
                    v_decl, tol = vmax, _rounding_tol(vmax)
                elif m is not None and len(c.modules) == 1 and c.thrust_n > 0:
                    v_decl = model.propulsion_vmax(vmax, c.speed_factor, c.thrust_n, m, m_mod)
                    tol = _rounding_tol(vmax) + _rounding_tol(m)
                else:
                    continue
                compare(f"{src} VMAX ({lab})", c.vmax_mps.value, c.vmax_mps.stderr, v_decl, tol)
        # inertia and mass: only where the data give the mass themselves
        declared_mass_used = (
            mass_from_data
            and er.mass_kg.stderr == 0.0
            and er.mass_kg.value == sources[0][1].get("mass_kg")
        )
        if mass_from_data and not declared_mass_used:
            if m is not None:
                compare(f"{src} mass", er.mass_kg.value, er.mass_kg.stderr, m, _rounding_tol(m))
            if i_mod is not None and er.inertia_modifier is not None:
                compare(
                    f"{src} inertia modifier",
                    er.inertia_modifier.value,
                    er.inertia_modifier.stderr,
                    i_mod,
                    _rounding_tol(i_mod),
                )
        elif src == sources[0][0]:
            notes.append("mass and inertia not identified from the log (tau gives only I * M)")
    if not rows:
        return Check(name, None, th.z_max, None, "; ".join(notes) or "nothing to compare")
    worst = max(rows, key=lambda r: r[5])
    passed = worst[5] <= th.z_max
    shown = [f"{lab} {v:.5g} ± {se:.2g} vs {d:.5g} (z = {z:.2f})" for lab, v, se, d, _, z in rows]
    detail = "; ".join(shown + notes)
    if not passed:
        bad = [r for r in rows if r[5] > th.z_max]
        detail = (
            "fitted values disagree with the declaration: "
            + ", ".join(f"{r[0]} {r[1]:.5g} vs {r[3]:.5g}" for r in bad)
            + "; "
            + detail
        )
    return Check(name, worst[5], th.z_max, passed, detail)


def _positions_for(er, ex: Experiment, states) -> NDArray | None:
    """Measured positions at the experiment's sample times, shape (n, 3), or None."""
    if ex.measured == "position":
        return ex.y
    if states is None:
        states = getattr(er, "states", None)
    if states is None:
        return None
    try:
        t = np.asarray(states["t_s"], dtype=float)
        xyz = np.column_stack([np.asarray(states[c], dtype=float) for c in ("x", "y", "z")])
    except (KeyError, TypeError, ValueError):
        return None
    order = np.argsort(t, kind="stable")
    t, xyz = t[order], xyz[order]
    idx = np.searchsorted(t, ex.t)
    idx = np.clip(idx, 0, max(t.size - 1, 0))
    if t.size == 0:
        return None
    match = np.abs(t[idx] - ex.t) <= 1e-9 * np.maximum(1.0, np.abs(ex.t))
    out = np.full((ex.t.size, 3), np.nan)
    out[match] = xyz[idx[match]]
    if np.isfinite(out).all(axis=1).sum() < 5:
        return None
    return out[:, : ex.k] if ex.k <= 3 else None


#: The Euler path is built tick by tick over a stretch; a stretch with fewer samples
#: than one per this many ticks (a clock jump, a huge gap) gives it no evidence.
_MAX_TICKS_PER_SAMPLE = 100


def _scheme_from_positions(
    ex: Experiment, fit: FitResult, xm: NDArray, tick: float
) -> tuple[float, float, int] | None:
    """Weight ``a`` of the exact update in the position increments, its s.e., and N.

    Each measured increment between consecutive samples is regressed as
    ``dx = dx_euler + a (dx_exact - dx_euler)``: ``dx_exact`` from the fitted model's
    continuous position (what the exact update gives at ticks), ``dx_euler`` from
    ``x[n+1] = x[n] + v[n] dt`` on the fitted tick velocities (linear between ticks).
    Position noise makes the increments MA(1); the variance of ``a`` accounts for it.
    """
    ys, ds = [], []
    for s in range(ex.n_stretch):
        samples = np.flatnonzero(ex.sample_stretch == s)
        if samples.size < 3:
            continue
        t = ex.t[samples]
        T = _stretch_inputs(ex, fit, s)[0]
        phase = float(np.median(np.mod(T[1:], tick))) if T.size > 1 else float(t[0] % tick)
        k0 = math.ceil((t[0] - phase) / tick - 1e-9)
        k1 = math.floor((t[-1] - phase) / tick + 1e-9)
        if k1 - k0 < 2 or k1 - k0 > _MAX_TICKS_PER_SAMPLE * samples.size + 1000:
            continue  # too short, or samples too sparse for a tick-by-tick Euler path
        ticks = phase + tick * np.arange(k0, k1 + 1)
        allt = np.union1d(t, ticks)
        out = _stretch_response(ex, fit, s, allt, want_x=True)
        v_all, x_all = out["v"], out["x"]
        at_tick = np.searchsorted(allt, ticks)
        at_samp = np.searchsorted(allt, t)
        v_tick = v_all[at_tick]
        x_e = np.vstack([np.zeros((1, ex.k)), np.cumsum(v_tick[:-1] * tick, axis=0)])
        x_e = x_e + x_all[at_tick[0]]
        use = t >= ticks[0] - 1e-12
        use &= t <= ticks[-1] + 1e-12
        x_euler = np.column_stack([np.interp(t, ticks, x_e[:, a]) for a in range(ex.k)])
        x_exact = x_all[at_samp]
        meas = xm[samples]
        ok = use[:, None] & np.isfinite(meas)
        dm = np.diff(meas, axis=0)
        de = np.diff(x_euler, axis=0)
        dd = np.diff(x_exact, axis=0) - de
        okd = ok[1:] & ok[:-1]
        ys.append(np.where(okd, dm - de, np.nan))
        ds.append(np.where(okd, dd, np.nan))
    if not ys:
        return None
    y = np.vstack(ys)
    d = np.vstack(ds)
    good = np.isfinite(y) & np.isfinite(d)
    y0, d0 = np.where(good, y, 0.0), np.where(good, d, 0.0)
    sdd = float(np.sum(d0**2))
    if sdd <= 0:
        return None
    a = float(np.sum(d0 * y0)) / sdd
    r = np.where(good, y0 - a * d0, 0.0)
    # HAC variance with the MA(1) lag (position noise differenced), clipped at a floor
    v0 = float(np.sum((d0 * r) ** 2))
    v1 = float(np.sum(d0[1:] * r[1:] * d0[:-1] * r[:-1]))
    var = max(v0 + 2.0 * v1, 0.25 * v0)
    return a, math.sqrt(var) / sdd, int(good.sum())


def _check_scheme(er, ex, fit, th: Thresholds, expected_ship, states) -> Check:
    name = "integration_scheme"
    timing = getattr(er, "timing", "")
    tick = getattr(er, "tick_s", None)
    if timing != "tick" or not tick:
        return Check(
            name, None, th.z_max, None, f"not a tick-based trace (timing: {timing or 'n/a'})"
        )
    parts: list[str] = []
    verdicts: list[tuple[str, float]] = []  # scheme, z of the exact hypothesis

    xm = _positions_for(er, ex, states)
    if xm is not None:
        res = _scheme_from_positions(ex, fit, xm, float(tick))
        if res is not None:
            a, se, n = res
            se_eff = math.sqrt(se**2 + th.rel_floor**2)
            z_exact = max(abs(a - 1.0) - th.scheme_tol, 0.0) / se_eff
            z_euler = max(abs(a) - th.scheme_tol, 0.0) / se_eff
            scheme = _name_scheme(z_exact, z_euler, th.z_max)
            parts.append(
                f"positions: exact-update weight {a:.4f} ± {se:.2g} over {n} increments "
                f"(1 = exact, 0 = Euler) -> {scheme}"
            )
            verdicts.append((scheme, z_exact))
    if not verdicts:
        tau_ref = _reference_tau(er, expected_ship)
        hull = next((c for c in er.configurations if not c.modules), None)
        if tau_ref is not None and hull is not None and hull.tau_s.value is not None:
            tau_ref, src, tol_rel = tau_ref
            dt = float(tick)
            tau, se_tau = hull.tau_s.value, hull.tau_s.stderr or 0.0
            k_fit = model.exact_factor(dt, tau)
            se_k = k_fit * dt / tau**2 * se_tau  # dk/dtau * se
            k_exact = model.exact_factor(dt, tau_ref)
            k_euler = model.euler_factor(dt, tau_ref)
            tol_k = k_exact * dt / tau_ref * max(th.declared_rel_tol, tol_rel)
            floor = th.rel_floor * k_exact
            z_exact = _zstat(max(abs(k_fit - k_exact) - tol_k, 0.0), se_k, floor)
            z_euler = _zstat(max(abs(k_fit - k_euler) - tol_k, 0.0), se_k, floor)
            scheme = _name_scheme(z_exact, z_euler, th.z_max)
            parts.append(
                f"per-tick factor {k_fit:.4f} ± {se_k:.2g} against {src} tau {tau_ref:.4g} s: "
                f"exact {k_exact:.4f}, Euler {k_euler:.4f} -> {scheme}"
            )
            if scheme == "unknown":
                scheme = "undetermined"
                parts.append(
                    "the fitted tau matches neither update with that tau "
                    "(see declared_attributes): positions are needed to name the scheme"
                )
            verdicts.append((scheme, z_exact))
    if not verdicts:
        return Check(
            name,
            None,
            th.z_max,
            None,
            "velocity-only tick samples without a declared tau: exact and Euler updates "
            "both give geometric sequences (positions or the declared attributes tell "
            "them apart)",
        )
    scheme, z = verdicts[0]
    if scheme == "undetermined":
        return Check(name, z, th.z_max, None, "scheme undetermined; " + "; ".join(parts))
    passed = scheme == "exact"
    head = {
        "exact": "exact exponential update",
        "euler": "Euler update detected (a biased per-tick step, not the exact solution)",
        "unknown": "unknown update: neither the exact nor the Euler step",
    }[scheme]
    return Check(name, z, th.z_max, passed, f"{head}; " + "; ".join(parts), {"scheme": scheme})


def _name_scheme(z_exact: float, z_euler: float, z_max: float) -> str:
    exact_ok, euler_ok = z_exact <= z_max, z_euler <= z_max
    if exact_ok and euler_ok:
        return "undetermined"
    if exact_ok:
        return "exact"
    if euler_ok:
        return "euler"
    return "unknown"


def _reference_tau(er, expected_ship) -> tuple[float, str, float] | None:
    attrs = dict(getattr(er, "attributes", {}) or {})
    m, i_mod = attrs.get("mass_kg"), attrs.get("inertia_modifier")
    if all(
        isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x) and x > 0
        for x in (m, i_mod)
    ):
        return model.tau_from_inertia(i_mod, m), "declared", _rounding_tol(i_mod) + _rounding_tol(m)
    if expected_ship is not None:
        s = expected_ship
        return (
            s.tau_s,
            f"catalogue {s.name}",
            _rounding_tol(s.inertia_modifier) + _rounding_tol(s.mass_kg),
        )
    return None


def _check_align(er, ex: Experiment, fit: FitResult, th: Thresholds, expected_ship) -> Check:
    name = "align_time"
    if getattr(er, "timing", "") == "blind":
        return Check(name, None, None, None, "no command topic: full-speed segments unknown")
    if ex.measured == "position":
        return Check(name, None, None, None, "position-only trace: speed is not measured")
    tick = getattr(er, "tick_s", None) if getattr(er, "timing", "") == "tick" else None
    sig = _sigma_eff(fit, ex, th)
    # the model's speed at the samples: the fit's own output (velocity, no offset)
    own = not ex.offset and np.shape(fit.yhat) == np.shape(ex.y)
    results = []
    for s in range(ex.n_stretch):
        samples = np.flatnonzero(ex.sample_stretch == s)
        if samples.size < 3:
            continue
        t = ex.t[samples]
        if own:
            T, U, iv = _stretch_inputs(ex, fit, s)
            v_model = fit.yhat[samples]
        else:
            out = _stretch_response(ex, fit, s, t)
            T, U, iv, v_model = out["T"], out["U"], out["iv"], out["v"]
        start = _stretch_response(ex, fit, s, np.maximum(T, t[0]))["v"]
        speed_model = np.linalg.norm(v_model, axis=1)
        speed_meas = np.linalg.norm(ex.y[samples], axis=1)
        # intervals that surely fail the first tests below (a margin far above the
        # rounding by which these norms differ from the ones there), left out at once
        frac_all = np.linalg.norm(ex.w[iv], axis=1)
        u_all = np.linalg.norm(U, axis=1)
        rest_all = np.maximum(0.01 * u_all, th.z_max * sig) * (1.0 + 1e-9)
        skip = (frac_all < 1.0 - 2e-9) | np.all(U == 0, axis=1)
        skip |= np.linalg.norm(start, axis=1) > rest_all
        for j in np.flatnonzero(~skip):
            frac = float(np.linalg.norm(ex.w[iv[j]]))
            u = float(np.linalg.norm(U[j]))
            if frac < 1.0 - 1e-9 or u <= 0:
                continue
            if np.linalg.norm(start[j]) > max(0.01 * u, th.z_max * sig):
                continue  # not from rest
            tau = float(fit.tau_s[ex.tau_group[iv[j]]])
            end = T[j + 1] if j + 1 < T.size else np.inf
            predicted = model.align_time(tau)
            pred = predicted if tick is None else model.align_time_ticks(tau, tick) * tick
            inside = np.flatnonzero((t >= T[j] - 1e-9) & (t < end - 1e-9))
            if inside.size < 3 or t[inside[-1]] - T[j] < pred:
                continue
            level = model.ALIGN_FRACTION * u
            over_m = inside[speed_model[inside] >= level * (1 - 1e-12)]
            over_d = inside[np.isfinite(speed_meas[inside]) & (speed_meas[inside] >= level)]
            if over_m.size == 0:
                continue
            i_pred = int(over_m[0])
            i_obs = int(over_d[0]) if over_d.size else int(inside[-1])
            lo, hi = sorted((i_pred, i_obs))
            gap = np.abs(speed_meas[lo:hi] - level)
            ok = bool(np.all(gap <= th.z_max * sig)) if hi > lo else True
            results.append(
                (float(T[j]), tau, predicted, pred, t[i_obs] - T[j], t[i_pred] - T[j], ok)
            )
    if not results:
        return Check(
            name, None, None, None, "no segment starts from rest at full speed and lasts to 75 %"
        )
    bad = [r for r in results if not r[6]]
    shown = bad[0] if bad else results[0]
    t0, tau, predicted, _, obs, model_cross, _ = shown
    ticks = ""
    if tick is not None:
        n_pred = model.align_time_ticks(tau, tick)
        ticks = f", warp at tick {n_pred} ({n_pred * tick:g} s after the command acts)"
        ref = _reference_tau(er, expected_ship)
        if ref is not None:
            ticks += f" (the {ref[1]} tau {ref[0]:.4g} s gives tick {model.align_time_ticks(ref[0], tick)})"
    detail = (
        f"from rest at t={t0:.4g} s: ln 4 * tau = {predicted:.4g} s{ticks}; the data reach "
        f"75 % of VMAX at the sample {obs:.4g} s in, the fitted model at {model_cross:.4g} s"
    )
    if not bad and obs != model_cross:
        detail += " (the samples between are within the noise of 75 %)"
    if len(results) > 1:
        detail += f"; {len(results)} such segments, {len(results) - len(bad)} consistent"
    if bad:
        detail = "the data reach 75 % of VMAX away from the predicted time: " + detail
    return Check(name, obs, model_cross, not bad, detail)
