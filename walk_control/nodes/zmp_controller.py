"""``zmp_controller`` node: the ZMP/IP controller with observer (Ch. 3, 4.2) in the walk graph.

Per lockstep tick k it joins ``/joint_states``, ``/imu``, ``/fsr/raw`` (sensors of t_k),
``/walk/zmp_reference`` and ``/walk/footsteps`` (planned for t_k) by stamp and makes exactly
the call of :func:`walk_control.walk_loop.run_walk`::

    out = ControllerStage.step(zmp_ref, Measurement, stance_k, left_planned_k, right_planned_k)

then publishes ``/walk/controller_state`` (x̂_{k+1}, e_k, measurements; contracts.md) and, for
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

import time
from typing import Any

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PointStamped, PoseArray
from nav_msgs.msg import Path
from rclpy.clock import Clock, ClockType
from sensor_msgs.msg import Imu, JointState, PointCloud2

from walk_control import trace
from walk_control.core.preview_control import ControllerParams
from walk_control.core.stages import ControllerOutput, ControllerStage, FeedbackParams, SampleFeet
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
    controller_state_cdr,
    diagnostics_msg,
    foot_targets_from_msg,
    measurement_from_msgs,
    ns_to_time,
    point_msg,
    zmp_reference_from_cloud,
)
from walk_control.nodes.lean import LeanNode

NODE_NAME = "zmp_controller"
SENSOR_TOPICS = ("/joint_states", "/imu", "/fsr/raw")
PLAN_TOPICS = ("/walk/zmp_reference", "/walk/footsteps")


class ZmpControllerNode(LeanNode):
    """See the module docstring. ``counters`` and ``timer`` are public (tests, diagnostics)."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(NODE_NAME, **kwargs)
        defaults = config_defaults(NODE_NAME, ["controller.yaml"])
        ro = [f for f in ControllerParams.__dataclass_fields__]
        self.controller_params = declare_dataclass_parameters(
            self, ControllerParams, defaults=defaults, read_only=ro
        ).value
        self.feedback_binding = declare_dataclass_parameters(
            self, FeedbackParams, defaults=defaults, on_change=self._on_feedback
        )
        self.stage = ControllerStage(self.controller_params, self.feedback_binding.value)
        self.log = RateLimitedLogger(self.get_logger(), period=1.0)
        self.timer = CycleTimer()
        self.counters: dict[str, int] = {
            "ticks": 0,
            "republished": 0,
            "bad_joint_states": 0,
            "bad_imu": 0,
            "bad_fsr": 0,
            "bad_reference": 0,
            "bad_footsteps": 0,
            "step_errors": 0,
            "skipped": 0,
            "restarts": 0,
            "swing_pose_from_footsteps": 0,
            "targets_timeouts": 0,
            "targets_superseded": 0,
            "bad_foot_targets": 0,
        }
        self.outputs = TickOutputs(self.counters)
        self._past: dict[int, dict[str, Any]] = {}
        self._last_ref: np.ndarray | None = None
        self._last_feet: SampleFeet | None = None
        self._timelines = TimelineCache()
        self._targets: dict[int, FootTargets] = {}  # /walk/foot_targets by stamp (last few)
        self._dt_ns = round(self.controller_params.dt * 1e9)
        # Tick k waits for the targets of tick k-1 once the swing leg runs (they give the swing
        # sole's planned pose): otherwise the result depended on arrival order (seen: 4
        # fallbacks in one of two identical runs). Wall timeout as a last resort (counted).
        self._targets_seen = False
        self._deferred: tuple[int, dict[str, Any]] | None = None
        self._deferred_since = 0.0
        self.targets_timeout = 1.0  # [s wall]
        self.create_timer(
            0.02, self._check_deferred, clock=Clock(clock_type=ClockType.STEADY_TIME)
        )
        self.last_output: ControllerOutput | None = None

        self.pub_state = self.create_publisher(JointState, "/walk/controller_state", LOCKSTEP_QOS)
        self.pub_com = self.create_publisher(PointStamped, "/walk/com", RELIABLE_QOS)
        self.pub_zmp = self.create_publisher(PointStamped, "/walk/zmp", RELIABLE_QOS)
        self.pub_zmp_meas = self.create_publisher(PointStamped, "/walk/zmp_measured", RELIABLE_QOS)
        self.pub_diag = self.create_publisher(DiagnosticArray, "/diagnostics", RELIABLE_QOS)
        self.create_subscription(PoseArray, "/walk/foot_targets", self._on_targets, LOCKSTEP_QOS)
        self.sync = StampSynchronizer(SENSOR_TOPICS + PLAN_TOPICS, self._on_tick, refire=True)
        for topic, mtype in (
            ("/joint_states", JointState),
            ("/imu", Imu),
            ("/fsr/raw", JointState),
            ("/walk/zmp_reference", PointCloud2),
        ):
            self.create_subscription(
                mtype, topic, lambda m, t=topic: self._on_msg(t, m), LOCKSTEP_QOS
            )
        # raw: parsed only when the keyframes change (RawFootsteps, TimelineCache)
        self.create_subscription(
            Path,
            "/walk/footsteps",
            lambda m: self._on_msg("/walk/footsteps", RawFootsteps(m)),
            LOCKSTEP_QOS,
            raw=True,
        )

    # ------------------------------------------------------------------ parameters
    def _on_feedback(self, value: FeedbackParams) -> None:
        self.stage.feedback = value
        self.get_logger().info(f"feedback changed: {value}")

    # ------------------------------------------------------------------ input
    def _on_targets(self, msg: PoseArray) -> None:
        """Keep the swing leg's targets: those of tick k-1 are the planned soles of sample k."""
        try:
            ft = foot_targets_from_msg(msg)
        except ValueError:
            self.counters["bad_foot_targets"] += 1
            return
        ns = stamp_to_ns(msg.header.stamp)
        self._targets[ns] = ft
        self._targets_seen = True
        while len(self._targets) > 5:
            del self._targets[min(self._targets)]
        if self._deferred is not None and self._deferred[0] - self._dt_ns == ns:
            stamp, msgs = self._deferred
            self._deferred = None
            self._on_tick(stamp, msgs)

    def _check_deferred(self) -> None:
        if self._deferred is None:
            return
        if time.monotonic() - self._deferred_since > self.targets_timeout:
            stamp, msgs = self._deferred
            self._deferred = None
            self.counters["targets_timeouts"] += 1
            self.log.warning("targets", f"no /walk/foot_targets of the tick before {stamp} ns")
            self._on_tick(stamp, msgs, waited=True)

    def _on_msg(self, topic: str, msg: Any) -> None:
        ns = stamp_to_ns(msg.header.stamp)
        trace.mark("zmp_controller.in", ns, topic)
        last = self.sync.last_fired
        if last is not None and ns < last and topic != "/joint_states":
            # older than the last tick: late, or the first message after a simulation reset
            # (replayed below once /joint_states shows that time went back)
            self._past.setdefault(ns, {})[topic] = msg
            while len(self._past) > 10:
                del self._past[min(self._past)]
        if topic == "/joint_states" and last is not None and ns < last:
            # time went backwards: the simulation was reset; start the controller again
            self.counters["restarts"] += 1
            self.get_logger().warning(f"stamp {ns} ns before the last tick {last} ns: restart")
            self.sync.reset()
            self.stage.reset()
            self._targets.clear()
            self._targets_seen = False
            self._deferred = None
            self.outputs.reset()
            for t, m in self._past.pop(ns, {}).items():
                self.sync.add(ns, t, m)
            self._past.clear()
        self.sync.add(ns, topic, msg)

    def _on_tick(self, stamp_ns: int, msgs: dict[str, Any], waited: bool = False) -> None:
        if self.outputs.resend(stamp_ns):  # the bridge re-published tick k: same answer again
            return
        if self._deferred is not None and self._deferred[0] < stamp_ns:
            # a newer tick while one still waits (real-time mode, a skipped swing-leg tick):
            # the waiting one goes on without the targets rather than stalling the chain
            old_stamp, old_msgs = self._deferred
            self._deferred = None
            self.counters["targets_superseded"] += 1
            self._on_tick(old_stamp, old_msgs, waited=True)
        if (
            not waited
            and self._targets_seen
            and self.outputs.stamp is not None
            and stamp_ns - self._dt_ns not in self._targets
        ):
            if self._deferred is None or self._deferred[0] != stamp_ns:
                self._deferred_since = time.monotonic()
            self._deferred = (stamp_ns, msgs)
            return
        trace.mark("zmp_controller.fire", stamp_ns)
        tic = time.perf_counter()
        out = self._compute(stamp_ns, msgs)
        self.timer.add(time.perf_counter() - tic)
        trace.mark("zmp_controller.computed", stamp_ns)
        if out is None:
            self.counters["skipped"] += 1
            return
        self._publish(stamp_ns, out)

    def _compute(self, stamp_ns: int, msgs: dict[str, Any]) -> ControllerOutput | None:
        stage = self.stage
        n1 = stage.params.preview_samples + 1
        try:
            ref = zmp_reference_from_cloud(msgs["/walk/zmp_reference"], n1)
            self._last_ref = ref
        except ValueError as exc:
            self.counters["bad_reference"] += 1
            self.log.warning("reference", f"reference rejected: {exc}")
            if self._last_ref is None:
                return None
            ref = np.vstack([self._last_ref[1:], self._last_ref[-1:]])  # previous, shifted
            self._last_ref = ref
        try:
            timeline = self._timelines.get(msgs["/walk/footsteps"], stage.params.dt)
            # the swinging sole of sample k: where the targets of tick k-1 put it
            feet, planned = stage.feet(
                sample_of(stamp_ns, stage.params.dt),
                timeline,
                self._targets.get(stamp_ns - self._dt_ns),
            )
            if planned:
                self.counters["swing_pose_from_footsteps"] += 1
            self._last_feet = feet
        except ValueError as exc:
            self.counters["bad_footsteps"] += 1
            self.log.warning("footsteps", f"footsteps rejected: {exc}")
            if self._last_feet is None:
                return None
        feet = self._last_feet
        meas, bad = measurement_from_msgs(
            msgs["/joint_states"], msgs["/imu"], msgs["/fsr/raw"], tuple(stage.kin.joint_limits)
        )
        for name in bad:
            key = "bad_" + name
            self.counters[key] += 1
            self.log.warning(key, f"non-finite {name} at {stamp_ns} ns: not measured this tick")
        try:
            out = stage.step_sample(ref, feet, meas)
        except ValueError as exc:  # the controller leaves its state unchanged
            self.counters["step_errors"] += 1
            self.log.warning("step", f"controller step failed ({exc}); open loop this tick")
            try:
                out = stage.step_sample(ref, feet, None)
            except ValueError:
                return None
        if not np.all(np.isfinite(out.state_next)):  # pragma: no cover - the core guards this
            self.counters["step_errors"] += 1
            return None
        return out

    # ------------------------------------------------------------------ output
    def _publish(self, stamp_ns: int, out: ControllerOutput) -> None:
        stamp = ns_to_time(stamp_ns)
        cz = self.stage.params.com_height
        x = out.state_next
        msgs: list[tuple[Any, Any]] = [(self.pub_state, controller_state_cdr(stamp_ns, out))]
        # plot topics: built only when someone subscribes (each costs a message per tick)
        if self.pub_com.get_subscription_count():
            msgs.append((self.pub_com, point_msg(stamp, x[0, 0], x[0, 1], cz)))
        if self.pub_zmp.get_subscription_count():
            msgs.append((self.pub_zmp, point_msg(stamp, x[2, 0], x[2, 1], 0.0)))
        if self.pub_zmp_meas.get_subscription_count() and np.all(np.isfinite(out.measured_zmp)):
            msgs.append((self.pub_zmp_meas, point_msg(stamp, *out.measured_zmp, 0.0)))
        self.outputs.send(stamp_ns, msgs)
        trace.mark("zmp_controller.out", stamp_ns)
        self.last_output = out
        if self.outputs.diagnostics_due(stamp_ns):
            self.publish_diagnostics(stamp_ns)

    def diagnostics(self) -> dict[str, Any]:
        """Counters, synchronizer counters and compute-time statistics [ms]."""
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
        self.get_logger().info(f"zmp_controller: {self.diagnostics()}")
        super().destroy_node()


NODE_CLASS = ZmpControllerNode


def main(args: list[str] | None = None) -> int:
    return run_node(ZmpControllerNode, args)


if __name__ == "__main__":
    import sys

    sys.exit(main())
