"""Opt-in timing trace of the sensor-to-command chain (``WALK_TRACE=DIR``), ROS-free.

Each process appends ``(event, tick stamp [ns], CLOCK_MONOTONIC [ns])`` at the chain's
hand-over points (bridge: sensors out, command in; each walk node: inputs in, tick fired,
output out) and writes ``DIR/trace-<pid>.json`` at exit. CLOCK_MONOTONIC is one clock for
every process on the machine, so ``nao-walk trace DIR`` can split the latency into hops.
Off (the default) an event costs one attribute test.
"""

from __future__ import annotations

import atexit
import json
import os
import time
from pathlib import Path

_DIR = os.environ.get("WALK_TRACE") or None
ENABLED = _DIR is not None
_events: list[tuple[str, int, int]] = []
_MAX_EVENTS = 2_000_000  # ~50 events per tick: > 6 h of 100 Hz ticks


def mark(event: str, stamp_ns: int, topic: str = "") -> None:
    """Record ``event`` (+ ``topic``: ``"ik.in" + "/imu"``) for the tick stamped ``stamp_ns``
    now; a no-op unless enabled (the name is joined only then)."""
    if ENABLED and len(_events) < _MAX_EVENTS:
        _events.append((event + topic, stamp_ns, time.monotonic_ns()))


def _dump() -> None:
    if not _events or _DIR is None:
        return
    out = Path(_DIR)
    out.mkdir(parents=True, exist_ok=True)
    path = out / f"trace-{os.getpid()}.json"
    path.write_text(json.dumps({"pid": os.getpid(), "events": _events}))


if ENABLED:
    atexit.register(_dump)
