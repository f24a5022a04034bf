"""``nao-walk``: one entry point, one module per sub-command.

Each sub-command module defines ``add_arguments(parser)`` and ``run(args) -> int``; modules are
imported lazily so that ``nao-walk gains`` never pays for PyBullet or rclpy.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys

# name -> (module, one-line help)
COMMANDS: dict[str, tuple[str, str]] = {
    "gains": ("walk_control.tools.gains", "print the controller design (gains) as JSON"),
    "figures": ("walk_control.tools.figures", "reproduce the dissertation's Ch. 2-4 figures"),
    "bench": ("walk_control.tools.bench", "benchmarks: per-cycle compute times"),
    "demo": ("walk_control.tools.demo", "headless simulated walk with report (main job)"),
    "up": ("walk_control.tools.up", "start the bridge and the four nodes (processes/composed)"),
    "bag": ("walk_control.tools.bag", "record, play, inspect rosbag2 bags of the walk graph"),
    "trace": ("walk_control.tools.trace_report", "split a WALK_TRACE run's chain latency"),
    "view": ("walk_control.tools.view", "browser viewer of the running graph or of a bag"),
    "experiment": ("walk_control.tools.experiment", "the Chapter 6 experiments, both arms"),
}


def main(argv: list[str] | None = None) -> int:
    from walk_control.process import single_blas_thread

    single_blas_thread()  # before any sub-command imports numpy (walk_control.process)
    # every sub-command that talks DDS (demo, up, bag, bench) stays on loopback
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    parser = argparse.ArgumentParser(prog="nao-walk", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    argv = list(sys.argv[1:] if argv is None else argv)
    chosen = argv[0] if argv and argv[0] in COMMANDS else None
    for name, (module_name, help_text) in COMMANDS.items():
        p = sub.add_parser(name, help=help_text)
        if name == chosen:
            try:
                module = importlib.import_module(module_name)
            except ModuleNotFoundError as exc:
                if exc.name == module_name:
                    parser.error(f"sub-command {name!r} is not available yet ({module_name})")
                raise
            module.add_arguments(p)
            p.set_defaults(_run=module.run)
    args = parser.parse_args(argv)
    if not getattr(args, "_run", None):
        parser.print_help()
        return 2
    return int(args._run(args) or 0)


if __name__ == "__main__":
    sys.exit(main())
