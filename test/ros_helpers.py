"""Helpers for the node and process tests (the ``ros`` fixture itself is in ``conftest.py``)."""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any


def spin_until(executor: Any, cond: Callable[[], bool], wall: float, step: float = 0.02) -> bool:
    """Spin ``executor`` until ``cond()`` or ``wall`` seconds; returns ``cond()``."""
    t0 = time.monotonic()
    while not cond() and time.monotonic() - t0 < wall:
        executor.spin_once(timeout_sec=step)
    return cond()


def destroy_nodes_after_each_test(monkeypatch: Any) -> Any:
    """Generator for an autouse fixture: every node a test makes with ``rclpy.create_node`` is
    destroyed after it, also when the test fails half-way (a failed test's leftover publisher
    otherwise matches the next tests' subscribers on the same domain)."""
    import rclpy

    made: list[Any] = []
    real = rclpy.create_node

    def create(*args: Any, **kwargs: Any) -> Any:
        node = real(*args, **kwargs)
        made.append(node)
        return node

    monkeypatch.setattr(rclpy, "create_node", create)
    yield
    for node in made:
        try:
            node.destroy_node()
        except Exception:
            pass


def process_alive(pid: int) -> bool:
    """``pid`` runs (a zombie, dead but not yet reaped by init, counts as gone)."""
    try:
        with open(f"/proc/{pid}/stat") as fh:
            return fh.read().rsplit(")", 1)[1].split()[0] != "Z"
    except FileNotFoundError:
        return False
