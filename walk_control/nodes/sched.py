"""Real-time scheduling for a node process: ``sched_priority`` → ``SCHED_FIFO`` on every thread.

A 10 ms hard deadline (dissertation Ch. 1: the angles must reach the servos before the next
cycle) shared by five processes on two cores is lost to ordinary time sharing, not to compute:
the sensor-to-command chain (zmp_controller → swing_leg → ik) waits behind physics of the next
tick, the pattern generator's look-ahead planning and any other load. Real-time ROS 2 control
stacks give the control threads fixed ``SCHED_FIFO`` priorities (ros2_control's
``thread_priority``); so do we, per node, with the parameter ``sched_priority`` (0 = normal
time sharing, the default; 1..99 = ``SCHED_FIFO`` with that priority).
``config/overlays/realtime.yaml``
ranks the chain above the bridge's physics above the pattern generator, which has a whole tick
of slack.

Applied to *every* thread of the process, including the middleware's receive threads, which
sit on the same path. Linux's real-time throttling (``sched_rt_runtime_us``, 95 % by default)
keeps a runaway loop from freezing the machine. Without the right (``CAP_SYS_NICE`` or an
``RLIMIT_RTPRIO`` high enough) the node logs one warning and runs with normal scheduling.
"""

from __future__ import annotations

import os
from pathlib import Path

#: Accepted by every node process (declared by :func:`walk_control.nodes.common.run_node`).
PARAMETER = "sched_priority"


def process_thread_ids() -> list[int]:
    """Thread ids of this process (Linux ``/proc/self/task``)."""
    try:
        return sorted(int(p.name) for p in Path("/proc/self/task").iterdir())
    except OSError:
        return [0]


def apply_priority(priority: int) -> tuple[bool, str]:
    """``SCHED_FIFO`` at ``priority`` for every thread of this process (0: ``SCHED_OTHER``).

    Returns (ok, a line for the log). Never raises: a refused request leaves the scheduling
    unchanged (a partly applied one is undone).
    """
    if not isinstance(priority, int) or isinstance(priority, bool) or not 0 <= priority <= 99:
        return False, f"{PARAMETER} must be an integer in 0..99, got {priority!r}"
    if not hasattr(os, "sched_setscheduler"):
        return False, f"{PARAMETER}={priority}: no sched_setscheduler on this platform"
    policy = os.SCHED_FIFO if priority > 0 else os.SCHED_OTHER
    done: list[int] = []
    for tid in process_thread_ids():
        try:
            os.sched_setscheduler(tid, policy, os.sched_param(priority))
            done.append(tid)
        except ProcessLookupError:  # the thread ended meanwhile
            continue
        except OSError as exc:
            for t in done:
                try:
                    os.sched_setscheduler(t, os.SCHED_OTHER, os.sched_param(0))
                except OSError:
                    pass
            return False, (
                f"{PARAMETER}={priority} refused ({exc.strerror}): normal scheduling "
                "(needs CAP_SYS_NICE or ulimit -r >= the priority)"
            )
    kind = f"SCHED_FIFO priority {priority}" if priority else "SCHED_OTHER"
    return True, f"{kind} on {len(done)} threads"
