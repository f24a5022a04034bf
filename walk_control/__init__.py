"""Walk stack for the Nao after Urbann (2017): ROS-free core plus thin rclpy nodes."""

__version__ = "0.1.0"
