"""``sched_priority``: SCHED_FIFO for every thread of a node process, refused cleanly."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

from walk_control.nodes.sched import apply_priority

CHILD = """
import os, threading, time
from walk_control.nodes.sched import apply_priority, process_thread_ids
ev = threading.Event()
t = threading.Thread(target=ev.wait, daemon=True); t.start()  # a second thread (as DDS has)
ok, text = apply_priority(12)
pol = {tid: os.sched_getscheduler(tid) for tid in process_thread_ids()}
prio = {tid: os.sched_getparam(tid).sched_priority for tid in process_thread_ids()}
print(ok, "|", text, "|", sorted(set(pol.values())), sorted(set(prio.values())), len(pol))
ok0, text0 = apply_priority(0)
print(ok0, "|", text0, "|", sorted({os.sched_getscheduler(t) for t in process_thread_ids()}))
ev.set()
"""


@pytest.mark.parametrize("bad", [-1, 100, 1.5, True, "10"])
def test_bad_priority_refused_with_reason(bad: object) -> None:
    ok, text = apply_priority(bad)  # type: ignore[arg-type]
    print(text)
    assert not ok and "0..99" in text


def test_fifo_on_every_thread_then_back() -> None:
    """In a child process (this one keeps its scheduling): priority 12 on both threads, then
    SCHED_OTHER again; without the right the call reports the refusal and changes nothing."""
    out = subprocess.run(
        [sys.executable, "-c", CHILD], capture_output=True, text=True, timeout=60, env=os.environ
    )
    print(out.stdout, out.stderr[-2000:])
    assert out.returncode == 0
    first, second = out.stdout.strip().splitlines()[-2:]
    ok = first.startswith("True")
    if ok:
        assert f"[{os.SCHED_FIFO}] [12]" in first and first.endswith(" 2")
        assert second.startswith("True") and second.endswith(f"[{os.SCHED_OTHER}]")
    else:  # no CAP_SYS_NICE / rtprio limit: refused, nothing left half-applied
        assert "refused" in first and f"[{os.SCHED_OTHER}] [0]" in first


NODE_CMD = (sys.executable, "-m", "walk_control.nodes._exec", "walk_control.nodes.ik:main")


def test_bad_sched_priority_parameter_is_a_start_up_error() -> None:
    """``-p sched_priority:=150`` (range 0..99) or a string: one error line, exit code 1."""
    for value in ("150", "abc"):
        out = subprocess.run(
            [*NODE_CMD, "--ros-args", "-p", f"sched_priority:={value}"],
            capture_output=True,
            text=True,
            timeout=60,
            env=os.environ,
        )
        text = out.stdout + out.stderr
        print(value, out.returncode, [ln for ln in text.splitlines() if "error" in ln])
        assert out.returncode == 1 and "parameter error: sched_priority" in text
        assert "Traceback" not in text
