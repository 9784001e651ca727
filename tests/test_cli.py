"""``rrc``: exit codes, one-line errors, the JSON result."""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

from rrc.cli import main

ROOT = Path(__file__).resolve().parents[1]

FIELDS = {
    "robot", "controller", "success", "steps", "sim_time_s", "wall_time_s",
    "final_position_error_m", "final_orientation_error_rad", "time_to_reach_s",
    "peak_commanded_speed_ratio", "peak_measured_speed_ratio", "peak_accel_ratio", "min_sigma",
    "max_condition", "guard_engaged_steps", "halted_steps",
}


def test_reach_writes_json_with_documented_fields(tmp_path):
    out = tmp_path / "deep" / "result.json"
    code = main(["reach", "--robot", "planar2", "--target", "1.2", "0.9", "--json", str(out),
                 "--quiet"])
    assert code == 0
    result = json.loads(out.read_text())
    assert FIELDS <= set(result)
    assert result["robot"] == "planar2" and result["controller"] == "guarded"
    assert result["success"] is True
    assert result["final_orientation_error_rad"] is None
    assert result["final_position_error_m"] <= 1e-3
    assert list(tmp_path.joinpath("deep").iterdir()) == [out]  # no temporary left behind


def test_full_pose_reports_orientation_error(tmp_path):
    out = tmp_path / "r.json"
    code = main(["reach", "--robot", "ur5", "--target", "0.4", "0.3", "0.3", "--rpy", "3.14159",
                 "0", "0", "--json", str(out), "--quiet"])
    result = json.loads(out.read_text())
    assert code == 0 and result["final_orientation_error_rad"] <= 0.01


def test_unreachable_exits_1(tmp_path):
    out = tmp_path / "r.json"
    code = main(["reach", "--robot", "planar2", "--target", "3", "0", "--json", str(out),
                 "--quiet"])
    result = json.loads(out.read_text())
    assert code == 1 and result["success"] is False and result["time_to_reach_s"] is None


@pytest.mark.parametrize("argv,fragment", [
    (["reach", "--robot", "kuka"], "allowed: planar2, panda, ur5"),
    (["reach", "--robot", "panda", "--target", "1", "2"], "--target: needs 3 numbers"),
    (["reach", "--robot", "panda", "--target", "nan", "0", "0.3"], "--target"),
    (["reach", "--robot", "panda", "--target", "0.3", "x", "0.3"], "--target: must be numbers"),
    (["reach", "--robot", "planar2", "--caps", "1", "0"], "velocity_caps"),
    (["reach", "--robot", "planar2", "--caps", "1", "-2"], "velocity_caps"),
    (["reach", "--robot", "planar2", "--caps", "1", "1", "1"], "velocity_caps: needs 2"),
    (["reach", "--robot", "planar2", "--controller", "magic"], "allowed: guarded, pinv, dls"),
    (["reach", "--robot", "planar2", "--policy", "magic"],
     "--policy: unknown 'magic'; allowed: pinv, dls, adaptive"),
    (["reach", "--robot", "panda", "--rpy", "3", "0", "0", "--pose-path", "spiral"],
     "--pose-path: unknown 'spiral'; allowed: straight, screw"),
    (["reach", "--robot", "panda", "--pose-path", "screw"],
     "--pose-path: applies to a full-pose task only: give --rpy too"),
    (["reach", "--robot", "planar2", "--start", "0"], "start: needs 2"),
    (["reach", "--robot", "planar2", "--rpy", "0", "0", "1"], "--rpy"),
    (["reach", "--robot", "planar2", "--duration", "-1"], "duration"),
    (["reach", "--robot", "panda", "--rpy", "0", "0"], "--rpy: needs 3"),
    (["reach", "--robot", "planar2", "--start-name", "nowhere"], "allowed: home"),
    (["inspect", "--robot", "ur5", "--q", "0"], "--q: needs 6"),
    (["inspect", "--robot", "planar2", "--q", "1e296", "0"],
     "--q: every entry must be within +-1e+06 rad (got 1e+296)"),
    (["reach"], "--robot"),
    (["reach", "--robot", "planar2", "--target", "1e308", "0"],
     "target: every coordinate must be within +-100 m"),
    (["reach", "--robot", "planar2", "--duration", "1e6"], "duration: must be at most 600 s"),
    (["reach", "--robot", "planar2", "--duration", "1", "--rate", "0.5"],
     "rrc reach: error: --rate: must be at least 1 Hz: one control period within the 1 s "
     "timeout (got 0.5)"),
    (["reach", "--robot", "planar2", "--duration", "1", "--rate", "1e-3"],
     "rrc reach: error: --rate: must be 500 Hz divided by a whole number"),
    (["reach", "--robot", "planar2", "--rate", "300"],
     "rrc reach: error: --rate: must be 500 Hz divided by a whole number (500, 250, 166.667"),
    (["reach", "--robot", "planar2", "--rate", "1e-300"], "rrc reach: error: --rate: must be"),
    (["reach", "--robot", "planar2", "--duration", "0.001"],
     "rrc reach: error: --duration: must be at least one control period, 0.002 s"),
    (["reach", "--robot", "planar2", "--start", "9", "0"],
     "start: joint 1 (joint1) = 9 rad is outside its limits"),
    (["reach", "--robot", "planar2", "--json", "."], "--json: cannot write . (it is a folder)"),
    (["reach", "--robot", "planar2", "--json", "/proc/rrc.json"], "--json: cannot write"),
    (["reach", "--robot", "planar2", "--plan", "vcd", "--json", "."], "--json: cannot write"),
    (["suite", "scenes/suites/planar2.toml", "--report", "."], "--report: cannot write"),
    (["suite", "scenes/suites/planar2.toml", "--junit", "/proc/j.xml"], "--junit: cannot write"),
    (["inspect", "--robot", "planar2", "--q", "0", "0", "--eps", "nan"],
     "rrc inspect: error: --eps: must be a finite number (got NaN or inf)"),
    (["inspect", "--robot", "planar2", "--q", "0", "0", "--eps", "inf"],
     "--eps: must be a finite number"),
    (["inspect", "--robot", "planar2", "--q", "0", "0", "--eps", "tiny"],
     "rrc inspect: error: --eps: must be a number (got tiny)"),
    (["inspect", "--robot", "planar2", "--q", "0", "inf"],
     "rrc inspect: error: --q: must be finite numbers (got NaN or inf)"),
    (["inspect", "--robot", "planar2", "--q", "1_0", "0"],
     "rrc inspect: error: --q: must be numbers (got 1_0 0)"),
    (["inspect", "--robot", "planar2", "--q", "\u0661", "0"],  # an Arabic-Indic digit one
     "rrc inspect: error: --q: must be numbers (got \u0661 0)"),
    (["reach", "--robot", "planar2", "--target", "1_0", "1"], "--target: must be numbers"),
    (["inspect", "--robot", "planar2", "--q", "0", "0", "--eps=-1"],
     "rrc inspect: error: --eps: must be a finite number > 0 (got -1)"),
    (["inspect", "--robot", "planar2", "--singularities", "--starts", "2", "--eps", "1e-6"],
     "rrc inspect: error: --eps: applies to --q only (the null space at a configuration): "
     "give --q too"),
    (["inspect", "--robot", "planar2", "--eps", "1e-6"], "--eps: applies to --q only"),
    (["inspect", "--robot", "planar2", "--starts", "3"],
     "rrc inspect: error: --starts: applies to --singularities only: give --singularities too"),
    (["inspect", "--robot", "planar2", "--q", "0", "0", "--seed", "3"],
     "rrc inspect: error: --seed: applies to --singularities only: give --singularities too"),
    (["inspect", "--robot", "planar2", "--singularities", "--starts", "2", "--seed", "-1"],
     "rrc inspect: error: --seed: must be an integer >= 0 (got -1)"),
    (["gauntlet", "--robot", "planar2", "--count", "2", "--starts", "2", "--seed", "-1",
      "--out", "/tmp/rrc-never-written.toml"],
     "rrc gauntlet: error: --seed: must be an integer >= 0 (got -1)"),
    (["bench", "--random-reaches", "--seed", "-1"],
     "rrc bench: error: --seed: must be an integer >= 0 (got -1)"),
    (["reach", "--robot", "planar2", "--duration", "1_0"],  # float() takes 1_0 as ten
     "rrc reach: error: argument --duration: must be a number (got '1_0')"),
    (["suite", "scenes/suites/planar2.toml", "--jobs", "\u0661"],  # int() takes it as one
     "rrc suite: error: argument --jobs: must be a whole number (got '\u0661')"),
    (["gauntlet", "--robot", "planar2", "--count", "2.5"],
     "rrc gauntlet: error: argument --count: must be a whole number (got '2.5')"),
    (["bench", "--json", "."], "--json: cannot write . (it is a folder)"),
    (["bench", "--markdown", "/proc/b.md"], "--markdown: cannot write"),
])
def test_bad_input_is_one_line_and_exit_2(argv, fragment):
    process = subprocess.run([sys.executable, "-m", "rrc", *argv],
                             capture_output=True, text=True, timeout=120, check=False)
    assert process.returncode == 2, process.stderr
    lines = process.stderr.strip().splitlines()
    assert len(lines) == 1, process.stderr
    assert fragment in lines[0]
    assert "Traceback" not in process.stderr


@pytest.mark.parametrize("text", ["1_0", "\u0661", "\uff11", " 1", "1 ", "0x10", "1e", ".",
                                  "e3", "1..2", "--1", "infinit"])
def test_a_number_flag_takes_ascii_decimal_literals_only(text):
    from rrc.cli.arguments import floats
    from rrc.common.errors import InvalidInput

    with pytest.raises(InvalidInput, match=r"^--q: must be numbers \(got "):
        floats("--q", [text, "0"])


def test_a_number_flag_takes_decimal_and_scientific_literals_and_spelled_nan_inf():
    from rrc.cli.arguments import floats
    from rrc.common.errors import InvalidInput

    texts = ["1", "-2", "+3", "0.5", ".5", "5.", "1e3", "1E-3", "-2.5e+2", "007"]
    assert floats("--q", texts).tolist() == [1, -2, 3, 0.5, 0.5, 5, 1e3, 1e-3, -250, 7]
    for spelled in ("nan", "-inf", "Infinity", "+NaN"):
        with pytest.raises(InvalidInput, match=r"^--eps: must be a finite number \(got NaN"):
            floats("--eps", [spelled])


@pytest.mark.parametrize("first", ["-4.9e-1", "-4.9E-1", "-1e0", "-.5e1", "-0.49", "-3"])
def test_a_negative_scientific_literal_is_a_value_not_an_option(first):
    # argparse takes -0.49 for a value but read -4.9e-1 as an unknown option
    # ("--target: expected at least one argument").
    from rrc.cli import build_parser

    args = build_parser().parse_args(["reach", "--robot", "panda", "--target", first, "0.2",
                                      "0.3", "--rpy", "-3.1e0", "0", "0"])
    assert args.target == [first, "0.2", "0.3"] and args.rpy == ["-3.1e0", "0", "0"]


def test_an_option_that_looks_like_a_number_is_still_refused_as_unknown():
    from rrc.cli import build_parser

    with pytest.raises(SystemExit) as caught:
        build_parser().parse_args(["reach", "--robot", "panda", "-x"])
    assert caught.value.code == 2


def test_an_unwritable_json_path_is_refused_before_the_run(tmp_path, monkeypatch):
    from rrc.loop import closed_loop

    def no_run(*args, **kwargs):
        raise AssertionError("the reach ran before its output path was checked")

    monkeypatch.setattr(closed_loop, "run_reach", no_run)
    assert main(["reach", "--robot", "planar2", "--json", str(tmp_path)]) == 2


@pytest.mark.parametrize("argv,fragment", [
    (["reach", "--robot", "planar2", "--start", "0"], "start: needs 2"),
    (["reach", "--robot", "planar2", "--start", "9", "0"], "start: joint 1 (joint1)"),
    (["suite", "scenes/suites/planar2.toml", "--baseline", "no-such-baseline.json"],
     "--baseline: no-such-baseline.json: no such file"),
])
def test_bad_input_is_told_before_any_controller_is_built(argv, fragment, monkeypatch, capsys):
    # Building a controller may compile the law's kernels (about a minute, announced on stderr):
    # a bad start or baseline must be the only line, told before that.
    from rrc.control import factory

    def no_controller(*args, **kwargs):
        raise AssertionError("a controller was built before the input was checked")

    monkeypatch.setattr(factory, "make_controller", no_controller)
    assert main(argv) == 2
    assert fragment in capsys.readouterr().err


def test_a_failed_write_is_bad_input_and_leaves_nothing(tmp_path, monkeypatch):
    from rrc.common import files as cli
    from rrc.common.errors import InvalidInput

    def refuse(source, destination):
        raise PermissionError(13, "Permission denied")

    monkeypatch.setattr(cli.os, "replace", refuse)
    with pytest.raises(InvalidInput, match="--json: cannot write .*Permission denied"):
        cli.write_json_atomic(tmp_path / "r.json", {"a": 1}, "--json")
    assert list(tmp_path.iterdir()) == []


def test_bad_input_writes_no_report(tmp_path):
    out = tmp_path / "r.json"
    assert main(["reach", "--robot", "panda", "--target", "nan", "0", "0", "--json",
                 str(out)]) == 2
    assert not out.exists()


def test_ctrl_c_before_the_loop_is_one_line_and_exit_130(monkeypatch, capsys):
    from rrc.control import factory as controller

    def interrupt(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(controller, "make_controller", interrupt)
    assert main(["reach", "--robot", "planar2"]) == 130
    assert capsys.readouterr().err.strip().splitlines() == ["rrc reach: interrupted (Ctrl-C)"]


def _rrc(*argv: str, **kwargs) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "rrc", *argv], capture_output=True, text=True,
                          timeout=300, check=False, **kwargs)


def test_a_reader_that_leaves_early_is_one_line_not_a_traceback():
    # `true` leaves at once: every line rrc writes meets a closed pipe (as with `| head -1`
    # once head has its line).
    process = subprocess.run(f"{sys.executable} -m rrc inspect --robot panda --q 0 0 0 -1.5 0 "
                             "1.5 0 | true; exit ${PIPESTATUS[0]}", shell=True,
                             capture_output=True, text=True, timeout=120, check=False,
                             executable="/bin/bash")
    assert process.returncode == 2
    lines = process.stderr.strip().splitlines()
    assert len(lines) == 1 and "broken pipe" in lines[0], process.stderr


def test_a_reader_gone_before_the_first_write_is_one_line_not_a_traceback():
    # The pipe's read end is closed before rrc writes anything: its output sits in the
    # buffer until the flush at the end, which must still be the one-line error, exit 2.
    # (PYTHONUNBUFFERED would write each line at once and hide the case.)
    env = {k: v for k, v in os.environ.items() if k != "PYTHONUNBUFFERED"}
    process = subprocess.Popen([sys.executable, "-m", "rrc", "inspect", "--robot", "panda",
                                "--q", "0", "0", "0", "-1.5", "0", "1.5", "0"],
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    process.stdout.close()
    err = process.stderr.read()
    assert process.wait(timeout=120) == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "broken pipe" in lines[0], err


@pytest.mark.parametrize("argv,fragment", [
    (["--start-name", "stretched", "--start", "0", "0"], "--start-name: give --start or"),
    (["--controller", "pinv", "--policy", "adaptive"], "policy: the 'pinv' controller is"),
    (["--controller", "dls", "--policy", "pinv"], "policy: the 'dls' controller is"),
    (["--controller", "mink", "--policy", "dls"], "policy: is not used by the mink"),
])
def test_combinations_that_make_no_sense_are_bad_input(argv, fragment):
    process = _rrc("reach", "--robot", "planar2", *argv)
    assert process.returncode == 2
    lines = process.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"rrc reach: error: {fragment}"), lines


def test_the_result_records_the_policy_and_every_changed_parameter(tmp_path):
    out = tmp_path / "r.json"
    assert main(["reach", "--robot", "planar2", "--policy", "filtered", "--caps", "1", "1.5",
                 "--json", str(out), "--quiet"]) == 0
    result = json.loads(out.read_text())
    assert result["controller"] == "guarded" and result["policy"] == "filtered"
    assert result["params"] == {"policy": "filtered", "velocity_caps": [1.0, 1.5]}
    assert main(["reach", "--robot", "planar2", "--controller", "pinv", "--json", str(out),
                 "--quiet"]) == 0
    result = json.loads(out.read_text())
    assert result["policy"] == "pinv" and result["params"] == {}


def test_the_json_fields_are_the_documented_ones(tmp_path):
    out = tmp_path / "r.json"
    main(["reach", "--robot", "planar2", "--json", str(out), "--quiet"])
    fields = set(json.loads(out.read_text()))
    table = (ROOT / "docs" / "reach.md").read_text().split("### The JSON result", 1)[1]
    documented = set()
    for line in table.splitlines():
        if line.startswith("| `"):
            documented |= set(re.findall(r"`([a-z_0-9]+)`", line.split("|")[1]))
    assert fields == documented, (fields - documented, documented - fields)
    assert len(fields) >= 25


def test_the_default_timeout_fits_the_task_and_a_cut_short_reach_says_what_to_pass(tmp_path):
    out = tmp_path / "r.json"
    # Far around: at the old fixed 5 s this timed out while moving at the speed limit.
    main(["reach", "--robot", "planar2", "--start", "0.3", "0.4", "--target", "-2", "2",
          "--json", str(out), "--quiet"])
    result = json.loads(out.read_text())
    assert result["end_reason"] == "stalled" and not result["still_progressing"]
    assert abs(result["final_position_error_m"] - (8 ** 0.5 - 2)) < 1e-3  # the closest point
    process = _rrc("reach", "--robot", "planar2", "--start", "0.3", "0.4", "--target", "-2",
                   "2", "--duration", "2", "--json", str(out))
    result = json.loads(out.read_text())
    assert process.returncode == 1 and result["still_progressing"]
    assert result["suggested_duration_s"] > 2
    assert f"try --duration {result['suggested_duration_s']:g}" in process.stdout


def test_an_obstacle_files_task_gives_the_target_and_start(tmp_path):
    out = tmp_path / "r.json"
    process = _rrc("reach", "--robot", "planar2", "--obstacles",
                   str(ROOT / "scenes" / "obstacles" / "planar2_post.toml"), "--json", str(out))
    result = json.loads(out.read_text())
    from rrc.scenes.obstacles import load_obstacle_file

    task = load_obstacle_file(ROOT / "scenes" / "obstacles" / "planar2_post.toml").task
    assert result["target_position_m"] == list(task.target)
    assert result["start_q_rad"] == list(task.start)
    assert "plan none" not in process.stdout and "no plan: straight" in process.stdout


def test_an_obstacle_files_task_for_another_robot_needs_a_target(tmp_path, capsys):
    # The obstacles suit any arm; the task's target and start are its own robot's: without
    # --target the reach would go elsewhere than the file says, so it is refused.
    obstacles = tmp_path / "post.toml"
    obstacles.write_text((ROOT / "scenes" / "obstacles" / "planar2_post.toml").read_text()
                         .replace('robot = "planar2"', 'robot = "panda"'))
    out = tmp_path / "r.json"
    assert main(["reach", "--robot", "planar2", "--obstacles", str(obstacles), "--json",
                 str(out)]) == 2
    assert capsys.readouterr().err.strip().splitlines() == [
        f"rrc reach: error: {obstacles}: task.robot: is 'panda', not --robot planar2: its "
        "target and start are for panda; give --target to reach among its obstacles with "
        "planar2"]
    assert not out.exists()
    assert main(["reach", "--robot", "planar2", "--obstacles", str(obstacles), "--target",
                 "1.2", "0.9", "--json", str(out), "--quiet"]) == 0
    result = json.loads(out.read_text())
    assert result["target_position_m"] == [1.2, 0.9, 0.0]
    from rrc.models import load_robot

    assert result["start_q_rad"] == pytest.approx(load_robot("planar2").home)  # not the task's


def test_a_plan_without_obstacles_warns(tmp_path):
    process = _rrc("reach", "--robot", "planar2", "--plan", "vcd", "--quiet")
    assert process.stderr.strip() == ("rrc reach: warning: --plan vcd without --obstacles plans "
                                      "in an empty scene")


CTRL_C_IN_IMPORTS = """
import builtins, sys
real = builtins.__import__
def interrupting(name, *args, **kwargs):
    if name.split(".")[0] == sys.argv[1]:
        raise KeyboardInterrupt  # Ctrl-C while the heavy library loads
    return real(name, *args, **kwargs)
builtins.__import__ = interrupting
from rrc.cli import main
sys.exit(main(["reach", "--robot", "planar2"]))
"""


@pytest.mark.parametrize("library", ["numba", "mujoco", "pinocchio", "numpy"])
def test_ctrl_c_while_a_library_loads_is_one_line_and_exit_130(library):
    process = subprocess.run([sys.executable, "-c", CTRL_C_IN_IMPORTS, library],
                             capture_output=True, text=True, timeout=120, check=False)
    assert process.returncode == 130, process.stderr
    assert process.stderr.strip().splitlines() == ["rrc reach: interrupted (Ctrl-C)"]


_INTERRUPT_AT_STEP = """
import os, signal, sys
from rrc.scenes.simulation import Simulation
from rrc.cli import main

step, count = Simulation.step, [0]

def step_then_ctrl_c(self, *args, **kwargs):
    count[0] += 1
    if count[0] == 300:  # a real SIGINT, delivered in the middle of the control loop
        os.kill(os.getpid(), signal.SIGINT)
    return step(self, *args, **kwargs)

Simulation.step = step_then_ctrl_c
sys.exit(main(sys.argv[1:]))
"""


def test_ctrl_c_inside_the_loop_still_writes_the_json_of_what_ran(tmp_path):
    out = tmp_path / "r.json"
    process = subprocess.run(
        [sys.executable, "-c", _INTERRUPT_AT_STEP, "reach", "--robot", "panda", "--duration",
         "30", "--json", str(out)], capture_output=True, text=True, timeout=300, check=False)
    assert process.returncode == 1, process.stderr  # not reached: it was interrupted
    assert "Traceback" not in process.stderr
    result = json.loads(out.read_text())
    assert result["end_reason"] == "interrupted" and result["success"] is False
    # it stopped where the signal came (the loop steps MuJoCo substeps times per control step)
    assert 0 < result["steps"] <= 300
    assert FIELDS <= set(result)
    assert list(tmp_path.iterdir()) == [out]


def test_rrc_help_opens_with_what_rrc_is_for_a_user(capsys):
    with pytest.raises(SystemExit) as exited:
        main(["--help"])
    assert exited.value.code == 0
    text = capsys.readouterr().out
    assert "A resolved-rate arm controller" in text
    assert "argparse" not in text and "``" not in text  # no developer docstring on show
    for command in ("reach", "inspect", "suite", "gauntlet", "bench"):
        assert command in text
