"""Thin rclpy nodes around :mod:`walk_control.core` (message conversion, parameters, timing)."""

# One BLAS thread: the walk's matrices are tiny (3x3 .. 101x3), a BLAS thread pool only costs
# wake-ups, and with sched_priority its workers would spin at SCHED_FIFO beside the chain.
# Must happen before numpy is imported; an explicit setting in the environment wins.
import os as _os

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    _os.environ.setdefault(_var, "1")
