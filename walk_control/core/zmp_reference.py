"""Reference ZMP generation (dissertation 5.2), one segment (DS + SS) at a time.

Per segment (see :mod:`walk_control.core.pattern_generator`), with ``s ∈ [0, 1)`` the phase of
the sample within DS or SS (the dissertation's ``k = 0 .. T/Δt − 1``):

- **SS on stance foot F**, in F's frame: sagittal ``x(τ) = x_0 + ṗ_ss τ`` with
  ``ṗ_ss = sign(v_x) min(|v_x|, l_f / T_ss)`` (5.2, first equation) and ``x_0`` such that
  the motion is centred on ``zmp_offset_x`` (at full speed it runs over the whole usable length
  ``l_f``, i.e. from the rear to the front end — the dissertation's ``F_SS^x``);
  lateral: cubic Bézier curve of four free control points ``p1..p4`` (Fig. 5.2), given
  *inwards* (towards the other foot) so that both feet use the same numbers.
- **DS from foot P (previous stance) to F**, in P's frame ("the foot of the last phase", 5.2):
  sagittal: linear from ``p4`` to ``p5`` — for a step of length ``(T_ss + T_ds) v_x`` this is
  the remainder velocity ``ṗ_ds = ((T_ss + T_ds) v_x − T_ss ṗ_ss) / T_ds`` (5.2); lateral:
  Bézier ``(p4, p1', p2', p5)`` with ``p1' = p2'`` midway between the feet.
- **Rotation** (Fig. 5.3): every curve is built in the frame of its stance foot (DS: the previous
  one) and rotated with it about its origin. We use the stance foot's yaw for "the torso's
  angle" — the torso is planned midway between the feet, and the foot is the pivot.
- START / STOP: smooth weight shift ``(a, a, b, b)`` (cubic, zero slope at both ends) from the
  rest point to ``p5`` of the first stance foot, resp. from ``p4`` of the last one back to the
  midpoint of the feet; STAND: the rest point.

Step modification (4.3): if the footstep landing at the start of segment ``j`` carries a
modification ``m`` (``Footstep.mod``), segment ``j`` is computed with the *previous* foot shifted
by ``m`` too, so the whole reference from segment ``j``'s first sample on is the unmodified one
plus ``m`` — exactly eq. 4.9/4.10 with ``T + t0`` = that sample. Later segments inherit ``m``
because their feet were planned from the modified one.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from walk_control.core.gait import Footstep, Plan, Segment, SegmentKind, Side, SupportPhase
from walk_control.core.params import ParameterError, from_mapping, require_finite, walk_section

SECTION = "pattern_generator"
PREFIX = "zmp."


@dataclass(frozen=True)
class ZmpParams:
    """ZMP-reference shape (5.2) and the support polygon used for checks. Sole-frame units [m].

    The default support rectangle is the Nao's FSR rectangle (conservative; the sole is larger):
    x from the heel sensors to the toe sensors, y from the inner to the outer sensors.
    """

    foot_usable_length: float = field(
        default=0.08, metadata={"doc": "[m] l_f of 5.2: the SS ZMP travels at most this far"}
    )
    zmp_offset_x: float = field(
        default=0.02, metadata={"doc": "[m] centre of the SS sagittal motion in the sole frame"}
    )
    lateral_control_points: tuple[float, ...] = field(
        default=(0.010, -0.004, -0.004, 0.010), metadata={"doc": "p1..p4 inwards"}
    )
    support_x_min: float = field(
        default=-0.030, metadata={"doc": "[m] support polygon in the sole frame (checks, tests)"}
    )
    support_x_max: float = field(default=0.070, metadata={"doc": "[m] toe end of the support box"})
    support_y_inner: float = field(default=0.019, metadata={"doc": "[m] towards the other foot"})
    support_y_outer: float = field(default=0.030, metadata={"doc": "[m] away from the other foot"})

    def __post_init__(self) -> None:
        if not (self.foot_usable_length > 0) or not np.isfinite(self.foot_usable_length):
            raise ParameterError(
                f"foot_usable_length must be finite > 0, got {self.foot_usable_length!r}"
            )
        require_finite("zmp_offset_x", self.zmp_offset_x)
        if len(self.lateral_control_points) != 4:
            raise ParameterError(
                "lateral_control_points must have 4 entries (p1..p4, cubic Bézier, Fig. 5.2), "
                f"got {self.lateral_control_points!r}"
            )
        require_finite("lateral_control_points", self.lateral_control_points)
        for name in ("support_x_min", "support_x_max", "support_y_inner", "support_y_outer"):
            require_finite(name, getattr(self, name))
        if not (self.support_x_min < self.support_x_max):
            raise ParameterError("support_x_min must be < support_x_max")
        if not (self.support_y_inner + self.support_y_outer > 0):
            raise ParameterError("support_y_inner + support_y_outer must be > 0")


def bezier3(p0: float, p1: float, p2: float, p3: float, s: np.ndarray) -> np.ndarray:
    """Cubic Bézier curve (Bernstein form), ``s ∈ [0, 1]``."""
    s = np.asarray(s, dtype=float)
    u = 1.0 - s
    return u**3 * p0 + 3 * u**2 * s * p1 + 3 * u * s**2 * p2 + s**3 * p3


def _ease(a: np.ndarray, b: np.ndarray, s: np.ndarray) -> np.ndarray:
    """Bézier ``(a, a, b, b)`` per axis: weight shift with zero slope at both ends."""
    w = bezier3(0.0, 0.0, 1.0, 1.0, s)[:, None]
    return (1 - w) * a[None, :] + w * b[None, :]


class ZmpReference:
    """Evaluates the reference ZMP of a :class:`Plan` for any samples (5.2)."""

    def __init__(self, params: ZmpParams | None = None, t_ss: float = 0.3, dt: float = 0.01):
        self.params = params or ZmpParams()
        self.t_ss = t_ss
        self.dt = dt
        self._cache: dict[Segment, tuple[np.ndarray, np.ndarray]] = {}
        # the same segment object again (committed segments live across ticks): found by
        # identity, without hashing all its fields (measured: the hash was ~2 % of a tick)
        self._by_id: dict[int, tuple[Segment, tuple[np.ndarray, np.ndarray]]] = {}

    # -- shapes in the foot frame -------------------------------------------------------------
    def ss_velocity(self, v_x: float) -> float:
        """``ṗ_ss = sign(v_x) min(|v_x|, l_f / T_ss)`` (5.2)."""
        lim = self.params.foot_usable_length / self.t_ss
        return float(np.sign(v_x) * min(abs(v_x), lim))

    def _ss_local(self, side: Side, v_x: float, s: np.ndarray) -> np.ndarray:
        """SS curve in the stance foot's frame, ``s = τ / T_ss``."""
        pd = self.ss_velocity(v_x)
        x = self.params.zmp_offset_x + pd * self.t_ss * (s - 0.5)
        inward = -int(side)  # left foot: inside is −y
        q = self.params.lateral_control_points
        y = inward * bezier3(q[0], q[1], q[2], q[3], s)
        return np.stack([x, y], axis=-1)

    def ss_start(self, foot: Footstep, v_x: float) -> np.ndarray:
        """``p1`` (resp. ``p5``) of a SS on ``foot``, world."""
        return foot.to_world(self._ss_local(foot.side, v_x, np.array([0.0]))[0])

    def ss_end(self, foot: Footstep, v_x: float) -> np.ndarray:
        """``p4`` (resp. ``p8``) of a SS on ``foot``, world."""
        return foot.to_world(self._ss_local(foot.side, v_x, np.array([1.0]))[0])

    # -- segments ------------------------------------------------------------------------------
    def segment_reference(self, seg: Segment, k: np.ndarray) -> np.ndarray:
        """Reference ZMP (len(k), 2) of ``seg`` at samples ``k`` (all inside ``seg``)."""
        k = np.asarray(k)
        prev_vx = seg.prev_vx
        out = np.empty((len(k), 2))
        ds = k < seg.k_ss
        n_ds = max(seg.k_ss - seg.k_start, 1)
        s_ds = (k[ds] - seg.k_start) / n_ds
        if seg.kind is SegmentKind.STAND:
            out[:] = np.asarray(seg.rest)
            return out
        if seg.kind is SegmentKind.START:
            assert seg.stance is not None
            a = np.asarray(seg.rest)
            b = self.ss_start(seg.stance, seg.velocity[0])
            out[ds] = _ease(a, b, s_ds)
        elif seg.kind is SegmentKind.STOP:
            assert seg.landed is not None
            landed = seg.landed
            prev = seg.foot(landed.side.other).shifted(np.asarray(landed.mod))
            a = self.ss_end(prev, prev_vx)
            b = np.asarray(seg.rest)
            out[ds] = _ease(a, b, s_ds)
        else:
            assert seg.stance is not None and seg.landed is not None
            stance = seg.stance
            prev = seg.foot(stance.side.other).shifted(np.asarray(stance.mod))
            p4 = prev.to_local(self.ss_end(prev, prev_vx))
            p5 = prev.to_local(self.ss_start(stance, seg.velocity[0]))
            mid = 0.5 * prev.to_local(stance.xy)  # p1' = p2': midway between the sole origins
            x = p4[0] + (p5[0] - p4[0]) * s_ds
            y = bezier3(p4[1], mid[1], mid[1], p5[1], s_ds)  # P_ds = (p4, p1', p2', p5)
            out[ds] = prev.to_world(np.stack([x, y], axis=-1))
        ss = ~ds
        if np.any(ss):
            assert seg.stance is not None
            s_ss = (k[ss] - seg.k_ss) / max(seg.k_end - seg.k_ss, 1)
            local = self._ss_local(seg.stance.side, seg.velocity[0], s_ss)
            out[ss] = seg.stance.to_world(local)
        return out

    def window(
        self, plan: Plan, k0: int | None = None, n: int = 100
    ) -> tuple[np.ndarray, np.ndarray]:
        """Reference ZMP for samples ``k0 .. k0 + n`` → ``(ref (n+1, 2), phase (n+1,))``.

        ``ref`` in world x, y [m]; ``phase`` holds :class:`SupportPhase` values.
        """
        k0 = plan.k_now if k0 is None else k0
        if k0 < plan.segments[0].k_start or k0 + n >= plan.segments[-1].k_end:
            raise ValueError(f"samples {k0}..{k0 + n} are not covered by the plan")
        ref = np.empty((n + 1, 2))
        phase = np.empty(n + 1, dtype=int)
        for seg in plan.segments:
            a, b = max(seg.k_start, k0), min(seg.k_end, k0 + n + 1)
            if a >= b:
                continue
            if seg.kind is SegmentKind.STAND:
                ref[a - k0 : b - k0] = np.asarray(seg.rest)
                phase[a - k0 : b - k0] = int(SupportPhase.DOUBLE)
                continue
            table, ph = self._table(seg)
            ref[a - k0 : b - k0] = table[a - seg.k_start : b - seg.k_start]
            phase[a - k0 : b - k0] = ph[a - seg.k_start : b - seg.k_start]
        return ref, phase

    def _table(self, seg: Segment) -> tuple[np.ndarray, np.ndarray]:
        """Reference and phase of every sample of a (finite) segment, cached."""
        known = self._by_id.get(id(seg))
        if known is not None and known[0] is seg:
            return known[1]
        hit = self._cache.get(seg)
        if hit is None:
            ks = np.arange(seg.k_start, seg.k_end)
            ss_phase = int(seg.phase(seg.k_ss)) if seg.stance is not None else 0
            ph = np.where(ks < seg.k_ss, int(SupportPhase.DOUBLE), ss_phase)
            hit = (self.segment_reference(seg, ks), ph)
            hit[0].setflags(write=False)
            if len(self._cache) >= 64:
                self._cache.pop(next(iter(self._cache)))
            self._cache[seg] = hit
        if len(self._by_id) >= 64:
            self._by_id.clear()
        self._by_id[id(seg)] = (seg, hit)  # holds seg: its id is not reused meanwhile
        return hit

    # -- step modification ----------------------------------------------------------------
    @staticmethod
    def t0_of_footstep(plan: Plan, footstep_index: int, k: int | None = None) -> int | None:
        """Samples from ``k`` (default: now) to the first reference sample that depends on
        footstep ``footstep_index`` — the ``t0`` of eq. 4.30 for modifying it (``None`` if the
        footstep is not in the plan's future)."""
        k = plan.k_now if k is None else k
        for seg in plan.segments:
            if seg.landed is not None and seg.landed.index == footstep_index:
                return seg.k_start - k
        return None


def load_zmp_params(path: str | None = None, controller_path: str | None = None) -> ZmpParams:
    """ZmpParams from ``config/walk.yaml`` (``pattern_generator: zmp.*``)."""
    values = walk_section(path, controller_path, SECTION)
    return from_mapping(ZmpParams, values, source=str(path or "walk.yaml"), prefix=PREFIX)


__all__ = ["SupportPhase", "ZmpParams", "ZmpReference", "bezier3", "load_zmp_params"]
