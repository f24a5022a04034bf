"""Linear MPC with footstep adaptation (Sec. 3.1, after Diedam 2008 / Herdt 2010), both axes.

Model (3.2–3.4), per axis: state ``x = (c, ċ, c̈)``, input the jerk ``c⃛``::

    x_{k+1} = A x_k + B c⃛_k,   A = [[1, dt, dt²/2], [0, 1, dt], [0, 0, 1]],
                                B = [dt³/6, dt²/2, dt]ᵀ

Decision variables per axis (3.1): ``u_k = (Ẍ_k, F_k)`` — the jerks of samples ``k .. k+N-1``
and ``M`` foot positions ``F_k = (f_k, .., f_{k+M-1})``, ``f_k`` the current stance foot.
Predictions over ``k+1 .. k+N`` (3.5–3.15, closed forms of Appendix B: B.9, B.12, B.21–B.24)::

    X_{k+1} = A_P x_k + B_P Ẍ_k,   Ẋ_{k+1} = A_S x_k + B_S Ẍ_k,   P_{k+1} = A_Z x_k + B_Z Ẍ_k

Cost 3.16 with a velocity *reference* (``Ẋ_ref = 0`` is 3.16 as printed)::

    ½|Ẍ|² + α/2 |Ẋ_{k+1} − Ẋ_ref|² + β/2 |X_{k+1} − X_ref|² + γ/2 |F_k − F_ref|²

as the QP 3.1 with the reconstructed 3.19/3.20 (Appendix A, A.1–A.7; SPEC §1)::

    Q   = blkdiag(I + α B_Sᵀ B_S + β B_Pᵀ B_P,  γ I_M)                          (3.19)
    b_k = (α B_Sᵀ (A_S x_k − Ẋ_ref) + β B_Pᵀ (A_P x_k − X_ref),  −γ F_ref)      (3.20)

``X_ref``/``Ẋ_ref`` come from the plan's reference ZMP (:func:`com_reference_filter`);
``F_ref`` of a future foot is its planned position *without* the MPC's own earlier change of
it (the centre of its ``d^F`` box), so a change that is no longer needed is taken back
instead of accumulating (anchored to the current plan, an active constraint moved a foot by
2.2 mm per cycle up to its bound).

Constraints (3.21–3.31):

- ZMP in the support of each predicted sample (3.23/3.24): ``lo ≤ P_{k+1} − U_{k+1} F_k ≤ hi``
  in the frame of the supporting foot. ``U_{k+1}`` (3.17) selects the stance foot of each
  sample (0/1 rows in single support). In double support a row interpolates the two feet,
  ``(1 − w) f_a + w f_b`` with the rectangle's bounds and yaw interpolated alike (a convex
  subset of the two feet's hull that moves with the weight transfer, linear in ``F``); ``w``
  runs linearly over the DS (START: from 0.5, STOP: to 0.5, STAND: 0.5). ``lo``/``hi`` come
  from the sole's support rectangle: along the foot ``config/walk.yaml`` ``zmp.support_x_*``
  (the FSR box), across it ``mpc.zmp_y_inner``/``zmp_y_outer`` (the sole outline less 10 mm;
  unset: the FSR box's ``zmp.support_y_*``).
- The current stance foot ``f_k`` may move by at most ``ε`` (3.30/3.31); each future foot by
  at most ``d^F`` from its planned position (3.28/3.29), in its own frame (forward/backward,
  outward/inward: the legs cannot cross). A swing target closer than ``swing_deadline`` to
  touchdown is fixed like the stance foot.

**Both axes in one QP.** The support rectangle of a turned foot couples x and y, so the two
axes share one QP (``2N + 2M`` variables). It is solved in the frame of the stance foot
(the cost is invariant under rotation: equal weights on both axes), so its constraint matrix
depends only on the support configuration: the rows of ``U`` and the feet's yaws *relative* to
the stance foot. It is built once per configuration and cached (a straight walk has 38 per
step, one per sample, for each stance side). ``Q`` never changes: it is factorised once
(``Q = Rᵀ R``) and the QP is handed to the solver in least-distance form
(:mod:`walk_control.core.mpc_qp`).

**Failed QPs** (6.2: "Solutions are not guaranteed"): if the hard QP fails, the same QP
with one slack ``σ ≥ 0`` on every ZMP row (``lo − σ ≤ · ≤ hi + σ``, cost ``w_q σ²/2 + w_l σ``,
an exact penalty) is solved — always feasible, because the foot bounds are boxes around the
plan; if that fails too, the previous solution shifted by one sample is applied. Both are
counted, logged, and their cause is in :attr:`MpcController.diagnostics`. (With the jerk as
input, ``p_{k+1}`` is directly controllable, so the hard QP is feasible for every state; a
hopeless state shows as a diverging CoM with the ZMP at the edge, not as infeasibility. What
the fallback catches are numerical and backend failures.)

Runtime conventions: state arrays are (3, 2): rows ``c, ċ, c̈``, columns x, y (world).
Like the ZMP/IP controller (Ch. 3 intro, 5.3) the controller owns its model state, integrates it
one step ahead and hands on ``x̂_{k+1}`` (whose CoM the robot gets); the observer error ``e_k``
is added to it (4.5).
"""

from __future__ import annotations

import bisect
import dataclasses
import itertools
import logging
import math
from collections import OrderedDict
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import scipy.linalg

from walk_control.core.foot_timeline import FootTimeline, Keyframe, Mark
from walk_control.core.gait import Side
from walk_control.core.mpc_qp import LdpProblem, QpSolver, make_solver
from walk_control.core.params import (
    ParameterError,
    config_path,
    from_mapping,
    load_file,
    require_int_at_least,
    require_nonnegative,
    require_positive,
)
from walk_control.core.zmp_reference import ZmpParams, load_zmp_params

__all__ = [
    "MPC_NODE",
    "MpcController",
    "MpcParams",
    "MpcPrediction",
    "MpcStep",
    "SupportSchedule",
    "com_reference_filter",
    "load_mpc_params",
    "observer_gain",
    "observer_output_matrix",
    "prediction_matrices",
    "support_schedule",
]

_LOG = logging.getLogger(__name__)

#: Node whose ``mpc.*`` parameters (file ``config/mpc.yaml``) configure the MPC: the MPC
#: takes the place of the ZMP/IP controller in that node.
MPC_NODE = "zmp_controller"
PREFIX = "mpc."


def _check_weights(name: str, values: tuple[float, ...], n: int, definite: bool) -> None:
    if len(values) != n or not all(
        isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v) for v in values
    ):
        raise ParameterError(f"{name} must be {n} finite numbers (a diagonal), got {values!r}")
    if definite and not all(v > 0 for v in values):
        raise ParameterError(f"{name} entries must be > 0, got {values!r}")
    if not definite and not all(v >= 0 for v in values):
        raise ParameterError(f"{name} entries must be >= 0, got {values!r}")


@dataclass(frozen=True)
class MpcParams:
    """Horizon, weights and bounds of the MPC (``config/mpc.yaml``, node ``zmp_controller``,
    prefix ``mpc.``); ``dt``, ``com_height``, ``gravity`` are the shared ``/**`` values."""

    dt: float = 0.01  # [s]
    com_height: float = 0.26  # [m] c_z
    gravity: float = 9.8  # [m/s²]
    horizon_samples: int = field(default=100, metadata={"doc": "N, prediction horizon"})
    footsteps: int = field(
        default=4, metadata={"doc": "M: the stance foot and M-1 future feet as variables"}
    )
    alpha: float = field(default=1e6, metadata={"doc": "α, CoM velocity tracking (3.16)"})
    beta: float = field(default=1e8, metadata={"doc": "β, CoM position tracking (3.16)"})
    gamma: float = field(default=1e8, metadata={"doc": "γ, footstep tracking (3.16)"})
    stance_epsilon: float = field(
        default=1e-4, metadata={"doc": "[m] ε, movement allowed to the stance foot (3.30)"}
    )
    step_forward: float = field(
        default=0.04, metadata={"doc": "[m] d^F: a future foot along its own x, forward"}
    )
    step_backward: float = field(default=0.04, metadata={"doc": "[m] ... backward"})
    step_outward: float = field(
        default=0.05, metadata={"doc": "[m] ... sideways away from the other foot"}
    )
    step_inward: float = field(
        default=0.02, metadata={"doc": "[m] ... towards the other foot (legs must not cross)"}
    )
    swing_deadline: float = field(
        default=0.05, metadata={"doc": "[s] the swing target is fixed this long before touchdown"}
    )
    support_margin: float = field(
        default=0.0, metadata={"doc": "[m] shrinks the support rectangle on every side"}
    )
    zmp_y_inner: float = field(
        default=0.019,
        metadata={
            "doc": "[m] the ZMP bound across the sole towards the other foot (3.23); the "
            "default is the FSR rectangle's (walk.yaml zmp.support_y_inner)"
        },
    )
    zmp_y_outer: float = field(
        default=0.030, metadata={"doc": "[m] ... away from the other foot (zmp.support_y_outer)"}
    )
    slack_weight: float = field(
        default=1e14, metadata={"doc": "w_q of the ZMP slack in the fallback QP"}
    )
    slack_linear_weight: float = field(default=1e10, metadata={"doc": "w_l of the ZMP slack"})
    solver: str = field(default="daqp-direct", metadata={"doc": "QP backend (mpc_qp.make_solver)"})
    feasibility_tol: float = field(
        default=1e-6, metadata={"doc": "[m] accepted constraint violation of a solution"}
    )
    warm_start: bool = field(
        default=False,
        metadata={"doc": "start the solver from the previous solution, shifted by one sample"},
    )
    reference_tail: int = field(
        default=60, metadata={"doc": "samples of reference ZMP before/after the horizon"}
    )
    min_modification: float = field(
        default=0.005, metadata={"doc": "[m] smaller changes of the next footstep are not applied"}
    )
    deviation_gain: tuple[float, ...] = field(
        default=(0.0, 0.0),
        metadata={
            "doc": "share (along, across the stance foot) of the tipping observer's deviation "
            "(c_δ, ċ_δ) of the IMU CoM from the model added to the QP's initial state (0: off)"
        },
    )
    deviation_pole: float = field(
        default=0.7, metadata={"doc": "both poles of that deviation observer, 0 <= pole < 1"}
    )
    deviation_deadband: float = field(
        default=0.005, metadata={"doc": "[m] per-axis |δ| of undisturbed walking, subtracted"}
    )
    capture_step_gain: float = field(
        default=0.0,
        metadata={
            "doc": "the γ term's reference of every free future foot shifted by gain · ξ_δ · "
            "exp(ω τ): ξ_δ the tipping observer's capture-point deviation, τ until the next "
            "footstep's touchdown (0: off)"
        },
    )
    jerk_from_model: bool = field(
        default=False,
        metadata={
            "doc": "with a state offset: the QP posed from x̂ + offset decides the footsteps, "
            "the model's jerk comes from a second QP posed from x̂ with those footsteps fixed "
            "(false: the first QP's jerk drives the model too)"
        },
    )
    observer_q: tuple[float, ...] = (1.0, 1.0, 1.0)  # Q_L diagonal (4.2)
    observer_r: tuple[float, ...] = (1.0, 1.0)  # R_L diagonal

    def __post_init__(self) -> None:
        for name in ("dt", "com_height", "gravity", "alpha", "beta", "gamma"):
            require_positive(name, getattr(self, name))
        require_int_at_least("horizon_samples", self.horizon_samples, 2)
        require_int_at_least("footsteps", self.footsteps, 2)
        require_int_at_least("reference_tail", self.reference_tail, 0)
        for name in (
            "stance_epsilon",
            "slack_weight",
            "slack_linear_weight",
            "feasibility_tol",
        ):
            require_positive(name, getattr(self, name))
        for name in (
            "step_forward",
            "step_backward",
            "step_outward",
            "step_inward",
            "swing_deadline",
            "support_margin",
            "zmp_y_inner",
            "zmp_y_outer",
            "min_modification",
            "deviation_deadband",
            "capture_step_gain",
        ):
            require_nonnegative(name, getattr(self, name))
        if not self.zmp_y_inner + self.zmp_y_outer > 0:
            raise ParameterError("zmp_y_inner + zmp_y_outer must be > 0")
        if not (isinstance(self.deviation_pole, int | float) and 0.0 <= self.deviation_pole < 1):
            raise ParameterError(f"deviation_pole must be in [0, 1), got {self.deviation_pole!r}")
        for name in ("warm_start", "jerk_from_model"):
            if not isinstance(getattr(self, name), bool):
                raise ParameterError(f"{name} must be true or false, got {getattr(self, name)!r}")
        if not isinstance(self.solver, str) or not self.solver:
            raise ParameterError(f"solver must be a backend name, got {self.solver!r}")
        for name in ("observer_q", "observer_r", "deviation_gain"):
            if not isinstance(getattr(self, name), tuple):
                raise ParameterError(f"{name} must be a tuple of numbers")
        _check_weights("observer_q", self.observer_q, 3, definite=False)
        _check_weights("observer_r", self.observer_r, 2, definite=True)
        _check_weights("deviation_gain", self.deviation_gain, 2, definite=False)

    @property
    def omega(self) -> float:
        """``ω = sqrt(g / c_z)`` [1/s] of the LIPM."""
        return math.sqrt(self.gravity / self.com_height)

    def replace(self, **changes: Any) -> MpcParams:
        return dataclasses.replace(self, **changes)


def load_mpc_params(
    path: str | Path | None = None,
    controller_path: str | Path | None = None,
    overrides: Mapping[str, Any] | None = None,
) -> MpcParams:
    """``/**`` of ``config/controller.yaml`` (dt, c_z, g) + ``mpc.*`` of ``config/mpc.yaml``.

    Unknown ``mpc.*`` keys in the file raise (strict); unknown override names raise too.
    """
    path = config_path("mpc.yaml") if path is None else Path(path)
    shared = load_file(controller_path or config_path("controller.yaml")).get("/**", {})
    sections = load_file(path)
    values: dict[str, Any] = {}
    for key in ("dt", "com_height", "gravity"):
        if key in shared:
            values[PREFIX + key] = shared[key]
    values.update({k: v for k, v in sections.get("/**", {}).items() if k.startswith(PREFIX)})
    values.update(sections.get(MPC_NODE, {}))
    if overrides:
        fields_ = {f.name for f in dataclasses.fields(MpcParams)}
        unknown = sorted(set(overrides) - fields_)
        if unknown:
            raise ParameterError(f"unknown MPC parameter(s) {unknown}; known: {sorted(fields_)}")
        values.update({PREFIX + k: v for k, v in overrides.items()})
    values = {k: v for k, v in values.items() if k.startswith(PREFIX)}
    return from_mapping(MpcParams, values, source=str(path), prefix=PREFIX, strict=True)


# --- prediction matrices (3.4–3.15, Appendix B) -------------------------------------------------


def _readonly(a: np.ndarray) -> np.ndarray:
    a = np.array(a, dtype=float)
    a.setflags(write=False)
    return a


@dataclass(frozen=True, eq=False)
class MpcPrediction:
    """``A (3,3)``, ``B (3,)`` of 3.4 and the horizon's prediction matrices (N×3, N×N)."""

    A: np.ndarray
    B: np.ndarray
    A_P: np.ndarray
    B_P: np.ndarray
    A_S: np.ndarray
    B_S: np.ndarray
    A_Z: np.ndarray
    B_Z: np.ndarray

    @property
    def N(self) -> int:
        return int(self.A_P.shape[0])


def prediction_matrices(N: int, dt: float, com_height: float, gravity: float) -> MpcPrediction:
    """Closed forms of Appendix B: rows ``i = 1..N`` of ``A^i`` (B.9), entries ``A^j B`` (B.12),
    ``Ā_j = m A^j``, ``B̄_j = Ā_j B`` with ``m = (1, 0, −c_z/g)`` (B.21–B.24)."""
    require_int_at_least("N", N, 1)
    require_positive("dt", dt)
    require_positive("com_height", com_height)
    require_positive("gravity", gravity)
    h = com_height / gravity
    A = np.array([[1.0, dt, dt * dt / 2], [0.0, 1.0, dt], [0.0, 0.0, 1.0]])
    B = np.array([dt**3 / 6, dt * dt / 2, dt])
    i = np.arange(1, N + 1, dtype=float)
    A_P = np.stack([np.ones(N), i * dt, (i * dt) ** 2 / 2], axis=1)  # (3.6)
    A_S = np.stack([np.zeros(N), np.ones(N), i * dt], axis=1)  # (3.10)
    A_Z = A_P - np.array([0.0, 0.0, h])  # (3.14)
    d = np.subtract.outer(np.arange(N), np.arange(N)).astype(float)  # j = row - column
    lower = d >= 0
    B_P = np.where(lower, (d * (d + 1) / 2 + 1 / 6) * dt**3, 0.0)  # (3.7)
    B_S = np.where(lower, (d + 0.5) * dt**2, 0.0)  # (3.11)
    B_Z = np.where(lower, B_P - h * dt, 0.0)  # (3.15, B.24)
    return MpcPrediction(*(_readonly(a) for a in (A, B, A_P, B_P, A_S, B_S, A_Z, B_Z)))


def observer_gain(params: MpcParams) -> np.ndarray:
    """``L`` (3,2) of the observer 4.5 for the MPC's state (Sec. 4.2: "analogous for MPC").

    The measured quantities are the CoM and the ZMP, ``ŷ = C_m x`` with
    ``C_m = [[1, 0, 0], [1, 0, −c_z/g]]`` (eq. 2.1 in the MPC's state), and
    ``L = dlqr(Aᵀ, C_mᵀ, Q_L, R_L)ᵀ`` as for the ZMP/IP controller.
    """
    pred = prediction_matrices(1, params.dt, params.com_height, params.gravity)
    A = np.asarray(pred.A)
    Cm = np.array([[1.0, 0.0, 0.0], [1.0, 0.0, -params.com_height / params.gravity]])
    QL, RL = np.diag(params.observer_q), np.diag(params.observer_r)
    try:
        P = scipy.linalg.solve_discrete_are(A.T, Cm.T, QL, RL)
    except (np.linalg.LinAlgError, ValueError) as exc:
        raise ParameterError(f"observer weights admit no stabilising solution: {exc}") from exc
    K = np.linalg.solve(RL + Cm @ P @ Cm.T, Cm @ P @ A.T)
    L = K.T
    if not np.all(np.isfinite(L)) or not (np.max(np.abs(np.linalg.eigvals(A - L @ Cm))) < 1):
        raise ParameterError("observer design is not stable")
    return _readonly(L)


def observer_output_matrix(params: MpcParams) -> np.ndarray:
    """``C_m`` (2,3) of :func:`observer_gain`: CoM and ZMP from ``(c, ċ, c̈)``."""
    return _readonly([[1.0, 0.0, 0.0], [1.0, 0.0, -params.com_height / params.gravity]])


def com_reference_filter(params: MpcParams) -> tuple[np.ndarray, np.ndarray]:
    """``(K_X, K_V)``, each (N, N + 2 T) with ``T = reference_tail``: the CoM reference and its
    velocity for samples ``k+1 .. k+N`` from the reference ZMP of samples ``k+1−T .. k+N+T``.

    ``X_ref`` is the bounded solution of the LIPM for the pattern generator's reference ZMP
    (5.2): ``c(t) = ω/2 ∫ exp(−ω |t − τ|) p_ref(τ) dτ``, discretised as a two-sided exponential
    kernel ``∝ r^|d|``, ``r = exp(−ω dt)``, normalised to a sum of 1 over the window (a constant
    reference maps to itself). ``Ẋ_ref`` is its central difference. The reference ZMP (5.2)
    thereby defines the walk's CoM motion, the MPC tracks it (α, β) and leaves it only where
    the support constraints demand (then the feet move, γ).
    """
    N, T = params.horizon_samples, params.reference_tail
    r = math.exp(-params.omega * params.dt)
    L = N + 2 * T
    rows = np.arange(-1, N + 1) + T  # samples k .. k+N+1 inside the extended window
    cols = np.arange(L)
    W = r ** np.abs(rows[:, None] - cols[None, :])
    W /= W.sum(axis=1, keepdims=True)
    K_X = W[1:-1]
    K_V = (W[2:] - W[:-2]) / (2 * params.dt)
    return _readonly(K_X), _readonly(K_V)


# --- support schedule (3.17, 3.23) ---------------------------------------------------------


@dataclass(frozen=True, eq=False)
class SupportSchedule:
    """Feet and support of samples ``k+1 .. k+N`` (what ``U_{k+1}`` and the bounds need).

    Feet ``0 .. M-1`` are decision variables: foot 0 the stance foot (``f_k``), then the
    future footsteps in order of touchdown. Negative indices are *constant* feet
    (``-1``: the other foot on the ground now, ``-2, ..``: planned footsteps beyond ``M``).
    Sample ``i`` is supported by ``(1 − w_i) foot[a_i] + w_i foot[b_i]`` (SS: ``a_i = b_i``).
    """

    k: int
    row_a: np.ndarray  # (N,) int
    row_b: np.ndarray  # (N,) int
    row_w: np.ndarray  # (N,) float in [0, 1]
    foot_ref: np.ndarray  # (M, 2) planned positions (world), modifications included
    foot_yaw: np.ndarray  # (M,)
    foot_side: np.ndarray  # (M,) +1 left, -1 right
    foot_center: np.ndarray  # (M, 2) centre of the d^F box: the plan without own modification
    foot_free: np.ndarray  # (M,) bool; False: fixed within ε of foot_ref
    foot_id: tuple[tuple[int, int] | None, ...]  # (side, touchdown sample); None: padding
    const_feet: np.ndarray  # (K, 4) x, y, yaw, side of feet -1, -2, ..

    @property
    def N(self) -> int:
        return int(self.row_a.shape[0])

    @property
    def M(self) -> int:
        return int(self.foot_ref.shape[0])

    def foot_pose(self, j: int) -> tuple[float, float, float, int]:
        """``(x, y, yaw, side)`` of foot ``j`` (variables at their reference)."""
        if j >= 0:
            return (
                float(self.foot_ref[j, 0]),
                float(self.foot_ref[j, 1]),
                float(self.foot_yaw[j]),
                int(self.foot_side[j]),
            )
        x, y, yaw, side = self.const_feet[-j - 1]
        return float(x), float(y), float(yaw), int(side)


@dataclass(frozen=True)
class _Placement:
    side: int
    k_land: int  # touchdown sample (≤ now for feet already on the ground)
    k_lift: int  # next lift-off sample (huge: not planned)
    x: float
    y: float
    yaw: float


_NEVER = 2**62


def support_schedule(
    timeline: FootTimeline,
    k: int,
    N: int,
    M: int,
    *,
    swing_deadline_samples: int = 0,
    modifications: Mapping[tuple[int, int], Any] | None = None,
) -> SupportSchedule:
    """The support of samples ``k+1 .. k+N`` from the foot timeline (the plan, 5.1).

    ``modifications``: accumulated modification ``s_i`` (2,) of future footsteps by
    ``(side, touchdown sample)``; the plan's positions contain them, the ``d^F`` box is centred
    on the position without them (Fig. 5.5's bound on the accumulated modification).
    """
    require_int_at_least("N", N, 1)
    require_int_at_least("M", M, 2)
    mods = modifications or {}
    k1 = k + 1
    future = timeline.future_keyframes(k1)  # touchdowns after k+1, in order
    swing = timeline.swing(Side.LEFT, k1) or timeline.swing(Side.RIGHT, k1)
    lifts: dict[int, list[int]] = {1: [], -1: []}
    for lo, _td, _st in future:
        lifts[int(lo.side)].append(lo.k)

    def next_lift(side: int, after: int) -> int:
        ks = lifts[side]
        i = bisect.bisect_left(ks, after)
        return ks[i] if i < len(ks) else _NEVER

    def placement(kf: Keyframe, k_land: int) -> _Placement:
        side = int(kf.side)
        return _Placement(side, k_land, next_lift(side, k_land), kf.x, kf.y, kf.yaw)

    ground = {int(s): timeline.ground_keyframe(s, k1) for s in Side}
    if swing is not None:
        stance_side = -int(swing.side)
        prev = None
    else:
        if future:
            stance_side = -int(future[0][0].side)  # the foot that does not lift next
        else:  # STOP / STAND: the foot that landed last (left if both never moved)
            stance_side = 1 if ground[1].k >= ground[-1].k else -1
        pk = ground[-stance_side]
        prev = _Placement(
            -stance_side, min(pk.k, k1), next_lift(-stance_side, k1), pk.x, pk.y, pk.yaw
        )
    sk = ground[stance_side]
    f0 = _Placement(stance_side, min(sk.k, k1), next_lift(stance_side, k1), sk.x, sk.y, sk.yaw)
    placements = [f0] + [placement(td, td.k) for _lo, td, _st in future]
    # indices: variables 0..M-1, then constants -2, -3, ..; prev = -1
    const: list[tuple[float, float, float, int]] = []
    index: list[int] = []
    if prev is not None:
        const.append((prev.x, prev.y, prev.yaw, prev.side))
    for j, _p in enumerate(placements):
        if j < M:
            index.append(j)
        else:
            const.append((_p.x, _p.y, _p.yaw, _p.side))
            index.append(-len(const))
    on_ground = ([] if prev is None else [(-1, prev)]) + list(zip(index, placements, strict=True))

    marks = timeline.marks
    mark_k = [m[0] for m in marks]
    ra: list[int] = []  # plain lists: a handful of intervals, numpy only at the end
    rb: list[int] = []
    rw: list[float] = []

    def ramp(n: int, start: float, origin: int, t0: int, span: float, scale: float) -> list:
        """``start + scale · clip((kk − origin + 0.5) / span, 0, 1)`` for kk = t0 .. t0+n−1."""
        return [
            start + scale * min(max((t0 + i - origin + 0.5) / span, 0.0), 1.0) for i in range(n)
        ]

    # support is piecewise simple between events (touchdowns, lift-offs, marks)
    events = {k1, k + N + 1}
    for _i, p in on_ground:
        for t in (p.k_land, p.k_lift):
            if k1 < t <= k + N:
                events.add(t)
    for mk in mark_k:
        if k1 < mk <= k + N:
            events.add(mk)
    for t0, t1 in itertools.pairwise(sorted(events)):
        n = t1 - t0
        feet = [(i, p) for i, p in on_ground if p.k_land <= t0 < p.k_lift]
        if not feet:
            raise ValueError(f"no foot on the ground at sample {t0} (timeline {timeline})")
        if len(feet) == 1:
            ra += [feet[0][0]] * n
            rb += [feet[0][0]] * n
            rw += [1.0] * n
            continue
        # double support: a lifts first (ties: the older one), b is the new stance foot
        feet.sort(key=lambda f: (f[1].k_lift, f[1].k_land))
        (ia, pa), (ib, pb) = feet[0], feet[-1]
        landed = max(pa.k_land, pb.k_land)
        mi = bisect.bisect_right(mark_k, t0) - 1
        mark = marks[mi] if mi >= 0 else None
        if mark is not None and mark[0] >= landed:  # no landing since the mark
            if mark[1] is Mark.START and pa.k_lift < _NEVER:  # weight shift: from the middle
                w = ramp(n, 0.5, mark[0], t0, max(pa.k_lift - mark[0], 1), 0.5)
            else:  # STAND
                w = [0.5] * n
        elif pa.k_lift < _NEVER:  # DS of a step: weight from a to b
            w = ramp(n, 0.0, landed, t0, max(pa.k_lift - landed, 1), 1.0)
        else:  # STOP: from the last stance foot to the middle, until the STAND mark
            nxt = bisect.bisect_right(mark_k, landed)
            k_stand = mark_k[nxt] if nxt < len(mark_k) else None
            if k_stand is None or k_stand <= landed:
                w = [0.5] * n
            else:  # the ZMP leaves the older foot (the last SS stance)
                if pa.k_land > pb.k_land:
                    ia, ib = ib, ia
                w = ramp(n, 0.0, landed, t0, k_stand - landed, 0.5)
        ra += [ia] * n
        rb += [ib] * n
        rw += w

    # the variable feet
    Mv = min(M, len(placements))
    ref: list[tuple[float, float]] = []
    centre: list[tuple[float, float]] = []
    yaws: list[float] = []
    sides: list[int] = []
    free: list[bool] = []
    ids: list[tuple[int, int] | None] = []
    for j in range(M):
        p = placements[min(j, Mv - 1)]
        ref.append((p.x, p.y))
        yaws.append(p.yaw)
        sides.append(p.side)
        if j >= Mv:  # padding: not referenced, fixed at the last planned foot
            ids.append(None)
            centre.append((p.x, p.y))
            free.append(False)
            continue
        ids.append((p.side, p.k_land))
        s = mods.get((p.side, p.k_land)) if j > 0 else None
        centre.append((p.x, p.y) if s is None else (p.x - float(s[0]), p.y - float(s[1])))
        # the stance foot is fixed (3.30/3.31); so is a swing target close to touchdown
        frozen = j == 1 and swing is not None and p.k_land - k1 <= swing_deadline_samples
        free.append(j > 0 and not frozen)
    row_a, row_b, row_w = np.array(ra), np.array(rb), np.array(rw)
    foot_ref, foot_center = np.array(ref), np.array(centre)
    foot_yaw, foot_side, foot_free = np.array(yaws), np.array(sides), np.array(free)
    return SupportSchedule(
        k=k,
        row_a=row_a,
        row_b=row_b,
        row_w=row_w,
        foot_ref=foot_ref,
        foot_yaw=foot_yaw,
        foot_side=foot_side,
        foot_center=foot_center,
        foot_free=foot_free,
        foot_id=tuple(ids),
        const_feet=np.array(const, dtype=float).reshape(-1, 4),
    )


# --- the controller ------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class MpcStep:
    """One cycle's result (world frame). ``status``: ``optimal`` (hard QP), ``soft`` (fallback
    QP with slack), ``shifted`` (previous solution shifted)."""

    k: int
    state_next: np.ndarray  # (3, 2) x̂_{k+1}: rows c, ċ, c̈
    zmp_next: np.ndarray  # (2,) model ZMP of x̂_{k+1} (eq. 2.1)
    jerk: np.ndarray  # (N, 2) the planned jerks, [0] applied
    feet: np.ndarray  # (M, 2) adapted foot positions
    feet_ref: np.ndarray  # (M, 2) the plan's
    foot_id: tuple[tuple[int, int] | None, ...]
    predicted_com: np.ndarray  # (N, 2) c_{k+1..k+N} (before e_k)
    predicted_zmp: np.ndarray  # (N, 2)
    status: str
    cause: str
    slack: float  # [m] max relaxation of a ZMP row (0 unless soft)
    iterations: int
    solve_time: float  # [s] all QP solves of this cycle, wall time
    solve_cpu: float = float("nan")  # [s] ... CPU time of the calling thread


@dataclass
class _Frame:
    """The stance foot's frame: world = origin + R(yaw) · local."""

    origin: np.ndarray
    yaw: float
    R: np.ndarray  # (2, 2) local → world

    def to_local(self, p: np.ndarray) -> np.ndarray:
        return (np.asarray(p) - self.origin) @ self.R  # rows: Rᵀ (p - o)

    def vec_to_local(self, v: np.ndarray) -> np.ndarray:
        return np.asarray(v) @ self.R

    def to_world(self, p: np.ndarray) -> np.ndarray:
        return np.asarray(p) @ self.R.T + self.origin

    def vec_to_world(self, v: np.ndarray) -> np.ndarray:
        return np.asarray(v) @ self.R.T


def _rot(yaw: float) -> np.ndarray:
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([[c, -s], [s, c]])


def _wrap(a: np.ndarray | float) -> np.ndarray:
    return (np.asarray(a) + np.pi) % (2 * np.pi) - np.pi


class MpcController:
    """The MPC of Sec. 3.1 for both axes, one QP per 10 ms cycle (module docstring)."""

    def __init__(
        self,
        params: MpcParams | None = None,
        support: ZmpParams | None = None,
        solver: QpSolver | None = None,
        cache_size: int = 128,
    ) -> None:
        self.params = p = params or MpcParams()
        s = support or load_zmp_params()
        # along the foot walk.yaml's support rectangle (the FSR box); across it the MPC's own
        # bounds (wider than the FSR box the reference ZMP is designed for: the sole reaches
        # 40/50 mm, docs/chapter6.md §19)
        self.support = s = dataclasses.replace(
            s, support_y_inner=p.zmp_y_inner, support_y_outer=p.zmp_y_outer
        )
        m = p.support_margin
        if not (s.support_x_max - s.support_x_min > 2 * m) or not (
            s.support_y_inner + s.support_y_outer > 2 * m
        ):
            raise ParameterError(
                f"support_margin {m} leaves no support rectangle of {s.support_x_min}.."
                f"{s.support_x_max} x -{s.support_y_inner}..{s.support_y_outer}"
            )
        self.solver = solver or make_solver(p.solver, p.feasibility_tol)
        N, M = p.horizon_samples, p.footsteps
        self.N, self.M = N, M
        self.pred = pred = prediction_matrices(N, p.dt, p.com_height, p.gravity)
        # Q (3.19): jerk block; its Cholesky factor R_J (Q_J = R_Jᵀ R_J) and T_J = R_J⁻¹
        QJ = np.eye(N) + p.alpha * pred.B_S.T @ pred.B_S + p.beta * pred.B_P.T @ pred.B_P
        RJ = scipy.linalg.cholesky(QJ, lower=False)
        TJ = scipy.linalg.solve_triangular(RJ, np.eye(N), lower=False)
        self._QJ = _readonly(QJ)
        self._RJ = RJ
        self._TJ = TJ
        self._sg = math.sqrt(p.gamma)
        # f_J = T_Jᵀ b_J = G_x0 x0 + [G_X, G_V] (X_ref; Ẋ_ref)   (3.20 in y = R u)
        self._G_x0 = TJ.T @ (p.alpha * pred.B_S.T @ pred.A_S + p.beta * pred.B_P.T @ pred.A_P)
        self._G_XV = np.hstack([-p.beta * TJ.T @ pred.B_P.T, -p.alpha * TJ.T @ pred.B_S.T])
        self._W = pred.B_Z @ TJ  # ZMP rows in y: B_Z Ẍ = B_Z T_J y_J
        self._A_Z = np.asarray(pred.A_Z)
        self._A_P = np.asarray(pred.A_P)
        self._B_P = np.asarray(pred.B_P)
        # simple bounds (3.30/3.31): the stance foot within ε of the frame's origin; jerks free
        n = 2 * N + 2 * M
        lb, ub = np.full(n, -np.inf), np.full(n, np.inf)
        lb[[2 * N, 2 * N + M]] = -self._sg * p.stance_epsilon
        ub[[2 * N, 2 * N + M]] = self._sg * p.stance_epsilon
        self._lb, self._ub = _readonly(lb), _readonly(ub)
        self._cache: OrderedDict[bytes, tuple[dict[str, np.ndarray], np.ndarray]] = OrderedDict()
        self._cache_size = cache_size
        self.cache_hits = 0
        self.cache_misses = 0
        self.counts = {
            "cycles": 0,
            "optimal": 0,
            "soft": 0,
            "shifted": 0,
            "infeasible": 0,
            "model_failed": 0,
        }
        self.last_cause = ""
        self.last_problems: list[tuple[str, LdpProblem, np.ndarray | None]] = []
        self.reset((0.0, 0.0))

    # -- state ------------------------------------------------------------------------------
    def reset(self, com_xy: Any, com_vel_xy: Any | None = None) -> None:
        """At rest at ``com_xy`` (velocity ``com_vel_xy``, acceleration 0); next sample k = 0."""
        c = np.asarray(com_xy, dtype=float).reshape(2)
        v = np.zeros(2) if com_vel_xy is None else np.asarray(com_vel_xy, float).reshape(2)
        if not (np.all(np.isfinite(c)) and np.all(np.isfinite(v))):
            raise ValueError(f"reset state must be finite, got {c}, {v}")
        self._x = np.array([c, v, np.zeros(2)])
        self._prev: tuple[np.ndarray, dict[tuple[int, int], np.ndarray]] | None = None
        self._k = 0

    @property
    def state(self) -> np.ndarray:
        """``x̂_k`` (3, 2), rows c, ċ, c̈ (a copy)."""
        return self._x.copy()

    @property
    def zmp(self) -> np.ndarray:
        """Model ZMP of ``x̂_k`` (eq. 2.1)."""
        p = self.params
        return self._x[0] - p.com_height / p.gravity * self._x[2]

    @property
    def sample(self) -> int:
        return self._k

    @property
    def diagnostics(self) -> dict[str, Any]:
        """Counters and the last fallback's cause (published by the node as diagnostics)."""
        return {
            **self.counts,
            "solver": self.solver.name,
            "last_cause": self.last_cause,
            "configurations_cached": len(self._cache),
            "cache_hits": self.cache_hits,
            "cache_misses": self.cache_misses,
        }

    # -- QP assembly ------------------------------------------------------------------------
    def _box(self, side: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Support rectangle (lo, hi) (…, 2) in the sole frame of feet with lateral sign side."""
        s, m = self.support, self.params.support_margin
        side = np.asarray(side)
        lo = np.stack(
            [
                np.full(side.shape, s.support_x_min + m),
                np.where(side > 0, -s.support_y_inner, -s.support_y_outer) + m,
            ],
            axis=-1,
        )
        hi = np.stack(
            [
                np.full(side.shape, s.support_x_max - m),
                np.where(side > 0, s.support_y_outer, s.support_y_inner) - m,
            ],
            axis=-1,
        )
        return lo, hi

    def _rows(self, sch: SupportSchedule, yaw0: float) -> dict[str, np.ndarray]:
        """Per-sample support geometry: angle, box, and the foot weights (variables, consts)."""
        M = sch.M
        yaw_var = _wrap(sch.foot_yaw - yaw0)
        yaw_const = _wrap(sch.const_feet[:, 2] - yaw0) if len(sch.const_feet) else np.zeros(0)
        side_var = sch.foot_side
        side_const = sch.const_feet[:, 3] if len(sch.const_feet) else np.zeros(0)

        def pick(arr_var: np.ndarray, arr_const: np.ndarray, idx: np.ndarray) -> np.ndarray:
            out = np.empty((len(idx), *arr_var.shape[1:]))
            v = idx >= 0
            out[v] = arr_var[idx[v]]
            if np.any(~v):
                out[~v] = arr_const[-idx[~v] - 1]
            return out

        a, b, w = sch.row_a, sch.row_b, sch.row_w
        phi = (1 - w) * pick(yaw_var, yaw_const, a) + w * pick(yaw_var, yaw_const, b)
        lo_a, hi_a = self._box(pick(side_var, side_const, a))
        lo_b, hi_b = self._box(pick(side_var, side_const, b))
        lo = (1 - w)[:, None] * lo_a + w[:, None] * lo_b
        hi = (1 - w)[:, None] * hi_a + w[:, None] * hi_b
        p = self.params
        left = side_var[1:] > 0
        foot_lo = np.stack(
            [np.full(M - 1, -p.step_backward), np.where(left, -p.step_inward, -p.step_outward)],
            axis=1,
        )
        foot_hi = np.stack(
            [np.full(M - 1, p.step_forward), np.where(left, p.step_outward, p.step_inward)],
            axis=1,
        )
        U = np.zeros((len(a), M))  # (3.17) weights of the variable feet
        Uc = np.zeros((len(a), max(len(sch.const_feet), 1)))  # weights of constant feet
        rows = np.arange(len(a))
        for idx, wt in ((a, 1 - w), (b, w)):
            v = idx >= 0
            np.add.at(U, (rows[v], idx[v]), wt[v])
            np.add.at(Uc, (rows[~v], -idx[~v] - 1), wt[~v])
        return {
            "phi": phi,
            "c": np.cos(phi),
            "s": np.sin(phi),
            "lo": np.concatenate([lo[:, 0], lo[:, 1]]),  # local x' rows, then y' rows
            "hi": np.concatenate([hi[:, 0], hi[:, 1]]),
            "U": U,
            "Uc": Uc,
            "yaw_var": yaw_var,
            "ct": np.cos(yaw_var[1:]),
            "st": np.sin(yaw_var[1:]),
            "foot_lo": foot_lo,  # d^F box of each future foot in its frame (3.28/3.29)
            "foot_hi": foot_hi,
        }

    def _configuration(
        self, sch: SupportSchedule, yaw0: float
    ) -> tuple[dict[str, np.ndarray], np.ndarray]:
        """Geometry (:meth:`_rows`) and constraint matrix (:meth:`_matrix`) of a support
        configuration, cached: they depend only on the rows of ``U`` and the feet's yaws
        relative to the stance foot and sides, not on positions, state or references."""
        yaw_rel = np.round(_wrap(sch.foot_yaw - yaw0), 9)
        cst = sch.const_feet
        key = b"".join(
            (
                sch.row_a.tobytes(),
                sch.row_b.tobytes(),
                np.round(sch.row_w, 9).tobytes(),
                yaw_rel.tobytes(),
                sch.foot_side.tobytes(),
                np.round(_wrap(cst[:, 2] - yaw0), 9).tobytes() if len(cst) else b"",
                cst[:, 3].tobytes() if len(cst) else b"",
            )
        )
        hit = self._cache.get(key)
        if hit is not None:
            self._cache.move_to_end(key)
            self.cache_hits += 1
            return hit
        self.cache_misses += 1
        geo = self._rows(sch, yaw0)
        for v in geo.values():
            v.setflags(write=False)
        # the matrix stays writable: daqp's binding takes no read-only buffer (a copy per
        # cycle cost ~0.1 ms); problems share it, nobody may modify it
        out = (geo, self._matrix(geo))
        self._cache[key] = out
        if len(self._cache) > self._cache_size:
            self._cache.popitem(last=False)
        return out

    def _matrix(self, geo: dict[str, np.ndarray]) -> np.ndarray:
        """Constraint rows in ``y``: ZMP rows (3.25) for the local x' and y' axis of each
        sample's support, then 2 rows per future foot (3.28/3.29 in the foot's frame)."""
        N, M, W, sg = self.N, self.M, self._W, self._sg
        c, s = np.cos(geo["phi"]), np.sin(geo["phi"])
        U = geo["U"] / sg
        n = 2 * N + 2 * M
        A = np.zeros((2 * N + 2 * (M - 1), n))
        # local x' row: ( c, s)·(P − U F);  local y' row: (−s, c)·(P − U F)
        A[:N, :N] = c[:, None] * W
        A[:N, N : 2 * N] = s[:, None] * W
        A[:N, 2 * N : 2 * N + M] = -c[:, None] * U
        A[:N, 2 * N + M :] = -s[:, None] * U
        A[N : 2 * N, :N] = -s[:, None] * W
        A[N : 2 * N, N : 2 * N] = c[:, None] * W
        A[N : 2 * N, 2 * N : 2 * N + M] = s[:, None] * U
        A[N : 2 * N, 2 * N + M :] = -c[:, None] * U
        # foot bounds (3.28/3.29) in each future foot's own frame
        th = geo["yaw_var"][1:]
        r = 2 * N + 2 * np.arange(M - 1)
        j = np.arange(1, M)
        A[r, 2 * N + j] = np.cos(th) / sg
        A[r, 2 * N + M + j] = np.sin(th) / sg
        A[r + 1, 2 * N + j] = -np.sin(th) / sg
        A[r + 1, 2 * N + M + j] = np.cos(th) / sg
        return A

    def _frame(self, sch: SupportSchedule) -> _Frame:
        yaw = float(sch.foot_yaw[0])
        return _Frame(sch.foot_ref[0].astype(float).copy(), yaw, _rot(yaw))

    def build_problem(
        self,
        schedule: SupportSchedule,
        com_ref: np.ndarray,
        com_vel_ref: np.ndarray,
        state: np.ndarray | None = None,
        foot_offset: np.ndarray | None = None,
    ) -> tuple[LdpProblem, _Frame]:
        """The hard QP of this cycle in least-distance form, and the frame it is posed in;
        ``foot_offset`` (2,) world: added to the γ term's reference of every free foot."""
        p = self.params
        N, M, sg = self.N, self.M, self._sg
        if schedule.N != N or schedule.M != M:
            raise ValueError(
                f"schedule has N={schedule.N}, M={schedule.M}; controller N={N}, M={M}"
            )
        X_ref = np.asarray(com_ref, dtype=float)
        V_ref = np.asarray(com_vel_ref, dtype=float)
        if X_ref.shape != (N, 2) or V_ref.shape != (N, 2):
            raise ValueError(f"com_ref and com_vel_ref must have shape ({N}, 2)")
        if not (np.all(np.isfinite(X_ref)) and np.all(np.isfinite(V_ref))):
            raise ValueError("com_ref / com_vel_ref contain non-finite values")
        x = self._x if state is None else np.asarray(state, dtype=float)
        fr = self._frame(schedule)
        geo, A = self._configuration(schedule, fr.yaw)
        # everything in the stance foot's frame (its origin is the plan's stance foot)
        R, o = fr.R, fr.origin
        xl = np.stack([(x[0] - o) @ R, x[1] @ R, x[2] @ R])
        XVl = np.concatenate([(X_ref - o) @ R, V_ref @ R])
        free = schedule.foot_free
        anchor = np.where(free[:, None], schedule.foot_center, schedule.foot_ref)
        Al = (anchor - o) @ R  # the d^F boxes' centres
        target = Al  # the γ term's reference
        if foot_offset is not None:
            shift = np.where(free[:, None], np.asarray(foot_offset, float), 0.0)
            target = Al + shift @ R
        # cost (3.19/3.20) in y = R u: f = R⁻ᵀ b. γ anchors a free foot to its plan *without*
        # its own modification (the d^F box's centre): a modification no longer needed is
        # taken back, none accumulates
        fJ = self._G_x0 @ xl + self._G_XV @ XVl  # (N, 2)
        f = np.concatenate([fJ[:, 0], fJ[:, 1], -sg * target[:, 0], -sg * target[:, 1]])
        # ZMP rows (3.26/3.27): lo ≤ e·(A_Z x + B_Z Ẍ − U F − U_c F_c) ≤ hi
        az = self._A_Z @ xl  # (N, 2) free response of the ZMP
        n_const = len(schedule.const_feet)
        if n_const:
            az = az - geo["Uc"][:, :n_const] @ ((schedule.const_feet[:, :2] - o) @ R)
        c, s = geo["c"], geo["s"]
        ezmp = np.concatenate([c * az[:, 0] + s * az[:, 1], c * az[:, 1] - s * az[:, 0]])
        # foot rows: e·F_j within the d^F box around its centre (or ε around the plan)
        eps = p.stance_epsilon
        fl = geo["foot_lo"]
        fh = geo["foot_hi"]
        Al1 = Al[1:]
        cx = geo["ct"] * Al1[:, 0] + geo["st"] * Al1[:, 1]
        cy = geo["ct"] * Al1[:, 1] - geo["st"] * Al1[:, 0]
        fr1 = free[1:]
        lo_f = np.empty(2 * (M - 1))
        hi_f = np.empty(2 * (M - 1))
        lo_f[0::2] = cx + np.where(fr1, fl[:, 0], -eps)
        hi_f[0::2] = cx + np.where(fr1, fh[:, 0], eps)
        lo_f[1::2] = cy + np.where(fr1, fl[:, 1], -eps)
        hi_f[1::2] = cy + np.where(fr1, fh[:, 1], eps)
        lo = np.concatenate([geo["lo"] - ezmp, lo_f])
        hi = np.concatenate([geo["hi"] - ezmp, hi_f])
        # simple bounds: the stance foot within ε of its plan = the frame's origin (3.30/3.31)
        return LdpProblem(f=f, A=A, lo=lo, hi=hi, lb=self._lb, ub=self._ub), fr

    def soft_problem(self, hard: LdpProblem) -> LdpProblem:
        """The fallback QP: one slack ``σ ≥ 0`` on all ZMP rows (``y_σ = sqrt(w_q) σ``)."""
        p = self.params
        N2 = 2 * self.N
        sq = math.sqrt(p.slack_weight)
        Az = hard.A[:N2]
        col = np.full((N2, 1), 1.0 / sq)
        A = np.block(
            [
                [Az, -col],
                [Az, col],
                [hard.A[N2:], np.zeros((hard.m - N2, 1))],
            ]
        )
        inf = np.full(N2, np.inf)
        lo = np.concatenate([-inf, hard.lo[:N2], hard.lo[N2:]])
        hi = np.concatenate([hard.hi[:N2], inf, hard.hi[N2:]])
        f = np.concatenate([hard.f, [p.slack_linear_weight / sq]])
        lb = np.concatenate([hard.lb, [0.0]])
        ub = np.concatenate([hard.ub, [np.inf]])
        return LdpProblem(f=f, A=A, lo=lo, hi=hi, lb=lb, ub=ub)

    def decode(self, y: np.ndarray, frame: _Frame) -> tuple[np.ndarray, np.ndarray]:
        """``(jerk (N,2), feet (M,2))`` in the world from a solution ``y`` (u = R⁻¹ y)."""
        N, M = self.N, self.M
        jl = np.stack([self._TJ @ y[:N], self._TJ @ y[N : 2 * N]], axis=1)
        fl = np.stack([y[2 * N : 2 * N + M], y[2 * N + M : 2 * N + 2 * M]], axis=1) / self._sg
        return frame.vec_to_world(jl), frame.to_world(fl)

    def encode(
        self, jerk: np.ndarray, feet: np.ndarray, frame: _Frame, slack: bool = False
    ) -> np.ndarray:
        """``y`` of a world-frame ``(jerk, feet)`` (warm starts)."""
        jl = frame.vec_to_local(jerk)
        fl = frame.to_local(feet) * self._sg
        y = np.concatenate([self._RJ @ jl[:, 0], self._RJ @ jl[:, 1], fl[:, 0], fl[:, 1]])
        return np.concatenate([y, [0.0]]) if slack else y

    # -- the cycle --------------------------------------------------------------------------
    def _warm(self, sch: SupportSchedule, fr: _Frame) -> tuple[np.ndarray, np.ndarray] | None:
        """Previous solution shifted by one sample, feet matched by identity (world)."""
        if self._prev is None:
            return None
        jerk, feet_by_id = self._prev
        j = np.vstack([jerk[1:], jerk[-1:]])
        feet = sch.foot_ref.copy()
        for i, fid in enumerate(sch.foot_id):
            if fid is not None and fid in feet_by_id and i > 0:
                feet[i] = feet_by_id[fid]
        return j, feet

    def _model_jerk(
        self,
        schedule: SupportSchedule,
        com_ref: np.ndarray,
        com_vel_ref: np.ndarray,
        y: np.ndarray,
        foot_offset: np.ndarray | None,
    ) -> tuple[np.ndarray | None, float, float]:
        """``jerk_from_model``: the jerks of the QP posed from the model state ``x̂_k`` with
        every foot fixed where the solution ``y`` (posed from the offset state) put it; the
        same frame (the stance foot's), so the foot rows of ``y`` carry over. ``None`` if that
        QP fails (counted; the first QP's jerk is used)."""
        hard, fr = self.build_problem(schedule, com_ref, com_vel_ref, None, foot_offset)
        n2 = 2 * self.N
        r = hard.A[n2:] @ y
        tol = 0.1 * self.params.feasibility_tol
        lo, hi = hard.lo.copy(), hard.hi.copy()
        lo[n2:] = r - tol
        hi[n2:] = r + tol
        fixed = LdpProblem(f=hard.f, A=hard.A, lo=lo, hi=hi, lb=hard.lb, ub=hard.ub)
        self.last_problems.append(("model", fixed, None))
        sol = self.solver.solve(fixed)
        if not sol.ok or sol.y is None:
            self.counts["model_failed"] += 1
            self.last_cause = f"model-jerk QP {sol.status}: the offset QP's jerk is used"
            _LOG.warning("MPC cycle %d: %s", self._k, self.last_cause)
            return None, sol.solve_time, sol.cpu_time
        return self.decode(sol.y, fr)[0], sol.solve_time, sol.cpu_time

    def step(
        self,
        schedule: SupportSchedule,
        com_ref: np.ndarray,
        com_vel_ref: np.ndarray,
        observer_error: np.ndarray | None = None,
        state_offset: np.ndarray | None = None,
        foot_offset: np.ndarray | None = None,
    ) -> MpcStep:
        """One cycle: QP (with fallback) from ``x̂_k``, ``x̂_{k+1} = A x̂_k + B c⃛_k + e_k``.

        ``com_ref``/``com_vel_ref`` (N, 2): ``X_ref``/``Ẋ_ref`` of samples ``k+1 .. k+N``
        (:func:`com_reference_filter`). ``state_offset`` (3, 2): the QP is posed from
        ``x̂_k + offset`` (the real state as a separate estimate sees it); the model itself
        is integrated without it. ``foot_offset`` (2,): shifts the footstep reference of the
        free feet (:meth:`build_problem`; the ``d^F`` boxes stay). Bad shapes or non-finite
        inputs raise ``ValueError`` before anything changes; a failed QP never does
        (fallback, counted).
        """
        e = np.zeros((3, 2)) if observer_error is None else np.asarray(observer_error, float)
        if e.shape != (3, 2) or not np.all(np.isfinite(e)):
            raise ValueError(f"observer_error must be finite with shape (3, 2), got {e.shape}")
        x0 = None
        if state_offset is not None:
            off = np.asarray(state_offset, dtype=float)
            if off.shape != (3, 2) or not np.all(np.isfinite(off)):
                raise ValueError(f"state_offset must be finite with shape (3, 2), got {off.shape}")
            x0 = self._x + off
        if foot_offset is not None:
            foot_offset = np.asarray(foot_offset, dtype=float)
            if foot_offset.shape != (2,) or not np.all(np.isfinite(foot_offset)):
                raise ValueError(f"foot_offset must be finite with shape (2,), got {foot_offset}")
        hard, fr = self.build_problem(schedule, com_ref, com_vel_ref, x0, foot_offset)
        warm = self._warm(schedule, fr)  # also the "shifted" fallback
        y_warm = None if warm is None or not self.params.warm_start else self.encode(*warm, fr)
        self.counts["cycles"] += 1
        self.last_problems = [("hard", hard, y_warm)]
        sol = self.solver.solve(hard, y_warm)
        solve_time, iters = sol.solve_time, sol.iterations  # -1: not reported
        solve_cpu = sol.cpu_time
        status, cause, slack = "optimal", "", 0.0
        y = sol.y if sol.ok else None
        if y is None:
            if sol.status == "infeasible":
                self.counts["infeasible"] += 1
            soft = self.soft_problem(hard)
            y_soft = None if y_warm is None else np.concatenate([y_warm, [0.0]])
            self.last_problems.append(("soft", soft, y_soft))
            sol2 = self.solver.solve(soft, y_soft)
            solve_time += sol2.solve_time
            solve_cpu += sol2.cpu_time
            iters = iters + sol2.iterations if min(iters, sol2.iterations) >= 0 else -1
            hard_text = f"hard QP {sol.status}" + (f" ({sol.detail})" if sol.detail else "")
            if sol2.ok:
                assert sol2.y is not None
                slack = float(sol2.y[-1]) / math.sqrt(self.params.slack_weight)
                y = sol2.y[:-1]
                status = "soft"
                cause = f"{hard_text}; soft QP: ZMP rows relaxed by {slack * 1e3:.3f} mm"
            else:
                status = "shifted"
                cause = (
                    f"{hard_text}; soft QP {sol2.status}"
                    + (f" ({sol2.detail})" if sol2.detail else "")
                    + ": previous solution shifted"
                )
        if y is not None:
            jerk, feet = self.decode(y, fr)
            if x0 is not None and self.params.jerk_from_model and np.any(x0 != self._x):
                jerk2, t2, c2 = self._model_jerk(schedule, com_ref, com_vel_ref, y, foot_offset)
                solve_time += t2
                solve_cpu += c2
                if jerk2 is not None:
                    jerk = jerk2
        elif warm is not None:
            jerk, feet = warm
            jerk = jerk.copy()
            jerk[-1] = 0.0
        else:
            jerk, feet = np.zeros((self.N, 2)), schedule.foot_ref.copy()
        self.counts[status] += 1
        if status != "optimal":
            self.last_cause = cause
            _LOG.warning("MPC cycle %d: %s", self._k, cause)
        # predictions (world), then the model one step ahead (+ e_k)
        x = self._x
        X = self._A_P @ x + self._B_P @ jerk
        P = self._A_Z @ x + self.pred.B_Z @ jerk
        A, B = self.pred.A, self.pred.B
        x_next = A @ x + np.outer(B, jerk[0]) + e
        if not np.all(np.isfinite(x_next)):  # cannot happen with finite inputs; never hand on NaN
            raise ValueError("MPC produced a non-finite state")
        self._x = x_next
        self._prev = (
            jerk,
            {fid: feet[i].copy() for i, fid in enumerate(schedule.foot_id) if fid is not None},
        )
        k = self._k
        self._k += 1
        h = self.params.com_height / self.params.gravity
        return MpcStep(
            k=k,
            state_next=x_next.copy(),
            zmp_next=x_next[0] - h * x_next[2],
            jerk=jerk,
            feet=feet,
            feet_ref=schedule.foot_ref.copy(),
            foot_id=schedule.foot_id,
            predicted_com=X,
            predicted_zmp=P,
            status=status,
            cause=cause,
            slack=slack,
            iterations=iters,
            solve_time=solve_time,
            solve_cpu=solve_cpu,
        )
