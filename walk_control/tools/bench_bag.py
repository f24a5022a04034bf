"""``nao-walk bench bag``: replay speed and record overhead of the bag tools (not a test).

A synthetic walk-like bag (100 Hz /clock, /joint_states (26 joints), /imu, /fsr/left,
/fsr/right, 10 Hz /cmd_vel; default 60 s) is replayed at maximum rate: real-time factor =
bag time / wall time (target >= 20). The record overhead is the recorder's callback time per
message (receive stamp, CDR validation/trim, storage write) measured on real DDS traffic.
``--walk`` (or ``--walk-bag BAG``): a real walk bag (``record_walk``, 60 s) replayed at maximum
rate, its open-loop controller replay speed (``replay_controller``), and the recorder's cost
on the lockstep cycle (the graph ``--overhead-seconds`` without and with the recorder: RTF,
the bridge's chain latency, recorder µs/message × messages/tick).
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import tempfile
import time
from pathlib import Path
from typing import Any

_SINK = """
import sys, time, rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import QoSProfile
from walk_control.bag.common import rclpy_class
rclpy.init(args=[])
node = rclpy.create_node("bench_bag_sink_process")
n, last = [0], [time.monotonic()]
def count(_data):
    n[0] += 1
    last[0] = time.monotonic()
for arg in sys.argv[1:]:
    topic, msgtype = arg.split("=")
    node.create_subscription(rclpy_class(msgtype), topic, count, QoSProfile(depth=1000), raw=True)
ex = SingleThreadedExecutor()
ex.add_node(node)
print("ready", flush=True)
t_start = time.monotonic()
while time.monotonic() - last[0] < 2.0 or (n[0] == 0 and time.monotonic() - t_start < 20):
    ex.spin_once(timeout_sec=0.05)
print(n[0], flush=True)
"""


def _bench_replay(bag_path: Path, subscriber: str) -> dict[str, float]:
    """Max-rate replay; subscriber: "none", "process" (a separate sink process) or "inprocess"."""
    import subprocess
    import sys

    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.qos import QoSProfile

    from walk_control.bag.common import rclpy_class
    from walk_control.bag.player import BagPlayer
    from walk_control.bag.reader import load_bag

    t0 = time.perf_counter()
    bag = load_bag(bag_path)
    t_load = time.perf_counter() - t0
    node = rclpy.create_node("bench_bag_player")
    executor = None
    received = [0]
    sink = proc = None
    if subscriber == "inprocess":
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        sink = rclpy.create_node("bench_bag_sink")

        def count(_data: bytes) -> None:
            received[0] += 1

        for topic, meta in bag.topics.items():
            sink.create_subscription(
                rclpy_class(meta.msgtype), topic, count, QoSProfile(depth=1000), raw=True
            )
        executor.add_node(sink)
    elif subscriber == "process":
        topics = [f"{t}={m.msgtype}" for t, m in bag.topics.items()]
        proc = subprocess.Popen(
            [sys.executable, "-c", _SINK, *topics], stdout=subprocess.PIPE, text=True
        )
        assert proc.stdout is not None
        proc.stdout.readline()  # "ready"
    player = BagPlayer(node, bag, rate=0.0, wait_for_subscribers=10.0 if sink or proc else 0.0)
    time.sleep(0.5 if proc else 0.0)  # let the remote readers match our writers too
    stats = player.play(executor)
    if executor is not None:
        t_end = time.monotonic() + 2.0
        while received[0] < stats.published and time.monotonic() < t_end:
            executor.spin_once(timeout_sec=0.01)
    if proc is not None:
        player.wait_acked(2.0)
        out, _ = proc.communicate(timeout=30)
        received[0] = int(out.split()[-1])
    player.close()
    node.destroy_node()
    if sink is not None:
        sink.destroy_node()
    return {
        "messages": stats.published,
        "load_s": t_load,
        "play_wall_s": stats.wall_time_s,
        "bag_s": stats.bag_time_s,
        "real_time_factor": stats.real_time_factor,
        "us_per_message": 1e6 * stats.wall_time_s / max(stats.published, 1),
        "received": received[0] if subscriber != "none" else -1,
    }


REPLAY_MODES = {
    "none": "no subscriber",
    "process": "subscriber in another process",
    "inprocess": "in-process subscriber, executor spun every message",
}


def _bench_record(bag_path: Path, out: Path, seconds: float) -> dict[str, float]:
    """Publish the first ``seconds`` of the bag over DDS at 100 Hz-like pace into a recorder."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor

    from walk_control.bag.player import BagPlayer
    from walk_control.bag.reader import load_bag
    from walk_control.bag.recorder_node import BagRecorder

    bag = load_bag(bag_path)
    bag.messages = [m for m in bag.messages if m.timestamp - bag.start_ns < seconds * 1e9]
    src = rclpy.create_node("bench_bag_source")
    rec = rclpy.create_node("bench_bag_recorder")
    executor = SingleThreadedExecutor()
    executor.add_node(src)
    executor.add_node(rec)
    player = BagPlayer(src, bag, rate=1.0)
    recorder = BagRecorder(rec, out, discovery_period=0.05)
    t_end = time.monotonic() + 5.0
    while time.monotonic() < t_end and not (
        set(player._pubs) <= set(recorder.recorded_topics)
        and all(p.get_subscription_count() > 0 for p in player._pubs.values())
    ):
        executor.spin_once(timeout_sec=0.01)
    for _ in range(20):
        executor.spin_once(timeout_sec=0.005)
    stats = player.play(executor)
    t_end = time.monotonic() + 2.0
    while recorder.received < stats.published and time.monotonic() < t_end:
        executor.spin_once(timeout_sec=0.01)
    recorder.stop()
    player.close()
    src.destroy_node()
    rec.destroy_node()
    return {
        "published": stats.published,
        "recorded": recorder.received,
        "overhead_us_per_message": recorder.overhead_us,
        "writer_us_per_message": 1e6 * recorder.writer.write_time_s / max(recorder.received, 1),
    }


def _bench_writer(root: Path, n: int = 2000) -> dict[str, float]:
    """BagWriter.write cost per 26-joint JointState for each normalisation mode."""
    from rclpy.serialization import serialize_message
    from sensor_msgs.msg import JointState

    from walk_control.bag.samples import ALL_JOINTS
    from walk_control.bag.writer import BagWriter

    msg = JointState(name=list(ALL_JOINTS), position=[0.1] * 26, velocity=[0.2] * 26)
    raw = serialize_message(msg)  # effort empty: the rclpy tail that rosbags rejects
    out = {}
    for mode in ("none", "trim", "canonical"):
        with BagWriter(root / f"writer_{mode}", normalize=mode) as writer:
            writer.add_topic("/joint_states", "sensor_msgs/msg/JointState")
            t0 = time.perf_counter()
            for k in range(n):
                writer.write("/joint_states", k, raw)
            out[f"write_us_{mode}"] = 1e6 * (time.perf_counter() - t0) / n
    return out


def _bench_walk(
    root: Path, walk_bag: Path | None, walk_seconds: float, overhead_seconds: float
) -> dict[str, Any]:
    """Walk-bag figures: a real walk bag (recorded here unless given) replayed at maximum rate,
    its open-loop controller replay speed, and the recorder's cost on the lockstep cycle."""
    from walk_control.bag.graph_params import walk_params
    from walk_control.bag.replay import record_walk, replay_controller
    from walk_control.bag.session import run_gated_walk
    from walk_control.bringup import default_domain_id
    from walk_control.driver import profile_commands
    from walk_control.tools.walk_report import Segment

    out: dict[str, Any] = {}
    domain = default_domain_id()
    segments = [
        Segment("stand", 1.0, (0.0, 0.0, 0.0)),
        Segment("walk", walk_seconds - 1.0, (0.1, 0.0, 0.0)),
    ]
    if walk_bag is None:
        walk_bag = root / "walk_recorded"
        rec = record_walk(segments, walk_bag, domain_id=domain, progress=False)
        out["record"] = {
            "sim_s": rec.sim_time_s,
            "wall_s": rec.wall_time_s,
            "real_time_factor": rec.real_time_factor,
            "messages": rec.messages_recorded,
            "recorder_us_per_message": rec.recorder_overhead_us,
        }
    import rclpy

    rclpy.init(args=[])
    try:
        out["replay_max_rate"] = _bench_replay(walk_bag, "none")
    finally:
        rclpy.try_shutdown()
    ctrl = replay_controller(walk_bag, mode="composed", domain_id=domain, progress=False)
    out["controller_replay"] = {
        "ticks": ctrl.ticks_replayed,
        "wall_s": ctrl.wall_time_s,
        "real_time_factor": ctrl.real_time_factor,
        "max_abs_diff": ctrl.diff.max_abs_diff,
    }
    short = [Segment("stand", 1.0, (0.0, 0.0, 0.0))]
    short.append(Segment("walk", overhead_seconds - 1.0, (0.1, 0.0, 0.0)))
    for label, record in (("without_recorder", False), ("with_recorder", True)):
        res = run_gated_walk(
            profile_commands(short),
            root / f"overhead_{label}",
            end_ns=round(overhead_seconds * 1e9),
            mode="processes",
            domain_id=domain,
            params=walk_params(0, None),
            logs=root / f"overhead_{label}_logs",
            progress=False,
            record=record,
        )
        out[label] = {
            "real_time_factor": res.real_time_factor,
            "latency_median_ms": res.latency.get("latency_median_ms", float("nan")),
            "latency_p99_ms": res.latency.get("latency_p99_ms", float("nan")),
            "messages_per_tick": res.messages_recorded / max(res.ticks, 1),
            "recorder_us_per_message": res.recorder_overhead_us,
        }
    return out


def _print_walk(w: dict[str, Any]) -> None:
    if "record" in w:
        r = w["record"]
        print(
            f"walk bag: recorded {r['sim_s']:.1f} s sim in {r['wall_s']:.1f} s wall (RTF "
            f"{r['real_time_factor']:.2f}), {r['messages']} messages"
        )
    r = w["replay_max_rate"]
    print(
        f"walk bag replay at max rate: {r['us_per_message']:.1f} us/message, real-time factor "
        f"{r['real_time_factor']:.1f}x (load+validate {r['load_s']:.2f} s)"
    )
    c = w["controller_replay"]
    print(
        f"open-loop controller replay: {c['ticks']} ticks in {c['wall_s']:.1f} s = real-time "
        f"factor {c['real_time_factor']:.2f}x (max |diff| {c['max_abs_diff']:.3g} rad)"
    )
    a, b = w["without_recorder"], w["with_recorder"]
    print(
        f"lockstep graph without / with the recorder: RTF {a['real_time_factor']:.2f} / "
        f"{b['real_time_factor']:.2f}, chain latency median {a['latency_median_ms']:.2f} / "
        f"{b['latency_median_ms']:.2f} ms (p99 {a['latency_p99_ms']:.2f} / "
        f"{b['latency_p99_ms']:.2f}); recorder {b['recorder_us_per_message']:.0f} us/message x "
        f"{b['messages_per_tick']:.1f} messages/tick = "
        f"{b['recorder_us_per_message'] * b['messages_per_tick'] / 1e3:.2f} ms/tick"
    )


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(
        prog="nao-walk bench bag", description=__doc__.splitlines()[0]
    )
    parser.add_argument("--duration", type=float, default=60.0, help="synthetic bag length [s]")
    parser.add_argument("--storage", choices=("mcap", "sqlite3"), default="mcap")
    parser.add_argument(
        "--record-seconds",
        type=float,
        default=3.0,
        help="bag seconds replayed in real time into the recorder",
    )
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument(
        "--walk",
        action="store_true",
        help="also the walk-bag figures (records a --walk-seconds walk unless --walk-bag)",
    )
    parser.add_argument("--walk-bag", type=Path, help="a walk bag recorded from tick 0")
    parser.add_argument("--walk-seconds", type=float, default=60.0)
    parser.add_argument(
        "--overhead-seconds",
        type=float,
        default=20.0,
        help="sim seconds of the lockstep graph run with and without the recorder",
    )
    args = parser.parse_args(argv)

    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    import rclpy

    from walk_control.bag.samples import write_synthetic_walk

    root = Path(tempfile.mkdtemp(prefix="nao_walk_bench_bag_"))
    try:
        bag_path = root / "walk"
        t0 = time.perf_counter()
        counts = write_synthetic_walk(bag_path, duration=args.duration, storage=args.storage)
        t_write = time.perf_counter() - t0
        size = sum(p.stat().st_size for p in bag_path.iterdir())
        rclpy.init(args=[])
        try:
            replays = {mode: _bench_replay(bag_path, mode) for mode in REPLAY_MODES}
            record = _bench_record(bag_path, root / "recorded", args.record_seconds)
        finally:
            rclpy.try_shutdown()
        writer = _bench_writer(root)
        walk = (
            _bench_walk(root, args.walk_bag, args.walk_seconds, args.overhead_seconds)
            if args.walk or args.walk_bag
            else None
        )
    finally:
        shutil.rmtree(root, ignore_errors=True)
    n = sum(counts.values())
    result = {
        "bag": {
            "duration_s": args.duration,
            "storage": args.storage,
            "messages": n,
            "size_bytes": size,
            "synthesis_s": t_write,
        },
        "replay_max_rate": replays,
        "record": record,
        "writer": writer,
    }
    if walk is not None:
        result["walk"] = walk
    if args.json:
        print(json.dumps(result, indent=2))
        return 0
    print(
        f"synthetic walk bag: {args.duration:.0f} s, {n} messages ({counts}), "
        f"{size / 1e6:.1f} MB {args.storage}, written in {t_write:.2f} s"
    )
    for mode, r in replays.items():
        label = REPLAY_MODES[mode]
        received = f", received {r['received']}" if r["received"] >= 0 else ""
        print(
            f"replay at max rate ({label}): load+validate {r['load_s']:.2f} s, play "
            f"{r['play_wall_s']:.2f} s = {r['us_per_message']:.1f} us/message, "
            f"real-time factor {r['real_time_factor']:.1f}x (target >= 20x){received}"
        )

    print(
        f"record overhead: {record['overhead_us_per_message']:.1f} us/message in the recorder "
        f"callback ({record['writer_us_per_message']:.1f} us in BagWriter.write), "
        f"{record['recorded']}/{record['published']} messages recorded"
    )
    modes = ", ".join(f"{k.removeprefix('write_us_')} {v:.1f} us" for k, v in writer.items())
    print(f"BagWriter.write per 26-joint JointState: {modes}")
    if walk is not None:
        _print_walk(walk)
    return 0
