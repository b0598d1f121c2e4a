"""derive: inertia modifier and mass from the fitted time constants (docs/model.md).

- tau alone gives only the product ``I * M``; with the mass known,
  ``I = 1e6 tau / M``.
- with a propulsion module active in part of the log (its ``M_mod``, ``F``, ``g``
  known from the module event)::

      I = 1e6 (tau_mod - tau_base) / M_mod
      M = M_mod tau_base / (tau_mod - tau_base)          (from the time constants)
      M = g F / (VMAX_mod / VMAX_base - 1) - M_mod        (from the speeds)

Uncertainties are propagated to first order through the joint covariance of the
fitted parameters (the two time constants of one fit are correlated).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from ident import model
from ident.estimate import Estimate
from ident.numeric import finite_or_none, is_positive_finite

__all__ = [
    "Estimate",
    "MassInertia",
    "declared_attributes",
    "derive_mass_inertia",
    "finite_or_none",
    "propagate",
]


def propagate(fun, x: NDArray, cov: NDArray) -> tuple[float, float]:
    """Value and first-order standard error of ``fun(x)`` for ``x`` with covariance ``cov``.

    The gradient is taken by central differences, with steps scaled to ``x``.
    """
    x = np.asarray(x, dtype=float)
    value = float(fun(x))
    grad = np.empty(x.size)
    for i in range(x.size):
        h = 1e-6 * max(abs(x[i]), 1e-12)
        xp, xm = x.copy(), x.copy()
        xp[i] += h
        xm[i] -= h
        grad[i] = (fun(xp) - fun(xm)) / (2 * h)
    var = float(grad @ cov @ grad)
    return value, math.sqrt(max(var, 0.0))


@dataclass(frozen=True, slots=True)
class MassInertia:
    """Derived inertia modifier and masses, with a note for each choice or gap."""

    inertia_modifier: Estimate | None
    mass_kg: Estimate | None
    mass_kg_from_speed: Estimate | None
    notes: tuple[str, ...]
    source: str  # "module", "declared" or "none"


def derive_mass_inertia(
    tau_base: tuple[float, float] | None,
    vmax_base: tuple[float, float] | None,
    modules: list[dict],
    cov_of,
    declared_mass_kg: float | None,
) -> MassInertia:
    """Inertia modifier and mass from the fitted configurations.

    Parameters
    ----------
    tau_base, vmax_base : (value, index) or None
        The bare hull's fitted tau (s) and VMAX (m/s), with their index in the
        parameter covariance; None when the hull configuration is not identified.
    modules : list of dict
        One per single-module configuration: ``name``, ``tau`` and ``vmax`` as
        (value, index), ``mass_addition_kg``, ``thrust_n``, ``speed_factor``.
    cov_of : callable
        ``cov_of(indices) -> ndarray`` the covariance block of those parameters.
    declared_mass_kg : float or None
        Mass from ``/ship/attributes``; used only when the data cannot give it.
    """
    notes: list[str] = []
    if tau_base is None:
        return MassInertia(
            None,
            None,
            None,
            ("inertia and mass: the bare-hull time constant is not identified",),
            "none",
        )
    best = None
    for mod in modules:
        m_mod = mod["mass_addition_kg"]
        tm, itm = mod["tau"]
        tb, itb = tau_base
        if m_mod <= 0:
            notes.append(f"mass: module {mod['name']!r} adds no mass, so it cannot give the mass")
            continue
        idx = [itb, itm]
        cov = cov_of(idx)
        x = np.array([tb, tm])
        se_diff = math.sqrt(max(cov[0, 0] + cov[1, 1] - 2 * cov[0, 1], 0.0))
        if tm - tb <= 2.0 * se_diff or tm <= tb:
            notes.append(
                f"mass: tau with {mod['name']!r} ({tm:.4g} s) is not significantly above the "
                f"hull's ({tb:.4g} s), so the module segment cannot give the mass"
            )
            continue
        mass = propagate(lambda p, m=m_mod: model.mass_from_module_taus(p[0], p[1], m), x, cov)
        inertia = propagate(
            lambda p, m=m_mod: model.inertia_from_module_taus(p[0], p[1], m), x, cov
        )
        speed = None
        g, thrust = mod["speed_factor"], mod["thrust_n"]
        if vmax_base is not None and mod.get("vmax") is not None and g > 0 and thrust > 0:
            vb, ivb = vmax_base
            vm, ivm = mod["vmax"]
            c2 = cov_of([ivb, ivm])
            if vm > vb:
                speed = propagate(
                    lambda p, g=g, f=thrust, m=m_mod: model.mass_from_module_speeds(
                        p[0], p[1], g, f, m
                    ),
                    np.array([vb, vm]),
                    c2,
                )
        cand = (mass, inertia, speed, mod["name"])
        if best is None or mass[1] < best[0][1]:
            best = cand
    if best is not None:
        mass, inertia, speed, name = best
        notes.append(f"mass and inertia from the {name!r} segments (tau_mod / tau_base)")
        if speed is None:
            notes.append(
                "mass from speed: not available (no terminal speed with and without the module)"
            )
        return MassInertia(
            Estimate(*inertia),
            Estimate(*mass),
            Estimate(*speed) if speed is not None else None,
            tuple(notes),
            "module",
        )
    tb, itb = tau_base
    if is_positive_finite(declared_mass_kg):
        cov = cov_of([itb])
        se_tau = math.sqrt(max(cov[0, 0], 0.0))
        inertia = model.inertia_from_tau(tb, declared_mass_kg)
        notes.append(
            "mass: not identifiable from the data (no usable propulsion-module segment); "
            f"the declared mass {declared_mass_kg:.6g} kg is used for the inertia modifier"
        )
        return MassInertia(
            Estimate(inertia, inertia * se_tau / tb),
            Estimate(float(declared_mass_kg), 0.0),
            None,
            tuple(notes),
            "declared",
        )
    if not modules:
        notes.append("mass: no propulsion-module segment and no declared mass")
    else:
        notes.append("mass: no usable propulsion-module segment and no declared mass")
    notes.append("inertia modifier: needs the mass (tau gives only the product I * M)")
    return MassInertia(None, None, None, tuple(notes), "none")


def declared_attributes(attributes: dict | None) -> tuple[dict, list[str]]:
    """Declared attributes with unusable numbers set aside, and a note for each.

    Parameters
    ----------
    attributes : dict or None
        ``type_name``, ``mass_kg``, ``inertia_modifier``, ``max_velocity_mps`` as the
        log declares them.

    Returns
    -------
    attributes : dict
        The same keys; a number that is not finite and positive (or a non-string
        type name) is replaced by None.
    notes : list of str
    """
    out = dict(attributes or {})
    notes = []
    for key in ("mass_kg", "inertia_modifier", "max_velocity_mps"):
        value = out.get(key)
        if value is None:
            continue
        if is_positive_finite(value):
            out[key] = float(value)
            continue
        notes.append(f"declared {key} {value!r} is not a positive number: ignored")
        out[key] = None
    if out.get("type_name") is not None and not isinstance(out["type_name"], str):
        notes.append(f"declared type_name {out['type_name']!r} is not a string: ignored")
        out["type_name"] = None
    return out, notes
