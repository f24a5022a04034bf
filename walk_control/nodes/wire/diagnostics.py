"""``/diagnostics`` (``diagnostic_msgs/DiagnosticArray``): one status per node with its
counters and compute-time statistics; WARN while a fault counter is non-zero."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from std_msgs.msg import Header

__all__ = ["FAULT_COUNTER_PREFIXES", "diagnostics_msg"]

#: Counters whose non-zero value makes the diagnostics status WARN (others are informative).
FAULT_COUNTER_PREFIXES = (
    "bad_",
    "sync_dropped",
    "step_errors",
    "skipped",
    "unreachable",
    "held",
    "stamp_",
    "compute_errors",
    "callback_errors",
    "input_stalls",
    "falls",
)


def diagnostics_msg(
    stamp: Time,
    name: str,
    counters: Mapping[str, int],
    stats: Mapping[str, Any],
    message: str = "",
) -> DiagnosticArray:
    """One status named ``name``: ``counters`` then the timing ``stats``."""
    warn = any(v for k, v in counters.items() if k.startswith(FAULT_COUNTER_PREFIXES))
    status = DiagnosticStatus(
        level=DiagnosticStatus.WARN if warn else DiagnosticStatus.OK,
        name=name,
        message=message or ("counters non-zero" if warn else "ok"),
        hardware_id="walk_control",
    )
    status.values = [KeyValue(key=k, value=str(v)) for k, v in counters.items()]
    for k, v in stats.items():
        status.values.append(KeyValue(key=k, value=f"{v:.4f}" if isinstance(v, float) else str(v)))
    return DiagnosticArray(header=Header(stamp=stamp), status=[status])
