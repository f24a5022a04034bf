"""The sim_bridge ROS node in-process (SingleThreadedExecutor): lockstep, commands, topics."""

from __future__ import annotations

import itertools
import json
import math
import time
from collections.abc import Callable
from typing import Any

import numpy as np
import pytest
import rclpy
from geometry_msgs.msg import WrenchStamped
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import Imu, JointState
from std_msgs.msg import Header, String

from sim_bridge.metrics import torso_roll_pitch
from sim_bridge.mock_world import MockWorld
from sim_bridge.node import SimBridgeNode
from sim_bridge.params import SimParams
from sim_bridge.world import NaoWorld
from walk_control.core.rotations import quaternion_matrix, tilt_angle
from walk_control.core.walking_pose import initial_walking_pose
from walk_control.nodes.common import LATCHED_QOS, LOCKSTEP_QOS, RELIABLE_QOS
from walk_control.nodes.wire.stamps import stamp_to_ns

G = 9.81
POSE = dict(initial_walking_pose(0.26))


class RecordingWorld(NaoWorld):
    """NaoWorld that keeps every observation (to compare messages with the truth)."""

    def __init__(self, params: SimParams) -> None:
        super().__init__(params)
        self.log: dict[int, Any] = {}

    def step(self, targets=None):  # type: ignore[no-untyped-def]
        obs = super().step(targets)
        self.log[obs.tick] = obs
        return obs


class Commander(Node):
    """Answers every /joint_states tick with a command stamped like it (lockstep)."""

    def __init__(self, make: Callable[[int], tuple[list[str], list[float]]] | None = None):
        super().__init__("test_commander")
        self.make = make or (lambda k: (list(POSE), list(POSE.values())))
        self.pub = self.create_publisher(JointState, "/joint_commands", LOCKSTEP_QOS)
        self.create_subscription(JointState, "/joint_states", self._cb, LOCKSTEP_QOS)
        self.states: list[JointState] = []

    def _cb(self, msg: JointState) -> None:
        self.states.append(msg)
        names, pos = self.make(len(self.states) - 1)
        self.pub.publish(JointState(header=msg.header, name=names, position=pos))


class Listener(Node):
    """Keeps every message of the given topics."""

    def __init__(self, topics: dict[str, Any], qos: Any = LOCKSTEP_QOS) -> None:
        super().__init__("test_listener")
        self.msgs: dict[str, list[Any]] = {t: [] for t in topics}
        self.wall: dict[str, list[float]] = {t: [] for t in topics}
        for topic, mtype in topics.items():
            q = LATCHED_QOS if topic == "/sim/fall" else qos
            self.create_subscription(mtype, topic, self._make(topic), q)

    def _make(self, topic: str) -> Callable[[Any], None]:
        def cb(msg: Any) -> None:
            self.msgs[topic].append(msg)
            self.wall[topic].append(time.monotonic())

        return cb


def _has_tick(listener: Listener, k: int) -> bool:
    """Every topic of ``listener`` has a message of tick ``k``."""
    for msgs in listener.msgs.values():
        stamps = [
            stamp_to_ns(m.clock if isinstance(m, Clock) else m.header.stamp) for m in msgs[-3:]
        ]
        if msgs is not listener.msgs.get("/sim/fall") and k * 10_000_000 not in stamps:
            return False
    return True


def _bridge(overrides: dict[str, Any], factory: Callable[[SimParams], Any]) -> SimBridgeNode:
    params = [Parameter(k, value=v) for k, v in overrides.items()]
    return SimBridgeNode(factory, parameter_overrides=params)


def _spin_until(executor: SingleThreadedExecutor, cond: Callable[[], bool], wall: float) -> float:
    t0 = time.monotonic()
    while not cond() and time.monotonic() - t0 < wall:
        executor.spin_once(timeout_sec=0.05)
    return time.monotonic() - t0


def test_node_stands_10s_in_lockstep(ros) -> None:
    """Through ROS with a trivial commander: 1000 ticks, no fall, FSR/CoP/IMU as the world's."""
    executor, add = ros
    bridge = add(_bridge({}, RecordingWorld))
    listener = add(
        Listener(
            {
                "/fsr/left": WrenchStamped,
                "/fsr/right": WrenchStamped,
                "/imu": Imu,
                "/fsr/raw": JointState,
                "/clock": Clock,
                "/sim/fall": Header,
            }
        )
    )
    commander = add(Commander())
    wall = _spin_until(executor, lambda: bridge.obs.tick >= 1000, 120.0)
    _spin_until(executor, lambda: _has_tick(listener, 1000), 5.0)
    print(
        f"1000 lockstep ticks through ROS in {wall:.2f} s wall "
        f"(real-time factor {10.0 / wall:.2f}); counters {bridge.counters()}"
    )
    assert bridge.obs.tick == 1000
    assert not bridge.obs.truth.fallen and not listener.msgs["/sim/fall"]
    stamps = [stamp_to_ns(m.header.stamp) for m in commander.states]
    assert stamps == [k * 10_000_000 for k in range(len(stamps))]
    weight = bridge.world.total_mass * G
    world = bridge.world
    f_err, cop_err, acc_err, tilt = 0.0, 0.0, 0.0, 0.0
    for side, k in (("/fsr/left", 0), ("/fsr/right", 1)):
        for m in listener.msgs[side]:
            tick = stamp_to_ns(m.header.stamp) // 10_000_000
            if tick == 0:
                continue
            fz = m.wrench.force.z
            cop = np.array([-m.wrench.torque.y / fz, m.wrench.torque.x / fz])
            cop_err = max(
                cop_err, float(np.linalg.norm(cop - world.log[tick].truth.contact_cop[k]))
            )
    for m in listener.msgs["/fsr/raw"]:
        f_err = max(f_err, abs(sum(m.effort) - weight) / weight)
    for m in listener.msgs["/imu"]:
        a = m.linear_acceleration
        acc_err = max(acc_err, float(np.linalg.norm([a.x, a.y, a.z - G])))
        o = m.orientation
        tilt = max(tilt, tilt_angle(quaternion_matrix(np.array([o.x, o.y, o.z, o.w]))))
    print(
        f"through ROS: force err {100 * f_err:.4f} %, CoP err {1000 * cop_err:.4f} mm, "
        f"acc err {acc_err:.4f} m/s², tilt {math.degrees(tilt):.3f} deg"
    )
    assert f_err < 0.02 and cop_err < 0.002 and acc_err < 0.05 and tilt < math.radians(0.5)
    clock = [stamp_to_ns(m.clock) for m in listener.msgs["/clock"]]
    assert len(clock) >= 1000 and clock[-1] == 1000 * 10_000_000
    assert all(b == a + 10_000_000 for a, b in itertools.pairwise(clock))


BAD = [
    (["Bogus", *POSE], [0.1, *POSE.values()]),  # unknown name
    (["LKneePitch"], [float("nan")]),
    (["LKneePitch"], [float("inf")]),
    (["LKneePitch", "HeadYaw"], [3.0, -3.0]),  # both out of limits (within ±2π: clamped)
    (["LHipYawPitch", "RHipYawPitch"], [-0.3, -0.1]),  # mismatched shared motor
    (["LKneePitch", "RKneePitch"], [1.0]),  # malformed
    ([], []),  # empty: commands nothing (a forged one must not step a walk's tick)
]


def test_node_bad_commands_rejected_clamped_counted(ros) -> None:
    """Each bad command kind sent over /joint_commands is rejected or clamped and counted:
    unknown names, NaN/inf, a length mismatch and no joint at all are not used and do not
    step (the tick is re-published for a usable one); out-of-limit values are clamped, a
    mismatched shared hip motor resolved, and those steps."""
    executor, add = ros
    bridge = add(_bridge({}, MockWorld))
    commander = add(Commander(lambda k: BAD[k] if k < len(BAD) else (["HeadPitch"], [0.0])))
    _spin_until(executor, lambda: bridge.obs.tick >= len(BAD) + 2, 20.0)
    c = bridge.counters()
    print(c)
    assert c["cmd_unknown"] == 1 and c["cmd_non_finite"] == 2 and c["cmd_clamped"] == 2
    assert c["cmd_hip_mismatch"] == 1 and c["cmd_malformed"] == 2
    assert c["rejected_commands"] == 5 and c["timeouts"] >= 5  # re-published for a good one
    limits = bridge.world.joint_limits
    for msg in commander.states:
        for name, q in zip(msg.name, msg.position, strict=True):
            lo, hi = limits[name]
            assert math.isfinite(q) and lo - 1e-12 <= q <= hi + 1e-12, (name, q)
    q = dict(zip(commander.states[-1].name, commander.states[-1].position, strict=True))
    assert q["LKneePitch"] == limits["LKneePitch"][1] and q["HeadYaw"] == limits["HeadYaw"][0]
    assert q["LHipYawPitch"] == q["RHipYawPitch"] == -0.3


def _run_stream(ros, seed: int, n: int) -> list[tuple[float, ...]]:
    executor, add = ros
    over = {
        "seed": seed,
        "imu.gyro_noise": 0.01,
        "imu.acc_noise": 0.05,
        "actuator.encoder_noise": 0.001,
        "init_offset_xy": 0.01,
        "settle_time": 0.1,
    }
    bridge = add(_bridge(over, NaoWorld))
    listener = add(Listener({"/joint_states": JointState, "/imu": Imu, "/fsr/raw": JointState}))
    add(Commander())
    _spin_until(executor, lambda: bridge.obs.tick >= n, 60.0)
    _spin_until(executor, lambda: _has_tick(listener, n), 5.0)
    by_tick: dict[int, list[float]] = {}
    for topic in ("/joint_states", "/imu", "/fsr/raw"):
        for m in listener.msgs[topic]:
            k = stamp_to_ns(m.header.stamp) // 10_000_000
            if topic == "/imu":
                a, w = m.linear_acceleration, m.angular_velocity
                vals = [a.x, a.y, a.z, w.x, w.y, w.z]
            else:
                vals = [*m.position, *m.velocity, *m.effort]
            by_tick.setdefault(k, []).extend(vals)
    return [tuple(by_tick[k]) for k in range(1, n + 1)]


def test_node_same_seed_bit_identical() -> None:
    """Two lockstep runs through the node with the same seed: identical sensor streams."""
    streams = []
    for seed in (3, 3, 4):
        rclpy.init(args=[])
        executor = SingleThreadedExecutor()
        nodes: list[Node] = []

        def add(node: Node, _nodes: list[Node] = nodes, _ex: SingleThreadedExecutor = executor):
            _nodes.append(node)
            _ex.add_node(node)
            return node

        try:
            streams.append(_run_stream((executor, add), seed, 100))
        finally:
            for n in nodes:
                n.destroy_node()
            executor.shutdown(timeout_sec=1.0)
            rclpy.try_shutdown()
    a, b, c = (np.array(s) for s in streams)
    print(
        f"stream shapes {a.shape}, {b.shape}; same seed max diff "
        f"{np.max(np.abs(a - b)) if a.shape == b.shape else 'n/a'}"
    )
    assert a.shape == b.shape == c.shape and a.shape[0] == 100
    assert np.array_equal(a, b)
    assert not np.array_equal(a, c)


def test_node_timeout_republishes_or_steps(ros) -> None:
    """Without commands tick k is re-published after the timeout; with step_on_timeout it steps."""
    executor, add = ros
    b1 = add(_bridge({"timeout": 0.1}, MockWorld))
    listener = add(Listener({"/joint_states": JointState}))
    _spin_until(executor, lambda: b1.counts["timeouts"] >= 3, 5.0)
    stamps = {stamp_to_ns(m.header.stamp) for m in listener.msgs["/joint_states"]}
    print(f"re-publish: {b1.counts['timeouts']} timeouts, stamps {stamps}")
    assert b1.counts["timeouts"] >= 3 and b1.obs.tick == 0 and stamps == {0}
    executor.remove_node(b1)
    b1.destroy_node()
    b2 = add(_bridge({"timeout": 0.1, "step_on_timeout": True}, MockWorld))
    _spin_until(executor, lambda: b2.obs.tick >= 3, 5.0)
    print(f"step on timeout: tick {b2.obs.tick}, {b2.counts['timeout_steps']} timeout steps")
    assert b2.obs.tick >= 3 and b2.counts["timeout_steps"] == b2.obs.tick


def test_node_disturbance_topics(ros) -> None:
    """/sim/push topples the robot (latched /sim/fall with its time); bad triggers are counted."""
    executor, add = ros
    bridge = add(_bridge({}, NaoWorld))
    listener = add(Listener({"/sim/fall": Header}))
    commander = add(Commander())
    trig = add(Node("test_trigger"))
    push = trig.create_publisher(WrenchStamped, "/sim/push", RELIABLE_QOS)
    obstacle = trig.create_publisher(String, "/sim/obstacle", RELIABLE_QOS)
    _spin_until(executor, lambda: bridge.obs.tick >= 20, 20.0)
    _spin_until(executor, lambda: push.get_subscription_count() > 0, 5.0)
    w = WrenchStamped()
    w.wrench.force.x = -3.0  # 3 N·s backwards at the torso origin
    push.publish(w)
    obstacle.publish(String(data=json.dumps({"kind": "bar", "x": 0.3, "height": 0.005})))
    obstacle.publish(String(data='{"kind": "wall"}'))
    bad = WrenchStamped()
    bad.wrench.force.x = float("nan")
    push.publish(bad)
    _spin_until(executor, lambda: bool(listener.msgs["/sim/fall"]), 30.0)
    c = bridge.counters()
    falls = [stamp_to_ns(m.stamp) * 1e-9 for m in listener.msgs["/sim/fall"]]
    print(f"counters {c}; fall events at {falls} s")
    assert c["pushes"] == 1 and c["obstacles"] == 1 and c["bad_disturbances"] == 2
    assert len(listener.msgs["/sim/fall"]) == 1
    t_fall = stamp_to_ns(listener.msgs["/sim/fall"][0].stamp) * 1e-9
    assert 0.2 < t_fall < 3.0 and bridge.obs.truth.fallen
    # re-spawn with the §6.4 model error through /sim/reset: stands again, tilted
    reset = trig.create_publisher(String, "/sim/reset", RELIABLE_QOS)
    _spin_until(executor, lambda: reset.get_subscription_count() > 0, 5.0)
    reset.publish(String(data=json.dumps({"seed": 1, "left_sole_extra": 0.01})))
    _spin_until(executor, lambda: bridge.counts["resets"] == 1, 5.0)
    # a fresh tick 0 is published once the watchdog sees the commander: lockstep resumes
    _spin_until(
        executor, lambda: bridge.counts["resets"] == 1 and 50 <= bridge.obs.tick < 60, 30.0
    )
    roll = math.degrees(torso_roll_pitch(bridge.obs)[0])
    print(
        f"after /sim/reset with left_sole_extra 0.01: tick {bridge.obs.tick}, roll {roll:.2f} deg"
    )
    assert bridge.obs.tick >= 50 and not bridge.obs.truth.fallen and roll > 2.0
    del commander


def test_node_stamped_push_and_nested_reset(ros) -> None:
    """A /sim/push stamped ahead is applied in the physics step from its time on (lockstep:
    repeatable, whatever the arrival order); /sim/reset takes nested world keys, validated."""
    executor, add = ros
    bridge = add(_bridge({}, NaoWorld))
    commander = add(Commander())
    trig = add(Node("test_trigger"))
    push = trig.create_publisher(WrenchStamped, "/sim/push", RELIABLE_QOS)
    reset = trig.create_publisher(String, "/sim/reset", RELIABLE_QOS)
    applied: list[float] = []
    apply = bridge.world.apply_push
    bridge.world.apply_push = lambda *a: (applied.append(bridge.world.time), apply(*a))[1]
    _spin_until(executor, lambda: bridge.obs.tick >= 5, 20.0)
    _spin_until(executor, lambda: push.get_subscription_count() > 0, 5.0)
    w = WrenchStamped()
    w.header.stamp.sec, w.header.stamp.nanosec = 0, 500_000_000  # t = 0.5 s
    w.wrench.force.x = -0.2
    push.publish(w)
    _spin_until(executor, lambda: bridge.obs.tick >= 60, 20.0)
    print(f"stamped push applied in the step from t = {applied} s")
    assert applied == [pytest.approx(0.5)] and bridge.world.pushes_applied == 1
    spec = {"seed": 2, "obstacle": {"kind": "bar", "x": 0.3, "height": 0.005}}
    for data in ('{"obstacle": {"kind": "wall"}}', '{"nope": 1}', "[1]", json.dumps(spec)):
        reset.publish(String(data=data))
    _spin_until(executor, lambda: bridge.counts["resets"] == 1, 10.0)
    c = bridge.counters()
    print(f"after resets: {c}, obstacle {bridge.world.params.obstacle}")
    assert c["resets"] == 1 and c["bad_disturbances"] == 3
    assert bridge.world.params.obstacle.kind == "bar" and bridge.world.seed == 2
    del commander


def test_node_records_gif_on_shutdown(ros, tmp_path) -> None:
    """record_gif: one frame every record_every ticks, written when the node is destroyed."""
    executor, add = ros
    path = tmp_path / "run.gif"
    bridge = _bridge({"record_gif": str(path), "record_every": 5}, NaoWorld)
    executor.add_node(bridge)
    commander = add(Commander())
    _spin_until(executor, lambda: bridge.obs.tick >= 20, 20.0)
    n = len(bridge.recorder.frames)
    executor.remove_node(bridge)
    bridge.destroy_node()
    print(f"{n} frames for ticks 0..20, GIF {path.stat().st_size} bytes")
    assert n == 5 and path.stat().st_size > 1000
    del commander


@pytest.mark.slow
def test_realtime_mode_holds_100hz(ros) -> None:
    """Real-time mode: /clock advances one tick at a time and never ahead of wall time.

    The achieved rate depends on the machine (measured 99.99 Hz over 30 s on an idle
    machine; physics costs ~2.6 ms of each 10 ms tick): it is printed here and measured by
    ``nao-walk bench sim``, not asserted. What is asserted holds at any load: consecutive
    stamps one dt apart (no burst, no duplicate) and sim time at most one tick ahead of the
    wall time since tick 0. SIM_REALTIME_PHYSICS=0 uses the kinematic MockWorld.
    """
    import os

    executor, add = ros
    physics = os.environ.get("SIM_REALTIME_PHYSICS", "1") != "0"
    bridge = add(_bridge({"mode": "realtime"}, NaoWorld if physics else MockWorld))
    listener = add(Listener({"/clock": Clock}))
    _spin_until(executor, lambda: len(listener.msgs["/clock"]) > 0, 10.0)
    _spin_until(executor, lambda: False, 10.0)
    clocks = np.array([stamp_to_ns(m.clock) * 1e-9 for m in listener.msgs["/clock"]])
    wall = np.array(listener.wall["/clock"])
    span = wall[-1] - wall[0]
    rate = (clocks[-1] - clocks[0]) / 0.01 / span  # ticks of sim time per wall second
    received = (len(clocks) - 1) / span
    published = bridge.counts["ticks"]
    print(
        f"real time ({'PyBullet' if physics else 'mock'} world): {published} ticks published, "
        f"/clock rate from stamps {rate:.2f} Hz, "
        f"received {received:.2f} Hz over {span:.1f} s wall, overruns {bridge.counts['overruns']}"
    )
    assert len(clocks) > 10
    assert np.allclose(np.diff(clocks), 0.01, atol=1e-9)  # one tick at a time
    # never ahead of wall time (the receive time bounds the publication time from above)
    assert np.all(clocks - clocks[0] <= wall - wall[0] + 0.01 + 1e-6)


def test_realtime_pipelined_applies_command_k_during_k1_to_k2(ros) -> None:
    """Real time with ``actuator.delay_cycles: 1`` (the DCM, pipelined bridge): the command
    stamped t_k drives the period k+1 -> k+2, so tick k+2's joints show it (kinematic mock
    world: joints = targets); a command answered at once never misses its deadline."""
    executor, add = ros
    bridge = add(_bridge({"mode": "realtime", "actuator.delay_cycles": 1}, MockWorld))
    assert bridge.pipelined and bridge.world.params.actuator.delay_cycles == 0
    yaw = {}

    def command(k: int) -> tuple[list[str], list[float]]:
        yaw[k] = 0.001 * (k + 1)
        return ["HeadYaw"], [yaw[k]]

    commander = add(Commander(command))
    _spin_until(executor, lambda: len(commander.states) >= 120, 10.0)
    idx = commander.states[0].name.index("HeadYaw")
    seen = {round(stamp_to_ns(m.header.stamp) / 1e7): m.position[idx] for m in commander.states}
    ticks = sorted(k for k in seen if k >= 2 and k - 2 in yaw)
    match = [k for k in ticks if seen[k] == pytest.approx(yaw[k - 2], abs=1e-12)]
    print(
        f"{len(ticks)} ticks: joints of tick k = command of tick k-2 at {len(match)}; "
        f"overruns {bridge.counts['overruns']}, ticks {bridge.counts['ticks']}"
    )
    assert len(ticks) >= 100
    # never a command newer than k-2 (physics runs one period ahead); a tick that does not
    # show the command of k-2 had it late: a counted missed deadline (the count of those
    # depends on the machine's load, so it is printed, not bounded)
    newest = {k: max(j for j in yaw if j <= k - 2) for k in ticks}
    assert all(seen[k] <= yaw[newest[k]] + 1e-12 for k in ticks)
    assert len(ticks) - len(match) <= bridge.counts["overruns"]
    assert seen[1] == pytest.approx(seen[0])  # tick 1 was simulated before any command


def test_realtime_holds_the_walking_pose_when_commands_stop(ros) -> None:
    """Real time: the joint commands stop (a dead ``ik``) → after ``command_hold_timeout`` the
    bridge commands the walking pose (the pose the robot spawns in), counts it once and says
    who publishes; commands coming back drive the robot again. Kinematic mock world: its
    joints are the targets."""
    executor, add = ros
    bridge = add(_bridge({"mode": "realtime", "command_hold_timeout": 0.2}, MockWorld))
    alive = [True]

    class Stoppable(Commander):
        def _cb(self, msg: JointState) -> None:
            if alive[0]:
                super()._cb(msg)

    commander = add(Stoppable(lambda k: (["HeadYaw", "LKneePitch"], [0.5, 1.2])))

    def joints() -> dict[str, float]:
        o = bridge.obs
        return dict(zip(o.joint_names, o.q, strict=True))

    _spin_until(executor, lambda: len(commander.states) >= 30, 20.0)
    assert joints()["HeadYaw"] == pytest.approx(0.5) and bridge.counts["command_losses"] == 0
    alive[0] = False  # the commander goes silent
    _spin_until(executor, lambda: bridge.counts["command_losses"] == 1, 20.0)
    _spin_until(executor, lambda: False, 0.3)  # generous: a few ticks of the held pose
    held = joints()
    print(f"held: HeadYaw {held['HeadYaw']:.3f}, LKneePitch {held['LKneePitch']:.3f}")
    assert bridge.counts["command_losses"] == 1 and bridge._holding
    for name in ("HeadYaw", "LKneePitch"):
        assert held[name] == pytest.approx(POSE[name], abs=1e-9)
    alive[0] = True  # commands back
    n = len(commander.states)
    _spin_until(executor, lambda: len(commander.states) >= n + 20, 20.0)
    assert not bridge._holding and joints()["HeadYaw"] == pytest.approx(0.5)
    assert bridge.counts["command_losses"] == 1


def test_node_truncated_command_bytes_rejected(ros) -> None:
    """/joint_commands is read from its CDR bytes: a truncated message is rejected and
    counted as malformed (logged), the next good one steps."""
    from rclpy.serialization import serialize_message

    executor, add = ros
    bridge = add(_bridge({}, MockWorld))

    class RawCommander(Commander):
        def _cb(self, msg: JointState) -> None:
            self.states.append(msg)
            good = JointState(header=msg.header, name=list(POSE), position=list(POSE.values()))
            data = serialize_message(good)
            self.pub.publish(data[: len(data) // 2] if len(self.states) == 1 else data)

    add(RawCommander())
    _spin_until(executor, lambda: bridge.obs.tick >= 3, 20.0)
    c = bridge.counters()
    print(c)
    assert bridge.obs.tick >= 3 and c["cmd_malformed"] == 1 and c["timeouts"] >= 1
