"""What a walk process sets up when it starts, before numpy is imported (no import side effects).

Every process of the walk starts through one of three doors, and each calls
:func:`single_blas_thread` first: the ``nao-walk`` CLI (:func:`walk_control.cli.main`), a
node started by the bring-up (:meth:`walk_control.bringup.Graph.env`, the child's
environment), and the installed node executables (``ros2 run`` / ``ros2 launch``: setup.py's
console scripts are the functions below, which import the node only afterwards).
This module imports nothing heavy itself (no numpy), so calling it first is early enough.
"""

from __future__ import annotations

import importlib
import os
from collections.abc import MutableMapping

__all__ = [
    "BLAS_THREAD_VARS",
    "ik",
    "pattern_generator",
    "sim_bridge",
    "single_blas_thread",
    "swing_leg",
    "zmp_controller",
]

#: The thread-count variables of the BLAS libraries numpy may be linked against.
BLAS_THREAD_VARS = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")


def single_blas_thread(env: MutableMapping[str, str] | None = None) -> MutableMapping[str, str]:
    """One BLAS thread in ``env`` (default: this process's environment); returns ``env``.

    The walk's matrices are tiny (3x3 .. 101x3): a BLAS thread pool only costs wake-ups, and
    with ``sched_priority`` its workers would spin at SCHED_FIFO beside the chain. OpenBLAS
    starts its pool when numpy is imported (one extra thread on this 2-core machine, none
    with ``OPENBLAS_NUM_THREADS=1``), so this must run before that. An explicit setting in
    the environment wins.
    """
    env = os.environ if env is None else env
    for var in BLAS_THREAD_VARS:
        env.setdefault(var, "1")
    return env


def _run_node(name: str) -> int:
    """Start node ``name`` of the walk graph: one BLAS thread, then import and run its main."""
    single_blas_thread()
    from walk_control.bringup import WALK_NODES  # imports numpy: after the line above

    module, _, func = dict(WALK_NODES)[name].partition(":")
    return int(getattr(importlib.import_module(module), func)() or 0)


# setup.py's console scripts (lib/walk_control/<name>), one per node of bringup.WALK_NODES


def sim_bridge() -> int:
    return _run_node("sim_bridge")


def pattern_generator() -> int:
    return _run_node("pattern_generator")


def zmp_controller() -> int:
    return _run_node("zmp_controller")


def swing_leg() -> int:
    return _run_node("swing_leg")


def ik() -> int:
    return _run_node("ik")
