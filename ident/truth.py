"""The ground truth of a simulated log: what was flown, for checking what a fit recovers.

:func:`ident.simulate.simulate` returns a :class:`SimulationTruth`; index it by entity
for an :class:`EntityTruth` (flown mass, configurations with their tau and VMAX, the
:class:`TruthSegment` s of constant command, injected disturbances). Both convert to
JSON-safe dicts (``--truth FILE`` writes one).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field

from ident.disturb import TruthEvent
from ident.plan import Vec3
from ident.ships import PropulsionModule

__all__ = ["EntityTruth", "SimulationTruth", "TruthSegment"]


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
        Last state sample time, simulation s (after any inserted warp or session change).
    declared : bool
        Whether attributes were written.
    events : tuple of TruthEvent
        The injected disturbances, in time order (log times).
    disturbed : bool
        Whether disturbances were asked for this entity (``events`` is then in the dict).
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
    events: tuple[TruthEvent, ...] = ()
    disturbed: bool = False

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
            **({"events": [e.to_dict() for e in self.events]} if self.disturbed else {}),
        }


@dataclass(frozen=True, slots=True)
class SimulationTruth:
    """The true parameters of a simulated log, for checking what a fit recovers.

    Index it by entity: ``truth["rifter-1"].tau_s``. ``tick_field``: states carry the
    tick number; ``tidi``: the time-dilation stretches (factor, simulation and log
    times); ``files``: the rotated files (name, log-time window, message count). The
    dict holds these keys only when they are set, so logs made without them keep
    their truth files.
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
    tick_field: bool = False
    tidi: tuple[Mapping, ...] = ()
    rotate_s: float | None = None
    files: tuple[Mapping, ...] = ()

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
            **({"tick_field": True} if self.tick_field else {}),
            **({"tidi": [dict(s) for s in self.tidi]} if self.tidi else {}),
            **(
                {"rotate_s": self.rotate_s, "files": [dict(f) for f in self.files]}
                if self.rotate_s is not None
                else {}
            ),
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
            for ev in e.events:
                lines.append(
                    f"    {ev.kind} at {ev.t_start_s:g}-{ev.t_end_s:g} s, {ev.size:.4g} {ev.unit}"
                )
        for st in self.tidi:
            lines.append(
                f"time dilation {st['factor']:g} over {st['t_start_s']:g}-{st['t_end_s']:g} s "
                f"(simulation {st['sim_start_s']:g}-{st['sim_end_s']:g} s)"
            )
        for f in self.files:
            lines.append(
                f"file {f['path']}: {f['t_start_s']:g}-{f['t_end_s']:g} s, {f['n_messages']} messages"
            )
        return "\n".join(lines)

    def __str__(self) -> str:
        return self.summary()


# --------------------------------------------------------------------------- building


def with_events(truth: EntityTruth, events: tuple, disturbed: bool) -> EntityTruth:
    """``truth`` with its disturbance ``events`` (unchanged if none were asked or made)."""
    if not disturbed and not events:
        return truth
    values = {name: getattr(truth, name) for name in EntityTruth.__slots__}
    values["events"] = events
    values["disturbed"] = True
    return EntityTruth(**values)
