"""Test-wide settings: DDS on loopback with a private domain, headless plotting."""

from __future__ import annotations

import os
import sys

# Must be set before any rclpy.init(); harmless if the Makefile already set them.
os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
os.environ.setdefault("ROS_DOMAIN_ID", str(os.getpid() % 100 + 101))
os.environ.setdefault("AMENT_PREFIX_PATH", sys.prefix)
os.environ.setdefault("MPLBACKEND", "Agg")
