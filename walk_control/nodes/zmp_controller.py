"""``zmp_controller`` node: the ZMP/IP controller with observer (Ch. 3, 4.2) in the walk graph.

Per lockstep tick k it joins ``/joint_states``, ``/imu``, ``/fsr/raw`` (sensors of t_k),
``/walk/zmp_reference`` and ``/walk/footsteps`` (planned for t_k) by stamp and makes exactly
the call of :func:`walk_control.walk_loop.run_walk`::

    out = ControllerStage.step(zmp_ref, Measurement, stance_k, left_planned_k, right_planned_k)

then publishes ``/walk/controller_state`` (x̂_{k+1}, e_k, measurements; docs/interfaces.md) and, for
plots, ``/walk/com``, ``/walk/zmp`` (model, x̂_{k+1}) and ``/walk/zmp_measured``, all stamped
t_k. Stance side and planned soles of sample k come from the footsteps
(:class:`~walk_control.core.foot_timeline.FootTimeline`: ``support_side(k)``, ``ground_pose6``);
a swinging foot's pose is the one ``/walk/foot_targets`` of tick k-1 gave for sample k (as
``walk_loop`` uses the planner's pose of sample k), else its lift-off pose (counted).

Parameters: :class:`ControllerParams` (read-only: the gains are designed once at start-up)
and :class:`FeedbackParams` (sensor sources, ``min_fsr_force``, ``observer_gain_scale``;
changeable at run time, validated). Non-finite sensor values: that measurement is not used
(no correction), counted, rate-limited warning; NaN never reaches the com/zmp outputs.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from geometry_msgs.msg import PointStamped, PoseArray
from nav_msgs.msg import Path
from sensor_msgs.msg import Imu, JointState, PointCloud2

from walk_control.core.controllers import CONTROLLERS
from walk_control.core.mpc import PREFIX as MPC_PREFIX
from walk_control.core.mpc import MpcParams
from walk_control.core.mpc_stage import MpcStage
from walk_control.core.params import ParameterError
from walk_control.core.preview_control import ControllerParams
from walk_control.core.stages import (
    ControllerOutput,
    ControllerStage,
    FeedbackParams,
    FootTargets,
    SampleFeet,
)
from walk_control.core.zmp_reference import load_zmp_params
from walk_control.nodes.common import (
    LOCKSTEP_QOS,
    RELIABLE_QOS,
    config_defaults,
    declare_dataclass_parameters,
    run_node,
)
from walk_control.nodes.lockstep import Input, LockstepNode, Outputs
from walk_control.nodes.wire.controller_state import (
    controller_state_cdr,
    controller_takeover_from_msg,
)
from walk_control.nodes.wire.decode import (
    imu_from_cdr,
    joint_state_from_cdr,
    point_cloud2_from_cdr,
    pose_array_from_cdr,
)
from walk_control.nodes.wire.foot_targets import foot_targets_from_msg
from walk_control.nodes.wire.footsteps import RawFootsteps, TimelineCache
from walk_control.nodes.wire.points import point_msg
from walk_control.nodes.wire.ranges import fsr_problem, imu_problem, joint_state_problem
from walk_control.nodes.wire.sensors import measurement_from_msgs
from walk_control.nodes.wire.stamps import ns_to_time, sample_of, stamp_to_ns
from walk_control.nodes.wire.zmp_reference import zmp_reference_from_cloud

NODE_NAME = "zmp_controller"


@dataclass(frozen=True)
class ZmpNodeParams:
    """The node's own parameters (the controllers' are :class:`ControllerParams`,
    :class:`MpcParams` with prefix ``mpc.``, and :class:`FeedbackParams`)."""

    controller: str = field(
        default="preview",
        metadata={"doc": "preview: ZMP/IP controller + Fig. 5.5 (3.2); mpc: linear MPC (3.1)"},
    )

    def __post_init__(self) -> None:
        if self.controller not in CONTROLLERS:
            raise ParameterError(
                f"controller must be one of {CONTROLLERS}, got {self.controller!r}"
            )


SENSOR_TOPICS = ("/joint_states", "/imu", "/fsr/raw")
PLAN_TOPICS = ("/walk/zmp_reference", "/walk/footsteps")


class ZmpControllerNode(LockstepNode):
    """See the module docstring. ``stage`` and ``last_output`` are public."""

    def __init__(self, **kwargs: Any) -> None:
        # contract checks on arrival (wire.ranges): a malformed message never takes the
        # place of its tick's real one in the synchroniser
        inputs = (
            # the typed inputs read from their CDR bytes (wire.decode: ~0.5 ms per tick less)
            Input(
                "/joint_states",
                JointState,
                wrap=joint_state_from_cdr,
                restart=True,
                check=joint_state_problem,
                bad="bad_joint_states",
            ),
            Input("/imu", Imu, wrap=imu_from_cdr, check=imu_problem, bad="bad_imu"),
            Input(
                "/fsr/raw", JointState, wrap=joint_state_from_cdr, check=fsr_problem, bad="bad_fsr"
            ),
            Input(
                "/walk/zmp_reference",
                PointCloud2,
                wrap=point_cloud2_from_cdr,
                check=self._check_reference,
                bad="bad_reference",
            ),
            # raw: parsed only when the keyframes change (RawFootsteps, TimelineCache)
            Input(
                "/walk/footsteps",
                Path,
                wrap=RawFootsteps,
                check=self._check_footsteps,
                bad="bad_footsteps",
            ),
            # the swing sole's planned pose of sample k: the targets of tick k-1 (waited for,
            # else the result depended on arrival order: seen 4 fallbacks in one of two runs)
            Input(
                "/walk/foot_targets",
                PoseArray,
                wrap=pose_array_from_cdr,
                previous="targets",
                check=_check_targets,
                bad="bad_foot_targets",
            ),
        )
        counters = (
            "bad_joint_states",
            "bad_imu",
            "bad_fsr",
            "bad_reference",
            "bad_footsteps",
            "bad_foot_targets",
            "step_errors",
            "swing_pose_from_footsteps",
        )
        super().__init__(NODE_NAME, counters=counters, **kwargs)
        defaults = config_defaults(NODE_NAME, ["controller.yaml"])
        ro = [f for f in ControllerParams.__dataclass_fields__]
        self.controller_params = declare_dataclass_parameters(
            self, ControllerParams, defaults=defaults, read_only=ro
        ).value
        self.feedback_binding = declare_dataclass_parameters(
            self, FeedbackParams, defaults=defaults, on_change=self._on_feedback
        )
        self.node_params = declare_dataclass_parameters(
            self, ZmpNodeParams, defaults=defaults, read_only=["controller"]
        ).value
        self.stage = self._make_stage(defaults)
        self._last_ref: np.ndarray | None = None
        self._last_feet: SampleFeet | None = None
        self._last_timeline: Any = None  # the last usable footsteps (FootTimeline)
        self._timelines = TimelineCache()
        self.last_output: ControllerOutput | None = None
        self.pub_state = self.create_publisher(JointState, "/walk/controller_state", LOCKSTEP_QOS)
        self.pub_com = self.create_publisher(PointStamped, "/walk/com", RELIABLE_QOS)
        self.pub_zmp = self.create_publisher(PointStamped, "/walk/zmp", RELIABLE_QOS)
        self.pub_zmp_meas = self.create_publisher(PointStamped, "/walk/zmp_measured", RELIABLE_QOS)
        self.listen(inputs, dt=self.controller_params.dt)

    def _check_reference(self, msg: PointCloud2) -> None:
        zmp_reference_from_cloud(msg, self.controller_params.preview_samples + 1)  # ValueError

    def _check_footsteps(self, msg: RawFootsteps) -> None:
        self._timelines.get(msg, self.controller_params.dt)  # ValueError; compute: cached

    def _make_stage(self, defaults: dict[str, Any]) -> ControllerStage | MpcStage:
        """Preview control (3.2) or the MPC (3.1), by the read-only ``controller``."""
        cp, fb = self.controller_params, self.feedback_binding.value
        if self.node_params.controller == "preview":
            return ControllerStage(cp, fb)
        defaults = {**config_defaults(NODE_NAME, ["mpc.yaml"]), **defaults}
        for key in ("dt", "com_height", "gravity"):  # the shared /** values
            defaults[MPC_PREFIX + key] = getattr(cp, key)
        mpc = declare_dataclass_parameters(
            self,
            MpcParams,
            defaults=defaults,
            prefix=MPC_PREFIX,
            read_only=[f.name for f in dataclasses.fields(MpcParams)],
        ).value
        return MpcStage(mpc, fb, support=load_zmp_params())

    def extra_diagnostics(self) -> dict[str, Any]:
        """The MPC's QP counters (solves, fallbacks and their causes)."""
        if isinstance(self.stage, MpcStage):
            return {"mpc_" + k: v for k, v in self.stage.diagnostics.items()}
        return {}

    def _on_feedback(self, value: FeedbackParams) -> None:
        self.stage.feedback = value
        self.get_logger().info(f"feedback changed: {value}")

    def on_restart(self, stamp_ns: int) -> None:
        self.stage.reset()  # the model starts again between the feet

    # ------------------------------------------------------------------ joining a walk
    def _kept_states(self, stamp_ns: int) -> list[tuple[int, Any]]:
        """The handed-over controller states this tick continues: the newest one (of the
        previous tick in lockstep) and the ``measurement_delay`` before it, oldest first."""
        assert self.handover is not None
        lo = self._epoch_start_ns or 0
        kept = self.handover.messages("/walk/controller_state", lo, stamp_ns - self.dt_ns)
        if not kept:
            return []
        newest = kept[-1][0]
        d = self.stage.feedback.measurement_delay
        by_ns = dict(kept)
        want = [newest - j * self.dt_ns for j in range(d, -1, -1) if newest - j * self.dt_ns >= lo]
        if not all(ns in by_ns for ns in want):
            return []
        return [(ns, by_ns[ns]) for ns in want]

    def take_over_missing(self, stamp_ns: int) -> str | None:
        if isinstance(self.stage, MpcStage):
            return (
                "the MPC's state (QP warm start, reference buffer, adapted footsteps) is not kept"
            )
        kept = self._kept_states(stamp_ns)
        if not kept:
            return "no /walk/controller_state of this run (with its measurement_delay) kept"
        if self.epoch_mode == "lockstep" and kept[-1][0] != stamp_ns - self.dt_ns:
            return f"the newest kept controller state is of {kept[-1][0] * 1e-9:.2f} s"
        return None

    def take_over(self, stamp_ns: int) -> str:
        """x̂ and the integral from the last controller states (ControllerStage.take_over),
        the foot targets of the previous tick (the swing sole of this sample)."""
        assert self.handover is not None
        kept = self._kept_states(stamp_ns)
        parsed = [controller_takeover_from_msg(m) for _, m in kept]  # ValueError
        k = sample_of(stamp_ns, self.controller_params.dt)
        self.stage.take_over(k, [x for x, _ in parsed], parsed[-1][1])
        prev = stamp_ns - self.dt_ns
        for ns, m in self.handover.messages("/walk/foot_targets", prev, prev):
            self._previous["/walk/foot_targets"][ns] = m
        gap = (stamp_ns - self.dt_ns - kept[-1][0]) // self.dt_ns
        return f"x̂ and the integral of tick {kept[-1][0] * 1e-9:.2f} s" + (
            f" ({gap} ticks old)" if gap else ""
        )

    # ------------------------------------------------------------------ the tick
    def _reference(self, msg: PointCloud2) -> np.ndarray | None:
        try:
            n1 = self.controller_params.preview_samples + 1
            self._last_ref = zmp_reference_from_cloud(msg, n1)
        except ValueError as exc:
            self.counters["bad_reference"] += 1
            self.log.warning("reference", f"reference rejected: {exc}")
            if self._last_ref is None:
                return None
            self._last_ref = np.vstack([self._last_ref[1:], self._last_ref[-1:]])  # shifted
        return self._last_ref

    def _targets_of(self, stamp_ns: int, msg: PoseArray | None) -> FootTargets | None:
        """The foot targets of tick k-1 (they give the swing sole of sample k)."""
        if msg is None or stamp_to_ns(msg.header.stamp) != stamp_ns - self.dt_ns:
            return None
        try:
            return foot_targets_from_msg(msg)
        except ValueError:
            self.counters["bad_foot_targets"] += 1
            return None

    def compute(self, stamp_ns: int, msgs: dict[str, Any]) -> Outputs | None:
        stage = self.stage
        ref = self._reference(msgs["/walk/zmp_reference"])
        if ref is None:
            return None
        timeline = self._last_timeline
        try:
            timeline = self._timelines.get(msgs["/walk/footsteps"], stage.params.dt)
            self._last_timeline = timeline
            targets = self._targets_of(stamp_ns, msgs.get("/walk/foot_targets"))
            feet, planned = stage.feet(sample_of(stamp_ns, stage.params.dt), timeline, targets)
            if planned:
                self.counters["swing_pose_from_footsteps"] += 1
            self._last_feet = feet
        except ValueError as exc:
            self.counters["bad_footsteps"] += 1
            self.log.warning("footsteps", f"footsteps rejected: {exc}")
            if self._last_feet is None or timeline is None:
                return None  # unusable footsteps: the last good timeline (none yet: skip)
        feet = self._last_feet
        meas, bad = measurement_from_msgs(
            msgs["/joint_states"], msgs["/imu"], msgs["/fsr/raw"], tuple(stage.kin.joint_limits)
        )
        for name in bad:
            key = "bad_" + name
            self.counters[key] += 1
            self.log.warning(key, f"non-finite {name} at {stamp_ns} ns: not measured this tick")
        try:
            out = stage.step_sample(ref, feet, meas, timeline)
        except ValueError as exc:  # the controller leaves its state unchanged
            self.counters["step_errors"] += 1
            self.log.warning("step", f"controller step failed ({exc}); open loop this tick")
            try:
                out = stage.step_sample(ref, feet, None, timeline)
            except ValueError:
                return None
        if not np.all(np.isfinite(out.state_next)):  # pragma: no cover - the core guards this
            self.counters["step_errors"] += 1
            return None
        self.last_output = out
        return self._outputs(stamp_ns, out)

    def _outputs(self, stamp_ns: int, out: ControllerOutput) -> Outputs:
        stamp = ns_to_time(stamp_ns)
        cz = self.stage.params.com_height
        x = out.state_next
        msgs: Outputs = [(self.pub_state, controller_state_cdr(stamp_ns, out))]
        # plot topics: built only when someone subscribes (each costs a message per tick)
        if self.pub_com.get_subscription_count():
            msgs.append((self.pub_com, point_msg(stamp, x[0, 0], x[0, 1], cz)))
        if self.pub_zmp.get_subscription_count():
            msgs.append((self.pub_zmp, point_msg(stamp, x[2, 0], x[2, 1], 0.0)))
        if self.pub_zmp_meas.get_subscription_count() and np.all(np.isfinite(out.measured_zmp)):
            msgs.append((self.pub_zmp_meas, point_msg(stamp, *out.measured_zmp, 0.0)))
        return msgs


def _check_targets(msg: PoseArray) -> None:
    foot_targets_from_msg(msg)  # ValueError


NODE_CLASS = ZmpControllerNode


def main(args: list[str] | None = None) -> int:
    return run_node(ZmpControllerNode, args)


if __name__ == "__main__":
    import sys

    sys.exit(main())
