"""ROS-free algorithms of the walk (numpy, scipy, pinocchio). Never imports rclpy.

Module map (dissertation Fig. 5.1):

- ``params``: parameter-file loading and validation helpers shared by all modules.
"""

__all__: list[str] = []
