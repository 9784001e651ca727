"""Vertical cell decomposition: hand-built decompositions, roadmap paths, failures."""

import math

import numpy as np
import pytest
import shapely
from shapely.geometry import box

from rrc.planners.path import NoPathReason
from rrc.planners.vertical_cell_decomposition import decompose, plan_vcd, roadmap
from rrc.planners.world2d import Obstacle, World2D

BOUNDS = (0.0, 0.0, 10.0, 10.0)


def boxes(*obstacles):
    return World2D.from_boxes(BOUNDS, obstacles)


def assert_tiles_free_space(world, decomposition):
    cells = decomposition.cells
    assert sum(c.area for c in cells) == pytest.approx(world.free_space.area, abs=1e-9)
    for k, cell in enumerate(cells):
        assert cell.is_valid
        assert cell.area == pytest.approx(cell.convex_hull.area, abs=1e-12)
        assert world.obstacle_union.intersection(cell).area < 1e-12
        for other in cells[k + 1 :]:
            assert cell.intersection(other).area < 1e-12


def assert_collision_free(world, result):
    segments = shapely.linestrings(np.stack([result.waypoints[:-1], result.waypoints[1:]], 1))
    for obstacle in world.obstacles:
        assert not shapely.relate_pattern(segments, obstacle.polygon, "T********").any()
    assert shapely.covers(world.box, segments).all()


def cell_set(decomposition):
    return {c.normalize().wkt for c in decomposition.cells}


def test_empty_world_is_one_cell_and_a_straight_path():
    world = boxes()
    decomposition = decompose(world)
    assert cell_set(decomposition) == {box(*BOUNDS).normalize().wkt}
    assert decomposition.one_cells == []
    result = plan_vcd(world, (1, 2), (4, 6))
    assert result.success and result.length == pytest.approx(5.0)


def test_one_square_gives_four_cells_and_four_rays():
    world = boxes((4, 4, 6, 6))
    decomposition = decompose(world)
    expected = [box(0, 0, 4, 10), box(4, 0, 6, 4), box(4, 6, 6, 10), box(6, 0, 10, 10)]
    assert cell_set(decomposition) == {c.normalize().wkt for c in expected}
    rays = {tuple(map(tuple, s.coords)) for s in decomposition.one_cells}
    assert rays == {((4, 0), (4, 4)), ((4, 6), (4, 10)), ((6, 0), (6, 4)), ((6, 6), (6, 10))}
    assert len(decomposition.adjacency) == 4
    assert_tiles_free_space(world, decomposition)


def test_roadmap_nodes_are_centroids_then_midpoints():
    decomposition = decompose(boxes((4, 4, 6, 6)))
    nodes, edges = roadmap(decomposition)
    n_cells = len(decomposition.cells)
    assert len(nodes) == n_cells + len(decomposition.one_cells)
    for k, cell in enumerate(decomposition.cells):
        np.testing.assert_allclose(nodes[k], cell.centroid.coords[0])
    assert {tuple(nodes[k]) for k in range(n_cells, len(nodes))} == {
        (4, 2),
        (4, 8),
        (6, 2),
        (6, 8),
    }
    assert len(edges) == 2 * len(decomposition.one_cells)


def test_vertices_sharing_an_x_coordinate():
    # Two squares stacked in one column: left, right, below, between, above.
    world = boxes((4, 1, 6, 3), (4, 6, 6, 8))
    decomposition = decompose(world)
    expected = [box(0, 0, 4, 10), box(6, 0, 10, 10)]
    expected += [box(4, 0, 6, 1), box(4, 3, 6, 6), box(4, 8, 6, 10)]
    assert cell_set(decomposition) == {c.normalize().wkt for c in expected}
    assert len(decomposition.one_cells) == 6
    assert_tiles_free_space(world, decomposition)


def test_obstacles_touching_the_box():
    world = boxes((0, 0, 2, 3), (4, 0, 6, 10), (8, 7, 10, 10))
    decomposition = decompose(world)
    assert_tiles_free_space(world, decomposition)
    assert len(decomposition.cells) == 4
    result = plan_vcd(world, (1, 5), (9, 5))
    assert result.reason == NoPathReason.DIFFERENT_ISLANDS
    result = plan_vcd(world, (0, 4), (3, 0))
    assert result.success
    assert_collision_free(world, result)


def test_triangles_and_cells_with_sloped_sides():
    tri = Obstacle.from_vertices([(3, 2), (7, 2), (5, 8)])
    diamond = Obstacle.from_vertices([(8, 0), (9, 1), (8, 2), (7, 1)])
    world = World2D(BOUNDS, (tri, diamond))
    decomposition = decompose(world)
    assert_tiles_free_space(world, decomposition)
    sizes = sorted(len(c.exterior.coords) - 1 for c in decomposition.cells)
    assert 3 in sizes and max(sizes) == 4
    result = plan_vcd(world, (5, 1), (5, 9))
    assert result.success
    assert_collision_free(world, result)


def test_path_runs_through_roadmap_nodes():
    world = boxes((4, 4, 6, 6))
    result = plan_vcd(world, (2, 5), (8, 5))
    assert result.success
    # start (= left-cell centroid) -> ray midpoint -> cell centroid -> ray midpoint ->
    # right-cell centroid (= goal), under or over the square.
    below = [[2, 5], [4, 2], [5, 2], [6, 2], [8, 5]]
    above = [[2, 5], [4, 8], [5, 8], [6, 8], [8, 5]]
    assert result.waypoints.tolist() in (below, above)
    assert result.length == pytest.approx(2 * math.sqrt(13) + 2)
    assert_collision_free(world, result)
    assert len(result.cells) == 4


def test_query_on_a_ray_joins_both_cells():
    world = boxes((4, 4, 6, 6))
    result = plan_vcd(world, (4, 2), (5, 1))
    assert result.success
    assert len(result.waypoints) == 2  # both in the cell under the square


def test_same_cell_is_a_straight_segment():
    result = plan_vcd(boxes((4, 4, 6, 6)), (1, 1), (3, 9))
    assert result.success and len(result.waypoints) == 2
    assert result.length == pytest.approx(math.hypot(2, 8))


def test_corner_contact_blocks_passage():
    # Two squares touching at (5, 5) between two free wedges: the wedges are joined
    # around the squares, never through the contact point.
    world = boxes((3, 3, 5, 5), (5, 5, 7, 7))
    decomposition = decompose(world)
    assert_tiles_free_space(world, decomposition)
    result = plan_vcd(world, (4.5, 5.5), (5.5, 4.5))
    assert result.success
    assert result.length > 4
    assert_collision_free(world, result)


def test_goal_inside_a_ring_of_obstacles_is_an_island():
    world = boxes((2, 2, 8, 3), (2, 7, 8, 8), (2, 3, 3, 7), (7, 3, 8, 7))
    assert_tiles_free_space(world, decompose(world))
    result = plan_vcd(world, (1, 1), (5, 5))
    assert not result.success
    assert result.reason == NoPathReason.DIFFERENT_ISLANDS
    assert result.length == math.inf
    assert len(result.cells) > 0
    assert plan_vcd(world, (4, 4), (6, 6)).success


@pytest.mark.parametrize(
    ("start", "goal", "reason"),
    [
        ((5, 5), (1, 1), NoPathReason.START_IN_COLLISION),
        ((1, 1), (5, 5), NoPathReason.GOAL_IN_COLLISION),
        ((-1, 1), (1, 1), NoPathReason.START_OUTSIDE_BOUNDS),
        ((1, 1), (1, 10.5), NoPathReason.GOAL_OUTSIDE_BOUNDS),
    ],
)
def test_invalid_query_is_a_result_with_a_reason(start, goal, reason):
    result = plan_vcd(boxes((4, 4, 6, 6)), start, goal)
    assert not result.success and result.reason == reason


def test_start_equal_to_goal_is_a_trivial_path():
    result = plan_vcd(boxes((4, 4, 6, 6)), (1, 1), (1, 1))
    assert result.success and result.length == 0.0 and result.waypoints.shape == (1, 2)


def test_free_regions_touching_at_a_vertex_are_separate_islands():
    tri = Obstacle.from_vertices([(2, 0), (4, 0), (3, 10)])
    world = World2D(BOUNDS, (tri,))
    assert_tiles_free_space(world, decompose(world))
    assert plan_vcd(world, (1, 5), (5, 5)).reason == NoPathReason.DIFFERENT_ISLANDS
    assert plan_vcd(world, (1, 5), (3, 10)).success
    assert plan_vcd(world, (3, 10), (5, 5)).success


def test_nearly_collinear_union_edges_tile_exactly():
    # Found by hypothesis: without the 1 nm merge grid the union of these holds a
    # needle-thin hole whose two long edges are equal in floats.
    world = World2D(
        BOUNDS,
        (
            Obstacle.from_vertices([(0, 0), (0, 0.5), (9, 10)]),
            Obstacle.from_vertices([(0, 0), (1.5, 4), (8.5, 8.5)]),
            Obstacle.from_vertices([(1.5, 4), (2, 4.5), (8.5, 8.5)]),
        ),
    )
    assert_tiles_free_space(world, decompose(world))
