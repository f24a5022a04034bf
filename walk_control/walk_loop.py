"""The walk's four stages in one Python loop against the simulated Nao, without ROS.

Same objects as the node graph (``WalkPlanner``, :class:`ZmpIpStage`, :class:`IkStage`), one
call each per 10 ms tick, in the order of Fig. 5.1. Used for tuning, fast batch experiments
and as the reference the node graph is compared against.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from sim_bridge.sensors import quat_to_matrix, tilt_angle
from walk_control.core.leg_ik import LegIKParams
from walk_control.core.orientation import pose_to_matrix, quaternion_roll_pitch
from walk_control.core.pattern_generator import Side
from walk_control.core.preview_control import ControllerParams
from walk_control.core.robot_frame import ArmSwingParams
from walk_control.core.walk_planner import (
    WalkPlanner,
    WalkPlannerParams,
    load_walk_planner_params,
)
from walk_control.core.walk_stages import (
    FeedbackParams,
    IkStage,
    Measurement,
    ZmpIpStage,
    load_feedback_params,
)

Profile = Callable[[float], tuple[float, float, float]]


@dataclass
class WalkLog:
    """Per-tick records (lists of arrays), turned into arrays by :meth:`arrays`."""

    t: list[float] = field(default_factory=list)
    cmd: list[tuple[float, float, float]] = field(default_factory=list)
    zmp_ref: list[np.ndarray] = field(default_factory=list)
    com_model: list[np.ndarray] = field(default_factory=list)
    zmp_model: list[np.ndarray] = field(default_factory=list)
    com_measured: list[np.ndarray] = field(default_factory=list)
    zmp_measured: list[np.ndarray] = field(default_factory=list)
    com_true: list[np.ndarray] = field(default_factory=list)
    torso_true: list[np.ndarray] = field(default_factory=list)
    yaw_true: list[float] = field(default_factory=list)
    tilt: list[float] = field(default_factory=list)
    left: list[np.ndarray] = field(default_factory=list)
    right: list[np.ndarray] = field(default_factory=list)
    left_true: list[np.ndarray] = field(default_factory=list)
    right_true: list[np.ndarray] = field(default_factory=list)
    modifications: list[tuple[float, int, float, float]] = field(default_factory=list)
    unreachable: int = 0
    fell: bool = False
    fall_time: float = math.nan
    compute_s: list[float] = field(default_factory=list)

    def arrays(self) -> dict[str, np.ndarray]:
        out = {}
        for k, v in self.__dict__.items():
            if isinstance(v, list) and v and k != "modifications":
                out[k] = np.asarray(v)
        return out


def run_walk(
    profile: Profile,
    duration: float,
    sim_params=None,  # sim_bridge.params.SimParams
    feedback: FeedbackParams | None = None,
    modification: bool = True,
    seed: int = 0,
    on_tick: Callable[[int, object], None] | None = None,
    stop_on_fall: bool = True,
    planner_params: WalkPlannerParams | None = None,
    initial_joints: dict[str, float] | None = None,
    use_imu_tilt: bool = True,
    controller_params: ControllerParams | None = None,
    ik_params: LegIKParams | None = None,
    arm_params: ArmSwingParams | None = None,
    step_in_place: bool = False,
) -> WalkLog:
    """Walk ``profile(t) -> (v_x, v_y, ω)`` for ``duration`` s; returns the log.

    As the node graph does by default: the IMU tilt feeds the orientation controller (5.5,
    ``use_imu_tilt``) and the shared HipYawPitch follows the stance leg of sample k+1.
    ``step_in_place``: a zero command keeps stepping (the pattern generator node's
    ``step_in_place``, 6.5). Parameters left ``None`` come from the shipped config files.
    """
    from sim_bridge.world import NaoWorld

    planner = WalkPlanner(planner_params or load_walk_planner_params())
    ctrl = ZmpIpStage(params=controller_params, feedback=feedback or load_feedback_params())
    ik = IkStage(kinematics=ctrl.kin, arms=arm_params, ik_params=ik_params)
    walk = True if step_in_place else None
    world = NaoWorld(sim_params)
    log = WalkLog()
    try:
        # the bridge's own spawn pose (the walk's arms; legs solved for the same c_z)
        obs = world.reset(seed=seed, initial_joints=initial_joints)
        ctrl.reset(np.zeros(2), np.zeros(2))
        G_e = ctrl.design.G_e
        dt = ctrl.params.dt
        n = round(duration / dt)
        prev = None  # planner output of the previous tick: poses of this sample
        for k in range(n):
            t = k * dt
            tic = time.perf_counter()
            cmd = profile(t)
            q = dict(zip(obs.joint_names, obs.q.tolist(), strict=True))
            # as the swing_leg node: an unusable orientation gives no tilt compensation
            tilt = (
                (quaternion_roll_pitch(*obs.imu_orientation.tolist()) or (0.0, 0.0))
                if use_imu_tilt
                else None
            )
            out = planner.tick(k, cmd, torso_tilt=tilt, walk=walk)
            if prev is None:
                lw = pose_to_matrix(out.left_foot_planned)
                rw = pose_to_matrix(out.right_foot_planned)
                stance = "left"
            else:
                lw = pose_to_matrix(prev.left_foot_planned)
                rw = pose_to_matrix(prev.right_foot_planned)
                stance = "left" if prev.support_side is Side.LEFT else "right"
            meas = Measurement(q, obs.imu_orientation, obs.acc, obs.fsr)
            c = ctrl.step(out.zmp_ref, meas, stance, lw, rw)
            if modification:
                mod = planner.modify(c.error, G_e)
                if mod is not None:
                    log.modifications.append((t, mod.step, *mod.offset))
            com_target = np.array([*c.state_next[0], out.com_height])
            side = "left" if out.support_side is Side.LEFT else "right"
            res = ik.step(com_target, out.left_foot, out.right_foot, q, hip_yaw_from=side)
            log.compute_s.append(time.perf_counter() - tic)
            if not res.reachable:
                log.unreachable += 1
            # log sample k
            log.t.append(t)
            log.cmd.append(tuple(cmd))
            log.zmp_ref.append(out.zmp_ref[0].copy())
            log.com_model.append(c.state_next[0].copy())
            log.zmp_model.append(c.state_next[2].copy())
            log.com_measured.append(c.measured_com)
            log.zmp_measured.append(c.measured_zmp)
            log.com_true.append(obs.truth.com.copy())
            log.torso_true.append(obs.truth.torso_position.copy())
            R = quat_to_matrix(obs.truth.torso_orientation)
            log.yaw_true.append(math.atan2(R[1, 0], R[0, 0]))
            log.tilt.append(math.degrees(tilt_angle(R)))
            log.left.append(out.left_foot.copy())
            log.right.append(out.right_foot.copy())
            log.left_true.append(obs.truth.sole_positions[0].copy())
            log.right_true.append(obs.truth.sole_positions[1].copy())
            if on_tick is not None:
                on_tick(k, obs)
            obs = world.step(res.angles)
            prev = out
            if obs.truth.fallen:
                log.fell = True
                log.fall_time = obs.truth.fall_time
                if stop_on_fall:
                    break
    finally:
        world.close()
    return log
