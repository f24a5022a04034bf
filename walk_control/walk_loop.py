"""The walk's four stages in one Python loop against the simulated Nao, without ROS.

The same stage objects as the node graph (:mod:`walk_control.core.stages`), called once each
per 10 ms tick in the graph's order (Fig. 5.1), with what the graph's topics carry between
them: the velocity command through the pattern generator's filter, the footsteps and foot
targets in the representation the messages have (see :mod:`walk_control.core.stages`). Used
for tuning, fast batch experiments and as the reference the node graph is compared against.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from walk_control.core.controllers import make_controller
from walk_control.core.leg_ik import LegIKParams
from walk_control.core.mpc import MpcParams
from walk_control.core.preview_control import ControllerParams, design, load_controller_params
from walk_control.core.robot_frame import ArmSwingParams
from walk_control.core.rotations import (
    quaternion_matrix,
    quaternion_roll_pitch,
    tilt_angle,
    yaw_of,
)
from walk_control.core.stages import (
    FeedbackParams,
    FootTargets,
    IkStage,
    Measurement,
    PatternStage,
    SwingLegStage,
    WalkParams,
    load_feedback_params,
    load_walk_params,
)
from walk_control.core.velocity_command import VelocityCommandFilter, VelocityCommandParams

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
    joint_commands: list[np.ndarray] = field(default_factory=list)
    modifications: list[tuple[float, int, float, float]] = field(default_factory=list)
    retimes: list[tuple[float, int, int, int, int]] = field(default_factory=list)  # catch_step
    unreachable: int = 0
    fell: bool = False
    fall_time: float = math.nan
    compute_s: list[float] = field(default_factory=list)
    # per tick the seconds of each stage: pattern generator, controller, swing leg, IK
    stage_s: list[tuple[float, float, float, float]] = field(default_factory=list)
    controller_diagnostics: dict = field(default_factory=dict)  # the MPC's QP counters

    def arrays(self) -> dict[str, np.ndarray]:
        out = {}
        for k, v in self.__dict__.items():
            if isinstance(v, list) and v and k not in ("modifications", "retimes"):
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
    planner_params: WalkParams | None = None,
    initial_joints: dict[str, float] | None = None,
    use_imu_tilt: bool = True,
    command_limits: VelocityCommandParams | None = None,
    controller: str = "preview",
    controller_params: ControllerParams | None = None,
    mpc_params: MpcParams | None = None,
    ik_params: LegIKParams | None = None,
    arm_params: ArmSwingParams | None = None,
    step_in_place: bool = False,
    timer: Callable[[], float] = time.perf_counter,
) -> WalkLog:
    """Walk ``profile(t) -> (v_x, v_y, ω)`` for ``duration`` s; returns the log.

    As the node graph does by default: the IMU tilt feeds the orientation controller (5.5,
    ``use_imu_tilt``), the shared HipYawPitch follows the stance leg of sample k+1, the
    command passes the ``cmd_limits`` filter. ``modification`` false turns Fig. 5.5 off
    (as ``swing_leg`` ``step_modification.enabled: false``). ``controller``: ``preview`` (the
    ZMP/IP controller with Fig. 5.5) or ``mpc`` (its footstep variables are the modification;
    ``modification`` false keeps the feet where planned), as ``zmp_controller``'s parameter.
    ``step_in_place``: a zero command keeps stepping (the pattern generator node's
    ``step_in_place``, 6.5). ``timer``: the clock of ``compute_s``/``stage_s``
    (``time.process_time``: CPU time, less noisy than the wall clock under load). Parameters
    left ``None`` come from the shipped config files
    (``controller_params`` is the preview controller's; it also gives G_e of Fig. 5.5).
    """
    from dataclasses import replace

    from sim_bridge.world import NaoWorld

    params = planner_params or load_walk_params()
    if not modification:
        params = replace(params, modification=replace(params.modification, enabled=False))
    fb = feedback or load_feedback_params()
    cparams = controller_params or load_controller_params()
    ctrl = make_controller(controller, fb, controller_params=cparams, mpc_params=mpc_params)
    pattern = PatternStage(params)
    swing = SwingLegStage(params, design(cparams).G_e)
    ik = IkStage(kinematics=ctrl.kin, arms=arm_params, ik_params=ik_params)
    walk = True if step_in_place else None
    commands = VelocityCommandFilter(command_limits or VelocityCommandParams.from_file())
    known = ctrl.kin.joint_limits
    world = NaoWorld(sim_params)
    log = WalkLog()
    try:
        # the bridge's own spawn pose (the walk's arms; legs solved for the same c_z)
        obs = world.reset(seed=seed, initial_joints=initial_joints)
        dt = ctrl.params.dt
        n = round(duration / dt)
        targets: FootTargets | None = None  # the foot targets of the previous tick
        for k in range(n):
            t = k * dt
            tic = timer()
            cmd = commands.update(t, *profile(t))
            ref, timeline = pattern.tick(k, (cmd.v_x, cmd.v_y, cmd.omega), walk=walk)
            received = timeline.transported()  # /walk/footsteps as the other nodes read it
            t_pattern = timer()
            q = {n: v for n, v in zip(obs.joint_names, obs.q.tolist(), strict=True) if n in known}
            meas = Measurement(q, obs.imu_orientation, obs.acc, obs.fsr)
            feet, _ = ctrl.feet(k, received, targets)
            c = ctrl.step_sample(ref, feet, meas, received)
            t_controller = timer()
            # as the swing_leg node: an unusable orientation gives no tilt compensation
            tilt = None
            if use_imu_tilt:
                tilt = quaternion_roll_pitch(*obs.imu_orientation.tolist()) or (0.0, 0.0)
            # the sole-height and sole-pitch estimates read the IMU whatever use_imu_tilt says
            roll = pitch = None
            if params.sole_height.enabled or params.sole_pitch.enabled:
                rp = quaternion_roll_pitch(*obs.imu_orientation.tolist())
                if rp is not None:
                    roll = rp[0] if params.sole_height.enabled else None
                    pitch = rp[1] if params.sole_pitch.enabled else None
            out = swing.step(
                k,
                received,
                c.error,
                tilt,
                c.footstep,  # dropped by the stage when modification is off
                c.adapts_footsteps,
                imu_com=c.com_imu,
                model_com=c.state_next[0],
                imu_roll=roll,
                imu_pitch=pitch,
            )
            if out.modification is not None:
                pattern.apply_modification(*out.modification.target)
                log.modifications.append((t, out.modification.step, *out.modification.offset))
            if out.retime is not None:
                pattern.retime(*out.retime)
                log.retimes.append((t, *out.retime))
            targets = out.targets(c.state_next[0])
            t_swing = timer()
            side = ik.hip_yaw_side(k, received, targets)
            res = ik.step_targets(targets, q, side)
            toc = timer()
            log.compute_s.append(toc - tic)
            log.stage_s.append(
                (t_pattern - tic, t_controller - t_pattern, t_swing - t_controller, toc - t_swing)
            )
            if not res.reachable:
                log.unreachable += 1
            # log sample k
            log.t.append(t)
            log.cmd.append((cmd.v_x, cmd.v_y, cmd.omega))
            log.zmp_ref.append(ref[0].copy())
            log.com_model.append(c.state_next[0].copy())
            log.zmp_model.append(c.state_next[2].copy())
            log.com_measured.append(c.measured_com)
            log.zmp_measured.append(c.measured_zmp)
            log.com_true.append(obs.truth.com.copy())
            log.torso_true.append(obs.truth.torso_position.copy())
            R = quaternion_matrix(obs.truth.torso_orientation)
            log.yaw_true.append(yaw_of(R))
            log.tilt.append(math.degrees(tilt_angle(R)))
            log.left.append(out.left.copy())
            log.right.append(out.right.copy())
            log.left_true.append(obs.truth.sole_positions[0].copy())
            log.right_true.append(obs.truth.sole_positions[1].copy())
            log.joint_commands.append(np.array([res.angles[j] for j in sorted(res.angles)]))
            if on_tick is not None:
                on_tick(k, obs)
            obs = world.step(res.angles)
            if obs.truth.fallen:
                log.fell = True
                log.fall_time = obs.truth.fall_time
                if stop_on_fall:
                    break
    finally:
        world.close()
    log.controller_diagnostics = dict(getattr(ctrl, "diagnostics", {}))
    return log
