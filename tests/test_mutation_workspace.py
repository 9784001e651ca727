"""The mutation check's workspace (``scripts/mutation_check.py --prepare-only``), without mutmut.

What the mutation kill rate in docs/testing.md rests on: in the workspace the tests import
the workspace's ``rrc`` (a change planted there is seen, not the editable install's
checkout), and the pure-Python law they run (``NUMBA_DISABLE_JIT=1``, LAPACK through
``tests/pure_python_law.py``) gives the compiled law's packed rows (command, guard scales,
SVD, everything) on seeded configurations of planar2, UR5 and Panda, near-singular ones
among them (the second, dJ/dt call of the guard).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
ROBOTS = ("planar2", "ur5", "panda")
CONTROLLERS = ("guarded", "pinv", "dls")
PLANTED = 'PLANTED = "seen in the workspace"\n'

PROBE = '''
import json, os, sys, types
import numba
import numpy as np

def test_probe():
    import rrc
    from rrc.law import guards, resolved_rate, svd
    from tests.pure_python_law import WorkspaceFinder
    from tests.test_mutation_workspace import law_rows

    out = os.environ["RRC_PROBE_OUT"]
    rows = law_rows()
    np.savez(out + ".npz", **rows)
    with open(out + ".json", "w") as handle:
        json.dump({"rrc": rrc.__file__, "models": sys.modules["rrc.models"].__file__,
                   "planted": getattr(guards, "PLANTED", None),
                   "jit_disabled": bool(numba.config.DISABLE_JIT),
                   "law_is_python": isinstance(resolved_rate._law, types.FunctionType),
                   "guard_is_python": isinstance(guards.velocity_cap, types.FunctionType),
                   "lapack": type(svd._dgesvj).__name__,
                   "finder_first": isinstance(sys.meta_path[0], WorkspaceFinder)
                                   or isinstance(sys.meta_path[1], WorkspaceFinder)}, handle)
'''


def law_rows() -> dict[str, np.ndarray]:
    """Packed rows of the law for seeded cases, by ``robot/controller/mask``: 16 cases each.

    The configurations are seeded random ones within the limits and the robot's named
    (mostly singular) ones; targets near and far, previous commands random within the caps.
    """
    from rrc import Target, load_robot, make_controller

    rows = {}
    for robot_name in ROBOTS:
        robot = load_robot(robot_name)
        masks = ("planar_xy",) if robot.planar else ("position", "pose")
        for controller_name in CONTROLLERS:
            for mask in masks:
                rng = np.random.default_rng(3)
                controller = make_controller(controller_name, robot, mask)
                named = [np.asarray(q, float) for q in robot.named_configurations.values()]
                configurations = named + [rng.uniform(robot.lower, robot.upper)
                                          for _ in range(16 - len(named))]
                solved = []
                for q in configurations:
                    tcp = np.asarray(controller.solve(q, Target(np.zeros(3)) if mask != "pose"
                                                      else Target(np.zeros(3), np.eye(3)),
                                                      np.zeros(robot.nq)).tcp_position)
                    goal = tcp + rng.normal(0.0, 0.2, 3)
                    rotation, _ = np.linalg.qr(rng.normal(size=(3, 3)))
                    rotation *= np.sign(np.linalg.det(rotation))
                    target = Target(goal, rotation) if mask == "pose" else Target(goal)
                    qdot_prev = rng.uniform(-1.0, 1.0, robot.nq) * robot.velocity_caps
                    solved.append(controller.solve_row(q, target, qdot_prev))
                rows[f"{robot_name}/{controller_name}/{mask}"] = np.array(solved)
    return rows


@pytest.fixture(scope="module")
def probe(tmp_path_factory) -> tuple[dict, dict[str, np.ndarray], list[str]]:
    """Build a workspace, plant a change in it, run the probe there in pure Python."""
    from scripts.mutation_check import prepare, workspace_environment

    workspace = tmp_path_factory.mktemp("mutation") / "workspace"
    mutated = prepare(workspace, max_examples=40)
    with (workspace / "rrc" / "law" / "guards.py").open("a", encoding="utf-8") as handle:
        handle.write(PLANTED)
    (workspace / "tests" / "test_workspace_probe.py").write_text(PROBE, encoding="utf-8")
    out = workspace / "probe"
    environment = {**workspace_environment(), "RRC_PROBE_OUT": str(out)}
    process = subprocess.run(
        [sys.executable, "-m", "pytest", "-q", "-p", "tests.pure_python_law", "-p",
         "no:cacheprovider", "tests/test_workspace_probe.py"],
        cwd=workspace, env=environment, capture_output=True, text=True, check=False)
    assert process.returncode == 0, process.stdout[-3000:] + process.stderr[-3000:]
    facts = json.loads(out.with_suffix(".json").read_text())
    facts["workspace"] = str(workspace)
    with np.load(out.with_suffix(".npz")) as loaded:
        rows = {key: loaded[key] for key in loaded.files}
    return facts, rows, mutated


def test_the_workspace_tests_import_the_workspace_rrc_and_see_a_planted_change(probe):
    facts, _, mutated = probe
    workspace = Path(facts["workspace"])
    assert Path(facts["rrc"]) == workspace / "rrc" / "__init__.py"
    assert Path(facts["models"]) == workspace / "rrc" / "models" / "__init__.py"
    assert facts["planted"] == "seen in the workspace"
    assert facts["finder_first"]
    # Pure Python: no JIT, the @kernel lines gone (mutmut mutates undecorated functions
    # only), LAPACK through ctypes.
    assert facts["jit_disabled"] and facts["law_is_python"] and facts["guard_is_python"]
    assert facts["lapack"] == "CFunctionType"
    assert "rrc/law/guards.py" in mutated and "rrc/suite/gate.py" in mutated
    assert "@kernel" not in (workspace / "rrc" / "law" / "guards.py").read_text()
    # The checkout is only read: its guards.py has no planted line.
    assert "PLANTED" not in (ROOT / "controllers" / "law" / "guards.py").read_text()


def test_the_pure_python_law_gives_the_compiled_law_commands(probe):
    _, pure, _ = probe
    compiled = law_rows()
    assert sorted(pure) == sorted(compiled) and len(compiled) == 3 + 2 * 3 * 2
    worst = 0.0
    for key, rows in compiled.items():
        assert rows.shape == pure[key].shape and np.all(np.isfinite(rows)), key
        # Same LAPACK routine, same arithmetic: equal to rounding, spikes of pinv included.
        scale = np.maximum(np.abs(rows), 1.0)
        assert np.all(np.abs(pure[key] - rows) <= 1e-9 * scale), (
            key, float(np.max(np.abs(pure[key] - rows) / scale)))
        worst = max(worst, float(np.max(np.abs(pure[key] - rows) / scale)))
    print(f"largest difference, relative to max(|value|, 1): {worst:.2e}")  # 0 here
    # The cases reach the singularity guard's second call (dJ/dt) and make it act.
    from rrc import load_robot
    from rrc.law.solution import I_SINGULARITY

    for robot_name in ROBOTS:
        n = load_robot(robot_name).nq
        scales = [rows[:, 3 * n + I_SINGULARITY].min() for key, rows in compiled.items()
                  if key.startswith(f"{robot_name}/guarded/")]
        assert min(scales) < 1.0, robot_name


def test_the_workspace_finder_maps_rrc_and_only_rrc(tmp_path):
    from scripts.mutation_check import prepare
    from tests.pure_python_law import WorkspaceFinder

    workspace = tmp_path / "workspace"
    prepare(workspace, modules=["controllers/law/guards.py"],
            tests=["tests/test_control_law.py"])
    finder = WorkspaceFinder(workspace)
    assert Path(finder.find_spec("rrc").origin) == workspace / "rrc" / "__init__.py"
    assert Path(finder.find_spec("rrc.law.guards").origin) == workspace / "rrc/law/guards.py"
    assert Path(finder.find_spec("rrc.models").origin) == (workspace / "rrc" / "models"
                                                            / "__init__.py")
    assert finder.find_spec("numpy") is None and finder.find_spec("rrcx") is None


def test_the_script_refuses_bad_input_in_one_line(tmp_path):
    script = ROOT / "scripts" / "mutation_check.py"
    (tmp_path / "full").mkdir()
    (tmp_path / "full" / "x").write_text("")
    cases = [(["--modules", "controllers/law/nothing.py"], "--modules"),
             (["--tests", "tests/test_nothing.py"], "--tests"),
             (["--workspace", str(tmp_path / "full")], "--workspace"),
             (["--max-children", "0"], "--max-children"),
             (["--report-only", "--workspace", str(tmp_path)], "--report-only")]
    for args, field in cases:
        process = subprocess.run([sys.executable, str(script), "--prepare-only", *args]
                                 if "--report-only" not in args else
                                 [sys.executable, str(script), *args],
                                 capture_output=True, text=True, check=False,
                                 env={**os.environ, "NUMBA_DISABLE_JIT": "0"})
        assert process.returncode == 2, (args, process.stderr)
        lines = process.stderr.strip().splitlines()
        assert len(lines) == 1 and field in lines[0] and "Traceback" not in process.stderr
    process = subprocess.run([sys.executable, str(script), "--help"], capture_output=True,
                             text=True, check=False)
    assert process.returncode == 0 and "pip install -e '.[mutation]'" in process.stdout
