"""How long a reach should be given, and whether one that timed out was still getting there.

``default_duration`` fits the timeout to the task when the user gives none: the straight
distance from the start pose to the target at the task-space speed limits, doubled (the
TCP does not move in a straight line at full speed all the way), plus 3 s to settle, within
``[MIN_DURATION, MAX_DEFAULT_DURATION]``. A run that still times out is told apart by
``progress``: the rate at which its error was still falling over its last ``stall_time``,
and the timeout that would likely have let it arrive.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from rrc.law.params import ControllerParams
from rrc.law.task import Target, task_error
from rrc.loop.closed_loop import ReachRun
from rrc.models import Kinematics, Robot

#: Shortest and longest timeout ``default_duration`` gives [s].
MIN_DURATION = 5.0
MAX_DEFAULT_DURATION = 60.0


def default_duration(robot: Robot, start: np.ndarray | None, target: Target,
                     params: ControllerParams) -> float:
    """A timeout [s] that fits a reach from ``start`` (default home) to ``target``.

    A malformed ``start`` gets ``MIN_DURATION``: ``run_reach`` refuses it with its reason.
    """
    q = np.asarray(robot.home if start is None else start, dtype=float).reshape(-1)
    if q.shape != (robot.nq,) or not np.all(np.isfinite(q)):
        return MIN_DURATION
    position, rotation = Kinematics(robot).tcp_pose(q)
    error = task_error(position, rotation, target)
    travel = (float(np.linalg.norm(error[:3])) / params.max_linear_speed
              + float(np.linalg.norm(error[3:])) / params.max_angular_speed)
    return float(min(max(2.0 * travel + 3.0, MIN_DURATION), MAX_DEFAULT_DURATION))


class Progress(NamedTuple):
    """How a run was doing when it ended.

    Attributes:
        still_progressing: The position error fell by more than the stall threshold over
            the run's last ``stall_time`` (so a timeout cut it short).
        rate_m_s: How fast the position error fell over that window [m/s].
        suggested_duration_s: A timeout that would likely have let it arrive [s]
            (the time so far plus twice the remaining error at that rate, plus 1 s), or
            None when it was not progressing.
    """

    still_progressing: bool
    rate_m_s: float
    suggested_duration_s: float | None


def progress(run: ReachRun) -> Progress:
    """How ``run`` was doing over its last ``stall_time``."""
    errors = run.trace.position_error
    window = max(1, round(run.settings.stall_time / run.dt))
    if errors.shape[0] <= window:
        return Progress(False, 0.0, None)
    fall = float(errors[-1 - window] - errors[-1])
    rate = fall / (window * run.dt)
    moving = fall > run.settings.stall_progress and run.end_reason == "timeout"
    if not moving:
        return Progress(False, rate, None)
    remaining = float(errors[-1]) / rate
    suggested = math.ceil(run.steps * run.dt + 2.0 * remaining + 1.0)
    return Progress(True, rate, float(suggested))
