"""The choice of timing model: a losing candidate given up by the screen, a winner fitted.

:func:`ident.fit.fit_unless_worse` with a ``guess`` first takes a few Gauss--Newton
steps from it (:func:`ident.fit._screen`); the pipeline's choice must be the one a
full fit of every candidate gives.
"""

from __future__ import annotations

import numpy as np
import pytest

import ident.fit as fit
import ident.pipeline as pipeline
from ident.read import read_log
from ident.simulate import simulate


def _candidates(tmp_path, monkeypatch, *, tick_s, delay_s):
    """The pipeline's second candidates (experiment, BIC to beat, guess) on a Rifter log
    whose commands are logged ``delay_s`` before they act, and the chosen timing."""
    path = tmp_path / "rifter.mcap"
    simulate(path, "Rifter", tick_s=tick_s, noise_v=0.5, seed=3, duration=120.0)
    (e,) = read_log(path).entities.values()
    commands, modules = e.commands.copy(), e.modules.copy()
    commands["t_s"] -= delay_s
    if len(modules):
        modules["t_s"] -= delay_s
    seen = []
    original = pipeline.fit_unless_worse

    def capture(ex, bic_above, guess=None):
        seen.append((ex, bic_above, guess))
        return original(ex, bic_above, guess)

    monkeypatch.setattr(pipeline, "fit_unless_worse", capture)
    r = pipeline.identify_entity(e.entity, e.states, commands, modules, e.attributes)
    return seen, r.timing


def test_screen_gives_up_the_dead_time_model_of_a_tick_server(tmp_path, monkeypatch):
    seen, timing = _candidates(tmp_path, monkeypatch, tick_s=1.0, delay_s=0.0)
    assert timing == "tick"
    (ex, bic_above, guess) = [c for c in seen if c[0].n_shift == 1][0]
    # the full fit loses, and the screen says so before the grid start is paid for
    assert fit.fit_experiment(ex, stderr="jacobian").bic > bic_above
    assert fit._screen(ex, np.asarray(guess, dtype=float), bic_above)
    assert fit.fit_unless_worse(ex, bic_above, guess) is None


def test_screen_keeps_a_dead_time_that_wins(tmp_path, monkeypatch):
    seen, timing = _candidates(tmp_path, monkeypatch, tick_s=0.05, delay_s=0.4)
    assert timing == "dead_time"
    (ex, bic_above, guess) = [c for c in seen if c[0].n_shift == 1][0]
    full = fit.fit_experiment(ex, stderr="jacobian")
    assert full.bic < bic_above
    assert full.params["dead_time_s"] == pytest.approx(0.4, abs=0.05)
    assert not fit._screen(ex, np.asarray(guess, dtype=float), bic_above)
    res = fit.fit_unless_worse(ex, bic_above, guess)
    assert res is not None
    np.testing.assert_array_equal(res.x, full.x)
