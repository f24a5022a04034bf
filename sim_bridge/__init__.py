"""The simulated Nao: PyBullet world and sensors (no rclpy) plus its ROS node (``node``)."""
