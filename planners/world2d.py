"""A planar world: polygonal obstacles inside an axis-aligned bounding box.

Coordinates are in metres in the world frame. The free space is closed: a path
may touch an obstacle (run along an edge, pass through a vertex) but never enter
its interior, and may run along the box sides. The outside of the box counts as
one more obstacle, so an obstacle lying along a box side seals it (no zero-width
corridor between the two). Overlapping or touching obstacles are merged with
``unary_union`` before planning, so the planners only ever see disjoint polygons.

The merge runs on a fixed grid of :data:`GRID_SIZE` (1 nm): the bounds and every
merged vertex are rounded to it (moving by at most 0.71 nm), so the union holds no
rounding slivers, e.g. a gap of 1e-16 m between two obstacles that should touch.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from functools import cached_property

import numpy as np
import shapely
from numpy.typing import ArrayLike
from shapely.geometry import MultiPolygon, Point, Polygon
from shapely.geometry import box as shapely_box
from shapely.geometry.polygon import orient

from rrc.common.errors import InvalidInput, NonFiniteInput

Bounds = tuple[float, float, float, float]
"""An axis-aligned box ``(xmin, ymin, xmax, ymax)`` [m]."""

GRID_SIZE = 1e-9
"""Grid [m] the bounds and merged obstacles are rounded to."""

MAX_COORDINATE = 1e6
"""Largest allowed absolute coordinate of the bounds [m] (keeps the grid meaningful)."""


def _snap(geometry):
    return shapely.set_precision(geometry, GRID_SIZE)


def _finite_float(value: object, field: str) -> float:
    try:
        number = float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError) as error:
        raise InvalidInput(field, f"must be a number (got {value!r})") from error
    if not np.isfinite(number):
        raise NonFiniteInput(field)
    return number


def _check_polygon(polygon: object, field: str) -> Polygon:
    """Return ``polygon`` if it is a finite, valid shapely Polygon of positive area."""
    if not isinstance(polygon, Polygon):
        raise InvalidInput(field, f"must be a shapely Polygon (got {type(polygon).__name__})")
    if polygon.is_empty:
        raise InvalidInput(field, "degenerate polygon: it is empty")
    if not np.all(np.isfinite(shapely.get_coordinates(polygon))):
        raise NonFiniteInput(field)
    if not polygon.area > 0.0:
        raise InvalidInput(field, "degenerate polygon: its area is zero (collinear vertices?)")
    if not polygon.is_valid:
        reason = shapely.is_valid_reason(polygon)
        raise InvalidInput(field, f"degenerate polygon: not simple ({reason})")
    return polygon


@dataclass(frozen=True)
class Obstacle:
    """One polygonal obstacle.

    Attributes:
        polygon: A valid shapely Polygon of positive area, vertices in [m]. Holes are
            allowed (a hole is free space enclosed by the obstacle).
        name: An optional label, used only for display and error messages.
    """

    polygon: Polygon
    name: str = ""

    def __post_init__(self):
        _check_polygon(self.polygon, "polygon")

    @classmethod
    def from_vertices(cls, vertices: ArrayLike, name: str = "") -> Obstacle:
        """Build an obstacle from its boundary vertices.

        Args:
            vertices: ``(n, 2)`` array of vertices [m], ``n >= 3``, in either winding
                order, without repeating the first vertex at the end (a repeat is
                tolerated). The boundary must not cross itself.
            name: Optional label.

        Returns:
            The obstacle.

        Raises:
            InvalidInput: ``vertices`` has the wrong shape, holds NaN/inf, or describes a
                degenerate (zero-area or self-crossing) polygon.
        """
        try:
            points = np.asarray(vertices, dtype=float)
        except (TypeError, ValueError) as error:
            raise InvalidInput("vertices", "must be an (n, 2) array of numbers") from error
        if points.ndim != 2 or points.shape[1] != 2 or points.shape[0] < 3:
            raise InvalidInput(
                "vertices", f"must be an (n, 2) array with n >= 3 (got shape {points.shape})"
            )
        if not np.all(np.isfinite(points)):
            raise NonFiniteInput("vertices")
        polygon = Polygon(points)
        _check_polygon(polygon, "vertices")
        return cls(polygon=polygon, name=name)

    @classmethod
    def from_box(
        cls, xmin: float, ymin: float, xmax: float, ymax: float, name: str = ""
    ) -> Obstacle:
        """Build an axis-aligned rectangular obstacle.

        Args:
            xmin: Left side [m].
            ymin: Bottom side [m].
            xmax: Right side [m], greater than ``xmin``.
            ymax: Top side [m], greater than ``ymin``.
            name: Optional label.

        Returns:
            The obstacle.

        Raises:
            InvalidInput: A side is NaN/inf or the box has zero or negative size.
        """
        x0, y0 = _finite_float(xmin, "xmin"), _finite_float(ymin, "ymin")
        x1, y1 = _finite_float(xmax, "xmax"), _finite_float(ymax, "ymax")
        if not x1 > x0:
            raise InvalidInput("xmax", f"must be greater than xmin (got {x0} .. {x1})")
        if not y1 > y0:
            raise InvalidInput("ymax", f"must be greater than ymin (got {y0} .. {y1})")
        return cls(polygon=shapely_box(x0, y0, x1, y1), name=name)


@dataclass(frozen=True)
class World2D:
    """Polygonal obstacles inside an axis-aligned bounding box.

    Attributes:
        bounds: The box ``(xmin, ymin, xmax, ymax)`` [m], with ``xmin < xmax`` and
            ``ymin < ymax``, each within ``MAX_COORDINATE``; stored rounded to
            ``GRID_SIZE``.
        obstacles: The obstacles; each must lie inside the box (touching its sides is
            allowed). They may overlap each other.

    Raises:
        InvalidInput: ``bounds`` is malformed or not finite, an element of ``obstacles``
            is not an :class:`Obstacle`, or an obstacle sticks out of the box
            (field ``obstacles[i]``).
    """

    bounds: Bounds
    obstacles: tuple[Obstacle, ...] = ()

    def __post_init__(self):
        try:
            values = tuple(self.bounds)
        except TypeError as error:
            raise InvalidInput("bounds", "must be (xmin, ymin, xmax, ymax)") from error
        if len(values) != 4:
            raise InvalidInput("bounds", f"must be (xmin, ymin, xmax, ymax) (got {values!r})")
        xmin, ymin, xmax, ymax = (_finite_float(v, "bounds") for v in values)
        if max(abs(xmin), abs(ymin), abs(xmax), abs(ymax)) > MAX_COORDINATE:
            raise InvalidInput(
                "bounds", f"coordinates must lie within +-{MAX_COORDINATE:g} m (got {values!r})"
            )
        snapped = _snap(shapely_box(xmin, ymin, xmax, ymax)).bounds
        if not (
            xmin < xmax and ymin < ymax and snapped[0] < snapped[2] and snapped[1] < snapped[3]
        ):
            raise InvalidInput(
                "bounds",
                f"needs xmin < xmax and ymin < ymax, {GRID_SIZE:g} m apart at least "
                f"(got {(xmin, ymin, xmax, ymax)})",
            )
        object.__setattr__(self, "bounds", tuple(float(v) for v in snapped))

        obstacles = tuple(self.obstacles)
        box = shapely_box(xmin, ymin, xmax, ymax)  # as given, before rounding
        for i, obstacle in enumerate(obstacles):
            field = f"obstacles[{i}]"
            if not isinstance(obstacle, Obstacle):
                raise InvalidInput(field, f"must be an Obstacle (got {type(obstacle).__name__})")
            if not box.covers(obstacle.polygon):
                label = f" {obstacle.name!r}" if obstacle.name else ""
                raise InvalidInput(
                    field,
                    f"obstacle{label} with bounds {obstacle.polygon.bounds} is not inside "
                    f"the world bounds {values} (touching the sides is allowed)",
                )
        object.__setattr__(self, "obstacles", obstacles)

    @classmethod
    def from_boxes(cls, bounds: Bounds, boxes: Sequence[Sequence[float]]) -> World2D:
        """Build a world of axis-aligned box obstacles.

        Args:
            bounds: The world box ``(xmin, ymin, xmax, ymax)`` [m].
            boxes: One ``(xmin, ymin, xmax, ymax)`` [m] per obstacle.

        Returns:
            The world.
        """
        return cls(bounds=bounds, obstacles=tuple(Obstacle.from_box(*b) for b in boxes))

    @cached_property
    def box(self) -> Polygon:
        """The bounding box as a polygon [m]."""
        return shapely_box(*self.bounds)

    @cached_property
    def merged_obstacles(self) -> tuple[Polygon, ...]:
        """The union of the obstacles as disjoint polygons [m].

        Each polygon is oriented with a counter-clockwise shell and clockwise holes,
        so the obstacle interior is on the left of every directed boundary edge.
        Parts may still touch each other at isolated points.
        """
        if not self.obstacles:
            return ()
        snapped = [_snap(o.polygon) for o in self.obstacles]
        union = shapely.unary_union(snapped, grid_size=GRID_SIZE)
        parts = shapely.get_parts(union)
        return tuple(
            orient(part, sign=1.0) for part in parts if isinstance(part, Polygon) and part.area > 0
        )

    @cached_property
    def obstacle_union(self) -> MultiPolygon:
        """The merged obstacles as one (possibly empty) MultiPolygon [m], prepared."""
        union = MultiPolygon(list(self.merged_obstacles))
        shapely.prepare(union)
        return union

    @cached_property
    def blocked(self) -> MultiPolygon:
        """The obstacles merged with a frame around the box, as a prepared MultiPolygon [m].

        Its interior is everything a path may not enter: the obstacle interiors, the
        outside of the box, and the box sides where an obstacle lies along them.
        Parts are oriented like :attr:`merged_obstacles`.
        """
        xmin, ymin, xmax, ymax = self.bounds
        margin = max(xmax - xmin, ymax - ymin)
        outer = shapely_box(xmin - margin, ymin - margin, xmax + margin, ymax + margin)
        frame = outer.difference(self.box)
        snapped = [_snap(o.polygon) for o in self.obstacles]
        union = shapely.unary_union([frame, *snapped], grid_size=GRID_SIZE)
        parts = [orient(p, sign=1.0) for p in shapely.get_parts(union) if isinstance(p, Polygon)]
        blocked = MultiPolygon(parts)
        shapely.prepare(blocked)
        return blocked

    @cached_property
    def free_space(self) -> Polygon | MultiPolygon:
        """The closed free space: the box minus the obstacles [m]."""
        return shapely.difference(self.box, self.obstacle_union, grid_size=GRID_SIZE)

    def contains(self, point: ArrayLike) -> bool:
        """Whether ``point`` [m] lies in the closed bounding box."""
        return bool(self.box.covers(Point(np.asarray(point, dtype=float))))

    def in_collision(self, point: ArrayLike) -> bool:
        """Whether ``point`` [m] lies in the interior of :attr:`blocked`.

        True inside an obstacle (its boundary is free), outside the box, and on a box
        side that an obstacle lies along.
        """
        return bool(self.blocked.contains(Point(np.asarray(point, dtype=float))))

    def is_free(self, point: ArrayLike) -> bool:
        """Whether ``point`` [m] lies in the closed free space."""
        return self.contains(point) and not self.in_collision(point)

    def segments_free(self, starts: ArrayLike, ends: ArrayLike) -> np.ndarray:
        """Which segments lie in the closed free space.

        A segment is free when its interior never meets the interior of
        :attr:`blocked`: touching a vertex or running along an edge or a box side is
        allowed; a diagonal through an obstacle between two of its own vertices, or a
        run along a box side an obstacle lies on, is not. The endpoints are assumed
        free (see :meth:`is_free`) and distinct.

        Args:
            starts: ``(m, 2)`` segment start points [m].
            ends: ``(m, 2)`` segment end points [m].

        Returns:
            ``(m,)`` boolean array.
        """
        a = np.asarray(starts, dtype=float).reshape(-1, 2)
        b = np.asarray(ends, dtype=float).reshape(-1, 2)
        segments = shapely.linestrings(np.stack([a, b], axis=1))
        # DE-9IM "T********": interior(segment) meets interior(blocked), which holds
        # the outside of the box too.
        return ~shapely.relate_pattern(segments, self.blocked, "T********")
