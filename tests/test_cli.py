"""``rrc``: exit codes, one-line errors, the JSON result."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from rrc.cli import main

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
    (["reach", "--robot", "planar2", "--policy", "magic"], "allowed: pinv, dls, adaptive"),
    (["reach", "--robot", "planar2", "--start", "0"], "start: needs 2"),
    (["reach", "--robot", "planar2", "--rpy", "0", "0", "1"], "--rpy"),
    (["reach", "--robot", "planar2", "--duration", "-1"], "duration"),
    (["reach", "--robot", "panda", "--rpy", "0", "0"], "--rpy: needs 3"),
    (["reach", "--robot", "planar2", "--start-name", "nowhere"], "allowed: home"),
    (["inspect", "--robot", "ur5", "--q", "0"], "--q: needs 6"),
    (["reach"], "--robot"),
    (["reach", "--robot", "planar2", "--target", "1e308", "0"],
     "target: every coordinate must be within +-100 m"),
    (["reach", "--robot", "planar2", "--duration", "1e6"], "duration: must be at most 600 s"),
    (["reach", "--robot", "planar2", "--start", "9", "0"],
     "start: joint 1 (joint1) = 9 rad is outside its limits"),
    (["reach", "--robot", "planar2", "--json", "."], "--json: cannot write . (it is a folder)"),
    (["reach", "--robot", "planar2", "--json", "/proc/rrc.json"], "--json: cannot write"),
    (["reach", "--robot", "planar2", "--plan", "vcd", "--json", "."], "--json: cannot write"),
    (["suite", "scenes/suites/planar2.toml", "--report", "."], "--report: cannot write"),
    (["suite", "scenes/suites/planar2.toml", "--junit", "/proc/j.xml"], "--junit: cannot write"),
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


def test_an_unwritable_json_path_is_refused_before_the_run(tmp_path, monkeypatch):
    from rrc.loop import closed_loop

    def no_run(*args, **kwargs):
        raise AssertionError("the reach ran before its output path was checked")

    monkeypatch.setattr(closed_loop, "run_reach", no_run)
    assert main(["reach", "--robot", "planar2", "--json", str(tmp_path)]) == 2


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
