"""ROS 2 and protobuf recordings of simulated robots with a known first-order drive.

The ROS 2 files are written with mcap-ros2-support's writer and the message
definitions ``ros2 bag record`` stores: each type's .msg text, then every dependency
once (depth first, dependencies in name order) after a line of 80 ``=`` and
``MSG: pkg/Type`` -- the layout of rosbag2's message-definition source. The texts of
TwistStamped, Twist, Vector3, std_msgs/Header and builtin_interfaces/Time are the
bytes of the recording in tests/data/ros2/cmd_vel_only_2.mcap (written by a ROS 2
recorder); Odometry and the pose/covariance types are ROS 2 common_interfaces'.

Each axis of a robot follows first order plus dead time with a velocity limit:

    dy/dt = (K u(t - theta) - y) / tau,   |y| <= y_max

sampled by the odometry at ``odom_hz`` with Gaussian noise; the command is stepped at
random instants and republished at ``cmd_hz`` like a teleop node does.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

SEP = "\n" + "=" * 80 + "\n"

MSG = {
    "builtin_interfaces/Time": (
        "# This message communicates ROS Time defined here:\n"
        "# https://design.ros2.org/articles/clock_and_time.html\n\n"
        "# The seconds component, valid over all int32 values.\nint32 sec\n\n"
        "# The nanoseconds component, valid in the range [0, 10e9).\nuint32 nanosec\n"
    ),
    "std_msgs/Header": (
        "# Standard metadata for higher-level stamped data types.\n"
        "# This is generally used to communicate timestamped data\n"
        "# in a particular coordinate frame.\n\n"
        "# Two-integer timestamp that is expressed as seconds and nanoseconds.\n"
        "builtin_interfaces/Time stamp\n\n"
        "# Transform frame with which this data is associated.\nstring frame_id\n"
    ),
    "geometry_msgs/Vector3": (
        "# This represents a vector in free space.\n\n"
        "# This is semantically different than a point.\n"
        "# A vector is always anchored at the origin.\n"
        "# When a transform is applied to a vector, only the rotational component is applied.\n\n"
        "float64 x\nfloat64 y\nfloat64 z\n"
    ),
    "geometry_msgs/Twist": (
        "# This expresses velocity in free space broken into its linear and angular parts.\n\n"
        "Vector3  linear\nVector3  angular\n"
    ),
    "geometry_msgs/TwistStamped": (
        "# A twist with reference coordinate frame and timestamp\n\n"
        "std_msgs/Header header\nTwist twist\n"
    ),
    "geometry_msgs/Point": (
        "# This contains the position of a point in free space\nfloat64 x\nfloat64 y\nfloat64 z\n"
    ),
    "geometry_msgs/Quaternion": (
        "# This represents an orientation in free space in quaternion form.\n\n"
        "float64 x 0\nfloat64 y 0\nfloat64 z 0\nfloat64 w 1\n"
    ),
    "geometry_msgs/Pose": (
        "# A representation of pose in free space, composed of position and orientation.\n\n"
        "Point position\nQuaternion orientation\n"
    ),
    "geometry_msgs/PoseWithCovariance": (
        "# This represents a pose in free space with uncertainty.\n\n"
        "Pose pose\n\n"
        "# Row-major representation of the 6x6 covariance matrix\n"
        "# The orientation parameters use a fixed-axis representation.\n"
        "# In order, the parameters are:\n"
        "# (x, y, z, rotation about X axis, rotation about Y axis, rotation about Z axis)\n"
        "float64[36] covariance\n"
    ),
    "geometry_msgs/TwistWithCovariance": (
        "# This expresses velocity in free space with uncertainty.\n\n"
        "Twist twist\n\n"
        "# Row-major representation of the 6x6 covariance matrix\n"
        "# The orientation parameters use a fixed-axis representation.\n"
        "# In order, the parameters are:\n"
        "# (x, y, z, rotation about X axis, rotation about Y axis, rotation about Z axis)\n"
        "float64[36] covariance\n"
    ),
    "nav_msgs/Odometry": (
        "# This represents an estimate of a position and velocity in free space.\n"
        "# The pose in this message should be specified in the coordinate frame given by "
        "header.frame_id\n"
        "# The twist in this message should be specified in the coordinate frame given by the "
        "child_frame_id\n\n"
        "# Includes the frame id of the pose parent.\nstd_msgs/Header header\n\n"
        "# Frame id the pose points to. The twist is in this coordinate frame.\n"
        "string child_frame_id\n\n"
        "# Estimated pose that is typically relative to a fixed world frame.\n"
        "geometry_msgs/PoseWithCovariance pose\n\n"
        "# Estimated linear and angular velocity relative to child_frame_id.\n"
        "geometry_msgs/TwistWithCovariance twist\n"
    ),
}

DEPS = {
    "std_msgs/Header": ["builtin_interfaces/Time"],
    "geometry_msgs/Twist": ["geometry_msgs/Vector3"],
    "geometry_msgs/TwistStamped": ["geometry_msgs/Twist", "std_msgs/Header"],
    "geometry_msgs/Pose": ["geometry_msgs/Point", "geometry_msgs/Quaternion"],
    "geometry_msgs/PoseWithCovariance": ["geometry_msgs/Pose"],
    "geometry_msgs/TwistWithCovariance": ["geometry_msgs/Twist"],
    "nav_msgs/Odometry": [
        "geometry_msgs/PoseWithCovariance",
        "geometry_msgs/TwistWithCovariance",
        "std_msgs/Header",
    ],
}


def msgdef(name: str) -> str:
    """The concatenated definition of ``pkg/Type`` as rosbag2 stores it."""
    seen: list[str] = []

    def walk(n: str) -> None:
        for d in sorted(DEPS.get(n, [])):
            if d not in seen:
                seen.append(d)
                walk(d)

    walk(name)
    return MSG[name] + "".join(f"{SEP}MSG: {d}\n{MSG[d]}" for d in seen)


def ros2_type(name: str) -> str:
    """``geometry_msgs/Twist`` -> ``geometry_msgs/msg/Twist``."""
    pkg, typ = name.split("/")
    return f"{pkg}/msg/{typ}"


# --------------------------------------------------------------------------- the drive


@dataclass(frozen=True)
class AxisTruth:
    """One axis: gain, time constant s, dead time s, velocity limit, odometry noise."""

    gain: float
    tau_s: float
    dead_time_s: float
    y_max: float = math.inf
    noise: float = 0.01


@dataclass(frozen=True)
class Robot:
    """A simulated differential-drive robot: forward speed and yaw rate."""

    name: str
    linear: AxisTruth
    angular: AxisTruth
    seed: int = 0
    duration_s: float = 30.0
    odom_hz: float = 50.0
    cmd_hz: float = 10.0
    linear_cmd: float = 0.5
    angular_cmd: float = 1.0
    step_every_s: tuple[float, float] = (1.5, 3.0)
    extra: dict = field(default_factory=dict)


def random_robot(i: int, rng: np.random.Generator, **kw) -> Robot:
    """A robot with drawn parameters (K, tau, dead time) per axis."""
    lin = AxisTruth(
        float(rng.uniform(0.85, 1.0)),
        float(rng.uniform(0.15, 0.5)),
        float(rng.uniform(0.03, 0.12)),
        noise=0.01,
    )
    ang = AxisTruth(
        float(rng.uniform(0.7, 0.95)),
        float(rng.uniform(0.1, 0.4)),
        float(rng.uniform(0.03, 0.12)),
        noise=0.02,
    )
    return Robot(f"robot{i}", lin, ang, seed=int(rng.integers(2**31)), **kw)


def command_plan(robot: Robot, rng: np.random.Generator) -> dict[str, tuple]:
    """Per axis: (change times s, values); the first at 0 s is zero."""
    out = {}
    for axis, amp in (("linear", robot.linear_cmd), ("angular", robot.angular_cmd)):
        times, values = [0.0], [0.0]
        t = float(rng.uniform(*robot.step_every_s)) * 0.5
        while t < robot.duration_s - 1.0:
            times.append(t)
            values.append(float(np.round(rng.uniform(-amp, amp), 3)))
            t += float(rng.uniform(*robot.step_every_s))
        out[axis] = (np.array(times), np.array(values))
    return out


def response(t: np.ndarray, change_t: np.ndarray, u: np.ndarray, ax: AxisTruth) -> np.ndarray:
    """Exact FOPDT response with a velocity limit at sample times ``t`` (from rest)."""
    starts = change_t + ax.dead_time_s
    starts[0] = -math.inf if change_t[0] <= 0 else starts[0]
    y = np.empty(t.size)
    y_start, t_prev = 0.0, 0.0
    bounds = np.r_[np.maximum(starts, 0.0), math.inf]
    for j in range(starts.size):
        lo, hi = bounds[j], bounds[j + 1]
        target = ax.gain * u[j]
        sel = (t >= lo) & (t < hi)
        y[sel] = target + (y_start - target) * np.exp(-(t[sel] - lo) / ax.tau_s)
        y[sel] = np.clip(y[sel], -ax.y_max, ax.y_max)
        if math.isfinite(hi):
            y_end = target + (y_start - target) * math.exp(-(hi - lo) / ax.tau_s)
            y_start = float(np.clip(y_end, -ax.y_max, ax.y_max))
        t_prev = hi
    del t_prev
    return y


T0_NS = 1_730_467_948_000_000_000  # a plausible wall-clock start
LATENCY_NS = 2_000_000  # odometry arrives 2 ms after its stamp


def _stamp(ns: int) -> dict:
    return {"sec": ns // 1_000_000_000, "nanosec": ns % 1_000_000_000}


def simulate_robot(robot: Robot) -> dict:
    """Command events, odometry times and noisy values of one robot (times in s)."""
    rng = np.random.default_rng(robot.seed)
    plan = command_plan(robot, rng)
    t_odom = np.arange(0.0, robot.duration_s, 1.0 / robot.odom_hz)
    t_cmd = np.arange(0.0, robot.duration_s, 1.0 / robot.cmd_hz) + 0.013
    out = {"t_odom": t_odom, "t_cmd": t_cmd}
    for axis, truth in (("linear", robot.linear), ("angular", robot.angular)):
        ct, cu = plan[axis]
        # a teleop node publishes at cmd_hz: a change is seen at the next publication
        pub = t_cmd[np.searchsorted(t_cmd, ct, side="left").clip(0, t_cmd.size - 1)]
        pub[0] = 0.0
        y = response(t_odom, pub, cu, truth)
        out[axis] = y + rng.normal(0.0, truth.noise, t_odom.size)
        out[axis + "_cmd"] = cu[np.searchsorted(pub, t_cmd, side="right") - 1]
        out[axis + "_changes"] = (pub, cu)
    return out


def write_ros2(path: str | Path, robots: list[Robot], *, stamped: bool = True) -> dict:
    """A ROS 2 recording of /cmd_vel and /odom for one or more robots (same topics).

    With several robots, each robot's frames are ``NAME/base_link`` (``header.frame_id``
    of the commands, ``child_frame_id`` of the odometry). Returns the simulations.
    """
    from mcap_ros2.writer import Writer

    twist_type = "geometry_msgs/TwistStamped" if stamped else "geometry_msgs/Twist"
    sims = {}
    events = []
    for r in robots:
        sim = simulate_robot(r)
        sims[r.name] = sim
        frame = f"{r.name}/base_link" if len(robots) > 1 else "base_link"
        for i, t in enumerate(sim["t_cmd"]):
            ns = T0_NS + int(round(t * 1e9))
            twist = {
                "linear": {"x": float(sim["linear_cmd"][i]), "y": 0.0, "z": 0.0},
                "angular": {"x": 0.0, "y": 0.0, "z": float(sim["angular_cmd"][i])},
            }
            msg = {"header": {"stamp": _stamp(ns), "frame_id": frame}, "twist": twist}
            events.append((ns, "/cmd_vel", msg if stamped else twist))
        for i, t in enumerate(sim["t_odom"]):
            ns = T0_NS + int(round(t * 1e9))
            odom = {
                "header": {"stamp": _stamp(ns), "frame_id": "odom"},
                "child_frame_id": frame,
                "pose": {
                    "pose": {
                        "position": {"x": 0.0, "y": 0.0, "z": 0.0},
                        "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0},
                    },
                    "covariance": [0.0] * 36,
                },
                "twist": {
                    "twist": {
                        "linear": {"x": float(sim["linear"][i]), "y": 0.0, "z": 0.0},
                        "angular": {"x": 0.0, "y": 0.0, "z": float(sim["angular"][i])},
                    },
                    "covariance": [0.0] * 36,
                },
            }
            events.append((ns + LATENCY_NS, "/odom", odom))
    events.sort(key=lambda e: e[0])
    with open(path, "wb") as fh:
        w = Writer(fh)
        schemas = {
            "/cmd_vel": w.register_msgdef(ros2_type(twist_type), msgdef(twist_type)),
            "/odom": w.register_msgdef("nav_msgs/msg/Odometry", msgdef("nav_msgs/Odometry")),
        }
        for seq, (ns, topic, msg) in enumerate(events):
            w.write_message(topic, schemas[topic], msg, log_time=ns, publish_time=ns, sequence=seq)
        w.finish()
    return sims


def write_protobuf(path: str | Path, robot: Robot) -> dict:
    """A protobuf recording with Foxglove schemas: /cmd foxglove.Vector3 (x: forward
    speed command, z: yaw-rate command) and /odom foxglove.Odometry."""
    from foxglove_schemas_protobuf.Odometry_pb2 import Odometry
    from foxglove_schemas_protobuf.Vector3_pb2 import Vector3
    from mcap_protobuf.writer import Writer

    sim = simulate_robot(robot)
    events = []
    for i, t in enumerate(sim["t_cmd"]):
        ns = T0_NS + int(round(t * 1e9))
        v = Vector3(x=float(sim["linear_cmd"][i]), z=float(sim["angular_cmd"][i]))
        events.append((ns, "/cmd", v))
    for i, t in enumerate(sim["t_odom"]):
        ns = T0_NS + int(round(t * 1e9))
        o = Odometry(frame_id="odom", body_frame_id="base_link")
        o.timestamp.seconds, o.timestamp.nanos = divmod(ns, 1_000_000_000)
        o.pose.orientation.w = 1.0
        o.linear_velocity.x = float(sim["linear"][i])
        o.angular_velocity.z = float(sim["angular"][i])
        events.append((ns + LATENCY_NS, "/odom", o))
    events.sort(key=lambda e: e[0])
    with open(path, "wb") as fh:
        w = Writer(fh)
        for ns, topic, msg in events:
            w.write_message(topic, msg, log_time=ns, publish_time=ns)
        w.finish()
    return sim


def truth_dead_time(ax: AxisTruth, time: str = "log") -> float:
    """The dead time a fit should find: log times carry the odometry's 2 ms latency."""
    return ax.dead_time_s + (LATENCY_NS * 1e-9 if time == "log" else 0.0)
