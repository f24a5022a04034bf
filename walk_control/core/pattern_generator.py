"""Pattern generator (dissertation 5.1): velocity command → 2-D world footsteps with timing.

The walk is a sequence of *segments*, the dissertation's "step" (5.2): a double-support phase
(DS, both feet on the ground, weight moves to the new stance foot) followed by a single-support
phase (SS) on that foot while the other foot swings to its next footstep. The cycle of all four
phases (DS, SS left, DS, SS right) takes ``2 (T_ss + T_ds)``. Special segments:

- ``STAND``: both feet side by side, ZMP reference at rest (start state, and after a stop),
- ``START``: weight shift in DS from the rest point onto the first stance foot, then its SS,
- ``STOP``: DS after the closing step (feet side by side) back to the rest point, then ``STAND``.

Footstep rule (per step, ``T = T_ss + T_ds``, ``σ = +1`` left / ``−1`` right foot): the walk's
"centre" pose of the stance foot (the foot moved by ``−σ w/2`` sideways) advances by
``(v_x T, dy, dθ)`` in its own frame and the swing foot lands at ``σ w/2`` from the new centre:

- sagittal: step length relative to the stance foot ``v_x T``, stride ``2 v_x T`` per cycle
  ``2 T`` (mean speed ``v_x``),
- lateral / turning: only the *outer* foot (the one on the side of motion, ``σ v_y > 0`` or
  ``σ ω > 0``) moves sideways / turns, by ``2 v_y T`` / ``2 ω T``; the inner foot follows
  back to the nominal width and parallel, so the feet never cross (the outer foot turns about
  the walk centre, so its lateral distance is at least ``w (1 + cos dθ) / 2``),
- each axis is limited per step (``max_step_*``), and the planned velocity approaches the
  command with at most ``max_acc_* · T`` per step (5.1, "einstellbare Beschleunigung"),
- speed-dependent gait (:class:`GaitLevel`): with ``speed_gait_enabled`` the gait has levels, the
  base one (``t_ss``, ``t_ds``, ``max_step_*``) followed by faster ones (``speed_*``, shorter
  and longer steps). Each step takes the first level whose step limits contain its planned
  velocity: steps lengthen first, the cadence rises only where the step length ends. Below the
  base level's limits (0.21 m/s forward with the shipped values) the walk is exactly the base
  gait; the step length is ``v_x T`` of the step's own level, and ``w`` its own width
  (``speed_foot_width``: a turning level stands wider so the opened heel clears the other sole);
  a step that opens more than ``turn_width_opening`` also widens the stance with its opening
  (``turn_width_gain``, :meth:`PatternParams.step_width`: one home for a step's width),
- a zero command makes the next *newly planned* step the closing step (feet side by side at the
  nominal width) with no deceleration limit (5.1, "Stoppen ist jederzeit möglich").

Incremental and deterministic: a segment is *committed* when it begins within
``commit_samples`` of now (default ``N + 1``, the preview window); its footsteps are then fixed
(except by step modification). The segments after it are a forecast re-planned from the latest
command every cycle, long enough to cover the preview horizon. With the default the reference
ZMP inside the controller's preview window never changes between cycles except by a step
modification: the preview controller (3.2) reacts to a change ``j`` samples ahead with
``G_d,j``, and with the shipped weights an unforeseen weight shift at the start of the window
makes the model ZMP jump by ~0.6 m for one sample (measured; ≤ 0.5 mm tracking error with the
horizon). The price: a new command (and the start from standing) takes effect
``commit_samples`` later. A stop is the exception: it re-plans the committed steps beginning
later than ``stop_commit_samples`` (the closing step's reference equals a walking step's until
its own double support, so the preview sees a small change). ``commit_samples = 0`` commits
a segment only when it begins (the stop then needs ≤ 2 steps). Time is counted in integer
samples ``k`` (``t = k dt``) so that phase boundaries never suffer rounding.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from walk_control.core.gait import OPEN_END, Footstep, Plan, Segment, SegmentKind, Side
from walk_control.core.params import (
    ParameterError,
    from_mapping,
    require_int_at_least,
    require_nonnegative,
    require_positive,
    walk_section,
)

SECTION = "pattern_generator"


@dataclass(frozen=True)
class GaitLevel:
    """One step timing with its step limits (a level of the speed-dependent gait)."""

    n_ss: int  # T_ss / dt
    n_ds: int  # T_ds / dt
    dt: float
    max_step_x: float
    max_step_x_backward: float
    max_step_y: float
    max_step_yaw: float
    foot_width: float  # [m] lateral distance of the sole origins (w of the footstep rule)

    @property
    def period(self) -> float:
        """``T = T_ss + T_ds`` [s]."""
        return (self.n_ss + self.n_ds) * self.dt

    @property
    def max_velocity(self) -> tuple[float, float, float, float]:
        """(v_x+, v_x−, |v_y|, |ω|) this level's step limits allow (module docstring's rule)."""
        T = self.period
        return (
            self.max_step_x / T,
            self.max_step_x_backward / T,
            self.max_step_y / (2 * T),
            self.max_step_yaw / (2 * T),
        )

    def fits(self, v: np.ndarray | tuple[float, float, float]) -> bool:
        """Every step of velocity ``v`` is within this level's limits."""
        T = self.period
        eps = 1e-12
        vx, vy, w = float(v[0]), float(v[1]), float(v[2])
        return (
            vx * T <= self.max_step_x + eps
            and -vx * T <= self.max_step_x_backward + eps
            and 2 * abs(vy) * T <= self.max_step_y + eps
            and 2 * abs(w) * T <= self.max_step_yaw + eps
        )


def _steps_of(name: str, value: float, dt: float) -> int:
    n = round(value / dt)
    if n < 1 or abs(n * dt - value) > 1e-9:
        raise ParameterError(f"{name} must be a positive multiple of dt={dt}, got {value!r}")
    return n


@dataclass(frozen=True)
class PatternParams:
    """Gait timing and step limits (5.1). Units in brackets."""

    dt: float = field(
        default=0.01, metadata={"doc": "[s] control period (shared, config/controller.yaml /**)"}
    )
    t_ss: float = field(default=0.30, metadata={"doc": "[s] T_ss, single-support duration"})
    t_ds: float = field(default=0.08, metadata={"doc": "[s] T_ds, double-support duration"})
    start_ds_duration: float = field(
        default=0.30, metadata={"doc": "[s] weight shift in DS before the first step"}
    )
    stop_ds_duration: float = field(
        default=0.30, metadata={"doc": "[s] DS after the closing step, ZMP back to the rest point"}
    )
    foot_width: float = field(
        default=0.10, metadata={"doc": "[m] nominal lateral distance between the sole origins"}
    )
    max_step_x: float = field(
        default=0.06, metadata={"doc": "[m] forward step relative to the stance foot, per step"}
    )
    max_step_x_backward: float = field(
        default=0.04, metadata={"doc": "[m] backward step, per step"}
    )
    max_step_y: float = field(
        default=0.04, metadata={"doc": "[m] extra lateral opening of the outer foot, per step"}
    )
    max_step_yaw: float = field(
        default=0.5, metadata={"doc": "[rad] opening of the outer foot, per step"}
    )
    speed_gait_enabled: bool = field(
        default=False,
        metadata={"doc": "faster gait levels (speed_*) above the base gait's step limits"},
    )
    speed_t_ss: tuple[float, ...] = field(
        default=(0.24,), metadata={"doc": "[s] T_ss per faster level (multiples of dt)"}
    )
    speed_t_ds: tuple[float, ...] = field(
        default=(0.06,), metadata={"doc": "[s] T_ds per faster level (multiples of dt)"}
    )
    speed_max_step_x: tuple[float, ...] = field(
        default=(0.10,), metadata={"doc": "[m] forward step per faster level"}
    )
    speed_max_step_x_backward: tuple[float, ...] = field(
        default=(0.04,), metadata={"doc": "[m] backward step per faster level"}
    )
    speed_max_step_y: tuple[float, ...] = field(
        default=(0.04,), metadata={"doc": "[m] lateral opening per faster level"}
    )
    speed_max_step_yaw: tuple[float, ...] = field(
        default=(0.5,), metadata={"doc": "[rad] turning opening per faster level"}
    )
    speed_foot_width: tuple[float, ...] = field(
        default=(),
        metadata={
            "doc": "[m] lateral distance of the sole origins per faster level (empty: "
            "foot_width for every level)"
        },
    )
    turn_width_opening: float = field(
        default=0.30,
        metadata={
            "doc": "[rad] per-step opening 2 |ω| T above which the stance widens (turn_width_gain)"
        },
    )
    turn_width_gain: float = field(
        default=0.0,
        metadata={
            "doc": "[m/rad] extra stance width per rad of opening above turn_width_opening "
            "(0: off), so the opened heel clears the other sole"
        },
    )
    turn_width_max: float = field(
        default=0.14, metadata={"doc": "[m] the widest stance the widening reaches"}
    )
    max_acc_x: float = field(
        default=0.3, metadata={"doc": "[m/s²] limit of the planned v_x change"}
    )
    max_acc_y: float = field(default=0.2, metadata={"doc": "[m/s²]"})
    max_acc_yaw: float = field(default=1.0, metadata={"doc": "[rad/s²]"})
    stop_threshold: float = field(
        default=1e-4, metadata={"doc": 'commands with all |v| below this mean "stop"'}
    )
    commit_samples: int = field(
        default=101,
        metadata={"doc": "segments beginning within this many samples from now are fixed"},
    )
    stop_commit_samples: int = field(
        default=101,
        metadata={
            "doc": "on a stop, committed steps beginning later than this many samples from now"
            " are re-planned: the closing step comes sooner (used up to commit_samples)"
        },
    )
    horizon_samples: int = field(
        default=101, metadata={"doc": "plan at least this far ahead (N + 1, preview horizon)"}
    )
    margin_samples: int = field(default=20, metadata={"doc": "... plus this margin"})

    def __post_init__(self) -> None:
        for name in ("dt", "t_ss", "t_ds", "start_ds_duration", "stop_ds_duration"):
            require_positive(name, getattr(self, name))
        for name in ("t_ss", "t_ds", "start_ds_duration", "stop_ds_duration"):
            _steps_of(name, getattr(self, name), self.dt)
        for name in (
            "foot_width",
            "max_acc_x",
            "max_acc_y",
            "max_acc_yaw",
            "stop_threshold",
        ):
            require_positive(name, getattr(self, name))
        for name in (
            "max_step_x",
            "max_step_x_backward",
            "max_step_y",
            "max_step_yaw",
            "turn_width_opening",
            "turn_width_gain",
        ):
            require_nonnegative(name, getattr(self, name))
        require_positive("turn_width_max", self.turn_width_max)
        if not (self.max_step_yaw < math.pi / 2):
            raise ParameterError(f"max_step_yaw must be < pi/2, got {self.max_step_yaw!r}")
        self._validate_speed_gait()
        require_int_at_least("horizon_samples", self.horizon_samples, 1)
        require_int_at_least("commit_samples", self.commit_samples, 0)
        require_int_at_least("stop_commit_samples", self.stop_commit_samples, 0)
        require_int_at_least("margin_samples", self.margin_samples, 0)

    _SPEED_FIELDS = (
        "speed_t_ss",
        "speed_t_ds",
        "speed_max_step_x",
        "speed_max_step_x_backward",
        "speed_max_step_y",
        "speed_max_step_yaw",
    )

    def _validate_speed_gait(self) -> None:
        n = len(self.speed_t_ss)
        for name in self._SPEED_FIELDS:
            values = getattr(self, name)
            if len(values) != n or n < 1:
                raise ParameterError(
                    f"{', '.join(self._SPEED_FIELDS)} must have the same length >= 1, "
                    f"{name} has {len(values)} (speed_t_ss {n})"
                )
            for i, v in enumerate(values):
                label = f"{name}[{i}]"
                if name in ("speed_t_ss", "speed_t_ds"):
                    require_positive(label, v)
                    _steps_of(label, v, self.dt)
                else:
                    require_nonnegative(label, v)
        if not all(y < math.pi / 2 for y in self.speed_max_step_yaw):
            raise ParameterError(
                f"speed_max_step_yaw must be < pi/2, got {self.speed_max_step_yaw}"
            )
        if self.speed_foot_width:
            if len(self.speed_foot_width) != n:
                raise ParameterError(
                    f"speed_foot_width must be empty or have the length of speed_t_ss ({n}), "
                    f"got {len(self.speed_foot_width)}"
                )
            for i, w in enumerate(self.speed_foot_width):
                require_positive(f"speed_foot_width[{i}]", w)
        levels = self.levels
        top = levels[-1].max_velocity
        for i, lvl in enumerate(levels[:-1]):
            if any(b > t + 1e-12 for b, t in zip(lvl.max_velocity, top, strict=True)):
                raise ParameterError(
                    "the last gait level must allow the highest velocity on every axis "
                    f"(v_x+, v_x-, v_y, omega): level {i} {lvl.max_velocity} > last {top}"
                )

    @functools.cached_property
    def levels(self) -> tuple[GaitLevel, ...]:
        """The gait levels, slowest first: the base gait, then (if enabled) the ``speed_*``
        (built once per parameter set: asked several times per tick)."""
        base = GaitLevel(
            self.n_ss,
            self.n_ds,
            self.dt,
            self.max_step_x,
            self.max_step_x_backward,
            self.max_step_y,
            self.max_step_yaw,
            self.foot_width,
        )
        if not self.speed_gait_enabled:
            return (base,)
        widths = self.speed_foot_width or (self.foot_width,) * len(self.speed_t_ss)
        fast = tuple(
            GaitLevel(round(ss / self.dt), round(ds / self.dt), self.dt, *limits, w)
            for (ss, ds, *limits), w in zip(
                zip(*(getattr(self, name) for name in self._SPEED_FIELDS), strict=True),
                widths,
                strict=True,
            )
        )
        return (base, *fast)

    def level_for(self, v: np.ndarray | tuple[float, float, float]) -> GaitLevel:
        """The slowest level whose step limits contain ``v`` (else the fastest)."""
        levels = self.levels
        for lvl in levels:
            if lvl.fits(v):
                return lvl
        return levels[-1]

    def step_width(self, v: np.ndarray | tuple[float, float, float]) -> float:
        """Lateral distance ``w`` of the sole origins for a step of planned velocity ``v``:
        its level's width, widened by ``turn_width_gain`` per rad of the step's opening
        ``2 |ω| T`` above ``turn_width_opening`` (at most to ``turn_width_max``, never below
        the level's own width): the opened outer foot turns its inner heel towards the other
        sole, and on the 0.10 m stance the two overlap from ~0.38 rad on (docs/speed.md,
        Turning). At or below ``turn_width_opening`` exactly the level's width."""
        level = self.level_for(v)
        excess = 2.0 * abs(float(v[2])) * level.period - self.turn_width_opening
        if self.turn_width_gain <= 0.0 or excess <= 0.0:
            return level.foot_width
        widest = max(level.foot_width, self.turn_width_max)
        return min(widest, level.foot_width + self.turn_width_gain * excess)

    @property
    def n_ss(self) -> int:
        return round(self.t_ss / self.dt)

    @property
    def n_ds(self) -> int:
        return round(self.t_ds / self.dt)

    @property
    def step_period(self) -> float:
        """``T = T_ss + T_ds``: time between two footsteps (half the cycle of 5.1)."""
        return (self.n_ss + self.n_ds) * self.dt

    @functools.cached_property
    def max_velocity(self) -> tuple[float, float, float, float]:
        """Velocity bounds implied by the per-step limits: (v_x+, v_x−, |v_y|, |ω|) of the
        fastest gait level (the base gait without the speed-dependent gait)."""
        return self.levels[-1].max_velocity


def _pose_compose(
    x: float, y: float, yaw: float, dx: float, dy: float, dyaw: float
) -> tuple[float, float, float]:
    c, s = math.cos(yaw), math.sin(yaw)
    return x + c * dx - s * dy, y + s * dx + c * dy, yaw + dyaw


class PatternGenerator:
    """Incremental footstep planner (5.1). Call :meth:`update` once per control cycle.

    ``update(k, command)`` commits the segments that begin at or before sample ``k`` using
    ``command`` (robot-frame ``(v_x, v_y, ω)``), then returns a :class:`Plan` whose forecast
    covers ``k + horizon_samples + margin_samples``. Deterministic given the same inputs.
    """

    def __init__(self, params: PatternParams | None = None, k0: int = 0) -> None:
        self.params = params or PatternParams()
        p = self.params
        half = p.foot_width / 2
        left = Footstep(index=1, side=Side.LEFT, x=0.0, y=half, yaw=0.0)
        right = Footstep(index=0, side=Side.RIGHT, x=0.0, y=-half, yaw=0.0)
        stand = Segment(SegmentKind.STAND, k0, OPEN_END, OPEN_END, left, right, committed=True)
        self._committed: list[Segment] = [stand]
        self._mods: dict[int, np.ndarray] = {}
        self._k_last: int | None = None
        self._plan: Plan | None = None
        # the forecast after the committed segments and what it was made from (_forecast)
        self._forecast_key: tuple | None = None
        self._forecast_base: Segment | None = None
        self._forecast_segs: list[Segment] = []
        #: counts changes of the committed segments and modifications (:meth:`snapshot`)
        self.revision = 0

    # -- command handling ------------------------------------------------------------------
    def _is_stop(self, cmd: np.ndarray) -> bool:
        return bool((np.abs(cmd) < self.params.stop_threshold).all())

    def _clamp(self, cmd: np.ndarray) -> np.ndarray:
        vx_f, vx_b, vy, w = self.params.max_velocity
        return np.array(
            [np.clip(cmd[0], -vx_b, vx_f), np.clip(cmd[1], -vy, vy), np.clip(cmd[2], -w, w)]
        )

    def _accelerate(self, v_prev: tuple[float, float, float], cmd: np.ndarray) -> np.ndarray:
        """One step of the acceleration limit: ``|Δv| <= a_max T`` per axis (5.1)."""
        p = self.params
        T = p.level_for(v_prev).period  # time since the previous velocity change
        lim = np.array([p.max_acc_x, p.max_acc_y, p.max_acc_yaw]) * T
        v = np.asarray(v_prev, dtype=float)
        return v + np.clip(self._clamp(cmd) - v, -lim, lim)

    # -- footstep rule -----------------------------------------------------------------------
    def _target(
        self,
        stance: Footstep,
        index: int,
        v: np.ndarray,
        closing: bool,
        k_land: int,
    ) -> Footstep:
        """Swing-foot footprint from the stance foot (module docstring's footstep rule), with
        the period ``T`` of the step's gait level."""
        p = self.params
        level = p.level_for(v)
        T = level.period
        half = p.step_width(v) / 2  # the step's own width (wider when turning fast)
        swing = stance.side.other
        sigma = int(swing)
        cx, cy, cyaw = _pose_compose(
            stance.x, stance.y, stance.yaw, 0.0, -int(stance.side) * half, 0
        )
        if closing:
            dx = dy = dyaw = 0.0
        else:
            dx = float(v[0]) * T
            dy = 2.0 * float(v[1]) * T if sigma * v[1] > 0 else 0.0
            dyaw = 2.0 * float(v[2]) * T if sigma * v[2] > 0 else 0.0
        nx, ny, nyaw = _pose_compose(cx, cy, cyaw, dx, dy, dyaw)
        fx, fy, fyaw = _pose_compose(nx, ny, nyaw, 0.0, sigma * half, 0.0)
        foot = Footstep(index=index, side=swing, x=fx, y=fy, yaw=fyaw, k_land=k_land)
        m = self._mods.get(index)
        return foot.shifted(m) if m is not None else foot

    # -- segment sequence --------------------------------------------------------------------
    def _next(
        self,
        prev: Segment,
        cmd: np.ndarray,
        stop: bool,
        v: np.ndarray | None = None,
        timing: tuple[int, int] | None = None,
    ) -> Segment:
        """The segment following ``prev`` under ``cmd``; ``stop``: plan the closing step;
        ``v``: this planned velocity instead of the acceleration-limited command; ``timing``:
        these ``(n_ds, n_ss)`` instead of the gait level's (a re-timed step replayed)."""
        p = self.params
        k0 = prev.k_end
        if prev.kind is SegmentKind.STOP:
            return Segment(
                SegmentKind.STAND, k0, OPEN_END, OPEN_END, prev.left, prev.right, rest=prev.rest
            )
        assert prev.swing_to is not None and prev.stance is not None
        landed = prev.swing_to
        left = landed if landed.side is Side.LEFT else prev.left
        right = landed if landed.side is Side.RIGHT else prev.right
        if prev.closing:
            n = round(p.stop_ds_duration / p.dt)
            # rest point shifted by half the closing step's own modification: the STOP reference is
            # then the unmodified one + mod (see zmp_reference)
            mid = tuple(0.5 * (left.xy + right.xy + np.asarray(landed.mod)))
            return Segment(
                SegmentKind.STOP,
                k0,
                k0 + n,
                k0 + n,
                left,
                right,
                landed=landed,
                rest=mid,
                prev_vx=prev.velocity[0],
            )
        if v is None:
            v = np.zeros(3) if stop else self._accelerate(prev.velocity, cmd)
        level = p.level_for(v)  # the step's timing (speed-dependent gait)
        n_ds, n_ss = (level.n_ds, level.n_ss) if timing is None else timing
        k_ss, k_end = k0 + n_ds, k0 + n_ds + n_ss
        swing_from = prev.stance
        target = self._target(landed, landed.index + 1, v, stop, k_end)
        return Segment(
            SegmentKind.STEP,
            k0,
            k_ss,
            k_end,
            left,
            right,
            velocity=(float(v[0]), float(v[1]), float(v[2])),
            landed=landed,
            stance=landed,
            swing_from=swing_from,
            swing_to=target,
            closing=stop,
            prev_vx=prev.velocity[0],
        )

    def _start(self, stand: Segment, k: int, cmd: np.ndarray) -> Segment:
        """Leave STAND at sample ``k``: weight shift, then the first step (outer foot first)."""
        p = self.params
        c = self._clamp(cmd)
        swing = Side.RIGHT if (c[1] < 0 or (c[1] == 0 and c[2] < 0)) else Side.LEFT
        stance = stand.foot(swing.other)
        v = self._accelerate((0.0, 0.0, 0.0), cmd)
        k_ss = k + round(p.start_ds_duration / p.dt)
        k_end = k_ss + p.level_for(v).n_ss
        index = max(stand.left.index, stand.right.index) + 1
        target = self._target(stance, index, v, False, k_end)
        return Segment(
            SegmentKind.START,
            k,
            k_ss,
            k_end,
            stand.left,
            stand.right,
            velocity=(float(v[0]), float(v[1]), float(v[2])),
            stance=stance,
            swing_from=stand.foot(swing),
            swing_to=target,
            rest=stand.rest,
        )

    def update(
        self,
        k: int | float,
        command: np.ndarray | tuple[float, float, float],
        walk: bool | None = None,
    ) -> Plan:
        """Advance to sample ``k`` (int, or time [s] as float) with ``command = (v_x, v_y, ω)``.

        ``walk``: ``None`` (default) walks iff some ``|v| >= stop_threshold``; ``True`` keeps
        stepping even at zero velocity (walking in place, as in the pendulum experiment 6.5);
        ``False`` stops. Non-finite commands raise ``ValueError`` (the velocity filter and
        :class:`WalkPlanner` stop them before).
        """
        k = self._to_sample(k)
        cmd = np.asarray(command, dtype=float).reshape(3)
        if not np.isfinite(cmd).all():
            raise ValueError(f"command must be finite, got {cmd}")
        if self._k_last is not None and k < self._k_last:
            raise ValueError(f"time went backwards: sample {k} < {self._k_last}")
        self._k_last = k
        stop = self._is_stop(cmd) if walk is None else not walk
        if stop:
            self._shorten_for_stop(k)
        # commit every segment that begins by k + commit_samples
        kc = k + self.params.commit_samples
        while True:
            cur = self._committed[-1]
            if cur.kind is SegmentKind.STAND and cur.k_start <= kc:
                if stop:
                    break
                ks = max(cur.k_start, kc)
                self._committed[-1] = replace(cur, k_ss=ks, k_end=ks, committed=True)
                self._committed.append(replace(self._start(cur, ks, cmd), committed=True))
                self.revision += 1
                continue
            if cur.k_end > kc:
                break
            self._committed.append(replace(self._next(cur, cmd, stop), committed=True))
            self.revision += 1
        # drop segments that ended (keep the current one)
        while len(self._committed) > 1 and self._committed[0].k_end <= k:
            self._committed.pop(0)
            self.revision += 1
        old = [i for i in self._mods if i < self._committed[0].left.index - 2]
        for i in old:
            del self._mods[i]
            self.revision += 1
        self._plan = self._forecast(k, cmd, stop)
        return self._plan

    def _shorten_for_stop(self, k: int) -> None:
        """Drop committed walking steps that begin after ``k + stop_commit_samples``.

        The commit loop then plans the closing step in their place, so a stop takes effect
        ``stop_commit_samples`` after the command instead of ``commit_samples``. This changes
        the reference inside the preview window; unlike a start (a weight shift), the closing
        step's reference equals a walking step's until its own double support, and the
        preview gains ``G_d,j`` that far ahead are small: measured in docs/operations.md
        (Stopping). Footstep modifications stay keyed by footstep index (``_target``).
        """
        kc = k + min(self.params.stop_commit_samples, self.params.commit_samples)
        keep = len(self._committed)
        while (
            keep > 1
            and self._committed[keep - 1].k_start > kc
            and self._committed[keep - 1].kind is SegmentKind.STEP
            and not self._committed[keep - 1].closing
        ):
            keep -= 1
        if keep < len(self._committed):
            del self._committed[keep:]
            self.revision += 1

    def _forecast(self, k: int, cmd: np.ndarray, stop: bool) -> Plan:
        """The committed segments and the forecast after them up to the horizon. The forecast
        depends only on the last committed segment, the command, ``stop`` and the
        modifications (``revision``): while those stay, last tick's forecast segments are
        reused (the same objects, also for the reference's segment cache) and only extended."""
        key = (self.revision, cmd.tolist(), stop)
        base = self._committed[-1]
        same = key == self._forecast_key and base is self._forecast_base
        segs = [*self._committed, *(self._forecast_segs if same else ())]
        need = k + self.params.horizon_samples + self.params.margin_samples
        while segs[-1].k_end <= need:
            segs.append(self._next(segs[-1], cmd, stop))
        self._forecast_key, self._forecast_base = key, base
        self._forecast_segs = segs[len(self._committed) :]
        return Plan(k_now=k, segments=tuple(segs), dt=self.params.dt)

    def _to_sample(self, k: int | float) -> int:
        if isinstance(k, bool):
            raise TypeError("sample index must be int or float time")
        if isinstance(k, int | np.integer):
            return int(k)
        kf = float(k) / self.params.dt
        if not math.isfinite(kf):
            raise ValueError(f"time must be finite, got {k!r}")
        return round(kf)

    # -- step modification -------------------------------------------------------------------
    @property
    def plan(self) -> Plan:
        if self._plan is None:
            raise RuntimeError("call update() first")
        return self._plan

    def modification_of(self, footstep_index: int) -> np.ndarray:
        """Accumulated modification ``s_i`` of footstep ``footstep_index`` (Fig. 5.5)."""
        return self._mods.get(footstep_index, np.zeros(2)).copy()

    def apply_modification(self, footstep_index: int, offset_xy: np.ndarray) -> Plan:
        """Move footstep ``footstep_index`` and every later footstep by ``offset_xy`` (4.3).

        The ZMP reference of the segment in which that footstep lands, and of all later ones,
        shifts by exactly ``offset_xy`` from that segment's first sample on (eq. 4.9/4.10),
        see :mod:`walk_control.core.zmp_reference`. A footstep that has already landed cannot
        be modified (``ValueError``).
        """
        off = np.asarray(offset_xy, dtype=float).reshape(2)
        if not np.all(np.isfinite(off)):
            raise ValueError(f"offset must be finite, got {off}")
        cur = self._committed[0]
        if footstep_index <= max(cur.left.index, cur.right.index):
            raise ValueError(f"footstep {footstep_index} has already landed")
        self._mods[footstep_index] = self._mods.get(footstep_index, np.zeros(2)) + off
        self.revision += 1
        for j, seg in enumerate(self._committed):
            if seg.swing_to is not None and seg.swing_to.index == footstep_index:
                self._committed[j] = replace(seg, swing_to=seg.swing_to.shifted(off))
                # committed segments after it were planned from the unmodified footstep
                later = self._committed[j + 1 :]
                self._committed = self._replay(self._committed[: j + 1], later, True)
                break
        if self._plan is not None:
            # re-forecast with the decisions the forecast had (same command as last update)
            self._plan = self._reforecast(self._plan)
        return self.plan

    def retime(self, footstep_index: int, k_liftoff: int, k_land: int) -> Plan:
        """Re-time footstep ``footstep_index`` (a catching step): its swing lifts off at
        ``k_liftoff`` and lands at ``k_land`` instead of as planned; every later segment
        follows from its new touchdown (same decisions, same lengths), so the reference ZMP
        (5.2) of the shortened segment and of everything after it is re-derived from the new
        timing. Only a footstep whose swing has not landed can be re-timed, the lift-off only
        while it is still ahead; ``ValueError`` (plan unchanged) otherwise.

        Satz 4.3.1 covers *shifted* reference samples only; a re-timing changes the preview
        window's samples from ``k_liftoff`` on, and the preview term (3.2) answers it with
        ``G_d,j`` like any change of the window: cutting the next step's single support 30 →
        16 samples puts the model ZMP 68 mm off the reference for one sample, <= 4.4 mm after
        it (0.3 mm without; 0.1 m/s, docs/chapter6.md §18).
        """
        if self._plan is None:
            raise RuntimeError("call update() first")
        k_now = self._plan.k_now
        for j, seg in enumerate(self._committed):
            if seg.swing_to is None or seg.swing_to.index != footstep_index:
                continue
            if seg.kind is not SegmentKind.STEP or seg.k_end <= k_now:
                raise ValueError(f"footstep {footstep_index} cannot be re-timed")
            lo = seg.k_ss if seg.k_ss <= k_now else int(k_liftoff)
            if not (seg.k_start < lo <= seg.k_ss and lo >= min(seg.k_ss, k_now + 1)):
                raise ValueError(f"lift-off {k_liftoff} outside ({seg.k_start}, {seg.k_ss}]")
            if not (k_land > max(lo, k_now + 1) and k_land <= seg.k_end):
                raise ValueError(f"touchdown {k_land} outside ({max(lo, k_now + 1)}, {seg.k_end}]")
            if lo == seg.k_ss and k_land == seg.k_end:
                return self.plan
            to = replace(seg.swing_to, k_land=int(k_land))
            self._committed[j] = replace(seg, k_ss=lo, k_end=int(k_land), swing_to=to)
            self._committed = self._replay(
                self._committed[: j + 1], self._committed[j + 1 :], True
            )
            self.revision += 1
            self._plan = self._reforecast(self._plan)
            return self.plan
        raise ValueError(f"footstep {footstep_index} is not a committed future step")

    def _reforecast(self, old: Plan) -> Plan:
        """Rebuild the forecast after a modification, keeping the forecast's decisions."""
        likes = [s for s in old.segments if not s.committed]
        segs = self._replay(self._committed, likes, False)
        return Plan(k_now=old.k_now, segments=tuple(segs), dt=self.params.dt)

    def _replay(self, base: list[Segment], likes: list[Segment], committed: bool) -> list[Segment]:
        """Re-derive ``likes`` after ``base`` (which changed) with the same decisions."""
        out = list(base)
        for like in likes:
            out.append(replace(self._next_like(out[-1], like), committed=committed))
        return out

    def _next_like(self, prev: Segment, like: Segment) -> Segment:
        """``_next`` reproducing ``like``'s decision (stop or velocity) after ``prev`` moved."""
        if like.kind is SegmentKind.START:
            return self._start(prev, like.k_start, np.asarray(like.velocity))
        if like.kind is SegmentKind.STAND:
            seg = self._next(prev, np.zeros(3), True)
            return replace(seg, k_ss=like.k_ss, k_end=like.k_end)
        seg = self._next(prev, np.zeros(3), like.closing)
        if like.kind is not SegmentKind.STEP or seg.kind is not SegmentKind.STEP:
            return seg
        timing = (like.k_ss - like.k_start, like.k_end - like.k_ss)  # kept if re-timed
        if like.closing:
            return self._next(prev, np.zeros(3), True, timing=timing)
        return self._next(prev, np.zeros(3), False, v=np.asarray(like.velocity), timing=timing)


# -- hand-over to a restarted planner ---------------------------------------------------------


def _footstep_values(f: Footstep | None) -> list | None:
    if f is None:
        return None
    return [f.index, int(f.side), f.x, f.y, f.yaw, f.k_land, list(f.mod)]


def _footstep_from(v: list | None) -> Footstep | None:
    if v is None:
        return None
    index, side, x, y, yaw, k_land, mod = v
    return Footstep(
        index=int(index),
        side=Side(int(side)),
        x=float(x),
        y=float(y),
        yaw=float(yaw),
        k_land=None if k_land is None else int(k_land),
        mod=(float(mod[0]), float(mod[1])),
    )


_FOOT_FIELDS = ("left", "right", "landed", "stance", "swing_from", "swing_to")


def planner_snapshot(pg: PatternGenerator) -> dict:
    """The planner's whole state after its last :meth:`PatternGenerator.update` (the plan:
    committed segments and forecast, modifications ``s_i``, last sample) as JSON values;
    floats keep their exact value through ``json`` (``repr`` round-trips), so
    :func:`planner_from_snapshot` continues the walk bit for bit."""
    segs = []
    for seg in pg.plan.segments:
        d = {f: _footstep_values(getattr(seg, f)) for f in _FOOT_FIELDS}
        d.update(
            kind=seg.kind.value,
            k=[seg.k_start, seg.k_ss, seg.k_end],
            velocity=list(seg.velocity),
            closing=seg.closing,
            rest=list(seg.rest),
            prev_vx=seg.prev_vx,
            committed=seg.committed,
        )
        segs.append(d)
    mods = [[i, float(m[0]), float(m[1])] for i, m in pg._mods.items()]
    return {"k_last": pg._k_last, "k_now": pg.plan.k_now, "segments": segs, "mods": mods}


def planner_from_snapshot(params: PatternParams, snap: dict) -> PatternGenerator:
    """A planner in the state :func:`planner_snapshot` recorded; ``ValueError`` (also for a
    malformed snapshot) if it does not describe a plan (its last :meth:`PatternGenerator.update`
    is needed before :attr:`PatternGenerator.plan`)."""
    try:
        segs = []
        for d in snap["segments"]:
            k_start, k_ss, k_end = (int(v) for v in d["k"])
            feet = {f: _footstep_from(d[f]) for f in _FOOT_FIELDS}
            segs.append(
                Segment(
                    SegmentKind(d["kind"]),
                    k_start,
                    k_ss,
                    k_end,
                    velocity=tuple(float(v) for v in d["velocity"]),  # type: ignore[arg-type]
                    closing=bool(d["closing"]),
                    rest=(float(d["rest"][0]), float(d["rest"][1])),
                    prev_vx=float(d["prev_vx"]),
                    committed=bool(d["committed"]),
                    **feet,  # type: ignore[arg-type]
                )
            )
        mods = {int(i): np.array([float(x), float(y)]) for i, x, y in snap["mods"]}
        k_last = None if snap["k_last"] is None else int(snap["k_last"])
        k_now = int(snap["k_now"])
    except (KeyError, TypeError, ValueError, IndexError) as exc:
        raise ValueError(f"not a planner snapshot ({type(exc).__name__}: {exc})") from None
    values = [v for s in segs for f in (s.left, s.right) for v in (f.x, f.y, f.yaw)]
    committed = [seg for seg in segs if seg.committed]
    if not committed or not all(map(math.isfinite, values)):
        raise ValueError("planner snapshot without finite committed segments")
    if segs[: len(committed)] != committed:
        raise ValueError("planner snapshot: forecast segments before committed ones")
    pg = PatternGenerator(params)
    pg._committed = committed
    pg._mods = mods
    pg._k_last = k_last
    pg._plan = Plan(k_now=k_now, segments=tuple(segs), dt=params.dt)
    return pg


def load_pattern_params(
    path: str | Path | None = None, controller_path: str | Path | None = None
) -> PatternParams:
    """PatternParams from ``config/walk.yaml`` (section ``pattern_generator``), with ``dt``
    from the ``/**`` section of ``config/controller.yaml`` (the walk file's keys win)."""
    values = walk_section(path, controller_path, SECTION)
    return from_mapping(PatternParams, values, source=str(path or "walk.yaml"))
