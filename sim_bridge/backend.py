"""The world interface the bridge node drives, and what a world observes (no PyBullet, no rclpy).

Upkie's shape: one small abstract class, :class:`World`, with ``reset`` / ``step`` /
``get_observation`` / ``close`` plus the disturbances and accessors the bridge needs; the
PyBullet Nao (:class:`~sim_bridge.world.NaoWorld`) and the kinematic stand-in for node tests
(:class:`~sim_bridge.mock_world.MockWorld`) implement it. What every world does the same way
— the commanded joint vector behind the command filter, the spawn pose, the push check —
is implemented here once.
"""

from __future__ import annotations

import abc
import math
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from sim_bridge.commands import CommandFilter
from sim_bridge.params import MAX_PUSH_IMPULSE, ObstacleParams, SimParams
from walk_control.core.robot_model import BODY_JOINTS
from walk_control.core.walking_pose import initial_walking_pose

__all__ = ["GroundTruth", "Observation", "World", "read_only"]


def read_only(a: np.ndarray | list[float] | tuple[float, ...]) -> np.ndarray:
    """A float copy of ``a`` that cannot be written (an observation never changes)."""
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


class World(abc.ABC):
    """A simulated Nao: ``reset(seed)`` → first observation; ``step(targets)`` → next one.

    Abstract: ``reset``, ``step``, ``close``, ``add_obstacle``, ``render``, ``total_mass`` and
    ``_queue_push`` (what :meth:`apply_push` hands on once the push is checked).

    One ``step`` is one control period (``params.dt``). Joint targets pass the
    :class:`~sim_bridge.commands.CommandFilter` (``command_filter``, whose counters survive
    resets) into the commanded vector ``_command`` (order ``joint_names``).
    """

    joint_names: tuple[str, ...] = BODY_JOINTS

    def __init__(self, params: SimParams | None = None) -> None:
        self.params = params or SimParams()
        self.seed = self.params.seed
        self.command_filter: CommandFilter | None = None
        self._command = np.zeros(len(BODY_JOINTS))
        self._obs: Observation | None = None

    # ------------------------------------------------------------------ the interface
    @abc.abstractmethod
    def reset(
        self, seed: int | None = None, initial_joints: Mapping[str, float] | None = None
    ) -> Observation:
        """Start again (``seed``: None = ``params.seed``) in the initial walking pose, with
        ``initial_joints`` overriding some of its angles; returns the first observation."""

    @abc.abstractmethod
    def step(self, targets: Mapping[str, float] | None = None) -> Observation:
        """Advance one control period holding ``targets`` (missing joints keep theirs)."""

    @abc.abstractmethod
    def close(self) -> None:
        """Release the simulator (idempotent)."""

    @abc.abstractmethod
    def _queue_push(self, impulse: float, direction: np.ndarray, point: np.ndarray) -> None:
        """Apply a checked push (:meth:`apply_push`) from the next step on."""

    @abc.abstractmethod
    def add_obstacle(self, ob: ObstacleParams) -> int:
        """Put a static obstacle on the ground; returns its id."""

    @abc.abstractmethod
    def render(self, width: int = 320, height: int = 240) -> np.ndarray:
        """RGB image (H, W, 3) of the scene."""

    @property
    @abc.abstractmethod
    def total_mass(self) -> float:
        """Mass of the robot [kg]."""

    # ------------------------------------------------------------------ shared
    def get_observation(self) -> Observation:
        if self._obs is None:
            raise RuntimeError(f"{type(self).__name__}.get_observation() before reset()")
        return self._obs

    def set_targets(self, targets: Mapping[str, float]) -> list[tuple[str, str]]:
        """Sanitise and store targets (see :mod:`sim_bridge.commands`); returns warnings."""
        if self.command_filter is None:
            raise RuntimeError(f"{type(self).__name__}: call reset() first")
        current = dict(zip(BODY_JOINTS, self._command.tolist(), strict=True))
        warnings = self.command_filter.apply(list(targets), list(targets.values()), current)
        self._command = np.array([current[j] for j in BODY_JOINTS])
        return warnings

    @property
    def joint_limits(self) -> dict[str, tuple[float, float]]:
        if self.command_filter is None:
            raise RuntimeError(f"{type(self).__name__}: call reset() first")
        return dict(self.command_filter.limits)

    def __enter__(self) -> World:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _begin_step(self, targets: Mapping[str, float] | None) -> None:
        """The start of every ``step``: after ``reset``, the new targets in."""
        if self._obs is None:
            raise RuntimeError(f"{type(self).__name__}.step() before reset()")
        if targets:
            self.set_targets(targets)

    def _spawn_command(self, initial_joints: Mapping[str, float] | None) -> np.ndarray:
        """The initial walking pose with ``initial_joints`` in, sanitised by the limits (a
        rejected value keeps the pose's angle; an unknown joint is a ``ValueError``)."""
        assert self.command_filter is not None
        pose = initial_walking_pose(self.params.com_height)
        if initial_joints:
            unknown = [j for j in initial_joints if j not in pose]
            if unknown:
                raise ValueError(f"reset(): unknown joints {unknown}; known: {list(pose)}")
        given = {**pose, **{k: float(v) for k, v in (initial_joints or {}).items()}}
        clean = dict(pose)
        CommandFilter(self.command_filter.limits).apply(list(given), list(given.values()), clean)
        return np.array([clean[j] for j in BODY_JOINTS])

    def apply_push(
        self,
        impulse: float,
        direction: tuple[float, float, float] | np.ndarray = (-1.0, 0.0, 0.0),
        point: tuple[float, float, float] | np.ndarray = (0.0, 0.0, 0.0),
    ) -> None:
        """Queue an impulse [N·s] on the torso at ``point`` (torso frame), world ``direction``;
        a ``ValueError`` for a non-finite or negative impulse, a zero or non-finite direction."""
        d = np.asarray(direction, dtype=float)
        pt = np.asarray(point, dtype=float)
        if not (np.all(np.isfinite(d)) and np.linalg.norm(d) > 1e-9 and np.all(np.isfinite(pt))):
            raise ValueError(f"apply_push: bad direction {direction!r} or point {point!r}")
        if not (math.isfinite(impulse) and 0 <= impulse <= MAX_PUSH_IMPULSE):
            raise ValueError(
                f"apply_push: impulse must be in [0, {MAX_PUSH_IMPULSE}] N·s, got {impulse!r}"
            )
        self._queue_push(impulse, d, pt)
