"""Arrival-order counters: where a walk run depended on the order messages arrived in.

The walk is keyed to header stamps, so a lockstep replay reproduces it exactly, except where
a node's diagnostics count that an arrival order (not the stamps) decided something; those
counters turn a difference into an explained one (the replays warn with them).
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

from walk_control.bag.reader import LoadedBag, load_bag

__all__ = [
    "ORDER_COUNTERS",
    "note_status",
    "order_counters",
    "order_warnings",
    "recorded_order_counters",
]

#: Counters in the nodes' diagnostics that say an arrival order (not the stamps) decided
#: something in the recorded run, so that a replay need not reproduce it exactly.
ORDER_COUNTERS: dict[str, str] = {
    "cmd_late": "a /cmd_vel arrived after its tick was planned (the driver lagged > the lead)",
    "modification_timeouts": "a step modification did not arrive in time (wall timeout)",
    "modifications_late": "a step modification arrived late",
    "stance_from_targets": "ik answered before /walk/footsteps of its tick had arrived",
    "sync_dropped_stale": "a synchronizer dropped stale inputs",
    "sync_dropped_late": "a synchronizer dropped late inputs",
    "sync_dropped_overflow": "a synchronizer dropped inputs (overflow)",
}


def recorded_order_counters(bag: str | Path | LoadedBag) -> dict[str, int]:
    """``{"node.counter": n}`` (n > 0) of :data:`ORDER_COUNTERS` from the recording's last
    diagnostics of every node ({} without ``/diagnostics``)."""
    if not isinstance(bag, LoadedBag):
        available = load_bag(bag, need_rclpy=False, keep_data=False, validate=False).topics
        if "/diagnostics" not in available:
            return {}
        bag = load_bag(bag, ["/diagnostics"], need_rclpy=False)
    if "/diagnostics" not in bag.topics:
        return {}
    last: dict[str, dict[str, str]] = {}
    for m in bag.of_topic("/diagnostics"):
        note_status(last, bag.deserialize(m))
    return order_counters(last)


def note_status(last: dict[str, dict[str, str]], msg: Any) -> None:
    """Keep the newest key/values of every node of a DiagnosticArray (rosbags or rclpy)."""
    for status in msg.status:
        last[status.name.split(":")[0].strip()] = {kv.key: kv.value for kv in status.values}


def order_counters(last: Mapping[str, Mapping[str, str]]) -> dict[str, int]:
    """The non-zero :data:`ORDER_COUNTERS` of the nodes' newest diagnostics."""
    out: dict[str, int] = {}
    for node, values in sorted(last.items()):
        for key in ORDER_COUNTERS:
            try:
                n = int(float(values.get(key, "0")))
            except ValueError:
                continue
            if n > 0:
                out[f"{node}.{key}"] = n
    return out


def order_warnings(bag: str | Path | LoadedBag, counters: dict | None = None) -> list[str]:
    """Warnings for the arrival-order counters of the recording (``counters`` None) or of a
    replay (``counters`` given, ``bag`` unused)."""
    who = "the recording" if counters is None else "the replay"
    found = recorded_order_counters(bag) if counters is None else counters
    return [
        f"{who} has {key} = {n} ({ORDER_COUNTERS[key.split('.', 1)[1]]}): where that "
        "happened the run depended on arrival order, and replays may differ"
        for key, n in found.items()
    ]
