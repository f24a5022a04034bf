"""Fuzzing the walking lockstep graph: malformed messages on every input topic of every node.

The graph runs as processes (each node as ``ros2 run`` starts it) and walks forward; a fuzzer
node publishes, per tick and topic, malformed messages (NaN, ±inf, 1e308, empty and
wrong-length arrays, unknown joint names, zero and non-unit quaternions, stamps in the past,
the future and at zero, malformed JSON on the ``/sim/*`` topics, huge strings) — at least
``TARGET`` per topic. Checked (contracts.md, Rejection rules): no node dies or logs a
traceback, no non-finite or out-of-limit value reaches ``/joint_commands`` from the walk, the
rejections are counted in ``/diagnostics``, and the robot does not fall.

The fuzzer is paced by the simulation, not the wall clock: for every tick it sees it sends
``PER_TICK`` malformed messages per topic (the ticks it did not see are made up at the next
one), so the count per topic is ``PER_TICK`` x the ticks walked whatever the machine's speed,
and the walk is long enough for ``TARGET`` per topic. The default run is short (~15 s sim);
``FUZZ_SOAK_S=<seconds of sim time>`` runs the soak (``make fuzz-soak``).
"""

from __future__ import annotations

import math
import os
from pathlib import Path
from typing import Any

import numpy as np
import pytest

pytestmark = pytest.mark.slow

SOAK_S = float(os.environ.get("FUZZ_SOAK_S", "0") or 0)
PER_TICK = 2  # malformed messages per topic per tick of sim time
TARGET = 2500  # per topic in the default run
START_TICK = 50
#: [s sim] the default walk: TARGET per topic from START_TICK on, plus 1 s of margin (the
#: fuzzer sees the last ticks after the bridge stepped them)
WALK_S = SOAK_S or max(15.0, (START_TICK + math.ceil(TARGET / PER_TICK)) / 100 + 1.0)
FUZZ_FRAME = "fuzz"
HUGE = "x" * 100_000


def _stamps(k: int) -> list[int]:
    """Stamps [ns] around tick k: current, next, past, zero, far future, negative."""
    t = 10_000_000
    return [k * t, (k + 1) * t, max(k - 50, 0) * t, 0, (k + 10_000) * t, -5 * t]


class Fuzzer:
    """The publisher of malformed messages (a node in the test process)."""

    def __init__(self, context: Any) -> None:
        from diagnostic_msgs.msg import DiagnosticArray
        from geometry_msgs.msg import PoseArray, TwistStamped, WrenchStamped
        from nav_msgs.msg import Path as PathMsg
        from rclpy.node import Node
        from rosgraph_msgs.msg import Clock
        from sensor_msgs.msg import Imu, JointState, PointCloud2
        from std_msgs.msg import Header, String

        from walk_control.nodes.common import LATCHED_QOS, LOCKSTEP_QOS, RELIABLE_QOS
        from walk_control.nodes.takeover import REPLY_QOS

        self.node = Node("fuzzer", context=context)
        n = self.node
        types = {
            "/joint_states": (JointState, LOCKSTEP_QOS),
            "/imu": (Imu, LOCKSTEP_QOS),
            "/fsr/raw": (JointState, LOCKSTEP_QOS),
            "/clock": (Clock, LOCKSTEP_QOS),
            "/walk/zmp_reference": (PointCloud2, LOCKSTEP_QOS),
            "/walk/footsteps": (PathMsg, LOCKSTEP_QOS),
            "/walk/foot_targets": (PoseArray, LOCKSTEP_QOS),
            "/walk/controller_state": (JointState, LOCKSTEP_QOS),
            "/walk/step_modification": (PathMsg, LOCKSTEP_QOS),
            "/cmd_vel": (TwistStamped, RELIABLE_QOS),
            "/joint_commands": (JointState, LOCKSTEP_QOS),
            "/sim/reset": (String, RELIABLE_QOS),
            "/sim/obstacle": (String, RELIABLE_QOS),
            "/sim/push": (WrenchStamped, RELIABLE_QOS),
            "/sim/epoch": (Header, LATCHED_QOS),
            "/walk/pattern_state": (Header, LOCKSTEP_QOS),
            "/walk/takeover_request": (String, LATCHED_QOS),
            "/walk/takeover": (String, REPLY_QOS),
        }
        self.pubs = {t: n.create_publisher(m, t, q) for t, (m, q) in types.items()}
        self.sent = dict.fromkeys(types, 0)
        self.commands: list[Any] = []  # /joint_commands of the walk (not ours)
        self.diagnostics: dict[str, dict[str, str]] = {}
        self.k = -1
        self._fuzzed = START_TICK - 1  # the newest tick fuzzed
        n.create_subscription(JointState, "/joint_states", self._on_tick, LOCKSTEP_QOS)
        n.create_subscription(JointState, "/joint_commands", self._on_command, LOCKSTEP_QOS)
        for topic in ("/diagnostics", "/sim/diagnostics"):
            n.create_subscription(DiagnosticArray, topic, self._on_diag, RELIABLE_QOS)

    def _on_command(self, msg: Any) -> None:
        if msg.header.frame_id != FUZZ_FRAME:
            self.commands.append((list(msg.name), np.array(msg.position, dtype=float)))

    def _on_diag(self, msg: Any) -> None:
        for s in msg.status:
            self.diagnostics[s.name] = {v.key: v.value for v in s.values}

    def _on_tick(self, msg: Any) -> None:
        if msg.header.frame_id != "torso":  # the bridge's, not ours
            return
        k = round((msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec) / 1e7)
        if k <= self.k:  # a re-published tick
            return
        self.k = k
        self._fuzz()

    def _fuzz(self) -> None:
        """Per new tick seen: PER_TICK per topic for it and every tick since the last one
        seen (a burst when this process fell behind), stamps around the newest real tick."""
        if self.k < START_TICK:
            return
        ticks = self.k - self._fuzzed
        self._fuzzed = self.k
        for topic, make in MAKERS.items():
            for _ in range(PER_TICK * ticks):
                i = self.sent[topic]  # per topic: every variant of every topic comes
                self.pubs[topic].publish(make(i, self.k))
                self.sent[topic] += 1


def _header(h: Any, i: int, k: int) -> None:
    from walk_control.nodes.wire.stamps import ns_to_time

    ns = _stamps(k)[(i // 7) % 6]  # decorrelated from the variant (i % n)
    if ns < 0:
        h.stamp.sec, h.stamp.nanosec = -5, 0
    else:
        h.stamp = ns_to_time(ns)
    h.frame_id = FUZZ_FRAME if i % 7 else HUGE[: 1000 * (i % 50)]


BAD_FLOATS = (math.nan, math.inf, -math.inf, 1e308, -1e308, 1e30)


def _bad(i: int) -> float:
    return BAD_FLOATS[i % len(BAD_FLOATS)]


def _joint_state(i: int, k: int) -> Any:
    from sensor_msgs.msg import JointState

    from walk_control.core.robot_model import BODY_JOINTS

    m = JointState()
    _header(m.header, i, k)
    kind = i % 5
    if kind == 0:  # one bad value among good names
        m.name = list(BODY_JOINTS)
        m.position = [0.0] * len(BODY_JOINTS)
        m.position[i % len(BODY_JOINTS)] = _bad(i)
    elif kind == 1:  # wrong length
        m.name = list(BODY_JOINTS)
        m.position = [0.0] * (i % len(BODY_JOINTS))
    elif kind == 2:  # empty
        pass
    elif kind == 3:  # unknown names only
        m.name = ["Bogus", "Nope", HUGE[:200]]
        m.position = [0.1, 0.2, 0.3]
    else:  # every value bad
        m.name = list(BODY_JOINTS)
        m.position = [_bad(i + j) for j in range(len(BODY_JOINTS))]
    return m


def _fsr(i: int, k: int) -> Any:
    from sensor_msgs.msg import JointState

    from walk_control.core.robot_model import FSR_FRAMES

    m = JointState()
    _header(m.header, i, k)
    kind = i % 3
    m.name = list(FSR_FRAMES) if kind != 1 else ["a", "b"]
    m.effort = [_bad(i)] * len(m.name) if kind != 2 else [1.0] * 3
    return m


def _imu(i: int, k: int) -> Any:
    from sensor_msgs.msg import Imu

    m = Imu()
    _header(m.header, i, k)
    kind = i % 4
    o = m.orientation
    if kind == 0:
        o.x = o.y = o.z = o.w = 0.0  # zero quaternion
    elif kind == 1:
        o.x, o.y, o.z, o.w = 2.0, 0.0, 0.0, 0.0  # non-unit
    elif kind == 2:
        o.w = _bad(i)
    else:
        o.w = 1.0
        m.linear_acceleration.z = _bad(i)
    return m


def _clock(i: int, k: int) -> Any:
    from rosgraph_msgs.msg import Clock

    m = Clock()
    kind = i % 4
    if kind == 0:
        m.clock.sec = -1 - (i % 100)  # negative seconds (killed rclpy's TimeSource users)
    elif kind == 1:
        m.clock.sec = k // 100 + 100  # 100 s ahead
    elif kind == 2:
        m.clock.sec, m.clock.nanosec = 0, 0
    else:
        m.clock.sec = max(k // 100 - 5, 0)  # 5 s in the past
    return m


def _cloud(i: int, k: int) -> Any:
    from walk_control.nodes.wire.zmp_reference import zmp_reference_to_cloud

    ref = np.zeros((101, 2))
    kind = i % 4
    if kind == 0:
        ref[57] = (1e30, 0.0)  # one preview point far away
    elif kind == 1:
        ref[3, 1] = _bad(i)
    elif kind == 2:
        ref = np.zeros((7, 2))  # wrong length
    else:
        ref[:] = 1e308
    m = zmp_reference_to_cloud(ref, _time(0))
    _header(m.header, i, k)
    return m


def _time(ns: int) -> Any:
    from walk_control.nodes.wire.stamps import ns_to_time

    return ns_to_time(ns)


def _path(i: int, k: int, modification: bool = False) -> Any:
    from geometry_msgs.msg import PoseStamped
    from nav_msgs.msg import Path as PathMsg

    m = PathMsg()
    _header(m.header, i, k)
    kind = i % 4
    for j in range(0 if kind == 3 else 1 + i % 5):
        ps = PoseStamped()
        ps.header.stamp = _time((k + 20 + j) * 10_000_000)
        ps.header.frame_id = ("l_sole", "r_sole", "bogus", HUGE[:500])[(i + j) % 4]
        # 0.3 (step modification only): a forged long step, refused by the 2 p_max bound;
        # on /walk/footsteps every value is non-finite or beyond the world (a plausible
        # forged plan is no malformed message: the contracts cannot reject it)
        ps.pose.position.x = 0.3 if kind == 2 and modification else _bad(i + j)
        ps.pose.position.y = 0.05
        ps.pose.orientation.w = 1.0 if kind != 1 else 0.0
        m.poses.append(ps)
    return m


def _targets(i: int, k: int) -> Any:
    from geometry_msgs.msg import Pose, PoseArray

    m = PoseArray()
    _header(m.header, i, k)
    kind = i % 4
    n = 2 if kind == 0 else 3
    for j in range(n):
        p = Pose()
        p.orientation.w = 1.0 if kind != 1 else 0.0
        p.position.z = 0.26 if j == 2 else 0.0
        if kind == 2:
            p.position.x = 1e30
        if kind == 3:
            p.position.y = _bad(i)
        m.poses.append(p)
    return m


def _state(i: int, k: int) -> Any:
    from sensor_msgs.msg import JointState

    from walk_control.nodes.wire.controller_state import CONTROLLER_STATE_NAMES

    m = JointState()
    _header(m.header, i, k)
    names = list(CONTROLLER_STATE_NAMES)
    kind = i % 3
    if kind == 0:
        names = names[:-3]  # names missing
    m.name = names
    m.position = [_bad(i) if kind else 0.0] * len(names)
    return m


def _twist(i: int, k: int) -> Any:
    from geometry_msgs.msg import TwistStamped

    m = TwistStamped()
    _header(m.header, i, k)
    m.twist.linear.x = (math.nan, math.inf, -math.inf)[i % 3]
    m.twist.angular.z = 0.1
    return m


def _command(i: int, k: int) -> Any:
    m = _joint_state(i, k)
    m.header.frame_id = FUZZ_FRAME
    return m


BAD_JSON = (
    "5",
    "null",
    '"abc"',
    "[1, 2]",
    '{"seed": -1}',
    '{"seed": Infinity}',
    '{"seed": 1.5}',
    '{"gravity": 1e308}',
    '{"settle_time": 1e6}',
    '{"actuator": {"position_gain": NaN}}',
    '{"actuator": {"position_gain": 5.0}}',
    '{"actuator": {"x": {"y": 1}}}',
    '{"dt": 0.02}',
    '{"nonsense": 1}',
    "{" * 5000,
    "[" * 100_000 + "]" * 100_000,
    "not json at all",
    HUGE,
)


def _reset(i: int, k: int) -> Any:
    from std_msgs.msg import String

    return String(data=BAD_JSON[i % len(BAD_JSON)])


BAD_OBSTACLES = (
    *BAD_JSON[:4],
    '{"kind": "wall"}',
    '{"kind": "step", "height": -1}',
    '{"kind": "step", "height": 1e308}',
    '{"kind": "bar", "x": NaN}',
    '{"kind": "bar", "x": 1e300}',
    '{"kind": "step", "colour": "red"}',
    "[" * 100_000 + "]" * 100_000,
    HUGE,
)


def _obstacle(i: int, k: int) -> Any:
    from std_msgs.msg import String

    return String(data=BAD_OBSTACLES[i % len(BAD_OBSTACLES)])


def _push(i: int, k: int) -> Any:
    from geometry_msgs.msg import WrenchStamped

    m = WrenchStamped()
    _header(m.header, i, k)
    kind = i % 4
    if kind == 0:
        m.wrench.force.x = 1e155  # the norm overflowed
    elif kind == 1:
        m.wrench.force.y = _bad(i)
    elif kind == 2:
        pass  # zero impulse
    else:
        m.wrench.force.x = 1.0
        m.wrench.torque.x = 1e308  # the point
    return m


def _epoch(i: int, k: int) -> Any:
    from std_msgs.msg import Header

    m = Header()
    m.frame_id = ("", "x walking", "-1 fallen", "3 sideways", HUGE[:3000], "1 2 3")[i % 6]
    return m


def _pattern_state(i: int, k: int) -> Any:
    from std_msgs.msg import Header

    m = Header()
    _header(m, i, k)
    m.frame_id = BAD_JSON[i % len(BAD_JSON)]
    return m


def _takeover_request(i: int, k: int) -> Any:
    """Malformed requests; every 50th a well-formed one (the keepers then hand over)."""
    from std_msgs.msg import String

    if i % 50 == 0:
        return String(data=f'{{"node": "zmp_controller", "id": "fuzz{i}"}}')
    return String(data=(*BAD_JSON, '{"node": "nobody", "id": 1}')[i % (len(BAD_JSON) + 1)])


def _takeover_reply(i: int, k: int) -> Any:
    from std_msgs.msg import String

    forged = (
        '{"id": "x", "node": "zmp_controller", "messages": '
        '[{"topic": "/walk/controller_state", "stamp_ns": 1, "cdr": "!!"}]}'
    )
    return String(data=(*BAD_JSON, forged)[i % (len(BAD_JSON) + 1)])


MAKERS = {  # /joint_commands first: its forged commands race the walk's for the same tick
    "/joint_commands": _command,
    "/joint_states": _joint_state,
    "/imu": _imu,
    "/fsr/raw": _fsr,
    "/clock": _clock,
    "/walk/zmp_reference": _cloud,
    "/walk/footsteps": _path,
    "/walk/foot_targets": _targets,
    "/walk/controller_state": _state,
    "/walk/step_modification": lambda i, k: _path(i, k, modification=True),
    "/cmd_vel": _twist,
    "/sim/reset": _reset,
    "/sim/obstacle": _obstacle,
    "/sim/push": _push,
    "/sim/epoch": _epoch,
    "/walk/pattern_state": _pattern_state,
    "/walk/takeover_request": _takeover_request,
    "/walk/takeover": _takeover_reply,
}


def _counter(diag: dict[str, dict[str, str]], node: str, *keys: str) -> int:
    values = diag.get(node, {})
    return sum(int(values.get(k, "0")) for k in keys)


def test_fuzz_every_input_topic_of_the_walking_graph(tmp_path: Path) -> None:
    from walk_control.core.kinematics import NaoKinematics
    from walk_control.core.robot_model import BODY_JOINTS
    from walk_control.tools.demo_graph import run_profile_on_graph
    from walk_control.tools.walk_report import Segment

    fuzzers: list[Fuzzer] = []

    def extra(context: Any, graph: Any) -> list[Any]:
        fuzzers.append(Fuzzer(context))
        return [fuzzers[0].node]

    segments = (Segment("stand", 1.0, (0, 0, 0)), Segment("fwd", WALK_S - 1.0, (0.1, 0, 0)))
    base = int(os.environ.get("ROS_DOMAIN_ID", "120"))
    run = run_profile_on_graph(
        segments,
        tmp_path,
        mode="processes",
        bag=False,
        domain_id=(base + 7) % 200 + 1,
        progress=False,
        extra_nodes=extra,
        stall_timeout=120.0,
    )
    fz = fuzzers[0]
    rep = run.report
    print(f"\nsent per topic: {fz.sent}")
    print(
        f"fell={rep['fell']} duration {rep['duration_s']:.1f} s, wall {rep['wall_time_s']:.0f} s"
    )
    for name, values in sorted(fz.diagnostics.items()):
        shown = {k: v for k, v in values.items() if v not in ("0", "0.0") and "ms" not in k}
        print(f"  {name}: {shown}")
    for name, ex in run.exits.items():
        print(f"  exit {name}: {ex}")
    # at least the required number per input topic
    need = TARGET if not SOAK_S else 0
    assert min(fz.sent.values()) >= need, fz.sent
    # no node died, every one ended cleanly, none logged a traceback
    assert all(ex.clean for ex in run.exits.values()), run.exits
    for log in (tmp_path / "logs").glob("*.log"):
        text = log.read_text(errors="replace")
        assert "Traceback" not in text, f"{log.name}: {text[text.find('Traceback') :][:2000]}"
    # the robot walked on: the bridge's sim time (the collector in this loaded process may
    # not have taken the last messages before the graph stopped)
    bridge = fz.diagnostics.get("sim_bridge", {})
    # every tick stepped on the walk's own command: a forged one with the tick's stamp (an
    # empty JointState stepped 24-28 ticks per run, the walk's command then came late) never
    assert int(bridge.get("late_commands", "0")) == 0, bridge
    bridge_t = float(bridge.get("time", "nan"))
    print(f"bridge sim time {bridge_t:.2f} s, collected {rep['duration_s']:.2f} s")
    assert not rep["fell"] and bridge_t >= WALK_S - 0.5
    # the walk's joint commands: finite, inside the joint limits, every joint
    limits = NaoKinematics().joint_limits
    assert len(fz.commands) > 200  # those this loaded process received
    for names, q in fz.commands:
        assert names == list(BODY_JOINTS) and np.all(np.isfinite(q))
        for n, v in zip(names, q, strict=True):
            lo, hi = limits[n]
            assert lo - 1e-9 <= v <= hi + 1e-9, (n, v)
    # rejections counted on /diagnostics by the node that got them
    d = fz.diagnostics
    stamps = ("stamp_future", "stamp_past", "sync_dropped_late")
    assert _counter(d, "zmp_controller", "bad_joint_states", *stamps) > 0
    assert _counter(d, "zmp_controller", "bad_imu") > 0
    assert _counter(d, "zmp_controller", "bad_fsr") > 0
    assert _counter(d, "zmp_controller", "bad_reference") > 0
    assert _counter(d, "zmp_controller", "bad_footsteps") > 0
    assert _counter(d, "zmp_controller", "bad_foot_targets") > 0
    assert _counter(d, "swing_leg", "bad_controller_state") > 0
    assert _counter(d, "ik", "bad_targets") > 0
    assert _counter(d, "pattern_generator", "bad_modification_msgs") > 0
    assert _counter(d, "pattern_generator", "cmd_rejected") > 0
    assert _counter(d, "pattern_generator", "stamp_future", "stamp_past") > 0
    for node in ("zmp_controller", "swing_leg", "ik", "pattern_generator"):
        assert _counter(d, node, "bad_epoch") > 0, node
        assert _counter(d, node, "bad_takeover_msgs") > 0, node  # malformed requests
    assert _counter(d, "sim_bridge", "bad_disturbances", "bad_resets") > 0
    assert _counter(d, "sim_bridge", "cmd_unknown", "cmd_non_finite", "cmd_malformed") > 0
