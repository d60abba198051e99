"""Pointing and attitude control: from planned thrust to a target attitude, and the tracker.

SPEC §6 (Wu et al. 2010, §3.2).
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
