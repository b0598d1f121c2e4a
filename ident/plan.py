"""Flight plans for the simulator: who flies, what they are commanded and when.

A :class:`Plan` is what :func:`ident.simulate.simulate` flies: entities, each a ship
with an initial state and timed :class:`Action` s. It comes from the default scenario
(:func:`default_plan`), a JSON plan file (:func:`load_plan`) or a parsed dict
(:func:`parse_plan`). Times are seconds from the log start.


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
A command's ``mode`` is a log-format mode (:data:`ident.logformat.MODES`) other than
``warp``: a warp is a disturbance (``disturb="warp"``), not a plan command.
An integer ``entity`` is written as its decimal string. Every object may carry a
``"comment"``; any other unknown key is an error, so a typo is not silently ignored.
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Any

from ident.errors import CatalogueError, ConfigError
from ident.logformat import MODES
from ident.ships import (
    SEED_FLEET,
    PropulsionModule,
    Ship,
    get_module,
    get_ship,
    module_for,
)

__all__ = ["Action", "Plan", "PlannedEntity", "default_plan", "load_plan", "parse_plan"]

#: Settling time of each default-scenario segment and after a plan's last action, in tau.
SETTLE_TAUS = 8.0
#: Stop an ``approach`` this close to the target, m.
ARRIVED_M = 1.0


_ACTIONS = ("command", "stop", "module_on", "module_off", "orbit", "approach")

Vec3 = tuple[float, float, float]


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
        # a warp is a disturbance (``disturb="warp"``), never a plan command
        if mode not in MODES or mode == "warp":
            known = ", ".join(m for m in MODES if m != "warp")
            raise fail(at, f"unknown mode {mode!r} (known: {known})")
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


# --------------------------------------------------------------------------- checks of numbers and ships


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
