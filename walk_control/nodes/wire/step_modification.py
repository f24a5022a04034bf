"""``/walk/step_modification`` (``nav_msgs/Path``): the Fig. 5.5 decision of tick k.

One pose per moved footstep: ``frame_id`` the foot (``l_sole`` / ``r_sole``), stamp its
touchdown sample, position its new world target (x, y); no modification → empty ``poses``
(published every tick anyway: the pattern generator waits for it in lockstep).

A catching step (:mod:`walk_control.core.catch_step`) follows the moved footsteps as one
pose with ``frame_id`` the foot + ``/retime`` (``l_sole/retime``), stamp its touchdown
sample, position x its new lift-off time and y its new touchdown time [s]; the pattern
generator applies it after the modifications of the same message.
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

__all__ = ["modifications_from_path", "modifications_to_path", "retimes_from_path"]

RETIME_SUFFIX = "/retime"
#: [samples] a re-timed step lands at most this far from its planned touchdown
_MAX_RETIME = 1000


def modifications_to_path(
    mods: Iterable[tuple[Side, int, tuple[float, float]]],
    dt: float,
    stamp: Time,
    retimes: Iterable[tuple[Side, int, int, int]] = (),
) -> Path:
    """Each ``(side, touchdown_k, new_xy)`` as one pose (stamp = touchdown, frame = foot),
    then each ``(side, touchdown_k, liftoff_k, new_touchdown_k)`` re-timing; nothing →
    empty ``poses`` (published every tick anyway)."""
    path = Path(header=Header(stamp=stamp, frame_id=ODOM_FRAME))
    step = dt_ns(dt)
    path.poses = [pose_stamped(k * step, FRAME_OF_SIDE[side], x, y) for side, k, (x, y) in mods]
    for side, k, lo, td in retimes:
        frame = FRAME_OF_SIDE[side] + RETIME_SUFFIX
        path.poses.append(pose_stamped(k * step, frame, lo * dt, td * dt))
    return path


def retimes_from_path(path: Path, dt: float) -> list[tuple[Side, int, int, int]]:
    """``[(side, touchdown_k, liftoff_k, new_touchdown_k)]`` of the message's re-timings;
    ``ValueError`` for times that are not samples near the touchdown."""
    out = []
    for ps in path.poses:
        frame = ps.header.frame_id
        if not frame.endswith(RETIME_SUFFIX):
            continue
        side = SIDE_OF_FRAME.get(frame[: -len(RETIME_SUFFIX)])
        if side is None:
            raise ValueError(f"step_modification: unknown frame_id {frame!r}")
        k = sample_of(ps.header.stamp, dt)
        lo_s, td_s = ps.pose.position.x, ps.pose.position.y
        if not (abs(lo_s / dt - k) <= _MAX_RETIME and abs(td_s / dt - k) <= _MAX_RETIME):
            raise ValueError("step_modification: re-timing non-finite or far from its step")
        out.append((side, k, round(lo_s / dt), round(td_s / dt)))
    return out


def modifications_from_path(path: Path, dt: float) -> list[tuple[Side, int, tuple[float, float]]]:
    """``[(side, touchdown_k, new_xy)]``; ``ValueError`` on unknown frames / non-finite xy."""
    out = []
    for ps in path.poses:
        if ps.header.frame_id.endswith(RETIME_SUFFIX):
            continue  # retimes_from_path
        side = SIDE_OF_FRAME.get(ps.header.frame_id)
        if side is None:
            raise ValueError(f"step_modification: unknown frame_id {ps.header.frame_id!r}")
        x, y = ps.pose.position.x, ps.pose.position.y
        if not (abs(x) <= WORLD_EXTENT and abs(y) <= WORLD_EXTENT):  # NaN fails too
            raise ValueError(f"step_modification: target non-finite or beyond ±{WORLD_EXTENT} m")
        out.append((side, sample_of(ps.header.stamp, dt), (float(x), float(y))))
    return out
