"""Vertical cell decomposition (VCD) and the roadmap planner built on it.

A ray is extended up and down from every obstacle vertex until it meets an
obstacle or the box. The rays cut the free space into 2-cells (trapezoids and
triangles with vertical sides, hence convex) separated by 1-cells (the pieces of
the rays between two neighbouring 2-cells). The roadmap has a node at every 2-cell
centroid and at every 1-cell midpoint, and joins each 2-cell node to the midpoints
of the 1-cells on its boundary; every roadmap edge stays inside one convex cell.

The sweep is exact in its combinatorics: the distinct vertex x coordinates cut the
box into vertical slabs, no vertex lies strictly inside a slab, so the obstacle
edges crossing a slab are totally ordered by height and the free intervals between
them are trapezoids. Neighbouring slab trapezoids bounded by the same two edges
belong to the same 2-cell (no vertex lies between them); all others are separated
by a ray. Vertices sharing an x coordinate and obstacles lying along the box sides
need no special case. Cells only connect through 1-cells of positive length, so a
point contact between obstacles blocks passage.
"""

from __future__ import annotations

import functools
import math
import time
from dataclasses import dataclass
from fractions import Fraction

import networkx as nx
import numpy as np
import shapely
from numpy.typing import ArrayLike
from shapely.geometry import LineString, Point, Polygon

from rrc.planners.path import NoPathReason, PlanResult
from rrc.planners.query import open_query
from rrc.planners.world2d import World2D


@dataclass(frozen=True)
class _Edge:
    """A non-vertical boundary segment with ``x1 < x2`` [m], and which side is free."""

    x1: float
    y1: float
    x2: float
    y2: float
    free_above: bool

    def y_at(self, x: float) -> float:
        """Height [m] of the edge at ``x`` [m], exact at the endpoints."""
        if x == self.x1:
            return self.y1
        if x == self.x2:
            return self.y2
        return self.y1 + (self.y2 - self.y1) * (x - self.x1) / (self.x2 - self.x1)

    def exact_y_at(self, x: Fraction) -> Fraction:
        """Height [m] of the edge at ``x`` [m] in exact rational arithmetic."""
        x1, y1, x2, y2 = (Fraction(v) for v in (self.x1, self.y1, self.x2, self.y2))
        return y1 + (y2 - y1) * (x - x1) / (x2 - x1)


def _compare_heights(a: _Edge, b: _Edge, x: float, x_exact: Fraction, tolerance: float) -> int:
    """Sign of ``a.y - b.y`` at ``x`` [m]: in floats when clearly apart, else exactly."""
    ya, yb = a.y_at(x), b.y_at(x)
    if abs(ya - yb) > tolerance:
        return -1 if ya < yb else 1
    exact_a, exact_b = a.exact_y_at(x_exact), b.exact_y_at(x_exact)
    return (exact_a > exact_b) - (exact_a < exact_b)


@dataclass(frozen=True)
class _Trapezoid:
    """A 2-cell: between ``bottom`` and ``top`` for ``xl <= x <= xr`` [m]."""

    xl: float
    xr: float
    bottom: _Edge
    top: _Edge

    def side(self, x: float) -> tuple[float, float]:
        """The vertical side ``(low, high)`` [m] of the cell at ``x`` (``xl`` or ``xr``)."""
        return self.bottom.y_at(x), self.top.y_at(x)

    def corners(self) -> list[tuple[float, float]]:
        """The distinct corners [m], counter-clockwise (three for a triangle)."""
        corners = [
            (self.xl, self.bottom.y_at(self.xl)),
            (self.xr, self.bottom.y_at(self.xr)),
            (self.xr, self.top.y_at(self.xr)),
            (self.xl, self.top.y_at(self.xl)),
        ]
        return [c for k, c in enumerate(corners) if c != corners[k - 1]]


@dataclass(frozen=True, eq=False)
class CellDecomposition:
    """The vertical cell decomposition of a world's free space.

    Attributes:
        cells: The 2-cells: convex trapezoids or triangles [m] that tile the free space
            without overlapping.
        one_cells: The 1-cells: vertical segments [m], each the common side of two
            2-cells.
        adjacency: One ``(left_cell, one_cell, right_cell)`` index triple per 1-cell.
    """

    cells: list[Polygon]
    one_cells: list[LineString]
    adjacency: list[tuple[int, int, int]]


def _boundary_edges(world: World2D) -> list[_Edge]:
    """The box bottom and top, then every non-vertical edge of the merged obstacles."""
    xmin, ymin, xmax, ymax = world.bounds
    edges = [_Edge(xmin, ymin, xmax, ymin, True), _Edge(xmin, ymax, xmax, ymax, False)]
    for polygon in world.merged_obstacles:
        for ring in (polygon.exterior, *polygon.interiors):
            coords = [(float(x), float(y)) for x, y in ring.coords]
            for (xa, ya), (xb, yb) in zip(coords[:-1], coords[1:], strict=True):
                # The obstacle lies on the left of each directed edge (orientation of
                # World2D.merged_obstacles): above it when heading +x, below when -x.
                if xb > xa:
                    edges.append(_Edge(xa, ya, xb, yb, free_above=False))
                elif xb < xa:
                    edges.append(_Edge(xb, yb, xa, ya, free_above=True))
    return edges


def _trapezoids(world: World2D) -> list[_Trapezoid]:
    """The 2-cells, as merged runs of slab trapezoids with the same bounding edges."""
    edges = _boundary_edges(world)
    # Float heights are trusted when further apart than this [m]; interpolation is
    # off by a few ulps of the largest coordinate, far less.
    tolerance = 1e-12 * (1.0 + max(abs(v) for v in world.bounds))
    xs = np.unique([e.x1 for e in edges] + [e.x2 for e in edges])
    crossing: list[list[_Edge]] = [[] for _ in range(len(xs) - 1)]
    for edge in edges:
        first, last = np.searchsorted(xs, [edge.x1, edge.x2])
        for slab in range(first, last):
            crossing[slab].append(edge)

    cells: list[_Trapezoid] = []
    open_cells: dict[tuple[int, int], int] = {}
    for slab, slab_edges in enumerate(crossing):
        x_left, x_right = float(xs[slab]), float(xs[slab + 1])
        x_mid = 0.5 * (x_left + x_right)
        compare = functools.partial(
            _compare_heights,
            x=x_mid,
            x_exact=(Fraction(x_left) + Fraction(x_right)) / 2,
            tolerance=tolerance,
        )
        # Edges do not cross inside a slab, so this order is the same everywhere in it.
        ordered = sorted(slab_edges, key=functools.cmp_to_key(compare))
        still_open: dict[tuple[int, int], int] = {}
        for lower, upper in zip(ordered[:-1], ordered[1:], strict=True):
            free = lower.free_above and not upper.free_above
            if not (free and compare(upper, lower) > 0):  # free and not a coincident pair
                continue
            key = (id(lower), id(upper))
            if key in open_cells:  # same bounding edges: no vertex between, one cell
                k = open_cells[key]
                cells[k] = _Trapezoid(cells[k].xl, x_right, lower, upper)
            else:
                k = len(cells)
                cells.append(_Trapezoid(x_left, x_right, lower, upper))
            still_open[key] = k
        open_cells = still_open
    # A cell thinner than the float resolution collapses; only exact-arithmetic
    # slivers (well below GRID_SIZE) can, and they carry no free area.
    return [c for c in cells if len(c.corners()) >= 3 and Polygon(c.corners()).area > 0]


def decompose(world: World2D) -> CellDecomposition:
    """Vertical cell decomposition of the free space of ``world``.

    Args:
        world: The world.

    Returns:
        The 2-cells, the 1-cells between them and which 1-cell joins which 2-cells.
        Disconnected free-space islands simply share no 1-cell.
    """
    trapezoids = _trapezoids(world)
    ending: dict[float, list[int]] = {}
    starting: dict[float, list[int]] = {}
    for k, cell in enumerate(trapezoids):
        ending.setdefault(cell.xr, []).append(k)
        starting.setdefault(cell.xl, []).append(k)

    one_cells: list[LineString] = []
    adjacency: list[tuple[int, int, int]] = []
    for x, ending_here in ending.items():
        sides = {k: trapezoids[k].side(x) for k in ending_here + starting.get(x, [])}
        left = sorted(ending_here, key=sides.__getitem__)
        right = sorted(starting.get(x, []), key=sides.__getitem__)
        a = b = 0
        while a < len(left) and b < len(right):
            low_a, high_a = sides[left[a]]
            low_b, high_b = sides[right[b]]
            low, high = max(low_a, low_b), min(high_a, high_b)
            if high > low:
                adjacency.append((left[a], len(one_cells), right[b]))
                one_cells.append(LineString([(x, low), (x, high)]))
            if high_a <= high_b:
                a += 1
            else:
                b += 1
    return CellDecomposition(
        cells=[Polygon(t.corners()) for t in trapezoids],
        one_cells=one_cells,
        adjacency=adjacency,
    )


def roadmap(decomposition: CellDecomposition) -> tuple[np.ndarray, list[tuple[int, int]]]:
    """The VCD roadmap: 2-cell centroids, then 1-cell midpoints.

    Args:
        decomposition: The output of :func:`decompose`.

    Returns:
        ``(nodes, edges)``: ``(n, 2)`` node positions [m] (node ``k`` is the centroid of
        cell ``k`` for ``k < len(cells)``, then one midpoint per 1-cell) and index pairs
        joining each 2-cell node to the midpoints of the 1-cells on its boundary.
    """
    centroids = [c.centroid.coords[0] for c in decomposition.cells]
    midpoints = [s.interpolate(0.5, normalized=True).coords[0] for s in decomposition.one_cells]
    nodes = np.asarray(centroids + midpoints, dtype=float).reshape(-1, 2)
    offset = len(centroids)
    edges = []
    for left, one_cell, right in decomposition.adjacency:
        edges.append((left, offset + one_cell))
        edges.append((offset + one_cell, right))
    return nodes, edges


def _cells_holding(tree: shapely.STRtree, point: np.ndarray, tolerance: float) -> list[int]:
    """Indices of the cells covering ``point`` [m] (within ``tolerance`` [m] of it)."""
    hits = tree.query(Point(point), predicate="intersects")
    if len(hits) == 0:
        hits = tree.query_nearest(Point(point), max_distance=tolerance, all_matches=True)
    return sorted(int(k) for k in hits)


def plan_vcd(world: World2D, start: ArrayLike, goal: ArrayLike) -> PlanResult:
    """Path from ``start`` to ``goal`` along the vertical-cell-decomposition roadmap.

    Each query point joins the centroid of every cell holding it (a point on a ray
    lies in two); if both lie in one cell, the straight segment is the path. The
    path is collision-free but not shortest.

    Args:
        world: The world.
        start: Start point ``(x, y)`` [m].
        goal: Goal point ``(x, y)`` [m].

    Returns:
        The path, the roadmap and the 2-cells. When start or goal is outside the box
        or inside an obstacle, or when they lie in different free-space islands,
        ``success`` is False and ``reason`` says which.

    Raises:
        InvalidInput: ``start`` or ``goal`` is not a finite point.
    """
    t0 = time.perf_counter()
    q_start, q_goal, decided = open_query(world, start, goal, t0)
    if decided is not None:
        return decided

    decomposition = decompose(world)
    nodes, edges = roadmap(decomposition)
    cells = decomposition.cells
    tree = shapely.STRtree(cells)
    xmin, ymin, xmax, ymax = world.bounds
    tolerance = 1e-9 * max(xmax - xmin, ymax - ymin)
    start_cells = _cells_holding(tree, q_start, tolerance)
    goal_cells = _cells_holding(tree, q_goal, tolerance)
    if not start_cells or not goal_cells:  # a free point is always in some cell
        raise RuntimeError(f"VCD found no cell holding the free point {q_start} or {q_goal}")

    # Query nodes: start and goal, joined to the centroid of each cell holding them.
    s, g = len(nodes), len(nodes) + 1
    nodes = np.concatenate([nodes, q_start[None], q_goal[None]])
    edges = edges + [(s, k) for k in start_cells] + [(k, g) for k in goal_cells]
    if set(start_cells) & set(goal_cells):  # one convex cell holds both
        return PlanResult.found(
            np.stack([q_start, q_goal]),
            time.perf_counter() - t0,
            nodes=nodes,
            edges=edges,
            cells=cells,
        )

    graph = nx.Graph()
    graph.add_nodes_from(range(len(nodes)))
    graph.add_weighted_edges_from((u, v, float(math.dist(nodes[u], nodes[v]))) for u, v in edges)
    try:
        route = nx.dijkstra_path(graph, s, g, weight="weight")
    except nx.NetworkXNoPath:
        return PlanResult.no_path(
            NoPathReason.DIFFERENT_ISLANDS,
            time.perf_counter() - t0,
            nodes=nodes,
            edges=edges,
            cells=cells,
        )
    waypoints = nodes[route]
    repeated = np.all(waypoints[1:] == waypoints[:-1], axis=1)  # a query on a node
    waypoints = waypoints[np.concatenate([[True], ~repeated])]
    return PlanResult.found(
        waypoints, time.perf_counter() - t0, nodes=nodes, edges=edges, cells=cells
    )
