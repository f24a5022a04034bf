"""`nao-walk bag info / compare` in-process; `record` and `play` as real sub-processes."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import QoSProfile
from rclpy.serialization import deserialize_message
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState

from walk_control import cli
from walk_control.bag import BagWriter, compare_bags, load_bag
from walk_control.bag.samples import LEG_JOINTS, write_synthetic_walk

# The run's own domain (Makefile/conftest: per process), shared with the sub-processes.
DOMAIN = int(os.environ.get("ROS_DOMAIN_ID", "22"))
NAO_WALK = [sys.executable, "-m", "walk_control.cli"]


@pytest.fixture(scope="module")
def walk_bag(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("cli") / "walk"
    write_synthetic_walk(path, duration=1.0)
    return path


def _commands(t_ns: int, perturb: dict[str, float] | None = None) -> JointState:
    msg = JointState(name=list(LEG_JOINTS), position=[0.1 * i for i in range(len(LEG_JOINTS))])
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(t_ns, 1_000_000_000)
    for name, delta in (perturb or {}).items():
        msg.position[LEG_JOINTS.index(name)] += delta
    return msg


def _command_bag(
    path: Path,
    perturb: dict[str, float] | None = None,
    drop: int | None = None,
    reverse_names: bool = False,
) -> Path:
    with BagWriter(path) as writer:
        for k in range(50):
            if k == drop:
                continue
            msg = _commands(10_000_000 * k, perturb if k == 20 else None)
            if reverse_names:
                msg.name, msg.position = msg.name[::-1], msg.position[::-1]
            writer.write_message("/joint_commands", 10_000_000 * k + 777, msg)
    return path


def test_info_text_and_json(walk_bag: Path, capsys):
    assert cli.main(["bag", "info", str(walk_bag)]) == 0
    text = capsys.readouterr().out
    assert cli.main(["bag", "info", str(walk_bag), "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    print(text)
    assert "/joint_states" in text and "sensor_msgs/msg/JointState" in text
    topics = {t["name"]: t for t in info["topics"]}
    assert set(topics) == {
        "/clock",
        "/joint_states",
        "/imu",
        "/fsr/left",
        "/fsr/right",
        "/cmd_vel",
    }
    assert topics["/joint_states"]["count"] == 100
    assert topics["/joint_states"]["rate_hz"] == pytest.approx(100.0, rel=1e-9)
    assert topics["/cmd_vel"]["rate_hz"] == pytest.approx(10.0, rel=1e-9)
    assert info["duration_s"] == pytest.approx(0.99, abs=1e-9)
    assert info["message_count"] == 5 * 100 + 10
    assert info["storage"] == "mcap" and info["size_bytes"] > 0


def test_compare_identical_perturbed_reordered_and_dropped(tmp_path: Path, capsys):
    a = _command_bag(tmp_path / "a")
    same = compare_bags(a, _command_bag(tmp_path / "same"), "/joint_commands")
    print(f"identical: max {same.max_abs_diff}, matched {same.matched}, by {same.matched_by}")
    assert same.ok and same.max_abs_diff == 0.0 and same.matched == 50
    assert same.first_difference == {}
    assert same.matched_by == "header.stamp"
    assert compare_bags(
        a, _command_bag(tmp_path / "rev", reverse_names=True), "/joint_commands"
    ).ok

    delta = 3.25e-4
    bad = _command_bag(tmp_path / "bad", perturb={"RKneePitch": delta})
    capsys.readouterr()
    rc = cli.main(["bag", "compare", str(a), str(bad), "--topic", "/joint_commands", "--json"])
    report = json.loads(capsys.readouterr().out)
    print(f"perturbed: rc {rc}, worst {report['worst_field']} = {report['max_abs_diff']:.3e}")
    assert rc == 1 and not report["ok"]
    assert report["worst_field"] == "position[RKneePitch]"
    expected = abs(
        (0.1 * LEG_JOINTS.index("RKneePitch") + delta) - 0.1 * LEG_JOINTS.index("RKneePitch")
    )
    assert report["max_abs_diff"] == pytest.approx(expected, rel=1e-12)
    assert report["first_difference"]["stamp_ns"] == 10_000_000 * 20  # the perturbed message
    assert report["first_difference"]["field"] == "position[RKneePitch]"
    others = {k: v for k, v in report["field_max_abs_diff"].items() if k != "position[RKneePitch]"}
    assert max(others.values()) == 0.0
    ok = cli.main(
        ["bag", "compare", str(a), str(bad), "--topic", "/joint_commands", "--tolerance", "1e-3"]
    )
    capsys.readouterr()
    assert ok == 0

    dropped = compare_bags(a, _command_bag(tmp_path / "drop", drop=7), "/joint_commands")
    print(f"dropped: unmatched {dropped.unmatched_a}/{dropped.unmatched_b}")
    assert (dropped.unmatched_a, dropped.unmatched_b, dropped.ok) == (1, 0, False)


@pytest.fixture(scope="module")
def ros22():
    rclpy.init(args=None, domain_id=DOMAIN)
    yield
    rclpy.try_shutdown()


def _env() -> dict[str, str]:
    env = dict(os.environ)  # keeps the ROS wheels' bootstrap variables
    env["ROS_DOMAIN_ID"] = str(DOMAIN)
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    return env


def test_cli_record_subprocess(ros22, tmp_path: Path):
    """`nao-walk bag record OUT --topics ... --storage sqlite3` in a child process, Ctrl-C."""
    node = rclpy.create_node("bag_cli_publisher")
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    pub = node.create_publisher(JointState, "/joint_commands", QoSProfile(depth=10))
    other = node.create_publisher(Clock, "/not_recorded", QoSProfile(depth=10))
    out = tmp_path / "rec"
    proc = subprocess.Popen(
        [
            *NAO_WALK,
            "bag",
            "record",
            str(out),
            "--topics",
            "/joint_commands",
            "--storage",
            "sqlite3",
        ],
        env=_env(),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    t0 = time.monotonic()
    while pub.get_subscription_count() == 0 and time.monotonic() - t0 < 10.0:
        executor.spin_once(timeout_sec=0.05)
    assert pub.get_subscription_count() > 0, "recorder did not subscribe"
    time.sleep(0.3)
    sent = [_commands(10_000_000 * k) for k in range(30)]
    for msg in sent:
        pub.publish(msg)
        other.publish(Clock())
        time.sleep(0.005)
    t_end = time.monotonic() + 0.5
    while time.monotonic() < t_end:
        executor.spin_once(timeout_sec=0.05)
    proc.send_signal(signal.SIGINT)  # Ctrl-C: the recorder closes the bag
    stdout, stderr = proc.communicate(timeout=20)
    print(stdout.strip(), stderr.strip()[-300:], sep="\n")
    assert proc.returncode == 0
    bag = load_bag(out)
    assert bag.storage == "sqlite3" and set(bag.topics) == {"/joint_commands"}
    got = [deserialize_message(m.data, JointState) for m in bag.messages]
    assert got == sent
    node.destroy_node()


def test_cli_play_subprocess(ros22, walk_bag: Path):
    """`nao-walk bag play BAG --max-rate --clock --remap ... --topics ...` in a child process."""
    node = rclpy.create_node("bag_cli_sink")
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    got: list[JointState] = []
    clocks: list[Clock] = []
    node.create_subscription(JointState, "/replayed", got.append, QoSProfile(depth=200))
    node.create_subscription(Clock, "/clock", clocks.append, QoSProfile(depth=200))
    proc = subprocess.Popen(
        [
            *NAO_WALK,
            "bag",
            "play",
            str(walk_bag),
            "--topics",
            "/joint_states",
            "/clock",
            "--rate",
            "4",
            "--clock",
            "--remap",
            "/joint_states:=/replayed",
            "--wait-for-subscribers",
            "10",
        ],
        env=_env(),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    t_end = time.monotonic() + 20.0
    while proc.poll() is None and time.monotonic() < t_end:
        executor.spin_once(timeout_sec=0.02)
    t_end = time.monotonic() + 1.0
    while len(got) < 100 and time.monotonic() < t_end:
        executor.spin_once(timeout_sec=0.02)
    stdout, stderr = proc.communicate(timeout=5)
    print(stdout.strip(), stderr.strip()[-300:], sep="\n")
    assert proc.returncode == 0
    expected = [
        deserialize_message(m.data, JointState)
        for m in load_bag(walk_bag).of_topic("/joint_states")
    ]
    print(f"received {len(got)} of {len(expected)} joint states, {len(clocks)} clocks")
    missing = [i for i, m in enumerate(expected) if m not in got]
    print(f"missing indices: {missing}")
    assert got == expected
    assert [c.clock.nanosec + c.clock.sec * 10**9 for c in clocks] == [
        m.header.stamp.sec * 10**9 + m.header.stamp.nanosec for m in expected
    ]
    node.destroy_node()
