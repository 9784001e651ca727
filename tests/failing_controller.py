"""Controllers that misbehave on a given solve: for the failure, Ctrl-C and MuJoCo-warning paths."""

from __future__ import annotations

import numpy as np


class FailAt:
    """Wraps ``inner``; its ``step``-th solve (0-based) raises ``error("simulated at step N")``."""

    def __init__(self, inner, step: int, error: type[BaseException]):
        self.inner, self.step, self.error, self.calls = inner, step, error, 0
        self.name, self.robot, self.mask = inner.name, inner.robot, inner.mask
        self.limits, self.params, self.kinematics = inner.limits, inner.params, inner.kinematics

    def solve(self, q, target, qdot_prev):
        if self.calls == self.step:
            raise self.error(f"simulated at step {self.step}")
        self.calls += 1
        return self.inner.solve(q, target, qdot_prev)


class HugeCommandAt:
    """Wraps ``inner``; at its ``step``-th solve it commands 1e11 rad/s (past MuJoCo's 1e10)."""

    def __init__(self, inner, step: int):
        self.inner, self.step, self.calls = inner, step, 0
        self.name, self.robot, self.mask = inner.name, inner.robot, inner.mask
        self.limits, self.params, self.kinematics = inner.limits, inner.params, inner.kinematics

    def solve(self, q, target, qdot_prev):
        solution = self.inner.solve(q, target, qdot_prev)
        self.calls += 1
        if self.calls - 1 == self.step:
            solution = solution._replace(qdot=np.full_like(solution.qdot, 1e11))
        return solution


class SleepAt:
    """Wraps ``inner``; at its ``step``-th solve it creates the file ``ready`` and sleeps.

    For tests that signal or kill a process at a known point of a run (Ctrl-C in the
    sleep ends the run as interrupted, ``run_reach``).
    """

    def __init__(self, inner, step: int, ready: str, seconds: float = 600.0):
        self.inner, self.step, self.ready, self.seconds, self.calls = (
            inner, step, ready, seconds, 0)
        self.name, self.robot, self.mask = inner.name, inner.robot, inner.mask
        self.limits, self.params, self.kinematics = inner.limits, inner.params, inner.kinematics

    def solve(self, q, target, qdot_prev):
        if self.calls == self.step:
            import pathlib
            import time

            pathlib.Path(self.ready).touch()
            time.sleep(self.seconds)
        self.calls += 1
        return self.inner.solve(q, target, qdot_prev)
