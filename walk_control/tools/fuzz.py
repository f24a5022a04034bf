"""The fuzzer of the walking lockstep graph, and its influence check.

:class:`Fuzzer` publishes, per tick and topic, malformed messages (NaN, ±inf, 1e308, empty and
wrong-length arrays, unknown joint names, zero and non-unit quaternions, stamps in the past,
the future and at zero, malformed JSON on the ``/sim/*`` topics, huge strings) on every input
topic of every node of the graph (test/test_fuzz.py; docs/contracts.md, Rejection rules).

The influence check (docs/operations.md, Fuzzing): the same walk (same seed) twice through the
lockstep graph, once with the fuzzer silent and once fuzzing; lockstep is deterministic, so
every message the walk publishes must be the same in both runs — a difference means a forged
message changed the walk. It prints the first tick at which a walk topic differs (the
topics in the order of the chain within a tick: bridge, pattern generator, controller, swing
leg, IK — the first of them names the node a forged message reached) and the fuzzed run's
log lines of that tick.

``python -m walk_control.tools.fuzz --walk 8 --out /tmp/fuzz-influence``; ``--stall
zmp_controller:0.5:20`` stops that node's process for 0.5 s wall at every 20th tick (a loaded
machine, reproducibly); ``--clean <dir>/clean/record.json --arms fuzzed`` reuses a clean arm;
``FUZZ_KEEP_RAW=1`` also writes every recorded message (``raw.pkl``: topic, stamp → CDR).
"""

from __future__ import annotations

import argparse
import hashlib
import json
import math
import os
import re
import signal
import threading
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

PER_TICK = 2  # malformed messages per topic per tick of sim time
START_TICK = 50
FUZZ_FRAME = "fuzz"
HUGE = "x" * 100_000


def _stamps(k: int) -> list[int]:
    """Stamps [ns] around tick k: current, next, past, zero, far future, negative."""
    t = 10_000_000
    return [k * t, (k + 1) * t, max(k - 50, 0) * t, 0, (k + 10_000) * t, -5 * t]


class Fuzzer:
    """The publisher of malformed messages (a node in the test or tool process).

    ``start_tick`` ``None``: it publishes nothing (the clean arm of :func:`run_walk`; the node
    and its subscriptions are there all the same). ``record``: it also keeps, per walk topic
    and stamp, the digests of the messages the walk published (:class:`WalkRecord`)."""

    def __init__(
        self, context: Any, start_tick: int | None = START_TICK, record: bool = False
    ) -> None:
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
        self.start_tick = start_tick
        self._fuzzed = (start_tick or 0) - 1  # the newest tick fuzzed
        self.record = WalkRecord(n) if record else None
        self.on_tick: Callable[[int], None] | None = None  # called per new tick, before fuzzing
        self.stalls = 0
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
        if self.on_tick is not None:
            self.on_tick(k)
        self._fuzz()

    def _fuzz(self) -> None:
        """Per new tick seen: PER_TICK per topic for it and every tick since the last one
        seen (a burst when this process fell behind), stamps around the newest real tick."""
        if self.start_tick is None or self.k < self.start_tick:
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


#: the walk's per-tick topics in the order of the chain within a tick, with their producer
CHAIN = (
    ("/joint_states", "sim_bridge"),
    ("/imu", "sim_bridge"),
    ("/fsr/raw", "sim_bridge"),
    ("/walk/zmp_reference", "pattern_generator"),
    ("/walk/footsteps", "pattern_generator"),
    ("/walk/controller_state", "zmp_controller"),
    ("/walk/step_modification", "zmp_controller"),
    ("/walk/foot_targets", "swing_leg"),
    ("/joint_commands", "ik"),
)


def is_forged(msg: Any) -> bool:
    """A message the fuzzer published (its frame is ``fuzz`` or a run of ``x``)."""
    fid = str(msg.header.frame_id)
    return fid == FUZZ_FRAME or set(fid) <= {"x"}


def _canonical(value: Any) -> bytes:
    """The bytes of a message's field values (its CDR has uninitialised padding bytes)."""
    if hasattr(value, "get_fields_and_field_types"):
        return b"{" + b";".join(_canonical(getattr(value, f)) for f in value.__slots__) + b"}"
    if isinstance(value, (str, bytes)):
        return repr(value).encode()
    if isinstance(value, (list, tuple)):
        return b"[" + b",".join(_canonical(v) for v in value) + b"]"
    if isinstance(value, (bool, int)):
        return repr(value).encode()
    try:
        return np.asarray(value, dtype=float).tobytes()
    except (TypeError, ValueError):
        return bytes(np.asarray(value).tobytes())


class WalkRecord:
    """Per walk topic (:data:`CHAIN`) and stamp [ns]: the digests of the messages the walk
    published (a re-publish is the same message; a tick computed again with other inputs is a
    second digest), and the joint commands' positions."""

    def __init__(self, node: Any) -> None:
        from geometry_msgs.msg import PoseArray
        from nav_msgs.msg import Path as PathMsg
        from rclpy.qos import QoSProfile
        from sensor_msgs.msg import Imu, JointState, PointCloud2

        from walk_control.nodes.common import LOCKSTEP_QOS

        # a deep queue: the forged messages on the same topics must not push the walk's out
        qos = QoSProfile(
            history=LOCKSTEP_QOS.history,
            depth=2000,
            reliability=LOCKSTEP_QOS.reliability,
            durability=LOCKSTEP_QOS.durability,
        )
        types = {
            "/joint_states": JointState,
            "/imu": Imu,
            "/fsr/raw": JointState,
            "/walk/zmp_reference": PointCloud2,
            "/walk/footsteps": PathMsg,
            "/walk/controller_state": JointState,
            "/walk/step_modification": PathMsg,
            "/walk/foot_targets": PoseArray,
            "/joint_commands": JointState,
        }
        self.digests: dict[str, dict[int, set[str]]] = {t: {} for t in types}
        self.commands: dict[int, np.ndarray] = {}
        self.keep_raw = bool(os.environ.get("FUZZ_KEEP_RAW"))
        self.raw: dict[tuple[str, int], bytes] = {}
        for topic, msg_type in types.items():
            node.create_subscription(msg_type, topic, lambda m, t=topic: self._on(t, m), qos)

    def _on(self, topic: str, msg: Any) -> None:
        from rclpy.serialization import serialize_message

        from walk_control.nodes.wire.stamps import stamp_to_ns

        if is_forged(msg):
            return
        ns = stamp_to_ns(msg.header.stamp)
        digest = hashlib.blake2b(_canonical(msg), digest_size=12).hexdigest()
        self.digests[topic].setdefault(ns, set()).add(digest)
        if self.keep_raw:
            self.raw.setdefault((topic, ns), serialize_message(msg))
        if topic == "/joint_commands":
            self.commands.setdefault(ns, np.array(msg.position, dtype=float))

    def as_json(self) -> dict[str, dict[str, Any]]:
        out: dict[str, dict[str, Any]] = {
            t: {str(k): sorted(v) for k, v in d.items()} for t, d in self.digests.items()
        }
        out["commands"] = {str(k): v.tolist() for k, v in self.commands.items()}
        return out


@dataclass
class Influence:
    """Where two records of the same walk differ."""

    compared: dict[str, int]  # topic -> stamps in both records
    differing: dict[str, list[int]]  # topic -> stamps whose messages differ
    first: tuple[int, list[str]] | None  # (stamp, topics differing there, chain order)
    max_command_diff: float  # [rad] largest joint command difference at a common stamp


def compare(clean: WalkRecord, fuzzed: WalkRecord) -> Influence:
    compared: dict[str, int] = {}
    differing: dict[str, list[int]] = {}
    for topic, _ in CHAIN:
        a, b = clean.digests[topic], fuzzed.digests[topic]
        both = sorted(set(a) & set(b))
        compared[topic] = len(both)
        differing[topic] = [s for s in both if a[s] != b[s]]
    first = None
    stamps = sorted({s for v in differing.values() for s in v})
    if stamps:
        s0 = stamps[0]
        first = (s0, [t for t, _ in CHAIN if s0 in differing[t]])
    common = sorted(set(clean.commands) & set(fuzzed.commands))
    diff = max(
        (
            float(np.max(np.abs(clean.commands[s] - fuzzed.commands[s])))
            for s in common
            if clean.commands[s].shape == fuzzed.commands[s].shape
        ),
        default=0.0,
    )
    return Influence(compared, differing, first, diff)


def run_walk(
    out: Path,
    walk_s: float,
    *,
    fuzz: bool = True,
    record: bool = False,
    seed: int = 0,
    domain_id: int | None = None,
    stall_timeout: float = 120.0,
    stall: tuple[str, float, int] | None = None,
) -> tuple[Any, Fuzzer]:
    """1 s stand, then 0.1 m/s forward for ``walk_s - 1`` s through the lockstep graph
    (processes) with the fuzzer in the driving process (silent if not ``fuzz``).

    ``stall`` ``(node, seconds, every)``: from tick 100 on, at every ``every``-th tick the
    fuzzer sees, the node's process is stopped (SIGSTOP) for ``seconds`` wall — a loaded
    machine that descheduled it: its messages of that tick come late."""
    from walk_control.tools.demo_graph import run_profile_on_graph
    from walk_control.tools.walk_report import Segment

    fuzzers: list[Fuzzer] = []

    def extra(context: Any, graph: Any) -> list[Any]:
        fz = Fuzzer(context, START_TICK if fuzz else None, record=record)
        fuzzers.append(fz)
        if stall is not None:
            name, seconds, every = stall

            def on_tick(k: int) -> None:
                if k >= 100 and k % every == 0:
                    pid = graph._procs[name].pid
                    os.kill(pid, signal.SIGSTOP)
                    threading.Timer(seconds, os.kill, (pid, signal.SIGCONT)).start()
                    fz.stalls += 1

            fz.on_tick = on_tick
        return [fz.node]

    segments = (Segment("stand", 1.0, (0, 0, 0)), Segment("fwd", walk_s - 1.0, (0.1, 0, 0)))
    run = run_profile_on_graph(
        segments,
        out,
        mode="processes",
        seed=seed,
        bag=False,
        domain_id=domain_id,
        progress=False,
        extra_nodes=extra,
        stall_timeout=stall_timeout,
    )
    return run, fuzzers[0]


def log_lines_of_tick(logs: Path, node: str, stamp_ns: int, around: int = 2) -> list[str]:
    """The lines of ``node``'s log naming a tick within ``around`` ticks of ``stamp_ns``."""
    path = logs / f"{node}.log"
    if not path.is_file():
        return []
    wanted = {f"{(stamp_ns + d * 10_000_000) * 1e-9:.3f}" for d in range(-around, around + 1)}
    wanted |= {str(stamp_ns + d * 10_000_000) for d in range(-around, around + 1)}
    out = []
    for line in path.read_text(errors="replace").splitlines():
        if any(re.search(rf"(?<![\d.]){re.escape(w)}(?!\d)", line) for w in wanted):
            out.append(line[:400])
    return out


def _load_record(path: Path) -> WalkRecord:
    rec = WalkRecord.__new__(WalkRecord)
    data = json.loads(path.read_text())
    rec.commands = {int(k): np.array(v) for k, v in data.pop("commands", {}).items()}
    rec.digests = {t: {int(k): set(v) for k, v in d.items()} for t, d in data.items()}
    return rec


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawTextHelpFormatter
    )
    ap.add_argument("--walk", type=float, default=8.0, help="[s sim] walk length")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", type=Path, default=Path("/tmp/fuzz-influence"))
    ap.add_argument("--clean", type=Path, help="a clean run's record.json (not run again)")
    ap.add_argument(
        "--stall",
        metavar="NODE:SECONDS:EVERY",
        help="stop NODE's process for SECONDS wall at every EVERY-th tick from tick 100 on",
    )
    ap.add_argument("--arms", default="clean,fuzzed", help="clean,fuzzed | fuzzed | clean")
    args = ap.parse_args(argv)
    domain = int(os.environ.get("ROS_DOMAIN_ID", "120"))
    records: dict[str, WalkRecord] = {}
    stall = None
    if args.stall:
        name, sec, every = args.stall.split(":")
        stall = (name, float(sec), int(every))
    arms = tuple(args.arms.split(","))
    for arm in arms:
        out = args.out / arm
        if arm == "clean" and args.clean is not None:
            records[arm] = _load_record(args.clean)
            continue
        run, fz = run_walk(
            out,
            args.walk,
            fuzz=arm == "fuzzed",
            record=True,
            seed=args.seed,
            domain_id=domain,
            stall=stall,
        )
        assert fz.record is not None
        records[arm] = fz.record
        (out / "record.json").write_text(json.dumps(fz.record.as_json()))
        if fz.record.keep_raw:
            import pickle

            (out / "raw.pkl").write_bytes(pickle.dumps(fz.record.raw))
        bridge = fz.diagnostics.get("sim_bridge", {})
        print(
            f"[{arm}] fell={run.report['fell']} sim {float(bridge.get('time', 'nan')):.2f} s, "
            f"wall {run.report['wall_time_s']:.0f} s, sent {sum(fz.sent.values())}, "
            f"stalls {fz.stalls}"
        )
        for name, values in sorted(fz.diagnostics.items()):
            shown = {k: v for k, v in values.items() if v not in ("0", "0.0") and "ms" not in k}
            print(f"  {name}: {shown}")
    if args.clean is not None and "clean" not in arms:
        arms = ("clean", *arms)
        records["clean"] = _load_record(args.clean)
    if len(arms) < 2:
        return 0
    inf = compare(records[arms[0]], records[arms[1]])
    print("stamps compared / differing per topic:")
    for topic, _ in CHAIN:
        print(f"  {topic}: {inf.compared[topic]} / {len(inf.differing[topic])}")
    print(f"largest joint command difference: {inf.max_command_diff:.3g} rad")
    if inf.first is None:
        print("no influence: every walk message is the same in both runs")
        return 0
    stamp, topics = inf.first
    producer = dict(CHAIN)[topics[0]]
    print(f"first difference at t = {stamp * 1e-9:.3f} s on {', '.join(topics)}: {producer}")
    for line in log_lines_of_tick(args.out / "fuzzed" / "logs", producer, stamp):
        print(f"  | {line}")
    return 1


if __name__ == "__main__":
    raise SystemExit(main())
