"""The result of a 2-D roadmap query: a path, or the reason there is none.

"No path" is a result, not an exception: ``success`` is False and ``reason``
says why. Exceptions are kept for malformed input (see ``rrc.common.errors``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from enum import StrEnum

import numpy as np
from numpy.typing import ArrayLike
from shapely.geometry import Polygon


class NoPathReason(StrEnum):
    """Why a query has no path. Members compare equal to their plain-string values."""

    START_OUTSIDE_BOUNDS = "start outside the bounding box"
    GOAL_OUTSIDE_BOUNDS = "goal outside the bounding box"
    START_IN_COLLISION = "start in collision"
    GOAL_IN_COLLISION = "goal in collision"
    DIFFERENT_ISLANDS = "start and goal in different free-space islands"


def path_length(waypoints: ArrayLike) -> float:
    """Total length [m] of the polyline through ``waypoints`` (``(k, 2)`` [m])."""
    points = np.asarray(waypoints, dtype=float).reshape(-1, 2)
    if len(points) < 2:
        return 0.0
    return float(np.sum(np.linalg.norm(np.diff(points, axis=0), axis=1)))


@dataclass(frozen=True, eq=False)
class PlanResult:
    """A planned path and the roadmap it was found on.

    Attributes:
        success: Whether a path was found.
        waypoints: ``(k, 2)`` polyline from start to goal [m]; ``(0, 2)`` on failure and
            a single row when start equals goal.
        length: Length of the polyline [m]; ``inf`` on failure.
        reason: Why there is no path (a :class:`NoPathReason`), ``None`` on success.
        planning_time_s: Wall-clock time spent building the roadmap and searching [s].
        nodes: ``(n, 2)`` roadmap node positions [m], for display.
        edges: Roadmap edges as pairs of indices into ``nodes``.
        cells: The free-space 2-cells the roadmap was built on (vertical cell
            decomposition only; empty otherwise) [m].
    """

    success: bool
    waypoints: np.ndarray
    length: float
    reason: str | None
    planning_time_s: float
    nodes: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    edges: list[tuple[int, int]] = field(default_factory=list)
    cells: list[Polygon] = field(default_factory=list)

    @classmethod
    def found(
        cls,
        waypoints: ArrayLike,
        planning_time_s: float,
        nodes: ArrayLike | None = None,
        edges: list[tuple[int, int]] | None = None,
        cells: list[Polygon] | None = None,
    ) -> PlanResult:
        """A successful result; the length is computed from the waypoints [m]."""
        points = np.asarray(waypoints, dtype=float).reshape(-1, 2)
        return cls(
            success=True,
            waypoints=points,
            length=path_length(points),
            reason=None,
            planning_time_s=planning_time_s,
            nodes=np.zeros((0, 2)) if nodes is None else np.asarray(nodes, float).reshape(-1, 2),
            edges=[] if edges is None else list(edges),
            cells=[] if cells is None else list(cells),
        )

    @classmethod
    def no_path(
        cls,
        reason: NoPathReason,
        planning_time_s: float,
        nodes: ArrayLike | None = None,
        edges: list[tuple[int, int]] | None = None,
        cells: list[Polygon] | None = None,
    ) -> PlanResult:
        """A failed result with no waypoints and infinite length."""
        return cls(
            success=False,
            waypoints=np.zeros((0, 2)),
            length=math.inf,
            reason=reason,
            planning_time_s=planning_time_s,
            nodes=np.zeros((0, 2)) if nodes is None else np.asarray(nodes, float).reshape(-1, 2),
            edges=[] if edges is None else list(edges),
            cells=[] if cells is None else list(cells),
        )
