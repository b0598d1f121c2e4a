"""ident.mapping / ident.mapped: ROS 2 and protobuf recordings identified per axis."""

from __future__ import annotations

import json

import numpy as np
import pytest
import ros_fixtures as rf
from conftest import DATA

from ident.cli import main
from ident.errors import ConfigError, LogReadError, SchemaMismatchError, TopicNotFoundError
from ident.mapped import identify_mapped
from ident.mapping import PRESETS, describe, parse_axes, read_mapped

Z = 1.959963984540054


def _params(entity):
    (cfg,) = entity.configurations
    return {"gain": cfg.gain, "tau": cfg.tau_s, "dead": cfg.dead_time_s}


def _covered(est, truth):
    return abs(est.value - truth) <= Z * est.stderr


@pytest.fixture(scope="module")
def robot():
    return rf.random_robot(0, np.random.default_rng(1))


@pytest.fixture(scope="module")
def diff_drive(tmp_path_factory, robot):
    path = tmp_path_factory.mktemp("ros") / "diff_drive.mcap"
    rf.write_ros2(path, [robot])
    return path


def test_msgdef_matches_ros2_bag_bytes():
    """TwistStamped's concatenated definition equals a ROS 2 recorder's, byte for byte."""
    from mcap.reader import make_reader

    with open(DATA / "ros2" / "cmd_vel_only_2.mcap", "rb") as fh:
        (schema,) = make_reader(fh).get_summary().schemas.values()
    assert rf.msgdef("geometry_msgs/TwistStamped") == schema.data.decode()
    odom = rf.msgdef("nav_msgs/Odometry")
    assert [line[5:] for line in odom.splitlines() if line.startswith("MSG: ")] == [
        "geometry_msgs/PoseWithCovariance",
        "geometry_msgs/Pose",
        "geometry_msgs/Point",
        "geometry_msgs/Quaternion",
        "geometry_msgs/TwistWithCovariance",
        "geometry_msgs/Twist",
        "geometry_msgs/Vector3",
        "std_msgs/Header",
        "builtin_interfaces/Time",
    ]


def test_diff_drive_per_axis_within_intervals(diff_drive, robot):
    (f,) = identify_mapped(diff_drive, preset="ros2-diff-drive").files
    assert [e.entity for e in f.entities] == ["linear.x", "angular.z"]
    for e, truth in zip(f.entities, (robot.linear, robot.angular), strict=True):
        p = _params(e)
        assert _covered(p["gain"], truth.gain), (e.entity, p["gain"], truth.gain)
        assert _covered(p["tau"], truth.tau_s), (e.entity, p["tau"], truth.tau_s)
        assert _covered(p["dead"], rf.truth_dead_time(truth, "log")), (e.entity, p["dead"])
        assert p["tau"].stderr < 0.05 * truth.tau_s


def test_header_time_removes_transport_latency(diff_drive, robot):
    (f,) = identify_mapped(diff_drive, preset="ros2-diff-drive", time="header").files
    dead = _params(f.entities[0])["dead"]
    assert _covered(dead, rf.truth_dead_time(robot.linear, "header"))
    (g,) = identify_mapped(diff_drive, preset="ros2-twist-stamped").files
    assert _params(g.entities[0])["dead"].value == dead.value


def test_explicit_mapping_equals_preset(diff_drive):
    a = identify_mapped(
        diff_drive,
        command=["/cmd_vel:linear.x,angular.z"],
        state=["/odom:twist.twist.linear.x", "/odom:angular.z"],
    )
    b = identify_mapped(diff_drive, preset="ros2-diff-drive")
    for ea, eb in zip(a.files[0].entities, b.files[0].entities, strict=True):
        assert _params(ea)["tau"].value == _params(eb)["tau"].value


def test_tidy_table_holds_the_command_in_force(diff_drive):
    rec = read_mapped(diff_drive, command=["/cmd_vel:linear.x"], state=["/odom:linear.x"])
    (axis,) = rec.axes
    assert axis.command_field == "twist.linear.x" and axis.state_field == "twist.twist.linear.x"
    table = rec.tables()
    assert list(table.columns) == ["entity", "axis", "t_s", "u", "y"]
    assert len(table) == 1500 and table["u"].isna().sum() == 1  # one sample before any command
    assert set(np.unique(table["u"].dropna())) <= set(np.unique(axis.command))


def test_multi_robot_by_entity_field(tmp_path):
    rng = np.random.default_rng(7)
    robots = [rf.random_robot(i, rng, duration_s=20.0) for i in range(2)]
    path = tmp_path / "fleet.mcap"
    rf.write_ros2(path, robots)
    r = identify_mapped(
        path,
        preset="ros2-diff-drive",
        entity=["/cmd_vel:header.frame_id", "/odom:child_frame_id"],
    )
    names = [e.entity for e in r.files[0].entities]
    assert names == [f"{b.name}/base_link/{ax}" for b in robots for ax in ("linear.x", "angular.z")]
    for b, (lin, ang) in zip(robots, np.reshape(r.files[0].entities, (2, 2)), strict=True):
        assert _covered(_params(lin)["tau"], b.linear.tau_s)
        assert _covered(_params(ang)["gain"], b.angular.gain)


def test_protobuf_foxglove_recording_identified(tmp_path, robot):
    path = tmp_path / "fox.mcap"
    rf.write_protobuf(path, robot)
    r = identify_mapped(
        path,
        command=["/cmd:x", "/cmd:z"],
        state=["/odom:linear_velocity.x", "/odom:angular_velocity.z"],
    )
    for e, truth in zip(r.files[0].entities, (robot.linear, robot.angular), strict=True):
        p = _params(e)
        assert _covered(p["gain"], truth.gain)
        assert _covered(p["tau"], truth.tau_s)
        assert _covered(p["dead"], rf.truth_dead_time(truth, "log"))


def test_position_state_differentiated(tmp_path):
    """A JSON recording whose state is a position: the smoother differentiates it."""
    from mcap.writer import Writer

    tau, k, theta = 0.4, 0.9, 0.05
    t = np.arange(0.0, 20.0, 0.02)
    steps = np.array([0.0, 2.0, 7.0, 12.0, 16.0])
    vals = np.array([0.0, 0.5, -0.3, 0.2, 0.0])
    truth = rf.AxisTruth(k, tau, theta)
    v = rf.response(t, steps, vals, truth)
    x = np.r_[0.0, np.cumsum((v[1:] + v[:-1]) / 2 * np.diff(t))]
    x += np.random.default_rng(3).normal(0, 1e-4, t.size)
    path = tmp_path / "pos.mcap"
    with open(path, "wb") as fh:
        w = Writer(fh)
        w.start()
        sid = w.register_schema("Pos", "jsonschema", b"{}")
        cc = w.register_channel("/cmd", "json", sid)
        cs = w.register_channel("/pose", "json", sid)
        rows = [(int(s * 1e9), cc, {"speed": float(u)}) for s, u in zip(steps, vals, strict=True)]
        rows += [
            (int(a * 1e9), cs, {"position": {"x": float(b)}}) for a, b in zip(t, x, strict=True)
        ]
        for ns, ch, msg in sorted(rows, key=lambda r: r[0]):
            w.add_message(ch, ns, json.dumps(msg).encode(), ns)
        w.finish()
    (e,) = (
        identify_mapped(path, command=["/cmd:speed"], state=["/pose:position.x"]).files[0].entities
    )
    p = _params(e)
    assert abs(p["gain"].value - k) < 0.02 and abs(p["tau"].value - tau) < 0.04
    assert any("differentiated from the position" in n for n in e.notes)


def test_saturated_drive_fails_a_check(tmp_path, capsys):
    """A drive that saturates is not first order: ident check says so (exit 1)."""
    lin = rf.AxisTruth(0.95, 0.3, 0.05, y_max=0.25)
    robot = rf.Robot("sat", lin, rf.AxisTruth(0.9, 0.2, 0.05), seed=5)
    path = tmp_path / "sat.mcap"
    rf.write_ros2(path, [robot])
    code = main(["check", str(path), "--preset", "ros2-diff-drive"])
    out = capsys.readouterr().out
    assert code == 1
    assert "entity linear.x: FAILED" in out and "entity angular.z: passed" in out
    assert "residuals are correlated" in out


def test_check_and_fit_cli(diff_drive, capsys):
    assert main(["check", str(diff_drive), "--preset", "ros2-diff-drive"]) == 0
    out = capsys.readouterr().out
    assert "entity linear.x: passed" in out and "entity angular.z: passed" in out
    assert main(["fit", str(diff_drive), "--format", "json", "--command", "/cmd_vel:linear.x",
                 "--state", "/odom:twist.twist.linear.x", "--time", "header"]) == 0  # fmt: skip
    (f,) = json.loads(capsys.readouterr().out)["files"]
    assert [e["entity"] for e in f["entities"]] == ["linear.x"]


def test_info_lists_mappable_fields(diff_drive, capsys):
    assert main(["info", str(diff_drive)]) == 0
    out = capsys.readouterr().out
    assert "/odom nav_msgs/msg/Odometry: header.stamp.sec" in out
    assert "twist.twist.linear.x" in out and "not an ident log" in out
    assert main(["info", "--format", "json", str(DATA / "ros2" / "cmd_vel_only_2.mcap")]) == 0
    (info,) = json.loads(capsys.readouterr().out)["files"]
    assert info["entities"] == []
    assert {m["topic"]: m["decodable"] for m in info["mappable"]} == {
        "/scaled/cmd_vel": True,
        "/vehicle/cmd_vel": True,
    }


@pytest.mark.parametrize("name", ["cmd_vel_only.mcap", "cmd_vel_only_2.mcap"])
def test_other_writers_ros2_files_read(name):
    rec = read_mapped(
        DATA / "ros2" / name,
        command=["/vehicle/cmd_vel:linear.x"],
        state=["/vehicle/cmd_vel:twist.linear.x"],
        time="header",
    )
    (axis,) = rec.axes
    assert axis.command.size == {"cmd_vel_only.mcap": 51, "cmd_vel_only_2.mcap": 50}[name]
    assert set(axis.command) <= {0.0, 1.0}
    assert np.all(np.diff(axis.t_s) >= 0)


def test_describe_names_undecodable_encodings(tmp_path):
    from mcap.writer import Writer

    path = tmp_path / "odd.mcap"
    with open(path, "wb") as fh:
        w = Writer(fh)
        w.start()
        sid = w.register_schema("X", "flatbuffer", b"\x00")
        ch = w.register_channel("/x", "flatbuffer", sid)
        w.add_message(ch, 1, b"\x00\x01", 1)
        w.finish()
    (m,) = describe(path)
    assert not m.decodable and "'flatbuffer'" in m.reason
    with pytest.raises(
        SchemaMismatchError, match=r"odd.mcap: topic /x has message encoding 'flatbuffer'"
    ):
        read_mapped(path, command=["/x:a"], state=["/x:b"])


def test_bad_mappings(diff_drive, tmp_path, capsys):
    with pytest.raises(ConfigError, match="1 command field.*2 state field"):
        parse_axes(["/cmd_vel:linear.x"], ["/odom:a", "/odom:b"])
    with pytest.raises(ConfigError, match="expected TOPIC:FIELD"):
        parse_axes(["/cmd_vel"], ["/odom:a"])
    with pytest.raises(TopicNotFoundError, match=r"no topic '/nope' \(topics: /cmd_vel, /odom\)"):
        read_mapped(diff_drive, command=["/nope:x"], state=["/odom:linear.x"])
    with pytest.raises(TopicNotFoundError, match="no field 'speed'.*twist.linear.x"):
        read_mapped(diff_drive, command=["/cmd_vel:speed"], state=["/odom:linear.x"])
    with pytest.raises(ConfigError, match="ambiguous"):
        read_mapped(diff_drive, command=["/cmd_vel:x"], state=["/odom:linear.x"])
    with pytest.raises(ConfigError, match="unknown preset 'nope'"):
        identify_mapped(diff_drive, preset="nope")
    bad = tmp_path / "x.mcap"
    bad.write_text("hello")
    with pytest.raises(LogReadError, match="not an MCAP file"):
        read_mapped(bad, command=["/a:b"], state=["/a:c"])
    assert main(["fit", str(bad), "--preset", "ros2-diff-drive"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "not an MCAP file" in err
    assert main(["fit", str(diff_drive), "--command", "/cmd_vel:linear.x"]) == 2
    assert "--state" in capsys.readouterr().err


def test_presets_documented():
    from pathlib import Path

    from ident.cli import _PRESET_NAMES

    assert sorted(PRESETS) == sorted(_PRESET_NAMES)
    doc = (Path(__file__).resolve().parents[1] / "docs" / "mapping.md").read_text()
    for name in PRESETS:
        assert f"`{name}`" in doc


def test_calibration_over_simulated_robots(tmp_path):
    """95 % intervals of K, tau and dead time hold the truth (20 robots, 2 axes each;
    benchmarks/ros_calibration.py runs 100)."""
    rng = np.random.default_rng(2024)
    hits = []
    for i in range(20):
        robot = rf.random_robot(i, rng)
        path = tmp_path / f"r{i}.mcap"
        rf.write_ros2(path, [robot])
        (f,) = identify_mapped(path, preset="ros2-diff-drive").files
        for e, truth in zip(f.entities, (robot.linear, robot.angular), strict=True):
            p = _params(e)
            hits += [
                _covered(p["gain"], truth.gain),
                _covered(p["tau"], truth.tau_s),
                _covered(p["dead"], rf.truth_dead_time(truth, "log")),
            ]
    coverage = float(np.mean(hits))
    assert len(hits) == 120
    assert 0.88 <= coverage <= 0.99, coverage
