"""The per-cycle stages of Fig. 5.1 that the nodes wrap: ZMP/IP controller with observer, IK.

Each stage is a plain object with ``step(...)`` called once per 10 ms cycle; the nodes only
convert messages into these arguments. The ROS-free loop :mod:`walk_control.walk_loop` and
the batch experiments call the same objects, so what is tuned there is what the graph runs.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from walk_control.core.kinematics import NaoKinematics
from walk_control.core.leg_ik import LegIK, LegIKParams
from walk_control.core.observer import Observer
from walk_control.core.params import ParameterError, config_path, from_mapping, load_section
from walk_control.core.preview_control import (
    ControllerParams,
    PreviewDesign,
    ZmpIpController,
    design,
    load_controller_params,
)
from walk_control.core.robot_frame import ArmSwingParams, arm_swing, robot_frame
from walk_control.core.robot_model import BODY_JOINTS, HEAD_JOINTS
from walk_control.core.rotations import pose_to_matrix
from walk_control.core.sensor_estimates import (
    com_from_imu,
    zmp_from_accelerometer,
    zmp_from_fsr,
)

ZMP_SOURCES = ("fsr", "accelerometer", "none")
COM_SOURCES = ("joints", "imu", "none")


@dataclass(frozen=True)
class FeedbackParams:
    """Which sensors close the loop (Ch. 4); section ``zmp_controller`` of controller.yaml.

    ``zmp_source``: ``fsr`` (eq. 4.2), ``accelerometer`` (eq. 2.1 with the IMU) or ``none``;
    ``com_source``: ``joints`` (eq. 4.1), ``imu`` (Fig. 4.2) or ``none``. With both ``none``
    the observer is off and the controller runs open loop (the "without sensors" arm of 6.4).
    ``min_fsr_force``: below this summed force the FSR ZMP is undefined and the model's own
    ZMP is used as the measurement (no correction on that axis).
    """

    zmp_source: str = field(
        default="fsr", metadata={"doc": "ZMP measurement: fsr (eq. 4.2), accelerometer, none"}
    )
    com_source: str = field(
        default="joints", metadata={"doc": "CoM measurement: joints (eq. 4.1), imu, none"}
    )
    min_fsr_force: float = field(
        default=5.0, metadata={"doc": "[N] summed FSR force below which no FSR ZMP"}
    )
    observer_gain_scale: float = field(
        default=1.0, metadata={"doc": "scales e_k (4.5); 0 = observer off", "range": (0, 10)}
    )
    measurement_delay: int = field(
        default=0,
        metadata={
            "doc": "[ticks] the sensors of tick k show the model state of tick k - d (servo lag)",
            "range": (0, 20),
        },
    )

    def __post_init__(self) -> None:
        if self.zmp_source not in ZMP_SOURCES:
            raise ParameterError(
                f"zmp_source must be one of {ZMP_SOURCES}, got {self.zmp_source!r}"
            )
        if self.com_source not in COM_SOURCES:
            raise ParameterError(
                f"com_source must be one of {COM_SOURCES}, got {self.com_source!r}"
            )
        if not (self.min_fsr_force >= 0.0) or not math.isfinite(self.min_fsr_force):
            raise ParameterError(f"min_fsr_force must be finite >= 0, got {self.min_fsr_force}")
        if (
            isinstance(self.measurement_delay, bool)
            or not isinstance(self.measurement_delay, int)
            or not (0 <= self.measurement_delay <= 20)
        ):
            raise ParameterError(
                f"measurement_delay must be an integer in 0..20, got {self.measurement_delay!r}"
            )
        if not (0.0 <= self.observer_gain_scale <= 10.0):
            raise ParameterError(
                f"observer_gain_scale must be in [0, 10], got {self.observer_gain_scale}"
            )

    @property
    def observer_on(self) -> bool:
        return self.observer_gain_scale > 0 and (
            self.zmp_source != "none" or self.com_source != "none"
        )


def load_feedback_params(path: str | Path | None = None) -> FeedbackParams:
    path = config_path("controller.yaml") if path is None else Path(path)
    values = load_section(path, "zmp_controller")
    return from_mapping(FeedbackParams, values, source=str(path))


@dataclass(frozen=True)
class Measurement:
    """The sensor readings of one tick, as the controller needs them."""

    q: Mapping[str, float]  # measured joint angles [rad]
    imu_orientation: np.ndarray  # (4,) x, y, z, w, torso in the world
    imu_acc: np.ndarray  # (3,) specific force, torso frame [m/s²]
    fsr: np.ndarray  # (8,) [N], robot_model.FSR_FRAMES order


@dataclass(frozen=True)
class ControllerOutput:
    """``x̂_{k+1}`` (3,2) whose CoM the robot gets, ``e_k`` and what was measured at ``k``."""

    k: int
    state_next: np.ndarray
    error: np.ndarray
    measured_com: np.ndarray  # (2,) world, NaN if not measured
    measured_zmp: np.ndarray  # (2,) world, NaN if not measured
    com_imu: np.ndarray  # (2,) CoM from the IMU (Fig. 4.2), NaN if unavailable


class ZmpIpStage:
    """ZMP/IP controller + observer (5.3): owns the model state, adds the observer error."""

    def __init__(
        self,
        params: ControllerParams | None = None,
        feedback: FeedbackParams | None = None,
        kinematics: NaoKinematics | None = None,
    ) -> None:
        self.params = params or load_controller_params()
        self.feedback = feedback or FeedbackParams()
        self.design: PreviewDesign = design(self.params)
        self.controller = ZmpIpController(self.design)
        self.observer = Observer(self.design)
        self.kin = kinematics or NaoKinematics()
        self.k = 0
        self._history: deque[np.ndarray] = deque()

    def reset(self, com_xy: np.ndarray, zmp_xy: np.ndarray | None = None) -> None:
        self.controller.reset(com_xy, zmp_xy)
        self.k = 0
        self._history.clear()

    def measure(
        self,
        m: Measurement,
        stance: str,
        left_world: np.ndarray,
        right_world: np.ndarray,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Measured CoM (4.1), ZMP (4.2 or 2.1) and CoM from the IMU (Fig. 4.2), world (2,).

        Foot poses are the *planned* ones of this sample (4×4); ``stance`` is the support
        foot ("left"/"right"; in DS the foot of the last single support).
        """
        nan2 = np.full(2, np.nan)
        planned = left_world if stance == "left" else right_world
        try:  # non-finite or unknown joints: no CoM measurement (and no IMU CoM) this tick
            st = self.kin.state(m.q)
        except ValueError:
            st = None
        if st is None:
            com_world = np.full(3, np.nan)
            c_imu = None
        else:
            c_sole = st.com_in_sole(stance)
            com_world = planned[:3, :3] @ c_sole + planned[:3, 3]
            c_imu = com_from_imu(
                c_sole,
                st.sole_in_torso[stance],
                m.imu_orientation,
                planned,
                self.params.com_height,
            )
        com = com_world[:2].copy()
        com_imu = nan2 if c_imu is None else c_imu[:2]
        fb = self.feedback
        zmp = None
        if fb.zmp_source == "fsr":
            zmp = zmp_from_fsr(m.fsr, left_world, right_world, min_total_force=fb.min_fsr_force)
        elif fb.zmp_source == "accelerometer":
            zmp = zmp_from_accelerometer(
                m.imu_acc,
                m.imu_orientation,
                com_world,
                self.params.com_height,
                self.params.gravity,
            )
        return com, (nan2 if zmp is None else zmp), com_imu

    def step(
        self,
        zmp_ref: np.ndarray,
        measurement: Measurement | None,
        stance: str,
        left_world: np.ndarray,
        right_world: np.ndarray,
    ) -> ControllerOutput:
        """One cycle: measure, ``e_k = L(ŷ_k − C_m x̂_{k−d})`` (4.5), ``x̂_{k+1}`` (3.38/4.6).

        ``d`` = ``measurement_delay``: the joints reach a target about one tick after it is
        sent, so the sensors of tick k show the model state of tick k − d; comparing them with
        ``x̂_k`` would read the tracking lag as a disturbance (with d = 0 the observer keeps
        "correcting" the lag, and step modification walks against the commanded motion).
        """
        x = self.controller.state
        fb = self.feedback
        # dead-time compensation: compare the measurement with the model state it shows
        self._history.append(x)
        d = fb.measurement_delay
        while len(self._history) > d + 1:
            self._history.popleft()
        x_meas = self._history[0]
        error = None
        if measurement is None:
            com = zmp = com_imu = np.full(2, np.nan)
        else:
            com, zmp, com_imu = self.measure(measurement, stance, left_world, right_world)
            if fb.observer_on:
                if fb.com_source == "imu":
                    y_com = com_imu
                elif fb.com_source == "joints":
                    y_com = com
                else:
                    y_com = np.full(2, np.nan)
                # an unavailable measurement gives no correction: use the model's own value
                y_com = np.where(np.isfinite(y_com), y_com, x_meas[0])
                y_zmp = np.where(np.isfinite(zmp), zmp, x_meas[2])
                error = self.observer.error(x_meas, y_com, y_zmp)
                if fb.observer_gain_scale != 1.0:
                    error = fb.observer_gain_scale * error
        if error is None:  # observer off or nothing measured: e_k = 0
            error = np.zeros((3, 2))
        state_next = self.controller.step(zmp_ref, error)
        out = ControllerOutput(self.k, state_next, error, com, zmp, com_imu)
        self.k += 1
        return out


@dataclass(frozen=True)
class IkOutput:
    """Joint targets; ``reachable`` ignores ``yaw_coupling`` (reported in ``yaw_coupling``).

    The shared HipYawPitch cannot give both feet their yaw (11 DoF); with ``hip_yaw_from`` =
    the stance side the stance leg is exact and the swing foot carries the residual, which is
    a soft warning, not an unreachable target. ``torso_world`` is the eq. 5.1 torso pose
    (4×4, world) the feet were transformed with (``None`` if the target was rejected).
    """

    angles: dict[str, float]  # every BODY_JOINT
    reachable: bool
    reasons: tuple[str, ...]
    yaw_coupling: bool = False
    torso_world: np.ndarray | None = None


class IkStage:
    """Eq. 5.1 into robot coordinates, leg IK with the shared HipYawPitch, arm swing (5.6)."""

    def __init__(
        self,
        kinematics: NaoKinematics | None = None,
        arms: ArmSwingParams | None = None,
        ik_params: LegIKParams | None = None,
    ) -> None:
        self.kin = kinematics or NaoKinematics()
        self.ik = LegIK(self.kin, ik_params)
        self.arms = arms or ArmSwingParams.from_file()
        self._last: dict[str, float] | None = None

    def step(
        self,
        com_target_world: np.ndarray,
        left_world: np.ndarray,
        right_world: np.ndarray,
        measured_q: Mapping[str, float],
        torso_rotation_world: np.ndarray | None = None,
        hip_yaw_from: str = "mean",
    ) -> IkOutput:
        """Joint targets for the CoM target (3,) and sole poses (6-D or 4×4, world).

        ``hip_yaw_from``: ``"mean"``, ``"left"`` or ``"right"`` (pass the stance side, see
        :class:`IkOutput`). Non-finite input (target or measured joints) → the previous
        solution again with reason ``bad_target: ...``; raises only before any solution.
        """
        try:
            TL = _as_matrix(left_world)
            TR = _as_matrix(right_world)
            c = np.asarray(com_target_world, float)
            c_b = self.kin.com_in_torso(measured_q)  # eq. 5.1: previous cycle's measured q
            torso, left_r, right_r = robot_frame(
                c, TL, TR, c_b, torso_rotation_world=torso_rotation_world
            )
        except ValueError as exc:
            if self._last is None:
                raise
            return IkOutput(dict(self._last), False, (f"bad_target: {exc}",))
        res = self.ik.solve(left_r, right_r, hip_yaw_from=hip_yaw_from)
        angles = dict.fromkeys(BODY_JOINTS, 0.0)
        angles.update(arm_swing(left_r, right_r, self.arms))
        for name in HEAD_JOINTS:
            angles[name] = 0.0
        angles.update(res.angles)
        self._last = angles
        hard = tuple(r for r in res.reasons if r != "yaw_coupling")
        return IkOutput(
            angles,
            not hard,
            tuple(res.reasons),
            yaw_coupling="yaw_coupling" in res.reasons,
            torso_world=torso,
        )


def _as_matrix(pose: np.ndarray) -> np.ndarray:
    arr = np.asarray(pose, dtype=float)
    if arr.shape == (4, 4):
        return arr
    if arr.shape == (6,):
        return pose_to_matrix(arr)
    raise ValueError(f"pose must be 6-D (x, y, z, roll, pitch, yaw) or 4x4, got {arr.shape}")
