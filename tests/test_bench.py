"""The benchmark runs and reports every figure (tiny settings: no timing asserted)."""

from __future__ import annotations

import io
import json
import subprocess
import sys
from pathlib import Path

import pytest

from rrc.cli import main
from rrc.cli.progress import Progress

ROOT = Path(__file__).resolve().parents[1]


def test_scripts_bench_runs():
    process = subprocess.run([sys.executable, str(ROOT / "scripts" / "bench.py"), "--repeats",
                              "1", "--configurations", "3"], capture_output=True, text=True,
                             timeout=300, check=False, cwd=ROOT)
    assert process.returncode == 0, process.stderr
    assert process.stdout.count("mink.solve_ik") == 2


def test_scripts_bench_startup_times_every_command_and_a_non_editable_install():
    built_before = (ROOT / "build").exists()
    process = subprocess.run([sys.executable, str(ROOT / "scripts" / "bench_startup.py"),
                              "--runs", "1", "--install"], capture_output=True, text=True,
                             timeout=600, check=False, cwd=ROOT)
    assert process.returncode == 0, process.stderr
    lines = process.stdout.splitlines()
    assert lines[0].startswith("measured ") and "cores" in lines[0]
    for name in ("rrc --help", "rrc --version", "rrc reach --robot panda (cached)"):
        assert any(line.strip().startswith(name) and "wall" in line for line in lines), name
    # the fresh install compiles (and says so), its second reach loads the cache
    assert "first reach (compiles)" in process.stdout
    assert [line.endswith("compile announced: yes") for line in lines
            if "non-editable" in line] == [True, False]
    # the install builds from a copy: nothing written into the checkout, no setuptools warning
    assert (ROOT / "build").exists() == built_before and "Warning" not in process.stderr


def test_rrc_bench_writes_json_and_markdown(tmp_path, monkeypatch, capsys):
    import rrc.bench.bench as bench

    monkeypatch.setattr(bench, "CASES", (("planar2", "planar_xy"),))
    out, md = tmp_path / "b.json", tmp_path / "b.md"
    assert main(["bench", "--repeats", "1", "--configurations", "3", "--no-gauntlet",
                 "--json", str(out), "--markdown", str(md)]) == 0
    result = json.loads(out.read_text())
    times = result["step_us"]["planar2/planar_xy"]
    assert set(times) >= {"guarded", "pinv", "dls", "mink", "servo", "mink.solve_ik"}
    assert all(value > 0 for value in times.values())
    assert result["loop"]["steps_per_s"] > 0
    assert result["loop"]["steps_per_s_recording"] > 0
    assert result["loop"]["mujoco_step_us"] > 0
    assert "| planar2/planar_xy |" in md.read_text()
    assert result["machine"]["cores"] >= 1
    # progress on stderr, a line per phase (not a terminal here); stdout keeps the tables only
    captured = capsys.readouterr()
    phases = [line for line in captured.err.splitlines() if line.startswith("rrc bench: [")]
    assert [line.split(" (")[0] for line in phases] == [
        "rrc bench: [1/2] step times planar2/planar_xy", "rrc bench: [2/2] closed-loop rate"]
    assert "rrc bench:" not in captured.out


class _Terminal(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_progress_draws_a_bar_on_a_terminal_and_clears_it():
    stream = _Terminal()
    progress = Progress("rrc bench", stream)
    progress.phase("random reaches", 3, 9)
    progress(5, 10, "reaches run")
    progress.close()
    text = stream.getvalue()
    assert "\n" not in text  # a bar rewrites its line, never scrolls
    drawn = text.split("\r")
    assert any("[3/9] random reaches [###############...............] 5/10" in part
               for part in drawn)
    assert drawn[-1] == ""  # cleared at the end


def test_progress_writes_a_line_per_phase_and_per_tenth_elsewhere():
    stream = io.StringIO()
    progress = Progress("rrc bench", stream)
    progress.phase("random reaches", 1, 1)
    for done in range(1, 101):
        progress(done, 100, "reaches run")
    lines = [line.split(" (")[0] for line in stream.getvalue().splitlines()]
    assert lines[0] == "rrc bench: [1/1] random reaches"
    assert lines[1:] == [f"rrc bench: [1/1] random reaches: {n}/100" for n in range(10, 101, 10)]
    silent = io.StringIO()
    quiet = Progress("rrc suite", silent, lines=False)  # the suite's: a bar on a terminal only
    quiet(1, 2, "a")
    assert silent.getvalue() == ""


def test_rrc_bench_rejects_bad_repeats(capsys):
    assert main(["bench", "--repeats", "0"]) == 2
    assert "--repeats" in capsys.readouterr().err


def test_rrc_bench_random_reaches_take_a_shipped_arm_or_a_robot_file(capsys):
    # A bare URDF's TCP lives on the command line only: refused before any timing.
    assert main(["bench", "--random-reaches", "--robot",
                 "example-robot-data:ur_description/urdf/ur10_robot.urdf", "--tcp",
                 "tool0"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--robot: random reaches need a shipped arm or a .toml" in err[0]


def test_behaviour_table_separates_guarded_from_pinv():
    from rrc.bench.bench import behaviour, markdown

    table = behaviour(("guarded", "pinv"), jobs=2)
    guarded, pinv = table["guarded"], table["pinv"]
    assert guarded["cap_violations"] == 0 and guarded["success_rate"] == 1.0
    assert guarded["peak_commanded_speed_ratio"] <= 1.0
    assert pinv["cap_violations"] > 0 and pinv["peak_commanded_speed_ratio"] > 10
    text = markdown({"machine": {"date": "d", "cpu": "c", "cores": 2, "python": "3"},
                     "step_us": {}, "loop": {"steps_per_s": 1.0, "steps_per_s_recording": 1.0},
                     "behaviour": table})
    assert "| guarded | 100% |" in text


def test_compare_figure_script_writes_a_png(tmp_path):
    out = tmp_path / "figure.png"
    process = subprocess.run([sys.executable, str(ROOT / "scripts" / "compare_figure.py"),
                              "--out", str(out), "--duration", "0.3"], capture_output=True,
                             text=True, timeout=300, check=False, cwd=ROOT)
    assert process.returncode == 0, process.stderr
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def _outcome(suite, reach, violations=(), excess=0.0):
    from rrc.suite.runner import ReachOutcome

    caps = [3.0] * 6
    metrics = {"time_to_reach_s": 2.0 if reach.expect == "reach" else None,
               "peak_commanded_speed_ratio": 1.0, "peak_measured_speed_ratio": 1.0,
               "peak_accel_ratio": 1.0, "halted_steps": 0, "final_position_error_m": 5e-4,
               "peak_commanded_speed_ratio_per_joint": [1.0 + excess / 3.0] + [0.5] * 5,
               "velocity_caps_rad_s": caps}
    return ReachOutcome(suite.key(reach), suite.path, reach.name, metrics, tuple(violations),
                        0.1, None)


def test_the_gauntlet_judges_the_peers_fairly():
    """Claims out of a peer's success, QP caps within the solver's tolerance, servo refusals."""
    from rrc.bench.bench import SUITES, _behaviour_row
    from rrc.suite.gate import Violation
    from rrc.suite.task_file import load_suites

    (suite,) = load_suites([str(SUITES / "singular_ur5.toml")])
    claim = Violation("claim", None, None, 0.2, 0.05, 0, "claim: sigma_min never below 0.05")
    over = Violation("commanded_speed", "j1", 3, 1.0001, 1.0, 1, "over the cap")
    missed = Violation("expectation", None, None, None, None, 0, "not reached")
    by_name = {reach.name: reach for reach in suite.reaches}
    outcomes = [_outcome(suite, by_name["wrist-cross"], [claim]),
                _outcome(suite, by_name["wrist-near"], [over], excess=3e-4),  # < 5e-4 rad/s
                _outcome(suite, by_name["wrist-start"], [missed]),  # servo: past its hard stop
                _outcome(suite, by_name["wrist-cross-turned"], [missed])]
    guarded = _behaviour_row(outcomes, [suite], "guarded")
    assert guarded["success_rate"] == 0.25 and guarded["cap_violations"] == 1
    assert guarded["peak_cap_excess_rad_s"] == pytest.approx(3e-4)
    mink = _behaviour_row(outcomes, [suite], "mink")
    assert mink["success_rate"] == 0.5 and mink["cap_violations"] == 0 and mink["refused"] == 0
    servo = _behaviour_row(outcomes, [suite], "servo")
    assert servo["refused"] == 1 and servo["success_rate"] == pytest.approx(2 / 3)


@pytest.mark.parametrize("script, argv, flag", [
    ("compare_figure.py", ["--duration", "nan"], "--duration"),
    ("compare_figure.py", ["--duration", "-1"], "--duration"),
    ("try_arm.py", ["panda", "--duration", "inf"], "--duration"),
    ("try_arm.py", ["panda", "--starts", "0"], "--starts"),
    ("random_bench.py", ["--jobs", "0"], "--jobs"),
    ("random_bench.py", ["--per-kind", "0"], "--per-kind"),
    ("bench.py", ["--repeats", "0"], "--repeats"),
    ("bench.py", ["--configurations", "-3"], "--configurations"),
    ("arm_figure.py", ["--frames", "0"], "--frames"),
    ("bench_planners.py", ["--repeats", "-1"], "--repeats"),
    ("bench_recording.py", ["--repeats", "0"], "--repeats"),
    ("bench_recording.py", ["--durations", "nan", "1"], "--durations"),
    ("bench_startup.py", ["--runs", "1_0"], "--runs"),
    ("mutation_check.py", ["--max-children", "0"], "--max-children"),
    ("mutation_check.py", ["--min-rate", "nan"], "--min-rate"),
    ("mutation_check.py", ["--min-rate", "101"], "--min-rate"),
    ("viewer_screenshots.py", ["--width", "0"], "--width"),
    ("viewer_screenshots.py", ["--timeout", "nan"], "--timeout"),
])
def test_scripts_refuse_a_bad_count_or_duration_in_one_line(script, argv, flag, tmp_path):
    # argparse's int and float took 0, -1 and nan; the scripts then ran into a traceback
    # (no median of no samples, a broken worker pool) or silently drew nothing. Run from
    # elsewhere: a script that writes its figure relative to the working folder must not.
    done = subprocess.run([sys.executable, str(ROOT / "scripts" / script), *argv],
                          capture_output=True, text=True, timeout=300, check=False,
                          cwd=tmp_path)
    assert done.returncode == 2, done.stderr
    assert done.stderr.count("\n") == 1 and f"argument {flag}: must be" in done.stderr
    assert done.stdout == "" and not any(tmp_path.iterdir())
