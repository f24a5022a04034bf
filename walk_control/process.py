"""What a walk process sets up when it starts, before numpy is imported (no import side effects).

Every process of the walk starts through one of three doors, and each calls
:func:`single_blas_thread` first: the ``nao-walk`` CLI (:func:`walk_control.cli.main`), a
node started by the bring-up (:meth:`walk_control.bringup.Graph.env`, the child's
environment), and the installed node executables (``ros2 run`` / ``ros2 launch``: setup.py's
console scripts are the functions below, which import the node only afterwards).
This module imports nothing heavy itself (no numpy), so calling it first is early enough.

It also holds how a child process of the walk dies with its parent
(:func:`die_with_parent`, :func:`parent_death_preexec`): the bring-up's node processes and the
experiment pool's workers, so that a SIGKILLed ``nao-walk`` leaves nothing behind.
"""

from __future__ import annotations

import ctypes
import importlib
import os
import signal
import sys
from collections.abc import Callable, MutableMapping

__all__ = [
    "BLAS_THREAD_VARS",
    "PARENT_DEATH_SIGNAL",
    "die_with_parent",
    "ik",
    "parent_death_preexec",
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


#: What a child gets when its parent dies: SIGTERM, so that a node ends through its own
#: bounded clean-up (run_node: the spin ends, clean-up at most 3 s, then exit 1).
PARENT_DEATH_SIGNAL = signal.SIGTERM

_PR_SET_PDEATHSIG = 1  # <linux/prctl.h>


def _prctl() -> Callable[..., int] | None:
    """libc's ``prctl`` (Linux), looked up in the parent: a forked child only calls it."""
    if not sys.platform.startswith("linux"):
        return None
    try:
        return ctypes.CDLL(None, use_errno=True).prctl
    except (OSError, AttributeError):
        return None


def die_with_parent(
    parent_pid: int | None = None,
    sig: int = PARENT_DEATH_SIGNAL,
    prctl: Callable[..., int] | None = None,
) -> bool:
    """Have the kernel send this process ``sig`` when its parent dies (``PR_SET_PDEATHSIG``).

    For the children of a ``nao-walk`` process: its node processes (which run in sessions of
    their own, so no terminal signal reaches them) and its experiment workers outlived a
    SIGKILLed parent. ``parent_pid``: the parent's pid as the parent saw it; if this process
    has already been re-parented (the parent died before the call), it sends itself ``sig``
    at once. Linux only (returns False elsewhere, or if ``prctl`` failed). The kernel's
    "parent" is the *thread* that forked: a child dies also when that thread ends, so spawn
    children meant to outlive a thread from the main thread (the bring-up and the pool do).
    """
    prctl = prctl or _prctl()
    if prctl is None or prctl(_PR_SET_PDEATHSIG, int(sig), 0, 0, 0) != 0:
        return False
    if parent_pid is not None and os.getppid() != parent_pid:
        os.kill(os.getpid(), sig)
    return True


def parent_death_preexec(sig: int = PARENT_DEATH_SIGNAL) -> Callable[[], None] | None:
    """A ``subprocess.Popen(preexec_fn=...)`` that makes the child :func:`die_with_parent`
    (None where that is not available: nothing to do in the child)."""
    prctl = _prctl()
    if prctl is None:
        return None
    parent = os.getpid()

    def preexec() -> None:
        die_with_parent(parent, sig, prctl)

    return preexec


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
