"""Walk-specific replays of recorded walk bags (issue 6): closed loop and open loop.

- :func:`record_walk`: record a profile walk from tick 0 (gated bring-up, see below) with the
  seed and parameter overrides in the bag's ``custom_data`` (key :data:`GRAPH_KEY`).
- :func:`replay_walk`: a fresh lockstep graph (simulator + walk nodes) driven by the bag's
  ``/cmd_vel``: each command is published once the graph's ``/clock`` reaches its header stamp
  minus the lead (5 ticks, as the live driver), so it is applied at its stamp; the new run is
  recorded and compared with the recorded one (CoM of ``/walk/controller_state``, every joint
  of ``/joint_commands``) by header stamp. In lockstep the difference is exactly 0.
- :func:`replay_controller`: open loop, without the simulator: a *bag bridge* publishes the
  recorded sensors of tick k (``/clock``, ``/joint_states``, ``/imu``, ``/fsr/*``, the recorded
  bytes) into the four walk nodes and tick k+1 only when ``/joint_commands`` stamped t_k came
  back (event-driven, the bridge's lockstep protocol); the new joint commands are compared
  with the recorded ones. Same parameters: 0; a changed parameter shows as a difference.

Gated bring-up: the walk nodes start first, then (in this process) the driver, the recorder
and the bridge, which does not tick before the recorder and the first commands are matched;
so the bag holds tick 0 and no command can arrive late. In ``processes`` mode the four walk
nodes are processes and the bridge runs in this process; ``composed``: everything here.
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from walk_control.bag.common import BagError, rclpy_class, stamp_ns, typestore
from walk_control.bag.reader import LoadedBag, load_bag

__all__ = [
    "GRAPH_KEY",
    "LEAD_TICKS",
    "ControllerReplay",
    "SeriesDiff",
    "WalkReplay",
    "compare_walk_bags",
    "graph_metadata",
    "parse_overrides",
    "record_walk",
    "recorded_order_counters",
    "replay_controller",
    "replay_walk",
]

#: custom_data key: JSON ``{"seed", "params", "lead_ticks", "mode", "segments"}``.
GRAPH_KEY = "walk_control.graph"
LEAD_TICKS = 5  # == walk_control.tools.demo_graph.CMD_LEAD_TICKS
DT_NS = 10_000_000
WALK_NODES = ("pattern_generator", "zmp_controller", "swing_leg", "ik")
#: What the bag bridge publishes per tick, in the simulator bridge's order.
SENSOR_TOPICS = ("/clock", "/joint_states", "/imu", "/fsr/left", "/fsr/right", "/fsr/raw")
#: Sensor topics the walk nodes subscribe to (the bag bridge waits for their subscribers).
SUBSCRIBED_SENSORS = ("/clock", "/joint_states", "/imu", "/fsr/raw")
#: Walk-node topics the recorder must have matched before the first tick.
WALK_TOPICS = (
    "/joint_commands",
    "/walk/controller_state",
    "/walk/foot_targets",
    "/walk/footsteps",
    "/walk/zmp_reference",
    "/walk/step_modification",
)


# -- parameters and metadata ------------------------------------------------------------------


def parse_overrides(items: Iterable[str]) -> dict[str, dict[str, Any]]:
    """``["NODE:NAME=VALUE", ...]`` → ``{node: {name: value}}`` (values parsed as YAML)."""
    import yaml

    out: dict[str, dict[str, Any]] = {}
    for item in items:
        node, sep, rest = item.partition(":")
        name, eq, text = rest.partition("=")
        if not (sep and eq and node and name):
            raise BagError(f"parameter {item!r}: expected NODE:NAME=VALUE")
        try:
            value = yaml.safe_load(text)
        except yaml.YAMLError as exc:
            raise BagError(f"parameter {item!r}: value is not YAML: {exc}") from exc
        out.setdefault(node, {})[name] = value
    return out


def _merge(*layers: Mapping[str, Mapping[str, Any]] | None) -> dict[str, dict[str, Any]]:
    out: dict[str, dict[str, Any]] = {}
    for layer in layers:
        for node, values in (layer or {}).items():
            out.setdefault(node, {}).update(values)
    return out


def overrides_file(params: Mapping[str, Mapping[str, Any]], directory: Path) -> Path:
    """The overrides as a ROS parameter file, passed to the graph after the config files.

    ``-p name:=value`` (what ``Graph(params=...)`` passes) loses against a node-specific
    entry of a parameter file (rcl precedence: node-specific before ``/**`` wildcard), e.g.
    ``zmp_controller: observer_gain_scale`` of config/controller.yaml; a later file with the
    node's own section wins.
    """
    import yaml

    directory.mkdir(parents=True, exist_ok=True)
    path = directory / "overrides.yaml"
    data = {node: {"ros__parameters": dict(values)} for node, values in params.items() if values}
    path.write_text(yaml.safe_dump(data, sort_keys=True) if data else "{}\n")
    return path


def graph_metadata(bag: str | Path) -> dict[str, Any]:
    """The recording's :data:`GRAPH_KEY` custom_data ({} for bags recorded otherwise)."""
    import yaml

    path = Path(bag)
    meta = path / "metadata.yaml" if path.is_dir() else path.with_name("metadata.yaml")
    if not meta.is_file():
        return {}
    try:
        info = (yaml.safe_load(meta.read_text()) or {}).get("rosbag2_bagfile_information", {})
        text = (info.get("custom_data") or {}).get(GRAPH_KEY)
        return dict(json.loads(text)) if text else {}
    except (OSError, yaml.YAMLError, ValueError, AttributeError, TypeError) as exc:
        raise BagError(f"{meta}: unreadable {GRAPH_KEY}: {exc}") from exc


#: Counters in the nodes' diagnostics that say an arrival order (not the stamps) decided
#: something in the recorded run, so that a replay need not reproduce it exactly.
ORDER_COUNTERS: dict[str, str] = {
    "cmd_late": "a /cmd_vel arrived after its tick was planned (the driver lagged > the lead)",
    "modification_timeouts": "a step modification did not arrive in time (wall timeout)",
    "modifications_late": "a step modification arrived late",
    "stance_from_targets": "ik answered before /walk/footsteps of its tick had arrived",
    "sync_dropped_stale": "a synchronizer dropped stale inputs",
    "sync_dropped_late": "a synchronizer dropped late inputs",
    "sync_dropped_overflow": "a synchronizer dropped inputs (overflow)",
}


def recorded_order_counters(bag: str | Path | LoadedBag) -> dict[str, int]:
    """``{"node.counter": n}`` (n > 0) of :data:`ORDER_COUNTERS` from the recording's last
    diagnostics of every node ({} without ``/diagnostics``)."""
    if not isinstance(bag, LoadedBag):
        available = load_bag(bag, need_rclpy=False, keep_data=False, validate=False).topics
        if "/diagnostics" not in available:
            return {}
        bag = load_bag(bag, ["/diagnostics"], need_rclpy=False)
    if "/diagnostics" not in bag.topics:
        return {}
    last: dict[str, dict[str, str]] = {}
    for m in bag.of_topic("/diagnostics"):
        _note_status(last, bag.deserialize(m))
    return order_counters(last)


def _note_status(last: dict[str, dict[str, str]], msg: Any) -> None:
    """Keep the newest key/values of every node of a DiagnosticArray (rosbags or rclpy)."""
    for status in msg.status:
        last[status.name.split(":")[0].strip()] = {kv.key: kv.value for kv in status.values}


def order_counters(last: Mapping[str, Mapping[str, str]]) -> dict[str, int]:
    """The non-zero :data:`ORDER_COUNTERS` of the nodes' newest diagnostics."""
    out: dict[str, int] = {}
    for node, values in sorted(last.items()):
        for key in ORDER_COUNTERS:
            try:
                n = int(float(values.get(key, "0")))
            except ValueError:
                continue
            if n > 0:
                out[f"{node}.{key}"] = n
    return out


def _order_warnings(bag: str | Path | LoadedBag, counters: dict | None = None) -> list[str]:
    who = "the recording" if counters is None else "the replay"
    found = recorded_order_counters(bag) if counters is None else counters
    return [
        f"{who} has {key} = {n} ({ORDER_COUNTERS[key.split('.', 1)[1]]}): where that "
        "happened the run depended on arrival order, and replays may differ"
        for key, n in found.items()
    ]


# -- comparison -------------------------------------------------------------------------------


@dataclass
class SeriesDiff:
    """Two per-stamp series of named numbers compared (first message per stamp each)."""

    name: str
    matched: int = 0
    unmatched_a: int = 0
    unmatched_b: int = 0
    max_abs_diff: float = 0.0
    worst_field: str = ""
    field_max_abs_diff: dict[str, float] = field(default_factory=dict)
    missing_fields: int = 0
    first_difference: dict[str, Any] = field(default_factory=dict)
    tolerance: float = 0.0

    @property
    def ok(self) -> bool:
        return (
            self.matched > 0
            and self.missing_fields == 0
            and not (self.max_abs_diff > self.tolerance)  # NaN differs
        )

    def to_json(self) -> dict[str, Any]:
        out = asdict(self)
        out["ok"] = self.ok
        fin = lambda x: x if math.isfinite(x) else str(x)  # noqa: E731
        out["max_abs_diff"] = fin(self.max_abs_diff)
        out["field_max_abs_diff"] = {k: fin(v) for k, v in self.field_max_abs_diff.items()}
        return out

    def line(self) -> str:
        first = self.first_difference
        where = (
            f", first difference at t = {first['stamp_ns'] * 1e-9:.2f} s ({first['field']})"
            if first
            else ""
        )
        return (
            f"{self.name}: {self.matched} common stamps, unmatched {self.unmatched_a} recorded "
            f"/ {self.unmatched_b} replayed, max |diff| {self.max_abs_diff:.3g}"
            f"{f' ({self.worst_field})' if self.worst_field else ''}{where}"
        )


def compare_series(
    name: str,
    a: Mapping[int, Mapping[str, float]],
    b: Mapping[int, Mapping[str, float]],
    tolerance: float = 0.0,
    stamps: Iterable[int] | None = None,
) -> SeriesDiff:
    """Field by field over the common stamps (``stamps``: restrict to these)."""
    keys_a, keys_b = set(a), set(b)
    if stamps is not None:
        allowed = set(stamps)
        keys_a &= allowed
        keys_b &= allowed
    common = sorted(keys_a & keys_b)
    out = SeriesDiff(name, len(common), len(keys_a) - len(common), len(keys_b) - len(common))
    out.tolerance = tolerance
    fmax: dict[str, float] = {}
    for s in common:
        fa, fb = a[s], b[s]
        for f in sorted(fa.keys() | fb.keys()):
            if f not in fa or f not in fb:
                out.missing_fields += 1
                continue
            d = abs(fa[f] - fb[f])
            if not (d <= fmax.get(f, -1.0)):  # NaN counts as the largest difference
                fmax[f] = d if not math.isnan(d) else math.inf
            if not (d <= tolerance) and not out.first_difference:
                out.first_difference = {"stamp_ns": s, "field": f, "difference": float(d)}
    out.field_max_abs_diff = dict(sorted(fmax.items()))
    if fmax:
        out.worst_field = max(fmax, key=lambda k: fmax[k])
        out.max_abs_diff = fmax[out.worst_field]
        if out.max_abs_diff == 0.0:
            out.worst_field = ""
    return out


def _first_per_stamp(bag: LoadedBag, topic: str) -> dict[int, Any]:
    out: dict[int, Any] = {}
    for m in bag.of_topic(topic):
        obj = bag.deserialize(m)
        s = stamp_ns(obj)
        if s is not None and s not in out:
            out[s] = obj
    return out


def _joint_positions(msgs: Mapping[int, Any]) -> dict[int, dict[str, float]]:
    return {
        s: dict(zip(m.name, (float(p) for p in m.position), strict=False)) for s, m in msgs.items()
    }


def walk_series(bag: LoadedBag) -> dict[str, dict[int, dict[str, float]]]:
    """CoM (controller state), joint commands and (if recorded) true CoM per stamp."""
    out: dict[str, dict[int, dict[str, float]]] = {}
    if "/walk/controller_state" in bag.topics:
        state = _joint_positions(_first_per_stamp(bag, "/walk/controller_state"))
        out["com"] = {s: {k: v[k] for k in ("com_x", "com_y") if k in v} for s, v in state.items()}
    if "/joint_commands" in bag.topics:
        out["joint_commands"] = _joint_positions(_first_per_stamp(bag, "/joint_commands"))
    if "/sim/ground_truth/com" in bag.topics:
        out["true_com"] = {
            s: {"x": m.point.x, "y": m.point.y, "z": m.point.z}
            for s, m in _first_per_stamp(bag, "/sim/ground_truth/com").items()
        }
    return out


def compare_walk_bags(
    recorded: str | Path | LoadedBag, replayed: str | Path | LoadedBag, tolerance: float = 0.0
) -> dict[str, SeriesDiff]:
    """CoM, joint commands and true CoM of two walk bags by header stamp."""
    topics = ("/walk/controller_state", "/joint_commands", "/sim/ground_truth/com")

    def load(b: str | Path | LoadedBag) -> LoadedBag:
        if isinstance(b, LoadedBag):
            return b
        available = load_bag(b, need_rclpy=False, keep_data=False, validate=False).topics
        return load_bag(b, [t for t in topics if t in available], need_rclpy=False)

    sa, sb = walk_series(load(recorded)), walk_series(load(replayed))
    return {
        name: compare_series(name, sa[name], sb[name], tolerance)
        for name in ("com", "joint_commands", "true_com")
        if name in sa and name in sb
    }


# -- the gated lockstep session ---------------------------------------------------------------


@dataclass
class SessionResult:
    bag: Path
    ticks: int
    wall_time_s: float
    sim_time_s: float
    commands_sent: int
    recorder_overhead_us: float
    messages_recorded: int
    latency: dict[str, float] = field(default_factory=dict)  # the bridge's latency stats

    @property
    def real_time_factor(self) -> float:
        return self.sim_time_s / self.wall_time_s if self.wall_time_s > 0 else math.inf


def _wait(missing: Callable[[], list[str]], timeout: float, what: str) -> None:
    """Poll ``missing()`` (what is not there yet) until it is empty; else a clear error."""
    deadline = time.monotonic() + timeout
    while True:
        left = missing()
        if not left:
            return
        if time.monotonic() > deadline:
            raise BagError(f"timed out after {timeout:.0f} s waiting for {what}: {left}")
        time.sleep(0.05)


def _run_gated_walk(
    commands: Sequence[tuple[int, Any]],
    out_bag: Path,
    *,
    end_ns: int,
    mode: str,
    domain_id: int,
    params: Mapping[str, Mapping[str, Any]],
    logs: Path,
    custom_data: Mapping[str, str] | None = None,
    lead_ns: int = LEAD_TICKS * DT_NS,
    stall_timeout: float = 60.0,
    progress: bool = True,
    record: bool = True,
) -> SessionResult:
    """Run simulator + walk nodes until sim time ``end_ns``; ``commands`` = (stamp, message or
    serialized bytes) in stamp order, each published once ``/clock`` ≥ stamp − lead."""
    from geometry_msgs.msg import TwistStamped
    from rclpy.node import Node
    from rclpy.parameter import Parameter
    from rosgraph_msgs.msg import Clock

    from walk_control.bag.recorder_node import BagRecorder
    from walk_control.bag.writer import BagWriter
    from walk_control.bringup import Graph, default_nodes
    from walk_control.nodes.common import LOCKSTEP_QOS, RELIABLE_QOS

    if out_bag.exists():
        import shutil

        shutil.rmtree(out_bag)
    out_bag.parent.mkdir(parents=True, exist_ok=True)
    bridge_params = {"sim_bridge": dict(params.get("sim_bridge", {}))}
    walk_params = {k: dict(v) for k, v in params.items() if k in WALK_NODES or k == "/**"}
    if "/**" in params:
        bridge_params["/**"] = dict(params["/**"])
    files = [overrides_file(params, logs)] if any(params.values()) else []
    t_wall = time.perf_counter()
    if progress:
        print(f"[replay] starting the graph ({mode}, ROS_DOMAIN_ID={domain_id}) ...", flush=True)
    graphs: list[Graph] = []
    if mode == "processes":
        walk = Graph(
            default_nodes(WALK_NODES),
            mode="processes",
            domain_id=domain_id,
            out_dir=logs,
            params=walk_params,
            params_files=files,
            spin="manual",
        )
        sim = Graph(
            default_nodes(["sim_bridge"]),
            mode="composed",
            domain_id=domain_id,
            params=bridge_params,
            params_files=files,
            spin="manual",
        )
        graphs = [walk, sim]
    elif mode == "composed":
        sim = Graph(
            mode="composed",
            domain_id=domain_id,
            params=_merge(walk_params, bridge_params),
            params_files=files,
            spin="manual",
        )
        graphs = [sim]
    else:
        raise BagError(f"mode {mode!r}: expected 'processes' or 'composed'")
    state = {"clock": -1, "sent": 0}
    driver = recorder = None
    try:
        for g in graphs:
            g.start()
        driver = Node(
            "walk_replay_driver",
            context=sim.context,
            parameter_overrides=[Parameter("use_sim_time", value=True)],
        )
        pub = driver.create_publisher(TwistStamped, "/cmd_vel", RELIABLE_QOS)

        def send_until(ns: int) -> None:
            while state["sent"] < len(commands) and commands[state["sent"]][0] <= ns + lead_ns:
                pub.publish(commands[state["sent"]][1])
                state["sent"] += 1

        def on_clock(msg: Clock) -> None:
            ns = msg.clock.sec * 1_000_000_000 + msg.clock.nanosec
            if ns != state["clock"]:
                state["clock"] = ns
                send_until(ns)

        driver.create_subscription(Clock, "/clock", on_clock, LOCKSTEP_QOS)
        if record:
            writer = BagWriter(out_bag, custom_data=dict(custom_data or {}))
            recorder = BagRecorder(driver, writer)
        sim.add_node(driver)
        bridge = sim.nodes["sim_bridge"]

        def matched() -> list[str]:
            out = []
            if recorder is not None:
                recorder.discover()
                subs = recorder._subs  # the recorder's own subscriptions
                out = [
                    f"recorder: {t}"
                    for t in (*WALK_TOPICS, *SENSOR_TOPICS)
                    if t not in subs or subs[t].get_publisher_count() == 0
                ]
            n_cmd = 1 + (recorder is not None)  # the pattern generator (and the recorder)
            if pub.get_subscription_count() < n_cmd:
                out.append(f"/cmd_vel subscribers: {pub.get_subscription_count()} of {n_cmd}")
            # zmp_controller and ik (and the recorder); one missing would get tick 0 re-published
            n, n_js = bridge.pub_joints.get_subscription_count(), 2 + (recorder is not None)
            if n < n_js:
                out.append(f"/joint_states subscribers: {n} of {n_js}")
            return out

        _wait(matched, 30.0, "the walk nodes and the recorder to match (DDS discovery)")
        time.sleep(0.3)
        send_until(0)  # the commands of the first ticks, before the bridge starts
        time.sleep(0.1)
        t_wall = time.perf_counter()  # the run itself (without the bring-up)
        stalled_since, last = time.perf_counter(), -1
        last_print = 0.0
        while state["clock"] < end_ns:
            sim.spin_once(0.01)
            for g in graphs:
                g.check()
            now = time.perf_counter()
            if state["clock"] != last:
                last, stalled_since = state["clock"], now
            elif now - stalled_since > stall_timeout:
                raise BagError(
                    f"the graph stalled at sim time {last * 1e-9:.2f} s for "
                    f"{stall_timeout:.0f} s (logs in {logs})"
                )
            if progress and now - last_print > 5.0:
                last_print = now
                print(
                    f"[replay] sim {max(last, 0) * 1e-9:6.2f}/{end_ns * 1e-9:.2f} s  "
                    f"wall {now - t_wall:6.1f} s",
                    flush=True,
                )
        t_run = time.perf_counter() - t_wall
        sim_ns = state["clock"]
        latency = dict(bridge.latency_stats())
        t_end = time.perf_counter() + 0.5  # the last tick's outputs reach the recorder
        while time.perf_counter() < t_end:
            sim.spin_once(0.01)
    finally:
        if recorder is not None:
            recorder.stop()
        if driver is not None:
            if sim.executor is not None:
                sim.executor.remove_node(driver)
            driver.destroy_node()
        for g in reversed(graphs):
            g.stop()
    return SessionResult(
        bag=out_bag,
        ticks=max(sim_ns, 0) // DT_NS,
        wall_time_s=t_run,
        sim_time_s=max(sim_ns, 0) * 1e-9,
        commands_sent=state["sent"],
        recorder_overhead_us=recorder.overhead_us if recorder is not None else 0.0,
        messages_recorded=recorder.received if recorder is not None else 0,
        latency=latency,
    )


def _default_params(seed: int, params: Mapping[str, Mapping[str, Any]] | None) -> dict:
    out = _merge(
        {"pattern_generator": {"cmd_vel_stamped": True, "wait_for_commands": True}}, params
    )
    out.setdefault("sim_bridge", {}).setdefault("seed", int(seed))
    return out


def profile_commands(segments: Sequence[Any]) -> list[tuple[int, Any]]:
    """(stamp, TwistStamped) of every tick of a profile (plus the lead), as the live driver."""
    from geometry_msgs.msg import TwistStamped

    from walk_control.tools.walk_report import profile_function

    profile = profile_function(segments)
    duration_ns = round(sum(s.duration for s in segments) * 1e9)
    commands = []
    for k in range(duration_ns // DT_NS + LEAD_TICKS + 1):
        tw = TwistStamped()
        tw.header.stamp.sec, tw.header.stamp.nanosec = divmod(k * DT_NS, 1_000_000_000)
        v = profile(k * DT_NS * 1e-9)
        tw.twist.linear.x, tw.twist.linear.y, tw.twist.angular.z = (float(x) for x in v)
        commands.append((k * DT_NS, tw))
    return commands


def record_walk(
    segments: Sequence[Any],
    out_bag: str | Path,
    *,
    mode: str = "processes",
    seed: int = 0,
    params: Mapping[str, Mapping[str, Any]] | None = None,
    domain_id: int | None = None,
    progress: bool = True,
) -> SessionResult:
    """Record a profile walk (``walk_report.Segment`` list) from tick 0 into ``out_bag``."""
    from walk_control.bringup import default_domain_id

    out_bag = Path(out_bag)
    duration_ns = round(sum(s.duration for s in segments) * 1e9)
    commands = profile_commands(segments)
    all_params = _default_params(seed, params)
    meta = {
        "seed": int(all_params["sim_bridge"]["seed"]),
        "params": all_params,
        "lead_ticks": LEAD_TICKS,
        "mode": mode,
        "segments": [[s.name, s.duration, list(s.command)] for s in segments],
    }
    return _run_gated_walk(
        commands,
        out_bag,
        end_ns=duration_ns,
        mode=mode,
        domain_id=int(default_domain_id() if domain_id is None else domain_id),
        params=all_params,
        logs=out_bag.parent / (out_bag.name + "-logs"),
        custom_data={GRAPH_KEY: json.dumps(meta, sort_keys=True)},
        progress=progress,
    )


@dataclass
class WalkReplay:
    """Result of :func:`replay_walk`."""

    recorded: Path
    replayed: Path
    session: SessionResult
    diffs: dict[str, SeriesDiff]
    seed: int
    params: dict[str, dict[str, Any]]
    tolerance: float
    warnings: list[str] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return all(self.diffs[k].ok for k in ("com", "joint_commands") if k in self.diffs) and (
            "com" in self.diffs and "joint_commands" in self.diffs
        )

    def to_json(self) -> dict[str, Any]:
        return {
            "recorded": str(self.recorded),
            "replayed": str(self.replayed),
            "seed": self.seed,
            "params": self.params,
            "ticks": self.session.ticks,
            "commands_sent": self.session.commands_sent,
            "wall_time_s": round(self.session.wall_time_s, 3),
            "real_time_factor": round(self.session.real_time_factor, 3),
            "tolerance": self.tolerance,
            "warnings": self.warnings,
            "ok": self.ok,
            **{k: v.to_json() for k, v in self.diffs.items()},
        }


def replay_walk(
    bag: str | Path,
    out_dir: str | Path,
    *,
    mode: str = "processes",
    seed: int | None = None,
    params: Mapping[str, Mapping[str, Any]] | None = None,
    domain_id: int | None = None,
    tolerance: float = 0.0,
    lead_ticks: int = LEAD_TICKS,
    progress: bool = True,
) -> WalkReplay:
    """Drive a fresh lockstep graph with the bag's ``/cmd_vel``; record; compare (module doc).

    Seed and parameters: the recording's custom_data (:func:`record_walk`), else ``seed``
    (default 0) and ``pattern_generator.cmd_vel_stamped: true``; ``params`` override them.
    """
    from walk_control.bringup import default_domain_id

    bag = Path(bag)
    meta = graph_metadata(bag)
    recorded = load_bag(bag, ["/cmd_vel"])
    if recorded.topics["/cmd_vel"].msgtype != "geometry_msgs/msg/TwistStamped":
        raise BagError(
            f"{bag}: /cmd_vel is {recorded.topics['/cmd_vel'].msgtype}: a deterministic replay "
            "needs geometry_msgs/msg/TwistStamped (pattern_generator cmd_vel_stamped)"
        )
    commands: dict[int, bytes] = {}
    for m in recorded.of_topic("/cmd_vel"):
        s = stamp_ns(recorded.deserialize(m))
        if s is not None and s not in commands:
            commands[s] = m.data
    if not commands:
        raise BagError(f"{bag}: no /cmd_vel messages to replay")
    ends = load_bag(bag, ["/joint_commands"], need_rclpy=False)
    stamps = [stamp_ns(ends.deserialize(m)) for m in ends.of_topic("/joint_commands")]
    end_ns = max((s for s in stamps if s is not None), default=max(commands) - lead_ticks * DT_NS)
    base = meta.get("params") or {}
    used_seed = int(seed if seed is not None else meta.get("seed", 0))
    all_params = _merge(_default_params(used_seed, base), params)
    if seed is not None:
        all_params["sim_bridge"]["seed"] = used_seed
    out_dir = Path(out_dir)
    session = _run_gated_walk(
        sorted(commands.items()),
        out_dir / "bag",
        end_ns=end_ns,
        mode=mode,
        domain_id=int(default_domain_id() if domain_id is None else domain_id),
        params=all_params,
        logs=out_dir / "logs",
        custom_data={
            GRAPH_KEY: json.dumps(
                {**meta, "seed": used_seed, "params": all_params, "replay_of": str(bag)},
                sort_keys=True,
            )
        },
        lead_ns=lead_ticks * DT_NS,
        progress=progress,
    )
    diffs = compare_walk_bags(bag, session.bag, tolerance)
    return WalkReplay(
        bag,
        session.bag,
        session,
        diffs,
        used_seed,
        all_params,
        tolerance,
        _order_warnings(bag) + _order_warnings(session.bag, recorded_order_counters(session.bag)),
    )


# -- open-loop controller replay --------------------------------------------------------------


@dataclass
class ControllerReplay:
    """Result of :func:`replay_controller`."""

    bag: Path
    ticks_in_bag: int
    ticks_replayed: int
    first_tick_ns: int
    wall_time_s: float
    republished: int
    params: dict[str, dict[str, Any]]
    diff: SeriesDiff
    warnings: list[str] = field(default_factory=list)
    #: arrival-order counters (:data:`ORDER_COUNTERS`) of the recording and ("replay ...")
    #: of the replay's walk nodes
    order_counters: dict[str, int] = field(default_factory=dict)

    @property
    def ok(self) -> bool:
        return self.diff.ok and self.diff.unmatched_a == 0 and self.diff.unmatched_b == 0

    @property
    def real_time_factor(self) -> float:
        return self.ticks_replayed * DT_NS * 1e-9 / self.wall_time_s if self.wall_time_s else 0

    def to_json(self) -> dict[str, Any]:
        d = self.diff.to_json()
        return {
            "bag": str(self.bag),
            "ticks_in_bag": self.ticks_in_bag,
            "ticks_replayed": self.ticks_replayed,
            "first_tick_s": self.first_tick_ns * 1e-9,
            "wall_time_s": round(self.wall_time_s, 3),
            "real_time_factor": round(self.real_time_factor, 3),
            "republished_ticks": self.republished,
            "params": self.params,
            "tolerance": self.diff.tolerance,
            "matched": d["matched"],
            "unmatched_recorded": d["unmatched_a"],
            "unmatched_replayed": d["unmatched_b"],
            "max_abs_diff": d["max_abs_diff"],
            "worst_joint": d["worst_field"],
            "first_difference": d["first_difference"],
            "per_joint_max_abs_diff": d["field_max_abs_diff"],
            "warnings": self.warnings,
            "order_counters": self.order_counters,
            "ok": self.ok,
        }


def _ticks_from_bag(bag: LoadedBag) -> tuple[list[int], dict[str, dict[int, bytes]], list[str]]:
    """Per sensor topic: stamp → serialized bytes (first per stamp); the complete ticks."""
    per: dict[str, dict[int, bytes]] = {t: {} for t in SENSOR_TOPICS}
    store = typestore()
    for topic in SENSOR_TOPICS:
        msgtype = bag.topics[topic].msgtype
        for m in bag.of_topic(topic):
            obj = store.deserialize_cdr(m.data, msgtype)
            s = (
                obj.clock.sec * 1_000_000_000 + obj.clock.nanosec
                if topic == "/clock"
                else stamp_ns(obj)
            )
            if s is not None and s not in per[topic]:
                per[topic][s] = m.data
    warnings: list[str] = []
    clock = sorted(per["/clock"])
    ticks: list[int] = []
    for s in clock:
        missing = [t for t in SENSOR_TOPICS if s not in per[t]]
        if missing:
            warnings.append(
                f"tick t = {s * 1e-9:.2f} s lacks {missing} in the bag: replay stops before it"
            )
            break
        if ticks and s != ticks[-1] + DT_NS:
            warnings.append(f"ticks not contiguous at t = {s * 1e-9:.2f} s: replay stops there")
            break
        ticks.append(s)
    if ticks and ticks[0] != 0:
        warnings.append(
            f"the bag starts at t = {ticks[0] * 1e-9:.2f} s, not at tick 0: the walk nodes "
            "start there with fresh state (the recording's earlier state is unknown), so the "
            "replay is not expected to reproduce it exactly (record with `bag record-walk`)"
        )
    return ticks, per, warnings


def replay_controller(
    bag: str | Path,
    *,
    params: Mapping[str, Mapping[str, Any]] | None = None,
    mode: str = "composed",
    domain_id: int | None = None,
    tolerance: float = 1e-9,
    timeout: float = 10.0,
    republish: float = 0.5,
    lead_ticks: int = LEAD_TICKS,
    logs: str | Path | None = None,
    progress: bool = True,
) -> ControllerReplay:
    """Replay the bag's sensors into the four walk nodes (no simulator), compare commands."""
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from geometry_msgs.msg import TwistStamped
    from rclpy.clock import Clock as RclClock
    from rclpy.clock import ClockType
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node
    from sensor_msgs.msg import JointState

    from walk_control.bringup import Graph, default_domain_id, default_nodes
    from walk_control.nodes.common import LOCKSTEP_QOS, RELIABLE_QOS

    bag = Path(bag)
    meta = graph_metadata(bag)
    loaded = load_bag(bag, [*SENSOR_TOPICS, "/cmd_vel", "/joint_commands"])
    ticks, per, warnings = _ticks_from_bag(loaded)
    recorded_counters = recorded_order_counters(bag)
    warnings += _order_warnings(bag, None)
    if not ticks:
        raise BagError(f"{bag}: no complete tick of {list(SENSOR_TOPICS)} to replay")
    for w in warnings:
        print(f"warning: {w}", flush=True)
    recorded = _joint_positions(_first_per_stamp(loaded, "/joint_commands"))
    if not recorded:
        raise BagError(f"{bag}: no /joint_commands recorded to compare with")
    # the recording stops with the last ticks' commands in flight: replay what has an answer
    ticks = [t for t in ticks if t <= max(recorded)]
    commands: dict[int, bytes] = {}
    for m in loaded.of_topic("/cmd_vel"):
        s = stamp_ns(loaded.deserialize(m))
        if s is not None and s not in commands:
            commands[s] = m.data
    cmd_list = sorted(commands.items())
    base = {k: v for k, v in (meta.get("params") or {}).items() if k != "sim_bridge"}
    all_params = _merge(
        {"pattern_generator": {"cmd_vel_stamped": True, "wait_for_commands": True}}, base, params
    )
    unknown = set(all_params) - set(WALK_NODES) - {"/**"}
    if unknown:
        raise BagError(
            f"parameters for unknown node(s) {sorted(unknown)}; walk nodes: {list(WALK_NODES)}"
        )
    domain = int(default_domain_id() if domain_id is None else domain_id)
    import tempfile

    tmp = tempfile.TemporaryDirectory(prefix="replay-controller-")
    graph = Graph(
        default_nodes(WALK_NODES),
        mode=mode,
        domain_id=domain,
        out_dir=logs,
        params=all_params,
        params_files=[overrides_file(all_params, Path(tmp.name))],
        spin="manual",
    )
    lead_ns = lead_ticks * DT_NS
    st = {"k": 0, "sent_cmd": 0, "published_at": 0.0, "tick_at": 0.0, "republished": 0}
    new: dict[int, dict[str, float]] = {}
    diag: dict[str, dict[str, str]] = {}  # the walk nodes' newest diagnostics in the replay
    error: list[str] = []
    own_context = executor = node = None
    t_wall = 0.0
    if progress:
        print(f"[replay-controller] starting the walk nodes ({mode}, ROS_DOMAIN_ID={domain})")
    with graph:
        if mode == "composed":
            ctx = graph.context
        else:
            own_context = rclpy.Context()
            rclpy.init(context=own_context, domain_id=domain)
            ctx = own_context
        try:
            node = Node("bag_bridge", context=ctx)
            pubs = {
                t: node.create_publisher(rclpy_class(loaded.topics[t].msgtype), t, LOCKSTEP_QOS)
                for t in SENSOR_TOPICS
            }
            cmd_pub = node.create_publisher(TwistStamped, "/cmd_vel", RELIABLE_QOS)

            def publish_tick(republished: bool = False) -> None:
                s = ticks[st["k"]]
                while (
                    st["sent_cmd"] < len(cmd_list) and cmd_list[st["sent_cmd"]][0] <= s + lead_ns
                ):
                    cmd_pub.publish(cmd_list[st["sent_cmd"]][1])
                    st["sent_cmd"] += 1
                for t in SENSOR_TOPICS:
                    pubs[t].publish(per[t][s])
                st["published_at"] = time.monotonic()
                if not republished:
                    st["tick_at"] = st["published_at"]

            def on_command(msg: JointState) -> None:
                s = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
                if s in new:
                    return
                new[s] = dict(zip(msg.name, (float(p) for p in msg.position), strict=False))
                if st["k"] < len(ticks) and s == ticks[st["k"]]:
                    st["k"] += 1
                    if st["k"] < len(ticks):
                        publish_tick()

            def watchdog() -> None:
                if st["k"] >= len(ticks) or error:
                    return
                now = time.monotonic()
                if now - st["tick_at"] > timeout:
                    error.append(
                        f"no /joint_commands stamped {ticks[st['k']] * 1e-9:.2f} s within "
                        f"{timeout:g} s (tick {st['k']} of {len(ticks)}; walk node logs in "
                        f"{graph.out_dir})"
                    )
                elif now - st["published_at"] > republish:
                    st["republished"] += 1
                    publish_tick(republished=True)

            node.create_subscription(JointState, "/joint_commands", on_command, LOCKSTEP_QOS)
            node.create_subscription(
                DiagnosticArray, "/diagnostics", lambda m: _note_status(diag, m), RELIABLE_QOS
            )
            node.create_timer(0.05, watchdog, clock=RclClock(clock_type=ClockType.STEADY_TIME))
            if mode == "composed":
                graph.add_node(node)

                def spin() -> None:
                    graph.spin_once(0.01)

            else:
                executor = SingleThreadedExecutor(context=own_context)
                executor.add_node(node)

                def spin() -> None:
                    executor.spin_once(timeout_sec=0.01)
                    graph.check()

            def ready() -> list[str]:
                out = [
                    f"subscriber of {t}"
                    for t in (*SUBSCRIBED_SENSORS, "/cmd_vel")
                    if (cmd_pub if t == "/cmd_vel" else pubs[t]).get_subscription_count() == 0
                ]
                if node.count_publishers("/joint_commands") == 0:
                    out.append("publisher of /joint_commands")
                return out

            _wait(ready, 30.0, "the walk nodes to subscribe to the bag bridge")
            time.sleep(0.3)
            t_wall = time.perf_counter()
            publish_tick()
            last_print = time.perf_counter()
            while st["k"] < len(ticks) and not error:
                spin()
                if progress and time.perf_counter() - last_print > 5.0:
                    last_print = time.perf_counter()
                    print(
                        f"[replay-controller] tick {st['k']}/{len(ticks)}  wall "
                        f"{last_print - t_wall:6.1f} s",
                        flush=True,
                    )
            t_wall = time.perf_counter() - t_wall
            t_end = time.perf_counter() + 0.3  # in-flight diagnostics
            while time.perf_counter() < t_end and not error:
                spin()
        finally:
            if executor is not None:
                executor.shutdown()
            if node is not None:
                if mode == "composed" and graph.executor is not None:
                    graph.executor.remove_node(node)
                node.destroy_node()
            if own_context is not None:
                rclpy.try_shutdown(context=own_context)
    tmp.cleanup()
    if error:
        raise BagError(error[0])
    replayed = ticks[: st["k"]]
    replay_counters = order_counters(diag)  # as of the nodes' last diagnostics (≤ 1 s old)
    warnings += _order_warnings(bag, replay_counters)
    counters = {**recorded_counters, **{f"replay {k}": v for k, v in replay_counters.items()}}
    diff = compare_series("joint_commands", recorded, new, tolerance, stamps=replayed)
    return ControllerReplay(
        bag,
        len(per["/clock"]),
        len(replayed),
        ticks[0],
        t_wall,
        st["republished"],
        all_params,
        diff,
        warnings,
        counters,
    )
