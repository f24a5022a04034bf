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
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from geometry_msgs.msg import PoseArray
from nav_msgs.msg import Odometry, Path
from sensor_msgs.msg import JointState

from walk_control.core.leg_ik import LegIKParams
from walk_control.core.params import ParameterError
from walk_control.core.robot_frame import ArmSwingParams
from walk_control.core.robot_model import BODY_JOINTS
from walk_control.core.stages import HIP_YAW_MODES, FootTargets, IkOutput, IkStage
from walk_control.core.walking_pose import initial_walking_pose
from walk_control.nodes.common import (
    LOCKSTEP_QOS,
    RELIABLE_QOS,
    config_defaults,
    declare_dataclass_parameters,
    run_node,
)
from walk_control.nodes.lockstep import Input, LockstepNode, Outputs
from walk_control.nodes.wire.decode import joint_state_from_cdr, pose_array_from_cdr
from walk_control.nodes.wire.foot_targets import foot_targets_from_msg
from walk_control.nodes.wire.footsteps import RawFootsteps, TimelineCache
from walk_control.nodes.wire.joint_commands import joint_command_cdr
from walk_control.nodes.wire.odometry import odometry_msg
from walk_control.nodes.wire.ranges import joint_state_problem
from walk_control.nodes.wire.stamps import ns_to_time, sample_of

NODE_NAME = "ik"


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


class IkNode(LockstepNode):
    """See the module docstring. ``stage`` and ``last_output`` are public."""

    def __init__(self, **kwargs: Any) -> None:
        counters = (
            "unreachable",
            "yaw_coupling",
            "bad_targets",
            "bad_joint_states",
            "held",
            "stance_from_targets",
            "fallen_ticks",
            "clipped",
        )
        super().__init__(NODE_NAME, counters=counters, **kwargs)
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
        self._timelines = TimelineCache()
        self._prev_torso: tuple[int, np.ndarray] | None = None
        self._last_angles: dict[str, float] | None = None
        self.last_output: IkOutput | None = None
        self.pub_cmd = self.create_publisher(JointState, "/joint_commands", LOCKSTEP_QOS)
        self.pub_odom = self.create_publisher(Odometry, "/odom", RELIABLE_QOS)
        # /walk/footsteps is required: with it optional, the stance (and so the shared
        # HipYawPitch) depended on arrival order (measured: 6-31 fallbacks per run, the
        # runs then differed); require_footsteps=false for use without a pattern generator
        p = self.node_params.value
        inputs = (
            # the typed inputs read from their CDR bytes (wire.decode)
            Input(
                "/walk/foot_targets",
                PoseArray,
                wrap=pose_array_from_cdr,
                check=_check_targets,
                bad="bad_targets",
            ),
            Input(
                "/joint_states",
                JointState,
                wrap=joint_state_from_cdr,
                restart=True,
                check=joint_state_problem,
                bad="bad_joint_states",
            ),
            # raw: parsed only when the keyframes change
            Input(
                "/walk/footsteps",
                Path,
                wrap=RawFootsteps,
                optional=not p.require_footsteps,
                check=self._check_footsteps,
                bad="bad_footsteps",
            ),
        )
        self.listen(inputs, dt=p.dt)

    def _check_footsteps(self, msg: RawFootsteps) -> None:
        self._timelines.get(msg, self.node_params.value.dt)  # ValueError; compute: cached

    # ------------------------------------------------------------------ parameters
    def _on_node_params(self, value: IkNodeParams) -> None:
        self.get_logger().info(f"parameters changed: {value}")

    def _on_ik(self, value: LegIKParams) -> None:
        self.stage.ik.params = value

    def _on_arms(self, value: ArmSwingParams) -> None:
        self.stage.arms = value

    def on_restart(self, stamp_ns: int) -> None:
        self._prev_torso = None
        self.stage.reset()

    # ------------------------------------------------------------------ the tick
    def _hip_yaw_from(self, stamp_ns: int, msgs: dict[str, Any], ft: FootTargets) -> str:
        """Stance of sample k+1 (the targets' sample): from the footsteps of t_k
        (``FootTimeline.support_side``, as the planner's), else the lower sole (counted)."""
        mode = self.node_params.value.hip_yaw_from
        if mode != "stance":
            return mode
        steps = msgs.get("/walk/footsteps")
        if steps is not None:
            dt = self.node_params.value.dt
            try:
                tl = self._timelines.get(steps, dt)
                return self.stage.hip_yaw_side(sample_of(stamp_ns, dt), tl, ft)
            except ValueError as exc:
                self.log.warning("footsteps", f"footsteps unusable for the stance: {exc}")
        self.counters["stance_from_targets"] += 1
        return self.stage.hip_yaw_side(0, None, ft)

    def on_fall(self, stamp_ns: int) -> None:
        self._last_angles = None  # _hold gives the walking pose from now on

    def compute(self, stamp_ns: int, msgs: dict[str, Any]) -> Outputs:
        if self.fallen:  # the safe posture: the walking pose, no IK (docs/operations.md)
            self.counters["fallen_ticks"] += 1
            return [(self.pub_cmd, joint_command_cdr(stamp_ns, self._safe_pose()))]
        angles, torso = self._angles(stamp_ns, msgs)
        angles = self._within_limits(angles)
        stamp = ns_to_time(stamp_ns)
        out: Outputs = [(self.pub_cmd, joint_command_cdr(stamp_ns, angles))]
        if torso is not None:
            prev, dt = None, 0.0
            if self._prev_torso is not None:
                prev = self._prev_torso[1]
                dt = (stamp_ns - self._prev_torso[0]) * 1e-9
            if self.pub_odom.get_subscription_count():  # for users only: skip if unread
                out.append((self.pub_odom, odometry_msg(stamp, torso, prev, dt)))
            self._prev_torso = (stamp_ns, torso)
        self._last_angles = dict(angles)
        return out

    def _angles(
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
            out = self.stage.step_targets(ft, q, side)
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

    def _within_limits(self, angles: dict[str, float]) -> dict[str, float]:
        """Every command inside the URDF's joint limits (the arms' base pose is a parameter;
        the leg IK stays inside by itself): clipped and counted, else the dict unchanged."""
        limits = self.stage.kin.joint_limits
        out = None
        for name, v in angles.items():
            lo, hi = limits.get(name, (-math.inf, math.inf))
            if not (lo <= v <= hi):
                out = dict(angles) if out is None else out
                out[name] = min(max(v, lo), hi)
        if out is None:
            return angles
        self.counters["clipped"] += 1
        self.log.warning("clipped", "joint command outside the joint limits: clipped")
        return out

    def _hold(self) -> dict[str, float]:
        """The previous command, or the walking pose before the first one (never NaN)."""
        self.counters["held"] += 1
        if self._last_angles is None:
            self._last_angles = self._safe_pose()
        return self._last_angles

    def _safe_pose(self) -> dict[str, float]:
        """The walking pose the robot spawns in (feet side by side, CoM at c_z)."""
        return dict(initial_walking_pose(self.node_params.value.com_height))


def _check_targets(msg: PoseArray) -> None:
    foot_targets_from_msg(msg)  # ValueError


NODE_CLASS = IkNode


def main(args: list[str] | None = None) -> int:
    return run_node(IkNode, args)


if __name__ == "__main__":
    import sys

    sys.exit(main())
