"""A kinematic stand-in for :class:`~sim_bridge.world.NaoWorld` (no physics) for node tests.

The same :class:`~sim_bridge.backend.World`: joints go to their (sanitised) targets at once,
the torso stays upright at rest, each foot reports half the weight at the sole frame's
origin, the accelerometer reads gravity. Fast (microseconds per step), deterministic, and
without PyBullet.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np

from sim_bridge.backend import GroundTruth, Observation, World
from sim_bridge.backend import read_only as _ro
from sim_bridge.commands import CommandCounters, CommandFilter
from sim_bridge.params import ObstacleParams, SimParams
from walk_control.core.robot_model import BODY_JOINTS

# URDF limits of the body joints (rad), enough for the command filter.
_DEFAULT_LIMIT = (-2.08567, 2.08567)
MOCK_MASS = 5.305402  # [kg], the URDF's total mass


class MockWorld(World):
    """Kinematic world: ``reset`` / ``step`` / ``get_observation`` / ``close`` like NaoWorld."""

    def __init__(
        self,
        params: SimParams | None = None,
        limits: Mapping[str, tuple[float, float]] | None = None,
    ) -> None:
        super().__init__(params)
        if limits is None:
            try:  # the true limits if the URDF is there (cheap: parsed text only)
                from sim_bridge.model import urdf_joint_limits

                limits = urdf_joint_limits()
            except Exception:  # pragma: no cover
                limits = {j: _DEFAULT_LIMIT for j in BODY_JOINTS}
        self.command_filter = CommandFilter(dict(limits), CommandCounters())
        self.pushes: list[tuple[float, np.ndarray, np.ndarray]] = []
        self.obstacles: list[ObstacleParams] = []
        self.fallen = False

    @property
    def total_mass(self) -> float:
        return MOCK_MASS

    def reset(
        self, seed: int | None = None, initial_joints: Mapping[str, float] | None = None
    ) -> Observation:
        self.seed = self.params.seed if seed is None else int(seed)
        self.tick = 0
        self.time = 0.0
        self._command = self._spawn_command(initial_joints)
        self._obs = self._observe()
        return self._obs

    def step(self, targets: Mapping[str, float] | None = None) -> Observation:
        self._begin_step(targets)
        self.tick += 1
        self.time = self.tick * self.params.dt
        self._obs = self._observe()
        return self._obs

    def _queue_push(self, impulse: float, direction: np.ndarray, point: np.ndarray) -> None:
        self.pushes.append((impulse, direction, point))  # recorded, no physics

    def add_obstacle(self, ob: ObstacleParams) -> int:
        self.obstacles.append(ob)
        return len(self.obstacles)

    def render(self, width: int = 320, height: int = 240) -> np.ndarray:
        return np.zeros((height, width, 3), dtype=np.uint8)

    def close(self) -> None:
        pass

    def _observe(self) -> Observation:
        g = self.params.gravity
        weight = self.total_mass * g
        half = weight / 2
        z = self.params.com_height
        truth = GroundTruth(
            torso_position=_ro([0.0, 0.0, z + 0.07]),
            torso_orientation=_ro([0.0, 0.0, 0.0, 1.0]),
            torso_linear_velocity=_ro(np.zeros(3)),
            torso_angular_velocity=_ro(np.zeros(3)),
            com=_ro([0.0, 0.0, z]),
            com_velocity=_ro(np.zeros(3)),
            contact_force=_ro([half, half]),
            contact_cop=_ro(np.zeros((2, 2))),
            sole_positions=_ro([[0.0, 0.05, 0.0], [0.0, -0.05, 0.0]]),
            fallen=False,
            fall_time=math.nan,
        )
        return Observation(
            tick=self.tick,
            time=self.time,
            joint_names=BODY_JOINTS,
            q=_ro(self._command),
            dq=_ro(np.zeros(len(BODY_JOINTS))),
            tau=_ro(np.zeros(len(BODY_JOINTS))),
            imu_orientation=_ro([0.0, 0.0, 0.0, 1.0]),
            gyro=_ro(np.zeros(3)),
            acc=_ro([0.0, 0.0, g]),
            fsr=_ro(np.full(8, weight / 8)),
            fsr_total=_ro([half, half]),
            fsr_cop=_ro(np.zeros((2, 2))),
            truth=truth,
        )
