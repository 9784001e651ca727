"""Both roadmap planners on random worlds (hypothesis, derandomized).

Grid worlds put every coordinate on integers (or halves) so vertices share x
coordinates, obstacles touch each other (along edges and at corners) and lie along
the box sides; float worlds cover general position, triangles sloped edges and
unions with computed vertices.
"""

import numpy as np
import pytest
import shapely
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from rrc.planners.path import path_length
from rrc.planners.vertical_cell_decomposition import decompose, plan_vcd
from rrc.planners.visibility_graph import plan_visibility
from rrc.planners.world2d import Obstacle, World2D

BOUNDS = (0.0, 0.0, 10.0, 10.0)
SETTINGS = settings(derandomize=True, max_examples=150, deadline=None, database=None)


@st.composite
def grid_boxes(draw):
    x0, x1 = sorted(draw(st.lists(st.integers(0, 10), min_size=2, max_size=2, unique=True)))
    y0, y1 = sorted(draw(st.lists(st.integers(0, 10), min_size=2, max_size=2, unique=True)))
    return Obstacle.from_box(x0, y0, x1, y1)


# Floats rounded to a nanometre: general position without the 1e-300 m coordinates
# that only make GEOS raise floating-point underflow flags.
coordinate = st.floats(0, 10).map(lambda v: round(v, 9))


@st.composite
def float_boxes(draw):
    x0, x1 = sorted((draw(coordinate), draw(coordinate)))
    y0, y1 = sorted((draw(coordinate), draw(coordinate)))
    assume(x1 - x0 > 1e-6 and y1 - y0 > 1e-6)
    return Obstacle.from_box(x0, y0, x1, y1)


@st.composite
def triangles(draw):
    corners = draw(
        st.lists(st.tuples(st.integers(0, 20), st.integers(0, 20)), min_size=3, max_size=3)
    )
    polygon = shapely.Polygon(np.asarray(corners, dtype=float) / 2)
    assume(polygon.area > 0.25)
    return Obstacle(polygon)


@st.composite
def float_triangles(draw):
    polygon = shapely.Polygon([(draw(coordinate), draw(coordinate)) for _ in range(3)])
    assume(polygon.is_valid and polygon.area > 1e-3)
    return Obstacle(polygon)


def worlds(obstacle, min_size=0, max_size=6):
    obstacles = st.lists(obstacle, min_size=min_size, max_size=max_size)
    return obstacles.map(lambda obs: World2D(BOUNDS, tuple(obs)))


OBSTACLES = (grid_boxes(), float_boxes(), triangles(), float_triangles())
any_world = st.one_of(*(worlds(o) for o in OBSTACLES))
busy_world = st.one_of(*(worlds(o, 2, 8) for o in OBSTACLES))
point = st.tuples(coordinate, coordinate)
half_grid_point = st.tuples(st.integers(0, 20), st.integers(0, 20)).map(
    lambda p: (p[0] / 2, p[1] / 2)
)
any_point = st.one_of(point, half_grid_point)


def assert_valid_path(world, result, start, goal):
    waypoints = result.waypoints
    np.testing.assert_array_equal(waypoints[0], start)
    np.testing.assert_array_equal(waypoints[-1], goal)
    assert result.length == pytest.approx(path_length(waypoints), abs=1e-12)
    if len(waypoints) < 2:
        return
    segments = shapely.linestrings(np.stack([waypoints[:-1], waypoints[1:]], axis=1))
    assert shapely.covers(world.box, segments).all()
    # Exactly against the merged obstacles the planners see...
    assert not shapely.relate_pattern(segments, world.obstacle_union, "T********").any()
    # ... and, up to the rounding of union vertices, against every original obstacle.
    for obstacle in world.obstacles:
        inside = shapely.intersection(segments, obstacle.polygon.buffer(-1e-9))
        assert shapely.length(inside).max() < 1e-9


@SETTINGS
@given(any_world)
def test_cells_tile_the_free_space(world):
    cells = decompose(world).cells
    assert sum(c.area for c in cells) == pytest.approx(world.free_space.area, abs=1e-9)
    for cell in cells:
        assert cell.is_valid
        assert cell.area == pytest.approx(cell.convex_hull.area, abs=1e-9)
        assert cell.difference(world.free_space).area < 1e-9
    if not cells:  # the obstacles fill the box
        return
    tree = shapely.STRtree(cells)
    left, right = tree.query(np.asarray(cells, dtype=object), predicate="intersects")
    pairs = left < right
    overlaps = shapely.area(
        shapely.intersection(tree.geometries[left[pairs]], tree.geometries[right[pairs]])
    )
    assert np.all(overlaps < 1e-9)


@settings(SETTINGS, max_examples=300)
@given(busy_world, any_point, any_point)
def test_both_planners_agree_and_never_enter_obstacles(world, start, goal):
    assume(world.is_free(start) and world.is_free(goal))
    visibility = plan_visibility(world, start, goal)
    vcd = plan_vcd(world, start, goal)

    # Same islands: a path exists for one method exactly when it does for the other.
    assert visibility.success == vcd.success, (visibility.reason, vcd.reason)
    if not visibility.success:
        assert visibility.reason == vcd.reason == "start and goal in different free-space islands"
        return
    assert_valid_path(world, visibility, start, goal)
    assert_valid_path(world, vcd, start, goal)

    # The visibility graph is shortest: never longer than the VCD path nor shorter
    # than the straight line, and the straight line when that touches nothing (a
    # free segment that touches may still slip through a point contact).
    distance = float(np.hypot(*np.subtract(goal, start)))
    assert distance - 1e-9 <= visibility.length <= vcd.length + 1e-9
    if start != goal:
        line = shapely.LineString([start, goal])
        if line.relate_pattern(world.blocked, "FF*******"):  # interior meets nothing
            assert visibility.length == pytest.approx(distance, abs=1e-12)


@SETTINGS
@given(worlds(grid_boxes()), any_point)
def test_query_inside_an_obstacle_is_refused_by_both(world, goal):
    assume(world.in_collision(goal))
    start = next((p for p in [(0, 0), (10, 10), (0, 10), (10, 0)] if world.is_free(p)), None)
    assume(start is not None)
    for result in (plan_visibility(world, start, goal), plan_vcd(world, start, goal)):
        assert not result.success and result.reason == "goal in collision"
