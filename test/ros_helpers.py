"""Helpers for the in-process node tests (the ``ros`` fixture itself is in ``conftest.py``)."""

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
