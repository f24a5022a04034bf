"""ROS-free algorithms of the walk (numpy, scipy, pinocchio). Never imports rclpy.

Module map (dissertation Fig. 5.1):

- ``params``: parameter-file loading and validation helpers shared by all modules.
- ``lipm``, ``preview_control``, ``observer``, ``step_modification``: the ZMP/IP controller
  (3D-LIPM, preview control, observer, step-modification gains; Ch. 2–4, 5.3).
- ``kinematics``, ``leg_ik``, ``sensor_estimates``, ``robot_frame``: FK/CoM on pinocchio
  (eq. 4.1), coupled-hip leg IK, CoM/ZMP from IMU, FSRs, accelerometer (§4.1), eq. 5.1 and
  arm swing (§5.6). Not imported here (pinocchio loads only when used).
- ``pattern_generator``, ``zmp_reference``, ``swing_leg``, ``step_adjustment``,
  ``orientation``, ``walk_planner``: the walk's planning (§5.1, §5.2, §5.4, Fig. 5.5, §5.5)
  behind the ``WalkPlanner`` facade.
- ``mpc``, ``mpc_qp``, ``mpc_stage``: the linear MPC with footstep adaptation (§3.1), its QP
  backends, and the stage that can take the place of ZMP/IP controller + step modification.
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
