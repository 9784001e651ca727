"""World2D / Obstacle construction and validation, PlanResult helpers."""

import math

import numpy as np
import pytest
from shapely.geometry import Polygon

from rrc.common.errors import InvalidInput, NonFiniteInput
from rrc.planners.path import NoPathReason, PlanResult, path_length
from rrc.planners.query import as_point, query_failure
from rrc.planners.world2d import Obstacle, World2D

BOUNDS = (0.0, 0.0, 10.0, 10.0)


def test_obstacle_from_vertices_and_box_agree():
    a = Obstacle.from_vertices([(1, 1), (3, 1), (3, 2), (1, 2)])
    b = Obstacle.from_box(1, 1, 3, 2)
    assert a.polygon.equals(b.polygon)
    assert a.polygon.area == pytest.approx(2.0)


def test_obstacle_accepts_clockwise_and_closed_rings():
    ccw = Obstacle.from_vertices([(0, 0), (1, 0), (0, 1)])
    cw_closed = Obstacle.from_vertices([(0, 0), (0, 1), (1, 0), (0, 0)])
    assert ccw.polygon.equals(cw_closed.polygon)


@pytest.mark.parametrize(
    "vertices",
    [
        [(0, 0), (1, 1), (2, 2)],  # collinear: zero area
        [(0, 0), (1, 0), (1, 0)],  # repeated vertex: zero area
        [(0, 0), (2, 2), (2, 0), (0, 2)],  # bow tie: self-crossing
    ],
)
def test_degenerate_polygon_is_rejected_naming_vertices(vertices):
    with pytest.raises(InvalidInput, match="degenerate") as info:
        Obstacle.from_vertices(vertices)
    assert info.value.field == "vertices"


@pytest.mark.parametrize("vertices", [[(0, 0), (1, 0)], [0, 1, 2], [[0, 1, 2], [3, 4, 5]]])
def test_wrong_vertex_shape_is_rejected(vertices):
    with pytest.raises(InvalidInput) as info:
        Obstacle.from_vertices(vertices)
    assert info.value.field == "vertices"


def test_non_finite_vertex_is_rejected():
    with pytest.raises(NonFiniteInput) as info:
        Obstacle.from_vertices([(0, 0), (1, math.nan), (0, 1)])
    assert info.value.field == "vertices"


@pytest.mark.parametrize(
    ("box", "field"),
    [
        ((0, 0, 0, 1), "xmax"),
        ((0, 1, 1, 1), "ymax"),
        ((2, 0, 1, 1), "xmax"),
        ((0, 0, math.inf, 1), "xmax"),
    ],
)
def test_bad_box_names_the_field(box, field):
    with pytest.raises(InvalidInput) as info:
        Obstacle.from_box(*box)
    assert info.value.field == field


def test_obstacle_rejects_non_polygon():
    with pytest.raises(InvalidInput) as info:
        Obstacle(polygon=[(0, 0), (1, 0), (0, 1)])
    assert info.value.field == "polygon"


@pytest.mark.parametrize(
    "bounds",
    [(0, 0, 0, 1), (0, 1, 1, 0), (0, 0, 1), (0, 0, math.nan, 1), (0, 0, 1, math.inf), None],
)
def test_bad_bounds_are_rejected(bounds):
    with pytest.raises(InvalidInput) as info:
        World2D(bounds=bounds)
    assert info.value.field == "bounds"


@pytest.mark.parametrize("box", [(9, 9, 11, 11), (11, 11, 12, 12), (-1, 2, 1, 3)])
def test_obstacle_outside_the_box_is_rejected_naming_its_index(box):
    with pytest.raises(InvalidInput, match="not inside") as info:
        World2D.from_boxes(BOUNDS, [(1, 1, 2, 2), box])
    assert info.value.field == "obstacles[1]"


def test_obstacle_touching_the_box_is_allowed():
    world = World2D.from_boxes(BOUNDS, [(0, 0, 10, 1), (0, 0, 1, 10)])
    assert len(world.merged_obstacles) == 1


def test_non_obstacle_element_is_rejected():
    with pytest.raises(InvalidInput) as info:
        World2D(BOUNDS, (Polygon([(0, 0), (1, 0), (0, 1)]),))
    assert info.value.field == "obstacles[0]"


def test_overlapping_obstacles_are_merged_and_oriented():
    world = World2D.from_boxes(BOUNDS, [(1, 1, 3, 3), (2, 2, 4, 4), (6, 6, 7, 7)])
    assert len(world.merged_obstacles) == 2
    assert sum(p.area for p in world.merged_obstacles) == pytest.approx(7 + 1)
    assert all(p.exterior.is_ccw for p in world.merged_obstacles)
    assert world.free_space.area == pytest.approx(100 - 8)


def test_ring_of_obstacles_merges_into_a_polygon_with_a_hole():
    world = World2D.from_boxes(BOUNDS, [(2, 2, 8, 3), (2, 7, 8, 8), (2, 3, 3, 7), (7, 3, 8, 7)])
    (ring,) = world.merged_obstacles
    assert len(ring.interiors) == 1
    assert not ring.interiors[0].is_ccw


def test_point_classification():
    world = World2D.from_boxes(BOUNDS, [(4, 4, 6, 6), (0, 0, 10, 1)])
    assert world.is_free((2, 5))
    assert world.is_free((4, 5))  # on an obstacle edge
    assert world.is_free((0, 5))  # on a box side
    assert world.in_collision((5, 5))
    assert not world.contains((11, 5))
    assert world.in_collision((5, 0))  # on the box side an obstacle lies along
    assert world.is_free((5, 1))


def test_segments_free():
    world = World2D.from_boxes(BOUNDS, [(4, 4, 6, 6), (0, 0, 10, 1)])
    a = np.array([(2, 5), (4, 4), (4, 4), (2, 4), (0, 5), (2, 1), (2, 0.5)])
    b = np.array([(8, 5), (6, 6), (6, 4), (8, 4), (0, 9), (8, 1), (8, 0.5)])
    # crosses / diagonal / along an edge / grazing two vertices / box side / on top / inside
    assert world.segments_free(a, b).tolist() == [False, False, True, True, True, True, False]


def test_query_checks_in_order():
    world = World2D.from_boxes(BOUNDS, [(4, 4, 6, 6)])
    free = np.array([1.0, 1.0])
    assert query_failure(world, free, free) is None
    assert query_failure(world, np.array([-1.0, 0]), free) is NoPathReason.START_OUTSIDE_BOUNDS
    assert query_failure(world, np.array([5.0, 5]), free) is NoPathReason.START_IN_COLLISION
    assert query_failure(world, free, np.array([5.0, 11])) is NoPathReason.GOAL_OUTSIDE_BOUNDS
    assert query_failure(world, free, np.array([5.0, 5])) is NoPathReason.GOAL_IN_COLLISION
    assert NoPathReason.GOAL_IN_COLLISION == "goal in collision"


@pytest.mark.parametrize("value", [(1, 2, 3), "ab", (1, math.nan), None])
def test_as_point_rejects_bad_points(value):
    with pytest.raises(InvalidInput) as info:
        as_point(value, "start")
    assert info.value.field == "start"


def test_plan_result_records():
    found = PlanResult.found([(0, 0), (3, 4), (3, 5)], planning_time_s=0.1)
    assert found.success and found.reason is None
    assert found.length == pytest.approx(6.0)
    assert found.waypoints.shape == (3, 2)
    lost = PlanResult.no_path(NoPathReason.DIFFERENT_ISLANDS, planning_time_s=0.1)
    assert not lost.success and lost.length == math.inf and lost.waypoints.shape == (0, 2)
    assert path_length([(1, 1)]) == 0.0


def test_bounds_and_obstacles_are_rounded_to_the_grid():
    third = 1 / 3
    world = World2D.from_boxes((0, 0, third, 1), [(0.1, 0.1, third, 0.2)])
    assert world.bounds == (0.0, 0.0, 0.333333333, 1.0)
    (merged,) = world.merged_obstacles
    assert merged.bounds[2] == world.bounds[2]  # still flush with the box side
    assert world.free_space.area == pytest.approx(world.box.area - merged.area, abs=1e-15)


def test_huge_bounds_are_rejected():
    with pytest.raises(InvalidInput, match="within") as info:
        World2D(bounds=(0, 0, 1e7, 1))
    assert info.value.field == "bounds"
