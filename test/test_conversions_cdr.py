"""``/walk/footsteps`` read straight from CDR (``timeline_from_cdr``) gives the same timeline as
the deserialized message (``timeline_from_path``), and bad bytes are a ``TimelineError``."""

from __future__ import annotations

import math
import time

import numpy as np
import pytest
from nav_msgs.msg import Path
from rclpy.serialization import deserialize_message, serialize_message

from walk_control.core.foot_timeline import TimelineError
from walk_control.core.stages import PatternStage, load_walk_params
from walk_control.nodes.wire.footsteps import (
    FootstepsCache,
    timeline_from_cdr,
    timeline_from_path,
    timeline_to_path,
)
from walk_control.nodes.wire.stamps import sample_time

DT = 0.01


def _walk_paths(n: int = 600) -> list[Path]:
    """Footsteps of a walk with forward, sideways and turning commands (marks, yaw, both feet)."""
    stage = PatternStage(load_walk_params())
    cache = FootstepsCache()
    out = []
    for k in range(n):
        cmd = (0.1, 0.0, 0.0) if k < 200 else (0.0, 0.05, 0.0) if k < 400 else (0.0, 0.0, 0.3)
        _, timeline = stage.tick(k, cmd, None)
        if k % 7 == 0:
            out.append(timeline_to_path(timeline, DT, sample_time(k, DT), cache))
    return out


def test_same_timeline_as_the_message() -> None:
    paths = _walk_paths()
    t_obj = t_cdr = 0.0
    for path in paths:
        data = serialize_message(path)
        t0 = time.perf_counter()
        a = timeline_from_path(deserialize_message(data, Path), DT)
        t1 = time.perf_counter()
        b = timeline_from_cdr(data, DT)
        t2 = time.perf_counter()
        t_obj, t_cdr = t_obj + t1 - t0, t_cdr + t2 - t1
        assert a.rows() == b.rows() and a.k_now == b.k_now
    n = len(paths)
    sizes = [len(p.poses) for p in paths]
    print(
        f"{n} footsteps messages ({min(sizes)}-{max(sizes)} poses): deserialized + rows "
        f"{1e6 * t_obj / n:.0f} us, from CDR {1e6 * t_cdr / n:.0f} us"
    )


def test_bad_bytes_are_a_timeline_error() -> None:
    data = serialize_message(_walk_paths(60)[-1])
    for bad in (data[: len(data) // 2], data[:10], b"\x00\x01\x00\x00" + b"\xff" * 40):
        with pytest.raises(TimelineError):
            timeline_from_cdr(bad, DT)
    path = _walk_paths(60)[-1]
    path.poses[1].pose.position.x = math.nan
    with pytest.raises(TimelineError, match="non-finite"):
        timeline_from_cdr(serialize_message(path), DT)
    path.poses[1].pose.position.x = 0.0
    path.poses[1].header.frame_id = "elbow"
    with pytest.raises(TimelineError, match="unknown frame_id 'elbow'"):
        timeline_from_cdr(serialize_message(path), DT)
    assert np.isfinite(timeline_from_path(_walk_paths(60)[-1], DT).k_now)
