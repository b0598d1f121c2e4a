"""Tests of ident.events: each event kind injected into a clean first-order trace."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from ident.errors import InsufficientDataError, InvalidDataError
from ident.events import EVENT_KINDS, Event, detect_events
from ident.model import exact_update

TAU = 2.29  # Rifter, s
VMAX = 441.0  # m/s
NOISE_V = 1.0  # m/s, as in the independent generator
NOISE_X = 1.0  # m
N = 120  # 1 s ticks


def commands(rng: np.random.Generator, n: int, period: int = 30) -> np.ndarray:
    """Commanded velocity per tick: a new random direction and fraction every ``period``."""
    u = np.empty((n, 3))
    for s in range(0, n, period):
        d = rng.standard_normal(3)
        u[s : s + period] = d / np.linalg.norm(d) * VMAX * rng.uniform(0.3, 1.0)
    return u


def flight(u: np.ndarray, kicks: dict[int, np.ndarray] | None = None):
    """Server ticks (1 s, exact update) under commands ``u``; ``kicks``: tick -> dv added.

    Returns t (n,), v (n, 3), x (n, 3), noise-free.
    """
    n = u.shape[0]
    v, x = np.zeros((n, 3)), np.zeros((n, 3))
    for i in range(1, n):
        v[i], x[i] = exact_update(v[i - 1], x[i - 1], u[i - 1], 1.0, TAU)
        if kicks and i in kicks:  # a collision between ticks i-1 and i, half a tick before
            vk, xk = exact_update(v[i - 1], x[i - 1], u[i - 1], 0.5, TAU)
            v[i], x[i] = exact_update(vk + kicks[i], xk, u[i - 1], 0.5, TAU)
    return np.arange(float(n)), v, x


def noisy(rng, v, x):
    return v + NOISE_V * rng.standard_normal(v.shape), x + NOISE_X * rng.standard_normal(x.shape)


def kinds(events):
    return [e.kind for e in events]


# --------------------------------------------------------------------------- each kind


# (in positions at 1 Hz the jerk of the command changes hides such a kick: the smoother's
# process noise is then large; velocity is what a server recorder logs)
@pytest.mark.parametrize("measured", ["velocity"])
def test_collision_found_with_its_time_and_size(measured):
    rng = np.random.default_rng(1)
    u = commands(rng, N)
    kick = np.array([0.4 * VMAX, 0.0, 0.0])  # the 0.4 VMAX kick
    t, v, x = flight(u, {45: kick})
    vn, xn = noisy(rng, v, x)
    ev = detect_events(t, **{measured: vn if measured == "velocity" else xn})
    assert kinds(ev) == ["collision"]
    assert ev[0].t_start_s == 45.0 and ev[0].unit == "m/s"
    # the kick's size: 176 m/s at the kick, seen half a tick later in velocity
    assert 0.5 * 176.4 < ev[0].size < 1.5 * 176.4


# The benchmark ship the smoother missed (disturbed_coverage --seed 22, incursus-2): a
# 0.4 VMAX kick 7 ticks after a stop from full speed, while the x axis still relaxes at
# 23 m/s per tick from 418 m/s. Its commands and module changes, (start, end, command
# m/s, tau s) per stretch; the kick at the tick boundary 28, right after that sample.
INCURSUS = [
    (0, 2, (0.0, 0.0, 0.0), 2.34384),
    (2, 21, (418.0, 0.0, 0.0), 2.34384),
    (21, 40, (0.0, 0.0, 0.0), 2.34384),
    (40, 59, (0.0, 125.4, 167.2), 2.34384),
    (59, 87, (0.0, 291.5878, 388.7838), 3.48384),  # afterburner on
    (87, 106, (0.0, 125.4, 167.2), 2.34384),
    (106, 126, (0.0, 0.0, 0.0), 2.34384),
]
INCURSUS_CT = [1.3, 21.0, 39.3, 59.0, 86.6, 105.3]
INCURSUS_KICK = np.array([-113.409, 103.275, 66.547])  # |kick| 167.2 m/s


@pytest.mark.parametrize("seed", range(5))
def test_kick_while_the_dominant_axis_still_relaxes_is_a_collision(seed):
    n = 126
    v = np.zeros((n, 3))
    for i in range(n - 1):
        _, _, u, tau = next(s for s in INCURSUS if s[0] <= i < s[1])
        vi = v[i] + (INCURSUS_KICK if i == 28 else 0.0)
        v[i + 1] = np.asarray(u) - (np.asarray(u) - vi) * np.exp(-1.0 / tau)
    vn = v + NOISE_V * np.random.default_rng(seed).standard_normal(v.shape)
    ev = detect_events(np.arange(float(n)), velocity=vn, command_t=INCURSUS_CT)
    assert kinds(ev) == ["collision"]  # the smoother alone named nothing (all 5 seeds)
    assert ev[0].t_start_s == 29.0  # the first kicked sample
    assert ev[0].size == pytest.approx(np.linalg.norm(INCURSUS_KICK), rel=0.03)


def test_warp_from_speeds_and_from_the_command():
    rng = np.random.default_rng(2)
    u = commands(rng, N)
    t, v, x = flight(u)
    au = 1.496e11
    v[50:70] = au * np.array([1.0, 0.0, 0.0])  # 20 ticks at AU/s
    v[70:] = 0.0  # lands at rest, then holds still until the next command at 90
    t2, v2, x2 = flight(u[70:].copy())
    v[70:], x[70:] = v2, x2 + 20 * au
    vn, _ = noisy(rng, v, x)
    ev = detect_events(t, velocity=vn, vmax_mps=VMAX)
    assert kinds(ev) == ["warp"]
    assert (ev[0].t_start_s, ev[0].t_end_s) == (50.0, 70.0)
    assert ev[0].size > au
    # without VMAX the absolute ceiling; with the warp command logged at 46 s, from there
    assert kinds(detect_events(t, velocity=vn)) == ["warp"]
    ev = detect_events(
        t, velocity=vn, command_t=[0.0, 46.0, 90.0], command_mode=["goto", "warp", "goto"]
    )
    assert kinds(ev) == ["warp"] and (ev[0].t_start_s, ev[0].t_end_s) == (46.0, 70.0)


def test_teleport_is_a_position_jump_not_a_collision():
    rng = np.random.default_rng(3)
    t, v, x = flight(commands(rng, N))
    x[60:] += np.array([5000.0, -2000.0, 100.0])
    _, xn = noisy(rng, v, x)
    ev = detect_events(t, position=xn)
    assert kinds(ev) == ["teleport"]
    assert ev[0].t_start_s == 60.0 and ev[0].unit == "m"
    assert ev[0].size == pytest.approx(5000.0, rel=0.1)  # the largest axis's jump


def test_gap_is_a_plain_gap():
    rng = np.random.default_rng(4)
    t, v, x = flight(commands(rng, N))
    vn, _ = noisy(rng, v, x)
    keep = np.r_[0:50, 54:N]  # 4 samples dropped
    ev = detect_events(t[keep], velocity=vn[keep])
    assert kinds(ev) == ["gap"]
    assert (ev[0].t_start_s, ev[0].t_end_s, ev[0].size) == (49.0, 54.0, 5.0)
    # non-finite samples are a gap too
    vm = vn.copy()
    vm[80:83] = np.nan
    ev = detect_events(t, velocity=vm)
    assert kinds(ev) == ["gap"] and (ev[0].t_start_s, ev[0].t_end_s) == (79.0, 83.0)


def test_session_change_long_absence_or_impossible_move():
    rng = np.random.default_rng(5)
    u = commands(rng, 200)
    t, v, x = flight(u)
    # docks at speed at 80 s, undocks at rest 60 s later somewhere else
    t2, v2, x2 = flight(u[140:].copy())
    v[140:], x[140:] = v2, x2 + 3.0e6
    keep = np.r_[0:81, 140:200]
    vn, xn = noisy(rng, v, x)
    for kw in ({"velocity": vn[keep]}, {"position": xn[keep]}):
        ev = detect_events(t[keep], **kw)
        assert kinds(ev) == ["session_change"], kw.keys()
        assert (ev[0].t_start_s, ev[0].t_end_s) == (80.0, 140.0)
    # a short gap across which the ship moved 3000 km: gone and back elsewhere
    t, v, x = flight(u)
    _, xs = noisy(rng, v, x)
    xs[84:] += 3.0e6
    keep = np.r_[0:81, 84:200]
    ev = detect_events(t[keep], position=xs[keep])
    assert kinds(ev) == ["session_change"] and ev[0].t_start_s == 80.0


def test_outlier_is_one_sample():
    rng = np.random.default_rng(6)
    t, v, x = flight(commands(rng, N))
    vn, _ = noisy(rng, v, x)
    vn[70, 1] += 60.0
    ev = detect_events(t, velocity=vn)
    assert kinds(ev) == ["outlier"]
    assert ev[0].t_start_s == ev[0].t_end_s == 70.0
    assert ev[0].size == pytest.approx(60.0, rel=0.15)


def test_duplicates_same_time_or_same_values():
    rng = np.random.default_rng(7)
    t, v, x = flight(commands(rng, N))
    vn, _ = noisy(rng, v, x)
    rows = np.r_[0:40, 39, 40:N]  # sample 39 written twice
    ev = detect_events(t[rows], velocity=vn[rows])
    assert kinds(ev) == ["duplicate"] and ev[0].t_start_s == 39.0
    vs = vn.copy()
    vs[90] = vs[89]  # a stale repeat at the next time stamp
    ev = detect_events(t, velocity=vs)
    assert kinds(ev) == ["duplicate"] and ev[0].t_start_s == 90.0


def test_noise_free_trace_at_rest_has_no_duplicates():
    t, v, x = flight(np.zeros((40, 3)))  # never moves: every sample equal, but no noise
    assert detect_events(t, velocity=v) == ()


# --------------------------------------------------------------------------- false alarms


@pytest.mark.parametrize("measured", ["velocity", "position"])
def test_clean_noisy_traces_claim_events_at_most_one_percent(measured):
    claimed = []
    for seed in range(200):
        rng = np.random.default_rng(1000 + seed)
        t, v, x = flight(commands(rng, 90, period=int(rng.integers(8, 30))))
        vn, xn = noisy(rng, v, x)
        ev = detect_events(t, **{measured: vn if measured == "velocity" else xn})
        if ev:
            claimed.append((seed, kinds(ev)))
    assert len(claimed) <= 2, claimed


def test_clean_traces_with_their_commands_claim_no_collision():
    # the first-order kick test runs where the command times are known
    claimed = []
    for seed in range(200):
        rng = np.random.default_rng(1000 + seed)
        period = int(rng.integers(8, 30))
        t, v, x = flight(commands(rng, 90, period=period))
        vn, _ = noisy(rng, v, x)
        ev = detect_events(t, velocity=vn, command_t=np.arange(0.0, 90.0, period))
        if ev:
            claimed.append((seed, kinds(ev)))
    assert len(claimed) <= 2, claimed


# --------------------------------------------------------------------------- records


def test_event_records_are_immutable_and_serialise():
    rng = np.random.default_rng(8)
    t, v, x = flight(commands(rng, N))
    vn, _ = noisy(rng, v, x)
    vn[30, 0] += 80.0
    (e,) = detect_events(t, velocity=vn)
    assert isinstance(e, Event) and e.kind in EVENT_KINDS
    with pytest.raises(dataclasses.FrozenInstanceError):
        e.kind = "x"
    d = json.loads(json.dumps(e.to_dict()))
    assert set(d) == {"kind", "t_start_s", "t_end_s", "detail", "size", "unit"}
    assert d["kind"] == "outlier" and d["t_start_s"] == 30.0


def test_bad_input():
    t = np.arange(10.0)
    with pytest.raises(InvalidDataError, match="velocity, position or both"):
        detect_events(t)
    with pytest.raises(InvalidDataError, match="backwards at sample 3"):
        detect_events(np.array([0.0, 1, 2, 1.5, 4, 5]), velocity=np.zeros(6))
    with pytest.raises(InvalidDataError, match="shape"):
        detect_events(t, velocity=np.zeros((9, 3)))
    with pytest.raises(InvalidDataError, match="command modes"):
        detect_events(t, velocity=np.zeros(10), command_t=[0.0], command_mode=[])
    with pytest.raises(InsufficientDataError, match="at least 5"):
        detect_events(t[:4], velocity=np.zeros(4))


# --------------------------------------------------------------------------- kick test


def test_first_order_kicks_a_kick_not_an_outlier_nor_an_unlogged_command():
    from ident.eventkicks import first_order_kicks

    found, outliers, unlogged = [], 0, 0
    for seed in range(40):
        rng = np.random.default_rng(seed)
        u = commands(rng, 100, period=20)
        at = 40 + int(rng.integers(5, 15))
        d = rng.standard_normal(3)
        t, v, x = flight(u, {at: 0.4 * VMAX * d / np.linalg.norm(d)})
        vn, _ = noisy(rng, v, x)
        ct = np.arange(0.0, 100.0, 20.0)
        ks = first_order_kicks(t, vn, np.ones(3), ct, [""] * ct.size)
        found.append([q.index for q in ks] == [at])
        # without the command at 60 the stretch is not first-order motion: no claim
        ks = first_order_kicks(t, vn, np.ones(3), ct[ct != 60.0], [""] * 4)
        unlogged += any(q.index != at for q in ks)
        # an outlier (one sample off, the next back on the track) is not a kick
        t, v, x = flight(u)
        vn, _ = noisy(rng, v, x)
        vn[at, int(rng.integers(3))] += 100.0
        outliers += bool(first_order_kicks(t, vn, np.ones(3), ct, [""] * ct.size))
    assert all(found) and outliers == 0 and unlogged == 0
    # a moving-target command is not tested; nor a trace without commands
    assert first_order_kicks(t, vn, np.ones(3), ct, ["orbit"] * ct.size) == []
    assert first_order_kicks(t, vn, np.ones(3), np.array([]), []) == []


def test_first_order_kicks_screen_leaves_the_kicks_as_the_full_fits_find_them(monkeypatch):
    # the all-stretches screen (eventkicks._calm) only skips stretches the per-stretch
    # fits would drop nothing from: with it switched off the kicks are the same, bit
    # for bit, on traces with kicks, outliers, quiet stretches and noise-free ones
    import ident.eventkicks as ek

    def kicks(*args):
        return [(q.index, q.size, q.sigma, q.k) for q in ek.first_order_kicks(*args)]

    cases, found, calm = [], 0, 0
    for seed in range(30):
        rng = np.random.default_rng(seed)
        u = commands(rng, 200, period=int(rng.integers(12, 40)))
        at = {int(a): rng.standard_normal(3) * VMAX * 0.2 for a in rng.integers(20, 190, 2)}
        t, v, x = flight(u, at if seed % 3 else None)
        vn = v + NOISE_V * rng.standard_normal(v.shape) * (seed % 5 != 0)
        vn[int(rng.integers(200)), int(rng.integers(3))] += 30.0
        noise = np.full(3, NOISE_V if seed % 5 else 1e-6 * float(np.abs(vn).max()))
        ct = np.flatnonzero(np.any(np.diff(u, axis=0) != 0.0, axis=1)).astype(float) + 1.0
        cases.append((t, vn, noise, np.r_[0.0, ct], [""] * (ct.size + 1)))
    screened = [kicks(*c) for c in cases]
    real_calm = ek._calm

    def counting(*args):
        nonlocal calm
        out = real_calm(*args)
        calm += int(out.sum())
        return out

    monkeypatch.setattr(ek, "_calm", counting)
    [kicks(*c) for c in cases]
    monkeypatch.setattr(ek, "_calm", lambda x, y, usable, group, gs: np.zeros(gs.size, bool))
    full = [kicks(*c) for c in cases]
    found = sum(len(k) for k in full)
    assert screened == full and found >= 20 and calm >= 100
