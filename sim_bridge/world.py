"""The simulated Nao in PyBullet (no rclpy): ``NaoWorld`` with reset / step / observe / close.

One :meth:`NaoWorld.step` is one 10 ms control period: the sanitised joint targets are held
(position control, force = URDF effort limit · scale, target rate-limited to the URDF velocity
limit) over ``substeps`` physics steps, then the sensors are read (dissertation §6.1: 100 Hz
sensor and command cycle). Everything random (initial offset, noise, bias) comes from one
``numpy`` generator seeded at reset, so two runs with the same seed are bit-identical.
"""

from __future__ import annotations

import contextlib
import math
import os
from collections import deque
from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
import pybullet as p

from sim_bridge import sensors
from sim_bridge.commands import CommandCounters, CommandFilter
from sim_bridge.model import fixed_frame_offsets, primitive_urdf_path, sole_box
from sim_bridge.params import ObstacleParams, SimParams
from walk_control.core.robot_model import (
    BODY_JOINTS,
    FSR_FRAMES,
    IMU_FRAME,
    LEFT_FSR_FRAMES,
    RIGHT_FSR_FRAMES,
    SOLE_FRAMES,
)

SIDES = ("left", "right")


def _arm_pose() -> dict[str, float]:
    """Head straight, arms in the walk's own base pose (``arm_swing`` in config/kinematics.yaml),
    so the robot spawns exactly in the pose the walk starts from (no jump at the first command).
    """
    import numpy as _np

    from walk_control.core.robot_frame import ArmSwingParams, arm_swing

    pose = {"HeadYaw": 0.0, "HeadPitch": 0.0}
    pose.update(arm_swing(_np.eye(4), _np.eye(4), ArmSwingParams.from_file()))
    return pose


ARM_POSE: dict[str, float] = _arm_pose()


def _ro(a: np.ndarray | list[float] | tuple[float, ...]) -> np.ndarray:
    arr = np.array(a, dtype=float)
    arr.setflags(write=False)
    return arr


@dataclass(frozen=True)
class GroundTruth:
    """Simulation-only truth (never available on the robot)."""

    torso_position: np.ndarray  # (3,) world [m], torso frame origin
    torso_orientation: np.ndarray  # (4,) quaternion x, y, z, w
    torso_linear_velocity: np.ndarray  # (3,) world [m/s], of the torso frame origin
    torso_angular_velocity: np.ndarray  # (3,) world [rad/s]
    com: np.ndarray  # (3,) world [m]
    com_velocity: np.ndarray  # (3,) world [m/s]
    contact_force: np.ndarray  # (2,) left, right: normal force from PyBullet contacts [N]
    contact_cop: np.ndarray  # (2, 2) per foot CoP of the contact points, sole frame [m]
    sole_positions: np.ndarray  # (2, 3) world positions of l_sole / r_sole [m]
    fallen: bool
    fall_time: float  # [s], NaN while standing


@dataclass(frozen=True)
class Observation:
    """One 100 Hz sensor sample, stamped with simulation time."""

    tick: int
    time: float  # [s]
    joint_names: tuple[str, ...]
    q: np.ndarray  # [rad] measured (encoder: noise, backlash)
    dq: np.ndarray  # [rad/s]
    tau: np.ndarray  # [N·m] applied motor torque
    imu_orientation: np.ndarray  # (4,) x, y, z, w, IMU frame in the world
    gyro: np.ndarray  # (3,) [rad/s] IMU frame
    acc: np.ndarray  # (3,) [m/s²] specific force, IMU frame (+g z when level)
    fsr: np.ndarray  # (8,) [N] ≥ 0, order robot_model.FSR_FRAMES
    fsr_total: np.ndarray  # (2,) left, right [N]
    fsr_cop: np.ndarray  # (2, 2) left, right CoP from the FSRs, sole frame [m]
    truth: GroundTruth


@contextlib.contextmanager
def _quiet_stdout() -> Iterator[None]:
    """PyBullet's URDF merger prints one line per link to fd 1: silence it."""
    try:
        fd = os.dup(1)
    except OSError:  # pragma: no cover
        yield
        return
    with open(os.devnull, "w") as null:
        os.dup2(null.fileno(), 1)
        try:
            yield
        finally:
            os.dup2(fd, 1)
            os.close(fd)


_LOAD_FLAGS = p.URDF_USE_INERTIA_FROM_FILE


def _load_robot(
    client: int, extra: float = 0.0, fixed: bool = False, right_extra: float = 0.0
) -> int:
    path = primitive_urdf_path(left_sole_extra=extra, right_sole_extra=right_extra)
    with _quiet_stdout():
        return p.loadURDF(str(path), useFixedBase=fixed, flags=_LOAD_FLAGS, physicsClientId=client)


class _Kin:
    """Index maps, limits, masses and sensor frame offsets of one loaded robot."""

    def __init__(self, robot: int, client: int) -> None:
        self.joint_index: dict[str, int] = {}
        self.link_index: dict[str, int] = {"torso": -1}
        self.limits: dict[str, tuple[float, float]] = {}
        self.effort: dict[str, float] = {}
        self.velocity: dict[str, float] = {}
        n = p.getNumJoints(robot, physicsClientId=client)
        for i in range(n):
            info = p.getJointInfo(robot, i, physicsClientId=client)
            name = info[1].decode()
            self.link_index[info[12].decode()] = i
            if info[2] == p.JOINT_REVOLUTE:
                self.joint_index[name] = i
                self.limits[name] = (float(info[8]), float(info[9]))
                self.effort[name] = float(info[10])
                self.velocity[name] = float(info[11])
        missing = [j for j in BODY_JOINTS if j not in self.joint_index]
        if missing:
            raise RuntimeError(f"simulation model lacks joints {missing}")
        self.masses = np.array(
            [p.getDynamicsInfo(robot, i, physicsClientId=client)[0] for i in range(-1, n)]
        )
        self.total_mass = float(self.masses.sum())
        base = p.getDynamicsInfo(robot, -1, physicsClientId=client)
        self.base_inertial_pos = np.array(base[3])
        self.base_inertial_orn = np.array(base[4])
        self.frames = fixed_frame_offsets((*FSR_FRAMES, IMU_FRAME, *SOLE_FRAMES.values()))
        self.n_links = n


def _place_torso(
    robot: int, client: int, kin: _Kin, pos: np.ndarray, orn: tuple[float, ...]
) -> None:
    """Put the torso *link frame* at ``pos``/``orn`` (PyBullet's base pose is the inertial
    frame, whose orientation is the principal axes of the torso's inertia)."""
    com_pos, com_orn = p.multiplyTransforms(
        list(pos), list(orn), kin.base_inertial_pos.tolist(), kin.base_inertial_orn.tolist()
    )
    p.resetBasePositionAndOrientation(robot, com_pos, com_orn, physicsClientId=client)


def _link_frame_pose(
    robot: int, link: int, client: int, kin: _Kin
) -> tuple[np.ndarray, np.ndarray]:
    """World position and rotation matrix of a link's URDF frame (base: torso)."""
    if link == -1:
        pos, orn = p.getBasePositionAndOrientation(robot, physicsClientId=client)
        inv_pos, inv_orn = p.invertTransform(kin.base_inertial_pos, kin.base_inertial_orn)
        pos, orn = p.multiplyTransforms(pos, orn, inv_pos, inv_orn)
        return np.array(pos), sensors.quat_to_matrix(np.array(orn))
    st = p.getLinkState(robot, link, computeForwardKinematics=1, physicsClientId=client)
    return np.array(st[4]), sensors.quat_to_matrix(np.array(st[5]))


def _frame_pose(robot: int, frame: str, client: int, kin: _Kin) -> tuple[np.ndarray, np.ndarray]:
    link, T = kin.frames[frame]
    pos, R = _link_frame_pose(robot, kin.link_index[link], client, kin)
    return pos + R @ T[:3, 3], R @ T[:3, :3]


def _com(robot: int, client: int, kin: _Kin) -> np.ndarray:
    base = np.array(p.getBasePositionAndOrientation(robot, physicsClientId=client)[0])
    states = p.getLinkStates(
        robot, list(range(kin.n_links)), computeForwardKinematics=1, physicsClientId=client
    )
    pts = np.vstack([base, np.array([s[0] for s in states])])
    return kin.masses @ pts / kin.total_mass


@lru_cache(maxsize=8)
def initial_walking_pose(com_height: float = 0.26) -> tuple[tuple[str, float], ...]:
    """Bent-knee start pose: torso upright, soles flat, feet at the hips' y = ±0.05 m, CoM at
    ``com_height`` above the soles and horizontally above their midpoint.

    Solved by Newton's method on pinocchio's forward kinematics of the same URDF (double
    precision; PyBullet computes in single precision), torso frame fixed upright; ankle pitch
    = −(hip pitch + knee) keeps the soles flat. Arms hang beside the body (``ARM_POSE``).
    """
    import pinocchio as pin

    from walk_control.core.robot_model import nao_urdf_path

    model = pin.buildModelFromUrdf(str(nao_urdf_path()), pin.JointModelFreeFlyer())
    data = model.createData()
    sole_ids = [model.getFrameId(SOLE_FRAMES[s]) for s in SIDES]

    def configuration(hip: float, knee: float) -> dict[str, float]:
        pose = dict(ARM_POSE)
        for s in ("L", "R"):
            pose.update(
                {
                    f"{s}HipYawPitch": 0.0,
                    f"{s}HipRoll": 0.0,
                    f"{s}HipPitch": hip,
                    f"{s}KneePitch": knee,
                    f"{s}AnklePitch": -(hip + knee),
                    f"{s}AnkleRoll": 0.0,
                }
            )
        return pose

    def residual(x: np.ndarray) -> np.ndarray:
        q = pin.neutral(model)
        for name, value in configuration(*x).items():
            q[model.joints[model.getJointId(name)].idx_q] = value
        com = pin.centerOfMass(model, data, q)
        pin.framesForwardKinematics(model, data, q)
        mid = 0.5 * (data.oMf[sole_ids[0]].translation + data.oMf[sole_ids[1]].translation)
        return np.array([com[2] - mid[2] - com_height, com[0] - mid[0]])

    x = np.array([-0.6, 1.0])
    for _ in range(50):
        r = residual(x)
        if np.max(np.abs(r)) < 1e-12:
            break
        J = np.empty((2, 2))
        for k in range(2):
            dx = np.zeros(2)
            dx[k] = 1e-7
            J[:, k] = (residual(x + dx) - r) / 1e-7
        x = x - np.clip(np.linalg.solve(J, r), -0.2, 0.2)
    if not np.max(np.abs(residual(x))) < 1e-9:
        raise RuntimeError(f"initial pose for com_height={com_height} did not converge")
    pose = configuration(float(x[0]), float(x[1]))
    return tuple((j, pose[j]) for j in BODY_JOINTS)


class NaoWorld:
    """The PyBullet Nao. ``reset(seed)`` → first observation; ``step(targets)`` → next one."""

    joint_names: tuple[str, ...] = BODY_JOINTS

    def __init__(self, params: SimParams | None = None) -> None:
        self.params = params or SimParams()
        self.client = p.connect(p.DIRECT)
        self.robot = -1
        self.kin: _Kin | None = None
        self._obs: Observation | None = None
        self.command_filter: CommandFilter | None = None
        self.pushes_applied = 0

    # ------------------------------------------------------------------ lifecycle
    def close(self) -> None:
        if self.client >= 0:
            with contextlib.suppress(p.error):
                p.disconnect(self.client)
            self.client = -1

    def __enter__(self) -> NaoWorld:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def reset(
        self, seed: int | None = None, initial_joints: Mapping[str, float] | None = None
    ) -> Observation:
        """Rebuild the world; spawn the robot in the walking pose with the soles on the ground."""
        prm = self.params
        c = self.client
        self.seed = prm.seed if seed is None else int(seed)
        self.rng = np.random.default_rng(self.seed)
        p.resetSimulation(physicsClientId=c)
        p.setGravity(0, 0, -prm.gravity, physicsClientId=c)
        p.setPhysicsEngineParameter(
            fixedTimeStep=prm.physics_dt,
            numSubSteps=1,
            numSolverIterations=prm.contact.solver_iterations,
            deterministicOverlappingPairs=1,
            enableConeFriction=int(prm.contact.cone_friction),
            physicsClientId=c,
        )
        plane_col = p.createCollisionShape(p.GEOM_PLANE, physicsClientId=c)
        self.plane = p.createMultiBody(0, plane_col, physicsClientId=c)
        self.robot = _load_robot(c, extra=prm.left_sole_extra, right_extra=prm.right_sole_extra)
        kin = self.kin = _Kin(self.robot, c)
        self._foot_links = [kin.link_index["l_ankle"], kin.link_index["r_ankle"]]
        self._all_links = list(range(kin.n_links))
        self._base_inv = p.invertTransform(kin.base_inertial_pos, kin.base_inertial_orn)
        self._imu_T = kin.frames[IMU_FRAME][1]
        self._sole_T = [kin.frames[SOLE_FRAMES[s]][1] for s in SIDES]
        self._quads = self._fsr_quads
        for body, link in [
            (self.plane, -1),
            (self.robot, self._foot_links[0]),
            (self.robot, self._foot_links[1]),
        ]:
            self._set_contact(body, link)
        for link in range(-1, kin.n_links):  # PyBullet's default 0.04 drag is not physical
            p.changeDynamics(
                self.robot, link, linearDamping=0.0, angularDamping=0.0, physicsClientId=c
            )
        self.obstacles: list[int] = []
        if prm.obstacle.kind != "none":
            self.add_obstacle(prm.obstacle)
        # joints
        pose = dict(initial_walking_pose(prm.com_height))
        if initial_joints:
            unknown = [j for j in initial_joints if j not in pose]
            if unknown:
                raise ValueError(f"reset(): unknown joints {unknown}; known: {list(pose)}")
            pose.update({k: float(v) for k, v in initial_joints.items()})
        # counters survive resets (they count bad commands over the world's life)
        counters = self.command_filter.counters if self.command_filter else CommandCounters()
        self.command_filter = CommandFilter({j: kin.limits[j] for j in BODY_JOINTS}, counters)
        clean: dict[str, float] = {}
        CommandFilter(self.command_filter.limits).apply(list(pose), list(pose.values()), clean)
        self._idx = [kin.joint_index[j] for j in BODY_JOINTS]
        for j in BODY_JOINTS:
            p.resetJointState(self.robot, kin.joint_index[j], clean[j], physicsClientId=c)
        self._command = np.array([clean[j] for j in BODY_JOINTS])
        self._target = self._command.copy()  # rate-limited motor target
        self._output = self._command.copy()  # joint-side target after backlash
        self._queue: deque[np.ndarray] = deque([self._command.copy()] * prm.actuator.delay_cycles)
        self._forces = np.array([kin.effort[j] for j in BODY_JOINTS]) * prm.actuator.effort_scale
        self._vmax = np.array([kin.velocity[j] for j in BODY_JOINTS]) * prm.actuator.velocity_scale
        self._forces_list = self._forces.tolist()
        self._sent: np.ndarray | None = None
        self._kp = [prm.actuator.position_gain] * len(BODY_JOINTS)
        self._kd = [prm.actuator.velocity_gain] * len(BODY_JOINTS)
        # spawn: soles' midpoint above the origin, the lower sole (box bottom) on the ground
        _place_torso(self.robot, c, kin, np.zeros(3), (0.0, 0.0, 0.0, 1.0))
        soles = [_frame_pose(self.robot, SOLE_FRAMES[s], c, kin)[0] for s in SIDES]
        torso_pos, _ = _link_frame_pose(self.robot, -1, c, kin)
        mid = 0.5 * (soles[0] + soles[1])
        mid[2] = min(soles[0][2], soles[1][2])  # the lower sole rests on the ground
        lift = max(
            -sole_box("left", prm.left_sole_extra).bottom_z_in_sole,
            -sole_box("right", prm.right_sole_extra).bottom_z_in_sole,
            0.0,
        )
        offset = np.zeros(3)
        yaw = 0.0
        if prm.init_offset_xy > 0:
            offset[:2] = self.rng.uniform(-prm.init_offset_xy, prm.init_offset_xy, 2)
        if prm.init_offset_yaw > 0:
            yaw = float(self.rng.uniform(-prm.init_offset_yaw, prm.init_offset_yaw))
        rel = torso_pos - mid
        rz = sensors.quat_to_matrix(np.array(p.getQuaternionFromEuler([0, 0, yaw])))
        torso_world = rz @ rel + offset + np.array([0.0, 0.0, lift + 1e-4])
        _place_torso(self.robot, c, kin, torso_world, p.getQuaternionFromEuler([0, 0, yaw]))
        # sensors
        self._gyro_bias = self.rng.normal(0, prm.imu.gyro_bias, 3) if prm.imu.gyro_bias else 0.0
        self._acc_bias = self.rng.normal(0, prm.imu.acc_bias, 3) if prm.imu.acc_bias else 0.0
        # settle into static equilibrium (joint sag under load, contact) before t = 0
        self._pending_push: tuple[np.ndarray, np.ndarray] | None = None
        self._push_done = True
        self.fallen = False
        self.fall_time = math.nan
        self.tick = 0
        self.time = 0.0
        self._imu_vel = self._imu_velocity()
        self._obs = self._observe(np.zeros(3))
        for _ in range(round(prm.settle_time / prm.dt)):
            self.step(None)
        self.tick = 0
        self.time = 0.0
        self._push_done = False
        self.pushes_applied = 0
        self.fallen = False
        self.fall_time = math.nan
        self._imu_vel = self._imu_velocity()
        self._obs = self._observe(np.zeros(3))
        return self._obs

    def _set_contact(self, body: int, link: int) -> None:
        cp = self.params.contact
        kw: dict[str, float] = {}
        if cp.stiffness > 0:
            kw = {"contactStiffness": cp.stiffness, "contactDamping": cp.damping}
        p.changeDynamics(
            body,
            link,
            lateralFriction=cp.lateral_friction,
            spinningFriction=cp.spinning_friction,
            rollingFriction=cp.rolling_friction,
            restitution=cp.restitution,
            frictionAnchor=int(cp.friction_anchor),
            physicsClientId=self.client,
            **kw,
        )

    # ------------------------------------------------------------------ disturbances
    def add_obstacle(self, ob: ObstacleParams) -> int:
        """A static box on the ground: ``step`` (2 m long) or ``bar`` (``length`` long)."""
        length = 2.0 if ob.kind == "step" else ob.length
        half = [length / 2, (ob.y_max - ob.y_min) / 2, ob.height / 2]
        col = p.createCollisionShape(p.GEOM_BOX, halfExtents=half, physicsClientId=self.client)
        vis = p.createVisualShape(
            p.GEOM_BOX, halfExtents=half, rgbaColor=[0.3, 0.7, 0.3, 1], physicsClientId=self.client
        )
        pos = [ob.x + length / 2, (ob.y_min + ob.y_max) / 2, ob.height / 2]
        body = p.createMultiBody(0, col, vis, pos, physicsClientId=self.client)
        self._set_contact(body, -1)
        self.obstacles.append(body)
        return body

    def apply_push(
        self,
        impulse: float,
        direction: tuple[float, float, float] | np.ndarray = (-1.0, 0.0, 0.0),
        point: tuple[float, float, float] | np.ndarray = (0.0, 0.0, 0.0),
    ) -> None:
        """Queue an impulse [N·s] on the torso at ``point`` (torso frame), world ``direction``.

        Applied in the next step as a constant force ``impulse / physics_dt`` over its first
        physics sub-step (Δp = impulse exactly, in the world frame).
        """
        d = np.asarray(direction, dtype=float)
        pt = np.asarray(point, dtype=float)
        if not (np.all(np.isfinite(d)) and np.linalg.norm(d) > 1e-9 and np.all(np.isfinite(pt))):
            raise ValueError(f"apply_push: bad direction {direction!r} or point {point!r}")
        if not (math.isfinite(impulse) and impulse >= 0):
            raise ValueError(f"apply_push: impulse must be finite and >= 0, got {impulse!r}")
        self._pending_push = (impulse * d / np.linalg.norm(d), pt)

    # ------------------------------------------------------------------ stepping
    def set_targets(self, targets: Mapping[str, float]) -> list[tuple[str, str]]:
        """Sanitise and store targets (see :mod:`sim_bridge.commands`); returns warnings."""
        assert self.command_filter is not None, "call reset() first"
        current = dict(zip(BODY_JOINTS, self._command.tolist(), strict=True))
        warnings = self.command_filter.apply(list(targets), list(targets.values()), current)
        self._command = np.array([current[j] for j in BODY_JOINTS])
        return warnings

    def step(self, targets: Mapping[str, float] | None = None) -> Observation:
        """Advance one control period holding ``targets`` (missing joints keep theirs)."""
        if self._obs is None:
            raise RuntimeError("NaoWorld.step() before reset()")
        if targets:
            self.set_targets(targets)
        prm = self.params
        act = prm.actuator
        c = self.client
        pdt = prm.physics_dt
        command = self._command
        if act.delay_cycles:
            self._queue.append(command.copy())
            command = self._queue.popleft()
        push = prm.push
        if push.time >= 0 and not self._push_done and self.time + 1e-9 >= push.time:
            self._push_done = True
            self.apply_push(push.impulse, push.direction, push.point)
        v0 = self._imu_vel
        for sub in range(prm.substeps):
            step = self._vmax * pdt
            self._target = self._target + np.clip(command - self._target, -step, step)
            if act.backlash > 0:
                half = act.backlash / 2
                self._output = np.clip(self._output, self._target - half, self._target + half)
            else:
                self._output = self._target
            if self._sent is None or not np.array_equal(self._output, self._sent):
                # motor settings persist in PyBullet: send only when the target changes
                p.setJointMotorControlArray(
                    self.robot,
                    self._idx,
                    p.POSITION_CONTROL,
                    targetPositions=self._output.tolist(),
                    forces=self._forces_list,
                    positionGains=self._kp,
                    velocityGains=self._kd,
                    physicsClientId=c,
                )
                self._sent = self._output.copy()
            if sub == 0 and self._pending_push is not None:
                impulse, point = self._pending_push
                self._pending_push = None
                pos, R = _link_frame_pose(self.robot, -1, c, self.kin)  # type: ignore[arg-type]
                p.applyExternalForce(
                    self.robot,
                    -1,
                    (impulse / pdt).tolist(),
                    (pos + R @ point).tolist(),
                    p.WORLD_FRAME,
                    physicsClientId=c,
                )
                self.pushes_applied += 1
            p.stepSimulation(physicsClientId=c)
        self.tick += 1
        self.time = self.tick * prm.dt
        st = self._read_state()
        self._imu_vel = st["imu_vel"]
        acc_world = (self._imu_vel - v0) / prm.dt
        self._obs = self._observe(acc_world, st)
        return self._obs

    def get_observation(self) -> Observation:
        if self._obs is None:
            raise RuntimeError("NaoWorld.get_observation() before reset()")
        return self._obs

    # ------------------------------------------------------------------ sensors
    def _read_state(self) -> dict[str, np.ndarray]:
        """One pass over PyBullet: base, links (frames, CoMs, velocities)."""
        c = self.client
        kin = self.kin
        assert kin is not None
        com_base, orn_com = p.getBasePositionAndOrientation(self.robot, physicsClientId=c)
        v_com, w = p.getBaseVelocity(self.robot, physicsClientId=c)
        inv_pos, inv_orn = self._base_inv
        torso_pos, torso_orn = p.multiplyTransforms(com_base, orn_com, inv_pos, inv_orn)
        R_torso = sensors.quat_to_matrix(np.array(torso_orn))
        torso_pos_a = np.array(torso_pos)
        com_base_a = np.array(com_base)
        w_a = np.array(w)
        v_com_a = np.array(v_com)
        imu_T = self._imu_T
        imu_pos = torso_pos_a + R_torso @ imu_T[:3, 3]
        return {
            "com_base": com_base_a,
            "v_com": v_com_a,
            "w": w_a,
            "torso_pos": torso_pos_a,
            "R_torso": R_torso,
            "R_imu": R_torso @ imu_T[:3, :3],
            "imu_vel": v_com_a + _cross(w_a, imu_pos - com_base_a),
        }

    def _imu_velocity(self) -> np.ndarray:
        """World velocity of the IMU point (torso is rigid: v_com + ω × r)."""
        return self._read_state()["imu_vel"]

    def _observe(
        self, acc_world: np.ndarray, st: dict[str, np.ndarray] | None = None
    ) -> Observation:
        prm = self.params
        c = self.client
        kin = self.kin
        assert kin is not None
        rng = self.rng
        st = st if st is not None else self._read_state()
        js = p.getJointStates(self.robot, self._idx, physicsClientId=c)
        q = np.array([s[0] for s in js])
        dq = np.array([s[1] for s in js])
        tau = np.array([s[3] for s in js])
        if prm.actuator.encoder_noise > 0:
            q = q + rng.normal(0, prm.actuator.encoder_noise, q.shape)
        R_torso = st["R_torso"]
        R_imu = st["R_imu"]
        torso_pos = st["torso_pos"]
        w = st["w"]
        gyro = R_imu.T @ w + self._gyro_bias
        acc = sensors.specific_force(R_imu, acc_world, prm.gravity) + self._acc_bias
        if prm.imu.gyro_noise > 0:
            gyro = gyro + rng.normal(0, prm.imu.gyro_noise, 3)
        if prm.imu.acc_noise > 0:
            acc = acc + rng.normal(0, prm.imu.acc_noise, 3)
        imu_q = _matrix_to_quat(R_imu)
        # links: CoMs, velocities and frames in one call
        states = p.getLinkStates(
            self.robot,
            self._all_links,
            computeLinkVelocity=1,
            computeForwardKinematics=1,
            physicsClientId=c,
        )
        sole_pose = []
        for k in range(2):
            ls = states[self._foot_links[k]]
            R = sensors.quat_to_matrix(np.array(ls[5]))
            T = self._sole_T[k]
            sole_pose.append((np.array(ls[4]) + R @ T[:3, 3], R @ T[:3, :3]))
        # contacts → FSRs
        foot_f: list[list[float]] = [[], []]
        foot_p: list[list[np.ndarray]] = [[], []]
        for cp in p.getContactPoints(bodyA=self.robot, physicsClientId=c):
            link = cp[3]
            if link == self._foot_links[0]:
                k = 0
            elif link == self._foot_links[1]:
                k = 1
            else:
                continue
            pos, R = sole_pose[k]
            n = cp[7]
            fn = cp[9] * (n[0] * R[0, 2] + n[1] * R[1, 2] + n[2] * R[2, 2])
            if fn <= 0:
                continue
            foot_f[k].append(fn)
            foot_p[k].append((R.T @ (np.array(cp[5]) - pos))[:2])
        fsr = np.zeros(8)
        totals = np.zeros(2)
        cops = np.zeros((2, 2))
        c_tot = np.zeros(2)
        c_cop = np.zeros((2, 2))
        for k in range(2):
            quad = self._quads[k]
            c_tot[k], c_cop[k] = sensors.contact_cop(np.array(foot_f[k]), np.array(foot_p[k]))
            forces = sensors.distribute_to_fsrs(c_tot[k], c_cop[k], quad)
            if prm.imu.fsr_noise > 0:
                forces = np.maximum(forces + rng.normal(0, prm.imu.fsr_noise, 4), 0.0)
            fsr[4 * k : 4 * k + 4] = forces
            totals[k], cops[k] = sensors.cop_from_fsrs(forces, quad)
        # ground truth and fall detection
        pts = np.vstack([st["com_base"], np.array([s[0] for s in states])])
        vels = np.vstack([st["v_com"], np.array([s[6] for s in states])])
        com = kin.masses @ pts / kin.total_mass
        com_vel = kin.masses @ vels / kin.total_mass
        v_torso = st["v_com"] + _cross(w, torso_pos - st["com_base"])
        if not self.fallen and (
            sensors.tilt_angle(R_torso) > prm.fall_tilt or torso_pos[2] < prm.fall_height
        ):
            self.fallen = True
            self.fall_time = self.time
        truth = GroundTruth(
            torso_position=_ro(torso_pos),
            torso_orientation=_ro(_matrix_to_quat(R_torso)),
            torso_linear_velocity=_ro(v_torso),
            torso_angular_velocity=_ro(w),
            com=_ro(com),
            com_velocity=_ro(com_vel),
            contact_force=_ro(c_tot),
            contact_cop=_ro(c_cop),
            sole_positions=_ro(np.vstack([sole_pose[0][0], sole_pose[1][0]])),
            fallen=self.fallen,
            fall_time=self.fall_time,
        )
        return Observation(
            tick=self.tick,
            time=self.time,
            joint_names=BODY_JOINTS,
            q=_ro(q),
            dq=_ro(dq),
            tau=_ro(tau),
            imu_orientation=_ro(imu_q),
            gyro=_ro(gyro),
            acc=_ro(acc),
            fsr=_ro(fsr),
            fsr_total=_ro(totals),
            fsr_cop=_ro(cops),
            truth=truth,
        )

    @property
    def _fsr_quads(self) -> list[np.ndarray]:
        """FSR positions (x, y) in the sole frames, order FL, FR, RL, RR."""
        kin = self.kin
        assert kin is not None
        out = []
        for frames, sole in ((LEFT_FSR_FRAMES, "l_sole"), (RIGHT_FSR_FRAMES, "r_sole")):
            s = kin.frames[sole][1][:3, 3]
            out.append(np.array([(kin.frames[f][1][:3, 3] - s)[:2] for f in frames]))
        return out

    # ------------------------------------------------------------------ accessors
    @property
    def total_mass(self) -> float:
        assert self.kin is not None, "call reset() first"
        return self.kin.total_mass

    @property
    def joint_limits(self) -> dict[str, tuple[float, float]]:
        assert self.kin is not None, "call reset() first"
        return {j: self.kin.limits[j] for j in BODY_JOINTS}

    def contact_points(self) -> list[tuple[int, np.ndarray, float]]:
        """PyBullet's robot contact points: (link index, world position on robot, normal force)."""
        return [
            (cp[3], np.array(cp[5]), float(cp[9]))
            for cp in p.getContactPoints(bodyA=self.robot, physicsClientId=self.client)
        ]

    def render(self, width: int = 320, height: int = 240) -> np.ndarray:
        """RGB image (H, W, 3) from TinyRenderer, camera following the torso from the side."""
        target = self._obs.truth.torso_position.copy() if self._obs else np.zeros(3)
        target[2] = 0.2
        view = p.computeViewMatrixFromYawPitchRoll(
            target.tolist(), 0.9, 60.0, -15.0, 0.0, 2, physicsClientId=self.client
        )
        proj = p.computeProjectionMatrixFOV(50.0, width / height, 0.05, 5.0)
        img = p.getCameraImage(
            width, height, view, proj, renderer=p.ER_TINY_RENDERER, physicsClientId=self.client
        )
        rgba = np.reshape(np.asarray(img[2], dtype=np.uint8), (height, width, 4))
        return rgba[:, :, :3].copy()


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """3-vector cross product (np.cross is ~20x slower for one pair)."""
    return np.array(
        [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
    )


def _matrix_to_quat(R: np.ndarray) -> np.ndarray:
    """Quaternion (x, y, z, w) of rotation matrix ``R`` (w ≥ 0)."""
    tr = R[0, 0] + R[1, 1] + R[2, 2]
    if tr > 0:
        s = math.sqrt(tr + 1.0) * 2
        q = np.array(
            [(R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s, 0.25 * s]
        )
    elif R[0, 0] > R[1, 1] and R[0, 0] > R[2, 2]:
        s = math.sqrt(1.0 + R[0, 0] - R[1, 1] - R[2, 2]) * 2
        q = np.array(
            [0.25 * s, (R[0, 1] + R[1, 0]) / s, (R[0, 2] + R[2, 0]) / s, (R[2, 1] - R[1, 2]) / s]
        )
    elif R[1, 1] > R[2, 2]:
        s = math.sqrt(1.0 + R[1, 1] - R[0, 0] - R[2, 2]) * 2
        q = np.array(
            [(R[0, 1] + R[1, 0]) / s, 0.25 * s, (R[1, 2] + R[2, 1]) / s, (R[0, 2] - R[2, 0]) / s]
        )
    else:
        s = math.sqrt(1.0 + R[2, 2] - R[0, 0] - R[1, 1]) * 2
        q = np.array(
            [(R[0, 2] + R[2, 0]) / s, (R[1, 2] + R[2, 1]) / s, 0.25 * s, (R[1, 0] - R[0, 1]) / s]
        )
    if q[3] < 0:
        q = -q
    return q / np.linalg.norm(q)
