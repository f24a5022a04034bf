"""Thin rclpy nodes around :mod:`walk_control.core` (message conversion, parameters, timing).

No import side effects: the one-BLAS-thread setting is made where a process starts
(:mod:`walk_control.process`).
"""
