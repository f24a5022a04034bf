"""Open-loop controller replay: a walk bag's sensors into the four walk nodes, no simulator.

A *bag bridge* in this process publishes the recorded sensors of tick k (``/clock``,
``/joint_states``, ``/imu``, ``/fsr/*``, the recorded bytes) and the bag's ``/cmd_vel`` up to
tick k + lead, and tick k+1 only when ``/joint_commands`` stamped t_k came back (event-driven,
the bridge's lockstep protocol); the new joint commands are compared with the recorded ones.
Same parameters: 0; a changed parameter shows as a difference.
"""

from __future__ import annotations

import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from walk_control.bag.common import BagError, rclpy_class, stamp_ns, typestore
from walk_control.bag.graph_params import (
    SENSOR_TOPICS,
    STAMPED_COMMANDS,
    WALK_NODES,
    graph_metadata,
    merge_params,
    overrides_file,
)
from walk_control.bag.order_counters import (
    note_status,
    order_counters,
    order_warnings,
    recorded_order_counters,
)
from walk_control.bag.reader import LoadedBag, load_bag
from walk_control.bag.series import SeriesDiff, compare_series, first_per_stamp, joint_positions
from walk_control.bag.session import wait_for
from walk_control.driver import CMD_LEAD_TICKS, DT_NS, CommandFeed, GraphObserver

__all__ = ["SUBSCRIBED_SENSORS", "ControllerReplay", "replay_controller", "ticks_from_bag"]

#: Sensor topics the walk nodes subscribe to (the bag bridge waits for their subscribers).
SUBSCRIBED_SENSORS = ("/clock", "/joint_states", "/imu", "/fsr/raw")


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


def ticks_from_bag(bag: LoadedBag) -> tuple[list[int], dict[str, dict[int, bytes]], list[str]]:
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
    lead_ticks: int = CMD_LEAD_TICKS,
    logs: str | Path | None = None,
    progress: bool = True,
) -> ControllerReplay:
    """Replay the bag's sensors into the four walk nodes (no simulator), compare commands."""
    from diagnostic_msgs.msg import DiagnosticArray
    from geometry_msgs.msg import TwistStamped
    from rclpy.clock import Clock as RclClock
    from rclpy.clock import ClockType
    from rclpy.node import Node
    from sensor_msgs.msg import JointState

    from walk_control.bringup import Graph, default_domain_id, default_nodes
    from walk_control.nodes.common import LOCKSTEP_QOS, RELIABLE_QOS

    bag = Path(bag)
    meta = graph_metadata(bag)
    loaded = load_bag(bag, [*SENSOR_TOPICS, "/cmd_vel", "/joint_commands"])
    ticks, per, warnings = ticks_from_bag(loaded)
    recorded_counters = recorded_order_counters(bag)
    warnings += order_warnings(bag, None)
    if not ticks:
        raise BagError(f"{bag}: no complete tick of {list(SENSOR_TOPICS)} to replay")
    for w in warnings:
        print(f"warning: {w}", flush=True)
    recorded = joint_positions(first_per_stamp(loaded, "/joint_commands"))
    if not recorded:
        raise BagError(f"{bag}: no /joint_commands recorded to compare with")
    # the recording stops with the last ticks' commands in flight: replay what has an answer
    ticks = [t for t in ticks if t <= max(recorded)]
    commands: dict[int, bytes] = {}
    for m in loaded.of_topic("/cmd_vel"):
        s = stamp_ns(loaded.deserialize(m))
        if s is not None and s not in commands:
            commands[s] = m.data
    base = {k: v for k, v in (meta.get("params") or {}).items() if k != "sim_bridge"}
    all_params = merge_params(STAMPED_COMMANDS, base, params)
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
    st = {"k": 0, "published_at": 0.0, "tick_at": 0.0, "republished": 0}
    new: dict[int, dict[str, float]] = {}
    diag: dict[str, dict[str, str]] = {}  # the walk nodes' newest diagnostics in the replay
    error: list[str] = []
    t_wall = 0.0
    if progress:
        print(f"[replay-controller] starting the walk nodes ({mode}, ROS_DOMAIN_ID={domain})")
    with graph:
        observer = GraphObserver(graph)
        try:
            node = Node("bag_bridge", context=observer.context)
            pubs = {
                t: node.create_publisher(rclpy_class(loaded.topics[t].msgtype), t, LOCKSTEP_QOS)
                for t in SENSOR_TOPICS
            }
            cmd_pub = node.create_publisher(TwistStamped, "/cmd_vel", RELIABLE_QOS)
            feed = CommandFeed(sorted(commands.items()), lambda _, m: cmd_pub.publish(m), lead_ns)

            def publish_tick(republished: bool = False) -> None:
                s = ticks[st["k"]]
                feed.send_until(s)  # the bag bridge is the clock: commands up to tick + lead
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
                DiagnosticArray, "/diagnostics", lambda m: note_status(diag, m), RELIABLE_QOS
            )
            node.create_timer(0.05, watchdog, clock=RclClock(clock_type=ClockType.STEADY_TIME))
            observer.add(node)

            def ready() -> list[str]:
                out = [
                    f"subscriber of {t}"
                    for t in (*SUBSCRIBED_SENSORS, "/cmd_vel")
                    if (cmd_pub if t == "/cmd_vel" else pubs[t]).get_subscription_count() == 0
                ]
                if node.count_publishers("/joint_commands") == 0:
                    out.append("publisher of /joint_commands")
                return out

            wait_for(ready, 30.0, "the walk nodes to subscribe to the bag bridge")
            time.sleep(0.3)
            t_wall = time.perf_counter()
            publish_tick()
            last_print = time.perf_counter()
            while st["k"] < len(ticks) and not error:
                observer.spin()
                if progress and time.perf_counter() - last_print > 5.0:
                    last_print = time.perf_counter()
                    print(
                        f"[replay-controller] tick {st['k']}/{len(ticks)}  wall "
                        f"{last_print - t_wall:6.1f} s",
                        flush=True,
                    )
            t_wall = time.perf_counter() - t_wall
            if not error:
                observer.spin_for(0.3)  # in-flight diagnostics
        finally:
            observer.close()
    tmp.cleanup()
    if error:
        raise BagError(error[0])
    replayed = ticks[: st["k"]]
    replay_counters = order_counters(diag)  # as of the nodes' last diagnostics (≤ 1 s old)
    warnings += order_warnings(bag, replay_counters)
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
