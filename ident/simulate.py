"""A game-server-like simulator of first-order ship motion (SPEC section 2).

The simulator moves ships the way EVE's server does and writes what a recorder on
that server (or a client watching it) would log, as an ident log (SPEC section 4).

Time
----
Times are seconds from the log start, ``t = 0``; in the file a time ``t`` is the
MCAP ``log_time`` ``start_ns + round(t * 1e9)`` with ``start_ns = 1_000_000_000``
by default (1 s after the epoch, so a reader must count from the first message,
not from zero). The first messages, at ``t = 0``, are the ship attributes.

Ticks
-----
The server ticks at ``t_k = k * tick_s`` (``tick_s`` rounded to whole ns). Each
tick applies :func:`ident.model.exact_update` (``scheme="exact"``, EVE's update)
or :func:`ident.model.euler_update` (``scheme="euler"``, a faulty server's) with
the command and configuration in force during that tick. A command issued at
``t_c`` is logged on ``/ship/command`` at ``t_c`` and acts from the first tick
boundary at or after it, tick ``ceil(t_c / tick_s)`` (computed on the integer-ns
grid, so a command exactly on a boundary acts from that boundary and a command
2.3 s in acts from t = 3). Propulsion-module activations and deactivations are
logged on ``/ship/module`` at their issue time and likewise act from the next
boundary, changing VMAX and tau (:func:`ident.model.propulsion_vmax`,
:func:`ident.model.propulsion_tau`). The commanded velocity is
``u = fraction * VMAX(configuration) * direction / |direction|``, so switching a
module on changes ``u`` without a new command.

States
------
Without ``rate_hz`` a state (velocity and position) is written at every tick,
``t_0 ... t_K``. With ``rate_hz`` (a client) states are written at ``j / rate_hz``:
between ticks from the exact continuous solution of the command in force during
that tick (:func:`ident.model.step_velocity`, :func:`ident.model.step_position`),
which for the exact scheme passes through the tick states; for the Euler scheme by
linear interpolation between tick states. Then, in this order: Gaussian noise per
axis (``noise_v`` m/s, ``noise_x`` m), quantisation to a step (``quantize_v`` m/s,
``quantize_x`` m), and dropping a fraction ``drop`` of the samples. Random draws
come from ``numpy.random.default_rng(seed)``, so a run is deterministic; with the
defaults the trace is noise-free and complete.

Armour plates (``plates_kg``) add to the flown mass while the declared
``/ship/attributes`` mass stays the bare hull's, which is how a log whose declared
attributes do not match its motion is made.

Default scenario
----------------
For a ship given without a plan (tau and VMAX of the hull with its plates; tau_mod
and VMAX_mod with the propulsion module of its size class, :func:`ident.ships.module_for`;
``H = ceil(8 tau / tick)`` and ``H_mod = ceil(8 tau_mod / tick)`` ticks, long enough
to settle to 3e-4 of a step)::

    t = 0         at rest (two ticks)
    t = 1.3       full speed along (1, 0, 0)    issued mid-tick, acts from t = 2
    t = B1        stop                          on a boundary, B1 = 2 + H
    t = B2 - 0.7  half speed along (0, .6, .8)  mid-tick, acts from B2 = B1 + H
    t = B3        module on                     on a boundary, B3 = B2 + H
    t = B4 - 0.4  module off                    mid-tick, acts from B4 = B3 + H_mod
    t = B5 - 0.7  stop                          mid-tick, acts from B5 = B4 + H
    end           B5 + H

Plan files
----------
A plan (``--plan FILE``) is a JSON object::

    {
      "duration_s": 200,                    (optional) states of every entity to here
      "entities": [
        {
          "entity": "rifter-1",             (optional) id; default "<ship>-<n>"
          "ship": "Rifter",                 a catalogue name, or instead all three of
          "mass_kg": 1067000, "inertia_modifier": 2.15, "max_velocity_mps": 441,
          "type_name": "Custom",            (optional, with explicit attributes)
          "plates_kg": 0,                   (optional) extra hull mass, kg
          "position": [0, 0, 0],            (optional) initial position, m
          "velocity": [0, 0, 0],            (optional) initial velocity, m/s
          "declare": true,                  (optional) write /ship/attributes
          "duration_s": 150,                (optional) this entity's states to here
          "actions": [                      in time order; t in s from the log start
            {"t": 1.3, "do": "command", "direction": [1, 0, 0], "fraction": 1.0,
             "mode": "goto"},               (mode optional: goto, align, ...)
            {"t": 20, "do": "stop"},
            {"t": 40, "do": "module_on", "module": "afterburner"},
            {"t": 70.5, "do": "module_off"},
            {"t": 90, "do": "orbit", "centre": [0, 0, 0], "radius": 2500,
             "duration": 60, "fraction": 1.0, "normal": [0, 0, 1]},
            {"t": 160, "do": "approach", "target": [0, 0, 0], "duration": 20,
             "fraction": 1.0}
          ]
        }
      ]
    }

``module`` is a module name (``"1MN Afterburner II"``), a kind (``"afterburner"``,
``"ab"``, ``"microwarpdrive"``, ``"mwd"``: the class fitting the hull mass), or an
object ``{"name", "mass_addition_kg", "thrust_n", "speed_factor"}``; one module at a
time may be active, and ``module_off`` may name it. ``orbit`` and ``approach`` are
built-in programs: from the boundary at which they take effect, for ``duration``
seconds, they pick a direction each tick from the ship's position -- tangent to the
circle of ``radius`` m around ``centre`` in the plane normal to ``normal`` (with a
radial correction toward the circle), or toward ``target`` -- and log it as a command
at that tick with mode ``orbit`` / ``approach``. A later command, stop or program
ends a program (module events do not); when it runs out its last command holds.
Like EVE's, the orbit settles outside its radius when the ship is fast and sluggish
(the Rifter of ``logs/plans/orbit.json`` circles at ~3.4 km for 2.5 km). An
``approach`` commands zero velocity within 1 m of its target. Without a duration an
entity runs until its last action has acted plus 8 time constants (whole ticks).
An integer ``entity`` is written as its decimal string. Every object may carry a
``"comment"``; any other unknown key is an error, so a typo is not silently ignored.

Examples
--------
>>> import io
>>> from ident.write import LogWriter
>>> with LogWriter(io.BytesIO()) as log:
...     truth = simulate(log, "Rifter")
>>> rifter = truth["rifter-1"]
>>> round(rifter.tau_s, 4), [round(v, 2) for v in rifter.configurations[("1MN Afterburner II",)]]
(2.294, [3.37, 1010.89])
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any

import numpy as np

from ident import model
from ident.errors import CatalogueError, ConfigError
from ident.ships import (
    SEED_FLEET,
    PropulsionModule,
    Ship,
    get_module,
    get_ship,
    module_for,
)
from ident.write import LogWriter

__all__ = [
    "Action",
    "EntityTruth",
    "Plan",
    "PlannedEntity",
    "SimulationTruth",
    "TruthSegment",
    "default_plan",
    "load_plan",
    "parse_plan",
    "simulate",
]

#: Default MCAP log_time of t = 0, ns.
START_NS = 1_000_000_000
#: Settling time of each default-scenario segment and after a plan's last action, in tau.
SETTLE_TAUS = 8.0
#: Stop an ``approach`` this close to the target, m.
ARRIVED_M = 1.0

_ACTIONS = ("command", "stop", "module_on", "module_off", "orbit", "approach")
_SCHEMES = ("exact", "euler")
_STATES = ("both", "velocity", "position")
from ident.logformat import MODES as _MODES  # noqa: E402 - the command modes, defined once

Vec3 = tuple[float, float, float]


# --------------------------------------------------------------------------- plans


@dataclass(frozen=True, slots=True)
class Action:
    """One timed action of a plan.

    Parameters
    ----------
    t_s : float
        Issue time, s from the log start (>= 0).
    kind : {"command", "stop", "module_on", "module_off", "orbit", "approach"}
    direction : tuple of 3 float
        Commanded direction (any length; zero = stop) for ``command``.
    fraction : float
        Fraction of VMAX in [0, 1] (``command``, ``orbit``, ``approach``).
    mode : str, optional
        Mode logged with a ``command``.
    module : PropulsionModule, optional
        The module of ``module_on`` / ``module_off`` (None: whichever is active).
    centre : tuple of 3 float
        Orbit centre or approach target, m.
    radius_m : float
        Orbit radius, m.
    normal : tuple of 3 float
        Normal of the orbit plane.
    duration_s : float
        How long an orbit or approach program runs, s.
    """

    t_s: float
    kind: str
    direction: Vec3 = (0.0, 0.0, 0.0)
    fraction: float = 0.0
    mode: str | None = None
    module: PropulsionModule | None = None
    centre: Vec3 = (0.0, 0.0, 0.0)
    radius_m: float = 0.0
    normal: Vec3 = (0.0, 0.0, 1.0)
    duration_s: float = 0.0


@dataclass(frozen=True, slots=True)
class PlannedEntity:
    """One entity of a plan: its ship, initial state and actions."""

    entity: str
    ship: Ship
    actions: tuple[Action, ...]
    plates_kg: float = 0.0
    position_m: Vec3 = (0.0, 0.0, 0.0)
    velocity_mps: Vec3 = (0.0, 0.0, 0.0)
    declare: bool = True
    duration_s: float | None = None
    type_name: str | None = None


@dataclass(frozen=True, slots=True)
class Plan:
    """A flight plan: entities with timed actions (see the module docstring)."""

    entities: tuple[PlannedEntity, ...]
    duration_s: float | None = None
    source: str = "<plan>"


def default_plan(
    ships: Ship | str | Iterable[Ship | str],
    *,
    catalogue: Iterable[Ship] = SEED_FLEET,
    plates_kg: float = 0.0,
    module_kind: str = "afterburner",
    tick_s: float = 1.0,
) -> Plan:
    """The default scenario (module docstring) for each ship, entities ``"<ship>-<n>"``.

    Parameters
    ----------
    ships : Ship, str, or iterable of them
        Ships, or names looked up in ``catalogue`` (case-insensitive).
    catalogue : iterable of Ship
        Where names are looked up.
    plates_kg : float
        Extra hull mass of every ship, kg.
    module_kind : {"afterburner", "microwarpdrive"}
        Propulsion module of the scenario (the size class fitting each hull).
    tick_s : float
        Server tick, s (segment lengths are whole ticks).
    """
    ships = _resolve_ships(ships, catalogue)
    _check_number("plates_kg", plates_kg, minimum=0.0)
    dt = _tick_ns(tick_s) / 1e9
    counts: dict[str, int] = {}
    entities = []
    for ship in ships:
        counts[ship.name] = counts.get(ship.name, 0) + 1
        module = module_for(ship.mass_kg, module_kind)
        tau, _ = ship.configuration(None, plates_kg)
        tau_mod, _ = ship.configuration(module, plates_kg)
        hold = math.ceil(SETTLE_TAUS * tau / dt)
        hold_mod = math.ceil(SETTLE_TAUS * tau_mod / dt)
        b1 = 2 + hold
        b2 = b1 + hold
        b3 = b2 + hold
        b4 = b3 + hold_mod
        b5 = b4 + hold
        d2 = (0.0, 0.6, 0.8)
        actions = (
            Action((2 - 0.7) * dt, "command", (1.0, 0.0, 0.0), 1.0, "goto"),
            Action(b1 * dt, "stop", mode="stop"),
            Action((b2 - 0.7) * dt, "command", d2, 0.5, "goto"),
            Action(b3 * dt, "module_on", module=module),
            Action((b4 - 0.4) * dt, "module_off", module=module),
            Action((b5 - 0.7) * dt, "stop", mode="stop"),
        )
        entities.append(
            PlannedEntity(
                f"{ship.name.lower()}-{counts[ship.name]}",
                ship,
                actions,
                plates_kg=float(plates_kg),
                duration_s=(b5 + hold) * dt,
            )
        )
    return Plan(tuple(entities), None, "<default scenario>")


def load_plan(path: str | os.PathLike, catalogue: Iterable[Ship] = SEED_FLEET) -> Plan:
    """Read a JSON flight plan (format in the module docstring).

    Raises
    ------
    CatalogueError
        One line naming the file and the problem (unreadable, not JSON, a missing or
        unknown key, a bad value, an unknown ship or module, actions out of order).
    """
    where = os.fspath(path)
    try:
        with open(path, encoding="utf-8") as fh:
            text = fh.read()
    except (OSError, UnicodeDecodeError) as exc:
        raise CatalogueError(f"{where}: cannot read the plan: {exc}") from exc
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise CatalogueError(f"{where}: not valid JSON: {exc}") from None
    return parse_plan(data, catalogue, source=where)


def parse_plan(
    data: Any, catalogue: Iterable[Ship] = SEED_FLEET, *, source: str = "<plan>"
) -> Plan:
    """Validate a plan given as parsed JSON (a dict); see :func:`load_plan`."""
    catalogue = tuple(catalogue)

    def fail(where: str, problem: str) -> CatalogueError:
        return CatalogueError(f"{source}: {where}: {problem}" if where else f"{source}: {problem}")

    if not isinstance(data, dict):
        raise fail("", f"a plan is a JSON object, got {type(data).__name__}")
    _known_keys(data, ("duration_s", "entities", "comment"), "", fail)
    duration = _opt_number(data, "duration_s", "", fail, positive=True)
    raw_entities = data.get("entities")
    if not isinstance(raw_entities, list) or not raw_entities:
        raise fail("", "'entities' must be a non-empty list")

    counts: dict[str, int] = {}
    names: set[str] = set()
    entities = []
    for i, raw in enumerate(raw_entities):
        where = f"entities[{i}]"
        if not isinstance(raw, dict):
            raise fail(where, "an entity is an object")
        _known_keys(
            raw,
            (
                "entity",
                "ship",
                "mass_kg",
                "inertia_modifier",
                "max_velocity_mps",
                "type_name",
                "plates_kg",
                "position",
                "velocity",
                "declare",
                "duration_s",
                "actions",
                "comment",
            ),
            where,
            fail,
        )
        explicit = [k for k in ("mass_kg", "inertia_modifier", "max_velocity_mps") if k in raw]
        type_name = raw.get("type_name")
        if type_name is not None and not isinstance(type_name, str):
            raise fail(where, "'type_name' must be a string")
        if "ship" in raw:
            if explicit:
                raise fail(
                    where, f"give 'ship' or explicit attributes, not both ({', '.join(explicit)})"
                )
            try:
                ship = get_ship(str(raw["ship"]), catalogue)
            except CatalogueError as exc:
                raise fail(where, str(exc)) from None
        elif len(explicit) == 3:
            values = [_opt_number(raw, k, where, fail, positive=True) for k in explicit]
            ship = Ship(type_name or "custom", *values)
        else:
            raise fail(
                where,
                "needs 'ship' (a catalogue name) or all of mass_kg, inertia_modifier, max_velocity_mps",
            )
        counts[ship.name] = counts.get(ship.name, 0) + 1
        name = raw.get("entity", f"{ship.name.lower()}-{counts[ship.name]}")
        if not isinstance(name, (str, int)) or isinstance(name, bool) or not str(name).strip():
            raise fail(where, f"'entity' must be a non-empty string, got {name!r}")
        name = str(name)
        if name in names:
            raise fail(where, f"duplicate entity {name!r}")
        names.add(name)
        where = f"entities[{i}] ({name})"
        plates = _opt_number(raw, "plates_kg", where, fail, minimum=0.0) or 0.0
        position = _opt_vec(raw, "position", where, fail) or (0.0, 0.0, 0.0)
        velocity = _opt_vec(raw, "velocity", where, fail) or (0.0, 0.0, 0.0)
        declare = raw.get("declare", True)
        if not isinstance(declare, bool):
            raise fail(where, "'declare' must be true or false")
        ent_duration = _opt_number(raw, "duration_s", where, fail, positive=True)
        raw_actions = raw.get("actions", [])
        if not isinstance(raw_actions, list):
            raise fail(where, "'actions' must be a list")
        actions = []
        active: PropulsionModule | None = None
        last_t = 0.0
        for j, raw_action in enumerate(raw_actions):
            at = f"{where}.actions[{j}]"
            action = _parse_action(raw_action, ship, at, fail)
            if action.t_s < last_t:
                raise fail(
                    at, f"actions must be in time order (t = {action.t_s:g} after {last_t:g})"
                )
            last_t = action.t_s
            if action.kind == "module_on":
                if active is not None:
                    raise fail(at, f"{active.name} is already active (one module at a time)")
                active = action.module
            elif action.kind == "module_off":
                if active is None:
                    raise fail(at, "module_off with no module active")
                if action.module is not None and action.module.name != active.name:
                    raise fail(
                        at, f"module_off names {action.module.name}, but {active.name} is active"
                    )
                action = _replace_module(action, active)
                active = None
            actions.append(action)
        for limit, label in ((ent_duration, "entity"), (duration, "plan")):
            if limit is not None and last_t > limit:
                raise fail(
                    where,
                    f"an action at t = {last_t:g} s is after the {label} duration {limit:g} s",
                )
        entities.append(
            PlannedEntity(
                name,
                ship,
                tuple(actions),
                plates_kg=float(plates),
                position_m=position,
                velocity_mps=velocity,
                declare=declare,
                duration_s=ent_duration,
                type_name=type_name if explicit else None,
            )
        )
    return Plan(tuple(entities), duration, source)


def _replace_module(action: Action, module: PropulsionModule) -> Action:
    return Action(action.t_s, action.kind, module=module)


def _known_keys(raw: dict, known: Sequence[str], where: str, fail) -> None:
    unknown = [k for k in raw if k not in known]
    if unknown:
        raise fail(
            where, f"unknown key(s) {', '.join(map(repr, unknown))} (known: {', '.join(known)})"
        )


def _opt_number(raw: dict, key: str, where: str, fail, *, positive=False, minimum=None):
    if key not in raw or raw[key] is None:
        return None
    value = raw[key]
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise fail(where, f"{key!r} must be a finite number, got {value!r}")
    if positive and value <= 0:
        raise fail(where, f"{key!r} must be positive, got {value!r}")
    if minimum is not None and value < minimum:
        raise fail(where, f"{key!r} must be >= {minimum:g}, got {value!r}")
    return float(value)


def _opt_vec(raw: dict, key: str, where: str, fail) -> Vec3 | None:
    if key not in raw:
        return None
    value = raw[key]
    if (
        not isinstance(value, list)
        or len(value) != 3
        or not all(
            isinstance(c, (int, float)) and not isinstance(c, bool) and math.isfinite(c)
            for c in value
        )
    ):
        raise fail(where, f"{key!r} must be a list of 3 finite numbers, got {value!r}")
    return tuple(float(c) for c in value)


def _parse_action(raw: Any, ship: Ship, at: str, fail) -> Action:
    if not isinstance(raw, dict):
        raise fail(at, "an action is an object")
    kind = raw.get("do")
    if kind not in _ACTIONS:
        raise fail(at, f"unknown action {kind!r} (known: {', '.join(_ACTIONS)})")
    keys = {
        "command": ("direction", "fraction", "mode"),
        "stop": (),
        "module_on": ("module",),
        "module_off": ("module",),
        "orbit": ("centre", "radius", "duration", "fraction", "normal"),
        "approach": ("target", "duration", "fraction"),
    }[kind]
    _known_keys(raw, ("t", "do", "comment", *keys), at, fail)
    if "t" not in raw:
        raise fail(at, "missing 't' (issue time, s)")
    t = _opt_number(raw, "t", at, fail, minimum=0.0)
    fraction = 0.0
    if "fraction" in keys:
        fraction = _opt_number(raw, "fraction", at, fail, minimum=0.0)
        fraction = 1.0 if fraction is None else fraction
        if fraction > 1.0:
            raise fail(at, f"'fraction' must be in [0, 1], got {fraction!r}")
    if kind == "command":
        direction = _opt_vec(raw, "direction", at, fail)
        if direction is None:
            raise fail(at, "a command needs 'direction'")
        mode = raw.get("mode", "goto")
        if mode not in _MODES:
            raise fail(at, f"unknown mode {mode!r} (known: {', '.join(_MODES)})")
        return Action(t, kind, direction, fraction, mode)
    if kind == "stop":
        return Action(t, kind, mode="stop")
    if kind in ("module_on", "module_off"):
        spec = raw.get("module")
        if spec is None:
            if kind == "module_on":
                raise fail(at, "module_on needs 'module' (a name, a kind, or an object)")
            return Action(t, kind)
        return Action(t, kind, module=_parse_module(spec, ship, at, fail))
    duration = _opt_number(raw, "duration", at, fail, positive=True)
    if duration is None:
        raise fail(at, f"{kind} needs 'duration' (s)")
    if kind == "orbit":
        centre = _opt_vec(raw, "centre", at, fail)
        radius = _opt_number(raw, "radius", at, fail, positive=True)
        if centre is None or radius is None:
            raise fail(at, "orbit needs 'centre' and 'radius'")
        normal = _opt_vec(raw, "normal", at, fail) or (0.0, 0.0, 1.0)
        if math.hypot(*normal) == 0:
            raise fail(at, "'normal' must not be zero")
        return Action(
            t, kind, fraction=fraction, centre=centre, radius_m=radius, normal=normal,
            duration_s=duration,
        )  # fmt: skip
    target = _opt_vec(raw, "target", at, fail)
    if target is None:
        raise fail(at, "approach needs 'target'")
    return Action(t, kind, fraction=fraction, centre=target, duration_s=duration)


def _parse_module(spec: Any, ship: Ship, at: str, fail) -> PropulsionModule:
    if isinstance(spec, str):
        kind = spec.strip().lower()
        try:
            if kind in ("afterburner", "ab", "microwarpdrive", "mwd"):
                return module_for(ship.mass_kg, kind)
            return get_module(spec)
        except CatalogueError as exc:
            raise fail(at, str(exc)) from None
    if isinstance(spec, dict):
        keys = ("name", "mass_addition_kg", "thrust_n", "speed_factor")
        _known_keys(spec, keys, at, fail)
        missing = [k for k in keys if k not in spec]
        if missing:
            raise fail(at, f"module object misses {', '.join(missing)}")
        values = [_opt_number(spec, k, at, fail, positive=True) for k in keys[1:]]
        return PropulsionModule(str(spec["name"]), *values)
    raise fail(at, f"'module' must be a name, a kind or an object, got {spec!r}")


# --------------------------------------------------------------------------- truth


@dataclass(frozen=True, slots=True)
class TruthSegment:
    """A stretch of ticks with one commanded velocity and one configuration.

    Attributes
    ----------
    start_s, end_s : float
        Tick boundaries, s from the log start (the command acts on [start, end)).
    command_mps : tuple of 3 float
        Commanded velocity u, m/s.
    tau_s : float
        Time constant in force, s.
    vmax_mps : float
        VMAX in force, m/s.
    modules : tuple of str
        Active propulsion modules.
    """

    start_s: float
    end_s: float
    command_mps: Vec3
    tau_s: float
    vmax_mps: float
    modules: tuple[str, ...]


@dataclass(frozen=True, slots=True)
class EntityTruth:
    """What was simulated for one entity.

    Attributes
    ----------
    entity : str
    ship_name : str
        The ship's type name.
    hull_mass_kg : float
        Declared (bare hull) mass, kg.
    plates_kg : float
        Extra hull mass flown, kg.
    mass_kg : float
        Flown mass, hull + plates, kg.
    inertia_modifier : float
        s per million kg.
    vmax_mps : float
        Base VMAX, m/s.
    configurations : Mapping[tuple of str, tuple of (float, float)]
        Active module names -> (tau_s, vmax_mps) as flown; ``()`` is the base.
    modules : Mapping[str, PropulsionModule]
        The modules used, by name.
    segments : tuple of TruthSegment
    end_s : float
        Last state sample time, s.
    declared : bool
        Whether attributes were written.
    """

    entity: str
    ship_name: str
    hull_mass_kg: float
    plates_kg: float
    mass_kg: float
    inertia_modifier: float
    vmax_mps: float
    configurations: Mapping[tuple[str, ...], tuple[float, float]] = field(hash=False)
    modules: Mapping[str, PropulsionModule] = field(hash=False)
    segments: tuple[TruthSegment, ...]
    end_s: float
    declared: bool

    @property
    def tau_s(self) -> float:
        """Base time constant as flown, s."""
        return self.configurations[()][0]

    def to_dict(self) -> dict:
        """JSON-safe dict (configurations as a list; segments left out)."""
        return {
            "entity": self.entity,
            "ship_name": self.ship_name,
            "hull_mass_kg": self.hull_mass_kg,
            "plates_kg": self.plates_kg,
            "mass_kg": self.mass_kg,
            "inertia_modifier": self.inertia_modifier,
            "vmax_mps": self.vmax_mps,
            "tau_s": self.tau_s,
            "configurations": [
                {"modules": list(k), "tau_s": tau, "vmax_mps": vmax}
                for k, (tau, vmax) in self.configurations.items()
            ],
            "modules": [m.to_dict() for m in self.modules.values()],
            "n_segments": len(self.segments),
            "end_s": self.end_s,
            "declared": self.declared,
        }


@dataclass(frozen=True, slots=True)
class SimulationTruth:
    """The true parameters of a simulated log, for checking what a fit recovers.

    Index it by entity: ``truth["rifter-1"].tau_s``.
    """

    entities: Mapping[str, EntityTruth] = field(hash=False)
    tick_s: float
    scheme: str
    rate_hz: float | None
    start_ns: int
    states: str
    noise_v: float
    noise_x: float
    quantize_v: float
    quantize_x: float
    drop: float
    seed: int
    n_messages: Mapping[str, int] = field(hash=False)

    def __getitem__(self, entity: str) -> EntityTruth:
        return self.entities[entity]

    def to_dict(self) -> dict:
        """JSON-safe dict."""
        return {
            "tick_s": self.tick_s,
            "scheme": self.scheme,
            "rate_hz": self.rate_hz,
            "start_ns": self.start_ns,
            "states": self.states,
            "noise_v": self.noise_v,
            "noise_x": self.noise_x,
            "quantize_v": self.quantize_v,
            "quantize_x": self.quantize_x,
            "drop": self.drop,
            "seed": self.seed,
            "n_messages": dict(self.n_messages),
            "entities": [e.to_dict() for e in self.entities.values()],
        }

    def summary(self) -> str:
        """A readable report of the simulated entities and their configurations."""
        rate = f"{self.rate_hz:g} Hz client" if self.rate_hz else "tick"
        lines = [
            f"simulated {len(self.entities)} entities, {self.scheme} update, "
            f"{self.tick_s:g} s ticks, {rate} samples ({self.states})",
            f"noise {self.noise_v:g} m/s, {self.noise_x:g} m; drop {self.drop:g}; seed {self.seed}; "
            f"messages {sum(self.n_messages.values())}",
        ]
        for e in self.entities.values():
            plates = f" + {e.plates_kg:.0f} kg plates" if e.plates_kg else ""
            lines.append(
                f"{e.entity}: {e.ship_name}, {e.hull_mass_kg:.0f} kg{plates}, "
                f"I {e.inertia_modifier:g}, {e.end_s:g} s"
            )
            for mods, (tau, vmax) in e.configurations.items():
                lines.append(
                    f"    {' + '.join(mods) or 'base':24s} tau {tau:.4f} s  vmax {vmax:.2f} m/s"
                )
        return "\n".join(lines)

    def __str__(self) -> str:
        return self.summary()


# --------------------------------------------------------------------------- simulation


def _tick_ns(tick_s: float) -> int:
    if not (isinstance(tick_s, (int, float)) and math.isfinite(tick_s) and tick_s > 0):
        raise ConfigError(f"tick_s must be a positive number of seconds, got {tick_s!r}")
    tick_ns = round(tick_s * 1e9)
    if tick_ns < 1:
        raise ConfigError(f"tick_s must be at least 1 ns, got {tick_s!r}")
    return tick_ns


def _check_number(
    name: str, value: Any, *, minimum: float = 0.0, below: float | None = None
) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ConfigError(f"{name} must be a finite number, got {value!r}")
    if value < minimum or (below is not None and value >= below):
        upper = f" and < {below:g}" if below is not None else ""
        raise ConfigError(f"{name} must be >= {minimum:g}{upper}, got {value!r}")
    return float(value)


def _resolve_ships(
    ships: Ship | str | Iterable[Ship | str], catalogue: Iterable[Ship]
) -> tuple[Ship, ...]:
    if isinstance(ships, (Ship, str)):
        ships = (ships,)
    catalogue = tuple(catalogue)
    out = tuple(s if isinstance(s, Ship) else get_ship(s, catalogue) for s in ships)
    if not out:
        raise ConfigError("no ships to simulate")
    return out


def _ns(t_s: float) -> int:
    return round(t_s * 1e9)


def _unit(d: np.ndarray) -> np.ndarray:
    norm = float(np.linalg.norm(d))
    return d / norm if norm > 0 else np.zeros(3)


def _orbit_direction(x: np.ndarray, action: Action) -> np.ndarray:
    """Tangent to the orbit circle, corrected toward it radially and out of plane."""
    n = _unit(np.asarray(action.normal, dtype=float))
    rel = x - np.asarray(action.centre, dtype=float)
    off = float(rel @ n)
    planar = rel - off * n
    rho = float(np.linalg.norm(planar))
    if rho <= 1e-9 * action.radius_m:
        seed_axis = np.array([1.0, 0.0, 0.0]) if abs(n[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
        r_hat = _unit(seed_axis - (seed_axis @ n) * n)
    else:
        r_hat = planar / rho
    t_hat = np.cross(n, r_hat)
    radius = action.radius_m
    return _unit(t_hat + (radius - rho) / radius * r_hat - off / radius * n)


@dataclass(slots=True)
class _Run:
    """Per-entity simulation output (internal)."""

    tick_v: np.ndarray
    tick_x: np.ndarray
    tick_u: np.ndarray
    tick_tau: np.ndarray
    messages: list  # (ns, rank, seq, topic, kwargs)
    truth: EntityTruth


_RANK = {"attributes": 0, "state": 1, "module": 2, "command": 3}


def _run_entity(pe: PlannedEntity, end_ns: int, tick_ns: int, scheme: str) -> _Run:
    ship = pe.ship
    dt = tick_ns / 1e9
    n_ticks = max(1, -(-end_ns // tick_ns))
    update = model.exact_update if scheme == "exact" else model.euler_update

    configs: dict[tuple[str, ...], tuple[float, float]] = {
        (): ship.configuration(None, pe.plates_kg)
    }
    modules: dict[str, PropulsionModule] = {}
    messages: list = []
    seq = 0

    def log(ns: int, kind: str, **kwargs) -> None:
        nonlocal seq
        seq += 1
        messages.append((ns, _RANK[kind], seq, kind, kwargs))

    if pe.declare:
        log(
            0,
            "attributes",
            type_name=pe.type_name or ship.name,
            mass_kg=ship.mass_kg,
            inertia_modifier=ship.inertia_modifier,
            max_velocity_mps=ship.max_velocity_mps,
        )

    # events by effective tick (issue order kept within a tick)
    events: dict[int, list[Action]] = {}
    for action in pe.actions:
        issue_ns = _ns(action.t_s)
        if issue_ns > end_ns:
            continue
        if action.kind == "command":
            log(issue_ns, "command", direction=action.direction, speed_fraction=action.fraction,
                mode=action.mode)  # fmt: skip
        elif action.kind == "stop":
            log(issue_ns, "command", direction=(0.0, 0.0, 0.0), speed_fraction=0.0, mode="stop")
        elif action.kind in ("module_on", "module_off"):
            m = action.module
            modules[m.name] = m
            configs.setdefault((m.name,), ship.configuration(m, pe.plates_kg))
            log(issue_ns, "module", module=m.name, active=action.kind == "module_on",
                mass_addition_kg=m.mass_addition_kg, thrust_n=m.thrust_n,
                speed_factor=m.speed_factor)  # fmt: skip
        events.setdefault(-(-issue_ns // tick_ns), []).append(action)

    V = np.empty((n_ticks + 1, 3))
    X = np.empty((n_ticks + 1, 3))
    U = np.empty((n_ticks, 3))
    TAU = np.empty(n_ticks)
    config_index: list[tuple[str, ...]] = []
    V[0] = pe.velocity_mps
    X[0] = pe.position_m

    direction = np.zeros(3)
    fraction = 0.0
    active: tuple[str, ...] = ()
    program: Action | None = None
    program_end = 0
    for k in range(n_ticks):
        for action in events.get(k, ()):
            if action.kind == "command":
                direction, fraction, program = (
                    _unit(np.asarray(action.direction, float)),
                    action.fraction,
                    None,
                )
            elif action.kind == "stop":
                direction, fraction, program = np.zeros(3), 0.0, None
            elif action.kind == "module_on":
                active = (action.module.name,)
            elif action.kind == "module_off":
                active = ()
            else:
                program = action
                program_end = k + max(1, -(-_ns(action.duration_s) // tick_ns))
        if program is not None and k < program_end:
            if program.kind == "orbit":
                direction = _orbit_direction(X[k], program)
            else:
                to_target = np.asarray(program.centre, float) - X[k]
                direction = (
                    _unit(to_target) if np.linalg.norm(to_target) > ARRIVED_M else np.zeros(3)
                )
            fraction = program.fraction
            log(k * tick_ns, "command", direction=tuple(direction), speed_fraction=fraction,
                mode=program.kind)  # fmt: skip
        tau, vmax = configs[active]
        U[k] = fraction * vmax * direction
        TAU[k] = tau
        config_index.append(active)
        V[k + 1], X[k + 1] = update(V[k], X[k], U[k], dt, tau)

    # run-length segments of (u, tau, modules)
    segments = []
    start = 0
    for k in range(1, n_ticks + 1):
        if (
            k == n_ticks
            or config_index[k] != config_index[start]
            or not np.array_equal(U[k], U[start])
        ):
            tau, vmax = configs[config_index[start]]
            segments.append(
                TruthSegment(
                    start * dt,
                    k * dt,
                    tuple(float(c) for c in U[start]),
                    tau,
                    vmax,
                    config_index[start],
                )  # fmt: skip
            )
            start = k
    truth = EntityTruth(
        entity=pe.entity,
        ship_name=pe.type_name or ship.name,
        hull_mass_kg=ship.mass_kg,
        plates_kg=pe.plates_kg,
        mass_kg=ship.mass_kg + pe.plates_kg,
        inertia_modifier=ship.inertia_modifier,
        vmax_mps=ship.max_velocity_mps,
        configurations=MappingProxyType(configs),
        modules=MappingProxyType(modules),
        segments=tuple(segments),
        end_s=end_ns / 1e9,
        declared=pe.declare,
    )
    return _Run(V, X, U, TAU, messages, truth)


def _samples(
    run: _Run, end_ns: int, tick_ns: int, scheme: str, rate_hz: float | None
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Sample times (ns from start) and noise-free velocity/position there."""
    V, X, U, TAU = run.tick_v, run.tick_x, run.tick_u, run.tick_tau
    n_ticks = len(TAU)
    if rate_hz is None:
        ns = np.arange(n_ticks + 1, dtype=np.int64) * tick_ns
        keep = ns <= max(end_ns, 0)
        keep[0] = True
        return ns[keep], V[keep], X[keep]
    n = int(math.floor(end_ns * rate_hz / 1e9 + 1e-9)) + 1
    ns = np.array([round(j * 1e9 / rate_hz) for j in range(n)], dtype=np.int64)
    ns = ns[ns <= end_ns]
    t = ns / 1e9
    tick_t = np.arange(n_ticks + 1) * (tick_ns / 1e9)
    if scheme == "euler":
        v = np.column_stack([np.interp(t, tick_t, V[:, i]) for i in range(3)])
        x = np.column_stack([np.interp(t, tick_t, X[:, i]) for i in range(3)])
        return ns, v, x
    k = np.minimum(ns // tick_ns, n_ticks - 1)
    v = np.empty((ns.size, 3))
    x = np.empty((ns.size, 3))
    bounds = np.searchsorted(k, np.arange(n_ticks + 1), side="left")
    for j in range(n_ticks):
        lo, hi = bounds[j], bounds[j + 1]
        if lo == hi:
            continue
        t0 = tick_t[j]
        v[lo:hi] = model.step_velocity(t[lo:hi], t0, V[j], U[j], TAU[j])
        x[lo:hi] = model.step_position(t[lo:hi], t0, X[j], V[j], U[j], TAU[j])
    on_tick = ns % tick_ns == 0
    v[on_tick] = V[ns[on_tick] // tick_ns]
    x[on_tick] = X[ns[on_tick] // tick_ns]
    return ns, v, x


def simulate(
    out: str | os.PathLike | LogWriter | None,
    ships: Ship | str | Iterable[Ship | str] | None = None,
    plan: Plan | Mapping | str | os.PathLike | None = None,
    *,
    catalogue: Iterable[Ship] = SEED_FLEET,
    tick_s: float = 1.0,
    scheme: str = "exact",
    rate_hz: float | None = None,
    noise_v: float = 0.0,
    noise_x: float = 0.0,
    states: str = "both",
    quantize_v: float = 0.0,
    quantize_x: float = 0.0,
    drop: float = 0.0,
    seed: int = 0,
    duration: float | None = None,
    plates_kg: float = 0.0,
    module_kind: str = "afterburner",
    start_ns: int = START_NS,
    compression: str = "zstd",
) -> SimulationTruth:
    """Simulate ships on a server and write the trace as an ident log.

    Parameters
    ----------
    out : str, PathLike, LogWriter or None
        Destination log (written atomically), an open :class:`~ident.write.LogWriter`
        to add to (left open), or None to write nothing.
    ships : Ship, str, or iterable of them, optional
        Ships flown through the default scenario (names looked up in ``catalogue``);
        a Rifter if neither ``ships`` nor ``plan`` is given.
    plan : Plan, dict, str or PathLike, optional
        A flight plan instead (a path is read with :func:`load_plan` against
        ``catalogue``); give ``ships`` or ``plan``, not both.
    catalogue : iterable of Ship
        Where ship names are looked up (default the seed's fleet).
    tick_s : float
        Server tick, s (rounded to whole ns).
    scheme : {"exact", "euler"}
        Per-tick update: EVE's exact exponential or a biased forward-Euler step.
    rate_hz : float, optional
        Client sample rate, Hz; default one state per tick.
    noise_v, noise_x : float
        Standard deviation of Gaussian noise per axis on velocity (m/s) and on
        position (m).
    states : {"both", "velocity", "position"}
        What each state message carries.
    quantize_v, quantize_x : float
        Quantisation step of the logged velocity (m/s) and position (m); 0: none.
    drop : float
        Fraction of state samples dropped at random, in [0, 1).
    seed : int
        Seed of ``numpy.random.default_rng``.
    duration : float, optional
        Time of the last state of every entity, s (default: per entity, from its
        scenario or plan).
    plates_kg : float
        Extra hull mass of every default-scenario ship, kg (use ``plates_kg`` per
        entity in a plan).
    module_kind : {"afterburner", "microwarpdrive"}
        Propulsion module of the default scenario.
    start_ns : int
        MCAP log_time of t = 0, ns.
    compression : {"zstd", "lz4", "none"}
        Chunk compression when ``out`` is a path.

    Returns
    -------
    SimulationTruth

    Raises
    ------
    CatalogueError
        Unknown ship, bad plan.
    ConfigError
        Bad option values.
    """
    if ships is not None and plan is not None:
        raise ConfigError("simulate takes ships or a plan, not both")
    if ships is None and plan is None:
        ships = "Rifter"
    tick_ns = _tick_ns(tick_s)
    if scheme not in _SCHEMES:
        raise ConfigError(f"scheme must be one of {', '.join(_SCHEMES)}, got {scheme!r}")
    if states not in _STATES:
        raise ConfigError(f"states must be one of {', '.join(_STATES)}, got {states!r}")
    if rate_hz is not None:
        _check_number("rate_hz", rate_hz)
        if rate_hz <= 0:
            raise ConfigError(f"rate_hz must be positive, got {rate_hz!r}")
    for name, value in (
        ("noise_v", noise_v),
        ("noise_x", noise_x),
        ("quantize_v", quantize_v),
        ("quantize_x", quantize_x),
    ):
        _check_number(name, value)
    _check_number("drop", drop, below=1.0)
    if duration is not None:
        _check_number("duration", duration)
        if duration <= 0:
            raise ConfigError(f"duration must be positive, got {duration!r}")
    if not isinstance(start_ns, int) or start_ns < 0:
        raise ConfigError(f"start_ns must be a non-negative integer, got {start_ns!r}")
    catalogue = tuple(catalogue)

    if plan is None:
        plan = default_plan(
            ships, catalogue=catalogue, plates_kg=plates_kg, module_kind=module_kind, tick_s=tick_s
        )
    elif isinstance(plan, (str, os.PathLike)):
        plan = load_plan(plan, catalogue)
    elif isinstance(plan, Mapping):
        plan = parse_plan(dict(plan), catalogue)
    elif not isinstance(plan, Plan):
        raise ConfigError(f"plan must be a Plan, a dict or a path, got {type(plan).__name__}")

    rng = np.random.default_rng(seed)
    all_messages: list = []
    truths: dict[str, EntityTruth] = {}
    for index, pe in enumerate(plan.entities):
        end_s = duration if duration is not None else pe.duration_s or plan.duration_s
        if end_s is None:
            end_s = _settled_end(pe, tick_ns)
        end_ns = _ns(end_s)
        run = _run_entity(pe, end_ns, tick_ns, scheme)
        truths[pe.entity] = run.truth
        ns, v, x = _samples(run, end_ns, tick_ns, scheme, rate_hz)
        if states != "position" and noise_v > 0:
            v = v + rng.normal(0.0, noise_v, v.shape)
        if states != "velocity" and noise_x > 0:
            x = x + rng.normal(0.0, noise_x, x.shape)
        if quantize_v > 0:
            v = np.round(v / quantize_v) * quantize_v
        if quantize_x > 0:
            x = np.round(x / quantize_x) * quantize_x
        keep = rng.random(ns.size) >= drop if drop > 0 else np.ones(ns.size, bool)
        for ns_i, v_i, x_i in zip(
            ns[keep].tolist(), v[keep].tolist(), x[keep].tolist(), strict=True
        ):
            state = {}
            if states != "position":
                state["velocity"] = v_i
            if states != "velocity":
                state["position"] = x_i
            run.messages.append((ns_i, _RANK["state"], 0, "state", state))
        all_messages.extend((m[0], m[1], index, m[2], pe.entity, m[3], m[4]) for m in run.messages)

    all_messages.sort(key=lambda m: m[:4])
    counts = {kind: 0 for kind in _RANK}
    for m in all_messages:
        counts[m[5]] += 1
    truth = SimulationTruth(
        entities=MappingProxyType(truths),
        tick_s=tick_ns / 1e9,
        scheme=scheme,
        rate_hz=None if rate_hz is None else float(rate_hz),
        start_ns=start_ns,
        states=states,
        noise_v=float(noise_v),
        noise_x=float(noise_x),
        quantize_v=float(quantize_v),
        quantize_x=float(quantize_x),
        drop=float(drop),
        seed=seed,
        n_messages=MappingProxyType(counts),
    )
    if out is None:
        return truth
    if isinstance(out, LogWriter):
        _write(out, all_messages, start_ns)
    else:
        with LogWriter(out, compression=compression) as writer:
            _write(writer, all_messages, start_ns)
    return truth


def _settled_end(pe: PlannedEntity, tick_ns: int) -> float:
    """Last action's effect plus SETTLE_TAUS time constants, in whole ticks, s."""
    dt = tick_ns / 1e9
    end_tick = 0
    active: PropulsionModule | None = None
    for action in pe.actions:
        eff = -(-_ns(action.t_s) // tick_ns)
        if action.kind in ("orbit", "approach"):
            eff += -(-_ns(action.duration_s) // tick_ns)
        end_tick = max(end_tick, eff)
        if action.kind == "module_on":
            active = action.module
        elif action.kind == "module_off":
            active = None
    taus = [pe.ship.configuration(None, pe.plates_kg)[0]]
    if active is not None:
        taus.append(pe.ship.configuration(active, pe.plates_kg)[0])
    return (end_tick + math.ceil(SETTLE_TAUS * max(taus) / dt)) * dt


def _write(writer: LogWriter, messages: list, start_ns: int) -> None:
    for ns, _rank, _index, _seq, entity, kind, kwargs in messages:
        t = start_ns + ns
        if kind == "state":
            writer.state(t, entity, **kwargs)
        elif kind == "command":
            writer.command(t, entity, **kwargs)
        elif kind == "module":
            writer.module(t, entity, **kwargs)
        else:
            writer.attributes(t, entity, **kwargs)
