"""Visibility-graph planner: exact shortest lengths on hand-built worlds, failures."""

import math

import numpy as np
import pytest

from rrc.common.errors import InvalidInput
from rrc.planners.path import NoPathReason
from rrc.planners.visibility_graph import obstacle_vertices, plan_visibility
from rrc.planners.world2d import Obstacle, World2D

BOUNDS = (0.0, 0.0, 10.0, 10.0)


def boxes(*obstacles):
    return World2D.from_boxes(BOUNDS, obstacles)


def assert_path(result, start, goal, length):
    assert result.success, result.reason
    assert result.reason is None
    np.testing.assert_array_equal(result.waypoints[0], start)
    np.testing.assert_array_equal(result.waypoints[-1], goal)
    assert result.length == pytest.approx(length, abs=1e-12)


def test_empty_world_is_a_straight_line():
    result = plan_visibility(boxes(), (1, 2), (4, 6))
    assert_path(result, (1, 2), (4, 6), 5.0)
    assert len(result.waypoints) == 2


def test_one_square_between_start_and_goal():
    # Around a corner on either side: two slants of sqrt(2^2 + 1^2) and the 2 m top edge.
    result = plan_visibility(boxes((4, 4, 6, 6)), (2, 5), (8, 5))
    assert_path(result, (2, 5), (8, 5), 2 * math.sqrt(5) + 2)
    assert len(result.waypoints) == 4


def test_two_obstacles_force_a_zigzag():
    # A wall up from the floor, then one down from the ceiling: over the first, under
    # the second; both run along the obstacle edges (2,6)-(3,6) and (6,4)-(7,4).
    world = boxes((2, 0, 3, 6), (6, 4, 7, 10))
    result = plan_visibility(world, (1, 1), (9, 9))
    expected = math.sqrt(26) + 1 + math.sqrt(13) + 1 + math.sqrt(29)
    assert_path(result, (1, 1), (9, 9), expected)
    np.testing.assert_array_equal(
        result.waypoints, [(1, 1), (2, 6), (3, 6), (6, 4), (7, 4), (9, 9)]
    )


def test_wall_on_the_floor_seals_the_floor():
    # The wall lies along the box bottom: no zero-width corridor under it.
    result = plan_visibility(boxes((2, 0, 3, 6)), (1, 0), (4, 0))
    assert_path(result, (1, 0), (4, 0), 2 * math.sqrt(37) + 1)


def test_path_along_an_obstacle_edge():
    result = plan_visibility(boxes((2, 4, 8, 6)), (1, 6), (9, 6))
    assert_path(result, (1, 6), (9, 6), 8.0)
    assert len(result.waypoints) == 2


def test_grazing_collinear_vertices_of_two_obstacles():
    result = plan_visibility(boxes((2, 0.5, 3, 5), (5, 0.5, 6, 5)), (0, 5), (10, 5))
    assert_path(result, (0, 5), (10, 5), 10.0)


def test_diagonal_between_two_vertices_of_one_obstacle_is_blocked():
    result = plan_visibility(boxes((4, 4, 6, 6)), (4, 4), (6, 6))
    assert_path(result, (4, 4), (6, 6), 4.0)


def test_diagonal_of_a_concave_obstacle_is_blocked():
    # An L between two of its vertices: the straight line runs through the solid part
    # and the reflex corner (4, 4); the path cuts across the notch instead.
    ell = Obstacle.from_vertices([(2, 2), (6, 2), (6, 4), (4, 4), (4, 6), (2, 6)])
    world = World2D(BOUNDS, (ell,))
    result = plan_visibility(world, (2, 6), (6, 2))
    assert_path(result, (2, 6), (6, 2), 4 + 2 * math.sqrt(2))
    np.testing.assert_array_equal(result.waypoints, [(2, 6), (4, 6), (6, 4), (6, 2)])


def test_triangle_obstacle():
    tri = Obstacle.from_vertices([(3, 2), (7, 2), (5, 8)])
    result = plan_visibility(World2D(BOUNDS, (tri,)), (5, 1), (5, 9))
    # Around a base vertex, then straight to the goal: (3,2)-(5,9) is steeper than the
    # edge (3,2)-(5,8), so it clears the apex.
    assert_path(result, (5, 1), (5, 9), math.sqrt(5) + math.sqrt(53))
    assert len(result.waypoints) == 3


def test_corner_contact_does_not_let_the_path_slip_through():
    # The two squares touch at (5, 5): the straight line through the contact is not a
    # path; go around either square: sqrt(2.5) + 2 + 2 + sqrt(2.5).
    world = boxes((3, 3, 5, 5), (5, 5, 7, 7))
    result = plan_visibility(world, (3.5, 6.5), (6.5, 3.5))
    assert_path(result, (3.5, 6.5), (6.5, 3.5), 4 + math.sqrt(10))
    # The contact vertex has two nodes, one per free sector.
    assert np.sum(np.all(result.nodes == (5, 5), axis=1)) == 2


def test_touching_the_contact_vertex_from_one_side_is_allowed():
    world = boxes((3, 3, 5, 5), (5, 5, 7, 7))
    result = plan_visibility(world, (6.5, 3.5), (5, 5))
    assert_path(result, (6.5, 3.5), (5, 5), math.sqrt(4.5))


def test_start_equal_to_goal_is_a_trivial_path():
    result = plan_visibility(boxes((4, 4, 6, 6)), (1, 1), (1, 1))
    assert_path(result, (1, 1), (1, 1), 0.0)
    assert result.waypoints.shape == (1, 2)


def test_start_on_a_vertex():
    result = plan_visibility(boxes((4, 4, 6, 6)), (6, 6), (8, 6))
    assert_path(result, (6, 6), (8, 6), 2.0)


@pytest.mark.parametrize(
    ("start", "goal", "reason"),
    [
        ((5, 5), (1, 1), NoPathReason.START_IN_COLLISION),
        ((1, 1), (5, 5), NoPathReason.GOAL_IN_COLLISION),
        ((-1, 1), (1, 1), NoPathReason.START_OUTSIDE_BOUNDS),
        ((1, 1), (1, 10.5), NoPathReason.GOAL_OUTSIDE_BOUNDS),
        ((5, 5), (5, 5), NoPathReason.START_IN_COLLISION),
    ],
)
def test_invalid_query_is_a_result_with_a_reason(start, goal, reason):
    result = plan_visibility(boxes((4, 4, 6, 6)), start, goal)
    assert not result.success
    assert result.reason == reason
    assert result.length == math.inf
    assert result.waypoints.shape == (0, 2)


def test_goal_inside_a_ring_of_obstacles_is_an_island():
    world = boxes((2, 2, 8, 3), (2, 7, 8, 8), (2, 3, 3, 7), (7, 3, 8, 7))
    result = plan_visibility(world, (1, 1), (5, 5))
    assert not result.success
    assert result.reason == NoPathReason.DIFFERENT_ISLANDS
    # ... while two points inside the ring still connect.
    assert_path(plan_visibility(world, (4, 4), (6, 6)), (4, 4), (6, 6), 2 * math.sqrt(2))


def test_wall_across_the_box_splits_it():
    result = plan_visibility(boxes((4, 0, 6, 10)), (1, 5), (9, 5))
    assert result.reason == NoPathReason.DIFFERENT_ISLANDS


def test_malformed_query_raises():
    with pytest.raises(InvalidInput) as info:
        plan_visibility(boxes(), (1, 2, 3), (1, 1))
    assert info.value.field == "start"


def test_nodes_are_obstacle_vertices():
    world = boxes((4, 4, 6, 6), (0, 0, 1, 1))
    vertices = {tuple(v) for v in obstacle_vertices(world)}
    # The box corner (0, 0) is covered by the second obstacle; its other corners stay.
    assert vertices == {(4, 4), (6, 4), (6, 6), (4, 6), (1, 0), (1, 1), (0, 1)}


def test_free_regions_touching_at_a_vertex_are_separate_islands():
    # The apex touches the ceiling: left and right of the triangle meet only there.
    tri = Obstacle.from_vertices([(2, 0), (4, 0), (3, 10)])
    world = World2D(BOUNDS, (tri,))
    result = plan_visibility(world, (1, 5), (5, 5))
    assert result.reason == NoPathReason.DIFFERENT_ISLANDS
    # The apex itself is reachable from both sides.
    assert plan_visibility(world, (1, 5), (3, 10)).success
    assert plan_visibility(world, (3, 10), (5, 5)).success


def test_path_along_a_box_side_does_not_slip_past_a_vertex_touching_it():
    # The second triangle touches the left side at (0, 0.5); the straight run up the
    # side is free of interiors but squeezes through that point.
    world = World2D(
        BOUNDS,
        (
            Obstacle.from_vertices([(0, 0), (0.5, 0.5), (1.5, 0)]),
            Obstacle.from_vertices([(0, 0.5), (0.5, 1), (2, 1)]),
        ),
    )
    assert world.segments_free([(0, 0)], [(0, 1)])[0]
    result = plan_visibility(world, (0, 0), (0, 1))
    assert result.success
    assert result.length > 1 + 1e-3
