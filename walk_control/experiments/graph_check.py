"""One run of an experiment again through the node graph: processes, lockstep, disturbances
on the ``/sim/...`` topics; does it give the ROS-free loop's outcome?

The graph is :class:`walk_control.bringup.Graph` with the run's overrides as node
parameters, except the disturbances, which a driver node sends as a user would, before the
first command: the model error (sole thickness), the obstacle and the seed as one
``/sim/reset`` (the world is spawned with them, as the loop's; an obstacle dropped in later
with ``/sim/obstacle`` changes PyBullet's contact bookkeeping and the runs part at 1e-9 m
from the first ticks on), the push as a ``/sim/push`` stamped with its time (the bridge
applies it in the physics step from that time, as the loop's scheduled push; an unstamped
push sent at that tick races the command chain and lands a tick late now and then).
Commands are stamped ``/cmd_vel`` a few ticks ahead (``cmd_vel_stamped``,
``wait_for_commands``: the lockstep run is repeatable). Agreement: the same fall / no fall
within the compared horizon and fall times within :data:`FALL_TIME_TOLERANCE`.
"""

from __future__ import annotations

import itertools
import json
import math
import time
from pathlib import Path
from typing import Any

from walk_control.experiments.overrides import Overrides, build_loop_config, merge
from walk_control.experiments.trial import RunSpec

FALL_TIME_TOLERANCE = 0.1  # [s]
#: [s wall] the bridge's lockstep ``timeout`` in the check (shipped 0.5 s): on a loaded machine
#: a node that answers a tick later than 0.5 s gets the tick re-published, and the run is then
#: no longer the loop's (measured, push --quick, preview, load average 8: 7 re-publications,
#: CoM paths apart from 0.06 s, up to 66 mm, fall 3.85 vs 3.77 s; with 5 s: 1, bit-identical)
#: The pattern generator's wall timeout of its waits (``modification_timeout``, shipped 1 s;
#: with ``wait_for_commands`` also the wait for a tick's command) must outlast that watchdog:
#: in the MPC's checks the driver sent nothing until the bridge re-published tick 0 after its
#: timeout (the pattern generator: /cmd_vel "never seen"; presumably the driver missed the one
#: ``/clock`` 0 on the loaded machine); with 1 s the pattern generator planned tick 0 without
#: a command first ("no command within 1.0 s wall, going on without"), the walk started a
#: tick later than the loop's (START mark 102 instead of 101), the CoM paths parted at tick 5
#: (measured: MPC, 1.5 N s left at 4.09 s: 2.7 mm after 3 s; with 2 x LOCKSTEP_TIMEOUT 0.0 m
#: over 600 ticks through the push, docs/experiments.md)
LOCKSTEP_TIMEOUT = 5.0
#: the node graph's horizon when the loop's run did not fall (the graph runs ~1x real time)
DEFAULT_HORIZON = 20.0
RESET_KEYS = ("left_sole_extra", "right_sole_extra")


def split_disturbances(overrides: Overrides) -> tuple[Overrides, dict[str, Any]]:
    """Node parameters without the disturbances, and the disturbances for the topics."""
    sim = dict(overrides.get("sim_bridge", {}))
    reset = {k: sim.pop(k) for k in RESET_KEYS if k in sim}
    push = {k: sim.pop(k) for k in list(sim) if k.startswith("push.")}
    obstacle = {k: sim.pop(k) for k in list(sim) if k.startswith("obstacle.")}
    params = {n: dict(p) for n, p in overrides.items() if n != "sim_bridge"}
    if sim:
        params["sim_bridge"] = sim
    return params, {"reset": reset, "push": push, "obstacle": obstacle}


def compare_paths(
    loop_trace: dict[str, Any], graph_com: dict[int, tuple[float, float]], dt_ns: int
) -> dict[str, Any]:
    """Largest distance between the true CoM paths of loop and graph (same ticks), and the
    first times it exceeds 1 nm (the runs are no longer bit-identical) and 1 mm."""
    import numpy as np

    t = np.asarray(loop_trace["t"])
    xy = np.column_stack([loop_trace["com_x"], loop_trace["com_y"]])
    d = []
    for ti, p in zip(t, xy, strict=True):
        g = graph_com.get(round(ti * 1e9 / dt_ns) * dt_ns)
        if g is not None:
            d.append((ti, float(np.hypot(p[0] - g[0], p[1] - g[1]))))
    if not d:
        return {"ticks": 0}
    first = next((ti for ti, e in d if e > 1e-3), None)
    differs = next((ti for ti, e in d if e > 1e-9), None)
    return {
        "ticks": len(d),
        "max_m": round(max(e for _, e in d), 6),
        "first_above_1mm_s": None if first is None else round(float(first), 3),
        "first_above_1nm_s": None if differs is None else round(float(differs), 3),
    }


def choose_run(specs: list[RunSpec], records: dict[str, dict[str, Any]], digest: str) -> RunSpec:
    """The first run (arm order, then index) that fell, else the first run."""
    fell = [s for s in specs if (records.get(s.key(digest)) or {}).get("fell")]
    return (fell or specs)[0]


def run_on_graph(
    spec: RunSpec,
    loop_record: dict[str, Any],
    out_dir: Path,
    *,
    loop_trace: dict[str, Any] | None = None,
    horizon_cap: float = DEFAULT_HORIZON,
    domain_id: int | None = None,
    stall_timeout: float = 60.0,
) -> dict[str, Any]:
    """Run ``spec`` on the node graph and compare it with the loop's ``loop_record``.

    Driven as the demo is (:mod:`walk_control.driver`): the commands are a
    :class:`~walk_control.driver.CommandFeed` of the run's constant command, started once the
    bridge has counted the reset and the push."""
    from diagnostic_msgs.msg import DiagnosticArray
    from geometry_msgs.msg import PointStamped, TwistStamped, WrenchStamped
    from rclpy.node import Node
    from rclpy.parameter import Parameter
    from std_msgs.msg import Header, String

    from walk_control.bringup import Graph, default_domain_id
    from walk_control.driver import (
        CommandFeed,
        GraphObserver,
        LockstepDriver,
        drive,
        unmatched,
    )
    from walk_control.nodes.common import LATCHED_QOS, LOCKSTEP_QOS, RELIABLE_QOS
    from walk_control.nodes.wire.stamps import stamp_to_ns

    loop_fell = bool(loop_record.get("fell"))
    loop_t = loop_record.get("fall_time")
    horizon = spec.duration
    if loop_fell and loop_t is not None:
        horizon = min(horizon, loop_t + 1.0)
    else:
        horizon = min(horizon, horizon_cap)
    sim = build_loop_config(spec.overrides).sim
    params, dist = split_disturbances(spec.overrides)
    params = merge(
        {  # unless the run sets its own
            "sim_bridge": {"timeout": LOCKSTEP_TIMEOUT},
            "pattern_generator": {"modification_timeout": 2 * LOCKSTEP_TIMEOUT},
        },
        params,
        {
            "sim_bridge": {"seed": spec.seed, "diagnostics_period": 0.1},
            "pattern_generator": {"cmd_vel_stamped": True, "wait_for_commands": True},
        },
    )
    push = sim.push if dist["push"] and sim.push.time >= 0 else None
    reset = None
    if dist["reset"] or dist["obstacle"]:
        reset = {"seed": spec.seed, **dist["reset"], **dist["obstacle"]}
    domain = int(domain_id if domain_id is not None else default_domain_id())
    dt_ns = round(sim.dt * 1e9)
    state: dict[str, Any] = {
        "phase": "reset",
        "diag": {},
        "controller_diag": {},
        "fell": False,
        "fall_time": math.nan,
    }
    com: dict[int, tuple[float, float]] = {}

    def commands() -> Any:  # the run's constant command, stamped for every tick from 0
        for k in itertools.count():
            tw = TwistStamped()
            tw.header.stamp.sec, tw.header.stamp.nanosec = divmod(k * dt_ns, 10**9)
            tw.twist.linear.x, tw.twist.linear.y, tw.twist.angular.z = (
                float(v) for v in spec.speed
            )
            yield k * dt_ns, tw

    def push_msg(p: Any) -> WrenchStamped:
        w = WrenchStamped()
        w.header.stamp.sec, w.header.stamp.nanosec = divmod(round(p.time * 1e9), 10**9)
        d = [float(v) for v in p.direction]
        norm = math.sqrt(sum(v * v for v in d))
        f = [p.impulse * v / norm for v in d]
        w.wrench.force.x, w.wrench.force.y, w.wrench.force.z = f
        w.wrench.torque.x, w.wrench.torque.y, w.wrench.torque.z = (float(v) for v in p.point)
        return w

    def count(name: str) -> int:
        return int(state["diag"].get(name, "0"))

    t_wall = time.perf_counter()
    graph = Graph(mode="processes", domain_id=domain, out_dir=out_dir / "logs", params=params)
    with graph:
        observer = GraphObserver(graph)
        node = Node(
            "experiment_driver",
            context=observer.context,
            parameter_overrides=[Parameter("use_sim_time", value=True)],
        )
        observer.add(node)
        pub_cmd = node.create_publisher(TwistStamped, "/cmd_vel", RELIABLE_QOS)
        pub_push = node.create_publisher(WrenchStamped, "/sim/push", RELIABLE_QOS)
        pub_reset = node.create_publisher(String, "/sim/reset", RELIABLE_QOS)
        driver = LockstepDriver(node)  # its feed is set once the disturbances are in place
        feed = CommandFeed(commands(), lambda _ns, msg: pub_cmd.publish(msg))

        def on_com(msg: PointStamped) -> None:
            com[stamp_to_ns(msg.header.stamp)] = (msg.point.x, msg.point.y)

        def on_fall(msg: Header) -> None:
            state["fell"] = True
            state["fall_time"] = stamp_to_ns(msg.stamp) * 1e-9

        def on_diag(msg: DiagnosticArray) -> None:
            for st in msg.status:
                if st.name == "sim_bridge":
                    state["diag"] = {kv.key: kv.value for kv in st.values}

        def on_walk_diag(msg: DiagnosticArray) -> None:
            for st in msg.status:  # which controller ran: the MPC reports its QP counters
                if st.name == "zmp_controller":
                    state["controller_diag"] = {
                        kv.key: kv.value for kv in st.values if kv.key.startswith("mpc_")
                    }

        node.create_subscription(Header, "/sim/fall", on_fall, LATCHED_QOS)
        # the bridge runs: its latched epoch (a tick-0 /clock published before this node's
        # subscription matched is gone until the bridge re-publishes it, seconds later)
        node.create_subscription(
            Header, "/sim/epoch", lambda _m: state.update(bridge_up=True), LATCHED_QOS
        )
        com_sub = node.create_subscription(
            PointStamped, "/sim/ground_truth/com", on_com, LOCKSTEP_QOS
        )
        node.create_subscription(DiagnosticArray, "/sim/diagnostics", on_diag, RELIABLE_QOS)
        node.create_subscription(DiagnosticArray, "/diagnostics", on_walk_diag, RELIABLE_QOS)

        def every(_now: float) -> None:
            """Before the first command: the reset, then the push, each once the bridge runs
            (and counted the one before); then the commands."""
            ph = state["phase"]
            matched = not unmatched([pub_reset, pub_push, pub_cmd], [com_sub])
            if ph == "reset" and (driver.now_ns >= 0 or state.get("bridge_up")) and matched:
                if reset is not None:
                    pub_reset.publish(String(data=json.dumps(reset)))
                state["phase"] = ph = "wait_reset"
            if ph == "wait_reset" and (reset is None or count("resets") >= 1):
                if push is not None:
                    pub_push.publish(push_msg(push))
                state["phase"] = ph = "wait_push"
            if ph == "wait_push" and (push is None or count("pushes") >= 1):
                state["phase"] = "run"
                driver.feed = feed
                feed.send_until(0)  # the clock waits at 0 for the first command

        end_ns = round(horizon * 1e9)
        try:
            drive(
                observer.spin,
                lambda: driver.now_ns,
                lambda: state["fell"] or driver.now_ns >= end_ns,
                stall_timeout=stall_timeout,
                where=f"node logs in {out_dir / 'logs'}",
                every=every,
            )
            # another graph in the same ROS domain (another user's) would have fed this run
            # its ticks: the comparison would be meaningless
            clocks = node.count_publishers("/clock")
            if clocks != 1:
                raise RuntimeError(
                    f"{clocks} publishers of /clock in ROS domain {domain}: another graph runs "
                    "in this domain; set ROS_DOMAIN_ID to a free one"
                )
        finally:
            reached_ns = driver.now_ns
            driver.close()
            observer.close()
    graph_t = state["fall_time"] if state["fell"] else None
    deviation = compare_paths(loop_trace, com, dt_ns) if loop_trace is not None else None
    loop_fell_h = loop_fell and loop_t is not None and loop_t <= horizon + 1e-9
    agree = state["fell"] == loop_fell_h
    diff = None
    if state["fell"] and loop_fell_h:
        diff = round(abs(graph_t - loop_t), 4)
        agree = agree and diff <= FALL_TIME_TOLERANCE
    return {
        "run": f"{spec.arm} #{spec.index} (seed {spec.seed})",
        "key": None,
        "horizon_s": round(horizon, 3),
        "loop": {"fell": loop_fell_h, "fall_time": loop_t if loop_fell_h else None},
        "graph": {
            "fell": state["fell"],
            "fall_time": graph_t,
            "reached_s": round(max(reached_ns, 0) * 1e-9, 3),
            "wall_s": round(time.perf_counter() - t_wall, 1),
            "pushes": count("pushes"),
            "resets": count("resets"),
            "timeouts": count("timeouts"),
            "mpc": state["controller_diag"],  # the zmp_controller's mpc_* counters, if any
        },
        "fall_time_diff_s": diff,
        "com_deviation": deviation,
        "tolerance_s": FALL_TIME_TOLERANCE,
        "agree": bool(agree),
        "disturbances_on_topics": {
            "/sim/reset": sorted(reset or {}),
            "/sim/push": push is not None,
        },
    }
