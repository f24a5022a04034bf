"""The gated lockstep session: simulator and walk nodes run from tick 0, every tick recorded.

Gated bring-up: the walk nodes start first, then (in this process) the driver, the recorder
and the bridge, which does not tick before the recorder and the first commands are matched;
so the bag holds tick 0 and no command can arrive late. In ``processes`` mode the four walk
nodes are processes and the bridge runs in this process; ``composed``: everything here.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from walk_control.bag.common import BagError
from walk_control.bag.graph_params import SENSOR_TOPICS, WALK_NODES, merge_params, overrides_file
from walk_control.driver import (
    CMD_LEAD_TICKS,
    DT_NS,
    CommandFeed,
    GraphObserver,
    GraphStalledError,
    LockstepDriver,
    drive,
)

__all__ = ["WALK_TOPICS", "SessionResult", "run_gated_walk", "wait_for"]

#: Walk-node topics the recorder must have matched before the first tick.
WALK_TOPICS = (
    "/joint_commands",
    "/walk/controller_state",
    "/walk/foot_targets",
    "/walk/footsteps",
    "/walk/zmp_reference",
    "/walk/step_modification",
)


@dataclass
class SessionResult:
    """What one gated walk session did (:func:`run_gated_walk`)."""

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


def wait_for(missing: Callable[[], list[str]], timeout: float, what: str) -> None:
    """Poll ``missing()`` (what is not there yet) until it is empty; else a clear error."""
    deadline = time.monotonic() + timeout
    while True:
        left = missing()
        if not left:
            return
        if time.monotonic() > deadline:
            raise BagError(f"timed out after {timeout:.0f} s waiting for {what}: {left}")
        time.sleep(0.05)


def run_gated_walk(
    commands: Iterable[tuple[int, Any]],
    out_bag: Path,
    *,
    end_ns: int,
    mode: str,
    domain_id: int,
    params: Mapping[str, Mapping[str, Any]],
    logs: Path,
    custom_data: Mapping[str, str] | None = None,
    lead_ns: int = CMD_LEAD_TICKS * DT_NS,
    stall_timeout: float = 60.0,
    progress: bool = True,
    record: bool = True,
    listeners: int = 0,
) -> SessionResult:
    """Run simulator + walk nodes until sim time ``end_ns``; ``commands`` = (stamp, message or
    serialized bytes) in stamp order, each published once ``/clock`` ≥ stamp − lead (the
    :class:`~walk_control.driver.LockstepDriver`), the first ones before the bridge starts.
    ``listeners``: further ``/joint_states`` subscribers (e.g. a viewer started beside the run)
    to match before tick 0, so that they see the run from its start."""
    from geometry_msgs.msg import TwistStamped
    from rclpy.node import Node
    from rclpy.parameter import Parameter

    from walk_control.bag.recorder_node import BagRecorder
    from walk_control.bag.writer import BagWriter
    from walk_control.bringup import Graph, default_nodes
    from walk_control.nodes.common import RELIABLE_QOS

    if out_bag.exists():
        import shutil

        shutil.rmtree(out_bag)
    out_bag.parent.mkdir(parents=True, exist_ok=True)
    bridge_params = {"sim_bridge": dict(params.get("sim_bridge", {}))}
    node_params = {k: dict(v) for k, v in params.items() if k in WALK_NODES or k == "/**"}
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
            params=node_params,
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
            params=merge_params(node_params, bridge_params),
            params_files=files,
            spin="manual",
        )
        graphs = [sim]
    else:
        raise BagError(f"mode {mode!r}: expected 'processes' or 'composed'")
    observer = driver = recorder = None
    try:
        for g in graphs:
            g.start()
        observer = GraphObserver(sim, also_check=[g for g in graphs if g is not sim])
        node = Node(
            "walk_replay_driver",
            context=observer.context,
            parameter_overrides=[Parameter("use_sim_time", value=True)],
        )
        pub = node.create_publisher(TwistStamped, "/cmd_vel", RELIABLE_QOS)
        feed = CommandFeed(commands, lambda _, m: pub.publish(m), lead_ns)
        driver = LockstepDriver(node, feed)
        if record:
            writer = BagWriter(out_bag, custom_data=dict(custom_data or {}))
            recorder = BagRecorder(node, writer)
        observer.add(node)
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
            n = bridge.pub_joints.get_subscription_count()
            n_js = 2 + (recorder is not None) + listeners
            if n < n_js:
                out.append(f"/joint_states subscribers: {n} of {n_js}")
            return out

        wait_for(matched, 30.0, "the walk nodes and the recorder to match (DDS discovery)")
        time.sleep(0.3)
        feed.send_until(0)  # the commands of the first ticks, before the bridge starts
        time.sleep(0.1)
        t_wall = time.perf_counter()  # the run itself (without the bring-up)
        last_print = [0.0]

        def show(now: float) -> None:
            if progress and now - last_print[0] > 5.0:
                last_print[0] = now
                print(
                    f"[replay] sim {max(driver.now_ns, 0) * 1e-9:6.2f}/{end_ns * 1e-9:.2f} s  "
                    f"wall {now - t_wall:6.1f} s",
                    flush=True,
                )

        try:
            drive(
                observer.spin,
                lambda: driver.now_ns,
                lambda: driver.now_ns >= end_ns,
                stall_timeout=stall_timeout,
                where=f"logs in {logs}",
                every=show,
            )
        except GraphStalledError as exc:
            raise BagError(str(exc)) from exc
        t_run = time.perf_counter() - t_wall
        sim_ns = driver.now_ns
        latency = dict(bridge.latency_stats())
        observer.spin_for(0.5)  # the last tick's outputs reach the recorder
    finally:
        if recorder is not None:
            recorder.stop()
        if observer is not None:
            observer.close()
        for g in reversed(graphs):
            g.stop()
    return SessionResult(
        bag=out_bag,
        ticks=max(sim_ns, 0) // DT_NS,
        wall_time_s=t_run,
        sim_time_s=max(sim_ns, 0) * 1e-9,
        commands_sent=feed.sent,
        recorder_overhead_us=recorder.overhead_us if recorder is not None else 0.0,
        messages_recorded=recorder.received if recorder is not None else 0,
        latency=latency,
    )
