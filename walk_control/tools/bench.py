"""``nao-walk bench [loop|controller|kinematics|sim|graph|bag|mpc|all]``: per-cycle compute times.

Each benchmark lives in ``walk_control.tools.bench_<name>`` with ``main(argv) -> int``;
benchmarks whose module does not exist yet are reported as "not available" (and skipped by
``all``). Benchmarks print numbers; they never fail on a timing target.
"""

from __future__ import annotations

import argparse
import importlib

NAMES = ("loop", "controller", "kinematics", "sim", "graph", "bag", "mpc")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("name", nargs="?", default="all", choices=(*NAMES, "all"))
    parser.add_argument("rest", nargs=argparse.REMAINDER, help="arguments for the benchmark")


def _load(name: str):
    module_name = f"walk_control.tools.bench_{name}"
    try:
        return importlib.import_module(module_name)
    except ModuleNotFoundError as exc:
        if exc.name == module_name:
            return None
        raise


def run(args: argparse.Namespace) -> int:
    names = NAMES if args.name == "all" else (args.name,)
    rc = 0
    for name in names:
        module = _load(name)
        if module is None:
            print(f"bench {name}: not available (walk_control.tools.bench_{name} missing)")
            if args.name != "all":
                rc = 2
            continue
        print(f"== bench {name}")
        rc = max(rc, int(module.main(list(args.rest)) or 0))
    return rc
