"""Thin rclpy nodes around :mod:`walk_control.core` (message conversion, parameters, timing)."""
