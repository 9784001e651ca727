"""The seeded random-reach generator (rrc.bench.random_reaches), on tiny settings."""

import numpy as np
import pytest

from rrc.bench.random_reaches import (
    KINDS,
    SIGMA_GUARD,
    RandomReach,
    generate,
    parse_id,
    reach_by_id,
)
from rrc.common.errors import InvalidInput
from rrc.models import load_robot
from rrc.scenes.contacts import ContactCounter
from rrc.scenes.simulation import Simulation
from rrc.suite.task_file import planar_residual


def test_same_seed_same_reaches_other_seed_others_and_one_reach_alone_is_the_same():
    first = generate("planar2", 5, kinds=["random_pair", "boundary"], per_kind=2)
    again = generate("planar2", 5, kinds=["random_pair", "boundary"], per_kind=2)
    assert [r.as_json() for r in first] == [r.as_json() for r in again]
    assert [r.id for r in first] == ["planar2-random_pair-000", "planar2-random_pair-001",
                                     "planar2-boundary-000", "planar2-boundary-001"]
    other = generate("planar2", 6, kinds=["random_pair"], per_kind=1)
    assert other[0].start != first[0].start
    assert reach_by_id("planar2-boundary-001", 5) == first[3]
    assert RandomReach.from_json(first[1].as_json()) == first[1]


@pytest.mark.parametrize("robot_name", ["panda", "ur5"])
def test_starts_and_goals_are_collision_free_and_inside_the_limits(robot_name):
    robot = load_robot(robot_name)
    counter = ContactCounter(Simulation(robot))
    reaches = generate(robot_name, 11, kinds=["random_pair", "boundary"], per_kind=2)
    for reach in reaches:
        for values in (reach.start, reach.goal_q):
            q = np.array(values)
            assert np.all(q > robot.lower) and np.all(q < robot.upper)
            assert not counter.touching(q)
    for reach in (r for r in reaches if r.kind == "boundary"):
        for values in (reach.start, reach.goal_q):
            margin = np.minimum(np.array(values) - robot.lower, robot.upper - np.array(values))
            assert np.sum(margin < 0.1 + 1e-9) >= 2


def test_singular_kinds_lie_below_the_guard_threshold():
    # Two in three draw sigma_min in [1e-3, 0.05], the third (index 2) in [1e-5, 1e-3].
    reaches = generate("ur5", 3, kinds=["singular_goal"], per_kind=3)
    sigmas = [r.goal_sigma for r in reaches]
    assert max(sigmas) < SIGMA_GUARD
    for reach, sigma in zip(reaches, sigmas, strict=True):  # within 3x of the drawn level
        index = int(reach.id.rsplit("-", 1)[1])
        assert sigma <= 3e-3 if index == 2 else sigma >= 1e-3 / 3
    assert min(sigmas) < 3e-3


def test_unreachable_residuals_are_the_true_closest_distances():
    robot = load_robot("planar2")
    for reach in generate("planar2", 2, kinds=["outside", "hole"], per_kind=1):
        assert reach.expect == "closest" and reach.residual >= 0.02 - 1e-9
        assert reach.residual == pytest.approx(planar_residual(robot, np.array(reach.target)),
                                               abs=1e-9)


@pytest.mark.parametrize(("call", "field"), [
    (lambda: generate("robby"), "robot"),
    (lambda: generate("panda", kinds=["outside"]), "kind"),
    (lambda: generate("panda", -1), "--seed"),
    (lambda: generate("panda", 1.5), "--seed"),
    (lambda: generate("panda", per_kind=0), "per_kind"),
    (lambda: parse_id("panda-random_pair-999"), "reach id"),
    (lambda: parse_id("planar2-max_reach-000"), "reach id"),
    (lambda: parse_id("nonsense"), "reach id"),
])
def test_bad_input_is_one_line_naming_the_field(call, field):
    with pytest.raises(InvalidInput) as error:
        call()
    assert error.value.field == field and "\n" not in str(error.value)


def test_the_set_has_the_issues_sizes():
    from rrc.bench.random_bench import ROBOTS

    sizes = {robot: sum(count for _, count in KINDS[robot]) for robot in ROBOTS}
    assert sizes == {"panda": 180, "ur5": 180, "planar2": 100}  # the benchmark's 460
    assert sum(count for kind, count in KINDS["panda"] if kind.startswith("pose")) == 30
    assert parse_id("ur5-pose_singular_goal-004") == ("ur5", "pose_singular_goal", 4)


def test_the_other_shipped_arms_get_the_spatial_kinds_and_the_set_is_unchanged():
    """ur10, z1 and so100 generate; the benchmark's own reaches are still the results file's."""
    import json
    from pathlib import Path

    stored = json.loads((Path(__file__).parents[1] / "docs" / "random_reaches.json").read_text())
    by_id = {reach["id"]: reach for reach in stored["reaches"]}
    # The same reaches, up to the last bits of the computed figures (sigma, FK: LAPACK and
    # the CPU's vector units round differently from one machine to the next).
    for reach_id in ("planar2-outside-003", "panda-random_pair-011", "ur5-pose_random-002"):
        made, kept = reach_by_id(reach_id).as_json(), by_id[reach_id]
        assert made.keys() == kept.keys()
        for key, value in kept.items():
            if isinstance(value, float | list):
                assert made[key] == pytest.approx(value, rel=1e-9, abs=1e-12), key
            else:
                assert made[key] == value, key
    for name in ("ur10", "z1", "so100"):
        robot = load_robot(name)
        reaches = generate(name, 3, kinds=["random_home", "pose_singular_goal"], per_kind=1)
        assert [r.id for r in reaches] == [f"{name}-random_home-000",
                                           f"{name}-pose_singular_goal-000"]
        assert reaches[1].mask == "pose" and reaches[1].goal_sigma < SIGMA_GUARD
        for reach in reaches:
            assert len(reach.start) == robot.nq and reach.duration == 6.0
        assert reach_by_id(reaches[1].id, 3) == reaches[1]


def _user_arm(folder, name):
    """z1 as a user's robot file, under its own name."""
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / "arm.toml"
    path.write_text(f'name = "{name}"\nsource = "example-robot-data:z1_description/urdf/'
                    f'z1.urdf"\ntcp = "gripperStator"\n')
    return str(path)


def test_a_robot_file_gets_the_spatial_kinds_named_by_its_arm(tmp_path):
    from rrc.bench.random_reaches import SPATIAL_KINDS, kinds_of

    path = _user_arm(tmp_path / "a", "my-z1")
    assert kinds_of(path) == SPATIAL_KINDS
    reaches = generate(path, 3, kinds=["random_home", "boundary"], per_kind=1)
    assert [r.id for r in reaches] == ["my_z1-random_home-000", "my_z1-boundary-000"]
    assert all(r.robot == path and r.duration == 6.0 and len(r.start) == 6 for r in reaches)
    assert parse_id(reaches[1].id) == ("my_z1", "boundary", 0)
    # The same arm file elsewhere gives the same reaches; another name, other reaches.
    elsewhere = generate(_user_arm(tmp_path / "b", "my-z1"), 3, kinds=["random_home"],
                         per_kind=1)
    assert elsewhere[0].start == reaches[0].start and elsewhere[0].target == reaches[0].target
    renamed = generate(_user_arm(tmp_path / "c", "other"), 3, kinds=["random_home"],
                       per_kind=1)
    assert renamed[0].target != reaches[0].target
    # Starts and goals collision-free and inside the limits, as for a shipped arm.
    robot = load_robot(path)
    counter = ContactCounter(Simulation(robot))
    for reach in reaches:
        for q in (reach.start, reach.goal_q):
            assert np.all(np.array(q) > robot.lower) and np.all(np.array(q) < robot.upper)
            assert not counter.touching(np.array(q))


def test_a_home_in_contact_is_refused_naming_the_field(tmp_path, capsys):
    # UR3's URDF with no home given: all zeros, the arm stretched flat, the wrist in the
    # table. Half the kinds start at home: every such reach would start in contact.
    from rrc.bench.random_bench import make_tasks
    from rrc.cli import main

    path = tmp_path / "ur3.toml"
    path.write_text('name = "ur3"\nsource = "example-robot-data:ur_description/urdf/'
                    'ur3_robot.urdf"\ntcp = "tool0"\n')
    for call, field in ((lambda: generate(str(path), 3, per_kind=1), "robot"),
                        (lambda: make_tasks([str(path)], 3, jobs=1, per_kind=1), "--robots")):
        with pytest.raises(InvalidInput) as error:
            call()
        assert error.value.field == field and "ur3's home touches table" in str(error.value)
        assert "give the robot file a collision-free home" in str(error.value)
    assert main(["bench", "--robot", str(path), "--random-reaches", "--no-gauntlet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1].startswith("rrc bench: error: --robot: ur3's home touches table")
    # With a collision-free home the same arm gets its reaches.
    homed = tmp_path / "ur3_homed.toml"
    homed.write_text(path.read_text() + "home = [0.0, -1.5707963, 1.5707963, -1.5707963, "
                                        "-1.5707963, 0.0]\n")
    assert len(generate(str(homed), 3, kinds=["random_home"], per_kind=1)) == 1


@pytest.mark.parametrize("robot", ["arm.urdf", "nowhere"])
def test_random_reaches_of_anything_else_are_one_line_naming_the_robot(robot):
    from rrc.common.errors import UnknownName

    with pytest.raises(UnknownName) as error:
        generate(robot, 3, per_kind=1)
    assert error.value.field == "robot" and "a .toml robot file" in str(error.value)
    assert "\n" not in str(error.value)


def test_a_shipped_arm_s_own_file_gets_the_shipped_arm_s_reaches():
    from rrc.models.registry import robot_file_path

    by_file = generate(str(robot_file_path("z1")), 3, kinds=["random_home"], per_kind=1)
    assert [r.as_json() for r in by_file] == \
        [r.as_json() for r in generate("z1", 3, kinds=["random_home"], per_kind=1)]
