"""``/walk/step_modification`` (``nav_msgs/Path``): the Fig. 5.5 decision of tick k.

One pose per moved footstep: ``frame_id`` the foot (``l_sole`` / ``r_sole``), stamp its
touchdown sample, position its new world target (x, y); no modification → empty ``poses``
(published every tick anyway: the pattern generator waits for it in lockstep).
"""

from __future__ import annotations

from collections.abc import Iterable

from builtin_interfaces.msg import Time
from nav_msgs.msg import Path
from std_msgs.msg import Header

from walk_control.core.gait import Side
from walk_control.nodes.wire.footsteps import pose_stamped
from walk_control.nodes.wire.frames import FRAME_OF_SIDE, ODOM_FRAME, SIDE_OF_FRAME
from walk_control.nodes.wire.ranges import WORLD_EXTENT
from walk_control.nodes.wire.stamps import dt_ns, sample_of

__all__ = ["modifications_from_path", "modifications_to_path"]


def modifications_to_path(
    mods: Iterable[tuple[Side, int, tuple[float, float]]], dt: float, stamp: Time
) -> Path:
    """Each ``(side, touchdown_k, new_xy)`` as one pose (stamp = touchdown, frame = foot);
    no modification → empty ``poses`` (published every tick anyway)."""
    path = Path(header=Header(stamp=stamp, frame_id=ODOM_FRAME))
    step = dt_ns(dt)
    path.poses = [pose_stamped(k * step, FRAME_OF_SIDE[side], x, y) for side, k, (x, y) in mods]
    return path


def modifications_from_path(path: Path, dt: float) -> list[tuple[Side, int, tuple[float, float]]]:
    """``[(side, touchdown_k, new_xy)]``; ``ValueError`` on unknown frames / non-finite xy."""
    out = []
    for ps in path.poses:
        side = SIDE_OF_FRAME.get(ps.header.frame_id)
        if side is None:
            raise ValueError(f"step_modification: unknown frame_id {ps.header.frame_id!r}")
        x, y = ps.pose.position.x, ps.pose.position.y
        if not (abs(x) <= WORLD_EXTENT and abs(y) <= WORLD_EXTENT):  # NaN fails too
            raise ValueError(f"step_modification: target non-finite or beyond ±{WORLD_EXTENT} m")
        out.append((side, sample_of(ps.header.stamp, dt), (float(x), float(y))))
    return out
