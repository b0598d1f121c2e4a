"""Fast, seeded fleet recordings for the benchmarks (valid ident logs, docs/log-format.md).

:func:`ident.simulate.simulate` moves ships one entity at a time and writes each
message through :class:`ident.write.LogWriter`; that is right for the sample logs
but slow for a server hour of a thousand ships. :func:`fleet_log` steps all ships at
once (numpy, one loop over the 1 s server ticks, EVE's exact update) and writes the
messages with the mcap library's writer under ident's schemas, so a 3.6 M-message
recording takes about half a minute.

What a recording holds, per ship (hulls drawn from the seed's fleet):

- ``/ship/attributes`` at t = 0: the hull's type name, mass, inertia modifier, VMAX;
- ``/ship/command`` every 30-90 s (issued mid-tick, acting from the next tick): a
  random unit direction at a random fraction in [0.3, 1], or a stop (one in six);
- ``/ship/state`` at every tick, t = 0, 1, ..., ``duration_s``: velocity (m/s) and
  position (m) with Gaussian noise per axis (``noise_v``, ``noise_x``).

Everything comes from ``numpy.random.default_rng(seed)``: the same arguments give
the same file.
"""

from __future__ import annotations

import json
import os
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
from mcap.writer import CompressionType, Writer

from ident import __version__
from ident.logformat import (
    ATTRIBUTES_TOPIC,
    COMMAND_TOPIC,
    PROFILE,
    SCHEMAS,
    STATE_TOPIC,
    schema_bytes,
)
from ident.ships import SEED_FLEET

#: MCAP log_time of t = 0, ns (as ident.simulate)
START_NS = 1_000_000_000

_STATE = '{"entity":"%s","velocity":[%.4f,%.4f,%.4f],"position":[%.3f,%.3f,%.3f]}'
_COMMAND = '{"entity":"%s","direction":[%.6f,%.6f,%.6f],"speed_fraction":%.4f}'


@dataclass(frozen=True, slots=True)
class FleetInfo:
    """What :func:`fleet_log` wrote.

    Attributes
    ----------
    n_ships : int
    duration_s : float
        Time of the last state, s.
    n_states, n_commands, n_messages : int
        Message counts (``n_messages`` includes the attributes).
    size_bytes : int
        File size.
    """

    n_ships: int
    duration_s: float
    n_states: int
    n_commands: int
    n_messages: int
    size_bytes: int


def fleet_log(
    path: str | os.PathLike,
    n_ships: int,
    duration_s: int,
    *,
    seed: int = 0,
    noise_v: float = 1.0,
    noise_x: float = 5.0,
    chunk_size: int = 1024 * 1024,
) -> FleetInfo:
    """Write a 1 Hz server recording of ``n_ships`` ships over ``duration_s`` seconds.

    Parameters
    ----------
    path : str or PathLike
        Output ``.mcap`` (written to ``path + ".partial"`` and renamed when complete).
    n_ships : int
        Number of entities.
    duration_s : int
        Time of the last state, s (states at every whole second from 0).
    seed : int
        Seed of ``numpy.random.default_rng``.
    noise_v, noise_x : float
        Standard deviation of the noise per axis on velocity (m/s) and position (m).
    chunk_size : int
        MCAP chunk size, bytes (zstd-compressed).

    Returns
    -------
    FleetInfo
    """
    rng = np.random.default_rng(seed)
    path = Path(path)
    hulls = [SEED_FLEET[i] for i in rng.integers(0, len(SEED_FLEET), n_ships)]
    names = [f"{h.name.lower()}-{i}" for i, h in enumerate(hulls)]
    mass = np.array([h.mass_kg for h in hulls])
    inertia = np.array([h.inertia_modifier for h in hulls])
    vmax = np.array([h.max_velocity_mps for h in hulls])
    tau = inertia * mass / 1e6
    decay = np.exp(-1.0 / tau)[:, None]

    # commands: (issue time, ship, u vector, direction, fraction), acting from the next tick
    issue, ship, direc, frac = [], [], [], []
    for i in range(n_ships):
        t = rng.uniform(1.0, 10.0)
        while t < duration_s - 1:
            issue.append(np.floor(t) + rng.uniform(0.05, 0.95))
            ship.append(i)
            if rng.random() < 1 / 6:
                direc.append((0.0, 0.0, 0.0))
                frac.append(0.0)
            else:
                d = rng.standard_normal(3)
                direc.append(tuple(d / np.linalg.norm(d)))
                frac.append(float(rng.uniform(0.3, 1.0)))
            t = np.floor(t) + rng.uniform(30.0, 90.0)
    issue_s = np.array(issue)
    order = np.argsort(issue_s, kind="stable")
    issue_s = issue_s[order]
    ship_i = np.array(ship, dtype=np.int64)[order]
    direc_a = np.array(direc).reshape(-1, 3)[order]
    frac_a = np.array(frac)[order]
    act_tick = np.ceil(issue_s).astype(np.int64)
    u_cmd = direc_a * (frac_a * vmax[ship_i])[:, None]

    tmp = path.with_name(path.name + ".partial")
    n_states = 0
    with open(tmp, "wb") as fh:
        w = Writer(fh, compression=CompressionType.ZSTD, chunk_size=chunk_size)
        w.start(profile=PROFILE, library=f"ident-benchmarks/{__version__}")
        cid = {}
        for topic in (ATTRIBUTES_TOPIC, COMMAND_TOPIC, STATE_TOPIC):
            sid = w.register_schema(
                name=SCHEMAS[topic][0], encoding="jsonschema", data=schema_bytes(topic)
            )
            cid[topic] = w.register_channel(topic=topic, message_encoding="json", schema_id=sid)
        seq = 0

        def add(topic: str, ns: int, data: bytes) -> None:
            nonlocal seq
            seq += 1
            w.add_message(
                channel_id=cid[topic], log_time=ns, publish_time=ns, sequence=seq, data=data
            )

        for i, h in enumerate(hulls):
            msg = {
                "entity": names[i],
                "type_name": h.name,
                "mass_kg": float(h.mass_kg),
                "inertia_modifier": float(h.inertia_modifier),
                "max_velocity_mps": float(h.max_velocity_mps),
            }
            add(ATTRIBUTES_TOPIC, START_NS, json.dumps(msg, separators=(",", ":")).encode())

        v = np.zeros((n_ships, 3))
        x = rng.uniform(-1e5, 1e5, (n_ships, 3))
        u = np.zeros((n_ships, 3))
        c = 0  # next command to apply (by acting tick)
        w_next = 0  # next command to write (by issue time)
        for k in range(int(duration_s) + 1):
            while c < act_tick.size and act_tick[c] <= k:
                u[ship_i[c]] = u_cmd[c]
                c += 1
            ns = START_NS + k * 1_000_000_000
            obs = np.hstack(
                [
                    v + noise_v * rng.standard_normal(v.shape),
                    x + noise_x * rng.standard_normal(x.shape),
                ]
            ).tolist()
            for name, row in zip(names, obs, strict=True):
                add(STATE_TOPIC, ns, (_STATE % (name, *row)).encode())
            n_states += n_ships
            while w_next < issue_s.size and issue_s[w_next] < k + 1:
                j = w_next
                text = _COMMAND % (names[ship_i[j]], *direc_a[j], frac_a[j])
                add(COMMAND_TOPIC, START_NS + int(round(issue_s[j] * 1e9)), text.encode())
                w_next += 1
            # EVE's exact per-tick update over dt = 1 s
            dv = u - v
            x = x + u - dv * (1.0 - decay) * tau[:, None]
            v = u - dv * decay
        w.finish()
    os.replace(tmp, path)
    info = FleetInfo(
        n_ships=n_ships,
        duration_s=float(duration_s),
        n_states=n_states,
        n_commands=int(w_next),
        n_messages=n_states + int(w_next) + n_ships,
        size_bytes=path.stat().st_size,
    )
    Path(str(path) + ".json").write_text(json.dumps(asdict(info)) + "\n", encoding="utf-8")
    return info


def cached_fleet_log(directory: Path, n_ships: int, duration_s: int, seed: int = 0) -> tuple:
    """:func:`fleet_log` into ``directory``, reusing a file the same arguments wrote."""
    path = Path(directory) / f"fleet_{n_ships}x{duration_s}s_seed{seed}.mcap"
    meta = Path(str(path) + ".json")
    if path.exists() and meta.exists():
        return path, FleetInfo(**json.loads(meta.read_text(encoding="utf-8")))
    return path, fleet_log(path, n_ships, duration_s, seed=seed)
