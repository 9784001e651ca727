"""Obstacle files: validation (one line naming the field) and the obstacles in the MuJoCo scene."""

from __future__ import annotations

from pathlib import Path

import mujoco
import numpy as np
import pytest

from rrc.cli import main
from rrc.common.errors import InvalidInput
from rrc.models import load_robot
from rrc.scenes.obstacles import (
    OBSTACLE_BODY,
    BoxObstacle,
    PrismObstacle,
    load_obstacle_file,
    obstacle_geoms,
)
from rrc.scenes.scene import build_scene, compile_scene

ROOT = Path(__file__).resolve().parents[1]
COMMITTED = sorted((ROOT / "scenes" / "obstacles").glob("*.toml"))

BOX = '[[obstacles]]\nkind = "box"\ncenter = [0.5, 0.0, 0.3]\nsize = [0.1, 0.2, 0.3]\n'
PRISM = '[[obstacles]]\nkind = "prism"\npolygon = [[0, 0], [1, 0], [0, 1]]\nz = [0.0, 0.2]\n'

MALFORMED = [
    # (file text, field named in the error)
    ('[[obstacles]]\nkind = "box"\ncenter = [0.5, 0.0, 0.3]\nsize = [0.1, -0.2, 0.3]\n',
     "obstacles[0].size"),
    ('[[obstacles]]\nkind = "box"\ncenter = [0.5, 0.0]\nsize = [0.1, 0.2, 0.3]\n',
     "obstacles[0].center"),
    ('[[obstacles]]\nkind = "box"\ncentre = [0.5, 0.0, 0.3]\nsize = [0.1, 0.2, 0.3]\n',
     "obstacles[0].centre"),
    ('[[obstacles]]\nkind = "box"\nsize = [0.1, 0.2, 0.3]\n', "obstacles[0].center"),
    ('[[obstacles]]\nkind = "cylinder"\n', "obstacles[0].kind"),
    ('[[obstacles]]\nkind = "prism"\npolygon = [[0, 0], [1, 1], [1, 0], [0, 1]]\nz = [0, 1]\n',
     "obstacles[0].polygon"),  # a bow tie: not simple
    ('[[obstacles]]\nkind = "prism"\npolygon = [[0, 0], [1, 1], [2, 2]]\nz = [0, 1]\n',
     "obstacles[0].polygon"),  # collinear: zero area
    ('[[obstacles]]\nkind = "prism"\npolygon = [[0, 0], [1, "a"], [0, 1]]\nz = [0, 1]\n',
     "obstacles[0].polygon[1]"),
    ('[[obstacles]]\nkind = "prism"\npolygon = [[0, 0], [1, 0], [0, 1]]\nz = [0.5, 0.1]\n',
     "obstacles[0].z"),
    (BOX.replace('kind = "box"', 'kind = "box"\nname = "a"')
     + BOX.replace('kind = "box"', 'kind = "box"\nname = "a"'), "obstacles[1].name"),
    (BOX + '[task]\nrobot = "panda"\ntarget = [0.4, 0.0, 0.3]\nplanners = ["rrt"]\n',
     "task.planners"),
    ('obstacles = 3\n', "obstacles"),
    ('[[obstacle]]\nkind = "box"\n', "obstacle"),
    ('description = "no obstacles key"\n', "obstacles"),
    ('[[obstacles]\nkind = "box"\n', "syntax"),  # not TOML
    (BOX.replace("0.3]\nsize", "nan]\nsize"), "obstacles[0].center"),
]


@pytest.mark.parametrize("text,field", MALFORMED)
def test_malformed_file_is_one_line_naming_the_field(tmp_path, text, field):
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(InvalidInput) as raised:
        load_obstacle_file(path)
    message = str(raised.value)
    assert raised.value.field == field
    assert "\n" not in message
    assert message.startswith(f"{path}: {field}: ")


def test_cli_reports_a_malformed_file_in_one_line_exit_2(tmp_path, capsys):
    path = tmp_path / "bad.toml"
    path.write_text(MALFORMED[0][0])
    code = main(["reach", "--robot", "panda", "--obstacles", str(path), "--quiet"])
    err = capsys.readouterr().err
    assert code == 2
    assert err.count("\n") == 1 and "obstacles[0].size" in err


def test_missing_file_is_bad_input(tmp_path):
    with pytest.raises(InvalidInput, match="file: cannot read it"):
        load_obstacle_file(tmp_path / "nope.toml")


def test_names_default_to_kind_and_index(tmp_path):
    path = tmp_path / "ok.toml"
    path.write_text(BOX + PRISM)
    scene = load_obstacle_file(path)
    assert [o.name for o in scene.obstacles] == ["box0", "prism1"]
    assert scene.task is None


@pytest.mark.parametrize("path", COMMITTED, ids=lambda p: p.stem)
def test_committed_files_load_with_a_task_and_compile_without_warnings(path):
    scene = load_obstacle_file(path)
    assert scene.obstacles and scene.task is not None
    robot = load_robot(scene.task.robot)
    model = compile_scene(robot, obstacles=scene.obstacles)
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, 0)
    for _ in range(500):  # 1 s
        mujoco.mj_step(model, data)
    assert all(w.number == 0 for w in data.warning)


def test_obstacles_are_named_colliding_geoms_on_a_static_body():
    robot = load_robot("panda")
    obstacles = (BoxObstacle("crate", (0.5, 0.2, 0.3), (0.1, 0.2, 0.3)),
                 PrismObstacle("ell", ((0.0, 0.5), (0.4, 0.5), (0.4, 0.6), (0.1, 0.6),
                                       (0.1, 0.9), (0.0, 0.9)), (0.1, 0.4)))
    model = compile_scene(robot, obstacles=obstacles)
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    mask = obstacle_geoms(model)
    names = [model.geom(g).name for g in np.flatnonzero(mask)]
    assert names[0] == "obstacle/crate" and len(names) >= 3  # the L is two convex pieces
    assert all(name.startswith("obstacle/ell/") for name in names[1:])
    body = model.body(OBSTACLE_BODY)
    assert body.weldid[0] == 0  # static: welded to the world
    assert np.all(model.geom_contype[mask] == 1) and np.all(model.geom_conaffinity[mask] == 1)
    crate = model.geom("obstacle/crate").id
    assert np.allclose(data.geom_xpos[crate], [0.5, 0.2, 0.3])
    assert np.allclose(model.geom_size[crate], [0.05, 0.1, 0.15])
    # The L's pieces, placed in the world, cover its footprint and its heights exactly.
    vertices = []
    for g in np.flatnonzero(mask)[1:]:
        mesh = model.geom_dataid[g]
        start, count = model.mesh_vertadr[mesh], model.mesh_vertnum[mesh]
        local = model.mesh_vert[start:start + count]
        vertices.append(local @ data.geom_xmat[g].reshape(3, 3).T + data.geom_xpos[g])
    vertices = np.vstack(vertices)
    assert np.allclose(vertices.min(axis=0), [0.0, 0.5, 0.1], atol=1e-9)
    assert np.allclose(vertices.max(axis=0), [0.4, 0.9, 0.4], atol=1e-9)
    areas = sum(PrismObstacle("p", tuple(map(tuple, piece)), (0, 1)).footprint().area
                for piece in obstacles[1].convex_pieces())
    assert areas == pytest.approx(obstacles[1].footprint().area)


def test_no_obstacles_leaves_the_scene_unchanged():
    robot = load_robot("ur5")
    assert build_scene(robot, obstacles=None).to_xml() == build_scene(robot).to_xml()
    assert build_scene(robot, obstacles=()).to_xml() == build_scene(robot).to_xml()
