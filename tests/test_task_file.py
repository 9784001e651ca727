"""Suite task files: the format, and malformed files reported with file, reach and field."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from rrc.cli import main
from rrc.common.errors import InvalidInput, TaskFileError
from rrc.models import load_robot
from rrc.suite.task_file import load_suite, load_suites, planar_residual

SUITES = Path(__file__).resolve().parents[1] / "scenes" / "suites"

VALID = """\
description = "a valid file"
robot = "panda"
controller = "guarded"
start = "home"

[params]
velocity_caps = [2.0, 2.0, 2.0, 2.0, 2.5, 2.5, 2.5]
sigma_guard = 0.04

[settings]
duration = 2.0

[[reach]]
name = "stretch-1"
target = [0.5, 0.2, 0.3]
rpy = [3.14159, 0.0, 0.0]
start = "stretched_elbow"
duration = 4
sigma_below = 1e-9

[[reach]]
name = "out"
target = [1.3, 0.0, 0.4]
expect = "closest"
residual = 0.35431

[[reach]]
name = "still"
expect = "hold"
start = [0.0, -0.5, 0.0, -2.0, 0.0, 1.5, 0.7]
"""


HEAD = VALID.partition("[[reach]]")[0]  # the file without its reaches


def _write(tmp_path: Path, text: str, name: str = "x.toml") -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


def test_valid_file_is_read_with_defaults_and_overrides(tmp_path):
    suite = load_suite(_write(tmp_path, VALID))
    assert suite.robot == "panda" and suite.controller == "guarded" and suite.name == "x"
    assert suite.params["velocity_caps"] == (2.0, 2.0, 2.0, 2.0, 2.5, 2.5, 2.5)
    first, out, still = suite.reaches
    assert first.mask == "pose" and first.start_label == "stretched_elbow"
    assert first.settings.duration == 4.0 and first.sigma_below == 1e-9
    assert out.mask == "position" and out.settings.duration == 2.0 and out.residual == 0.35431
    assert still.target is None and still.mask == "pose" and still.start_label == "vector"
    assert still.settings.settle_time == still.settings.duration  # held for the whole duration
    assert suite.key(first) == "x/stretch-1"


def test_controller_override_replaces_the_files(tmp_path):
    assert load_suite(_write(tmp_path, VALID), controller="pinv").controller == "pinv"


def test_planar_residual_is_the_distance_to_the_annulus():
    robot = load_robot("planar2")
    p = np.array([3.0, 0.5, 0.0])
    closest = 2.0 * p / np.linalg.norm(p)
    assert planar_residual(robot, p) == pytest.approx(np.linalg.norm(p - closest), abs=1e-12)
    inner = 2.0 * np.cos(2.9 / 2.0)  # joint 2 folded to its limit
    assert planar_residual(robot, np.array([0.1, 0.0, 0.0])) == pytest.approx(inner - 0.1)
    assert planar_residual(robot, np.array([1.2, 0.9, 0.0])) == 0.0


def test_planar_closest_residual_is_computed(tmp_path):
    text = ('robot = "planar2"\n[[reach]]\nname = "far"\ntarget = [3.0, 0.5]\n'
            'expect = "closest"\n')
    (reach,) = load_suite(_write(tmp_path, text)).reaches
    assert reach.residual == pytest.approx(np.hypot(3.0, 0.5) - 2.0)
    assert reach.target == (3.0, 0.5, 0.0)


def _replace(old: str, new: str) -> str:
    assert old in VALID
    return VALID.replace(old, new, 1)


# (file text, reach named in the message or None for a file-level field, field, fragment)
MALFORMED = [
    pytest.param(_replace('robot = "panda"', 'robot = "panda"\nspeed = 3'), None, "speed",
                 "unknown key; allowed: description, robot", id="unknown-file-key"),
    pytest.param(_replace('name = "out"', 'name = "out"\ntolerance = 1e-3'), "out", "tolerance",
                 "unknown key; allowed: name, note, target", id="unknown-reach-key"),
    pytest.param(_replace("duration = 4", 'duration = "slow"'), "stretch-1", "duration",
                 "must be a number (got a string 'slow')", id="wrong-type"),
    pytest.param(_replace("target = [0.5, 0.2, 0.3]", "target = [0.5, 0.2]"), "stretch-1",
                 "target", "needs 3 numbers x y z [m] (got 2)", id="wrong-length"),
    pytest.param(_replace("target = [0.5, 0.2, 0.3]", 'target = [0.5, "a", 0.3]'), "stretch-1",
                 "target", "entry 2 must be a number (got a string 'a')", id="wrong-entry-type"),
    pytest.param(_replace("target = [0.5, 0.2, 0.3]", "target = [1e308, 0.2, 0.3]"),
                 "stretch-1", "target", "every coordinate must be within +-100 m",
                 id="target-far-beyond-the-arm"),
    pytest.param(_replace("duration = 4", "duration = 601"), "stretch-1", "duration",
                 "must be at most 600 s", id="timeout-too-long"),
    pytest.param(_replace("target = [0.5, 0.2, 0.3]", "target = [0.5, nan, 0.3]"), "stretch-1",
                 "target", "entry 2 must be finite", id="nan-target"),
    pytest.param(_replace("sigma_guard = 0.04", "sigma_guard = 0.04\ndt = 3.0"), None,
                 "params.dt", "must be at most the duration of reach 'out', 2 s: one control "
                 "period within its timeout (got 3)", id="control-period-past-the-timeout"),
    pytest.param(_replace("duration = 4", "duration = 0.001"), "stretch-1", "duration",
                 "must be at least one control period, 0.002 s (got 0.001)",
                 id="timeout-shorter-than-a-control-period"),
    pytest.param(_replace("duration = 4", "duration = 4\nsettle_time = 100"), "stretch-1",
                 "settle_time", "must be at most the duration, 4 s, or the reach can never "
                 "pass: lower settle_time or raise duration (got 100)",
                 id="settle-time-past-the-timeout"),
    pytest.param(_replace("duration = 2.0", "duration = 2.0\nsettle_time = 3"), "out",
                 "settle_time", "must be at most the duration, 2 s, or the reach can never",
                 id="settle-time-of-the-settings-past-a-reachs-timeout"),
    pytest.param(_replace("duration = 4", "duration = -1"), "stretch-1", "duration",
                 "must be a finite number > 0 (got -1.0)", id="out-of-range-duration"),
    pytest.param(_replace("[0.0, -0.5, 0.0, -2.0, 0.0, 1.5, 0.7]",
                          "[0.0, -0.5, 0.0, 0.5, 0.0, 1.5, 0.7]"), "still", "start",
                 "joint 4 (panda_joint4) = 0.5 rad is outside its limits",
                 id="start-out-of-limits"),
    pytest.param(_replace('start = "stretched_elbow"', 'start = "folded"'), "stretch-1", "start",
                 "unknown 'folded'; allowed: home, stretched_elbow, shoulder_aligned",
                 id="unknown-named-start"),
    pytest.param(_replace("[0.0, -0.5, 0.0, -2.0, 0.0, 1.5, 0.7]", "[0.0, -0.5]"), "still",
                 "start", "needs 7 numbers joint positions [rad] for panda (got 2)",
                 id="start-wrong-length"),
    pytest.param(_replace('robot = "panda"', 'robot = "kuka"'), None, "robot",
                 "unknown 'kuka'; allowed: planar2, panda, ur5", id="unknown-robot"),
    pytest.param(_replace('expect = "hold"', 'expect = "stay"'), "still", "expect",
                 "unknown 'stay'; allowed: reach, closest, hold", id="unknown-expectation"),
    pytest.param(_replace('name = "out"', 'name = "stretch-1"'), "stretch-1", "name",
                 "is used twice", id="duplicate-name"),
    pytest.param(_replace('name = "out"', 'name = "out here"'), "out here", "name",
                 "must be 1-100 letters, digits", id="bad-name"),
    pytest.param(_replace('name = "out"\ntarget = [1.3, 0.0, 0.4]', 'name = "out"'), "out",
                 "target", "is required", id="missing-target"),
    pytest.param(_replace("residual = 0.35431\n", ""), "out", "residual",
                 "required for expect = 'closest' on panda", id="closest-without-residual"),
    pytest.param(_replace('expect = "hold"', 'expect = "hold"\ntarget = [0.3, 0.0, 0.5]'),
                 "still", "target", "a hold keeps the start pose", id="hold-with-target"),
    pytest.param(_replace("sigma_below = 1e-9", "residual = 0.1"), "stretch-1", "residual",
                 "only for expect = 'closest'", id="residual-without-closest"),
    pytest.param(_replace("sigma_guard = 0.04", "sigma_gard = 0.04"), None, "params.sigma_gard",
                 "unknown key; allowed: dt, gain", id="unknown-param"),
    pytest.param(_replace("velocity_caps = [2.0, 2.0, 2.0, 2.0, 2.5, 2.5, 2.5]",
                          "velocity_caps = [2.0, 2.0]"), None, "params.velocity_caps",
                 "needs 7 numbers (one per joint of panda) (got 2)", id="caps-wrong-length"),
    pytest.param(_replace("velocity_caps = [2.0, 2.0, 2.0, 2.0, 2.5, 2.5, 2.5]",
                          "velocity_caps = [2.0, 2.0, 2.0, 2.0, 2.5, 2.5, -1.0]"), None,
                 "params.velocity_caps", "every entry must be a finite number in [1e-12, 1e12]",
                 id="negative-cap"),
    pytest.param(_replace("sigma_guard = 0.04", "sigma_guard = 0"), None, "params.sigma_guard",
                 "must be a finite number in [1e-12, 1e12] (got 0.0)", id="param-out-of-range"),
    pytest.param(_replace("sigma_guard = 0.04", "gain = 1e300"), None, "params.gain",
                 "must be a finite number in [1e-12, 1e12] (got 1e+300)", id="param-absurd"),
    pytest.param(_replace("sigma_guard = 0.04", "guarded = false"), None, "params.guarded",
                 "is chosen by the controller", id="param-chosen-by-controller"),
    pytest.param(_replace("sigma_guard = 0.04", "collision = 0"), None, "params.collision",
                 "must be true or false (got a number 0)", id="switch-not-a-boolean"),
    pytest.param(_replace("sigma_guard = 0.04", "pose_path = 1"), None, "params.pose_path",
                 "must be a name in quotes (got a number 1)", id="name-not-a-string"),
    pytest.param(_replace("sigma_guard = 0.04", 'pose_path = "spiral"'), None,
                 "params.pose_path", "unknown 'spiral'; allowed: straight, screw",
                 id="unknown-pose-path"),
    pytest.param(_replace('controller = "guarded"', 'controller = "magic"'), None, "controller",
                 "unknown 'magic'; allowed: guarded, pinv, dls", id="unknown-controller"),
    pytest.param(_replace('start = "home"\n', 'start = "home"\nsettings = 3\n').replace(
        "[settings]\nduration = 2.0\n", ""), None, "settings",
                 "must be a table (got a number)", id="settings-not-a-table"),
    pytest.param(HEAD, None, "reach", "is required", id="no-reaches"),
    pytest.param("reach = 3\n" + HEAD, None, "reach",
                 "must be an array of tables", id="reach-not-tables"),
    pytest.param(_replace("duration = 2.0", "duration = 2.0 ="), None, "syntax", "line",
                 id="toml-syntax"),
]


@pytest.mark.parametrize("text,task,field,fragment", MALFORMED)
def test_malformed_file_names_file_reach_and_field(tmp_path, text, task, field, fragment):
    path = _write(tmp_path, text)
    with pytest.raises(TaskFileError) as caught:
        load_suite(path)
    error = caught.value
    assert isinstance(error, InvalidInput)
    assert error.path == str(path) and error.task == task and error.field == field
    where = f"{path}: " + (f"reach {task!r}: " if task is not None else "")
    message = str(error)
    assert message.startswith(f"{where}{field}: "), message
    assert fragment in message, message
    assert "\n" not in message


@pytest.mark.parametrize("text,task,field,fragment", [
    ('robot = "planar2"\n[[reach]]\nname = "a"\ntarget = [1.0, 1.0]\nrpy = [0, 0, 1]\n', "a",
     "rpy", "planar2 controls x and y only"),
    ('robot = "planar2"\n[[reach]]\nname = "a"\ntarget = [1.0, 1.0, 0.5]\n', "a", "target",
     "moves in the plane z = 0"),
    ('robot = "planar2"\n[[reach]]\nname = "a"\ntarget = [1.0, 1.0]\nexpect = "closest"\n', "a",
     "target", "is reachable by a planar arm"),
    ('robot = "planar2"\n[[reach]]\ntarget = [1.0, 1.0]\n', "#1", "name", "is required"),
])
def test_malformed_planar_reaches(tmp_path, text, task, field, fragment):
    with pytest.raises(TaskFileError, match=fragment) as caught:
        load_suite(_write(tmp_path, text))
    assert caught.value.task == task and caught.value.field == field


def test_missing_file_is_reported(tmp_path):
    with pytest.raises(TaskFileError, match="file: cannot read it"):
        load_suite(tmp_path / "nowhere.toml")


def test_two_files_with_one_name_are_refused(tmp_path):
    (tmp_path / "a").mkdir()
    (tmp_path / "b").mkdir()
    first = _write(tmp_path / "a", VALID)
    second = _write(tmp_path / "b", VALID)
    with pytest.raises(TaskFileError, match="already used by"):
        load_suites([first, second])


def test_cli_bad_file_is_one_line_exit_2_and_nothing_runs(tmp_path):
    good = SUITES / "planar2.toml"
    bad = _write(tmp_path, _replace("target = [0.5, 0.2, 0.3]", "target = [0.5, 0.2]"))
    report = tmp_path / "report.json"
    process = subprocess.run(
        [sys.executable, "-m", "rrc", "suite", str(good), str(bad),
         "--report", str(report)], capture_output=True, text=True, timeout=120, check=False)
    assert process.returncode == 2, process.stderr
    assert process.stderr.strip() == (f"rrc suite: error: {bad}: reach 'stretch-1': target: "
                                      "needs 3 numbers x y z [m] (got 2)")
    assert process.stdout == ""  # no reach ran, no table
    assert not report.exists()


@pytest.mark.parametrize("argv,fragment", [
    (["--jobs", "0"], "--jobs: must be >= 1"),
    (["--update-baseline"], "--update-baseline: needs --baseline"),
    (["--controller", "magic"], "--controller: unknown 'magic'"),
    (["--measured-tolerance", "-1"], "--measured-tolerance"),
    (["--plots", "/dev/null/plots"], "--plots: cannot create /dev/null/plots"),
    (["--report", "/dev/null/r.json"], "--report: cannot write /dev/null/r.json"),
])
def test_cli_bad_options_exit_2(capsys, argv, fragment):
    assert main(["suite", str(SUITES / "planar2.toml"), *argv]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and fragment in err[0]


def test_a_named_controller_param_reaches_the_controller(tmp_path):
    path = _write(tmp_path, _replace("sigma_guard = 0.04", 'pose_path = "screw"'))
    suite = load_suite(path)
    from rrc.control.factory import make_controller
    from rrc.models import load_robot
    from rrc.suite.task_file import params_arrays

    controller = make_controller(suite.controller, load_robot(suite.robot), "pose",
                                 **params_arrays(suite.params))
    assert controller.params.pose_path == "screw"


def test_a_switch_of_the_controller_params_is_true_or_false(tmp_path):
    path = _write(tmp_path, _replace("sigma_guard = 0.04", "collision = false"))
    suite = load_suite(path)
    assert suite.params["collision"] is False
    from rrc.control.factory import make_controller
    from rrc.models import load_robot
    from rrc.suite.task_file import params_arrays

    controller = make_controller(suite.controller, load_robot(suite.robot), "position",
                                 **params_arrays(suite.params))
    assert controller.params.collision is False
