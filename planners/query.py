"""Checks shared by every planner on a start/goal query."""

from __future__ import annotations

import time

import numpy as np
from numpy.typing import ArrayLike

from rrc.common.errors import InvalidInput, NonFiniteInput
from rrc.planners.path import NoPathReason, PlanResult
from rrc.planners.world2d import World2D


def as_point(value: ArrayLike, field: str) -> np.ndarray:
    """Return ``value`` as a finite ``(2,)`` float array [m].

    Args:
        value: A point ``(x, y)`` [m].
        field: The argument name used in error messages (``start`` or ``goal``).

    Returns:
        The point as a new array.

    Raises:
        InvalidInput: ``value`` is not two numbers, or holds NaN/inf.
    """
    try:
        point = np.array(value, dtype=float)
    except (TypeError, ValueError) as error:
        raise InvalidInput(field, "must be a point (x, y) of two numbers") from error
    if point.shape != (2,):
        raise InvalidInput(field, f"must be a point (x, y) (got shape {point.shape})")
    if not np.all(np.isfinite(point)):
        raise NonFiniteInput(field)
    return point


def query_failure(world: World2D, start: np.ndarray, goal: np.ndarray) -> NoPathReason | None:
    """Why the query cannot be answered at all, or ``None`` if both ends are free.

    The start is checked before the goal, and the box before the obstacles.

    Args:
        world: The world.
        start: Start point [m].
        goal: Goal point [m].

    Returns:
        The first failing check as a :class:`NoPathReason`, or ``None``.
    """
    if not world.contains(start):
        return NoPathReason.START_OUTSIDE_BOUNDS
    if world.in_collision(start):
        return NoPathReason.START_IN_COLLISION
    if not world.contains(goal):
        return NoPathReason.GOAL_OUTSIDE_BOUNDS
    if world.in_collision(goal):
        return NoPathReason.GOAL_IN_COLLISION
    return None


def open_query(world: World2D, start: ArrayLike, goal: ArrayLike, t0: float
               ) -> tuple[np.ndarray, np.ndarray, PlanResult | None]:
    """Validate a query and answer it at once where no roadmap is needed.

    Args:
        world: The world.
        start: Start point [m].
        goal: Goal point [m].
        t0: ``time.perf_counter()`` when planning began, for the result's time.

    Returns:
        The start and goal as points, and a result when the query is already
        decided (no path: an end outside the box or in an obstacle; the trivial
        path: start equal to goal), else ``None``.

    Raises:
        InvalidInput: ``start`` or ``goal`` is not a finite point.
    """
    q_start, q_goal = as_point(start, "start"), as_point(goal, "goal")
    reason = query_failure(world, q_start, q_goal)
    if reason is not None:
        return q_start, q_goal, PlanResult.no_path(reason, time.perf_counter() - t0)
    if np.array_equal(q_start, q_goal):
        return q_start, q_goal, PlanResult.found(q_start[None], time.perf_counter() - t0,
                                                 nodes=q_start[None])
    return q_start, q_goal, None
