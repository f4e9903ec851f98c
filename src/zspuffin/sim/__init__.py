"""Simulation: the rollout engine (one vehicle and batches through the same loop), its status
values, and batches split over the CPU cores.

The physics runs at a fixed ``sim_dt`` with classical RK4 (``core.integrators``) inside
``lax.scan``; a controller is called every ``ctrl_dt`` and its commands are held (zero-order
hold) in between. Health is a value: a status code, the time of failure and the last healthy
state; nothing inside jit raises or prints.
"""

from ..core.integrators import rk4_step  # noqa: F401
from .batch import full_chunk, rollout_batch, use_all_cores  # noqa: F401
from .engine import (  # noqa: F401
    STATUS_MESSAGES,
    STATUS_NONFINITE,
    STATUS_OK,
    STATUS_OUT_OF_BOUNDS,
    Hold,
    Trajectory,
    check_controller_rate,
    check_ctrl_state,
    rollout,
    run,
    step,
    steps_for,
    to_dtype,
)
