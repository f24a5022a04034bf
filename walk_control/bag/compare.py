"""``compare_bags``: one topic of two bags, messages matched by header stamp, field by field.

For open-loop replay of the walk nodes: record joint commands with the simulator, replay the
sensor topics into the nodes alone, record again, compare. JointState-like messages are
compared per joint name (``position[LHipRoll]``), so a different joint order is no difference.
"""

from __future__ import annotations

import math
from collections import defaultdict
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from walk_control.bag.common import BagError, abs_diff, flatten, stamp_ns
from walk_control.bag.reader import LoadedBag, load_bag

__all__ = ["CompareReport", "compare_bags"]


@dataclass
class CompareReport:
    """Result of a comparison; ``ok`` iff everything matched within ``tolerance``."""

    topic: str
    topic_b: str
    tolerance: float
    matched_by: str  # "header.stamp" or "index"
    count_a: int = 0
    count_b: int = 0
    matched: int = 0
    unmatched_a: int = 0
    unmatched_b: int = 0
    max_abs_diff: float = 0.0
    worst_field: str = ""
    field_max_abs_diff: dict[str, float] = field(default_factory=dict)
    non_numeric_mismatches: dict[str, int] = field(default_factory=dict)
    missing_fields: dict[str, int] = field(default_factory=dict)
    # the earliest matched message (by stamp) that differs beyond the tolerance
    first_difference: dict[str, Any] = field(default_factory=dict)

    @property
    def ok(self) -> bool:
        return (
            self.unmatched_a == 0
            and self.unmatched_b == 0
            and not self.non_numeric_mismatches
            and not self.missing_fields
            and not (self.max_abs_diff > self.tolerance)
        )

    def to_json(self) -> dict[str, Any]:
        out = asdict(self)
        out["ok"] = self.ok
        out["max_abs_diff"] = _finite(self.max_abs_diff)
        out["field_max_abs_diff"] = {k: _finite(v) for k, v in self.field_max_abs_diff.items()}
        return out


def _finite(x: float) -> float | str:
    return x if math.isfinite(x) else str(x)


def _keyed(bag: LoadedBag, topic: str) -> tuple[dict[tuple[int, int], dict[str, Any]], str]:
    """Flattened messages keyed by (header stamp, occurrence) or (index, 0) without header."""
    out: dict[tuple[int, int], dict[str, Any]] = {}
    seen: dict[int, int] = defaultdict(int)
    by = "header.stamp"
    for i, m in enumerate(bag.of_topic(topic)):
        obj = bag.deserialize(m)
        stamp = stamp_ns(obj)
        if stamp is None:
            by = "index"
            key = (i, 0)
        else:
            key = (stamp, seen[stamp])
            seen[stamp] += 1
        out[key] = flatten(obj)
    return out, by


def _where(report: CompareReport, key: tuple[int, int], name: str, what: Any) -> dict[str, Any]:
    by = "stamp_ns" if report.matched_by == "header.stamp" else "index"
    return {by: key[0], "occurrence": key[1], "field": name, "difference": _json_value(what)}


def _json_value(x: Any) -> Any:
    return _finite(x) if isinstance(x, float) else x


def compare_bags(
    a: str | Path | LoadedBag,
    b: str | Path | LoadedBag,
    topic: str,
    *,
    tolerance: float = 1e-9,
    topic_b: str | None = None,
) -> CompareReport:
    """Compare ``topic`` of bag ``a`` with ``topic_b`` (default the same) of bag ``b``."""
    if not (tolerance >= 0.0):
        raise BagError(f"tolerance {tolerance!r}: must be >= 0")
    topic_b = topic_b or topic
    bag_a = a if isinstance(a, LoadedBag) else load_bag(a, [topic], need_rclpy=False)
    bag_b = b if isinstance(b, LoadedBag) else load_bag(b, [topic_b], need_rclpy=False)
    for bag, t in ((bag_a, topic), (bag_b, topic_b)):
        if t not in bag.topics:
            raise BagError(f"{bag.path}: topic {t} not readable ({bag.skipped.get(t, 'absent')})")
    type_a, type_b = bag_a.topics[topic].msgtype, bag_b.topics[topic_b].msgtype
    if type_a != type_b:
        raise BagError(f"{bag_a.path}:{topic} is {type_a} but {bag_b.path}:{topic_b} is {type_b}")
    msgs_a, by_a = _keyed(bag_a, topic)
    msgs_b, by_b = _keyed(bag_b, topic_b)
    report = CompareReport(
        topic=topic,
        topic_b=topic_b,
        tolerance=tolerance,
        matched_by=by_a if by_a == by_b else "index",
        count_a=len(msgs_a),
        count_b=len(msgs_b),
    )
    common = msgs_a.keys() & msgs_b.keys()
    report.matched = len(common)
    report.unmatched_a = len(msgs_a) - len(common)
    report.unmatched_b = len(msgs_b) - len(common)
    fmax: dict[str, float] = {}
    for key in sorted(common):
        fa, fb = msgs_a[key], msgs_b[key]
        for name in sorted(fa.keys() | fb.keys()):
            if name not in fa or name not in fb:
                report.missing_fields[name] = report.missing_fields.get(name, 0) + 1
                continue
            d = abs_diff(fa[name], fb[name])
            if d is None:
                if fa[name] != fb[name]:
                    report.non_numeric_mismatches[name] = (
                        report.non_numeric_mismatches.get(name, 0) + 1
                    )
                    if not report.first_difference:
                        report.first_difference = _where(report, key, name, str(fa[name]))
                continue
            if d > fmax.get(name, -1.0):
                fmax[name] = d
            if d > tolerance and not report.first_difference:
                report.first_difference = _where(report, key, name, d)
    report.field_max_abs_diff = dict(sorted(fmax.items()))
    if fmax and max(fmax.values()) > 0.0:
        report.worst_field = max(fmax, key=lambda k: fmax[k])
        report.max_abs_diff = fmax[report.worst_field]
    return report
