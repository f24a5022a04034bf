"""Simulator parameters (``config/sim.yaml``, section ``sim_bridge``): frozen and validated."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from walk_control.core.params import (
    ParameterError,
    config_path,
    from_mapping,
    load_file,
    load_section,
    require_finite,
    require_in_range,
    require_int_at_least,
    require_nonnegative,
    require_positive,
)

OBSTACLE_KINDS = ("none", "step", "bar")
#: [s] longest settle before t = 0 (a reset runs it in one callback: bounded so it cannot hang)
MAX_SETTLE_TIME = 5.0
#: [N s] largest push: the 5.3 kg Nao thrown at ~10 m/s (Ch. 6 pushes are a few N s)
MAX_PUSH_IMPULSE = 50.0
# Keys of the sim_bridge section that belong to the node (sim_bridge.node.BridgeParams).
NODE_KEYS = (
    "mode",
    "timeout",
    "step_on_timeout",
    "wait_for_subscribers",
    "diagnostics_period",
    "max_lag",
    "latency_skip",
    "record_gif",
    "record_every",
    "record_width",
    "record_height",
    "command_hold_timeout",
    "late_policy",
    "late_extrapolate_ticks",
    "fault_delay_fraction",
    "fault_delay_ticks",
    "fault_seed",
    "use_sim_time",
    "sched_priority",  # every node process (walk_control.nodes.sched)
)


@dataclass(frozen=True)
class ActuatorParams:
    """Position-controlled joints (PyBullet POSITION_CONTROL, force = effort limit · scale)."""

    position_gain: float = 0.2  # PyBullet positionGain (per sub-step error correction)
    velocity_gain: float = 1.0  # PyBullet velocityGain
    effort_scale: float = 1.0  # multiplies the URDF's effort limits
    velocity_scale: float = 1.0  # multiplies the URDF's velocity limits (target rate limit)
    delay_cycles: int = 0  # command delay [control cycles]
    encoder_noise: float = 0.0  # std of measured joint angle noise [rad]
    backlash: float = 0.0  # gear play (full width) between command and joint [rad]

    def __post_init__(self) -> None:
        require_positive("actuator.position_gain", self.position_gain)
        require_nonnegative("actuator.velocity_gain", self.velocity_gain)
        require_positive("actuator.effort_scale", self.effort_scale)
        require_positive("actuator.velocity_scale", self.velocity_scale)
        require_int_at_least("actuator.delay_cycles", self.delay_cycles, 0)
        require_nonnegative("actuator.encoder_noise", self.encoder_noise)
        require_nonnegative("actuator.backlash", self.backlash)
        # physical ranges: PyBullet's gains are fractions; the Nao's motors cannot be more
        # than a few times stronger or faster than the URDF says; DCM delay of a few cycles
        require_in_range("actuator.position_gain", self.position_gain, 0.0, 1.0)
        require_in_range("actuator.velocity_gain", self.velocity_gain, 0.0, 10.0)
        require_in_range("actuator.effort_scale", self.effort_scale, 0.0, 10.0)
        require_in_range("actuator.velocity_scale", self.velocity_scale, 0.0, 10.0)
        require_in_range("actuator.delay_cycles", self.delay_cycles, 0, 10, "cycles")
        require_in_range("actuator.encoder_noise", self.encoder_noise, 0.0, 0.1, "rad")
        require_in_range("actuator.backlash", self.backlash, 0.0, 0.1, "rad")


@dataclass(frozen=True)
class ImuParams:
    """Noise (std per sample) and bias (std of a constant drawn at reset) of the IMU."""

    gyro_noise: float = 0.0  # [rad/s]
    acc_noise: float = 0.0  # [m/s²]
    gyro_bias: float = 0.0  # [rad/s]
    acc_bias: float = 0.0  # [m/s²]
    fsr_noise: float = 0.0  # [N] per FSR, result clipped at 0

    def __post_init__(self) -> None:
        for name in ("gyro_noise", "acc_noise", "gyro_bias", "acc_bias"):
            require_in_range(f"imu.{name}", getattr(self, name), 0.0, 10.0)
        require_in_range("imu.fsr_noise", self.fsr_noise, 0.0, 50.0, "N")


@dataclass(frozen=True)
class ContactParams:
    """Ground and sole contact (PyBullet dynamics of the plane and the foot links)."""

    lateral_friction: float = 1.0
    spinning_friction: float = 0.01
    rolling_friction: float = 0.0
    restitution: float = 0.0
    stiffness: float = 1.0e5  # contactStiffness [N/m]; 0 = PyBullet's rigid default
    damping: float = 1.0e3  # contactDamping [N·s/m]; used only with stiffness > 0
    solver_iterations: int = 20  # PyBullet numSolverIterations
    cone_friction: bool = False  # PyBullet enableConeFriction (off: pyramid, no jitter)
    friction_anchor: bool = True  # PyBullet frictionAnchor: static friction does not creep

    def __post_init__(self) -> None:
        require_positive("contact.lateral_friction", self.lateral_friction)
        for name in ("spinning_friction", "rolling_friction", "restitution", "stiffness"):
            require_nonnegative(f"contact.{name}", getattr(self, name))
        require_nonnegative("contact.damping", self.damping)
        require_int_at_least("contact.solver_iterations", self.solver_iterations, 1)
        for name in ("lateral_friction", "spinning_friction", "rolling_friction"):
            require_in_range(f"contact.{name}", getattr(self, name), 0.0, 10.0)
        require_in_range("contact.restitution", self.restitution, 0.0, 1.0)
        require_in_range("contact.stiffness", self.stiffness, 0.0, 1.0e9, "N/m")
        require_in_range("contact.damping", self.damping, 0.0, 1.0e7, "N s/m")
        require_in_range("contact.solver_iterations", self.solver_iterations, 1, 1000)


@dataclass(frozen=True)
class ObstacleParams:
    """One ground obstacle (§6.3): a step (box to the end of the floor) or a bar."""

    kind: str = "none"  # none | step | bar
    x: float = 0.1  # front edge (towards the robot) in world x [m]
    height: float = 0.01  # [m]: 0.01 step, 0.005 bar
    length: float = 0.02  # extent along x [m] (bar width; a step uses 2 m)
    y_min: float = -0.5  # lateral extent [m] (e.g. 0.0..0.5: under the left foot only)
    y_max: float = 0.5

    def __post_init__(self) -> None:
        if self.kind not in OBSTACLE_KINDS:
            raise ParameterError(
                f"obstacle.kind must be one of {OBSTACLE_KINDS}, got {self.kind!r}"
            )
        require_finite("obstacle.x", self.x)
        require_positive("obstacle.height", self.height)
        require_positive("obstacle.length", self.length)
        require_finite("obstacle.y_min", self.y_min)
        require_finite("obstacle.y_max", self.y_max)
        if not (self.y_max > self.y_min):
            raise ParameterError("obstacle.y_max must be > obstacle.y_min")
        # on the 2 m floor patch around the robot, at most a knee high
        require_in_range("obstacle.x", self.x, -10.0, 10.0, "m")
        require_in_range("obstacle.height", self.height, 0.0, 0.3, "m")
        require_in_range("obstacle.length", self.length, 0.0, 10.0, "m")
        require_in_range("obstacle.y_min", self.y_min, -10.0, 10.0, "m")
        require_in_range("obstacle.y_max", self.y_max, -10.0, 10.0, "m")


@dataclass(frozen=True)
class PushParams:
    """A scheduled impulse push on the torso (time < 0: none)."""

    time: float = -1.0  # [s] simulation time of the push
    impulse: float = 2.0  # [N·s]
    direction: tuple[float, ...] = (-1.0, 0.0, 0.0)  # world direction (normalised)
    point: tuple[float, ...] = (0.0, 0.0, 0.0)  # torso-frame point of application [m]

    def __post_init__(self) -> None:
        require_finite("push.time", self.time)
        require_nonnegative("push.impulse", self.impulse)
        if len(self.direction) != 3 or len(self.point) != 3:
            raise ParameterError("push.direction and push.point must have 3 entries")
        require_finite("push.direction", self.direction)
        require_finite("push.point", self.point)
        if not (math.hypot(*self.direction) > 1e-9):
            raise ParameterError("push.direction must be a non-zero vector")
        require_in_range("push.impulse", self.impulse, 0.0, MAX_PUSH_IMPULSE, "N s")
        for v in self.point:
            require_in_range("push.point", v, -1.0, 1.0, "m")


@dataclass(frozen=True)
class SimParams:
    """Everything the world needs; units SI."""

    dt: float = 0.01  # control period [s] (100 Hz)
    substeps: int = 4  # physics sub-steps per control period (>= 240 Hz)
    gravity: float = 9.81  # [m/s²]
    seed: int = 0
    com_height: float = 0.26  # initial pose: CoM above the ground [m] (controller's c_z)
    settle_time: float = 0.5  # physics run at reset, before t = 0, holding the pose [s]
    left_sole_extra: float = 0.0  # §6.4 model error: simulated left sole thicker by [m]
    right_sole_extra: float = 0.0  # the same model error under the right sole [m]
    init_offset_xy: float = 0.0  # random initial offset, uniform in ±[m] (x and y)
    init_offset_yaw: float = 0.0  # random initial yaw, uniform in ±[rad]
    fall_tilt: float = 0.8  # torso tilt beyond which the robot has fallen [rad]
    fall_height: float = 0.2  # torso height below which the robot has fallen [m]
    # the two soles collide with each other, as on the Nao (no other self-collision); off: they
    # pass through each other
    foot_collision: bool = True
    actuator: ActuatorParams = field(default_factory=ActuatorParams)
    imu: ImuParams = field(default_factory=ImuParams)
    contact: ContactParams = field(default_factory=ContactParams)
    obstacle: ObstacleParams = field(default_factory=ObstacleParams)
    push: PushParams = field(default_factory=PushParams)

    def __post_init__(self) -> None:
        require_positive("dt", self.dt)
        require_int_at_least("substeps", self.substeps, 1)
        if not (self.dt / self.substeps <= 1.0 / 240.0 + 1e-12):
            raise ParameterError(
                "dt/substeps must be <= 1/240 s (physics >= 240 Hz), "
                f"got {self.dt}/{self.substeps}"
            )
        require_positive("gravity", self.gravity)
        require_int_at_least("seed", self.seed, 0)
        if not (0.15 <= self.com_height <= 0.32):
            raise ParameterError(f"com_height must be in [0.15, 0.32] m, got {self.com_height!r}")
        require_nonnegative("settle_time", self.settle_time)
        require_nonnegative("left_sole_extra", self.left_sole_extra)
        require_nonnegative("right_sole_extra", self.right_sole_extra)
        require_nonnegative("init_offset_xy", self.init_offset_xy)
        require_nonnegative("init_offset_yaw", self.init_offset_yaw)
        require_positive("fall_tilt", self.fall_tilt)
        require_positive("fall_height", self.fall_height)
        # physical ranges (a reset must not hang the bridge nor break the physics): from the
        # Moon to twice the Earth's gravity; settling a few seconds; seeds of numpy's PCG64
        require_in_range("dt", self.dt, 1e-4, 0.1, "s")
        require_in_range("substeps", self.substeps, 1, 100)
        require_in_range("gravity", self.gravity, 1.0, 20.0, "m/s^2")
        require_in_range("seed", self.seed, 0, 2**32 - 1)
        require_in_range("settle_time", self.settle_time, 0.0, MAX_SETTLE_TIME, "s")
        require_in_range("left_sole_extra", self.left_sole_extra, 0.0, 0.05, "m")
        require_in_range("init_offset_xy", self.init_offset_xy, 0.0, 0.5, "m")
        require_in_range("init_offset_yaw", self.init_offset_yaw, 0.0, math.pi, "rad")
        require_in_range("fall_tilt", self.fall_tilt, 0.0, math.pi / 2, "rad")
        require_in_range("fall_height", self.fall_height, 0.0, 0.3, "m")

    @property
    def physics_dt(self) -> float:
        return self.dt / self.substeps


_SUBSECTIONS = {
    "actuator": ActuatorParams,
    "imu": ImuParams,
    "contact": ContactParams,
    "obstacle": ObstacleParams,
    "push": PushParams,
}


def sim_params_from_mapping(values: dict[str, Any], source: str = "parameters") -> SimParams:
    """Build :class:`SimParams` from flat ROS-style keys (``actuator.position_gain`` ...)."""
    subs = {
        name: from_mapping(cls, values, source=source, prefix=name + ".")
        for name, cls in _SUBSECTIONS.items()
    }
    top = {k: v for k, v in values.items() if "." not in k}
    base = from_mapping(SimParams, top, source=source)
    return dataclasses.replace(base, **subs)


def sim_param_keys() -> tuple[str, ...]:
    """Every flat key of :class:`SimParams` (``dt``, ``actuator.position_gain``, ...)."""
    keys = [f.name for f in dataclasses.fields(SimParams) if f.name not in _SUBSECTIONS]
    for name, cls in _SUBSECTIONS.items():
        keys += [f"{name}.{f.name}" for f in dataclasses.fields(cls)]
    return tuple(keys)


def load_sim_params(path: str | Path | None = None, node: str = "sim_bridge") -> SimParams:
    """Load ``config/sim.yaml`` (or ``path``), section ``node`` merged with ``/**``.

    Unknown keys of the ``node`` section (typos) raise, naming the key.
    """
    path = Path(path) if path is not None else config_path("sim.yaml")
    own = load_file(path).get(node, {})
    known = set(sim_param_keys()) | set(NODE_KEYS)
    unknown = sorted(k for k in own if k not in known)
    if unknown:
        raise ParameterError(f"{path}: unknown parameter(s) {unknown} in section {node!r}")
    return sim_params_from_mapping(load_section(path, node), source=str(path))
