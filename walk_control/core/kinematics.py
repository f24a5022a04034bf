"""Forward kinematics and centre of mass of the Nao on pinocchio (eq. 4.1, §4.1, §5.6).

The model is built from the same ``nao.urdf`` the simulator loads
(:func:`walk_control.core.robot_model.nao_urdf_path`), kinematics and inertias only (no
geometry, no meshes). Its root link ``base_link`` coincides with ``torso``, so pinocchio's
world frame *is* robot coordinates (the frame of eq. 5.1).

Joint angles
    Either a mapping ``name -> angle [rad]`` with any of the model's joint names, or an array
    of ``len(BODY_JOINTS)`` angles in :data:`walk_control.core.robot_model.BODY_JOINTS` order
    (head, left leg, right leg, arms). Joints not given (hands, fingers, and in a mapping any
    body joint left out) are 0. In a mapping that names only one of ``LHipYawPitch`` /
    ``RHipYawPitch`` the other gets the same angle (one motor). Unknown names and non-finite
    angles raise :class:`ValueError` naming the joint.

Poses are 4×4 homogeneous matrices (rotation, translation in metres).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pinocchio as pin

from walk_control.core.robot_model import (
    BODY_JOINTS,
    FSR_FRAMES,
    IMU_FRAME,
    LEFT_FSR_FRAMES,
    RIGHT_FSR_FRAMES,
    SOLE_FRAMES,
    TORSO_FRAME,
    nao_urdf_path,
)

JointAngles = Mapping[str, float] | Sequence[float] | np.ndarray

SIDES: tuple[str, ...] = ("left", "right")
_FSR_BY_SIDE: dict[str, tuple[str, ...]] = {"left": LEFT_FSR_FRAMES, "right": RIGHT_FSR_FRAMES}


def _check_side(side: str) -> str:
    if side not in SOLE_FRAMES:
        raise ValueError(f"side must be 'left' or 'right', got {side!r}")
    return side


def pose_inverse(T: np.ndarray) -> np.ndarray:
    """Inverse of a rigid 4×4 transform (Rᵀ, −Rᵀp)."""
    out = np.eye(4)
    R = T[:3, :3]
    out[:3, :3] = R.T
    out[:3, 3] = -R.T @ T[:3, 3]
    return out


def check_pose(name: str, T: np.ndarray) -> np.ndarray:
    """``T`` as a float 4×4 array; raises ``ValueError`` naming ``name`` if the shape is wrong."""
    arr = np.asarray(T, dtype=float)
    if arr.shape != (4, 4):
        raise ValueError(f"{name} must be a 4x4 homogeneous transform, got shape {arr.shape}")
    return arr


@dataclass(frozen=True)
class KinematicState:
    """Everything the walk needs from one joint configuration, computed once, read-only.

    ``com_torso``: CoM in robot (torso) coordinates [m]; ``sole_in_torso``: sole poses.
    """

    q: np.ndarray
    com_torso: np.ndarray
    sole_in_torso: dict[str, np.ndarray]

    def com_in_sole(self, side: str) -> np.ndarray:
        """CoM in the ``side`` sole frame (eq. 4.1, stance-foot frame)."""
        T = self.sole_in_torso[_check_side(side)]
        return T[:3, :3].T @ (self.com_torso - T[:3, 3])


class NaoKinematics:
    """FK, CoM and frames of the Nao, from pinocchio on ``nao.urdf``.

    The hot path (:meth:`state`, :meth:`com_in_torso`, ...) is one ``pin.centerOfMass``
    (FK of all joints + mass-weighted link CoMs in C++, plus the torso's own mass, which
    pinocchio keeps in the fixed root body) and two frame updates; the last
    configuration is cached, so asking several questions about the same ``q`` costs one FK.
    """

    def __init__(self, urdf_path: str | Path | None = None) -> None:
        path = Path(urdf_path) if urdf_path is not None else nao_urdf_path()
        self.urdf_path = path
        self.model: pin.Model = pin.buildModelFromUrdf(str(path))
        self.data: pin.Data = self.model.createData()
        m = self.model
        # Links fixed to the root (the torso, 1.05 kg) are merged into the universe body,
        # which pinocchio's centerOfMass/computeTotalMass leave out: added back by hand.
        self._root_mass = float(m.inertias[0].mass)
        self._root_com = np.array(m.inertias[0].lever, dtype=float)
        self.total_mass: float = float(pin.computeTotalMass(m)) + self._root_mass
        # joint name -> index in q (revolute joints only: nq == 1 each)
        self._q_index: dict[str, int] = {}
        self.joint_limits: dict[str, tuple[float, float]] = {}
        for jid in range(1, m.njoints):
            name = m.names[jid]
            iq = m.joints[jid].idx_q
            self._q_index[name] = iq
            self.joint_limits[name] = (
                float(m.lowerPositionLimit[iq]),
                float(m.upperPositionLimit[iq]),
            )
        missing = [j for j in BODY_JOINTS if j not in self._q_index]
        if missing:
            raise ValueError(f"{path}: joints {missing} missing from the URDF")
        self._body_idx = np.array([self._q_index[j] for j in BODY_JOINTS], dtype=int)
        for frame in (*SOLE_FRAMES.values(), *FSR_FRAMES, TORSO_FRAME, IMU_FRAME):
            if not m.existFrame(frame):
                raise ValueError(f"{path}: frame {frame!r} missing from the URDF")
        self._sole_fid = {side: m.getFrameId(f) for side, f in SOLE_FRAMES.items()}
        self._fsr_in_sole = {side: self._static_fsr_positions(side) for side in SIDES}
        self._last_key: bytes = b""
        self._last_q: dict[str, float] | None = None  # the dict of the cached state
        self._state: KinematicState | None = None

    # ------------------------------------------------------------------ joint vectors
    @property
    def nq(self) -> int:
        return int(self.model.nq)

    def joint_index(self, name: str) -> int:
        """Index of joint ``name`` in pinocchio's configuration vector."""
        try:
            return self._q_index[name]
        except KeyError:
            raise ValueError(
                f"unknown joint {name!r}; known joints: {sorted(self._q_index)}"
            ) from None

    def q_vector(self, q: JointAngles) -> np.ndarray:
        """Pinocchio configuration (nq,) from a mapping or a BODY_JOINTS-ordered array."""
        if isinstance(q, dict | Mapping):  # dict first: cheap check in the hot path
            index = self._q_index
            vals = [0.0] * self.model.nq
            try:
                for name, value in q.items():
                    vals[index[name]] = value
            except KeyError:
                unknown = [n for n in q if n not in index]
                raise ValueError(
                    f"unknown joint(s) {unknown}; known joints: {sorted(index)}"
                ) from None
            if "LHipYawPitch" in q and "RHipYawPitch" not in q:
                vals[index["RHipYawPitch"]] = vals[index["LHipYawPitch"]]
            elif "RHipYawPitch" in q and "LHipYawPitch" not in q:
                vals[index["LHipYawPitch"]] = vals[index["RHipYawPitch"]]
            total = sum(vals)
            out = np.array(vals, dtype=float)
        else:
            arr = np.asarray(q, dtype=float)
            if arr.shape != (len(BODY_JOINTS),):
                raise ValueError(
                    f"joint array must have shape ({len(BODY_JOINTS)},) in BODY_JOINTS order, "
                    f"got {arr.shape}"
                )
            out = np.zeros(self.model.nq)
            out[self._body_idx] = arr
            total = out.sum()
        if not math.isfinite(float(total)):  # one NaN/inf makes the sum non-finite
            bad = [n for n, i in self._q_index.items() if not np.isfinite(out[i])]
            raise ValueError(f"non-finite joint angle(s): {bad}")
        return out

    # ------------------------------------------------------------------ forward kinematics
    def state(self, q: JointAngles) -> KinematicState:
        """FK + CoM of configuration ``q`` (eq. 4.1), cached for the last ``q``."""
        last = self._last_q
        if last is not None and type(q) is dict and q == last and self._state is not None:
            # the same angles again (the controller's measurement, then the IK's c_b): one C
            # comparison instead of rebuilding the configuration vector. Equal floats give an
            # equal vector (-0.0 == 0.0 gives the cached state: the same point).
            return self._state
        self._last_q = None
        qv = self.q_vector(q)
        key = qv.tobytes()
        if self._state is not None and key == self._last_key:
            return self._state
        m, d = self.model, self.data
        moving = pin.centerOfMass(m, d, qv, False)
        com = (d.mass[0] * moving + self._root_mass * self._root_com) / self.total_mass
        soles = {}
        for side, fid in self._sole_fid.items():
            T = pin.updateFramePlacement(m, d, fid).homogeneous
            T.setflags(write=False)
            soles[side] = T
        qv.setflags(write=False)
        com.setflags(write=False)
        self._last_key = key
        self._state = KinematicState(q=qv, com_torso=com, sole_in_torso=soles)
        if type(q) is dict:
            self._last_q = dict(q)  # a copy: the caller's dict may change
        return self._state

    def com_in_torso(self, q: JointAngles) -> np.ndarray:
        """CoM in robot (torso) coordinates, ``c_b`` of eq. 5.1 [m], shape (3,)."""
        return self.state(q).com_torso

    def sole_pose_in_torso(self, q: JointAngles, side: str) -> np.ndarray:
        """Pose of the ``side`` sole frame (``l_sole``/``r_sole``) in torso coordinates."""
        return self.state(q).sole_in_torso[_check_side(side)]

    def com_in_sole(self, q: JointAngles, side: str) -> np.ndarray:
        """CoM in the ``side`` sole frame: FK of all link CoMs, mass-weighted (eq. 4.1)."""
        return self.state(q).com_in_sole(side)

    def com_world(
        self, q: JointAngles, stance_side: str, planned_stance_pose_world: np.ndarray
    ) -> np.ndarray:
        """CoM in the world through the *planned* stance-sole pose (eq. 4.1, §4.1).

        ``c = T_s^w · c_s`` with ``T_s^w`` the planned pose, not one measured via the IMU
        (measuring it made the robot shake, §4.1).
        """
        T = check_pose("planned_stance_pose_world", planned_stance_pose_world)
        return T[:3, :3] @ self.com_in_sole(q, stance_side) + T[:3, 3]

    def frame_pose_in_torso(self, q: JointAngles, frame: str) -> np.ndarray:
        """Pose of any URDF frame in torso coordinates (not cached; not for the hot path)."""
        m = self.model
        if not m.existFrame(frame):
            names = sorted({f.name for f in m.frames})
            raise ValueError(f"unknown frame {frame!r}; known frames: {names}")
        d = m.createData()
        pin.framesForwardKinematics(m, d, self.q_vector(q))
        return d.oMf[m.getFrameId(frame)].homogeneous.copy()

    def torso_in_world_flat_sole(
        self, q: JointAngles, side: str, sole_pose_world: np.ndarray
    ) -> np.ndarray:
        """Torso pose in the world predicted with the ``side`` sole flat at ``sole_pose_world``."""
        T = check_pose("sole_pose_world", sole_pose_world)
        return T @ pose_inverse(self.sole_pose_in_torso(q, side))

    # ------------------------------------------------------------------ sensors
    def _static_fsr_positions(self, side: str) -> np.ndarray:
        m = self.model
        sole = m.frames[self._sole_fid[side]]
        out = np.zeros((4, 3))
        for k, name in enumerate(_FSR_BY_SIDE[side]):
            f = m.frames[m.getFrameId(name)]
            if f.parentJoint != sole.parentJoint:
                raise ValueError(f"FSR frame {name} is not on the {side} foot link")
            out[k] = sole.placement.actInv(f.placement).translation
        out.setflags(write=False)
        return out

    def fsr_positions_in_sole(self, side: str) -> np.ndarray:
        """Positions of the 4 FSRs (FL, FR, RL, RR, URDF frames) in the ``side`` sole frame."""
        return self._fsr_in_sole[_check_side(side)]

    def fsr_positions_both(self) -> np.ndarray:
        """(8, 3): left then right FSR positions in their sole frames, FSR_FRAMES order."""
        return np.vstack([self._fsr_in_sole["left"], self._fsr_in_sole["right"]])
