"""The two controllers the walk can run in its controller stage (``zmp_controller``'s
``controller`` parameter): preview control with the Fig. 5.5 step modification (3.2, 4.3),
or the linear MPC whose footstep variables are the modification (3.1). Both have the
controller-stage interface (``feet``, ``step_sample`` → ``ControllerOutput``)."""

from __future__ import annotations

from walk_control.core.kinematics import NaoKinematics
from walk_control.core.mpc import MpcParams
from walk_control.core.mpc_stage import MpcStage
from walk_control.core.preview_control import ControllerParams, load_controller_params
from walk_control.core.stages import ControllerStage, FeedbackParams
from walk_control.core.zmp_reference import load_zmp_params

__all__ = ["CONTROLLERS", "make_controller"]

CONTROLLERS = ("preview", "mpc")


def make_controller(
    kind: str,
    feedback: FeedbackParams,
    kinematics: NaoKinematics | None = None,
    controller_params: ControllerParams | None = None,
    mpc_params: MpcParams | None = None,
) -> ControllerStage | MpcStage:
    """The controller stage ``kind``; parameters not given are the shipped ones
    (``config/*.yaml``; ``controller_params`` is the preview controller's, ``mpc_params``
    the MPC's)."""
    if kind == "preview":
        return ControllerStage(controller_params or load_controller_params(), feedback, kinematics)
    if kind == "mpc":
        return MpcStage(
            params=mpc_params, feedback=feedback, support=load_zmp_params(), kinematics=kinematics
        )
    raise ValueError(f"controller must be one of {CONTROLLERS}, got {kind!r}")
