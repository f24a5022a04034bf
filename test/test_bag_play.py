"""Play a bag into subscribers: same messages in order, timing × rate, remap, clock, start, sim."""

from __future__ import annotations

import itertools
import os
import statistics
import time
from pathlib import Path

import pytest
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import QoSProfile
from ros_helpers import destroy_nodes_after_each_test
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import String

from walk_control.bag import BagError, BagPlayer, BagWriter, load_bag
from walk_control.bag.common import qos_from_rclpy

# The run's own domain (Makefile/conftest: per process; 21 when exported by hand), so that
# two concurrent test runs do not cross-talk.
DOMAIN = int(os.environ.get("ROS_DOMAIN_ID", "21"))
T0 = 5_000_000_000  # bag start [ns]: sim time 5 s
N = 26
DT = 40_000_000  # 40 ms between joint states: 1.0 s of bag


def _js(k: int) -> JointState:
    msg = JointState(name=["LHipRoll", "RHipRoll"], position=[0.01 * k, -0.01 * k])
    t = T0 + k * DT
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(t, 1_000_000_000)
    return msg


@pytest.fixture(autouse=True)
def _destroy_nodes(monkeypatch: pytest.MonkeyPatch):
    yield from destroy_nodes_after_each_test(monkeypatch)


@pytest.fixture(scope="module")
def ros():
    rclpy.init(args=None, domain_id=DOMAIN)
    yield
    rclpy.try_shutdown()


@pytest.fixture(scope="module")
def bag_path(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """26 joint states 40 ms apart, a status string, a recorded /clock every 200 ms."""
    path = tmp_path_factory.mktemp("play") / "walk"
    reliable = qos_from_rclpy(QoSProfile(depth=10))
    with BagWriter(path) as writer:
        writer.add_topic("/joint_states", "sensor_msgs/msg/JointState", [reliable])
        writer.add_topic("/status", "std_msgs/msg/String", [reliable])
        for k in range(N):
            writer.write_message("/joint_states", T0 + k * DT, _js(k))
            if k % 5 == 0:
                clock = Clock()
                clock.clock.sec, clock.clock.nanosec = divmod(T0 + k * DT, 1_000_000_000)
                writer.write_message("/clock", T0 + k * DT, clock)
        writer.write_message("/status", T0 + 10 * DT + 1, String(data="halfway"))
    return path


class _Sink:
    """Subscribers that keep (wall receive time, message)."""

    def __init__(self, node, topics: dict[str, type]) -> None:
        self.got: dict[str, list[tuple[float, object]]] = {t: [] for t in topics}
        self.subs = [
            node.create_subscription(
                cls, t, lambda m, t=t: self.got[t].append((time.monotonic(), m)), 100
            )
            for t, cls in topics.items()
        ]


def _setup(topics: dict[str, type]):
    node = rclpy.create_node("bag_play_test")
    sink = _Sink(node, topics)
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    return node, sink, executor


def _drain(executor, until, timeout: float = 2.0) -> None:
    t_end = time.monotonic() + timeout
    while not until() and time.monotonic() < t_end:
        executor.spin_once(timeout_sec=0.01)


@pytest.mark.parametrize("rate", [1.0, 2.5])
def test_play_same_messages_in_order_with_scaled_timing(ros, bag_path: Path, rate: float):
    """Every joint state arrives, in order, equal; spacing = recorded spacing / rate."""
    node, sink, executor = _setup({"/joint_states": JointState, "/status": String})
    player = BagPlayer(node, load_bag(bag_path), rate=rate, wait_for_subscribers=2.0)
    stats = player.play(executor)
    _drain(executor, lambda: len(sink.got["/joint_states"]) == N)
    msgs = [m for _, m in sink.got["/joint_states"]]
    assert msgs == [_js(k) for k in range(N)]
    assert [m.data for _, m in sink.got["/status"]] == ["halfway"]
    times = [t for t, _ in sink.got["/joint_states"]]
    errors = [abs((b - a) - DT * 1e-9 / rate) for a, b in itertools.pairwise(times)]
    span = (N - 1) * DT * 1e-9 / rate
    print(
        f"rate {rate}: wall {stats.wall_time_s:.3f} s for {span:.3f} s scaled bag time; "
        f"inter-message error mean {statistics.mean(errors) * 1e3:.2f} ms, "
        f"max {max(errors) * 1e3:.2f} ms; publish lateness max {stats.max_lateness_s * 1e3:.2f} ms"
    )
    assert stats.published == N + 1 + 6  # joint states, status, recorded clock
    assert stats.wall_time_s >= span  # never early: messages wait for their due time
    assert times[-1] - times[0] == pytest.approx(span, abs=0.25 * span)
    player.close()
    node.destroy_node()


def test_remap_clock_and_start(ros, bag_path: Path):
    """--remap renames, --clock drives /clock from bag time (bag's own /clock not replayed),
    --start skips the first seconds."""
    node, sink, executor = _setup(
        {"/js_remapped": JointState, "/clock": Clock, "/joint_states": JointState}
    )
    start = 0.5  # skips k < 12.5
    player = BagPlayer(
        node,
        load_bag(bag_path, ["/joint_states", "/clock"]),
        rate=0.0,
        publish_clock=True,
        start=start,
        remap=["/joint_states:=/js_remapped"],
        wait_for_subscribers=2.0,
    )
    stats = player.play(executor)
    expected = [_js(k) for k in range(N) if k * DT >= start * 1e9]
    _drain(
        executor,
        lambda: len(sink.got["/js_remapped"]) == len(sink.got["/clock"]) == len(expected),
    )
    got = [m for _, m in sink.got["/js_remapped"]]
    clocks = [m.clock.sec * 1_000_000_000 + m.clock.nanosec for _, m in sink.got["/clock"]]
    print(
        f"start {start} s: {len(got)} of {N} joint states, {len(clocks)} clock messages, "
        f"real-time factor {stats.real_time_factor:.0f}"
    )
    assert got == expected
    assert sink.got["/joint_states"] == []
    assert clocks == [T0 + k * DT for k in range(N) if k * DT >= start * 1e9]
    player.close()
    node.destroy_node()


def test_sim_time_synchronised_play(ros, bag_path: Path):
    """Sim mode publishes a message exactly when the graph's /clock reaches its bag time."""
    node, sink, executor = _setup({"/joint_states": JointState})
    sim = rclpy.create_node("fake_sim")
    executor.add_node(sim)
    clock_pub = sim.create_publisher(Clock, "/clock", QoSProfile(depth=100))
    player = BagPlayer(node, load_bag(bag_path, ["/joint_states"]), mode="sim")
    _drain(
        executor,
        lambda: (
            clock_pub.get_subscription_count() > 0
            and player._pubs["/joint_states"].get_subscription_count() > 0
        ),
    )
    received_at = []
    for step in range(0, N * 2):  # the "simulation" advances 20 ms per tick, lockstep-like
        t = T0 + step * DT // 2
        clock = Clock()
        clock.clock.sec, clock.clock.nanosec = divmod(t, 1_000_000_000)
        clock_pub.publish(clock)
        due = sum(1 for k in range(N) if T0 + k * DT <= t)
        _drain(executor, lambda due=due: len(sink.got["/joint_states"]) >= due, timeout=1.0)
        for _ in range(3):
            executor.spin_once(timeout_sec=0.002)
        received_at.append(len(sink.got["/joint_states"]))
        assert received_at[-1] == due, f"at sim t={t} ns: got {received_at[-1]}, due {due}"
        if player.done:
            break
    print(f"sim-time play: counts after each tick {received_at}")
    assert [m for _, m in sink.got["/joint_states"]] == [_js(k) for k in range(N)]
    player.close()
    sim.destroy_node()
    node.destroy_node()


def test_player_rejects_bad_options(ros, bag_path: Path):
    node = rclpy.create_node("bag_play_bad")
    bag = load_bag(bag_path)
    with pytest.raises(BagError, match="start"):
        BagPlayer(node, bag, start=float("nan"))
    with pytest.raises(BagError, match="rate"):
        BagPlayer(node, bag, rate=float("nan"))
    with pytest.raises(BagError, match="rate"):
        BagPlayer(node, bag, rate=-1.0)
    with pytest.raises(BagError, match="cannot also drive"):
        BagPlayer(node, bag, mode="sim", publish_clock=True)
    with pytest.raises(BagError, match="not playable"):
        BagPlayer(node, bag, topics=["/nope"])
    with pytest.raises(BagError, match="FROM:=TO"):
        BagPlayer(node, bag, remap=["/joint_states=/x"])
    with pytest.raises(BagError, match="sim-time play needs"):
        BagPlayer(node, bag, mode="sim").play(None)
    node.destroy_node()


def test_record_with_sim_time_stamps_by_clock(ros, bag_path: Path, tmp_path: Path):
    """A use_sim_time recorder stamps messages with /clock (here driven by a --clock play)."""
    from rclpy.parameter import Parameter

    from walk_control.bag import BagRecorder

    node = rclpy.create_node("bag_sim_player")
    rec_node = rclpy.create_node(
        "bag_sim_recorder", parameter_overrides=[Parameter("use_sim_time", value=True)]
    )
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    executor.add_node(rec_node)
    bag = load_bag(bag_path, ["/joint_states"])
    player = BagPlayer(node, bag, rate=4.0, publish_clock=True)
    recorder = BagRecorder(rec_node, tmp_path / "sim", topics=["/joint_states"])
    _drain(
        executor,
        lambda: (
            "/joint_states" in recorder.recorded_topics
            and player._pubs["/joint_states"].get_subscription_count() > 0
        ),
    )
    for _ in range(20):
        executor.spin_once(timeout_sec=0.005)
    player.play(executor)
    _drain(executor, lambda: recorder.received == N)
    recorder.stop()
    got = load_bag(tmp_path / "sim").messages
    lag = [T0 + k * DT - m.timestamp for k, m in enumerate(got)]
    print(
        f"sim-time stamps: {len(got)} messages, (header - bag stamp) in "
        f"[{min(lag) / 1e6:.0f}, {max(lag) / 1e6:.0f}] ms, {lag.count(0)} exact"
    )
    assert len(got) == N
    # receive time on the sim clock: every bag stamp is one of the played /clock values (the
    # sim grid, never wall time), in order. How many /clock messages overtake a message in
    # delivery depends on the machine's load (two writers), so the lag is printed, not bounded.
    stamps = [m.timestamp for m in got]
    assert all((s - T0) % DT == 0 and T0 <= s <= T0 + (N - 1) * DT for s in stamps)
    assert stamps == sorted(stamps)
    player.close()
    node.destroy_node()
    rec_node.destroy_node()
