"""``sim_bridge``: the simulated Nao as a ROS 2 node (message conversion and scheduling only).

Lockstep (default, docs/contracts.md): the bridge publishes ``/clock`` and the sensors of tick k
(stamp t_k) and advances physics by one control period only when the ``/joint_commands``
message stamped t_k arrives — inside the command callback, never a blocking wait, so it also
runs with every node in one SingleThreadedExecutor. A wall-clock watchdog re-publishes tick k
after ``timeout`` seconds (counted; with ``step_on_timeout`` it steps with the last command
instead). Real time: a wall timer polling at 4x the tick rate steps once whenever sim time is
behind wall time (more than ``max_lag`` ticks behind: skip ahead, counted ``lag_skips``) and
applies the newest command; ``overruns`` counts missed deadlines: steps from tick k to k+1
taken before the command stamped t_k had arrived.

Actuation delay (``actuator.delay_cycles`` d, the Nao's DCM: the joint angles computed from
the sensors of cycle k are the servo targets during cycle k+1, dissertation Ch. 1): in
lockstep the world queues d commands. In real time with d >= 1 the bridge is *pipelined*: at
wall time t_{k+1} it publishes tick k+1 — simulated during the period before — and then at
once simulates k+1 -> k+2 with the newest command (the world queues d - 1 more). The plant is
the lockstep plant with the same d, but physics no longer eats into the walk's 10 ms: the
deadline for the command stamped t_k is the publication of tick k+1, a full period later.

Late commands (sim_bridge.late, docs/operations.md): a tick stepped without its command (real
time: a missed deadline; lockstep: ``step_on_timeout`` or the injected fault) gets the late
policy's targets — the last two commands' trajectory extrapolated for at most
``late_extrapolate_ticks``, then held (``late_policy: hold``: held at once); a command that
comes after its deadline is a point of that trajectory, not applied (``hold``: applied).
The fault ``fault_delay_fraction`` holds the commands of seeded ticks back past their
deadlines: in lockstep the bridge then steps at once with the policy (deterministic), in real
time it delivers them after the step they missed.

Latency (both modes): per tick, the wall time from the first publication of tick k's sensors
to the arrival of the ``/joint_commands`` stamped t_k (every sample of the run from
``latency_skip`` wall seconds after the first command on — before, the nodes are still
matching their endpoints —, up to :data:`LATENCY_SAMPLES`); median, p99 and n in
``/sim/diagnostics`` (``latency_median_ms``,
``latency_p99_ms``, ``latency_n``), realtime also the achieved ``rate_hz``.

Before tick 0 the bridge waits (``wait_for_subscribers``) until ``/joint_states`` or
``/clock`` has a subscriber or ``/joint_commands`` a publisher; the watchdog's re-publish
covers the rest.
"""

from __future__ import annotations

import dataclasses
import json
import math
import struct
import time
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import PointStamped, WrenchStamped
from nav_msgs.msg import Odometry
from rcl_interfaces.msg import ParameterDescriptor, SetParametersResult
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import Imu, JointState
from std_msgs.msg import Header, String

from sim_bridge.backend import Observation, World
from sim_bridge.late import LATE_POLICIES, DelayInjector, LateCommandPolicy
from sim_bridge.params import (
    MAX_PUSH_IMPULSE,
    ObstacleParams,
    SimParams,
    sim_param_keys,
    sim_params_from_mapping,
)
from sim_bridge.recorder import GifRecorder
from sim_bridge.world import NaoWorld
from walk_control import trace
from walk_control.core.params import ParameterError
from walk_control.core.robot_model import FSR_FRAMES, IMU_FRAME, SOLE_FRAMES, TORSO_FRAME
from walk_control.core.rotations import quaternion_matrix
from walk_control.core.walking_pose import initial_walking_pose
from walk_control.nodes.common import (
    LATCHED_QOS,
    LOCKSTEP_QOS,
    RELIABLE_QOS,
    RateLimitedLogger,
    run_node,
)
from walk_control.nodes.lean import LeanNode
from walk_control.nodes.wire.cdr import JointStateWriter, clock_cdr
from walk_control.nodes.wire.decode import joint_state_from_cdr
from walk_control.nodes.wire.epoch import EPOCH_TOPIC, SimEpoch, epoch_msg
from walk_control.nodes.wire.ranges import MAX_JOINT_ANGLE
from walk_control.nodes.wire.sensors import imu_cdr
from walk_control.nodes.wire.stamps import ns_to_time, stamp_to_ns

MODES = ("lockstep", "realtime")
#: bridge parameters a running bridge applies (validated by :class:`BridgeParams`); every
#: other parameter (mode, dt, physics, recording) is read-only: it is used once at start-up
RUNTIME_PARAMS = ("timeout", "step_on_timeout", "max_lag", "latency_skip", "command_hold_timeout")
#: a /sim/* JSON payload longer than this is rejected before it is parsed
MAX_JSON_CHARS = 4096
#: /sim/reset keys that cannot change in a running graph (the walk nodes' period)
RESET_FIXED_KEYS = ("dt",)
_FSR_RAW_CDR = JointStateWriter("sole", FSR_FRAMES)
LATENCY_SAMPLES = 1_000_000  # kept for the whole-run statistics (8 MB at most)
MAX_SCHEDULED_PUSHES = 100  # /sim/push stamped ahead of the simulation, waiting


@dataclasses.dataclass(frozen=True)
class BridgeParams:
    """Node-level parameters (the world's are :class:`SimParams`)."""

    mode: str = "lockstep"
    timeout: float = 0.5  # [s wall] lockstep: re-publish tick k after this long
    step_on_timeout: bool = False
    wait_for_subscribers: bool = True
    diagnostics_period: float = 1.0  # [s wall]
    max_lag: int = 50  # realtime: ticks behind wall time before skipping ahead (lag_skips)
    latency_skip: float = 1.0  # [s wall] latency not sampled this long after the first command
    # realtime: no /joint_commands this long [s wall] -> the bridge commands the walking pose
    # (feet side by side under the hips, CoM at c_z: the pose the robot spawns in) and says so
    command_hold_timeout: float = 0.5
    # a tick whose command missed its deadline (sim_bridge.late, docs/operations.md):
    # extrapolate the last commands' trajectory for at most late_extrapolate_ticks, then hold
    late_policy: str = "extrapolate"
    late_extrapolate_ticks: int = 5
    # fault injection (off at 0): a tick chosen with this probability starts a delay of
    # fault_delay_ticks ticks whose commands arrive after their deadlines (seeded, per tick)
    fault_delay_fraction: float = 0.0
    fault_delay_ticks: int = 1
    fault_seed: int = 0
    record_gif: str = ""
    record_every: int = 5
    record_width: int = 320
    record_height: int = 240

    def __post_init__(self) -> None:
        if self.mode not in MODES:
            raise ParameterError(f"mode must be one of {MODES}, got {self.mode!r}")
        if not (self.timeout > 0 and math.isfinite(self.timeout)):
            raise ParameterError(f"timeout must be a finite number > 0, got {self.timeout!r}")
        if not (self.diagnostics_period > 0):
            raise ParameterError("diagnostics_period must be > 0")
        if not (0.0 <= self.latency_skip < 3600.0):
            raise ParameterError(f"latency_skip must be in [0, 3600) s, got {self.latency_skip!r}")
        if self.max_lag < 1 or self.record_every < 1:
            raise ParameterError("max_lag and record_every must be >= 1")
        if not (0.0 < self.timeout <= 60.0):
            raise ParameterError(f"timeout must be in (0, 60] s, got {self.timeout!r}")
        if not (0.0 < self.diagnostics_period <= 3600.0):
            raise ParameterError("diagnostics_period must be in (0, 3600] s")
        if not (0.02 <= self.command_hold_timeout <= 60.0):
            raise ParameterError(
                f"command_hold_timeout must be in [0.02, 60] s, got {self.command_hold_timeout!r}"
            )
        if self.max_lag > 100_000 or self.record_every > 100_000:
            raise ParameterError("max_lag and record_every must be <= 100000")
        if self.late_policy not in LATE_POLICIES:
            raise ParameterError(
                f"late_policy must be one of {LATE_POLICIES}, got {self.late_policy!r}"
            )
        if not (
            isinstance(self.late_extrapolate_ticks, int) and 0 <= self.late_extrapolate_ticks <= 50
        ):
            raise ParameterError(
                "late_extrapolate_ticks must be an integer in [0, 50], "
                f"got {self.late_extrapolate_ticks!r}"
            )
        if not (0.0 <= self.fault_delay_fraction <= 1.0):
            raise ParameterError(
                f"fault_delay_fraction must be in [0, 1], got {self.fault_delay_fraction!r}"
            )
        if not (isinstance(self.fault_delay_ticks, int) and 1 <= self.fault_delay_ticks <= 100):
            raise ParameterError(
                f"fault_delay_ticks must be an integer in [1, 100], got {self.fault_delay_ticks!r}"
            )
        if not (isinstance(self.fault_seed, int) and 0 <= self.fault_seed < 2**32):
            raise ParameterError(
                f"fault_seed must be an integer in [0, 2^32), got {self.fault_seed!r}"
            )
        if not (16 <= self.record_width <= 4096 and 16 <= self.record_height <= 4096):
            raise ParameterError("record_width and record_height must be in [16, 4096]")


def _flat_defaults(obj: Any, prefix: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {}
    for f in dataclasses.fields(obj):
        value = getattr(obj, f.name)
        if dataclasses.is_dataclass(value):
            out.update(_flat_defaults(value, prefix + f.name + "."))
        elif isinstance(value, tuple):
            out[prefix + f.name] = [float(v) for v in value]
        else:
            out[prefix + f.name] = value
    return out


class SimBridgeNode(LeanNode):
    """Publishes the simulated Nao's sensors, applies ``/joint_commands`` (see module doc)."""

    def __init__(
        self,
        world_factory: Callable[[SimParams], World] | None = None,
        node_name: str = "sim_bridge",
        **kwargs: Any,
    ) -> None:
        super().__init__(node_name, **kwargs)
        values: dict[str, Any] = {}
        defaults = {**_flat_defaults(SimParams()), **_flat_defaults(BridgeParams())}
        for name, default in defaults.items():
            ro = name not in RUNTIME_PARAMS
            desc = ParameterDescriptor(
                description=f"see config/sim.yaml ({name})"
                + (" — read-only: used once at start-up" if ro else ""),
                read_only=ro,
            )
            values[name] = self.declare_parameter(name, default, desc).value
        self.sim_params = sim_params_from_mapping(values, source="sim_bridge parameters")
        self.bridge = BridgeParams(
            **{f.name: values[f.name] for f in dataclasses.fields(BridgeParams)}
        )
        self._pending_bridge: BridgeParams | None = None
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.add_post_set_parameters_callback(self._post_set_parameters)
        factory = world_factory or NaoWorld
        # realtime with an actuation delay: physics runs one period ahead (see _realtime_tick),
        # which is itself one cycle of the delay; the world queues the rest
        delay = self.sim_params.actuator.delay_cycles
        self.pipelined = self.bridge.mode == "realtime" and delay >= 1
        world_params = self.sim_params
        if self.pipelined:
            world_params = dataclasses.replace(
                world_params,
                actuator=dataclasses.replace(world_params.actuator, delay_cycles=delay - 1),
            )
        self.world: World = factory(world_params)
        self.log = RateLimitedLogger(self.get_logger(), period=1.0)
        self.dt_ns = round(self.sim_params.dt * 1e9)
        # publishers (docs/interfaces.md: sensor topics RELIABLE depth 10)
        self.pub_clock = self.create_publisher(Clock, "/clock", LOCKSTEP_QOS)
        self.pub_joints = self.create_publisher(JointState, "/joint_states", LOCKSTEP_QOS)
        self.pub_imu = self.create_publisher(Imu, "/imu", LOCKSTEP_QOS)
        self.pub_fsr = [
            self.create_publisher(WrenchStamped, f"/fsr/{s}", LOCKSTEP_QOS)
            for s in ("left", "right")
        ]
        self.pub_fsr_raw = self.create_publisher(JointState, "/fsr/raw", LOCKSTEP_QOS)
        self.pub_odom = self.create_publisher(Odometry, "/sim/ground_truth/odom", LOCKSTEP_QOS)
        self.pub_com = self.create_publisher(PointStamped, "/sim/ground_truth/com", LOCKSTEP_QOS)
        self.pub_fall = self.create_publisher(Header, "/sim/fall", LATCHED_QOS)
        self.pub_epoch = self.create_publisher(Header, EPOCH_TOPIC, LATCHED_QOS)
        self.pub_diag = self.create_publisher(DiagnosticArray, "/sim/diagnostics", RELIABLE_QOS)
        # subscriptions
        # the commands as CDR bytes, read without rclpy's message objects (a 26-joint
        # JointState: ~20-55 µs instead of ~90-120 µs per tick, walk_control.nodes.wire.decode)
        self.create_subscription(
            JointState, "/joint_commands", self._on_command_cdr, LOCKSTEP_QOS, raw=True
        )
        self.create_subscription(WrenchStamped, "/sim/push", self._on_push, RELIABLE_QOS)
        self.create_subscription(String, "/sim/obstacle", self._on_obstacle, RELIABLE_QOS)
        self.create_subscription(String, "/sim/reset", self._on_reset, RELIABLE_QOS)
        self.counts: dict[str, int] = {
            "ticks": 0,
            "stale_commands": 0,
            "future_commands": 0,
            "timeouts": 0,
            "timeout_steps": 0,
            "overruns": 0,
            "lag_skips": 0,
            "bad_disturbances": 0,
            "pushes": 0,
            "obstacles": 0,
            "resets": 0,
            "bad_resets": 0,
            "command_losses": 0,
            "late_commands": 0,
            "late_extrapolated": 0,
            "late_held": 0,
            "injected_late": 0,
            "rejected_commands": 0,
            "callback_errors": 0,
            "param_refusals": 0,
        }
        self.recorder: GifRecorder | None = None
        if self.bridge.record_gif:
            self.recorder = GifRecorder(
                self.bridge.record_gif,
                self.bridge.record_every,
                self.bridge.record_width,
                self.bridge.record_height,
                self.sim_params.dt,
            )
        b = self.bridge
        self.late = LateCommandPolicy(b.late_policy, b.late_extrapolate_ticks)
        self.injector = DelayInjector(b.fault_delay_fraction, b.fault_delay_ticks, b.fault_seed)
        self._lat = np.empty(4096)  # latency samples [s] of the whole run (across resets)
        self._lat_n = 0
        self._reset_world(self.sim_params.seed)
        if self.bridge.mode == "lockstep":
            self.create_timer(min(0.02, self.bridge.timeout / 2), self._watchdog)
        else:
            # poll at 4x the tick rate and step at most once per call, so that catching up
            # after a stall never publishes a burst (other callbacks run in between)
            self.create_timer(self.sim_params.dt / 4, self._realtime_tick)
        self.create_timer(self.bridge.diagnostics_period, self._publish_diagnostics)
        self.get_logger().info(
            f"sim_bridge: mode={self.bridge.mode}, mass={self._mass():.3f} kg, "
            f"dt={self.sim_params.dt} s x {self.sim_params.substeps} sub-steps"
        )

    # ------------------------------------------------------------------ state
    def _mass(self) -> float:
        try:
            return float(self.world.total_mass)
        except Exception:  # pragma: no cover
            return math.nan

    def _reset_world(self, seed: int) -> None:
        self.obs: Observation = self.world.reset(seed)
        self.started = False
        self._fall_published = False
        # a new run: its id (wall µs, unique also across bridge restarts) on /sim/epoch
        self.epoch = SimEpoch(
            time.time_ns() // 1000, False, self.obs.tick * self.dt_ns, self.bridge.mode
        )
        self.pub_epoch.publish(epoch_msg(self.epoch))
        self._last_cmd_wall: float | None = None  # realtime: wall time of the newest command
        self._holding = False  # realtime: the bridge holds the walking pose (commands lost)
        self._published_at = time.monotonic()
        self._rt_start: float | None = None
        self._rt_t0: float | None = None  # realtime: wall time of tick 0 (for rate_hz)
        self._rt_steps = 0
        self._sent: dict[int, float] = {}  # stamp -> perf_counter of its first publication
        self._joints_cdr: JointStateWriter | None = None
        self._next_obs: Observation | None = None  # pipelined realtime: tick k+1, not yet out
        self._cmd_ns = -1  # newest /joint_commands stamp received (time restarts at a reset)
        self._pushes: list[tuple[int, float, np.ndarray, np.ndarray]] = []  # stamped, pending
        self._first_cmd: float | None = None  # wall time of the first command since the reset
        self.late.reset()
        # injected fault: commands held back, (release tick, stamp, message) in arrival order
        self._delayed: list[tuple[int, int, JointState]] = []

    @property
    def tick_ns(self) -> int:
        return self.obs.tick * self.dt_ns

    def counters(self) -> dict[str, int]:
        """Bridge counters plus the command filter's (unknown, non_finite, clamped, ...)."""
        out = dict(self.counts)
        out.update(
            {f"cmd_{k}": v for k, v in self.world.command_filter.counters.as_dict().items()}
        )
        return out

    def _ready(self) -> bool:
        if not self.bridge.wait_for_subscribers:
            return True
        return (
            self.pub_joints.get_subscription_count() > 0
            or self.pub_clock.get_subscription_count() > 0
            or self.count_publishers("/joint_commands") > 0
        )

    # ------------------------------------------------------------------ publishing
    def _publish_tick(self) -> None:
        obs = self.obs
        ns = self.tick_ns
        trace.mark("sim_bridge.publish", ns)
        stamp = ns_to_time(ns)
        # CDR bytes written directly: rclpy's message conversion cost ~0.2 ms per message
        self.pub_clock.publish(clock_cdr(ns))
        names = tuple(obs.joint_names)
        if self._joints_cdr is None or self._joints_cdr.names != names:
            self._joints_cdr = JointStateWriter(TORSO_FRAME, names)
        self.pub_joints.publish(
            self._joints_cdr(ns, obs.q.tolist(), obs.dq.tolist(), obs.tau.tolist())
        )
        self.pub_imu.publish(
            imu_cdr(
                ns,
                IMU_FRAME,
                obs.imu_orientation.tolist(),
                obs.gyro.tolist(),
                obs.acc.tolist(),
            )
        )
        for k, side in enumerate(("left", "right")):
            if not self.pub_fsr[k].get_subscription_count():  # monitors only: skip if unread
                continue
            w = WrenchStamped(header=Header(stamp=stamp, frame_id=SOLE_FRAMES[side]))
            f = float(obs.fsr_total[k])
            w.wrench.force.z = f
            w.wrench.torque.x = f * float(obs.fsr_cop[k, 1])  # CoP = (−τy/Fz, τx/Fz)
            w.wrench.torque.y = -f * float(obs.fsr_cop[k, 0])
            self.pub_fsr[k].publish(w)
        self.pub_fsr_raw.publish(_FSR_RAW_CDR(ns, effort=obs.fsr.tolist()))
        # the chain's inputs are out: its latency starts here (the monitors below are not on
        # it; marked after them, a fast controller's input came "before" the sensors were sent)
        if ns not in self._sent:
            self._sent[ns] = time.perf_counter()
            trace.mark("sim_bridge.sent", ns)
            if len(self._sent) > 200:  # 2 s of ticks: older commands are not measured
                del self._sent[next(iter(self._sent))]
        t = obs.truth
        if self.pub_odom.get_subscription_count():
            self._publish_truth(stamp, t)
        if self.pub_com.get_subscription_count():
            com = PointStamped(header=Header(stamp=stamp, frame_id="world"))
            com.point.x, com.point.y, com.point.z = (float(v) for v in t.com)
            self.pub_com.publish(com)
        if t.fallen and not self._fall_published:
            self._fall_published = True
            fall_ns = round(t.fall_time * 1e9)
            self.pub_fall.publish(Header(stamp=ns_to_time(fall_ns), frame_id="fallen"))
            self.epoch = dataclasses.replace(self.epoch, fallen=True)
            self.pub_epoch.publish(epoch_msg(self.epoch))
            self.get_logger().warning(f"robot fell at t = {t.fall_time:.2f} s")
        self._published_at = time.monotonic()
        if self.recorder is not None:
            self.recorder.maybe_capture(self.world, obs.tick)

    def _publish_truth(self, stamp: Time, t: Any) -> None:
        """``/sim/ground_truth/odom`` (built only when someone subscribes)."""
        odom = Odometry(header=Header(stamp=stamp, frame_id="world"), child_frame_id=TORSO_FRAME)
        pp = odom.pose.pose
        pp.position.x, pp.position.y, pp.position.z = (float(v) for v in t.torso_position)
        qo = t.torso_orientation
        pp.orientation.x, pp.orientation.y, pp.orientation.z, pp.orientation.w = (
            float(v) for v in qo
        )
        R = quaternion_matrix(np.asarray(qo))
        v_body = R.T @ t.torso_linear_velocity  # nav_msgs: twist in child_frame_id
        w_body = R.T @ t.torso_angular_velocity
        tw = odom.twist.twist
        tw.linear.x, tw.linear.y, tw.linear.z = (float(v) for v in v_body)
        tw.angular.x, tw.angular.y, tw.angular.z = (float(v) for v in w_body)
        self.pub_odom.publish(odom)

    def _publish_diagnostics(self) -> None:
        status = DiagnosticStatus(
            level=DiagnosticStatus.OK,
            name="sim_bridge",
            message=self.bridge.mode,
            hardware_id="pybullet",
        )
        status.values = [KeyValue(key=k, value=str(v)) for k, v in self.counters().items()]
        status.values.append(KeyValue(key="time", value=f"{self.obs.time:.3f}"))
        for k, v in self.latency_stats().items():
            status.values.append(
                KeyValue(key=k, value=f"{v:.4f}" if isinstance(v, float) else str(v))
            )
        msg = DiagnosticArray(header=Header(stamp=ns_to_time(self.tick_ns)), status=[status])
        self.pub_diag.publish(msg)

    # ------------------------------------------------------------------ stepping
    def _world_step(self, targets: dict[str, float] | None) -> Observation:
        """One physics period; pushes stamped at or before its start are applied in it."""
        now_ns = round(float(getattr(self.world, "time", self.obs.time)) * 1e9)
        while self._pushes and self._pushes[0][0] <= now_ns + 1000:
            _, J, direction, point = self._pushes.pop(0)
            self.world.apply_push(J, direction, point)
        return self.world.step(targets)

    def _step(self, targets: dict[str, float] | None) -> None:
        self.obs = self._world_step(targets)
        self.counts["ticks"] += 1
        self._publish_tick()
        self._deliver_delayed()

    def _targets(self, msg: JointState) -> dict[str, float] | None:
        names: Sequence[str] = list(msg.name)
        positions = list(msg.position)
        if not names or len(names) != len(positions):  # an empty one commands nothing: a
            # forged empty one with the tick's stamp stepped the walk's tick
            self.world.command_filter.counters.malformed += 1
            self.log.warning(
                "malformed", f"command rejected: {len(names)} names, {len(positions)} positions"
            )
            return None
        return dict(zip(names, positions, strict=True))

    def _apply_targets(self, targets: dict[str, float]) -> None:
        for key, text in self.world.set_targets(targets):
            self.log.warning(key, text)

    # ------------------------------------------------------------------ latency
    def _record_latency(self, ns: int) -> None:
        """First command stamped t_k: wall time since tick k's sensors went out."""
        if ns <= self._cmd_ns:
            return
        self._cmd_ns = ns
        now = time.perf_counter()
        if self._first_cmd is None:
            self._first_cmd = now
        sent = self._sent.get(ns)
        if sent is None or self._lat_n >= LATENCY_SAMPLES:
            return
        if now - self._first_cmd < self.bridge.latency_skip:  # start-up: nodes still matching
            return
        if self._lat_n == len(self._lat):
            self._lat = np.concatenate([self._lat, np.empty(len(self._lat))])
        self._lat[self._lat_n] = now - sent
        self._lat_n += 1

    def latency_samples(self) -> np.ndarray:
        """Every latency sample of the run [s] (a copy)."""
        return self._lat[: self._lat_n].copy()

    def latency_stats(self) -> dict[str, float | int]:
        """``latency_{median,p99}_ms``, ``latency_n`` over the whole run; realtime:
        ``rate_hz`` (ticks per wall second since tick 0)."""
        v = self._lat[: self._lat_n] * 1e3
        out: dict[str, float | int] = {
            "latency_median_ms": float(np.median(v)) if len(v) else math.nan,
            "latency_p99_ms": float(np.percentile(v, 99)) if len(v) else math.nan,
            "latency_n": len(v),
        }
        if self._rt_t0 is not None:
            span = time.monotonic() - self._rt_t0
            out["rate_hz"] = self._rt_steps / span if span > 0 else math.nan
        return out

    def _on_command_cdr(self, data: bytes) -> None:
        try:
            msg = joint_state_from_cdr(data)
        except (ValueError, TypeError, IndexError, struct.error) as exc:  # malformed bytes
            self.world.command_filter.counters.malformed += 1
            self.log.warning("malformed", f"command rejected: {exc}")
            return
        self._on_command(msg)

    def _on_command(self, msg: Any) -> None:
        """A ``/joint_commands`` message (``JointState`` or its CDR view)."""
        ns = stamp_to_ns(msg.header.stamp)
        trace.mark("sim_bridge.cmd", ns)
        if self.started and ns >= 0 and ns % self.dt_ns == 0:
            release = self.injector.release_tick(ns // self.dt_ns)
            lockstep = self.bridge.mode == "lockstep"
            if lockstep and release is not None and self._command_problem(self._targets(msg)):
                release = None  # a malformed one: rejected as usual, it steps nothing
            if release is not None and release > self.obs.tick:
                # the injected fault: this command reaches the bridge only after its deadline
                self.counts["injected_late"] += 1
                self._delayed.append((release, ns, msg))
                if lockstep and ns == self.tick_ns:
                    self._step_late()  # the deadline of tick k passes without its command
                return
        self._receive(ns, msg)

    def _receive(self, ns: int, msg: JointState) -> None:
        """A ``/joint_commands`` message reaches the bridge (on time or late)."""
        targets = self._targets(msg)
        self._record_latency(ns)
        if self.bridge.mode == "realtime":
            if ns < 0 or (self.started and ns > self.tick_ns + 2 * self.dt_ns):
                self.counts["future_commands" if ns > 0 else "stale_commands"] += 1
                return
            if targets is None:  # malformed or empty: commands nothing, not a sign of life
                return
            self._last_cmd_wall = time.monotonic()
            if self._holding:
                self._holding = False
                self.get_logger().info("joint commands back: the walk drives the robot again")
            if self.started and ns < self.tick_ns:  # its deadline has passed
                self._late_arrival(ns, targets)
            else:
                self.late.known(ns // self.dt_ns, targets)
                self._apply_targets(targets)
            return
        if not self.started:
            return
        if ns < self.tick_ns:
            if targets and self._command_problem(targets) == "":
                self._late_arrival(ns, targets)
            else:
                self.counts["stale_commands"] += 1
            return
        if ns > self.tick_ns:
            self.counts["future_commands"] += 1
            self.log.warning("future", f"command stamped {ns} ns ahead of tick {self.tick_ns}")
            return
        problem = self._command_problem(targets)
        if problem:  # not stepped on: tick k waits for a usable one (watchdog: re-publish)
            self.counts["rejected_commands"] += 1
            self.log.warning("rejected", f"command for tick {self.obs.tick} rejected: {problem}")
            return
        self.late.known(self.obs.tick, targets)
        self._apply_targets(targets)
        self._step(None)

    def _late_arrival(self, ns: int, targets: dict[str, float]) -> None:
        """A walk command after its tick's deadline: a point of the trajectory the late
        policy continues (``extrapolate``), or the joints' new target (``hold``: a servo
        takes whatever comes), unless a newer one is in."""
        tick = ns // self.dt_ns
        newest = self.late.newest_tick
        if newest is not None and tick <= newest:  # e.g. a re-sent one: nothing new
            self.counts["stale_commands"] += 1
            return
        self.counts["late_commands"] += 1
        self.late.known(tick, targets)
        if self.bridge.late_policy == "hold":
            self._apply_targets(targets)

    def _apply_late_policy(self) -> None:
        """Tick k is stepped without its command: the late policy's targets for it."""
        q = self.late.target(self.obs.tick)
        if q is None:
            self.counts["late_held"] += 1
        else:
            self.counts["late_extrapolated"] += 1
            self._apply_targets(q)

    def _step_late(self) -> None:
        """Lockstep, injected fault: step tick k with the late policy, not its command."""
        self._apply_late_policy()
        self._step(None)

    def _deliver_delayed(self) -> None:
        """Injected fault: the held-back commands whose release tick has come arrive now."""
        if not self._delayed:
            return
        due = [d for d in self._delayed if d[0] <= self.obs.tick]
        self._delayed = [d for d in self._delayed if d[0] > self.obs.tick]
        for _, ns, msg in due:
            self._receive(ns, msg)

    def _command_problem(self, targets: dict[str, float] | None) -> str:
        """Lockstep steps only on a command whose every entry is a known joint with a value
        within ±2π (beyond the limits but physical: clamped): a malformed one with the
        current stamp must neither drive the robot nor advance it (one with a single 1e308
        among zeros, clamped and applied, toppled it)."""
        if targets is None:
            return "no joint names, or names and positions differ in length"
        limits = self.world.command_filter.limits
        for name, value in targets.items():
            if name not in limits:
                self.world.command_filter.counters.unknown += 1
                return f"unknown joint {name[:40]!r}"
            if not abs(value) <= MAX_JOINT_ANGLE:  # NaN fails too
                self.world.command_filter.counters.non_finite += 1
                return f"target {value!r} for {name} non-finite or beyond ±2π rad"
        return ""

    def _watchdog(self) -> None:
        if not self.started:
            if self._ready():
                self.started = True
                self._publish_tick()
            return
        if time.monotonic() - self._published_at < self.bridge.timeout:
            return
        if self.bridge.step_on_timeout:
            self.counts["timeout_steps"] += 1
            self._apply_late_policy()  # tick k without its command
            self._step(None)
        else:
            self.counts["timeouts"] += 1
            self.log.warning(
                "timeout",
                f"no /joint_commands for tick {self.obs.tick} within {self.bridge.timeout} s "
                f"({self._command_publishers()}): re-publishing",
            )
            self._publish_tick()

    def _command_publishers(self) -> str:
        names = sorted(
            {i.node_name for i in self.get_publishers_info_by_topic("/joint_commands")}
            - {self.get_name()}
        )
        return f"publishers: {', '.join(names)}" if names else "no publisher"

    def _hold_if_commands_lost(self, now: float) -> None:
        """Real time: no command for ``command_hold_timeout`` → command the walking pose."""
        last = self._last_cmd_wall
        if self._holding or last is None or now - last <= self.bridge.command_hold_timeout:
            return
        self._holding = True
        self.counts["command_losses"] += 1
        self._apply_targets(initial_walking_pose(self.sim_params.com_height))
        self.get_logger().warning(
            f"no /joint_commands for {now - last:.2f} s wall at t = {self.obs.time:.2f} s "
            f"({self._command_publishers()}): holding the walking pose"
        )

    def _realtime_tick(self) -> None:
        now = time.monotonic()
        if self._rt_start is None:
            if not self._ready():
                return
            self.started = True
            self._rt_start = self._rt_t0 = now
            self._publish_tick()
            if self.pipelined:
                self._next_obs = self._world_step(None)
            return
        self._hold_if_commands_lost(now)
        due = int((now - self._rt_start) / self.sim_params.dt) - self._rt_steps
        if due > self.bridge.max_lag:
            self.counts["lag_skips"] += 1
            self._rt_start += (due - 1) * self.sim_params.dt  # give up the lost time
            due = 1
        if due >= 1:
            if self._cmd_ns < self.tick_ns:  # tick k's command is not here: deadline missed
                self.counts["overruns"] += 1
                self._apply_late_policy()
            self._rt_steps += 1
            if self._next_obs is None:
                self._step(None)
                return
            # pipelined: tick k+1 was simulated during the last period; it goes out now, and
            # the period k+1 -> k+2 is simulated at once with the newest command (tick k's
            # if on time), so physics runs while the walk nodes compute, not in their budget
            self.obs = self._next_obs
            self.counts["ticks"] += 1
            self._publish_tick()
            self._next_obs = self._world_step(None)
            self._deliver_delayed()

    # ------------------------------------------------------------------ parameters
    def _on_set_parameters(self, params: list[Any]) -> SetParametersResult:
        """Run-time changes: :data:`RUNTIME_PARAMS` only (the rest is read-only), validated
        by :class:`BridgeParams` as at start-up; refused with the reason."""
        ours = {p.name: p.value for p in params if p.name in RUNTIME_PARAMS}
        if not ours:
            return SetParametersResult(successful=True)
        values = {f.name: getattr(self.bridge, f.name) for f in dataclasses.fields(BridgeParams)}
        values.update(ours)
        try:
            candidate = BridgeParams(**values)
        except (ParameterError, TypeError, ValueError) as exc:
            self.counts["param_refusals"] += 1
            return SetParametersResult(successful=False, reason=str(exc))
        self._pending_bridge = candidate
        return SetParametersResult(successful=True)

    def _post_set_parameters(self, params: list[Any]) -> None:
        if self._pending_bridge is not None:
            self.bridge, self._pending_bridge = self._pending_bridge, None
            self.get_logger().info(f"bridge parameters changed: {self.bridge}")

    # ------------------------------------------------------------------ disturbances
    def _reject(self, key: str, text: str) -> None:
        self.counts["bad_disturbances"] += 1
        self.log.warning(key, text)

    def _on_push(self, msg: WrenchStamped) -> None:
        f = msg.wrench.force
        t = msg.wrench.torque
        comps = [f.x, f.y, f.z, t.x, t.y, t.z]
        # components checked before the norm (1e154 would overflow it to inf)
        if not all(math.isfinite(c) and abs(c) <= MAX_PUSH_IMPULSE for c in comps):
            self._reject("push", f"push rejected: components {comps} beyond ±{MAX_PUSH_IMPULSE}")
            return
        vec = np.array(comps[:3])
        point = np.array(comps[3:])
        J = float(np.linalg.norm(vec))
        if not (0 < J <= MAX_PUSH_IMPULSE) or float(np.abs(point).max()) > 1.0:
            self._reject("push", f"push rejected: impulse {vec} N·s, point {point} m")
            return
        ns = stamp_to_ns(msg.header.stamp)
        if ns > self.tick_ns:  # stamped ahead: applied in the physics step from that time on
            if len(self._pushes) >= MAX_SCHEDULED_PUSHES:
                self._reject("push", f"push rejected: {len(self._pushes)} already scheduled")
                return
            self._pushes.append((ns, J, vec / J, point))
            self._pushes.sort(key=lambda p: p[0])
        else:  # unstamped (0) or due: in the next step
            try:
                self.world.apply_push(J, vec / J, point)
            except ValueError as exc:
                self._reject("push", f"push rejected: {exc}")
                return
        self.counts["pushes"] += 1
        self.get_logger().info(
            f"push {J:.3f} N·s along {np.round(vec / J, 3)} at {point}, t = {ns * 1e-9:.3f} s"
        )

    def _on_obstacle(self, msg: String) -> None:
        try:
            spec = _json_object(msg.data)
            ob = ObstacleParams(**spec)
            if ob.kind == "none":
                return
            self.world.add_obstacle(ob)
        except (ValueError, TypeError) as exc:
            self._reject("obstacle", f"obstacle rejected ({msg.data[:200]!r}): {exc}")
            return
        self.counts["obstacles"] += 1
        self.get_logger().info(f"obstacle added: {ob}")

    def _on_reset(self, msg: String) -> None:
        """Re-spawn with changed world parameters (a JSON object of flat or nested
        :class:`SimParams` keys, e.g. ``{"seed": 3, "left_sole_extra": 0.01}`` or
        ``{"actuator": {"delay_cycles": 1}}``), validated as at start-up."""
        try:
            spec = _json_object(msg.data or "{}")
            flat = _flatten_spec(spec)
            seed = flat.pop("seed", self.world.seed)
            keys = set(sim_param_keys())
            unknown = sorted(k for k in flat if k not in keys or k in RESET_FIXED_KEYS)
            if unknown:
                raise ValueError(f"unknown or fixed key(s) {unknown}")
            values = {**_flat_defaults(self.world.params), **flat, "seed": seed}
            new = sim_params_from_mapping(values, source="/sim/reset")
        except (ValueError, TypeError) as exc:
            self.counts["bad_resets"] += 1
            self._reject("reset", f"reset rejected ({msg.data[:200]!r}): {exc}")
            return
        old = self.world.params
        self.world.params = new
        try:
            self._reset_world(new.seed)
        except Exception as exc:  # the world refused (e.g. the engine): keep the old one
            self.counts["bad_resets"] += 1
            self.log.warning("reset", f"reset failed ({exc}): back to the previous world")
            self.world.params = old
            self._reset_world(old.seed)
            return
        self.counts["resets"] += 1
        self.get_logger().info(f"world reset (seed {new.seed}): {spec}")

    @property
    def cleanup_budget_s(self) -> float:
        """[s] extra clean-up time :func:`run_node` grants: writing the GIF."""
        return self.recorder.save_budget() if self.recorder is not None else 0.0

    def destroy_node(self) -> None:
        if self.recorder is not None:
            path = self.recorder.save()
            if path is not None:
                self.get_logger().info(f"GIF written: {path}")
            self.recorder = None
        self.get_logger().info(f"sim_bridge counters: {self.counters()}")
        self.world.close()
        super().destroy_node()


def _json_object(text: str) -> dict[str, Any]:
    """A JSON object from a ``/sim/*`` payload: bounded length (no deep nesting), no NaN or
    Infinity, keys strings; ``ValueError`` otherwise."""
    if len(text) > MAX_JSON_CHARS:
        raise ValueError(f"payload of {len(text)} characters (at most {MAX_JSON_CHARS})")

    def constant(name: str) -> Any:
        raise ValueError(f"{name} is not a number")

    try:
        value = json.loads(text, parse_constant=constant)
    except RecursionError as exc:
        raise ValueError("nested too deeply") from exc
    if not isinstance(value, dict):
        raise ValueError(f"expected a JSON object, got {type(value).__name__}")
    return value


def _flatten_spec(spec: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    """``{"actuator": {"delay_cycles": 1}}`` → ``{"actuator.delay_cycles": 1}``."""
    out: dict[str, Any] = {}
    for key, value in spec.items():
        if isinstance(value, dict):
            if prefix:  # SimParams nests one level only
                raise ValueError(f"{prefix}{key}: nested too deeply")
            out.update(_flatten_spec(value, f"{key}."))
        else:
            out[f"{prefix}{key}"] = value
    return out


NODE_CLASS = SimBridgeNode


def main(args: list[str] | None = None) -> int:
    """``ros2 run walk_control sim_bridge --ros-args --params-file config/sim.yaml``."""
    return run_node(SimBridgeNode, args, use_sim_time=False)


if __name__ == "__main__":
    raise SystemExit(main())
