"""A controller that raises on a given solve: for failure and Ctrl-C paths."""

from __future__ import annotations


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
