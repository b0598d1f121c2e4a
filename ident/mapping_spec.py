"""What to map: presets and ``TOPIC:FIELD`` axis specifications.

A mapping names, per axis, the field of a command topic and the field of a state topic
it drives, e.g. ``/cmd_vel:linear.x`` -> ``/odom:twist.twist.linear.x``. This module
parses such specifications (:func:`parse_axes`) and holds the named presets for common
recording layouts (:data:`PRESETS`, :func:`resolve_preset`). It imports neither mcap nor
any decoder; reading a recording through a mapping is :mod:`ident.mapping`'s job, which
re-exports every name here.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

from ident.errors import ConfigError

__all__ = ["PRESETS", "AxisMap", "Preset", "parse_axes", "resolve_preset"]


# --------------------------------------------------------------------------- presets


@dataclass(frozen=True, slots=True)
class Preset:
    """A named mapping for a common recording layout.

    Attributes
    ----------
    name : str
    commands, states : tuple of str
        ``TOPIC:FIELD`` per axis, paired in order.
    time : {"log", "header"}
        Default time source.
    description : str
        One line: which message types the preset expects.
    """

    name: str
    commands: tuple[str, ...]
    states: tuple[str, ...]
    time: str
    description: str


PRESETS: dict[str, Preset] = {
    p.name: p
    for p in (
        Preset(
            "ros2-diff-drive",
            ("/cmd_vel:linear.x", "/cmd_vel:angular.z"),
            ("/odom:twist.twist.linear.x", "/odom:twist.twist.angular.z"),
            "log",
            "geometry_msgs/msg/Twist or TwistStamped on /cmd_vel -> nav_msgs/msg/Odometry on "
            "/odom; forward speed (m/s) and yaw rate (rad/s)",
        ),
        Preset(
            "ros2-twist-stamped",
            ("/cmd_vel:twist.linear.x", "/cmd_vel:twist.angular.z"),
            ("/odom:twist.twist.linear.x", "/odom:twist.twist.angular.z"),
            "header",
            "geometry_msgs/msg/TwistStamped on /cmd_vel -> nav_msgs/msg/Odometry on /odom, "
            "timed by header.stamp",
        ),
        Preset(
            "ros2-ackermann",
            ("/ackermann_cmd:drive.speed",),
            ("/odom:twist.twist.linear.x",),
            "log",
            "ackermann_msgs/msg/AckermannDriveStamped on /ackermann_cmd -> "
            "nav_msgs/msg/Odometry on /odom; speed (m/s)",
        ),
        Preset(
            "ros2-joint",
            ("/forward_velocity_controller/commands:data[0]",),
            ("/joint_states:velocity[0]",),
            "log",
            "std_msgs/msg/Float64MultiArray from a ros2_control forward velocity controller "
            "-> sensor_msgs/msg/JointState on /joint_states; the first joint (rad/s)",
        ),
    )
}


def resolve_preset(
    preset: str | None,
    command: Sequence[str] | None,
    state: Sequence[str] | None,
    time: str | None,
) -> tuple[list[str], list[str], str]:
    """Commands, states and time source from a preset and explicit flags.

    Explicit ``command``/``state`` replace the preset's; ``time`` overrides its time.

    Raises
    ------
    ConfigError
        An unknown preset (the message lists them).
    """
    commands, states, t = list(command or []), list(state or []), time
    if preset is not None:
        if preset not in PRESETS:
            raise ConfigError(f"unknown preset {preset!r} (presets: {', '.join(PRESETS)})")
        p = PRESETS[preset]
        commands = commands or list(p.commands)
        states = states or list(p.states)
        t = t or p.time
    return commands, states, t or "log"


# --------------------------------------------------------------------------- mappings


@dataclass(frozen=True, slots=True)
class AxisMap:
    """One axis: a command field driving a state field.

    Attributes
    ----------
    command_topic, command_field : str
    state_topic, state_field : str
    measured : {"velocity", "position"}
        ``"position"`` when the state field is a position (a path through ``pose`` or
        ``position``): the smoother differentiates it before the fit.
    """

    command_topic: str
    command_field: str
    state_topic: str
    state_field: str
    measured: str

    @property
    def label(self) -> str:
        """The axis name: the command field's last two components (``linear.x``)."""
        return ".".join(self.command_field.split(".")[-2:])


def _split(spec: str, flag: str) -> list[tuple[str, str]]:
    """``/topic:a.b,c.d`` -> [("/topic", "a.b"), ("/topic", "c.d")]."""
    topic, sep, fields = spec.partition(":")
    if not sep or not topic or not fields.strip():
        raise ConfigError(f"{flag} {spec!r}: expected TOPIC:FIELD, e.g. /cmd_vel:linear.x")
    out = []
    for f in fields.split(","):
        f = f.strip()
        if not f or any(not part for part in f.split(".")):
            raise ConfigError(f"{flag} {spec!r}: empty field name in {fields!r}")
        out.append((topic.strip(), f))
    return out


def parse_axes(command: Sequence[str], state: Sequence[str]) -> list[AxisMap]:
    """Pair ``--command`` and ``--state`` specifications into axes, in order.

    Parameters
    ----------
    command, state : sequence of str
        ``TOPIC:FIELD`` or ``TOPIC:FIELD1,FIELD2``; the i-th command field drives the
        i-th state field.

    Raises
    ------
    ConfigError
        A malformed specification, or unequal numbers of command and state fields.
    """
    cmds = [c for spec in command for c in _split(spec, "--command")]
    sts = [s for spec in state for s in _split(spec, "--state")]
    if not cmds or not sts:
        raise ConfigError("a mapping needs --command TOPIC:FIELD and --state TOPIC:FIELD")
    if len(cmds) != len(sts):
        raise ConfigError(
            f"{len(cmds)} command field(s) but {len(sts)} state field(s): "
            "give one --state field per --command field, in the same order"
        )
    axes = []
    for (ct, cf), (st, sf) in zip(cmds, sts, strict=True):
        parts = {p.split("[")[0] for p in sf.split(".")}
        measured = "position" if parts & {"pose", "position"} else "velocity"
        axes.append(AxisMap(ct, cf, st, sf, measured))
    return axes
