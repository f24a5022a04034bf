"""Test-wide settings: DDS on loopback with a private domain, headless plotting."""

from __future__ import annotations

import os
import sys

import pytest

from walk_control.process import single_blas_thread

# Must be set before any rclpy.init(); harmless if the Makefile already set them.
os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
os.environ.setdefault("ROS_DOMAIN_ID", str(os.getpid() % 100 + 101))
os.environ.setdefault("AMENT_PREFIX_PATH", sys.prefix)
os.environ.setdefault("MPLBACKEND", "Agg")
# test/'s modules (toy_graph.py: the test-only nodes) import by name, also in the bring-up's
# child processes (they inherit this environment).
_HERE = os.path.dirname(os.path.abspath(__file__))
if _HERE not in os.environ.get("PYTHONPATH", "").split(os.pathsep):
    os.environ["PYTHONPATH"] = os.pathsep.join(
        p for p in (_HERE, os.environ.get("PYTHONPATH")) if p
    )
# One BLAS thread, as every walk process (walk_control.process): before numpy is imported.
single_blas_thread()


@pytest.fixture
def ros():
    """rclpy in the default context with one SingleThreadedExecutor: yields ``(executor, add)``;
    ``add(node)`` puts a node on the executor; everything is destroyed afterwards."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor

    rclpy.init(args=[])
    executor = SingleThreadedExecutor()
    nodes: list = []

    def add(node):
        nodes.append(node)
        executor.add_node(node)
        return node

    yield executor, add
    for n in nodes:
        executor.remove_node(n)
        n.destroy_node()
    executor.shutdown(timeout_sec=1.0)
    rclpy.try_shutdown()
