"""Closed-form leg inverse kinematics of the Nao with the coupled HipYawPitch (§5.6).

After Graf, Härtl, Röfer, Laue (2009, B-Human): move the sole target to the ankle, express
it relative to the hip, get the knee from the hip–ankle distance (law of cosines), the
ankle roll/pitch from the hip seen from the ankle, then the hip joints. The Nao's
``HipYawPitch`` axes are tilted 45° in the y-z plane (left ``(0, 1, -1)/√2``, right
``(0, 1, 1)/√2``, mirror images: equal angles turn the feet symmetrically).

Coupling rule (one motor, 11 DoF)
    Each leg on its own would need its own yaw-pitch angle ``q0_L`` / ``q0_R`` (6-D pose,
    6 joints). The shared angle is their mean, ``q0 = (q0_L + q0_R) / 2`` (or, with
    ``hip_yaw_from="left"``/``"right"``, one leg's own value, e.g. the stance leg's, which
    then is exact and the other leg takes the whole yaw residual). With ``q0`` fixed each
    leg then has 5 joints; they reach the requested sole *position* exactly and keep the
    sole *plane* exactly (sole normal = requested normal, so the foot lands flat),
    and only the yaw about the sole normal is left over: ``IKResult.yaw_residual`` (achieved
    minus requested, per leg). Targets generated from a configuration with equal hip
    yaw-pitch angles have ``q0_L = q0_R`` and are solved exactly. ``q0_L`` depends on the
    foot's position too, so mirror-image yaws with unequal positions (one foot ahead while
    turning) leave a small residual (bench: up to ≈ 0.04 rad for ±4 cm steps, ±0.3 rad turns).

Branch
    The knee-forward branch ``KneePitch ≥ 0`` (the URDF's −0.092 rad over-extension is not
    used); ankle roll and hip roll are taken in (−π/2, π/2), which contains their limits.

Unreachable and bad targets never raise and never give NaN: the hip–ankle distance is
clamped to the range the knee limits allow (too far → straight leg pointing at the target),
every angle is clipped to its URDF limit, and ``reachable`` is False with the reasons
listed. Non-finite input returns the previous valid solution (or the default pose, all leg
angles 0) with reason ``"non_finite_input"``. Feet closer than ``min_foot_separation``
sideways (measured in the frame of the mean foot yaw) or crossed give ``"crossing"``.

The same component-wise formulas run on Python floats (:meth:`LegIK.solve`, ~tens of µs)
and on numpy arrays (:meth:`LegIK.solve_batch`, vectorised).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np

from walk_control.core.kinematics import NaoKinematics, check_pose
from walk_control.core.params import (
    ParameterError,
    config_path,
    from_mapping,
    load_section,
    require_nonnegative,
    require_positive,
)
from walk_control.core.robot_model import LEFT_LEG_JOINTS, LEG_JOINTS, RIGHT_LEG_JOINTS

_TAU = 2.0 * math.pi
_SQRT_HALF = math.sqrt(0.5)


@dataclass(frozen=True)
class LegIKParams:
    """Tolerances of the leg IK (``config/kinematics.yaml``, section ``leg_ik``)."""

    min_foot_separation: float = 0.07  # [m] lateral sole-origin distance below which "crossing"
    yaw_tolerance: float = 0.01  # [rad] |yaw_residual| above which the target is unreachable
    limit_tolerance: float = 1e-9  # [rad] clipping by more than this counts as a limit hit

    def __post_init__(self) -> None:
        require_nonnegative("leg_ik.min_foot_separation", self.min_foot_separation)
        require_positive("leg_ik.yaw_tolerance", self.yaw_tolerance)
        require_nonnegative("leg_ik.limit_tolerance", self.limit_tolerance)

    @classmethod
    def from_file(cls, path: str | Path | None = None, node: str = "leg_ik") -> LegIKParams:
        path = config_path("kinematics.yaml") if path is None else Path(path)
        return from_mapping(cls, load_section(path, node), source=str(path), strict=False)


@dataclass(frozen=True)
class IKResult:
    """Leg joint angles (12 names, both HipYawPitch equal) and how well the target was met."""

    angles: dict[str, float]
    reachable: bool
    reasons: tuple[str, ...] = ()
    yaw_residual: tuple[float, float] = (0.0, 0.0)  # [rad] achieved − requested (left, right)
    hip_yaw_pitch_per_leg: tuple[float, float] = (0.0, 0.0)  # [rad] q0_L, q0_R before sharing

    @property
    def array(self) -> np.ndarray:
        """Angles in LEG_JOINTS order."""
        return np.array([self.angles[n] for n in LEG_JOINTS])


def _scalar_clip(x: float, lo: float, hi: float) -> float:
    return lo if x < lo else hi if x > hi else x


_MATH = SimpleNamespace(
    sin=math.sin,
    cos=math.cos,
    atan2=math.atan2,
    acos=math.acos,
    sqrt=math.sqrt,
    clip=_scalar_clip,
    sign=lambda x: 1.0 if x >= 0.0 else -1.0,
    wrap=lambda x: math.remainder(x, _TAU),
    where=lambda c, a, b: a if c else b,
)
_NUMPY = SimpleNamespace(
    sin=np.sin,
    cos=np.cos,
    atan2=np.arctan2,
    acos=np.arccos,
    sqrt=np.sqrt,
    clip=np.clip,
    sign=lambda x: np.where(x >= 0.0, 1.0, -1.0),
    wrap=lambda x: np.remainder(x + math.pi, _TAU) - math.pi,
    where=np.where,
)


@dataclass(frozen=True)
class _LegGeometry:
    """Constants of one leg read from the URDF (checked against the Nao's structure)."""

    side: float  # +1 left, -1 right
    hip: tuple[float, float, float]  # hip (HipYawPitch origin) in torso [m]
    axis: tuple[float, float, float]  # HipYawPitch axis in torso
    thigh: float  # hip -> knee [m]
    tibia: float  # knee -> ankle [m]
    foot: float  # ankle -> sole, along the ankle frame's -z [m]
    lower: tuple[float, ...]  # 6 limits, chain order
    upper: tuple[float, ...]
    names: tuple[str, ...] = field(default=())


def _leg_geometry(kin: NaoKinematics, names: tuple[str, ...], sole: str, side: float) -> Any:
    m = kin.model
    jids = [m.getJointId(n) for n in names]
    pl = [m.jointPlacements[j] for j in jids]
    for j, p in zip(names, pl, strict=True):
        if not np.allclose(p.rotation, np.eye(3)):
            raise ValueError(f"leg IK: joint {j} has a rotated origin; not the Nao leg")
    expected = ["RevoluteUnaligned", "RX", "RY", "RY", "RY", "RX"]
    for j, jid, e in zip(names, jids, expected, strict=True):
        if not m.joints[jid].shortname().endswith(e):
            raise ValueError(f"leg IK: joint {j} is {m.joints[jid].shortname()}, expected {e}")
    axis = np.asarray(m.joints[jids[0]].extract().axis, dtype=float)
    if not np.allclose(axis, [0.0, _SQRT_HALF, -side * _SQRT_HALF], atol=1e-6):
        raise ValueError(f"leg IK: {names[0]} axis {axis} is not the Nao's 45° axis")
    zero_offsets = [pl[1], pl[2], pl[5]]
    if any(np.linalg.norm(p.translation) > 1e-12 for p in zero_offsets):
        raise ValueError("leg IK: hip or ankle joints are not co-located")
    knee, ankle = pl[3].translation, pl[4].translation
    if abs(knee[0]) + abs(knee[1]) > 1e-12 or abs(ankle[0]) + abs(ankle[1]) > 1e-12:
        raise ValueError("leg IK: thigh/tibia not along z")
    sole_frame = m.frames[m.getFrameId(sole)]
    st = sole_frame.placement.translation
    if sole_frame.parentJoint != jids[5] or abs(st[0]) + abs(st[1]) > 1e-12:
        raise ValueError(f"leg IK: {sole} is not straight below the ankle")
    if not np.allclose(sole_frame.placement.rotation, np.eye(3)):
        raise ValueError(f"leg IK: {sole} is rotated relative to the ankle")
    lim = [kin.joint_limits[n] for n in names]
    return _LegGeometry(
        side=side,
        hip=tuple(float(v) for v in pl[0].translation),
        axis=tuple(float(v) for v in (0.0, _SQRT_HALF, -side * _SQRT_HALF)),
        thigh=float(-knee[2]),
        tibia=float(-ankle[2]),
        foot=float(-st[2]),
        lower=tuple(lo for lo, _ in lim),
        upper=tuple(hi for _, hi in lim),
        names=names,
    )


def _hip_yaw_pitch(xp: Any, g: _LegGeometry, T: tuple) -> Any:
    """The leg's own HipYawPitch for a full 6-D target (6 joints, 6 DoF).

    With ``M`` = ankle relative to the hip, the hip seen from the ankle ``-Rᵀm`` gives the
    ankle roll ``q5``; then the y-column of ``R·Rx(-q5)`` (independent of the pitch joints)
    equals ``Rot(a, q0)·Rx(q1)·e_y``, whose ZXY decomposition gives ``q0``.
    """
    _r00, r01, r02, _r10, r11, r12, _r20, r21, r22, px, py, pz = T
    f = g.foot
    mx = px + f * r02 - g.hip[0]
    my = py + f * r12 - g.hip[1]
    mz = pz + f * r22 - g.hip[2]
    # hip position in the ankle frame
    hy = -(r01 * mx + r11 * my + r21 * mz)
    hz = -(r02 * mx + r12 * my + r22 * mz)
    sg = xp.sign(hz)
    q5 = xp.atan2(hy * sg, hz * sg)
    c5, s5 = xp.cos(q5), xp.sin(q5)
    h1x = c5 * r01 - s5 * r02
    h1y = c5 * r11 - s5 * r12
    h1z = c5 * r21 - s5 * r22
    if g.side > 0:
        return xp.atan2(h1x, (h1y + h1z) * _SQRT_HALF)
    return xp.atan2(-h1x, (h1y - h1z) * _SQRT_HALF)


def _leg_fixed_yaw(xp: Any, g: _LegGeometry, T: tuple, q0: Any) -> tuple:
    """Five remaining joints for a fixed HipYawPitch ``q0``: exact position and sole plane.

    Returns ``(q0..q5 clipped, raw q1..q5, leg_too_long, leg_too_short, yaw_residual)``.
    """
    r00, _r01, r02, r10, _r11, r12, r20, _r21, r22, px, py, pz = T
    f = g.foot
    mx = px + f * r02 - g.hip[0]
    my = py + f * r12 - g.hip[1]
    mz = pz + f * r22 - g.hip[2]
    # undo the hip yaw-pitch: v' = Rot(a, -q0) v = v c + (a × v)(-s) + a (a·v)(1 - c)
    ay, az = g.axis[1], g.axis[2]
    c0, s0 = xp.cos(q0), xp.sin(q0)
    k0 = 1.0 - c0

    def unrot(vx: Any, vy: Any, vz: Any) -> tuple:
        d = ay * vy + az * vz
        cx, cy, cz = ay * vz - az * vy, az * vx, -ay * vx  # a × v with a_x = 0
        return (
            vx * c0 - cx * s0,
            vy * c0 - cy * s0 + ay * d * k0,
            vz * c0 - cz * s0 + az * d * k0,
        )

    wx, wy, wz = unrot(mx, my, mz)
    nx, ny, nz = unrot(r02, r12, r22)  # requested sole normal
    xx, xy, xz = unrot(r00, r10, r20)  # requested sole x-axis
    # hip roll: Rx(-q1) w has no y component (foot below the hip in the rolled frame)
    sg = xp.sign(-wz)
    q1 = xp.atan2(wy * sg, -wz * sg)
    c1, s1 = xp.cos(q1), xp.sin(q1)
    pz_ = -wy * s1 + wz * c1  # planar leg vector (wx, pz_)
    l1, l2 = g.thigh, g.tibia
    c3_raw = (wx * wx + pz_ * pz_ - l1 * l1 - l2 * l2) / (2.0 * l1 * l2)
    c3_min = math.cos(g.upper[3])
    c3_max = math.cos(max(g.lower[3], 0.0))
    c3 = xp.clip(c3_raw, c3_min, c3_max)
    q3 = xp.acos(c3)
    s3 = xp.sin(q3)
    # hip pitch: Ry(q2) (−l2 s3, −l1 − l2 c3) = (wx, pz_), angles taken of the negated vectors
    q2 = xp.wrap(xp.atan2(-wx, -pz_) - xp.atan2(l2 * s3, l1 + l2 * c3))
    # sole normal in the rolled frame: (c5 sin S, -s5, c5 cos S), S = q2 + q3 + q4
    ny1 = ny * c1 + nz * s1
    nz1 = -ny * s1 + nz * c1
    q5 = xp.atan2(-ny1, xp.sqrt(nx * nx + nz1 * nz1))
    S = xp.atan2(nx, nz1)
    q4 = xp.wrap(S - q2 - q3)
    # yaw left over about the sole normal: achieved x-axis (cos S, 0, -sin S) vs requested
    cS, sS = xp.cos(S), xp.sin(S)
    c5, s5 = xp.cos(q5), xp.sin(q5)
    xy1 = xy * c1 + xz * s1
    xz1 = -xy * s1 + xz * c1
    # n = (c5 sS, -s5, c5 cS); cross(a, r)·n with a = (cS, 0, -sS), r = (xx, xy1, xz1)
    crx, cry, crz = sS * xy1, -sS * xx - cS * xz1, cS * xy1
    sin_res = -(crx * c5 * sS - cry * s5 + crz * c5 * cS)
    cos_res = cS * xx - sS * xz1
    yaw_res = xp.atan2(sin_res, cos_res)
    raw = (q0, q1, q2, q3, q4, q5)
    clipped = tuple(xp.clip(v, lo, hi) for v, lo, hi in zip(raw, g.lower, g.upper, strict=True))
    return clipped, raw, c3_raw > c3_max, c3_raw < c3_min, yaw_res


def _flat_pose(T: np.ndarray) -> tuple[float, ...]:
    """(r00, r01, r02, r10, ..., r22, px, py, pz) of one 4×4 as floats (one ``tolist``)."""
    (a, b, c, x), (d, e, f, y), (g, h, i, z) = T[:3].tolist()
    return (a, b, c, d, e, f, g, h, i, x, y, z)


def _components(T: np.ndarray) -> tuple:
    """(r00, r01, r02, r10, ..., r22, px, py, pz) of a 4×4 (or of a stack (..., 4, 4))."""
    R, p = T[..., :3, :3], T[..., :3, 3]
    return (
        R[..., 0, 0],
        R[..., 0, 1],
        R[..., 0, 2],
        R[..., 1, 0],
        R[..., 1, 1],
        R[..., 1, 2],
        R[..., 2, 0],
        R[..., 2, 1],
        R[..., 2, 2],
        p[..., 0],
        p[..., 1],
        p[..., 2],
    )


_YAW_WEIGHTS: dict[str, float] = {"mean": 0.5, "left": 1.0, "right": 0.0}


def _yaw_weight(hip_yaw_from: str) -> float:
    try:
        return _YAW_WEIGHTS[hip_yaw_from]
    except KeyError:
        raise ValueError(
            f"hip_yaw_from must be one of {sorted(_YAW_WEIGHTS)}, got {hip_yaw_from!r}"
        ) from None


class LegIK:
    """Both legs at once: sole poses in robot coordinates → 12 leg angles (11 DoF).

    Stateful only in one respect: the last valid solution is kept as the fallback for
    non-finite input.
    """

    def __init__(self, kinematics: NaoKinematics, params: LegIKParams | None = None) -> None:
        self.kinematics = kinematics
        self.params = params if params is not None else LegIKParams()
        if not isinstance(self.params, LegIKParams):
            raise ParameterError(f"params must be LegIKParams, got {type(self.params)}")
        self.left = _leg_geometry(kinematics, LEFT_LEG_JOINTS, "l_sole", 1.0)
        self.right = _leg_geometry(kinematics, RIGHT_LEG_JOINTS, "r_sole", -1.0)
        lo = max(self.left.lower[0], self.right.lower[0])
        hi = min(self.left.upper[0], self.right.upper[0])
        self._q0_limits = (lo, hi)
        self._fallback: dict[str, float] = dict.fromkeys(LEG_JOINTS, 0.0)

    # ------------------------------------------------------------------ scalar path
    def solve(
        self,
        left_sole_in_torso: np.ndarray,
        right_sole_in_torso: np.ndarray,
        hip_yaw_from: str = "mean",
    ) -> IKResult:
        """Solve both legs for sole targets in robot (torso) coordinates (4×4 each).

        ``hip_yaw_from``: ``"mean"`` (default rule) or ``"left"``/``"right"``: take the shared
        HipYawPitch from that leg alone, so that leg (e.g. the stance leg) is exact in yaw too
        and the other carries the whole yaw residual.
        """
        TL = check_pose("left_sole_in_torso", left_sole_in_torso)
        TR = check_pose("right_sole_in_torso", right_sole_in_torso)
        L, R = _flat_pose(TL), _flat_pose(TR)
        w = _yaw_weight(hip_yaw_from)
        if not all(map(math.isfinite, L + R)):
            return IKResult(dict(self._fallback), False, ("non_finite_input",))
        try:
            qL, qR, rawL, rawR, flags, yaw_res, q0s = self._solve(_MATH, L, R, w)
            failed = not all(map(math.isfinite, qL + qR))
        except (ValueError, OverflowError, ZeroDivisionError):
            failed = True
        if failed:  # absurd finite input (e.g. 1e300) overflowed
            return IKResult(dict(self._fallback), False, ("numerical_failure",))
        tol = self.params.limit_tolerance
        reasons: list[str] = []
        for side, too_long, too_short in (("left", flags[0], flags[1]), ("right", *flags[2:4])):
            if too_long:
                reasons.append(f"too_far_{side}")
            if too_short:
                reasons.append(f"too_close_{side}")
        for names, q, raw in ((LEFT_LEG_JOINTS, qL, rawL), (RIGHT_LEG_JOINTS, qR, rawR)):
            for n, v, r in zip(names, q, raw, strict=True):
                if abs(v - r) > tol:
                    reasons.append(f"limit_{n}")
        if max(abs(yaw_res[0]), abs(yaw_res[1])) > self.params.yaw_tolerance:
            reasons.append("yaw_coupling")
        if flags[4]:
            reasons.append("crossing")
        angles = dict(zip(LEFT_LEG_JOINTS, qL, strict=True))
        angles.update(zip(RIGHT_LEG_JOINTS, qR, strict=True))
        self._fallback = angles
        return IKResult(
            angles=dict(angles),
            reachable=not reasons,
            reasons=tuple(reasons),
            yaw_residual=(float(yaw_res[0]), float(yaw_res[1])),
            hip_yaw_pitch_per_leg=(float(q0s[0]), float(q0s[1])),
        )

    # ------------------------------------------------------------------ batch path
    def solve_batch(
        self,
        left_sole_in_torso: np.ndarray,
        right_sole_in_torso: np.ndarray,
        hip_yaw_from: str = "mean",
    ) -> tuple[np.ndarray, np.ndarray]:
        """Vectorised :meth:`solve` over stacks (N, 4, 4) → (angles (N, 12), reachable (N,)).

        Angles are in LEG_JOINTS order; non-finite rows get 0 (the default pose) and False.
        """
        TL = np.asarray(left_sole_in_torso, dtype=float)
        TR = np.asarray(right_sole_in_torso, dtype=float)
        if TL.ndim != 3 or TL.shape[1:] != (4, 4) or TR.shape != TL.shape:
            raise ValueError(f"expected two (N, 4, 4) stacks, got {TL.shape} and {TR.shape}")
        finite = np.all(np.isfinite(TL), axis=(1, 2)) & np.all(np.isfinite(TR), axis=(1, 2))
        TL = np.where(finite[:, None, None], TL, np.eye(4))
        TR = np.where(finite[:, None, None], TR, np.eye(4))
        with np.errstate(all="ignore"):
            qL, qR, rawL, rawR, flags, yaw_res, _ = self._solve(
                _NUMPY, _components(TL), _components(TR), _yaw_weight(hip_yaw_from)
            )
        angles = np.stack([*qL, *qR], axis=1)
        raw = np.stack([*rawL, *rawR], axis=1)
        finite &= np.all(np.isfinite(angles), axis=1)
        ok = finite & np.all(np.abs(angles - raw) <= self.params.limit_tolerance, axis=1)
        ok &= ~(flags[0] | flags[1] | flags[2] | flags[3] | flags[4])
        ok &= np.maximum(np.abs(yaw_res[0]), np.abs(yaw_res[1])) <= self.params.yaw_tolerance
        angles[~finite] = 0.0
        return angles, ok

    # ------------------------------------------------------------------ shared core
    def _solve(self, xp: Any, L: tuple, R: tuple, w: float) -> tuple:
        gl, gr = self.left, self.right
        q0l = _hip_yaw_pitch(xp, gl, L)
        q0r = _hip_yaw_pitch(xp, gr, R)
        q0_raw = w * q0l + (1.0 - w) * q0r  # the coupling rule (w = 1/2: mean)
        q0 = xp.clip(q0_raw, *self._q0_limits)
        qL, rawL, longL, shortL, resL = _leg_fixed_yaw(xp, gl, L, q0)
        qR, rawR, longR, shortR, resR = _leg_fixed_yaw(xp, gr, R, q0)
        # raw hip yaw-pitch = the shared value before clipping (limit hit shows there)
        rawL = (q0_raw, *rawL[1:])
        rawR = (q0_raw, *rawR[1:])
        # crossing: lateral distance of the sole origins in the frame of the mean foot yaw
        yl = xp.atan2(L[3], L[0])
        yr = xp.atan2(R[3], R[0])
        ym = xp.atan2(xp.sin(yl) + xp.sin(yr), xp.cos(yl) + xp.cos(yr))
        dx, dy = L[9] - R[9], L[10] - R[10]
        lateral = -xp.sin(ym) * dx + xp.cos(ym) * dy
        crossing = lateral < self.params.min_foot_separation
        return (
            qL,
            qR,
            rawL,
            rawR,
            (longL, shortL, longR, shortR, crossing),
            (resL, resR),
            (
                q0l,
                q0r,
            ),
        )
