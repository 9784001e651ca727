"""Visibility-graph planner: the shortest path among polygonal obstacles.

The roadmap nodes are the obstacle vertices (of the merged obstacles, holes
included) plus the start and the goal; two nodes are joined when the segment
between them lies in the closed free space (obstacle edges qualify). In the plane
a shortest collision-free path bends only at obstacle vertices, so the shortest
path on this graph is the shortest path in the free space.

Point contacts: where obstacles (or an obstacle and a box side) touch at a single
vertex, the free space is pinched to zero width. A path may touch such a vertex
but not slip through it: the vertex gets one node per free angular sector around
it, and segments passing through it must stay in one sector. This keeps the
islands the same as those of the vertical cell decomposition.
"""

from __future__ import annotations

import math
import time

import networkx as nx
import numpy as np
import shapely
from numpy.typing import ArrayLike

from rrc.planners.path import NoPathReason, PlanResult
from rrc.planners.query import open_query
from rrc.planners.world2d import World2D

_TWO_PI = 2.0 * math.pi

Sector = tuple[float, float]
"""A free angular sector around a vertex: ``(start, span)`` [rad], counter-clockwise."""


def _ring_neighbours(world: World2D) -> dict[tuple[float, float], list[tuple[np.ndarray, ...]]]:
    """For every vertex of the blocked set inside the box, its ``(prev, next)`` per ring."""
    neighbours: dict[tuple[float, float], list[tuple[np.ndarray, ...]]] = {}
    box = world.box
    for part in world.blocked.geoms:
        for ring in (part.exterior, *part.interiors):
            coords = np.asarray(ring.coords)[:-1]
            inside = shapely.covers(box, shapely.points(coords))
            for k in np.flatnonzero(inside):
                prev_vertex, next_vertex = coords[k - 1], coords[(k + 1) % len(coords)]
                neighbours.setdefault(tuple(coords[k]), []).append((prev_vertex, next_vertex))
    return neighbours


def _angle(direction: np.ndarray) -> float:
    return math.atan2(direction[1], direction[0]) % _TWO_PI


def _free_sectors(vertex: np.ndarray, rings: list[tuple[np.ndarray, ...]]) -> list[Sector]:
    """The free sectors around ``vertex``, given its ``(prev, next)`` on each blocked ring.

    Each ring visit ``prev -> vertex -> next`` contributes an incoming ray (toward
    ``prev``) and an outgoing ray (toward ``next``), with the blocked set on its left.
    Sorted by angle, the rays alternate, and the free sectors are the gaps that
    start at an incoming ray and end at the following (outgoing) ray. This holds
    both where blocked parts touch at the vertex and where free regions do.
    """
    if len(rings) < 2:
        return [(0.0, _TWO_PI)]
    rays = sorted(
        [(_angle(prev - vertex), True) for prev, _ in rings]
        + [(_angle(nxt - vertex), False) for _, nxt in rings]
    )
    return [
        (angle, (rays[(k + 1) % len(rays)][0] - angle) % _TWO_PI)
        for k, (angle, incoming) in enumerate(rays)
        if incoming
    ]


def _sector_of(direction: np.ndarray, sectors: list[Sector]) -> int:
    """Index of the sector holding ``direction``, or the angularly nearest one."""
    if len(sectors) == 1:
        return 0
    theta = _angle(direction)
    best, best_gap = 0, math.inf
    for k, (start, span) in enumerate(sectors):
        offset = (theta - start) % _TWO_PI
        gap = 0.0 if offset <= span else min(offset - span, _TWO_PI - offset)
        if gap < best_gap:
            best, best_gap = k, gap
    return best


def _vertices(neighbours: dict, world: World2D) -> np.ndarray:
    box_corners = {tuple(c) for c in shapely.get_coordinates(world.box)}
    vertices = [v for v in neighbours if v not in box_corners]
    return np.asarray(vertices, dtype=float).reshape(-1, 2)


def obstacle_vertices(world: World2D) -> np.ndarray:
    """The distinct vertices of the merged obstacles, shells and holes, ``(n, 2)`` [m]."""
    return _vertices(_ring_neighbours(world), world)


def plan_visibility(world: World2D, start: ArrayLike, goal: ArrayLike) -> PlanResult:
    """Shortest collision-free path from ``start`` to ``goal`` on the visibility graph.

    Args:
        world: The world.
        start: Start point ``(x, y)`` [m].
        goal: Goal point ``(x, y)`` [m].

    Returns:
        The shortest path (Euclidean length [m]) and the visibility graph (a vertex
        where obstacles touch appears once per free sector around it). When start or
        goal is outside the box or inside an obstacle, or when they lie in different
        free-space islands, ``success`` is False and ``reason`` says which.

    Raises:
        InvalidInput: ``start`` or ``goal`` is not a finite point.
    """
    t0 = time.perf_counter()
    q_start, q_goal, decided = open_query(world, start, goal, t0)
    if decided is not None:
        return decided

    # Points: obstacle vertices, then start and goal (unless they sit on a vertex).
    neighbours = _ring_neighbours(world)
    points = _vertices(neighbours, world)
    queries = {tuple(q_start), tuple(q_goal)}
    known = {tuple(p) for p in points}
    extra = [q for q in (q_start, q_goal) if tuple(q) not in known]
    points = np.concatenate([points, np.asarray(extra).reshape(-1, 2)])
    row = {tuple(p): k for k, p in enumerate(points)}

    # Sectors: a pinch vertex gets one node per free sector; a query point keeps one
    # node, since the robot standing there may leave into any sector.
    sectors = [_free_sectors(p, neighbours.get(tuple(p), [])) for p in points]
    node_of = {}
    for i, point_sectors in enumerate(sectors):
        count = 1 if tuple(points[i]) in queries else len(point_sectors)
        for k in range(count):
            node_of[i, k] = len(node_of)

    def node(i: int, toward: np.ndarray) -> int:
        if tuple(points[i]) in queries:
            return node_of[i, 0]
        return node_of[i, _sector_of(toward - points[i], sectors[i])]

    # Visible pairs: free segments that do not slip through a pinch between sectors.
    i, j = np.triu_indices(len(points), k=1)
    free = world.segments_free(points[i], points[j])
    i, j = i[free], j[free]
    keep = np.ones(len(i), dtype=bool)
    segments = shapely.linestrings(np.stack([points[i], points[j]], axis=1))
    for pinch, pinch_sectors in zip(points, sectors, strict=True):
        if len(pinch_sectors) < 2:
            continue
        through = shapely.intersects(segments, shapely.Point(pinch))
        for k in np.flatnonzero(through):
            a, b = points[i[k]], points[j[k]]
            if np.array_equal(a, pinch) or np.array_equal(b, pinch):
                continue
            if _sector_of(a - pinch, pinch_sectors) != _sector_of(b - pinch, pinch_sectors):
                keep[k] = False
    i, j = i[keep], j[keep]

    edges = [(node(a, points[b]), node(b, points[a])) for a, b in zip(i, j, strict=True)]
    positions = np.zeros((len(node_of), 2))
    for (p, _), n in node_of.items():
        positions[n] = points[p]
    graph = nx.Graph()
    graph.add_nodes_from(range(len(positions)))
    graph.add_weighted_edges_from(
        (u, v, float(np.hypot(*(positions[u] - positions[v])))) for u, v in edges
    )

    def heuristic(u: int, v: int) -> float:
        return float(np.hypot(*(positions[u] - positions[v])))

    s, g = node_of[row[tuple(q_start)], 0], node_of[row[tuple(q_goal)], 0]
    try:
        route = nx.astar_path(graph, s, g, heuristic=heuristic, weight="weight")
    except nx.NetworkXNoPath:
        return PlanResult.no_path(
            NoPathReason.DIFFERENT_ISLANDS,
            time.perf_counter() - t0,
            nodes=positions,
            edges=edges,
        )
    return PlanResult.found(
        positions[route], time.perf_counter() - t0, nodes=positions, edges=edges
    )
