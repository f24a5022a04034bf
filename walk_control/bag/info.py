"""``bag_info``: what ``nao-walk bag info`` prints (duration, start/end, topics, counts, rates)."""

from __future__ import annotations

import datetime as dt
from pathlib import Path
from typing import Any

from walk_control.bag.common import playback_qos
from walk_control.bag.reader import load_bag

__all__ = ["bag_info", "format_info"]


def _iso(ns: int) -> str:
    return dt.datetime.fromtimestamp(ns * 1e-9, tz=dt.UTC).isoformat(timespec="milliseconds")


def bag_info(path: str | Path) -> dict[str, Any]:
    """Summary of a bag as a JSON-able dict; raises ``BagError`` if the bag is damaged."""
    bag = load_bag(path, validate=False, need_rclpy=False, check_types=False, keep_data=False)
    first: dict[str, int] = {}
    last: dict[str, int] = {}
    for m in bag.messages:
        first.setdefault(m.topic, m.timestamp)
        last[m.topic] = m.timestamp
    topics = []
    for name, meta in sorted(bag.topics.items()):
        span = (last.get(name, 0) - first.get(name, 0)) * 1e-9
        reliable, latched, _ = playback_qos(meta.qos)
        topics.append(
            {
                "name": name,
                "type": meta.msgtype,
                "count": meta.count,
                "rate_hz": (meta.count - 1) / span if meta.count > 1 and span > 0 else 0.0,
                "qos": {
                    "reliability": "reliable" if reliable else "best_effort",
                    "durability": "transient_local" if latched else "volatile",
                    "publishers": len(meta.qos),
                },
            }
        )
    size = sum(p.stat().st_size for p in Path(path).rglob("*") if p.is_file())
    return {
        "path": str(bag.path),
        "storage": bag.storage,
        "files": [str(p) for p in bag.files],
        "size_bytes": size,
        "message_count": bag.message_count,
        "duration_s": (bag.end_ns - bag.start_ns) * 1e-9,
        "start_ns": bag.start_ns,
        "end_ns": bag.end_ns,
        "start_iso": _iso(bag.start_ns),
        "end_iso": _iso(bag.end_ns),
        "topics": topics,
    }


def format_info(info: dict[str, Any]) -> str:
    """The human-readable table of ``bag_info``."""
    lines = [
        f"Bag:       {info['path']}",
        f"Storage:   {info['storage']} ({', '.join(Path(f).name for f in info['files'])})",
        f"Size:      {info['size_bytes'] / 1024:.1f} KiB",
        f"Duration:  {info['duration_s']:.3f} s",
        f"Start:     {info['start_iso']} ({info['start_ns'] * 1e-9:.9f} s)",
        f"End:       {info['end_iso']} ({info['end_ns'] * 1e-9:.9f} s)",
        f"Messages:  {info['message_count']}",
        "Topics:",
    ]
    width = max((len(t["name"]) for t in info["topics"]), default=5)
    twidth = max((len(t["type"]) for t in info["topics"]), default=4)
    for t in info["topics"]:
        q = t["qos"]
        lines.append(
            f"  {t['name']:<{width}}  {t['type']:<{twidth}}  {t['count']:>7} msgs"
            f"  {t['rate_hz']:8.2f} Hz  {q['reliability']}/{q['durability']}"
        )
    return "\n".join(lines)
