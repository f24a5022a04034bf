"""``ik`` node: eq. 5.1 into robot coordinates, leg IK, arm swing → ``/joint_commands``.

Per lockstep tick k it joins ``/walk/foot_targets`` (world soles and CoM target for sample
k+1, torso orientation) with ``/joint_states`` of t_k (the previous cycle's measured joints,
``c_b`` of eq. 5.1) by stamp and calls :meth:`IkStage.step`. It publishes
``/joint_commands`` (every BODY_JOINT, ``header.stamp`` = t_k: this advances the lockstep
bridge) and ``/odom`` (the eq. 5.1 torso pose in ``odom``, child ``torso``, twist by finite
differences of consecutive ticks).

The shared HipYawPitch takes its yaw from the stance leg (``hip_yaw_from: stance``): the
stance of sample k+1 from ``/walk/footsteps`` of t_k (a required input unless
``require_footsteps`` is false; ``FootTimeline.support_side``); without footsteps the lower of
the two sole targets (by more than 0.1 mm; equal: the previous stance is kept; counted).
``yaw_coupling`` (the swing foot's yaw residual) is counted separately from unreachable
targets. An unreachable target still gives the nearest solution (finite, within the limits);
bad input gives the previous command again. Never a NaN joint.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseArray
from nav_msgs.msg import Odometry, Path
from sensor_msgs.msg import JointState

from sim_bridge.walking_pose import initial_walking_pose
from walk_control import trace
from walk_control.core.leg_ik import LegIKParams
from walk_control.core.params import ParameterError
from walk_control.core.pattern_generator import Side
from walk_control.core.robot_frame import ArmSwingParams
from walk_control.core.robot_model import BODY_JOINTS
from walk_control.core.walk_stages import IkOutput, IkStage
from walk_control.nodes.common import (
    LOCKSTEP_QOS,
    RELIABLE_QOS,
    RateLimitedLogger,
    StampSynchronizer,
    TickOutputs,
    config_defaults,
    declare_dataclass_parameters,
    run_node,
    stamp_to_ns,
)
from walk_control.nodes.conversions import sample_of
from walk_control.nodes.conversions_control import (
    CycleTimer,
    FootTargets,
    RawFootsteps,
    TimelineCache,
    diagnostics_msg,
    foot_targets_from_msg,
    joint_command_cdr,
    ns_to_time,
    odometry_msg,
)
from walk_control.nodes.lean import LeanNode

NODE_NAME = "ik"
HIP_YAW_MODES = ("stance", "mean", "left", "right")
STANCE_Z_MARGIN = 1e-4  # [m] the stance sole is lower than the swing sole by more than this


@dataclass(frozen=True)
class IkNodeParams:
    """The node's own parameters (the IK's and the arms' are in ``config/kinematics.yaml``)."""

    hip_yaw_from: str = field(
        default="stance",
        metadata={"doc": "shared HipYawPitch from: stance (lower sole), mean, left, right"},
    )
    com_height: float = field(
        default=0.26, metadata={"doc": "[m] c_z for the start-up pose (from /**)"}
    )
    dt: float = field(
        default=0.01, metadata={"doc": "[s] control period (from /**)", "read_only": True}
    )
    require_footsteps: bool = field(
        default=True,
        metadata={
            "doc": "wait for /walk/footsteps of t_k (stance for the shared hip joint); false: "
            "optional, fall back to the lower sole (arrival-order dependent)",
            "read_only": True,
        },
    )

    def __post_init__(self) -> None:
        if self.hip_yaw_from not in HIP_YAW_MODES:
            raise ParameterError(
                f"hip_yaw_from must be one of {HIP_YAW_MODES}, got {self.hip_yaw_from!r}"
            )
        if not (0.0 < self.dt < 1.0):
            raise ParameterError(f"dt must be in (0, 1) s, got {self.dt}")
        if not (0.0 < self.com_height < 1.0):
            raise ParameterError(f"com_height must be in (0, 1) m, got {self.com_height}")


def stance_from_targets(left_z: float, right_z: float, previous: str) -> str:
    """The lower sole is the stance sole; equal heights (double support) keep ``previous``."""
    if left_z < right_z - STANCE_Z_MARGIN:
        return "left"
    if right_z < left_z - STANCE_Z_MARGIN:
        return "right"
    return previous


class IkNode(LeanNode):
    """See the module docstring. ``counters`` and ``timer`` are public (tests, diagnostics)."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(NODE_NAME, **kwargs)
        defaults = config_defaults(NODE_NAME, ["controller.yaml", "kinematics.yaml"])
        for section, prefix in (("leg_ik", "leg_ik."), ("arm_swing", "arm_swing.")):
            for k, v in config_defaults(section, ["kinematics.yaml"]).items():
                defaults.setdefault(prefix + k, v)
        self.node_params = declare_dataclass_parameters(
            self, IkNodeParams, defaults=defaults, on_change=self._on_node_params
        )
        ik_b = declare_dataclass_parameters(
            self, LegIKParams, defaults=defaults, prefix="leg_ik.", on_change=self._on_ik
        )
        arm_b = declare_dataclass_parameters(
            self, ArmSwingParams, defaults=defaults, prefix="arm_swing.", on_change=self._on_arms
        )
        self.stage = IkStage(arms=arm_b.value, ik_params=ik_b.value)
        self.log = RateLimitedLogger(self.get_logger(), period=1.0)
        self.timer = CycleTimer()
        self.counters: dict[str, int] = {
            "ticks": 0,
            "republished": 0,
            "unreachable": 0,
            "yaw_coupling": 0,
            "bad_targets": 0,
            "bad_joint_states": 0,
            "held": 0,
            "restarts": 0,
            "stance_from_targets": 0,
        }
        self._stance = "left"
        self.outputs = TickOutputs(self.counters)
        self._past: dict[int, dict[str, Any]] = {}
        self._timelines = TimelineCache()
        self._prev_torso: tuple[int, np.ndarray] | None = None
        self._last_angles: dict[str, float] | None = None
        self.last_output: IkOutput | None = None

        self.pub_cmd = self.create_publisher(JointState, "/joint_commands", LOCKSTEP_QOS)
        self.pub_odom = self.create_publisher(Odometry, "/odom", RELIABLE_QOS)
        self.pub_diag = self.create_publisher(DiagnosticArray, "/diagnostics", RELIABLE_QOS)
        # /walk/footsteps is required: with it optional, the stance (and so the shared
        # HipYawPitch) depended on arrival order (measured: 6-31 fallbacks per run, the
        # runs then differed); require_footsteps=false for use without a pattern generator
        required = ("/walk/foot_targets", "/joint_states")
        if self.node_params.value.require_footsteps:
            required = (*required, "/walk/footsteps")
        self.sync = StampSynchronizer(
            required,
            self._on_tick,
            optional=() if self.node_params.value.require_footsteps else ("/walk/footsteps",),
            refire=True,
        )
        self.create_subscription(
            Path,
            "/walk/footsteps",
            lambda m: self._on_msg("/walk/footsteps", RawFootsteps(m)),
            LOCKSTEP_QOS,
            raw=True,  # parsed only when the keyframes change
        )
        self.create_subscription(
            PoseArray,
            "/walk/foot_targets",
            lambda m: self._on_msg("/walk/foot_targets", m),
            LOCKSTEP_QOS,
        )
        self.create_subscription(
            JointState, "/joint_states", lambda m: self._on_msg("/joint_states", m), LOCKSTEP_QOS
        )

    # ------------------------------------------------------------------ parameters
    def _on_node_params(self, value: IkNodeParams) -> None:
        self.get_logger().info(f"parameters changed: {value}")

    def _on_ik(self, value: LegIKParams) -> None:
        self.stage.ik.params = value

    def _on_arms(self, value: ArmSwingParams) -> None:
        self.stage.arms = value

    # ------------------------------------------------------------------ input
    def _on_msg(self, topic: str, msg: Any) -> None:
        ns = stamp_to_ns(msg.header.stamp)
        trace.mark("ik.in", ns, topic)
        last = self.sync.last_fired
        if last is not None and ns < last and topic != "/joint_states":
            # older than the last tick: late, or the first message after a simulation reset
            # (replayed below once /joint_states shows that time went back)
            self._past.setdefault(ns, {})[topic] = msg
            while len(self._past) > 10:
                del self._past[min(self._past)]
        if topic == "/joint_states" and last is not None and ns < last:
            self.counters["restarts"] += 1
            self.get_logger().warning(f"stamp {ns} ns before the last tick {last} ns: restart")
            self.sync.reset()
            self.outputs.reset()
            self._prev_torso = None
            self._stance = "left"
            for t, m in self._past.pop(ns, {}).items():
                self.sync.add(ns, t, m)
            self._past.clear()
        self.sync.add(ns, topic, msg)

    def _hip_yaw_from(self, stamp_ns: int, msgs: dict[str, Any], ft: FootTargets) -> str:
        """Stance of sample k+1 (the targets' sample): from the footsteps of t_k if they came
        before the targets (``FootTimeline.support_side``, as the planner's), else the lower
        sole (kept in double support)."""
        mode = self.node_params.value.hip_yaw_from
        if mode != "stance":
            return mode
        steps = msgs.get("/walk/footsteps")
        if steps is not None:
            dt = self.node_params.value.dt
            try:
                tl = self._timelines.get(steps, dt)
                side = tl.support_side(sample_of(stamp_ns, dt) + 1)
                self._stance = "left" if side is Side.LEFT else "right"
                return self._stance
            except ValueError as exc:
                self.log.warning("footsteps", f"footsteps unusable for the stance: {exc}")
        self.counters["stance_from_targets"] += 1
        lz, rz = float(ft.left[2, 3]), float(ft.right[2, 3])
        self._stance = stance_from_targets(lz, rz, self._stance)
        return self._stance

    def _on_tick(self, stamp_ns: int, msgs: dict[str, Any]) -> None:
        if self.outputs.resend(stamp_ns):  # re-published tick: the same command again
            return
        trace.mark("ik.fire", stamp_ns)
        tic = time.perf_counter()
        angles, torso = self._compute(stamp_ns, msgs)
        self.timer.add(time.perf_counter() - tic)
        trace.mark("ik.computed", stamp_ns)
        self._publish(stamp_ns, angles, torso)

    def _compute(
        self, stamp_ns: int, msgs: dict[str, Any]
    ) -> tuple[dict[str, float], np.ndarray | None]:
        js: JointState = msgs["/joint_states"]
        q: dict[str, float] = {}
        if len(js.name) == len(js.position):
            known = self.stage.kin.joint_limits  # other names (e.g. grippers) are ignored
            q = {n: float(v) for n, v in zip(js.name, js.position, strict=True) if n in known}
        joints_ok = bool(q) and all(map(math.isfinite, q.values()))
        if not joints_ok:
            self.counters["bad_joint_states"] += 1
            self.log.warning("joints", f"non-finite /joint_states at {stamp_ns} ns")
            q = {BODY_JOINTS[0]: math.nan}  # the stage then repeats its previous solution
        try:
            ft = foot_targets_from_msg(msgs["/walk/foot_targets"])
        except ValueError as exc:
            self.counters["bad_targets"] += 1
            self.log.warning("targets", f"foot targets rejected: {exc}")
            return self._hold(), None
        side = self._hip_yaw_from(stamp_ns, msgs, ft)
        try:
            out = self.stage.step(ft.com, ft.left, ft.right, q, ft.torso_rotation, side)
        except ValueError as exc:  # before any solution: nothing to fall back on
            self.counters["bad_targets"] += 1
            self.log.warning("targets", f"IK input rejected: {exc}")
            return self._hold(), None
        self.last_output = out
        if out.torso_world is None:  # the stage repeated its previous solution
            if joints_ok:
                self.counters["bad_targets"] += 1
                self.log.warning("targets", f"IK input rejected: {out.reasons}")
        elif not out.reachable:
            self.counters["unreachable"] += 1
            self.log.warning("unreachable", f"IK target not reachable: {out.reasons}")
        if out.yaw_coupling:
            self.counters["yaw_coupling"] += 1
        if not all(math.isfinite(out.angles[n]) for n in BODY_JOINTS):  # pragma: no cover
            return self._hold(), None
        return out.angles, out.torso_world

    def _hold(self) -> dict[str, float]:
        """The previous command, or the walking pose before the first one (never NaN)."""
        self.counters["held"] += 1
        if self._last_angles is None:
            cz = self.node_params.value.com_height
            pose = initial_walking_pose(cz)  # the pose the robot spawns in
            self._last_angles = dict(pose)
        return self._last_angles

    # ------------------------------------------------------------------ output
    def _publish(self, stamp_ns: int, angles: dict[str, float], torso: np.ndarray | None) -> None:
        stamp = ns_to_time(stamp_ns)
        msgs: list[tuple[Any, Any]] = [(self.pub_cmd, joint_command_cdr(stamp_ns, angles))]
        if torso is not None:
            prev, dt = None, 0.0
            if self._prev_torso is not None:
                prev = self._prev_torso[1]
                dt = (stamp_ns - self._prev_torso[0]) * 1e-9
            if self.pub_odom.get_subscription_count():  # for users only: skip if unread
                msgs.append((self.pub_odom, odometry_msg(stamp, torso, prev, dt)))
            self._prev_torso = (stamp_ns, torso)
        self.outputs.send(stamp_ns, msgs)
        trace.mark("ik.out", stamp_ns)
        self._last_angles = dict(angles)
        if self.outputs.diagnostics_due(stamp_ns):
            self.publish_diagnostics(stamp_ns)

    def diagnostics(self) -> dict[str, Any]:
        out: dict[str, Any] = dict(self.counters)
        out.update(self.sync.counters.as_dict())
        out.update(self.timer.stats())
        return out

    def publish_diagnostics(self, stamp_ns: int) -> None:
        counters = {**self.counters, **self.sync.counters.as_dict()}
        self.pub_diag.publish(
            diagnostics_msg(ns_to_time(stamp_ns), NODE_NAME, counters, self.timer)
        )

    def destroy_node(self) -> None:
        self.get_logger().info(f"ik: {self.diagnostics()}")
        super().destroy_node()


NODE_CLASS = IkNode


def main(args: list[str] | None = None) -> int:
    return run_node(IkNode, args)


if __name__ == "__main__":
    import sys

    sys.exit(main())
