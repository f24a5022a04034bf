"""``pattern_generator`` node: velocity command → footsteps (5.1) → reference ZMP (5.2).

Per lockstep tick k (``k = round(t / dt)`` of the ``/clock`` stamp) it calls
:meth:`PatternStage.tick` with the filtered ``/cmd_vel`` (:class:`VelocityCommandFilter`:
limits ``cmd_limits.*``, NaN/inf rejected, no valid command for ``cmd_limits.timeout`` → zero
→ the walk stops with the feet side by side) and publishes, stamped t_k:

- ``/walk/zmp_reference`` (``sensor_msgs/PointCloud2``, N+1 float64 points, samples k..k+N),
- ``/walk/footsteps`` (``nav_msgs/Path``, foot keyframes + phase marks, see
  :mod:`walk_control.core.foot_timeline`),
- ``/walk/support_phase`` (``std_msgs/String``: ``double``/``single_left``/``single_right``/
  ``stand`` at sample k), ``/walk/markers`` (RViz, every ``markers_every`` ticks) — these
  two only while they have a subscriber,
- ``/diagnostics`` (every second of sim time: the counters below).

Lockstep (docs/contracts.md): after publishing tick k−1 it plans tick k only when it has ``/clock``
t_k **and** ``/walk/step_modification`` t_{k−1} (applied first: the footstep and all later
ones move, 4.8–4.10), or after ``modification_timeout`` wall seconds (counted, logged). It
waits only once the chain runs (a ``/walk/step_modification`` has been received), so the node
also runs alone. With ``plan_ahead`` (default) the modification t_{k−1} alone is enough:
tick k is planned before ``/clock`` t_k comes (which then only counts ``planned_ahead``), so
the reference and footsteps of t_k wait at the controller when the sensors of t_k arrive and
the pattern generator is off the sensor-to-command path. Tick 0 and the first ticks after a
restart wait for their clock. A re-published ``/clock`` t_k (bridge watchdog) re-publishes
tick k's messages; a clock going backwards restarts the plan (simulation reset).

Counters (``node.counters``, also on ``/diagnostics``): ``ticks``, ``planned_ahead``,
``republished``, ``restarts``, ``cmd_received``, ``cmd_rejected`` (NaN/inf), ``cmd_clamped``
(beyond the limits), ``cmd_dropped_on_restart`` (the old run's stamped commands),
``cmd_timeouts``, ``modification_timeouts``, ``modifications_applied``,
``modifications_refused``, ``modifications_late``, ``modifications_duplicate``,
``retimes_applied``, ``retimes_refused`` (catching steps), ``bad_modification_msgs``,
``plan_errors``.

Start gate (``start_ready_ticks``, the real-time overlay; docs/operations.md): until
``/joint_commands`` of that many ticks in a row were seen (the chain commands the robot) the
command is taken as zero and the plan stands (``start_held``); 0 (default, lockstep): off.

The start of a walk and every command change enter the reference at the far end of the
preview window: the pattern generator commits every segment that begins within
``commit_samples`` (default N + 1) samples, so a START begins ``commit_samples`` after the
command arrives (``test_planner_stages.py``: no in-window reference sample ever changes).
"""

from __future__ import annotations

import bisect
import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, ClassVar

from geometry_msgs.msg import Twist, TwistStamped
from nav_msgs.msg import Path
from rosgraph_msgs.msg import Clock as ClockMsg
from sensor_msgs.msg import JointState, PointCloud2
from std_msgs.msg import Header, String
from visualization_msgs.msg import MarkerArray

from walk_control.core.params import require_int_at_least, require_nonnegative
from walk_control.core.pattern_generator import PatternParams
from walk_control.core.stages import ModificationRefusedError, PatternStage, WalkParams
from walk_control.core.velocity_command import VelocityCommandFilter, VelocityCommandParams
from walk_control.core.zmp_reference import ZmpParams
from walk_control.nodes.common import (
    LOCKSTEP_QOS,
    RELIABLE_QOS,
    config_defaults,
    declare_dataclass_parameters,
    run_node,
)
from walk_control.nodes.lockstep import Input, LockstepNode, Outputs
from walk_control.nodes.sync import StartGate
from walk_control.nodes.wire.cdr import is_little_endian, read_stamp_ns
from walk_control.nodes.wire.footsteps import FootstepsCache, timeline_to_path
from walk_control.nodes.wire.markers import markers_msg
from walk_control.nodes.wire.pattern_state import (
    PATTERN_STATE_TOPIC,
    pattern_state_from_msg,
    pattern_state_msg,
)
from walk_control.nodes.wire.stamps import dt_ns, sample_of, sample_time, stamp_to_ns
from walk_control.nodes.wire.step_modification import (
    modifications_from_path,
    retimes_from_path,
)
from walk_control.nodes.wire.zmp_reference import zmp_reference_to_cloud

NODE_NAME = "pattern_generator"
DIAGNOSTICS_PERIOD = 100  # ticks (1 s of sim time at dt = 0.01)


@dataclass(frozen=True)
class PatternNodeParams:
    """Node-level parameters (the planner's are :class:`PatternParams`, ``zmp.*``)."""

    preview_samples: int = field(
        default=100, metadata={"range": (1, 100000), "doc": "N (shared /**)", "read_only": True}
    )
    cmd_vel_stamped: bool = field(
        default=False,
        metadata={
            "doc": "/cmd_vel is geometry_msgs/TwistStamped; a non-zero stamp is the time the "
            "command takes effect (deterministic in lockstep)",
            "read_only": True,
        },
    )
    wait_for_commands: bool = field(
        default=False,
        metadata={
            "doc": "lockstep command stream: plan t_k only once a stamped /cmd_vel with stamp "
            ">= t_k arrived (needs cmd_vel_stamped and a command every tick, as the demo driver "
            "and bag replay send; makes runs repeatable under any load; wall timeout as for "
            "the modification)",
        },
    )
    wait_for_modification: bool = field(
        default=True, metadata={"doc": "plan t_k only after /walk/step_modification t_(k-1)"}
    )
    plan_ahead: bool = field(
        default=True,
        metadata={
            "doc": "plan t_k as soon as /walk/step_modification t_(k-1) is in, before /clock "
            "t_k: the reference is then waiting at the controller when the sensors come (the "
            "pattern generator leaves the sensor-to-command chain)",
        },
    )
    modification_timeout: float = field(
        default=1.0,
        metadata={"range": (0.0, 3600.0), "doc": "[s wall] give up waiting for the modification"},
    )
    markers_every: int = field(
        default=10, metadata={"range": (0, 100000), "doc": "/walk/markers every n ticks (0: off)"}
    )
    step_in_place: bool = field(
        default=False,
        metadata={"doc": "keep stepping at zero speed while commands arrive (6.5 pendulum)"},
    )
    start_ready_ticks: int = field(
        default=0,
        metadata={
            "range": (0, 100000),
            "doc": "stand (command taken as zero) until /joint_commands of this many ticks in "
            "a row were seen: the chain commands the robot (real time; 0: off, lockstep)",
            "read_only": True,
        },
    )

    def __post_init__(self) -> None:
        require_int_at_least("preview_samples", self.preview_samples, 1)
        require_int_at_least("start_ready_ticks", self.start_ready_ticks, 0)
        require_nonnegative("modification_timeout", self.modification_timeout)
        require_int_at_least("markers_every", self.markers_every, 0)


#: After a restart (``/sim/reset``) only stamped commands within this window of the new run's
#: first tick can be the new run's: the rest of the queue is the old run's (a command carries
#: no run id, and the new run's first commands may arrive before the node sees the reset).
RESTART_COMMAND_WINDOW_NS = 500_000_000


class PatternGeneratorNode(LockstepNode):
    """See the module docstring; ``stage`` (:class:`PatternStage`) and ``filter`` are public."""

    extra_waits = ("command",)
    extra_wait_topics: ClassVar[Mapping[str, str]] = {"command": "/cmd_vel"}

    def __init__(self, **kwargs: Any) -> None:
        counters = (
            "cmd_received",
            "cmd_scheduled",
            "cmd_late",
            "cmd_dropped_on_restart",
            "modifications_applied",
            "modifications_refused",
            "modifications_late",
            "modifications_duplicate",
            "retimes_applied",
            "retimes_refused",
            "bad_modification_msgs",
            "plan_errors",
            "start_held",
        )
        normal = ("cmd_received", "cmd_accepted", "modifications_applied")
        super().__init__(NODE_NAME, counters=counters, normal=normal, **kwargs)
        defaults = config_defaults(NODE_NAME, ["controller.yaml", "walk.yaml"])
        self.node_params = declare_dataclass_parameters(
            self, PatternNodeParams, defaults=defaults, on_change=self._on_node_params
        ).value
        n = self.node_params.preview_samples
        fixed = [f.name for f in dataclasses.fields(PatternParams)]
        pattern = declare_dataclass_parameters(
            self, PatternParams, defaults=defaults, read_only=fixed
        ).value
        if pattern.horizon_samples < n + 1:
            pattern = dataclasses.replace(pattern, horizon_samples=n + 1)
        zmp = declare_dataclass_parameters(
            self,
            ZmpParams,
            defaults=defaults,
            prefix="zmp.",
            read_only=[f.name for f in dataclasses.fields(ZmpParams)],
        ).value
        cmd = declare_dataclass_parameters(
            self,
            VelocityCommandParams,
            defaults=defaults,
            prefix="cmd_limits.",
            on_change=self._on_cmd_limits,
        ).value
        self.dt = pattern.dt
        self.planner_params = WalkParams(
            pattern=pattern,
            zmp=zmp,
            preview_samples=n,
            com_height=float(defaults.get("com_height", 0.26)),
        )
        # the filter rate-limits its own warnings (cmd_limits.warn_period)
        self.filter = VelocityCommandFilter(cmd, warn=self.get_logger().warning)
        self.stage = PatternStage(self.planner_params)
        if pattern.commit_samples < n + 1:
            self.get_logger().warning(
                f"commit_samples={pattern.commit_samples} < preview_samples + 1 = {n + 1}: a "
                "command can change the reference inside the preview window"
            )
        self._mod_k: int | None = None  # last tick whose /walk/step_modification was applied
        self._t_clock = 0.0
        self._t_filter = 0.0  # time of the last scheduled command given to the filter
        self._steps_cache = FootstepsCache()
        self.pub_ref = self.create_publisher(PointCloud2, "/walk/zmp_reference", LOCKSTEP_QOS)
        self.pub_steps = self.create_publisher(Path, "/walk/footsteps", LOCKSTEP_QOS)
        self.pub_phase = self.create_publisher(String, "/walk/support_phase", RELIABLE_QOS)
        self.pub_markers = self.create_publisher(MarkerArray, "/walk/markers", RELIABLE_QOS)
        # the plan for a restarted successor (kept by the other nodes), sent when it changes
        self.pub_state = self.create_publisher(Header, PATTERN_STATE_TOPIC, LOCKSTEP_QOS)
        self._state_key: tuple | None = None
        # stamped commands wait here until the tick of their stamp is planned: (ns, seq, twist)
        self._cmd_queue: list[tuple[int, int, Twist]] = []
        self._cmd_seq = 0
        self._cmd_max_ns = -1  # newest command stamp received (wait_for_commands)
        if self.node_params.cmd_vel_stamped:
            self.create_subscription(TwistStamped, "/cmd_vel", self._on_cmd_stamped, RELIABLE_QOS)
        else:
            self.create_subscription(Twist, "/cmd_vel", self._on_cmd, RELIABLE_QOS)
        self._apply_node_params()
        # the start gate (real time): no walk before the chain commands the robot
        self.start_gate = StartGate(self.node_params.start_ready_ticks, dt_ns(self.dt))
        self._gate_sub: Any = None
        self._arm_start_gate()
        inputs = (
            Input("/clock", ClockMsg, restart=True, stamp=_clock_stamp),
            Input(
                "/walk/step_modification",
                Path,
                previous="modification",
                check=self._check_modification,
                bad="bad_modification_msgs",
            ),
        )
        p = self.node_params
        self.listen(inputs, dt=self.dt, fire_ahead=p.plan_ahead, ahead_counter="planned_ahead")

    def _check_modification(self, msg: Path) -> None:
        modifications_from_path(msg, self.dt)  # ValueError

    # ------------------------------------------------------------------ parameters
    def _on_cmd_limits(self, value: VelocityCommandParams) -> None:
        self.filter.params = value
        self.get_logger().info(f"cmd_limits changed: {value}")

    def _on_node_params(self, value: PatternNodeParams) -> None:
        self.node_params = value
        self._apply_node_params()

    def _apply_node_params(self) -> None:
        p = self.node_params
        self.wait_timeout = p.modification_timeout
        self.wait_for_previous = p.wait_for_modification
        self.fire_ahead = p.plan_ahead

    # ------------------------------------------------------------------ start gate
    def _arm_start_gate(self) -> None:
        """Close the gate; while closed, read the stamps of ``/joint_commands`` (raw bytes:
        only the stamp), unsubscribed once it opens."""
        self.start_gate.reset()
        if self.start_gate.open or self._gate_sub is not None:
            return
        self._gate_sub = self.create_subscription(
            JointState, "/joint_commands", self._on_joint_commands, LOCKSTEP_QOS, raw=True
        )

    def _on_joint_commands(self, data: bytes) -> None:
        if self.start_gate.open or not is_little_endian(data) or len(data) < 12:
            return
        if self.start_gate.observe(read_stamp_ns(data)):
            t = (self.start_gate.opened_at or 0) * 1e-9
            self.get_logger().info(
                f"the walk commands the robot ({self.start_gate.ready_ticks} ticks of "
                f"/joint_commands up to t = {t:.2f} s): walk commands apply"
            )
            self._open_start_gate(self.start_gate.opened_at or 0)

    def _open_start_gate(self, stamp_ns: int) -> None:
        if not self.start_gate.open:
            self.start_gate.open_at(stamp_ns)
        sub, self._gate_sub = self._gate_sub, None
        if sub is not None:
            self.destroy_subscription(sub)

    # ------------------------------------------------------------------ commands
    def _on_cmd(self, tw: Twist) -> None:
        self.counters["cmd_received"] += 1
        self.filter.update(self._t_clock, tw.linear.x, tw.linear.y, tw.angular.z)

    def _on_cmd_stamped(self, msg: TwistStamped) -> None:
        """A stamped command takes effect at the first planned tick ≥ its stamp (zero stamp:
        on arrival). Arrival order across topics then cannot change the walk: lockstep runs
        and sim-time bag replays are repeatable when commands are sent ahead of their time."""
        ns = stamp_to_ns(msg.header.stamp)
        self.mark_received("/cmd_vel")
        if ns == 0:
            self._on_cmd(msg.twist)
            return
        self.counters["cmd_received"] += 1
        tw = msg.twist
        if not all(math.isfinite(v) for v in (tw.linear.x, tw.linear.y, tw.angular.z)):
            # rejected on arrival (counted and logged by the filter, which keeps its command):
            # queued, it would count as the command of its tick — a forged one stamped ahead
            # ended the wait for the real ones (wait_for_commands) and the walk depended on
            # the load (docs/contracts.md, Rejection rules)
            self.filter.update(self._t_filter, tw.linear.x, tw.linear.y, tw.angular.z)
            return
        if not self._stamp_ok("/cmd_vel", ns):
            return  # negative, or more than STAMP_WINDOW_TICKS ahead (counted, logged)
        if self._last_planned_ns is not None and ns <= self._last_planned_ns:
            self.counters["cmd_late"] += 1  # its tick is already planned: applies next tick
        self._cmd_seq += 1
        bisect.insort(self._cmd_queue, (ns, self._cmd_seq, msg.twist), key=lambda e: e[:2])
        self._cmd_max_ns = max(self._cmd_max_ns, ns)
        if self.node_params.wait_for_commands:
            self.retry()

    @property
    def _last_planned_ns(self) -> int | None:
        return max(self._sent) if self._sent else None

    def _apply_scheduled_commands(self, k: int) -> None:
        t_ns = k * dt_ns(self.dt)
        while self._cmd_queue and self._cmd_queue[0][0] <= t_ns:
            ns, _, tw = self._cmd_queue.pop(0)
            self.counters["cmd_scheduled"] += 1
            t_cmd = max(ns * 1e-9, self._t_filter)
            self._t_filter = t_cmd
            self.filter.update(t_cmd, tw.linear.x, tw.linear.y, tw.angular.z)

    def missing(self, stamp_ns: int) -> list[str]:
        """A lockstep command stream (``wait_for_commands``): tick t_k waits for a command
        stamped >= t_k."""
        p = self.node_params
        if p.wait_for_commands and p.cmd_vel_stamped and self._cmd_max_ns < stamp_ns:
            return ["command"]
        return []

    # ------------------------------------------------------------------ lockstep hooks
    def on_restart(self, stamp_ns: int) -> None:
        self.stage = PatternStage(self.planner_params)
        self._arm_start_gate()  # a new run: the chain shows itself again
        self.filter.reset()
        self._mod_k = None
        self._t_filter = 0.0
        # commands stamped before the new time are from the old run, and so are those stamped
        # too far past it to have been sent for the new run yet (a driver sends a few ticks
        # ahead, driver.CMD_LEAD_TICKS; the old run's queue ends near its last tick)
        horizon = stamp_ns + RESTART_COMMAND_WINDOW_NS
        kept = [e for e in self._cmd_queue if stamp_ns <= e[0] <= horizon]
        self.counters["cmd_dropped_on_restart"] += len(self._cmd_queue) - len(kept)
        self._cmd_queue = kept
        self._cmd_max_ns = max((e[0] for e in self._cmd_queue), default=-1)

    # ------------------------------------------------------------------ joining a walk
    def take_over_missing(self, stamp_ns: int) -> str | None:
        assert self.handover is not None
        lo = self._epoch_start_ns or 0
        if not self.handover.messages(PATTERN_STATE_TOPIC, lo, stamp_ns - self.dt_ns):
            return f"no {PATTERN_STATE_TOPIC} of this run kept"
        return None

    def take_over(self, stamp_ns: int) -> str:
        """The plan of the newest kept pattern state (PatternStage.take_over), then the
        modifications decided after it and the stamped commands that were queued."""
        assert self.handover is not None
        lo, prev = self._epoch_start_ns or 0, stamp_ns - self.dt_ns
        s_ns, msg = self.handover.messages(PATTERN_STATE_TOPIC, lo, prev)[-1]
        _, state = pattern_state_from_msg(msg)  # ValueError
        self.stage.take_over(state.get("stage", {}))  # ValueError, stage unchanged
        self._mod_k = None
        mods = self.handover.messages("/walk/step_modification", s_ns, prev)
        for _, m in mods:  # the snapshot of tick s contains the modifications before s
            self._apply_modifications(m)
        # the filtered command it walked with, until a new one comes or it times out (the
        # stamped commands it had queued are lost: a change among them is applied when the
        # next one sent comes, at most driver.CMD_LEAD_TICKS late)
        v = [float(x) for x in state.get("command", (0.0, 0.0, 0.0))]
        self.filter.update(s_ns * 1e-9, *v)
        self._open_start_gate(stamp_ns)  # the walk runs: the chain commands the robot
        return (
            f"the plan of tick {s_ns * 1e-9:.2f} s, {len(mods)} step-modification messages, "
            f"its command {tuple(round(x, 3) for x in v)}"
        )

    def _state_output(
        self, stamp_ns: int, cmd: tuple[float, float, float], walk: bool | None
    ) -> Outputs:
        """``/walk/pattern_state`` when the plan or the command changed since the last one."""
        key = (self.stage.pattern.revision, cmd, walk, id(self.stage.pattern))
        if key == self._state_key:
            return []
        self._state_key = key
        state = {"stage": self.stage.snapshot(), "command": list(cmd)}
        return [(self.pub_state, pattern_state_msg(stamp_ns, state))]

    def on_late_previous(self, topic: str, stamp_ns: int, msg: Any) -> None:
        self._apply_modifications(msg)

    def _apply_modifications(self, msg: Path) -> None:
        """The swing leg's Fig. 5.5 decision of tick k_m: move the footsteps it names."""
        k_m = sample_of(msg.header.stamp, self.dt)
        if self._mod_k is not None and k_m <= self._mod_k:
            self.counters["modifications_duplicate"] += 1
            return
        try:
            mods = modifications_from_path(msg, self.dt)
            retimes = retimes_from_path(msg, self.dt)
        except ValueError as exc:
            self.counters["bad_modification_msgs"] += 1
            self.log.warning("bad_mod", f"step_modification rejected: {exc}")
            mods, retimes = [], []
        last = self._last_planned_ns
        if mods and last is not None and k_m < sample_of(last, self.dt):
            self.counters["modifications_late"] += 1
            self.log.warning("late_mod", f"step modification of tick {k_m} arrived late")
        for side, k_td, xy in mods:
            try:
                self.stage.apply_modification(side, k_td, xy)
                self.counters["modifications_applied"] += 1
            except ModificationRefusedError as exc:
                self.counters["modifications_refused"] += 1
                self.log.warning("refused_mod", f"step modification refused: {exc}")
        for side, k_td, lo, td in retimes:  # catching steps, after the modifications
            try:
                self.stage.retime(side, k_td, lo, td)
                self.counters["retimes_applied"] += 1
            except ModificationRefusedError as exc:
                self.counters["retimes_refused"] += 1
                self.log.warning("refused_mod", f"re-timing refused: {exc}")
        self._mod_k = k_m

    def extra_diagnostics(self) -> dict[str, int]:
        """The command filter's counters (``cmd_rejected``: NaN/inf, ``cmd_clamped``: beyond
        the limits, ``cmd_timeouts``)."""
        c = self.filter.counters
        return dict(
            cmd_accepted=c.accepted,
            cmd_rejected=c.rejected,
            cmd_clamped=c.clamped,
            cmd_timeouts=c.timeouts,
            cmd_clamped_v_x=c.clamped_axes["v_x"],
            cmd_clamped_v_y=c.clamped_axes["v_y"],
            cmd_clamped_omega=c.clamped_axes["omega"],
        )

    # ------------------------------------------------------------------ the tick
    def compute(self, stamp_ns: int, msgs: dict[str, Any]) -> Outputs | None:
        k = sample_of(stamp_ns, self.dt)
        self._t_clock = max(self._t_clock, k * self.dt)
        mod = msgs.get("/walk/step_modification")
        if mod is not None:  # the modification of the last planned tick, applied first
            self._apply_modifications(mod)
        self._apply_scheduled_commands(k)
        cmd = self.filter.current(k * self.dt)
        walk = True if self.node_params.step_in_place and not cmd.timed_out else None
        v = (cmd.v_x, cmd.v_y, cmd.omega)
        if self.fallen:  # no more steps: the plan comes to a stand (until /sim/reset)
            v, walk = (0.0, 0.0, 0.0), None
        elif not self.start_gate.open:  # the chain does not command the robot yet: stand
            if v != (0.0, 0.0, 0.0) or walk:
                self.counters["start_held"] += 1
                self.log.warning(
                    "start_held",
                    "walk command held: no /joint_commands of "
                    f"{self.start_gate.ready_ticks} ticks in a row yet (the chain is not up)",
                )
            v, walk = (0.0, 0.0, 0.0), None
        try:
            ref, timeline = self.stage.tick(k, v, walk)
        except ValueError as exc:  # the core refuses (e.g. time went backwards): skip the tick
            self.counters["plan_errors"] += 1
            self.log.warning("plan", f"tick {k} not planned: {exc}")
            return None
        stamp = sample_time(k, self.dt)
        out: Outputs = [
            (self.pub_ref, zmp_reference_to_cloud(ref, stamp)),
            (self.pub_steps, timeline_to_path(timeline, self.dt, stamp, self._steps_cache)),
            *self._state_output(stamp_ns, v, walk),
        ]
        if self.pub_phase.get_subscription_count():  # monitors only: skip if unread
            out.append((self.pub_phase, String(data=self.stage.phase_name(k))))
        every = self.node_params.markers_every
        if every and k % every == 0 and self.pub_markers.get_subscription_count():
            out.append((self.pub_markers, markers_msg(timeline, ref, stamp)))
        return out


def _clock_stamp(msg: ClockMsg) -> Any:
    return msg.clock


NODE_CLASS = PatternGeneratorNode


def main(args: list[str] | None = None) -> int:
    return run_node(PatternGeneratorNode, args)


if __name__ == "__main__":
    import sys

    sys.exit(main())
