"""PRM in joint space: MuJoCo collision checks, reproducibility, checked edges, no-path reasons."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from rrc.common.errors import InvalidInput
from rrc.models import load_robot
from rrc.planners.path import NoPathReason
from rrc.planners.prm import (
    RESOLUTION,
    CollisionChecker,
    PrmSettings,
    Roadmap,
    _bisection_order,
    plan_prm,
)
from rrc.scenes.obstacles import BoxObstacle, PrismObstacle
from rrc.scenes.scene import PREFIX, compile_scene
from rrc.scenes.simulation import Simulation

# Panda: a wall between home and a configuration behind it (its TCP at (0.45, 0.3, 0.25)).
PANDA_WALL = (BoxObstacle("wall", (0.45, 0.17, 0.3), (0.3, 0.04, 0.4)),)
# planar2: a wall across the +x axis near the base; joint1 stops at +-pi, so the
# configurations with q1 > 0 and those with q1 < 0 are two islands.
PLANAR_SPLIT = (PrismObstacle("split", ((0.3, -0.05), (0.7, -0.05), (0.7, 0.05), (0.3, 0.05)),
                              (-0.1, 0.1)),)
SMALL = PrmSettings(samples=150, max_samples=450, seed=3)


@pytest.fixture(scope="module")
def panda():
    return load_robot("panda")


@pytest.fixture(scope="module")
def panda_checker(panda):
    return CollisionChecker(panda, PANDA_WALL)


@pytest.fixture(scope="module")
def panda_goal(panda, panda_checker):
    from rrc.law.task import Target
    from rrc.loop.planned_reach import goal_configurations

    candidates, _ = goal_configurations(panda, Target([0.45, 0.3, 0.25]), panda.home,
                                        panda_checker, np.random.default_rng(0), "position")
    return candidates[0]


@pytest.mark.parametrize("name", ["planar2", "panda", "ur5"])
def test_no_self_pair_is_excluded_at_home_and_home_is_free(name):
    # Measured: no robot geom pair touches at home, so nothing beyond MuJoCo's own
    # parent-child filter is excluded; home is free with the clearance.
    checker = CollisionChecker(load_robot(name))
    assert checker.excluded_pairs == ()
    assert checker.is_free(load_robot(name).home)


@pytest.mark.parametrize("name", ["panda", "ur5"])
def test_checker_agrees_with_mj_forward_on_a_fresh_data(name):
    robot = load_robot(name)
    checker = CollisionChecker(robot, clearance=0.0)
    model = compile_scene(robot)
    data = mujoco.MjData(model)
    robot_geom = np.array([model.body(b).name.startswith(PREFIX) for b in model.geom_bodyid])
    rng = np.random.default_rng(0)
    disagreements = 0
    for _ in range(200):
        q = rng.uniform(robot.lower, robot.upper)
        data.qpos[: robot.nq] = q
        mujoco.mj_forward(model, data)
        touching = any(robot_geom[g1] or robot_geom[g2]
                       for g1, g2 in data.contact.geom[: data.ncon])
        disagreements += touching != checker.in_collision(q)
    assert disagreements == 0


def test_planning_does_not_disturb_a_simulation(panda, panda_checker, panda_goal):
    simulation = Simulation(panda, obstacles=PANDA_WALL)
    simulation.reset(panda.home)
    before = (simulation.q, simulation.data.time, simulation.data.ncon)
    plan_prm(panda_checker, panda.home, panda_goal, SMALL)
    assert np.array_equal(simulation.q, before[0])
    assert (simulation.data.time, simulation.data.ncon) == before[1:]


def test_the_straight_joint_segment_collides_the_prm_path_does_not(panda, panda_checker,
                                                                   panda_goal):
    assert not panda_checker.segment_free(panda.home, panda_goal)
    result = plan_prm(panda_checker, panda.home, panda_goal, SMALL)
    assert result.success and result.reason is None
    assert np.array_equal(result.waypoints[0], panda.home)
    assert np.array_equal(result.waypoints[-1], panda_goal)
    assert len(result.waypoints) >= 3
    assert result.length >= np.linalg.norm(panda_goal - panda.home)


def test_same_seed_same_path_other_seed_other_roadmap(panda, panda_checker, panda_goal):
    first = plan_prm(panda_checker, panda.home, panda_goal, SMALL)
    again = plan_prm(CollisionChecker(panda, PANDA_WALL), panda.home, panda_goal, SMALL)
    assert np.array_equal(first.waypoints, again.waypoints)
    assert np.array_equal(first.nodes, again.nodes)
    other = plan_prm(panda_checker, panda.home, panda_goal,
                     PrmSettings(samples=150, max_samples=450, seed=4))
    assert not np.array_equal(first.nodes, other.nodes)


def test_every_returned_edge_is_free_rechecked_five_times_finer(panda, panda_checker,
                                                                panda_goal):
    result = plan_prm(panda_checker, panda.home, panda_goal, SMALL)
    fresh = CollisionChecker(panda, PANDA_WALL)  # independent model and data
    for a, b in zip(result.waypoints[:-1], result.waypoints[1:], strict=True):
        steps = int(np.ceil(np.max(np.abs(b - a)) / (RESOLUTION / 5)))
        for t in np.linspace(0.0, 1.0, steps + 1):
            assert not fresh.in_collision(a + (b - a) * t)


def test_start_or_goal_in_collision_is_a_named_no_path(panda, panda_checker, panda_goal):
    inside = panda.home.copy()
    inside[:2] = (0.4, 0.0)  # turned towards the wall and leaning forward: the hand is in it
    assert panda_checker.in_collision(inside)
    start = plan_prm(panda_checker, inside, panda_goal, SMALL)
    assert not start.success and start.reason == NoPathReason.START_IN_COLLISION
    assert "obstacle/wall" in start.detail and len(start.waypoints) == 0
    goal = plan_prm(panda_checker, panda.home, inside, SMALL)
    assert goal.reason == NoPathReason.GOAL_IN_COLLISION and goal.length == np.inf


def test_outside_the_joint_limits_is_a_named_no_path(panda, panda_checker):
    outside = panda.home.copy()
    outside[3] = 0.5  # panda_joint4 stops at -0.07 rad
    result = plan_prm(panda_checker, outside, panda.home, SMALL)
    assert result.reason == NoPathReason.START_OUTSIDE_BOUNDS


def test_goal_on_another_island_is_a_named_no_path():
    robot = load_robot("planar2")
    checker = CollisionChecker(robot, PLANAR_SPLIT)
    start, goal = np.array([0.8, 0.5]), np.array([-0.8, 0.5])
    assert checker.is_free(start) and checker.is_free(goal)
    result = plan_prm(checker, start, goal, PrmSettings(samples=200, max_samples=600))
    assert not result.success and result.reason == NoPathReason.DIFFERENT_ISLANDS
    assert "600 samples" in result.detail
    # On one island the same roadmap answers.
    roadmap = Roadmap(checker, PrmSettings(samples=200, max_samples=600))
    assert roadmap.query(start, np.array([2.8, -1.0])).success


def test_direct_segment_skips_the_roadmap():
    robot = load_robot("planar2")
    result = plan_prm(CollisionChecker(robot), robot.home, robot.home + 0.3)
    assert result.success and len(result.waypoints) == 2 and len(result.nodes) == 0


def test_non_convex_prism_is_cut_into_convex_geoms():
    # A U open towards the base around planar2's stretched arm: the links lie in the
    # notch, which a convex hull of the U would fill.
    u_shape = ((1.5, -0.3), (2.3, -0.3), (2.3, 0.3), (1.5, 0.3), (1.5, 0.15), (2.15, 0.15),
               (2.15, -0.15), (1.5, -0.15))
    prism = PrismObstacle("u", u_shape, (-0.1, 0.1))
    assert len(prism.convex_pieces()) >= 2
    robot = load_robot("planar2")
    checker = CollisionChecker(robot, (prism,), clearance=0.0)
    assert checker.is_free([0.0, 0.0])  # stretched along +x, inside the notch
    assert not checker.is_free([0.12, 0.0])  # through the U's upper arm


def test_min_sigma_makes_singular_configurations_not_free():
    robot = load_robot("planar2")
    checker = CollisionChecker(robot, min_sigma=0.02)
    assert not checker.is_free([0.3, 0.0])  # stretched: sigma_min = 0
    assert "singularity" in checker.why_not_free([0.3, 0.0])
    assert checker.is_free(robot.home)
    # An edge across the stretched configuration is not free at the default resolution.
    assert not checker.segment_free([0.3, -0.4], [0.3, 0.4])


@pytest.mark.parametrize("steps", [1, 2, 3, 7, 16, 33])
def test_bisection_order_visits_every_step_once(steps):
    order = _bisection_order(steps)
    assert sorted(order) == list(range(steps + 1))
    assert order[:2] == [0, steps]


def test_settings_are_validated():
    with pytest.raises(InvalidInput, match="neighbours"):
        PrmSettings(neighbours=0)
    with pytest.raises(InvalidInput, match="resolution"):
        PrmSettings(resolution=-0.1)
    with pytest.raises(InvalidInput, match="clearance"):
        CollisionChecker(load_robot("planar2"), clearance=float("nan"))
    with pytest.raises(InvalidInput, match="start"):
        plan_prm(CollisionChecker(load_robot("planar2")), [0.0], [0.0, 0.0])
