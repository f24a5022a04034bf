"""Per-stamp series of two walk runs compared field by field (CoM, joint commands, true CoM).

In lockstep the walk is a function of the header stamps, so two runs are compared stamp by
stamp: the first message per stamp of each, every named number, NaN counting as the largest
difference.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from walk_control.bag.common import stamp_ns
from walk_control.bag.reader import LoadedBag, load_bag

__all__ = [
    "SeriesDiff",
    "compare_series",
    "compare_walk_bags",
    "first_per_stamp",
    "joint_positions",
    "walk_series",
]


@dataclass
class SeriesDiff:
    """Two per-stamp series of named numbers compared (first message per stamp each)."""

    name: str
    matched: int = 0
    unmatched_a: int = 0
    unmatched_b: int = 0
    max_abs_diff: float = 0.0
    worst_field: str = ""
    field_max_abs_diff: dict[str, float] = field(default_factory=dict)
    missing_fields: int = 0
    first_difference: dict[str, Any] = field(default_factory=dict)
    tolerance: float = 0.0

    @property
    def ok(self) -> bool:
        return (
            self.matched > 0
            and self.missing_fields == 0
            and not (self.max_abs_diff > self.tolerance)  # NaN differs
        )

    def to_json(self) -> dict[str, Any]:
        out = asdict(self)
        out["ok"] = self.ok
        fin = lambda x: x if math.isfinite(x) else str(x)  # noqa: E731
        out["max_abs_diff"] = fin(self.max_abs_diff)
        out["field_max_abs_diff"] = {k: fin(v) for k, v in self.field_max_abs_diff.items()}
        return out

    def line(self) -> str:
        first = self.first_difference
        where = (
            f", first difference at t = {first['stamp_ns'] * 1e-9:.2f} s ({first['field']})"
            if first
            else ""
        )
        return (
            f"{self.name}: {self.matched} common stamps, unmatched {self.unmatched_a} recorded "
            f"/ {self.unmatched_b} replayed, max |diff| {self.max_abs_diff:.3g}"
            f"{f' ({self.worst_field})' if self.worst_field else ''}{where}"
        )


def compare_series(
    name: str,
    a: Mapping[int, Mapping[str, float]],
    b: Mapping[int, Mapping[str, float]],
    tolerance: float = 0.0,
    stamps: Iterable[int] | None = None,
) -> SeriesDiff:
    """Field by field over the common stamps (``stamps``: restrict to these)."""
    keys_a, keys_b = set(a), set(b)
    if stamps is not None:
        allowed = set(stamps)
        keys_a &= allowed
        keys_b &= allowed
    common = sorted(keys_a & keys_b)
    out = SeriesDiff(name, len(common), len(keys_a) - len(common), len(keys_b) - len(common))
    out.tolerance = tolerance
    fmax: dict[str, float] = {}
    for s in common:
        fa, fb = a[s], b[s]
        for f in sorted(fa.keys() | fb.keys()):
            if f not in fa or f not in fb:
                out.missing_fields += 1
                continue
            d = abs(fa[f] - fb[f])
            if not (d <= fmax.get(f, -1.0)):  # NaN counts as the largest difference
                fmax[f] = d if not math.isnan(d) else math.inf
            if not (d <= tolerance) and not out.first_difference:
                out.first_difference = {"stamp_ns": s, "field": f, "difference": float(d)}
    out.field_max_abs_diff = dict(sorted(fmax.items()))
    if fmax:
        out.worst_field = max(fmax, key=lambda k: fmax[k])
        out.max_abs_diff = fmax[out.worst_field]
        if out.max_abs_diff == 0.0:
            out.worst_field = ""
    return out


def first_per_stamp(bag: LoadedBag, topic: str) -> dict[int, Any]:
    """The first deserialized message of ``topic`` per header stamp."""
    out: dict[int, Any] = {}
    for m in bag.of_topic(topic):
        obj = bag.deserialize(m)
        s = stamp_ns(obj)
        if s is not None and s not in out:
            out[s] = obj
    return out


def joint_positions(msgs: Mapping[int, Any]) -> dict[int, dict[str, float]]:
    """JointState-like messages per stamp as ``{name: position}``."""
    return {
        s: dict(zip(m.name, (float(p) for p in m.position), strict=False)) for s, m in msgs.items()
    }


def walk_series(bag: LoadedBag) -> dict[str, dict[int, dict[str, float]]]:
    """CoM (controller state), joint commands and (if recorded) true CoM per stamp."""
    out: dict[str, dict[int, dict[str, float]]] = {}
    if "/walk/controller_state" in bag.topics:
        state = joint_positions(first_per_stamp(bag, "/walk/controller_state"))
        out["com"] = {s: {k: v[k] for k in ("com_x", "com_y") if k in v} for s, v in state.items()}
    if "/joint_commands" in bag.topics:
        out["joint_commands"] = joint_positions(first_per_stamp(bag, "/joint_commands"))
    if "/sim/ground_truth/com" in bag.topics:
        out["true_com"] = {
            s: {"x": m.point.x, "y": m.point.y, "z": m.point.z}
            for s, m in first_per_stamp(bag, "/sim/ground_truth/com").items()
        }
    return out


def compare_walk_bags(
    recorded: str | Path | LoadedBag, replayed: str | Path | LoadedBag, tolerance: float = 0.0
) -> dict[str, SeriesDiff]:
    """CoM, joint commands and true CoM of two walk bags by header stamp."""
    topics = ("/walk/controller_state", "/joint_commands", "/sim/ground_truth/com")

    def load(b: str | Path | LoadedBag) -> LoadedBag:
        if isinstance(b, LoadedBag):
            return b
        available = load_bag(b, need_rclpy=False, keep_data=False, validate=False).topics
        return load_bag(b, [t for t in topics if t in available], need_rclpy=False)

    sa, sb = walk_series(load(recorded)), walk_series(load(replayed))
    return {
        name: compare_series(name, sa[name], sb[name], tolerance)
        for name in ("com", "joint_commands", "true_com")
        if name in sa and name in sb
    }
