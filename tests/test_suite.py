"""``rrc suite``: the committed suites pass the gate; the gate fails when it should."""

from __future__ import annotations

import dataclasses
import json
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

from rrc.cli import main
from rrc.suite.baseline import REGRESSION_TOLERANCES, Tolerance, compare
from rrc.suite.task_file import load_suites

ROOT = Path(__file__).resolve().parents[1]
SUITES = ROOT / "scenes" / "suites"
BASELINE = SUITES / "baseline.json"
ALL_FILES = sorted(str(p) for p in SUITES.glob("*.toml"))
SINGULAR_FILES = sorted(str(p) for p in SUITES.glob("singular_*.toml"))


@pytest.fixture(scope="module")
def committed_run(tmp_path_factory):
    """The committed suites through the gate, guarded controller, two jobs."""
    out = tmp_path_factory.mktemp("committed")
    report, junit = out / "report.json", out / "junit.xml"
    code = main(["suite", *ALL_FILES, "--jobs", "2", "--report", str(report), "--junit",
                 str(junit), "--baseline", str(BASELINE)])
    return code, json.loads(report.read_text()), ET.parse(junit).getroot()


def test_committed_suites_pass_the_gate(committed_run):
    code, report, _ = committed_run
    failures = [(r["key"], r["violations"], r["regressions"]) for r in report["results"]
                if not r["passed"]]
    assert failures == []
    assert code == 0 and report["summary"]["exit_code"] == 0
    assert report["summary"]["missing_from_baseline"] == []  # the baseline is up to date


def test_every_committed_file_reports_the_same_in_one_process_as_in_two_workers(committed_run):
    # The committed run used --jobs 2; the first and last reach of every committed file run
    # again in this process (--jobs 1) and must report exactly the same, byte for byte.
    from rrc.common.files import json_text
    from rrc.suite.report import check_suites

    _, report, _ = committed_run
    parallel = {entry["key"]: entry for entry in report["results"]}
    subset = [dataclasses.replace(suite, reaches=tuple({r.name: r for r in (
        suite.reaches[0], suite.reaches[-1])}.values())) for suite in load_suites(ALL_FILES)]
    check = check_suites(subset, jobs=1, baseline=BASELINE)
    serial = check.report["results"]
    assert {Path(suite.path).name for suite in subset} == {Path(f).name for f in ALL_FILES}
    assert len(serial) >= len(ALL_FILES)
    for entry in serial:
        assert json_text(entry) == json_text(parallel[entry["key"]]), entry["key"]


def test_report_holds_every_reach_in_file_order_with_its_metrics(committed_run):
    _, report, _ = committed_run
    expected = [suite.key(reach) for suite in load_suites(ALL_FILES) for reach in suite.reaches]
    assert [r["key"] for r in report["results"]] == expected
    assert len(expected) >= 40
    for result in report["results"]:
        metrics = result["metrics"]
        assert set(REGRESSION_TOLERANCES) <= set(metrics)
        assert "wall_time_s" not in metrics  # wall-clock times live in "timing" only
        assert metrics["peak_commanded_speed_ratio"] <= 1.0
        assert metrics["peak_measured_speed_ratio"] <= 1.0 + report["bounds"]["measured_tolerance"]
        assert metrics["peak_accel_ratio"] <= 1.0 + 1e-9
    assert report["bounds"]["measured_tolerance"] == 0.05
    assert set(report["timing"]["reaches_s"]) == set(expected)


def test_junit_has_one_passing_testcase_per_reach(committed_run):
    _, report, root = committed_run
    cases = root.findall("./testsuite/testcase")
    assert len(cases) == len(report["results"])
    assert root.get("failures") == "0" and root.get("errors") == "0"
    assert {s.get("name") for s in root.findall("testsuite")} == {
        Path(f).stem for f in ALL_FILES}


def test_committed_suites_cover_what_the_issue_asks():
    suites = load_suites(ALL_FILES)
    reaches = [(suite.robot, reach) for suite in suites for reach in suite.reaches]
    assert len(reaches) >= 40
    assert {robot for robot, _ in reaches} == {"planar2", "panda", "ur5", "ur10", "z1", "so100"}
    from rrc.models import load_robot

    for name in ("planar2", "panda", "ur5"):  # every exact singular configuration is a start
        used = {reach.start_label for robot, reach in reaches if robot == name}
        assert set(load_robot(name).named_configurations) <= used, name
    expectations = [reach.expect for _, reach in reaches]
    assert expectations.count("closest") >= 8 and expectations.count("hold") >= 8
    assert sum(reach.limit_within is not None for _, reach in reaches) >= 6
    crossing = [r for _, r in reaches if r.sigma_below is not None and r.start_label == "home"
                and r.sigma_below <= 1e-3 and r.expect == "reach"]
    assert len(crossing) >= 5  # from a regular start through (or within 1e-3 of) a singularity


def test_pinv_on_the_singular_reaches_is_reported_as_cap_violations(tmp_path, capsys):
    junit, report_path = tmp_path / "pinv.xml", tmp_path / "pinv.json"
    code = main(["suite", *SINGULAR_FILES, "--jobs", "2", "--controller", "pinv",
                 "--junit", str(junit), "--report", str(report_path)])
    assert code == 1
    report = json.loads(report_path.read_text())
    assert report["controller_override"] == "pinv"
    results = {r["key"]: r for r in report["results"]}
    suites = load_suites(SINGULAR_FILES)
    crossing = [suite.key(reach) for suite in suites for reach in suite.reaches
                if reach.expect == "reach" and reach.sigma_below is not None
                and reach.sigma_below <= 1e-3]
    assert len(crossing) >= 10
    cases = {f"{case.get('classname').rsplit('.', 1)[1]}/{case.get('name')}": case
             for case in ET.parse(junit).getroot().iter("testcase")}
    for key in crossing:
        violations = [v for v in results[key]["violations"] if v["bound"] == "commanded_speed"]
        assert violations, key
        worst = violations[0]
        assert worst["value"] > 1.0 and worst["joint"] and worst["step"] is not None
        failure = cases[key].find("failure")
        assert failure is not None, key
        assert f"joint {worst['joint']} at step {worst['step']}" in failure.get("message")
    out = capsys.readouterr().out
    assert "VIOLATION singular_ur5/wrist-cross: commanded_speed: joint" in out


def test_doctored_baseline_is_reported_as_a_regression(tmp_path):
    baseline = json.loads(BASELINE.read_text())
    entry = baseline["reaches"]["planar2/demo"]
    true_time = entry["time_to_reach_s"]
    entry["time_to_reach_s"] = true_time / 2.0  # a baseline this fast makes today slow
    entry["peak_commanded_speed_ratio"] -= 0.1
    doctored = tmp_path / "baseline.json"
    doctored.write_text(json.dumps(baseline))
    report_path, junit = tmp_path / "report.json", tmp_path / "junit.xml"
    code = main(["suite", str(SUITES / "planar2.toml"), "--baseline", str(doctored),
                 "--report", str(report_path), "--junit", str(junit)])
    assert code == 1
    results = {r["key"]: r for r in json.loads(report_path.read_text())["results"]}
    regressions = {r["metric"]: r for r in results["planar2/demo"]["regressions"]}
    assert set(regressions) == {"time_to_reach_s", "peak_commanded_speed_ratio"}
    assert regressions["time_to_reach_s"]["baseline"] == true_time / 2.0
    assert regressions["time_to_reach_s"]["value"] == pytest.approx(true_time)
    assert results["planar2/demo"]["violations"] == []
    assert all(r["passed"] for key, r in results.items() if key != "planar2/demo")
    failures = ET.parse(junit).getroot().findall(".//failure")
    assert len(failures) == 1 and failures[0].get("type") == "regression"


def test_same_suite_twice_gives_byte_identical_deterministic_sections(tmp_path):
    files = [str(SUITES / "planar2_slow.toml"), str(SUITES / "singular_ur5.toml")]
    texts = []
    for jobs in ("1", "2"):
        report = tmp_path / f"report-{jobs}.json"
        assert main(["suite", *files, "--jobs", jobs, "--report", str(report),
                     "--baseline", str(BASELINE)]) == 0
        texts.append(report.read_text())
    deterministic = [text.split('\n  "timing": ')[0] for text in texts]
    assert deterministic[0] == deterministic[1]
    timing = [json.loads(text)["timing"] for text in texts]
    assert [t["jobs"] for t in timing] == [1, 2]


def test_update_baseline_merges_sorted_and_is_reproducible(tmp_path):
    copy = tmp_path / "baseline.json"
    copy.write_text(BASELINE.read_text())
    argv = ["suite", str(SUITES / "planar2_slow.toml"), "--baseline", str(copy),
            "--update-baseline"]
    assert main(argv) == 0
    first = copy.read_text()
    assert main(argv) == 0
    assert copy.read_text() == first
    written = json.loads(first)
    original = json.loads(BASELINE.read_text())
    assert list(written["reaches"]) == sorted(written["reaches"])
    assert written["reaches"].keys() == original["reaches"].keys()  # other files kept
    assert "wall_time" not in first and "planning_time" not in first  # no wall-clock times


def test_a_missing_baseline_is_bad_input_not_a_gate_without_regressions(tmp_path, capsys):
    report, gone = tmp_path / "r.json", tmp_path / "gone.json"
    code = main(["suite", str(SUITES / "planar2_slow.toml"), "--baseline", str(gone),
                 "--report", str(report)])
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1, err
    assert f"--baseline: {gone}: no such file" in err and "--update-baseline" in err
    assert not report.exists() and not gone.exists()  # nothing ran


def test_the_api_refuses_a_missing_baseline_as_the_cli_does(tmp_path, monkeypatch):
    from rrc.common.errors import InvalidInput
    from rrc.suite import report

    def no_run(*args, **kwargs):
        raise AssertionError("the reaches ran before the baseline was read")

    monkeypatch.setattr(report, "run_suites", no_run)
    gone = tmp_path / "gone.json"
    with pytest.raises(InvalidInput, match=f"^--baseline: {gone}: no such file"):
        report.check_suites([SUITES / "planar2_slow.toml"], baseline=gone)


def test_update_baseline_refuses_a_failing_run(tmp_path):
    copy = tmp_path / "baseline.json"
    copy.write_text(BASELINE.read_text())
    code = main(["suite", str(SUITES / "singular_planar2.toml"), "--controller", "pinv",
                 "--baseline", str(copy), "--update-baseline"])
    assert code == 1
    assert copy.read_text() == BASELINE.read_text()


def test_plots_one_png_per_reach(tmp_path):
    plots = tmp_path / "plots"
    assert main(["suite", str(SUITES / "planar2_slow.toml"), "--plots", str(plots)]) == 0
    names = sorted(p.name for p in plots.iterdir())
    assert names == ["planar2_slow__demo.png", "planar2_slow__outside.png",
                     "planar2_slow__stretched-start.png"]
    for path in plots.iterdir():
        assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_rerun_recording_per_reach(tmp_path):
    folder = tmp_path / "rrd"
    text = ('robot = "planar2"\n[[reach]]\nname = "demo"\ntarget = [1.2, 0.9]\n'
            '[[reach]]\nname = "still"\nexpect = "hold"\nduration = 0.2\n')
    suite = tmp_path / "tiny.toml"
    suite.write_text(text)
    assert main(["suite", str(suite), "--rerun", str(folder)]) == 0
    assert sorted(p.name for p in folder.iterdir()) == ["tiny__demo.rrd", "tiny__still.rrd"]


def test_progress_bar_only_on_a_terminal(tmp_path, capsys):
    suite = tmp_path / "tiny.toml"
    suite.write_text('robot = "planar2"\n[[reach]]\nname = "still"\nexpect = "hold"\n'
                     'duration = 0.2\n')
    assert main(["suite", str(suite)]) == 0
    out = capsys.readouterr().out
    assert "\r" not in out and "tiny/still" in out


def test_tolerance_rules():
    time_rule = REGRESSION_TOLERANCES["time_to_reach_s"]
    assert time_rule.allowed(0.2) == pytest.approx(0.25)  # +0.05 s beats +10% of 0.2 s
    assert time_rule.allowed(2.0) == pytest.approx(2.2)  # +10% beats +0.05 s
    assert REGRESSION_TOLERANCES["final_position_error_m"].allowed(1e-3) == pytest.approx(1.2e-3)
    assert REGRESSION_TOLERANCES["guard_engaged_steps"].allowed(100) == pytest.approx(120)
    assert REGRESSION_TOLERANCES["guard_engaged_steps"].allowed(0) == 10
    assert Tolerance(0.05, 0.1, "s").describe() == "+10% or +0.05 s, whichever is larger"


def test_compare_flags_only_growth_beyond_tolerance():
    base = {"time_to_reach_s": 1.0, "final_position_error_m": 5e-4,
            "peak_commanded_speed_ratio": 0.9, "guard_engaged_steps": 50}
    same = compare(base, dict(base))
    assert same == []
    better = compare(base, {**base, "time_to_reach_s": 0.5, "guard_engaged_steps": 0})
    assert better == []
    worse = compare(base, {**base, "time_to_reach_s": 1.11, "final_position_error_m": 7.1e-4})
    assert [r.metric for r in worse] == ["time_to_reach_s", "final_position_error_m"]
    no_longer = compare(base, {**base, "time_to_reach_s": None})
    assert [(r.metric, r.value) for r in no_longer] == [("time_to_reach_s", None)]
    assert compare({**base, "time_to_reach_s": None}, {**base, "time_to_reach_s": 3.0}) == []


def test_a_reach_that_cannot_run_is_a_junit_error_not_a_crash(tmp_path, monkeypatch):
    import rrc.loop.closed_loop

    def broken(*args, **kwargs):
        raise RuntimeError("simulated\nfailure")

    monkeypatch.setattr(rrc.loop.closed_loop, "run_reach", broken)
    suite = tmp_path / "tiny.toml"
    suite.write_text('robot = "planar2"\n[[reach]]\nname = "a"\ntarget = [1.2, 0.9]\n'
                     '[[reach]]\nname = "b"\ntarget = [1.0, 1.0]\n')
    junit, report = tmp_path / "j.xml", tmp_path / "r.json"
    assert main(["suite", str(suite), "--junit", str(junit), "--report", str(report)]) == 1
    errors = ET.parse(junit).getroot().findall(".//error")
    assert len(errors) == 2
    assert errors[0].get("message") == ("error: the reach could not run: RuntimeError: "
                                        "simulated failure")
    results = json.loads(report.read_text())["results"]
    assert [r["violations"][0]["bound"] for r in results] == ["error", "error"]


def test_ctrl_c_in_a_reach_stops_the_suite_with_one_line_and_no_report(tmp_path, monkeypatch,
                                                                        capsys):
    import rrc.loop.closed_loop

    real = rrc.loop.closed_loop.run_reach
    calls = []

    def interrupted_second(*args, **kwargs):  # what run_reach returns when Ctrl-C hits its loop
        run = real(*args, **kwargs)
        calls.append(run)
        return dataclasses.replace(run, end_reason="interrupted") if len(calls) == 2 else run

    monkeypatch.setattr(rrc.loop.closed_loop, "run_reach", interrupted_second)
    suite = tmp_path / "three.toml"
    suite.write_text('robot = "planar2"\n' + "".join(
        f'[[reach]]\nname = "r{i}"\ntarget = [1.2, 0.9]\n' for i in range(3)))
    report, junit = tmp_path / "r.json", tmp_path / "j.xml"
    code = main(["suite", str(suite), "--report", str(report), "--junit", str(junit)])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 130 and len(calls) == 2  # the third reach never started
    assert err == ["rrc suite: interrupted (Ctrl-C) after 1 of 3 reaches; no report written"]
    assert not report.exists() and not junit.exists()


def _children(pid: int) -> list[int]:
    path = Path(f"/proc/{pid}/task/{pid}/children")
    return [int(child) for child in path.read_text().split()] if path.exists() else []


HOLDS = 8


def _start_holds(tmp_path: Path):
    """``rrc suite`` of long Panda holds with two workers, each reach recorded to DIR."""
    import subprocess
    import sys
    import time

    suite = tmp_path / "holds.toml"
    suite.write_text('robot = "panda"\n' + "".join(
        f'[[reach]]\nname = "hold-{i}"\nexpect = "hold"\nduration = 300.0\n'
        for i in range(HOLDS)))
    recordings = tmp_path / "rrd"
    report = tmp_path / "r.json"
    process = subprocess.Popen([sys.executable, "-m", "rrc", "suite", str(suite),
                                "--jobs", "2", "--report", str(report), "--rerun",
                                str(recordings)], cwd=ROOT, stdout=subprocess.PIPE,
                               stderr=subprocess.PIPE, text=True, start_new_session=True)
    deadline = time.monotonic() + 300
    while len(_started(recordings)) < 2 and time.monotonic() < deadline:
        time.sleep(0.05)  # until both workers have started a hold (its recording opened)
    started = _started(recordings)
    assert len(started) >= 2, process.stderr
    return process, recordings, report, started


def _started(folder: Path) -> list[Path]:
    """The reaches started: each opens its recording (final or temporary name) at its start."""
    return sorted(folder.glob("*.rrd*")) + sorted(folder.glob(".*.rrd*")) \
        if folder.exists() else []


def _stopped_early(path: Path) -> bool:
    """A complete recording (its footer written) of a reach that did not run to its end."""
    from rerun.chunk import RrdReader

    RrdReader(path).store()  # raises unless the file is whole
    texts = []
    for chunk in RrdReader(path).stream():
        if chunk.entity_path == "/events" and not chunk.is_static:
            texts += [t[0] for t in chunk.to_record_batch().column("TextLog:text").to_pylist()]
    ends = [text for text in texts if text.startswith("run ended:")]
    return not ends or ends == [t for t in ends if t.startswith("run ended: interrupted")]


@pytest.mark.parametrize("to", ["process group", "parent only"])
def test_ctrl_c_on_a_parallel_suite_starts_no_queued_reach_and_stops_the_running(tmp_path, to):
    """Proved by what ran: no recording begun after the interrupt, the running ones ended."""
    import os
    import signal

    process, recordings, report, started = _start_holds(tmp_path)
    if to == "process group":  # what a terminal's Ctrl-C does
        os.killpg(process.pid, signal.SIGINT)
    else:
        os.kill(process.pid, signal.SIGINT)
    out, err = process.communicate(timeout=600)
    assert process.returncode == 130, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("rrc suite: interrupted (Ctrl-C) after 0 of "
                                                   f"{HOLDS} reaches"), err
    assert not report.exists()
    ran = _started(recordings)
    assert len(ran) <= len(started) + 2 and len(ran) < HOLDS  # at most a race, never the queue
    finished = sorted(recordings.glob("*.rrd"))
    assert finished and all(_stopped_early(path) for path in finished)  # not 300 s on


@pytest.mark.parametrize("signal_name", ["SIGKILL", "SIGTERM"])
def test_the_workers_die_with_the_suite(tmp_path, signal_name):
    """Killing the parent (as `timeout` does) ends its workers; the output pipes close."""
    import os
    import signal
    import time

    process, _recordings, _report, _started_ = _start_holds(tmp_path)
    workers = _children(process.pid)
    assert len(workers) >= 2
    os.kill(process.pid, getattr(signal, signal_name))
    process.communicate(timeout=120)  # returns once every holder of the pipes is gone
    deadline = time.monotonic() + 60
    alive = workers
    while alive and time.monotonic() < deadline:
        alive = [pid for pid in workers if Path(f"/proc/{pid}").exists()
                 and "zombie" not in Path(f"/proc/{pid}/status").read_text().lower()]
        time.sleep(0.1)
    assert not alive


def test_a_job_carries_its_own_reach_only():
    """The work sent to a worker grows with the suite, not with its square."""
    import pickle

    from rrc.suite import runner, workers

    suite = load_suites([ROOT / "scenes" / "suites" / "planar2.toml"])[0]
    sent = []

    class Recorder:
        def __init__(self, workers):
            pass

        def run(self, function, items):
            sent.extend(items)  # what a pool submits
            yield 0, None  # then as if interrupted at once

        def stop(self):
            pass

    original = workers.StoppablePool
    workers.StoppablePool = Recorder
    try:
        with pytest.raises(KeyboardInterrupt):
            runner.run_suites([suite], jobs=2)
    finally:
        workers.StoppablePool = original
    assert len(sent) == len(suite.reaches)
    for job, reach in zip(sent, suite.reaches, strict=True):
        assert job.suite.reaches == (reach,) and job.reach == reach
        assert job.key == suite.key(reach)
    whole = len(pickle.dumps(suite))
    assert all(len(pickle.dumps(job)) < whole / 2 for job in sent)


def test_a_plot_marks_each_violation_on_the_panel_of_its_bound():
    import numpy as np

    from rrc.control.factory import make_controller
    from rrc.law.task import Target
    from rrc.loop.closed_loop import ReachSettings, run_reach
    from rrc.models import load_robot
    from rrc.suite.gate import Bounds, Violation
    from rrc.suite.plots import reach_figure

    robot = load_robot("planar2")
    run = run_reach(make_controller("pinv", robot), Target([1.0, 1.0, 0.0]),
                    robot.named_configurations["stretched"], ReachSettings(duration=0.5))
    violations = [Violation("acceleration", "joint2", 3, 10.0, 1.0, 5, "acceleration: ..."),
                  Violation("expectation", None, None, None, None, 1, "expectation reach: no")]
    figure = reach_figure(run, robot, "x", violations, Bounds())
    axes = figure.axes
    assert [axis.get_ylabel() for axis in axes[:3]][2].startswith(r"$|\Delta")
    red = [[line for line in axis.get_lines() if line.get_color() == "r"] for axis in axes]
    assert [len(lines) for lines in red] == [0, 0, 1, 0]  # on the acceleration panel only
    legend = axes[2].get_legend()
    assert legend is not None and any("violation: joint joint2, step 3" in text.get_text()
                                      for text in legend.get_texts())
    assert any("expectation reach: no" in text.get_text() for text in figure.texts)
    assert np.isfinite(run.trace.qdot).all()
