"""Pointing and attitude control: from planned thrust to a target attitude, and the tracker.

Wu et al. (2010), §3.2; the loop they sit in: docs/closed_loop.md.
"""

from formfly.attitude.controller import ControlOutput, SlidingModeController, sliding_mode_torque
from formfly.attitude.pointing import PointingSchedule, TargetState, align_minus_x

__all__ = [
    "ControlOutput",
    "PointingSchedule",
    "SlidingModeController",
    "TargetState",
    "align_minus_x",
    "sliding_mode_torque",
]
