"""``swing_leg`` node: swing trajectories (5.4), step modification (Fig. 5.5), orientation (5.5).

Per lockstep tick k (:class:`~walk_control.nodes.lockstep.LockstepNode`) it takes
``/walk/controller_state`` (x̂_{k+1}, e_k), ``/walk/footsteps`` and ``/imu`` (torso tilt) of
stamp t_k, calls :meth:`SwingLegStage.step` (``k = round(t_k / dt)``) and publishes, stamped
t_k:

- ``/walk/foot_targets`` (``geometry_msgs/PoseArray``), first (ik is on the sensor-to-command
  path): left sole, right sole (sample k+1, world, after the orientation controller), CoM
  target (x̂_{k+1} CoM, height ``c_z`` lowered per 5.5) with the torso orientation target
  (upright, yaw = mean feet yaw);
- ``/walk/step_modification`` (``nav_msgs/Path``, every tick; empty ``poses`` = none): the new
  world target of the footstep chosen by Fig. 5.5 (``m = G_{e,t0} e_T``, eq. 4.30; ``e_T``
  from the deviation of the message's IMU CoM from its model CoM,
  :mod:`walk_control.core.tipping`, or ``e_k`` with ``tipping.enabled: false``), for the
  pattern generator to apply before it plans tick k+1.

The ``G_e`` table is designed at start-up from the controller weights of
``config/controller.yaml`` (section ``zmp_controller``) with this node's ``dt``,
``com_height`` and ``preview_samples``. Parameters: :class:`SwingParams`,
``step_modification.*`` (:class:`StepModificationParams`; ``step_modification.enabled`` turns
Fig. 5.5 on/off), ``orientation.*`` (:class:`OrientationParams`), ``tipping.*``
(:class:`TippingParams`; ``measurement_delay`` from ``/**``), ``sole_height.*``
(:class:`SoleHeightParams`: the soles' height difference from the ``/imu`` roll over the
gait cycle, whatever ``use_imu_tilt`` says), ``sole_pitch.*`` (:class:`SolePitchParams`: the
ground's pitch under the feet from the ``/imu`` pitch, likewise), all changeable at run time
(validated); ``use_imu_tilt`` feeds the measured tilt to the orientation controller (off: no
compensation, as :func:`walk_control.walk_loop.run_walk` with ``use_imu_tilt=False``).

Bad input: an unusable footsteps message → the last good timeline is used (it covers the
horizon); unusable controller state → no modification this tick, the last CoM target; a bad
IMU → no tilt this tick. Everything counted (``counters``, ``/diagnostics``), rate-limited
warnings. A re-published tick re-sends its answer; a stamp going back on the footsteps
restarts.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
from geometry_msgs.msg import PoseArray
from nav_msgs.msg import Path
from sensor_msgs.msg import Imu, JointState

from walk_control.core.catch_step import CatchStepParams
from walk_control.core.foot_timeline import FootTimeline
from walk_control.core.orientation import OrientationParams
from walk_control.core.params import require_int_at_least, require_positive
from walk_control.core.pattern_generator import PatternParams
from walk_control.core.preview_control import design, load_controller_params
from walk_control.core.sole_height import SoleHeightParams
from walk_control.core.sole_pitch import SolePitchParams
from walk_control.core.stages import SwingLegStage, WalkParams
from walk_control.core.step_modification import StepModificationParams
from walk_control.core.swing_trajectory import SwingParams, SwingShape
from walk_control.core.tipping import TippingParams
from walk_control.nodes.common import (
    LOCKSTEP_QOS,
    config_defaults,
    declare_dataclass_parameters,
    run_node,
)
from walk_control.nodes.lockstep import Input, LockstepNode, Outputs
from walk_control.nodes.wire.cdr import path_msg_cdr
from walk_control.nodes.wire.controller_state import (
    check_controller_state,
    controller_error_from_msg,
    controller_footstep_from_msg,
    controller_imu_com_from_msg,
)
from walk_control.nodes.wire.decode import imu_from_cdr, joint_state_from_cdr
from walk_control.nodes.wire.foot_targets import foot_targets_cdr
from walk_control.nodes.wire.footsteps import RawFootsteps, TimelineCache
from walk_control.nodes.wire.ranges import imu_problem
from walk_control.nodes.wire.sensors import tilt_from_imu
from walk_control.nodes.wire.stamps import ns_to_time, sample_of
from walk_control.nodes.wire.step_modification import modifications_to_path

NODE_NAME = "swing_leg"
TOPICS = ("/walk/controller_state", "/walk/footsteps", "/imu")


@dataclass(frozen=True)
class SwingNodeParams:
    """Node-level parameters; ``dt``, ``com_height``, ``preview_samples`` come from ``/**``."""

    dt: float = field(default=0.01, metadata={"doc": "[s] control period", "read_only": True})
    com_height: float = field(default=0.26, metadata={"doc": "[m] c_z", "read_only": True})
    preview_samples: int = field(default=100, metadata={"doc": "N", "read_only": True})
    measurement_delay: int = field(
        default=0,
        metadata={"doc": "[ticks] sensors' lag behind the model (tipping)", "read_only": True},
    )
    use_imu_tilt: bool = field(
        default=True, metadata={"doc": "feed the /imu tilt to the orientation controller (5.5)"}
    )

    def __post_init__(self) -> None:
        require_positive("dt", self.dt)
        require_positive("com_height", self.com_height)
        require_int_at_least("preview_samples", self.preview_samples, 1)
        require_int_at_least("measurement_delay", self.measurement_delay, 0)


class SwingLegNode(LockstepNode):
    """See the module docstring; ``stage`` and ``last_output`` are public."""

    def __init__(self, **kwargs: Any) -> None:
        inputs = (
            Input(
                "/walk/controller_state",
                JointState,
                wrap=joint_state_from_cdr,  # typed inputs read from their bytes (wire.decode)
                check=check_controller_state,
                bad="bad_controller_state",
            ),
            Input(
                "/walk/footsteps",
                Path,
                wrap=RawFootsteps,
                restart=True,
                check=self._check_footsteps,
                bad="bad_footsteps",
            ),
            Input("/imu", Imu, wrap=imu_from_cdr, check=imu_problem, bad="bad_imu"),
        )
        counters = (
            "modifications",
            "bad_footsteps",
            "bad_controller_state",
            "bad_imu",
            "bad_imu_com",  # ticks whose IMU CoM the tipping observer could not use (no e_T)
        )
        normal = ("modifications", "sync_received", "sync_fired")
        super().__init__(NODE_NAME, counters=counters, normal=normal, **kwargs)
        defaults = config_defaults(NODE_NAME, ["controller.yaml", "walk.yaml"])
        self.node_params = declare_dataclass_parameters(
            self, SwingNodeParams, defaults=defaults, on_change=self._on_node_params
        ).value
        swing = declare_dataclass_parameters(
            self, SwingParams, defaults=defaults, on_change=self._on_swing
        ).value
        modification = declare_dataclass_parameters(
            self,
            StepModificationParams,
            defaults=defaults,
            prefix="step_modification.",
            on_change=self._on_modification_params,
        ).value
        orientation = declare_dataclass_parameters(
            self,
            OrientationParams,
            defaults=defaults,
            prefix="orientation.",
            on_change=self._on_orientation,
        ).value
        tipping = declare_dataclass_parameters(
            self, TippingParams, defaults=defaults, prefix="tipping.", on_change=self._on_tipping
        ).value
        catch = declare_dataclass_parameters(
            self,
            CatchStepParams,
            defaults=defaults,
            prefix="catch_step.",
            on_change=self._on_catch,
        ).value
        sole_height = declare_dataclass_parameters(
            self,
            SoleHeightParams,
            defaults=defaults,
            prefix="sole_height.",
            on_change=self._on_sole_height,
        ).value
        sole_pitch = declare_dataclass_parameters(
            self,
            SolePitchParams,
            defaults=defaults,
            prefix="sole_pitch.",
            on_change=self._on_sole_pitch,
        ).value
        p = self.node_params
        self.dt = p.dt
        ctrl = load_controller_params(
            overrides={
                "dt": p.dt,
                "com_height": p.com_height,
                "preview_samples": p.preview_samples,
            }
        )
        self.planner_params = WalkParams(
            pattern=PatternParams(dt=p.dt, horizon_samples=p.preview_samples + 1),
            swing=swing,
            modification=modification,
            orientation=orientation,
            tipping=tipping,
            catch=catch,
            sole_height=sole_height,
            sole_pitch=sole_pitch,
            preview_samples=p.preview_samples,
            com_height=p.com_height,
            gravity=ctrl.gravity,
            measurement_delay=p.measurement_delay,
        )
        self.gain_table = design(ctrl).G_e
        self.stage = SwingLegStage(self.planner_params, self.gain_table)
        self._timeline: FootTimeline | None = None
        self._timelines = TimelineCache()  # rebuilt only when the keyframes change
        self._com: np.ndarray | None = None
        self._tipping_rejected = 0  # the stage's count already in ``bad_imu_com``
        self.last_output = None
        self.pub_mod = self.create_publisher(Path, "/walk/step_modification", LOCKSTEP_QOS)
        self.pub_targets = self.create_publisher(PoseArray, "/walk/foot_targets", LOCKSTEP_QOS)
        self.listen(inputs, dt=p.dt)

    def _check_footsteps(self, msg: RawFootsteps) -> None:
        self._timelines.get(msg, self.dt)  # ValueError; compute hits the cache

    # ------------------------------------------------------------------ parameters
    def _on_node_params(self, value: SwingNodeParams) -> None:
        self.node_params = value

    def _on_swing(self, value: SwingParams) -> None:
        self.stage.shape = SwingShape(value)  # new swings; those in the air keep theirs

    def _on_modification_params(self, value: StepModificationParams) -> None:
        self.stage.modifier.params = value

    def _on_orientation(self, value: OrientationParams) -> None:
        self.stage.orientation.params = value

    def _on_tipping(self, value: TippingParams) -> None:
        self.stage.tipping.params = value

    def _on_catch(self, value: CatchStepParams) -> None:
        self.planner_params = replace(self.planner_params, catch=value)
        self.stage.params = replace(self.stage.params, catch=value)

    def _on_sole_height(self, value: SoleHeightParams) -> None:
        self.stage.sole_height.params = value

    def _on_sole_pitch(self, value: SolePitchParams) -> None:
        self.stage.sole_pitch.params = value

    def on_restart(self, stamp_ns: int) -> None:
        self.stage = SwingLegStage(self.planner_params, self.gain_table)
        self._timeline = None
        self._timelines = TimelineCache()
        self._com = None
        self._tipping_rejected = 0

    # ------------------------------------------------------------------ the tick
    def compute(self, stamp_ns: int, msgs: dict[str, Any]) -> Outputs | None:
        k = sample_of(stamp_ns, self.dt)
        try:
            self._timeline = self._timelines.get(msgs["/walk/footsteps"], self.dt)
        except ValueError as exc:
            self.counters["bad_footsteps"] += 1
            self.log.warning("footsteps", f"footsteps rejected ({exc}); using the last ones")
        if self._timeline is None:
            return None
        error, footstep, adapts, imu_com, model_com = None, None, False, None, None
        try:
            state = msgs["/walk/controller_state"]
            error, x_next = controller_error_from_msg(state)
            adapts, footstep = controller_footstep_from_msg(state)
            imu_com, model_com = controller_imu_com_from_msg(state), x_next[0]
            self._com = x_next[0].copy()
        except ValueError as exc:
            self.counters["bad_controller_state"] += 1
            self.log.warning("state", f"controller state rejected ({exc})")
        if self._com is None:
            return None
        tilt = None
        if self.node_params.use_imu_tilt:
            tilt = tilt_from_imu(msgs["/imu"])
            if tilt is None:
                self.counters["bad_imu"] += 1
                self.log.warning("imu", "imu orientation unusable: no tilt compensation")
                tilt = (0.0, 0.0)
        # the sole-height and sole-pitch estimates read the IMU whatever use_imu_tilt says
        roll = pitch = None
        height_on = self.stage.sole_height.params.enabled
        pitch_on = self.stage.sole_pitch.params.enabled
        if height_on or pitch_on:
            rp = tilt_from_imu(msgs["/imu"])
            if rp is not None:
                roll = rp[0] if height_on else None
                pitch = rp[1] if pitch_on else None
        try:
            out = self.stage.step(
                k, self._timeline, error, tilt, footstep, adapts, imu_com, model_com, roll, pitch
            )
        except ValueError as exc:  # a timeline that does not cover k+1 (stale)
            self.log.warning("step", f"swing-leg step failed: {exc}")
            return None
        if self.stage.tipping.rejected > self._tipping_rejected:
            self.counters["bad_imu_com"] += self.stage.tipping.rejected - self._tipping_rejected
            self._tipping_rejected = self.stage.tipping.rejected
            self.log.warning("imu_com", "IMU CoM missing or implausible: no e_T this tick")
        mods = [] if out.modification is None else [out.modification.target]
        retimes = [] if out.retime is None else [tuple(out.retime)]
        if out.modification is not None:
            self.counters["modifications"] += 1
        self.last_output = out
        # the targets first: ik is on the sensor-to-command path, the pattern generator (which
        # plans tick k+1 on the modification) is not — in one executor events run in order
        return [
            (self.pub_targets, foot_targets_cdr(stamp_ns, out.targets(self._com))),
            (
                self.pub_mod,
                path_msg_cdr(modifications_to_path(mods, self.dt, ns_to_time(stamp_ns), retimes)),
            ),
        ]


NODE_CLASS = SwingLegNode


def main(args: list[str] | None = None) -> int:
    return run_node(SwingLegNode, args)


if __name__ == "__main__":
    import sys

    sys.exit(main())
