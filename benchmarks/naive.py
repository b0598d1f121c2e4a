"""The naive baseline: what a user would write without ident.

Read the log with the mcap library (``make_reader(...).iter_messages()``), decode
each message with ``json.loads``, put the rows into pandas, and fit each segment (a
stretch between two commands or module events) with ``scipy.optimize.curve_fit``,
axis by axis, to ``v(t) = u + (v0 - u) exp(-(t - t0) / tau)``. No joint fit, no
dead time, no standard errors, no checks. The smoother baseline is filterpy's
``batch_filter`` + ``rts_smoother`` over a constant-acceleration model, axis by axis.

Usage (end to end, the baseline of ``ident check``)::

    python benchmarks/naive.py FLEET.mcap       # prints one line per ship: entity tau_s
"""

from __future__ import annotations

import json
import sys
import warnings

import numpy as np
import pandas as pd
from filterpy.common import Q_discrete_white_noise
from filterpy.kalman import KalmanFilter
from mcap.reader import make_reader
from scipy.optimize import OptimizeWarning, curve_fit

STATE_COLUMNS = ["entity", "t", "vx", "vy", "vz", "x", "y", "z"]
NAN3 = [float("nan")] * 3
#: u (m/s), v0 (m/s), tau (s): tau kept positive
BOUNDS = ([-np.inf, -np.inf, 0.01], [np.inf, np.inf, 1000.0])


def read_tables(path):
    """Per-entity states, commands and module events: three dicts of DataFrames."""
    states, commands, modules = [], [], []
    with open(path, "rb") as f:
        reader = make_reader(f)
        for _schema, channel, message in reader.iter_messages():
            d = json.loads(message.data)
            t = message.log_time / 1e9
            if channel.topic == "/ship/state":
                v = d.get("velocity", NAN3)
                p = d.get("position", NAN3)
                states.append([str(d["entity"]), t, *v, *p])
            elif channel.topic == "/ship/command":
                commands.append([str(d["entity"]), t, *d["direction"], d["speed_fraction"]])
            elif channel.topic == "/ship/module":
                modules.append([str(d["entity"]), t, d["module"], d["active"]])
    s = pd.DataFrame(states, columns=STATE_COLUMNS)
    c = pd.DataFrame(commands, columns=["entity", "t", "dx", "dy", "dz", "fraction"])
    m = pd.DataFrame(modules, columns=["entity", "t", "module", "active"])
    t0 = min(df["t"].min() for df in (s, c, m) if len(df))
    for df in (s, c, m):
        df["t"] -= t0
    return (
        {e: g.sort_values("t") for e, g in s.groupby("entity")},
        {e: g.sort_values("t") for e, g in c.groupby("entity")},
        {e: g.sort_values("t") for e, g in m.groupby("entity")},
    )


def step(t, u, v0, tau):
    return u + (v0 - u) * np.exp(-(t - t[0]) / tau)


def fit_ship(states, commands, modules=None):
    """tau (s) of every segment and axis with a step; NaN where curve_fit failed."""
    changes = list(commands["t"])
    if modules is not None:
        changes += list(modules["t"])
    changes = sorted(changes) + [np.inf]
    taus = []
    for start, end in zip(changes[:-1], changes[1:], strict=True):
        seg = states[(states["t"] >= start) & (states["t"] < end)]
        if len(seg) < 5:
            continue
        t = seg["t"].to_numpy()
        for axis in ("vx", "vy", "vz"):
            v = seg[axis].to_numpy()
            if abs(v[-1] - v[0]) < 1.0:
                continue
            try:
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore", OptimizeWarning)
                    popt, _ = curve_fit(step, t, v, p0=[v[-1], v[0], 3.0], bounds=BOUNDS)
                taus.append(popt[2])
            except RuntimeError:
                taus.append(np.nan)
    return taus


def fit_all(states, commands, modules):
    """Median tau per ship, s."""
    out = {}
    for entity, s in states.items():
        c = commands.get(entity)
        if c is None:
            continue
        taus = fit_ship(s, c, modules.get(entity))
        out[entity] = float(np.nanmedian(taus)) if taus else float("nan")
    return out


def smooth(t, z, r, q):
    """filterpy Kalman filter + RTS smoother per axis; returns positions, velocities."""
    dt = t[1] - t[0]
    xs, vs = [], []
    for axis in range(z.shape[1]):
        kf = KalmanFilter(dim_x=3, dim_z=1)
        kf.F = np.array([[1, dt, dt * dt / 2], [0, 1, dt], [0, 0, 1]])
        kf.H = np.array([[1.0, 0.0, 0.0]])
        kf.R *= r
        kf.Q = Q_discrete_white_noise(dim=3, dt=dt, var=q)
        kf.x = np.array([[z[0, axis]], [0.0], [0.0]])
        kf.P *= 1e6
        mu, cov, _, _ = kf.batch_filter(z[:, axis])
        m, _, _, _ = kf.rts_smoother(mu, cov)
        xs.append(m[:, 0, 0])
        vs.append(m[:, 1, 0])
    return np.stack(xs, axis=1), np.stack(vs, axis=1)


def main(argv=None):
    path = (argv or sys.argv[1:])[0]
    states, commands, modules = read_tables(path)
    for entity, tau in fit_all(states, commands, modules).items():
        print(entity, f"{tau:.4f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
