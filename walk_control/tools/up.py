"""``nao-walk up``: start the bridge and the four walk nodes, as processes or composed.

Runs until ``--duration`` seconds have passed, Ctrl-C/SIGTERM, or a node dies; then stops
every node (SIGINT, then SIGTERM/SIGKILL after a timeout) and prints how each ended. Each
process's log is in ``--out``.
"""

from __future__ import annotations

import argparse
import signal
import sys
import time
from pathlib import Path
from typing import Any

import yaml


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--composed", action="store_true", help="all nodes in this process, one executor"
    )
    parser.add_argument("--duration", type=float, default=None, help="run this long [s]")
    parser.add_argument("--out", type=Path, default=Path("out/up"), help="log directory")
    parser.add_argument("--domain-id", type=int, default=None, help="ROS_DOMAIN_ID")
    parser.add_argument(
        "--nodes", default=None, help="comma-separated subset of the walk graph's nodes"
    )
    parser.add_argument(
        "--params-file", action="append", default=[], help="extra ROS parameter file"
    )
    parser.add_argument(
        "--realtime",
        action="store_true",
        help="wall-clock 100 Hz with SCHED_FIFO ranks (config/overlays/realtime.yaml)",
    )
    parser.add_argument(
        "-p",
        "--param",
        action="append",
        default=[],
        metavar="NODE:NAME=VALUE",
        help="parameter override (NODE '/**' for all; VALUE in YAML)",
    )
    parser.add_argument(
        "--script", action="store_true", help="start the installed console scripts"
    )
    parser.add_argument("--startup-timeout", type=float, default=60.0, help="[s]")


def parse_param(text: str) -> tuple[str, str, Any]:
    """``NODE:NAME=VALUE`` → (node, name, value parsed as YAML)."""
    node, sep, rest = text.partition(":")
    name, eq, value = rest.partition("=")
    if not sep or not eq or not node or not name:
        raise ValueError(f"--param must look like NODE:NAME=VALUE, got {text!r}")
    return node, name, yaml.safe_load(value)


def run(args: argparse.Namespace, specs: list[Any] | None = None) -> int:
    """Run the graph of ``args``; ``specs`` (``NodeSpec`` list) replaces the walk graph."""
    from walk_control.bringup import REALTIME_PARAMS, Graph, GraphError, default_nodes

    try:
        if specs is None:
            specs = default_nodes(args.nodes.split(",") if args.nodes else None)
        params: dict[str, dict[str, Any]] = {}
        for text in args.param:
            node, name, value = parse_param(text)
            params.setdefault(node, {})[name] = value
        graph = Graph(
            specs,
            mode="composed" if args.composed else "processes",
            domain_id=args.domain_id,
            out_dir=args.out,
            params=params,
            params_files=([REALTIME_PARAMS] if args.realtime else []) + args.params_file,
            launcher="script" if args.script else "module",
            startup_timeout=args.startup_timeout,
        )
    except (GraphError, ValueError) as exc:
        print(f"nao-walk up: {exc}", file=sys.stderr)
        return 2

    def _terminate(signum: int, frame: object) -> None:
        raise KeyboardInterrupt

    previous = signal.signal(signal.SIGTERM, _terminate)
    code = 0
    t0 = time.monotonic()
    try:
        logs = f", logs in {graph.out_dir}" if graph.mode == "processes" else ""
        print(
            f"nao-walk up: {graph.mode}, ROS_DOMAIN_ID={graph.domain_id}, "
            f"nodes {[s.name for s in specs]}{logs}",
            flush=True,
        )
        graph.start()
        print(f"nao-walk up: all nodes up after {time.monotonic() - t0:.1f} s", flush=True)
        if args.duration is None:
            while True:
                graph.spin_for(3600.0)
        else:
            graph.spin_for(args.duration)
    except KeyboardInterrupt:
        print("nao-walk up: interrupted, stopping", flush=True)
    except GraphError as exc:
        print(f"nao-walk up: {exc}", file=sys.stderr, flush=True)
        code = 1
    finally:
        exits = graph.stop()
        signal.signal(signal.SIGTERM, previous)
    for name, e in exits.items():
        log = f"  log {e.log}" if e.log else ""
        print(f"  {name:<18} exit {e.returncode} ({e.stopped_by}){log}")
    if code == 0 and not all(e.clean for e in exits.values()):
        code = 1
    return code
