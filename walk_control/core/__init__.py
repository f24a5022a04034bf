"""ROS-free algorithms of the walk (numpy, scipy, pinocchio). Never imports rclpy.

Module map (dissertation Fig. 5.1):

- ``params``: parameter-file loading and validation helpers shared by all modules;
  ``rotations``: every rotation formula of the stack; ``gait``: the shared vocabulary
  (``Side``, ``SupportPhase``, ``Footstep``, ``Segment``, ``Plan``).
- ``lipm``, ``preview_control``, ``observer``, ``step_modification``: the ZMP/IP controller
  (3D-LIPM, preview control, observer; the step-modification gains of 4.3 and the decision of
  Fig. 5.5; Ch. 2–4, 5.3).
- ``velocity_command``, ``pattern_generator``, ``zmp_reference``, ``foot_timeline``,
  ``swing_trajectory``, ``orientation``: the walk's planning (the command filter, 5.1, 5.2,
  the plan as ``/walk/footsteps`` carries it, the swing B-spline of 5.4, 5.5).
- ``kinematics``, ``leg_ik``, ``sensor_estimates``, ``robot_frame``, ``robot_model``: FK/CoM
  on pinocchio (eq. 4.1), coupled-hip leg IK, CoM/ZMP from IMU, FSRs, accelerometer (§4.1),
  eq. 5.1, arm swing and the walking pose (§5.6). Not imported here (pinocchio loads only
  when used).
- ``stages``: the four stages of Fig. 5.1, one per walk node (pattern generator, ZMP/IP
  controller, swing leg, IK), called by the nodes and by ``walk_control.walk_loop`` alike;
  ``walk_planner``: the two planning stages in one object for ROS-free use.
- ``mpc``, ``mpc_qp``, ``mpc_stage``: the linear MPC with footstep adaptation (§3.1), its QP
  backends, and the stage that takes the place of the ZMP/IP controller + step modification.
"""

from walk_control.core.observer import Observer
from walk_control.core.preview_control import (
    ControllerParams,
    PreviewDesign,
    ZmpIpController,
    design,
    load_controller_params,
)

__all__: list[str] = [
    "ControllerParams",
    "Observer",
    "PreviewDesign",
    "ZmpIpController",
    "design",
    "load_controller_params",
]
