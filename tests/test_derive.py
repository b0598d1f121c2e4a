"""derive: inertia and mass from module segments, declared mass, or not at all."""

from __future__ import annotations

import numpy as np
import pytest

from ident import model
from ident.derive import Estimate, derive_mass_inertia, propagate


def test_propagate_linear_function_is_exact():
    cov = np.array([[4.0, 1.0], [1.0, 9.0]])
    value, se = propagate(lambda p: 2 * p[0] - p[1], np.array([1.0, 2.0]), cov)
    assert value == 0.0
    assert se == pytest.approx(np.sqrt(4 * 4 + 9 - 2 * 2 * 1))


def module_case(cov_scale=0.0):
    mass, inertia, m_mod, thrust, g, vmax = 1.067e6, 2.15, 5e5, 1.5e6, 1.35, 441.0
    tb = model.tau_from_inertia(inertia, mass)
    tm = model.propulsion_tau(inertia, mass, m_mod)
    vm = model.propulsion_vmax(vmax, g, thrust, mass, m_mod)
    cov = np.eye(4) * cov_scale
    mods = [
        {
            "name": "1MN Afterburner II",
            "tau": (tm, 1),
            "vmax": (vm, 3),
            "mass_addition_kg": m_mod,
            "thrust_n": thrust,
            "speed_factor": g,
        }
    ]
    return (tb, 0), (vmax, 2), mods, (lambda idx: cov[np.ix_(idx, idx)]), mass, inertia


def test_mass_and_inertia_from_a_module_segment():
    tau_base, vmax_base, mods, cov_of, mass, inertia = module_case()
    mi = derive_mass_inertia(tau_base, vmax_base, mods, cov_of, declared_mass_kg=9e9)
    assert mi.source == "module"
    assert mi.mass_kg.value == pytest.approx(mass, rel=1e-12)
    assert mi.inertia_modifier.value == pytest.approx(inertia, rel=1e-12)
    assert mi.mass_kg_from_speed.value == pytest.approx(mass, rel=1e-12)


def test_uncertain_taus_give_an_uncertain_mass():
    tau_base, vmax_base, mods, cov_of, *_ = module_case(cov_scale=1e-6)
    mi = derive_mass_inertia(tau_base, vmax_base, mods, cov_of, None)
    assert 0 < mi.mass_kg.stderr < 0.01 * mi.mass_kg.value


def test_declared_mass_is_used_only_without_a_module_segment():
    mi = derive_mass_inertia((2.294, 0), (441.0, 1), [], lambda idx: np.zeros((1, 1)), 1.067e6)
    assert mi.source == "declared"
    assert mi.inertia_modifier.value == pytest.approx(2.15, rel=1e-3)
    assert any("declared mass" in n for n in mi.notes)
    assert mi.mass_kg_from_speed is None


def test_nothing_to_derive_says_why():
    mi = derive_mass_inertia((2.294, 0), (441.0, 1), [], lambda idx: np.zeros((1, 1)), None)
    assert mi.mass_kg is None and mi.inertia_modifier is None
    assert "mass: no propulsion-module segment and no declared mass" in mi.notes


def test_estimate_json():
    assert Estimate(1.5, 0.1).to_dict() == {"value": 1.5, "stderr": 0.1}
    assert Estimate(None, None, 0.07).to_dict() == {"value": None, "upper_bound": 0.07}
    assert Estimate(float("nan"), float("inf")).to_dict() == {"value": None, "stderr": None}
