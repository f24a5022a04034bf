"""The walk plan as it crosses the topic ``/walk/footsteps``: foot keyframes sorted by time.

The pattern generator (5.1) owns the :class:`~walk_control.core.gait.Plan`; the
swing-leg controller (5.4) and the ZMP/IP controller (5.3) only need *where each foot is and
when it moves*. A :class:`FootTimeline` is that, ROS-free, built from a ``Plan``
(:meth:`FootTimeline.from_plan`) or from the rows of a message (:meth:`FootTimeline.from_rows`;
the ``nav_msgs/Path`` conversion is :mod:`walk_control.nodes.wire.footsteps`).

Keyframes per foot (``docs/interfaces.md``):

- the first keyframe is the foot's current support pose (time ≤ now: its last touchdown, or
  the plan's first sample for a foot that has not moved yet);
- then footsteps as *pairs*: lift-off (the pose it leaves, time = begin of its single support)
  and touchdown (the new pose, time = end of its single support). The foot is in the air
  between the two keyframes of a pair even if both poses are equal (stepping in place, 6.5).

Phase marks (extra rows ``stand`` / ``start``) give the two segment boundaries that the feet
alone do not show: the beginning of ``STAND`` (feet side by side at rest) and of ``START`` (the
weight shift onto the first stance foot). With them the timeline answers exactly what the
one-process :class:`~walk_control.core.walk_planner.WalkPlanner` answers from its ``Plan``:

- :meth:`phase` (DS / SS left / SS right) and :meth:`support_side` — in SS the stance foot; in
  DS after a touchdown the foot of the last single support ("the foot of the last phase",
  5.2); during a ``START`` weight shift the first stance foot; in ``STAND`` the left foot
  (convention of ``WalkPlanner``);
- :meth:`ground_pose` (planned ground pose ``(x, y, yaw)`` of a foot at a sample; while it is
  in the air: the pose it left) and :meth:`swing` (from, to, phase ``s ∈ [0, 1)``);
- :meth:`future_steps`: the footsteps that have not landed, for the step-modification
  candidates of Fig. 5.5 (``t0 = touchdown − k``, as ``WalkPlanner.candidates``).

Time is integer samples ``k`` (``t = k dt``), as in the pattern generator.
"""

from __future__ import annotations

import bisect
import enum
import itertools
import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass

import numpy as np

from walk_control.core.gait import OPEN_END, Footstep, Plan, SegmentKind, Side, SupportPhase
from walk_control.core.rotations import quaternion_yaw, yaw_quaternion

_SIDES = tuple(Side)  # iterating the enum class costs a generator per query (hot path)


class KeyKind(enum.Enum):
    """Role of a foot keyframe (derived from its position in the foot's sequence)."""

    SUPPORT = "support"
    LIFTOFF = "liftoff"
    TOUCHDOWN = "touchdown"


class Mark(enum.Enum):
    """Segment boundaries carried as phase marks (row ``side`` = ``None``)."""

    STAND = "stand"
    START = "start"


@dataclass(frozen=True)
class Keyframe:
    """One foot keyframe: sample ``k``, foot ``side``, ground pose ``(x, y, yaw)`` [m, rad]."""

    k: int
    side: Side
    x: float
    y: float
    yaw: float
    kind: KeyKind = KeyKind.SUPPORT

    @property
    def pose(self) -> np.ndarray:
        return np.array([self.x, self.y, self.yaw])

    @property
    def pose6(self) -> np.ndarray:
        """World 6-D pose ``(x, y, 0, 0, 0, yaw)`` (on the ground)."""
        return np.array([self.x, self.y, 0.0, 0.0, 0.0, self.yaw])


@dataclass(frozen=True)
class Swing:
    """A foot in the air at a sample: lift-off and touchdown keyframes, phase ``s = τ/T_ss``."""

    side: Side
    liftoff: Keyframe
    touchdown: Keyframe
    s: float

    @property
    def remaining(self) -> int:
        """Samples to touchdown from the queried sample."""
        n = self.touchdown.k - self.liftoff.k
        return round((1.0 - self.s) * n)


@dataclass(frozen=True)
class FutureStep:
    """A footstep that has not landed: its touchdown, the foot it is placed from (the stance
    foot of its swing) and its lift-off sample."""

    side: Side
    k_liftoff: int
    k_touchdown: int
    pose: np.ndarray  # (3,) x, y, yaw
    stance: np.ndarray  # (3,) x, y, yaw of the other foot during the swing


#: One message row: ``(side | None, k, x, y, yaw, mark | None)``; foot rows have ``mark=None``.
Row = tuple[Side | None, int, float, float, float, Mark | None]


class TimelineError(ValueError):
    """Keyframes that do not form a valid timeline (the message says why)."""


def _ground(f: Footstep) -> tuple[float, float, float]:
    return (f.x, f.y, f.yaw)


class FootTimeline:
    """Foot keyframes of both feet plus phase marks; immutable, queried by sample ``kk``."""

    def __init__(
        self,
        keyframes: Iterable[Keyframe],
        marks: Iterable[tuple[int, Mark]] = (),
        k_now: int | None = None,
    ) -> None:
        per: dict[Side, list[Keyframe]] = {Side.LEFT: [], Side.RIGHT: []}
        for kf in sorted(keyframes, key=lambda f: f.k):
            per[kf.side].append(kf)
        self._feet: dict[Side, tuple[Keyframe, ...]] = {}
        for side, keys in per.items():
            if not keys:
                raise TimelineError(f"no keyframe for the {side.name.lower()} foot")
            typed = [_with_kind(keys[0], KeyKind.SUPPORT)]
            for i, kf in enumerate(keys[1:]):
                typed.append(_with_kind(kf, KeyKind.LIFTOFF if i % 2 == 0 else KeyKind.TOUCHDOWN))
            for a, b in itertools.pairwise(typed):
                if not (b.k > a.k):
                    raise TimelineError(
                        f"{side.name.lower()} foot: keyframe times must increase ({a.k}, {b.k})"
                    )
            for kf in typed:
                if not (math.isfinite(kf.x) and math.isfinite(kf.y) and math.isfinite(kf.yaw)):
                    raise TimelineError(f"non-finite pose in keyframe {kf}")
            self._feet[side] = tuple(typed)
        self._k_of = {s: [kf.k for kf in keys] for s, keys in self._feet.items()}
        self._pair_list = {
            s: tuple((keys[i], keys[i + 1]) for i in range(1, len(keys) - 1, 2))
            for s, keys in self._feet.items()
        }
        self._marks = tuple(sorted(marks, key=lambda m: m[0]))
        self._mark_k = [m[0] for m in self._marks]
        # swings of both feet must not overlap (no flight phase)
        intervals = sorted(
            (lo.k, td.k, s) for s in Side for lo, td in self._pairs(s) if td.k > lo.k
        )
        for (_a0, a1, sa), (b0, _, sb) in itertools.pairwise(intervals):
            if b0 < a1:
                raise TimelineError(f"both feet in the air at sample {b0} ({sa.name}, {sb.name})")
        self.k_now = k_now if k_now is not None else min(keys[0].k for keys in self._feet.values())
        self._rows: list[Row] | None = None
        self._transported: FootTimeline | None = None
        self._swing_memo: dict[tuple[Side, int], Swing | None] = {}
        # future_keyframes per k: asked twice per tick (the swing leg's fast-step test and
        # its Fig. 5.5 candidates); immutable keyframes, shared by the `at` copies
        self._future_memo: dict[int, list] = {}

    def transported(self) -> FootTimeline:
        """This timeline as it arrives through ``/walk/footsteps``: each yaw sent as the unit
        quaternion ``(0, 0, sin(ψ/2), cos(ψ/2))`` (zero: the identity) and read back. The
        ROS-free loop hands this to the stages that read the message in the graph, so both
        compute with the same numbers. Memoised (``at`` copies share it)."""
        if self._transported is None:
            rows = [
                (side, k, x, y, quaternion_yaw(*yaw_quaternion(yaw)) if yaw else 0.0, mark)
                for side, k, x, y, yaw, mark in self.rows()
            ]
            self._transported = FootTimeline.from_rows(rows, k_now=self.k_now)
        return self._transported.at(self.k_now)

    def at(self, k_now: int) -> FootTimeline:
        """The same keyframes with ``k_now`` moved (a shallow copy: the timeline is immutable,
        so the copy shares its validated keyframes and rows)."""
        out = object.__new__(type(self))  # copy.copy without its reduce protocol: 3x cheaper
        out.__dict__.update(self.__dict__)
        out.k_now = int(k_now)
        return out

    # -- construction -----------------------------------------------------------------------
    @classmethod
    def from_plan(cls, plan: Plan) -> FootTimeline:
        """Keyframes and marks of every segment of ``plan`` (committed + forecast)."""
        segs = plan.segments
        first = segs[0]
        keys: list[Keyframe] = []
        for side in Side:
            f = first.foot(side)
            # a foot that never moved stands since the generator began (≤ sample 0)
            k0 = f.k_land if f.k_land is not None else min(first.k_start, 0)
            keys.append(Keyframe(min(k0, first.k_start), side, *_ground(f)))
        marks: list[tuple[int, Mark]] = []
        for seg in segs:
            if seg.kind is SegmentKind.STAND:
                marks.append((seg.k_start, Mark.STAND))
                continue
            if seg.kind is SegmentKind.START:
                marks.append((seg.k_start, Mark.START))
            if seg.swing_from is None or seg.swing_to is None:
                continue
            side = seg.swing_from.side
            keys.append(Keyframe(seg.k_ss, side, *_ground(seg.swing_from), KeyKind.LIFTOFF))
            keys.append(Keyframe(seg.k_end, side, *_ground(seg.swing_to), KeyKind.TOUCHDOWN))
        # a foot whose support keyframe equals its first lift-off time cannot happen (DS > 0);
        # marks of a STAND truncated at its start (k_end == k_start) are dropped
        marks = [
            (k, m)
            for k, m in marks
            if not (m is Mark.STAND and any(km == k and mm is Mark.START for km, mm in marks))
        ]
        return cls(keys, marks, k_now=plan.k_now)

    @classmethod
    def from_rows(cls, rows: Iterable[Row], k_now: int | None = None) -> FootTimeline:
        """From message rows ``(side | None, k, x, y, yaw, mark | None)`` (any order)."""
        keys: list[Keyframe] = []
        marks: list[tuple[int, Mark]] = []
        for side, k, x, y, yaw, mark in rows:
            if mark is not None:
                marks.append((int(k), mark))
            elif side is None:
                raise TimelineError(f"row at sample {k} has neither a foot nor a mark")
            else:
                keys.append(Keyframe(int(k), Side(side), float(x), float(y), float(yaw)))
        return cls(keys, marks, k_now=k_now)

    def rows(self) -> list[Row]:
        """Rows sorted by time (foot keyframes and marks), for the message."""
        if self._rows is None:
            self._rows = self._sorted_rows()
        return list(self._rows)

    def _sorted_rows(self) -> list[Row]:
        out: list[tuple[int, int, Row]] = []
        for side in Side:
            for kf in self._feet[side]:
                out.append((kf.k, 0, (side, kf.k, kf.x, kf.y, kf.yaw, None)))
        for k, m in self._marks:
            out.append((k, 1, (None, k, 0.0, 0.0, 0.0, m)))
        out.sort(key=lambda r: (r[0], r[1]))
        return [r[2] for r in out]

    # -- queries -------------------------------------------------------------------------------
    def keyframes(self, side: Side) -> tuple[Keyframe, ...]:
        return self._feet[side]

    @property
    def marks(self) -> tuple[tuple[int, Mark], ...]:
        return self._marks

    @property
    def end(self) -> int:
        """Last sample the timeline describes for certain (last keyframe or mark; a final
        ``STAND`` mark makes it open: :data:`OPEN_END`)."""
        if self._marks and self._marks[-1][1] is Mark.STAND:
            last_foot = max(keys[-1].k for keys in self._feet.values())
            if self._marks[-1][0] >= last_foot:
                return OPEN_END
        return max([keys[-1].k for keys in self._feet.values()] + self._mark_k)

    def _pairs(self, side: Side) -> tuple[tuple[Keyframe, Keyframe], ...]:
        """(lift-off, touchdown) keyframe pairs of the foot, in time order."""
        return self._pair_list[side]

    def _last_at(self, side: Side, kk: int) -> int:
        """Index of the foot's last keyframe with ``k <= kk`` (0 if none)."""
        return max(bisect.bisect_right(self._k_of[side], kk) - 1, 0)

    def swing(self, side: Side, kk: int) -> Swing | None:
        """The foot's swing at sample ``kk`` (lift-off ≤ kk < touchdown), else ``None``."""
        # memoised: asked ~8 times per tick for the same few samples (phase, support side,
        # feet, the stages); the timeline and its Swing results are immutable
        if side.__class__ is Side:
            key = (side, kk)
            memo = self._swing_memo
            if key in memo:
                return memo[key]
            if len(memo) >= 256:
                memo.clear()
            memo[key] = out = self._swing(side, kk)
            return out
        return self._swing(side, kk)

    def _swing(self, side: Side, kk: int) -> Swing | None:
        keys = self._feet[side]
        i = self._last_at(side, kk)
        kf = keys[i]
        if kf.kind is not KeyKind.LIFTOFF or i + 1 >= len(keys) or kk < kf.k:
            return None
        td = keys[i + 1]
        s = (kk - kf.k) / max(td.k - kf.k, 1)
        return Swing(side, kf, td, s)

    def ground_keyframe(self, side: Side, kk: int) -> Keyframe:
        """The foot's keyframe in effect at ``kk`` (its ground pose; in the air the lift-off)."""
        return self._feet[side][self._last_at(side, kk)]

    def ground_pose(self, side: Side, kk: int) -> np.ndarray:
        """Planned ground pose ``(x, y, yaw)`` at ``kk``; in the air the pose it left."""
        return self.ground_keyframe(side, kk).pose

    def ground_pose6(self, side: Side, kk: int) -> np.ndarray:
        return self.ground_keyframe(side, kk).pose6

    def phase(self, kk: int) -> SupportPhase:
        """DS, or SS on the foot that is not in the air (5.1)."""
        if self.swing(Side.LEFT, kk) is not None:
            return SupportPhase.RIGHT
        if self.swing(Side.RIGHT, kk) is not None:
            return SupportPhase.LEFT
        return SupportPhase.DOUBLE

    def phases(self, k0: int, n: int) -> np.ndarray:
        """:class:`SupportPhase` values for samples ``k0 .. k0 + n``."""
        return np.array([int(self.phase(kk)) for kk in range(k0, k0 + n + 1)])

    def _mark_at(self, kk: int) -> tuple[int, Mark] | None:
        i = bisect.bisect_right(self._mark_k, kk) - 1
        return self._marks[i] if i >= 0 else None

    def _last_touchdown(self, kk: int) -> Keyframe | None:
        """Latest landing at or before ``kk``; a foot's first (support) keyframe counts as
        its landing (a foot that never moved has it at or before sample 0)."""
        best: Keyframe | None = None
        for side in _SIDES:
            keys = self._feet[side]
            i = self._last_at(side, kk)
            while i > 0 and keys[i].kind is not KeyKind.TOUCHDOWN:
                i -= 1
            kf = keys[i]
            if kf.k <= kk and (best is None or kf.k > best.k):
                best = kf
        return best

    def _next_liftoff(self, kk: int) -> Keyframe | None:
        best: Keyframe | None = None
        for side in _SIDES:
            for lo, _ in self._pairs(side):
                if lo.k > kk:
                    if best is None or lo.k < best.k:
                        best = lo
                    break
        return best

    def is_standing(self, kk: int) -> bool:
        """``True`` in a ``STAND`` segment (at rest, no step planned before the next mark)."""
        mark = self._mark_at(kk)
        if mark is None or mark[1] is not Mark.STAND:
            return False
        td = self._last_touchdown(kk)
        return td is None or td.k <= mark[0]

    def support_side(self, kk: int) -> Side:
        """Stance foot at ``kk``; in DS the foot of the last SS, in ``START`` the first stance
        foot, in ``STAND`` the left foot (as ``WalkPlanner``)."""
        ph = self.phase(kk)
        if ph is SupportPhase.LEFT:
            return Side.LEFT
        if ph is SupportPhase.RIGHT:
            return Side.RIGHT
        mark = self._mark_at(kk)
        td = self._last_touchdown(kk)
        if mark is not None and (td is None or td.k <= mark[0]):
            if mark[1] is Mark.STAND:
                return Side.LEFT
            lo = self._next_liftoff(kk)
            if lo is not None:
                return lo.side.other
        if td is not None:
            return td.side.other
        return Side.LEFT

    def touchdown_at(self, kk: int) -> bool:
        """A foot lands at exactly ``kk`` (first sample of a DS after a step)."""
        for side in _SIDES:
            keys = self._feet[side]
            i = self._last_at(side, kk)
            if keys[i].k == kk and keys[i].kind is KeyKind.TOUCHDOWN:
                return True
        return False

    def feet(self, kk: int) -> tuple[np.ndarray, np.ndarray, Swing | None]:
        """Ground poses (left, right) 6-D at ``kk`` and the swing (``None`` in DS). The swing
        foot's entry is its lift-off pose; its trajectory is the swing-leg controller's."""
        sw = self.swing(Side.LEFT, kk) or self.swing(Side.RIGHT, kk)
        return self.ground_pose6(Side.LEFT, kk), self.ground_pose6(Side.RIGHT, kk), sw

    def future_keyframes(
        self, k: int, limit: int | None = None
    ) -> list[tuple[Keyframe, Keyframe, Keyframe]]:
        """``(lift-off, touchdown, stance)`` keyframes of :meth:`future_steps` (the stance
        foot's keyframe at lift-off), without building arrays."""
        memo = self._future_memo
        out = memo.get(k)
        if out is None:
            if len(memo) >= 64:
                memo.clear()
            memo[k] = out = self._future_keyframes(k)
        return out[:limit]  # a new list

    def _future_keyframes(self, k: int) -> list[tuple[Keyframe, Keyframe, Keyframe]]:
        pending = [(td.k, lo, td) for side in _SIDES for lo, td in self._pairs(side) if td.k > k]
        pending.sort(key=lambda p: p[0])  # stable: left before right at equal touchdowns
        out = []
        for _, lo, td in pending:
            other = td.side.other
            out.append((lo, td, self._feet[other][self._last_at(other, lo.k)]))
        return out

    def future_steps(self, k: int, limit: int | None = None) -> list[FutureStep]:
        """Footsteps with touchdown after ``k``, in order of touchdown (step 0 first); only
        the first ``limit`` if given (Fig. 5.5 tries ``i_max`` of them)."""
        return [
            FutureStep(td.side, lo.k, td.k, td.pose, stance.pose)
            for lo, td, stance in self.future_keyframes(k, limit)
        ]

    def __repr__(self) -> str:
        n = sum(len(v) for v in self._feet.values())
        return f"FootTimeline(k_now={self.k_now}, keyframes={n}, marks={len(self._marks)})"


def _with_kind(kf: Keyframe, kind: KeyKind) -> Keyframe:
    return kf if kf.kind is kind else Keyframe(kf.k, kf.side, kf.x, kf.y, kf.yaw, kind)


def rows_equal(a: Sequence[Row], b: Sequence[Row], tol: float = 0.0) -> bool:
    """Row lists equal (poses within ``tol``)."""
    if len(a) != len(b):
        return False
    for ra, rb in zip(a, b, strict=True):
        if ra[0] != rb[0] or ra[1] != rb[1] or ra[5] != rb[5]:
            return False
        if any(abs(float(u) - float(v)) > tol for u, v in zip(ra[2:5], rb[2:5], strict=True)):
            return False
    return True


__all__ = [
    "FootTimeline",
    "FutureStep",
    "KeyKind",
    "Keyframe",
    "Mark",
    "Row",
    "Swing",
    "TimelineError",
    "rows_equal",
]
