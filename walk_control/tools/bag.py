"""``nao-walk bag``: record, play, info, compare rosbag2 bags of the walk graph.

nao-walk bag record OUT [--topics T ...] [--storage mcap|sqlite3] [--duration S]
nao-walk bag play BAG [--topics T ...] [--rate R | --max-rate] [--loop] [--clock]
                      [--start S] [--remap FROM:=TO ...] [--sim-time]
nao-walk bag info BAG [--json]
nao-walk bag compare A B --topic T [--topic-b T] [--tolerance 1e-9] [--json]
nao-walk bag record-walk OUT [--segment NAME SECONDS VX VY WZ ...] [--seed N] [-p NODE:NAME=V]
nao-walk bag replay-walk BAG --out DIR [--mode processes|composed] [--seed N] [-p ...] [--json]
nao-walk bag replay-controller BAG [-p NODE:NAME=VALUE ...] [--tolerance 1e-9] [--json]
"""

from __future__ import annotations

import argparse
import json
import os
import sys

from walk_control.bag.common import BagError


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.description = "record, play, inspect and compare rosbag2 bags (rosbags library)"
    sub = parser.add_subparsers(dest="bag_command", metavar="ACTION", required=True)

    rec = sub.add_parser("record", help="record topics of the running graph")
    rec.add_argument("out", help="new bag directory (must not exist)")
    rec.add_argument("--topics", nargs="+", help="topics to record (default: all discovered)")
    rec.add_argument("--storage", choices=("mcap", "sqlite3"), default="mcap")
    rec.add_argument("--duration", type=float, help="stop after S seconds (wall); else Ctrl-C")
    rec.add_argument(
        "--use-sim-time", action="store_true", help="bag timestamps from /clock (receive time)"
    )
    rec.add_argument(
        "--normalize",
        choices=("trim", "canonical", "none"),
        default="trim",
        help="CDR handling: validate+trim (default), re-serialise, or store as received",
    )

    play = sub.add_parser("play", help="publish a bag with its recorded timing")
    play.add_argument("bag")
    play.add_argument("--topics", nargs="+", help="topics to play (default: all)")
    play.add_argument("--rate", type=float, default=1.0, help="time scale; 0 = max rate")
    play.add_argument("--max-rate", action="store_true", help="as fast as possible")
    play.add_argument("--loop", action="store_true")
    play.add_argument("--clock", action="store_true", help="publish /clock from bag time")
    play.add_argument("--start", type=float, default=0.0, help="skip the first S seconds")
    play.add_argument("--remap", nargs="+", default=[], metavar="FROM:=TO")
    play.add_argument(
        "--sim-time",
        action="store_true",
        help="publish each message when the graph's /clock reaches its bag time",
    )
    play.add_argument(
        "--linger",
        type=float,
        default=1.0,
        metavar="S",
        help="after the last message, wait up to S s for reliable subscribers' acknowledgements",
    )
    play.add_argument("--lead", type=float, default=0.0, help="sim mode: publish S early")
    play.add_argument(
        "--wait-for-subscribers",
        type=float,
        default=1.0,
        metavar="S",
        help="wait up to S seconds for subscribers before the first message",
    )

    info = sub.add_parser("info", help="duration, topics, types, counts, rates")
    info.add_argument("bag")
    info.add_argument("--json", action="store_true")

    cmp_ = sub.add_parser("compare", help="compare one topic of two bags by header stamp")
    cmp_.add_argument("a")
    cmp_.add_argument("b")
    cmp_.add_argument("--topic", required=True)
    cmp_.add_argument("--topic-b", help="topic in B (default: the same)")
    cmp_.add_argument("--tolerance", type=float, default=1e-9)
    cmp_.add_argument("--json", action="store_true", help="print only the JSON summary")

    modes = ("processes", "composed")
    rw = sub.add_parser(
        "record-walk", help="record a profile walk from tick 0 (seed and params in the bag)"
    )
    rw.add_argument("out", help="new bag directory")
    rw.add_argument(
        "--segment",
        nargs=5,
        action="append",
        metavar=("NAME", "SECONDS", "VX", "VY", "WZ"),
        help="profile segment (repeat; default: stand 0.5 s, walk 2.5 s at 0.1 m/s)",
    )
    rw.add_argument("--mode", choices=modes, default="processes")
    rw.add_argument("--seed", type=int, default=0)
    rw.add_argument("-p", "--param", action="append", default=[], metavar="NODE:NAME=VALUE")

    rp = sub.add_parser(
        "replay-walk", help="drive a fresh lockstep graph with the bag's /cmd_vel and compare"
    )
    rp.add_argument("bag")
    rp.add_argument("--out", required=True, help="directory for the new run's bag and logs")
    rp.add_argument("--mode", choices=modes, default="processes")
    rp.add_argument("--seed", type=int, help="simulator seed (default: the recording's, or 0)")
    rp.add_argument("-p", "--param", action="append", default=[], metavar="NODE:NAME=VALUE")
    rp.add_argument("--tolerance", type=float, default=0.0)
    rp.add_argument("--json", action="store_true", help="print the JSON summary indented")

    rc = sub.add_parser(
        "replay-controller",
        help="open loop: the bag's sensors into the walk nodes (no simulator), compare commands",
    )
    rc.add_argument("bag")
    rc.add_argument("-p", "--param", action="append", default=[], metavar="NODE:NAME=VALUE")
    rc.add_argument("--mode", choices=modes, default="composed")
    rc.add_argument("--tolerance", type=float, default=1e-9)
    rc.add_argument("--timeout", type=float, default=10.0, help="[s] per tick, then an error")
    rc.add_argument("--json", action="store_true", help="print only the JSON summary")


def run(args: argparse.Namespace) -> int:
    try:
        return {
            "record": _record,
            "play": _play,
            "info": _info,
            "compare": _compare,
            "record-walk": _record_walk,
            "replay-walk": _replay_walk,
            "replay-controller": _replay_controller,
        }[args.bag_command](args)
    except BagError as exc:
        print(f"nao-walk bag {args.bag_command}: error: {exc}", file=sys.stderr)
        return 1
    except RuntimeError as exc:  # walk_control.bringup.GraphError: a node failed (replays)
        if type(exc).__module__ != "walk_control.bringup":
            raise
        print(f"nao-walk bag {args.bag_command}: error: {exc}", file=sys.stderr)
        return 1
    except BrokenPipeError:  # `nao-walk bag info BAG | head`: the reader went away
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 141  # as a shell reports SIGPIPE


def _record(args: argparse.Namespace) -> int:
    from walk_control.bag.recorder_node import record

    recorder = record(
        args.out,
        topics=args.topics,
        storage=args.storage,
        duration=args.duration,
        use_sim_time=args.use_sim_time,
        normalize=args.normalize,
    )
    counts = recorder.writer.counts
    print(f"recorded {sum(counts.values())} messages on {len(counts)} topics to {args.out}")
    for topic, n in sorted(counts.items()):
        print(f"  {topic}: {n}")
    print(f"recorder overhead: {recorder.overhead_us:.1f} us/message")
    return 0


def _play(args: argparse.Namespace) -> int:
    from walk_control.bag.reader import load_bag

    bag = load_bag(args.bag, args.topics)  # validates everything before rclpy starts
    for topic, reason in bag.skipped.items():
        print(f"warning: skipping {topic}: {reason}", file=sys.stderr)

    import rclpy
    import rclpy.signals
    from rclpy.executors import SingleThreadedExecutor

    from walk_control.bag.player import BagPlayer

    # args=[]: our "FROM:=TO" remaps are not rcl's; Ctrl-C raises KeyboardInterrupt
    rclpy.init(args=[], signal_handler_options=rclpy.signals.SignalHandlerOptions.NO)
    try:
        node = rclpy.create_node("nao_walk_bag_player")
        player = BagPlayer(
            node,
            bag,
            topics=list(bag.topics),
            rate=0.0 if args.max_rate else args.rate,
            loop=args.loop,
            publish_clock=args.clock,
            start=args.start,
            remap=args.remap,
            mode="sim" if args.sim_time else "wall",
            lead=args.lead,
            wait_for_subscribers=args.wait_for_subscribers,
        )
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        try:
            # wall mode: the player's node has no callbacks, spinning it would only cost time
            stats = player.play(executor if args.sim_time else None)
        except KeyboardInterrupt:
            stats = player.stats
            stats.complete = False
        print(
            f"published {stats.published} messages, bag time {stats.bag_time_s:.3f} s in "
            f"{stats.wall_time_s:.3f} s (real-time factor {stats.real_time_factor:.2f})"
        )
        # Linger: a publisher destroyed with unacknowledged samples loses them. Fast DDS often
        # acknowledges only with its next heartbeat, so a full linger is normal, not an error.
        player.wait_acked(timeout=args.linger)
        player.close()
        node.destroy_node()
        return 0 if stats.complete else 1
    finally:
        rclpy.try_shutdown()


def _info(args: argparse.Namespace) -> int:
    from walk_control.bag.info import bag_info, format_info

    info = bag_info(args.bag)
    print(json.dumps(info, indent=2) if args.json else format_info(info))
    return 0


def _compare(args: argparse.Namespace) -> int:
    from walk_control.bag.compare import compare_bags

    report = compare_bags(
        args.a, args.b, args.topic, tolerance=args.tolerance, topic_b=args.topic_b
    )
    summary = report.to_json()
    if not args.json:
        print(
            f"{args.topic}: {report.matched} matched by {report.matched_by}, "
            f"unmatched {report.unmatched_a} in A / {report.unmatched_b} in B, "
            f"max |diff| {report.max_abs_diff:.3g} ({report.worst_field or '-'}), "
            f"tolerance {report.tolerance:g}: {'OK' if report.ok else 'DIFFERENT'}"
        )
        if report.first_difference:
            print(f"  first difference: {report.first_difference}")
        for name, d in report.field_max_abs_diff.items():
            if d > report.tolerance:
                print(f"  {name}: {d:.6g}")
        for name, n in report.non_numeric_mismatches.items():
            print(f"  {name}: differs in {n} messages")
    print(json.dumps(summary, indent=None if not args.json else 2))
    return 0 if report.ok else 1


def _record_walk(args: argparse.Namespace) -> int:
    from walk_control.bag.replay import parse_overrides, record_walk
    from walk_control.tools.walk_report import Segment

    try:
        segments = [
            Segment(n, float(d), (float(x), float(y), float(w)))
            for n, d, x, y, w in (args.segment or [])
        ] or [Segment("stand", 0.5, (0.0, 0.0, 0.0)), Segment("walk", 2.5, (0.1, 0.0, 0.0))]
    except ValueError as exc:
        raise BagError(f"--segment: {exc}") from exc
    res = record_walk(
        segments, args.out, mode=args.mode, seed=args.seed, params=parse_overrides(args.param)
    )
    print(
        f"recorded {res.messages_recorded} messages, {res.ticks} ticks ({res.sim_time_s:.2f} s "
        f"sim in {res.wall_time_s:.1f} s wall, real-time factor {res.real_time_factor:.2f}) "
        f"to {res.bag}; recorder {res.recorder_overhead_us:.0f} us/message"
    )
    return 0


def _replay_walk(args: argparse.Namespace) -> int:
    from walk_control.bag.replay import parse_overrides, replay_walk

    res = replay_walk(
        args.bag,
        args.out,
        mode=args.mode,
        seed=args.seed,
        params=parse_overrides(args.param),
        tolerance=args.tolerance,
    )
    for w in res.warnings:
        print(f"warning: {w}")
    for diff in res.diffs.values():
        print(diff.line())
    print(
        f"replay of {args.bag}: {res.session.ticks} ticks in {res.session.wall_time_s:.1f} s "
        f"(real-time factor {res.session.real_time_factor:.2f}), tolerance {args.tolerance:g}: "
        f"{'IDENTICAL' if res.ok else 'DIFFERENT'}"
    )
    print(json.dumps(res.to_json(), indent=2 if args.json else None))
    return 0 if res.ok else 1


def _replay_controller(args: argparse.Namespace) -> int:
    from walk_control.bag.replay import parse_overrides, replay_controller

    res = replay_controller(
        args.bag,
        params=parse_overrides(args.param),
        mode=args.mode,
        tolerance=args.tolerance,
        timeout=args.timeout,
        progress=not args.json,
    )
    summary = res.to_json()
    if not args.json:
        print(res.diff.line())
        print(
            f"open-loop replay: {res.ticks_replayed} of {res.ticks_in_bag} ticks in "
            f"{res.wall_time_s:.1f} s (real-time factor {res.real_time_factor:.2f}), "
            f"max |diff| {res.diff.max_abs_diff:.3g} rad, tolerance {args.tolerance:g}: "
            f"{'OK' if res.ok else 'DIFFERENT'}"
        )
    print(json.dumps(summary, indent=2 if args.json else None))
    return 0 if res.ok else 1
