"""The demo through the node graph: bridge + four walk nodes, driven only via ``/cmd_vel``.

The demo process owns one observer node (``demo_driver``, sim time): its
:class:`~walk_control.driver.LockstepDriver` publishes the scripted profile on ``/cmd_vel``
as ``TwistStamped`` stamped with the tick it is for, a few ticks ahead (the pattern generator
runs with ``cmd_vel_stamped`` and applies each command at its stamp, so the lockstep run is
repeatable whatever the arrival order), records every topic into a
rosbag2 bag with the project's :class:`~walk_control.bag.recorder_node.BagRecorder`, and
collects what the report needs from the topics (ground truth, controller state, foot
targets, footsteps, diagnostics).
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from walk_control.driver import (
    CommandFeed,
    GraphObserver,
    LockstepDriver,
    drive,
    profile_commands,
    unmatched,
)
from walk_control.tools.walk_report import Segment, build_report, plot_walk, write_report


def _yaw_tilt(q: Any) -> tuple[float, float]:
    """Yaw [rad] and tilt from vertical [deg] of a ``geometry_msgs/Quaternion``."""
    from walk_control.nodes.wire.footsteps import quaternion_msg_yaw as quaternion_yaw

    r22 = 1 - 2 * (q.x * q.x + q.y * q.y)
    return quaternion_yaw(q), math.degrees(math.acos(max(-1.0, min(1.0, r22))))


class DemoCollector:
    """Per-stamp records from the topics (keyed by header stamp in ns)."""

    def __init__(self) -> None:
        self.truth: dict[int, tuple] = {}
        self.com_true: dict[int, tuple] = {}
        self.ctrl: dict[int, dict[str, float]] = {}
        self.ref: dict[int, tuple[float, float]] = {}
        self.feet: dict[int, tuple] = {}
        self.footsteps: dict[tuple[str, int], tuple[float, float, float]] = {}
        self.cmd: dict[int, tuple[float, float, float]] = {}
        self.diagnostics: dict[str, dict[str, str]] = {}
        self.fell = False
        self.fall_time = math.nan

    def arrays(self) -> dict[str, np.ndarray]:
        stamps = sorted(set(self.truth) & set(self.ctrl) & set(self.ref) & set(self.feet))
        if not stamps:
            return {}
        nan2 = (math.nan, math.nan)

        def get(c: dict[str, float], *names: str) -> tuple[float, ...]:
            return tuple(c.get(n, math.nan) for n in names)

        t = np.array([s * 1e-9 for s in stamps])
        d: dict[str, np.ndarray] = {"t": t}
        d["torso_true"] = np.array([self.truth[s][0] for s in stamps])
        d["yaw_true"] = np.array([self.truth[s][1] for s in stamps])
        d["tilt"] = np.array([self.truth[s][2] for s in stamps])
        d["com_true"] = np.array([self.com_true.get(s, (math.nan,) * 3) for s in stamps])
        d["com_model"] = np.array([get(self.ctrl[s], "com_x", "com_y") for s in stamps])
        d["zmp_model"] = np.array([get(self.ctrl[s], "zmp_x", "zmp_y") for s in stamps])
        d["zmp_measured"] = np.array(
            [get(self.ctrl[s], "meas_zmp_x", "meas_zmp_y") for s in stamps]
        )
        d["zmp_ref"] = np.array([self.ref.get(s, nan2) for s in stamps])
        d["left"] = np.array([self.feet[s][0] for s in stamps])
        d["right"] = np.array([self.feet[s][1] for s in stamps])
        d["cmd"] = np.array([self.cmd.get(s, (0.0, 0.0, 0.0)) for s in stamps])
        return d

    def landed_footsteps(self) -> list[tuple[str, float, float, float]]:
        return [(side, *pose) for (side, _), pose in sorted(self.footsteps.items())]


def _make_driver(
    segments: Sequence[Segment], collector: DemoCollector, context: Any
) -> tuple[LockstepDriver, tuple[list[Any], list[Any]]]:
    """The ``demo_driver`` node: the profile on ``/cmd_vel`` from the first tick on, plus the
    collector's subscriptions; returns the driver (held) and the endpoints that must be
    matched before it commands: ``/cmd_vel`` and the per-tick subscriptions."""
    from diagnostic_msgs.msg import DiagnosticArray
    from geometry_msgs.msg import PointStamped, PoseArray, TwistStamped
    from nav_msgs.msg import Odometry
    from nav_msgs.msg import Path as PathMsg
    from rclpy.node import Node
    from rclpy.parameter import Parameter
    from sensor_msgs.msg import JointState, PointCloud2
    from std_msgs.msg import Header

    from walk_control.nodes.common import LATCHED_QOS, LOCKSTEP_QOS, RELIABLE_QOS
    from walk_control.nodes.lean import ClockGuard
    from walk_control.nodes.wire.footsteps import quaternion_msg_yaw as quaternion_yaw
    from walk_control.nodes.wire.stamps import stamp_to_ns

    node = Node(
        "demo_driver",
        parameter_overrides=[Parameter("use_sim_time", value=True)],
        context=context,
    )
    ClockGuard(node)  # a negative or forged /clock must not reach its TimeSource
    pub = node.create_publisher(TwistStamped, "/cmd_vel", RELIABLE_QOS)
    c = collector

    def send(stamp: int, tw: TwistStamped) -> None:
        pub.publish(tw)
        c.cmd[stamp] = (tw.twist.linear.x, tw.twist.linear.y, tw.twist.angular.z)

    # the first tick: everything up to the lead at once
    feed = CommandFeed(profile_commands(segments, endless=True), send, start_at_first_tick=True)
    # held until the collector's subscriptions are matched (run_profile_on_graph releases it)
    driver = LockstepDriver(node, feed, hold=True)

    def on_truth(msg: Odometry) -> None:
        p = msg.pose.pose.position
        yaw, tilt = _yaw_tilt(msg.pose.pose.orientation)
        c.truth[stamp_to_ns(msg.header.stamp)] = ((p.x, p.y, p.z), yaw, tilt)

    def on_com(msg: PointStamped) -> None:
        c.com_true[stamp_to_ns(msg.header.stamp)] = (msg.point.x, msg.point.y, msg.point.z)

    def on_ctrl(msg: JointState) -> None:
        c.ctrl[stamp_to_ns(msg.header.stamp)] = dict(zip(msg.name, msg.position, strict=False))

    def on_ref(msg: PointCloud2) -> None:
        if msg.width >= 1 and msg.point_step >= 16 and len(msg.data) >= 16:
            x, y = np.frombuffer(bytes(msg.data[:16]), dtype="<f8")
            c.ref[stamp_to_ns(msg.header.stamp)] = (float(x), float(y))

    def on_feet(msg: PoseArray) -> None:
        if len(msg.poses) >= 2:
            lf, rf = msg.poses[0], msg.poses[1]
            c.feet[stamp_to_ns(msg.header.stamp)] = (
                (lf.position.x, lf.position.y, lf.position.z, _yaw_tilt(lf.orientation)[0]),
                (rf.position.x, rf.position.y, rf.position.z, _yaw_tilt(rf.orientation)[0]),
            )

    def on_steps(msg: PathMsg) -> None:
        for ps in msg.poses:
            if ps.header.frame_id not in ("l_sole", "r_sole"):
                continue  # phase marks (stand/start)
            c.footsteps[(ps.header.frame_id, stamp_to_ns(ps.header.stamp))] = (
                ps.pose.position.x,
                ps.pose.position.y,
                quaternion_yaw(ps.pose.orientation),
            )

    def on_fall(msg: Header) -> None:
        c.fell = True
        c.fall_time = msg.stamp.sec + msg.stamp.nanosec * 1e-9

    def on_diag(msg: DiagnosticArray) -> None:
        for st in msg.status:
            c.diagnostics[st.name] = {kv.key: kv.value for kv in st.values}

    per_tick = [  # the report's data: their publishers must be matched before tick 0
        (Odometry, "/sim/ground_truth/odom", on_truth),
        (PointStamped, "/sim/ground_truth/com", on_com),
        (JointState, "/walk/controller_state", on_ctrl),
        (PointCloud2, "/walk/zmp_reference", on_ref),
        (PoseArray, "/walk/foot_targets", on_feet),
        (PathMsg, "/walk/footsteps", on_steps),
    ]
    collected = [driver.subscription]
    collected += [node.create_subscription(*args, LOCKSTEP_QOS) for args in per_tick]
    node.create_subscription(Header, "/sim/fall", on_fall, LATCHED_QOS)
    node.create_subscription(DiagnosticArray, "/diagnostics", on_diag, RELIABLE_QOS)
    node.create_subscription(DiagnosticArray, "/sim/diagnostics", on_diag, RELIABLE_QOS)
    return driver, ([pub], collected)


def _diag_ms(diag: dict[str, dict[str, str]]) -> tuple[dict[str, dict], dict]:
    """``node_compute_ms`` and ``latency_ms`` from the last diagnostics of every node."""
    compute: dict[str, dict] = {}
    latency: dict = {}
    for name, kv in diag.items():
        short = name.split(":")[0].strip().lstrip("/")
        if "compute_median_ms" in kv:
            compute[short] = {
                "median": float(kv["compute_median_ms"]),
                "p99": float(kv.get("compute_p99_ms", "nan")),
                "n": int(float(kv.get("compute_n", "0"))),
            }
        if "latency_median_ms" in kv:
            latency = {
                "median": float(kv["latency_median_ms"]),
                "p99": float(kv.get("latency_p99_ms", "nan")),
                "n": int(float(kv.get("latency_n", "0"))),
            }
    return compute, latency


def _release_when_matched(
    driver: LockstepDriver,
    endpoints: tuple[list[Any], list[Any]],
    observer: GraphObserver,
    wait: float,
) -> None:
    """Spin until the driver's ``/cmd_vel`` reaches the pattern generator and each of its
    per-tick subscriptions has its publisher (``endpoints``), then let it command: the graph
    waits at tick 0 for that, so no tick's message is lost. Past ``wait`` [s wall] it
    commands anyway (a graph without some publisher: say so)."""
    t_end = time.perf_counter() + wait
    while unmatched(*endpoints) and time.perf_counter() < t_end:
        observer.spin()
    missing = unmatched(*endpoints)
    if missing:
        print(f"[walk] no peer after {wait:.0f} s for {missing}: driving anyway", flush=True)
    driver.release()


@dataclass
class GraphRun:
    """What one profile run through the graph produced."""

    collector: DemoCollector
    report: dict[str, Any]
    data: dict[str, np.ndarray]
    out_dir: Path
    exits: dict[str, Any]


def run_profile_on_graph(
    segments: Sequence[Segment],
    out: Path,
    *,
    mode: str = "processes",
    seed: int = 0,
    bag: bool = True,
    gif: bool = False,
    domain_id: int | None = None,
    params: dict[str, dict[str, Any]] | None = None,
    stop_on_fall: bool = True,
    progress: bool = True,
    stall_timeout: float = 60.0,
    extra_nodes: Any = None,
) -> GraphRun:
    """Start the graph, drive ``segments`` on ``/cmd_vel``, collect, stop; build the report."""
    from walk_control.bag.recorder_node import BagRecorder
    from walk_control.bringup import Graph, default_domain_id
    from walk_control.tools.demo import _max_acc, planner_timing

    out.mkdir(parents=True, exist_ok=True)
    bag_dir = out / "bag"
    if bag_dir.exists():
        import shutil

        shutil.rmtree(bag_dir)
    duration = sum(s.duration for s in segments)
    n_ticks = round(duration / 0.01)
    domain = int(domain_id if domain_id is not None else default_domain_id())
    gif_path = str((out / "walk.gif").resolve()) if gif else ""
    node_params: dict[str, dict[str, Any]] = {k: dict(v) for k, v in (params or {}).items()}
    node_params.setdefault("sim_bridge", {}).update({"seed": seed, "record_gif": gif_path})
    if gif:
        node_params["sim_bridge"].setdefault("record_every", 10)  # 10 frames per sim second
    # the command stream is part of the lockstep: repeatable under any machine load
    pg = node_params.setdefault("pattern_generator", {})
    pg.setdefault("cmd_vel_stamped", True)
    pg.setdefault("wait_for_commands", True)
    collector = DemoCollector()
    t_wall = time.perf_counter()
    if progress:
        print(f"[walk] starting the graph ({mode}, ROS_DOMAIN_ID={domain}) ...", flush=True)
    graph = Graph(
        mode=mode,
        domain_id=domain,
        out_dir=out / "logs",
        params=node_params,
        spin="manual",
        stop_timeout=120.0 if gif else 10.0,  # the bridge writes the GIF when it stops
    )
    with graph:
        observer = GraphObserver(graph)
        driver, endpoints = _make_driver(segments, collector, observer.context)
        observer.add(driver.node)
        for extra in extra_nodes(observer.context, graph) if extra_nodes is not None else ():
            observer.add(extra)  # e.g. the fuzz test's publisher of malformed messages
        recorder = BagRecorder(driver.node, bag_dir) if bag else None
        interactive = sys.stdout.isatty()
        end_ns = round(duration * 1e9)
        last_print = [0.0]

        def show(now: float) -> None:
            if progress and now - last_print[0] > (0.5 if interactive else 5.0):
                last_print[0] = now
                k = max(driver.now_ns, 0) / 1e7
                line = (
                    f"[walk] sim {k * 0.01:6.2f}/{duration:.0f} s "
                    f"({100 * k / n_ticks:5.1f} %)  wall {now - t_wall:6.1f} s"
                )
                print(
                    ("\r" + line) if interactive else line,
                    end="" if interactive else "\n",
                    flush=True,
                )

        try:
            _release_when_matched(driver, endpoints, observer, stall_timeout)
            drive(
                observer.spin,
                lambda: driver.now_ns,
                lambda: driver.now_ns >= end_ns or (collector.fell and stop_on_fall),
                stall_timeout=stall_timeout,
                where=f"node logs in {out / 'logs'}",
                every=show,
            )
            observer.spin_for(1.5)  # let the last diagnostics arrive
        finally:
            if recorder is not None:
                recorder.stop()
            observer.close()
    if progress:
        print(flush=True)
    data = collector.arrays()
    if not data:
        raise RuntimeError(f"no data collected: the graph did not run (logs in {out / 'logs'})")
    compute, latency = _diag_ms(collector.diagnostics)
    report = build_report(
        data,
        segments,
        fell=collector.fell,
        fall_time=collector.fall_time,
        max_acc=_max_acc(),
        **planner_timing(),
        node_compute_s={},
        latency_s=[],
        extra={
            "backend": "graph",
            "mode": mode,
            "seed": seed,
            "wall_time_s": time.perf_counter() - t_wall,
            "bag": str(bag_dir) if bag else None,
            # named only if the bridge wrote it (the file appears complete or not at all)
            "gif": gif_path if gif_path and Path(gif_path).is_file() else None,
        },
    )
    report["node_compute_ms"] = compute
    report["latency_ms"] = latency
    return GraphRun(collector, report, data, out, dict(graph.exits))


def run_graph_backend(args: argparse.Namespace, segments: Sequence[Segment]) -> int:
    from walk_control.tools.demo import _print_summary

    params = {"zmp_controller": {"controller": args.controller}}
    run = run_profile_on_graph(
        segments,
        args.out,
        mode=args.mode,
        seed=args.seed,
        bag=True,
        gif=not args.no_gif,
        params=params,
    )
    write_report(run.report, args.out / "report.json")
    plot_walk(run.data, args.out, footsteps=run.collector.landed_footsteps())
    _print_summary(run.report, args.out)
    return 1 if run.report["fell"] else 0
