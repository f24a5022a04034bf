"""The simulated Nao in PyBullet (no rclpy): ``NaoWorld``, a :class:`~sim_bridge.backend.World`.

One :meth:`NaoWorld.step` is one 10 ms control period: the sanitised joint targets are held
(position control, force = URDF effort limit · scale, target rate-limited to the URDF velocity
limit) over ``substeps`` physics steps, then the sensors are read (dissertation §6.1: 100 Hz
sensor and command cycle; the sensor models are :mod:`sim_bridge.sensors`). Everything random
(initial offset, noise, bias) comes from one ``numpy`` generator seeded at reset, so two runs
with the same seed are bit-identical.
"""

from __future__ import annotations

import contextlib
import math
import os
from collections import deque
from collections.abc import Iterator, Mapping

import numpy as np
import pybullet as p

from sim_bridge import sensors
from sim_bridge.backend import GroundTruth, Observation, World
from sim_bridge.backend import read_only as _ro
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
from walk_control.core.rotations import cross3, quaternion_matrix, tilt_angle

__all__ = ["GroundTruth", "NaoWorld", "Observation"]

SIDES = ("left", "right")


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
    client: int,
    extra: float = 0.0,
    fixed: bool = False,
    right_extra: float = 0.0,
    self_collision: bool = False,
) -> int:
    path = primitive_urdf_path(left_sole_extra=extra, right_sole_extra=right_extra)
    flags = _LOAD_FLAGS | (p.URDF_USE_SELF_COLLISION if self_collision else 0)
    with _quiet_stdout():
        return p.loadURDF(str(path), useFixedBase=fixed, flags=flags, physicsClientId=client)


def _only_feet_collide(robot: int, n_links: int, feet: tuple[int, int], client: int) -> None:
    """Disable every self-collision pair of ``robot`` except the two feet (sole boxes)."""
    for i in range(-1, n_links):
        for j in range(i + 1, n_links):
            if {i, j} != set(feet):
                p.setCollisionFilterPair(robot, robot, i, j, 0, physicsClientId=client)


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
        return np.array(pos), quaternion_matrix(np.array(orn))
    st = p.getLinkState(robot, link, computeForwardKinematics=1, physicsClientId=client)
    return np.array(st[4]), quaternion_matrix(np.array(st[5]))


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


class NaoWorld(World):
    """The PyBullet Nao. ``reset(seed)`` → first observation; ``step(targets)`` → next one."""

    def __init__(self, params: SimParams | None = None) -> None:
        super().__init__(params)
        self.client = p.connect(p.DIRECT)
        self.robot = -1
        self.kin: _Kin | None = None
        self.pushes_applied = 0

    # ------------------------------------------------------------------ lifecycle
    def close(self) -> None:
        if self.client >= 0:
            with contextlib.suppress(p.error):
                p.disconnect(self.client)
            self.client = -1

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
        self.robot = _load_robot(
            c,
            extra=prm.left_sole_extra,
            right_extra=prm.right_sole_extra,
            self_collision=prm.foot_collision,
        )
        kin = self.kin = _Kin(self.robot, c)
        self._foot_links = [kin.link_index["l_ankle"], kin.link_index["r_ankle"]]
        if prm.foot_collision:
            _only_feet_collide(self.robot, kin.n_links, tuple(self._foot_links), c)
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
        # joints; the filter's counters survive resets (bad commands over the world's life)
        counters = self.command_filter.counters if self.command_filter else CommandCounters()
        self.command_filter = CommandFilter({j: kin.limits[j] for j in BODY_JOINTS}, counters)
        self._command = self._spawn_command(initial_joints)
        self._idx = [kin.joint_index[j] for j in BODY_JOINTS]
        for j, angle in zip(BODY_JOINTS, self._command.tolist(), strict=True):
            p.resetJointState(self.robot, kin.joint_index[j], angle, physicsClientId=c)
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
        rz = quaternion_matrix(np.array(p.getQuaternionFromEuler([0, 0, yaw])))
        torso_world = rz @ rel + offset + np.array([0.0, 0.0, lift + 1e-4])
        _place_torso(self.robot, c, kin, torso_world, p.getQuaternionFromEuler([0, 0, yaw]))
        # sensors
        self._imu_biases = sensors.imu_biases(prm.imu, self.rng)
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

    def _queue_push(self, impulse: float, direction: np.ndarray, point: np.ndarray) -> None:
        """Applied in the next step as a constant force ``impulse / physics_dt`` over its first
        physics sub-step (Δp = impulse exactly, in the world frame)."""
        self._pending_push = (impulse * direction / np.linalg.norm(direction), point)

    # ------------------------------------------------------------------ stepping
    def step(self, targets: Mapping[str, float] | None = None) -> Observation:
        """Advance one control period holding ``targets`` (missing joints keep theirs)."""
        self._begin_step(targets)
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
        R_torso = quaternion_matrix(np.array(torso_orn))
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
            "imu_vel": v_com_a + cross3(w_a, imu_pos - com_base_a),
        }

    def _imu_velocity(self) -> np.ndarray:
        """World velocity of the IMU point (torso is rigid: v_com + ω × r)."""
        return self._read_state()["imu_vel"]

    def _observe(
        self, acc_world: np.ndarray, st: dict[str, np.ndarray] | None = None
    ) -> Observation:
        """The sensors (models: :mod:`sim_bridge.sensors`) and the ground truth of now."""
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
        q = sensors.encoder_angles(q, prm.actuator.encoder_noise, rng)
        R_torso = st["R_torso"]
        torso_pos = st["torso_pos"]
        w = st["w"]
        imu_q, gyro, acc = sensors.imu_reading(
            st["R_imu"], w, acc_world, prm.gravity, self._imu_biases, prm.imu, rng
        )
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
            R = quaternion_matrix(np.array(ls[5]))
            T = self._sole_T[k]
            sole_pose.append((np.array(ls[4]) + R @ T[:3, 3], R @ T[:3, :3]))
        # contacts (link, point on the robot, normal on it, normal force) → FSRs
        contacts = [  # with the robot's self-contacts (foot_collision) left out
            cp for cp in p.getContactPoints(bodyA=self.robot, physicsClientId=c) if cp[2] != cp[1]
        ]
        foot_f, foot_p = sensors.foot_contacts(
            ((cp[3], cp[5], cp[7], cp[9]) for cp in contacts), self._foot_links, sole_pose
        )
        fsr, totals, cops, c_tot, c_cop = sensors.fsr_readings(
            foot_f, foot_p, self._quads, prm.imu.fsr_noise, rng
        )
        # ground truth and fall detection
        pts = np.vstack([st["com_base"], np.array([s[0] for s in states])])
        vels = np.vstack([st["v_com"], np.array([s[6] for s in states])])
        com = kin.masses @ pts / kin.total_mass
        com_vel = kin.masses @ vels / kin.total_mass
        v_torso = st["v_com"] + cross3(w, torso_pos - st["com_base"])
        if not self.fallen and (
            tilt_angle(R_torso) > prm.fall_tilt or torso_pos[2] < prm.fall_height
        ):
            self.fallen = True
            self.fall_time = self.time
        truth = GroundTruth(
            torso_position=_ro(torso_pos),
            torso_orientation=_ro(sensors.unit_quaternion(R_torso)),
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

    def contact_points(self) -> list[tuple[int, np.ndarray, float]]:
        """PyBullet's robot contact points: (link index, world position on robot, normal force)."""
        return [
            (cp[3], np.array(cp[5]), float(cp[9]))
            for cp in p.getContactPoints(bodyA=self.robot, physicsClientId=self.client)
            if cp[2] != cp[1]  # not a self-contact (foot_collision)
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
