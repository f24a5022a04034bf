"""``nao-walk bench sim``: lockstep speed of the simulated Nao as a real-time factor.

A trivial controller (hold the initial walking pose) drives :class:`sim_bridge.world.NaoWorld`
for ``--seconds`` of simulated time; with ``--ros`` also through the ``sim_bridge`` node and an
in-process commander (one SingleThreadedExecutor). Prints numbers; never fails on a target.
"""

from __future__ import annotations

import argparse
import time


def _world_rtf(seconds: float, fast: bool = False) -> dict[str, float]:
    import dataclasses

    from sim_bridge.params import load_sim_params
    from sim_bridge.world import NaoWorld
    from walk_control.core.walking_pose import initial_walking_pose

    prm = load_sim_params()
    if fast:  # the cheaper physics: 3 sub-steps (300 Hz), 10 solver iterations
        prm = dataclasses.replace(
            prm, substeps=3, contact=dataclasses.replace(prm.contact, solver_iterations=10)
        )
    pose = dict(initial_walking_pose(prm.com_height))
    world = NaoWorld(prm)
    t0 = time.perf_counter()
    world.reset()
    t_reset = time.perf_counter() - t0
    n = round(seconds / prm.dt)
    t0 = time.perf_counter()
    for _ in range(n):
        world.step(pose)
    wall = time.perf_counter() - t0
    mass = world.total_mass
    world.close()
    return {
        "ticks": n,
        "wall_s": wall,
        "rtf": n * prm.dt / wall,
        "ms_per_tick": 1000 * wall / n,
        "reset_s": t_reset,
        "substeps": prm.substeps,
        "mass_kg": mass,
    }


def _ros_rtf(seconds: float) -> dict[str, float]:
    import os

    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node
    from sensor_msgs.msg import JointState

    from sim_bridge.node import SimBridgeNode
    from walk_control.core.walking_pose import initial_walking_pose
    from walk_control.nodes.common import LOCKSTEP_QOS

    pose = dict(initial_walking_pose())
    rclpy.init(args=[])
    ex = SingleThreadedExecutor()
    bridge = SimBridgeNode()
    cmd = Node("bench_commander")
    pub = cmd.create_publisher(JointState, "/joint_commands", LOCKSTEP_QOS)
    names, values = list(pose), list(pose.values())
    cmd.create_subscription(
        JointState,
        "/joint_states",
        lambda m: pub.publish(JointState(header=m.header, name=names, position=values)),
        LOCKSTEP_QOS,
    )
    ex.add_node(bridge)
    ex.add_node(cmd)
    n = round(seconds / bridge.sim_params.dt)
    try:
        while bridge.obs.tick < 1:
            ex.spin_once(timeout_sec=0.1)
        t0 = time.perf_counter()
        start = bridge.obs.tick
        while bridge.obs.tick < start + n:
            ex.spin_once(timeout_sec=0.1)
        wall = time.perf_counter() - t0
    finally:
        ex.remove_node(bridge)
        ex.remove_node(cmd)
        bridge.destroy_node()
        cmd.destroy_node()
        ex.shutdown(timeout_sec=1.0)
        rclpy.try_shutdown()
    return {"ticks": n, "wall_s": wall, "rtf": n * 0.01 / wall, "ms_per_tick": 1000 * wall / n}


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(
        prog="nao-walk bench sim", description=__doc__.splitlines()[0]
    )
    parser.add_argument("--seconds", type=float, default=10.0, help="simulated seconds [10]")
    parser.add_argument("--ros", action="store_true", help="also through the sim_bridge node")
    parser.add_argument(
        "--fast", action="store_true", help="also the cheaper physics (3 sub-steps, 10 iterations)"
    )
    args = parser.parse_args(argv)
    for fast in (False, True) if args.fast else (False,):
        w = _world_rtf(args.seconds, fast)
        label = "fast physics" if fast else "config/sim.yaml"
        print(
            f"sim world lockstep ({label}): {w['ticks']} ticks ({w['substeps']} sub-steps each)"
            f" in {w['wall_s']:.2f} s: {w['ms_per_tick']:.2f} ms/tick, real-time factor "
            f"{w['rtf']:.2f}x (target >= 5x); reset {w['reset_s']:.2f} s; "
            f"mass {w['mass_kg']:.3f} kg"
        )
    if args.ros:
        r = _ros_rtf(args.seconds)
        print(
            f"sim through ROS (bridge + commander, one executor): {r['ticks']} ticks in "
            f"{r['wall_s']:.2f} s: {r['ms_per_tick']:.2f} ms/tick, "
            f"real-time factor {r['rtf']:.2f}x"
        )
    return 0


if __name__ == "__main__":
    import sys

    raise SystemExit(main(sys.argv[1:]))
