"""Suites with obstacles: planned reaches pass the gate; contacts and bad keys fail."""

from __future__ import annotations

import json
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

from rrc.cli import main
from rrc.common.errors import TaskFileError
from rrc.loop.planned_reach import PLANNER_NAMES
from rrc.suite.task_file import PLAN_NAMES, load_suite, load_suites

ROOT = Path(__file__).resolve().parents[1]
SUITES = ROOT / "scenes" / "suites"
OBSTACLES = ROOT / "scenes" / "obstacles"
BASELINE = SUITES / "baseline.json"
OBSTACLE_FILES = sorted(str(p) for p in SUITES.glob("obstacles_*.toml"))

TINY = ('robot = "planar2"\nobstacles = "{obstacles}"\nstart = [-0.7058, 0.855]\n'
        '[[reach]]\nname = "a"\ntarget = [1.75, 0.5]\n{extra}')


def _write(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "x.toml"
    path.write_text(text)
    return path


@pytest.fixture(scope="module")
def obstacle_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("obstacles")
    report, junit = out / "report.json", out / "junit.xml"
    code = main(["suite", *OBSTACLE_FILES, "--jobs", "2", "--report", str(report),
                 "--junit", str(junit), "--baseline", str(BASELINE)])
    return code, json.loads(report.read_text()), ET.parse(junit).getroot()


def test_committed_obstacle_suites_cover_the_issue():
    suites = load_suites(OBSTACLE_FILES)
    planned = [(suite, reach) for suite in suites for reach in suite.reaches
               if reach.plan is not None]
    assert len(planned) >= 6
    assert all(suite.has_obstacles and suite.obstacles for suite, _ in planned)
    assert {reach.plan for _, reach in planned} == set(PLAN_NAMES)
    assert {suite.robot for suite, _ in planned} == {"planar2", "panda", "ur5"}
    assert {Path(suite.obstacles_file).stem for suite in suites} == {
        p.stem for p in OBSTACLES.glob("*.toml")}


def test_committed_obstacle_reaches_pass_reached_without_contact(obstacle_run):
    code, report, root = obstacle_run
    assert code == 0 and report["summary"]["failed"] == 0
    assert report["summary"]["missing_from_baseline"] == []
    for result in report["results"]:
        metrics = result["metrics"]
        assert result["passed"] and metrics["end_reason"] == "reached", result["key"]
        assert metrics["arm_obstacle_contacts"] == 0 and metrics["arm_other_contacts"] == 0
        assert metrics["planner"] == result["plan"] and metrics["plan_success"]
        assert metrics["path_length_m"] >= metrics["straight_line_distance_m"] - 1e-9
        assert metrics["peak_commanded_speed_ratio"] <= 1.0
        assert metrics["peak_accel_ratio"] <= 1.0 + 1e-9
        assert "planning_time_s" not in metrics  # wall clock: under timing
        assert report["timing"]["planning_s"][result["key"]] >= 0.0
    assert root.get("failures") == "0" and root.get("errors") == "0"


def test_plan_names_are_the_planners():
    assert PLAN_NAMES == PLANNER_NAMES


def test_files_without_obstacles_are_unchanged():
    for path in SUITES.glob("*.toml"):
        suite = load_suite(path)
        if not path.stem.startswith("obstacles_"):
            assert not suite.has_obstacles and suite.obstacles == ()
            assert all(reach.plan is None for reach in suite.reaches)


@pytest.mark.parametrize("obstacles,extra,task,field,fragment", [
    ("nowhere.toml", "", None, "obstacles", "cannot read it"),
    ("{bad}", "", None, "obstacles", "obstacles[0].size"),
    ("{post}", 'plan = "rrt"\n', "a", "plan", "unknown 'rrt'; allowed: visibility, vcd, prm"),
    ("{post}", 'plan = 3\n', "a", "plan", "must be a string"),
    ("{post}", 'plan = "prm"\nexpect = "closest"\n', "a", "plan", "only for expect = 'reach'"),
], ids=["missing", "malformed", "unknown-plan", "plan-not-a-string", "plan-closest"])
def test_bad_obstacles_or_plan_is_one_line_naming_file_and_field(tmp_path, obstacles, extra,
                                                                 task, field, fragment):
    bad = tmp_path / "bad_obstacles.toml"
    bad.write_text('[[obstacles]]\nkind = "box"\ncenter = [0.5, 0.0, 0.3]\n'
                   'size = [0.1, -0.2, 0.3]\n')
    obstacles = obstacles.format(bad=bad.name, post=OBSTACLES / "planar2_post.toml")
    path = _write(tmp_path, TINY.format(obstacles=obstacles, extra=extra))
    with pytest.raises(TaskFileError) as caught:
        load_suite(path)
    error = caught.value
    assert error.task == task and error.field == field
    message = str(error)
    where = f"{path}: " + (f"reach {task!r}: " if task else "")
    assert message.startswith(f"{where}{field}: ") and fragment in message, message
    assert "\n" not in message


def test_plan_without_obstacles_is_refused(tmp_path):
    path = _write(tmp_path, 'robot = "planar2"\n[[reach]]\nname = "a"\ntarget = [1.2, 0.9]\n'
                            'plan = "vcd"\n')
    with pytest.raises(TaskFileError, match="reach 'a': plan: plans around obstacles"):
        load_suite(path)


def test_cli_bad_obstacles_path_exit_2_one_line(tmp_path, capsys):
    path = _write(tmp_path, TINY.format(obstacles="../none.toml", extra=""))
    assert main(["suite", str(path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and f"{path}: obstacles: " in err[0]


def test_straight_through_the_post_is_an_obstacle_contacts_violation(tmp_path, capsys):
    """The committed post reach with its plan removed: the straight line hits the post."""
    text = (SUITES / "obstacles_planar2_post.toml").read_text()
    text = text.replace('"../obstacles/planar2_post.toml"',
                        json.dumps(str(OBSTACLES / "planar2_post.toml")))
    text = "\n".join(line for line in text.splitlines() if not line.startswith("plan ="))
    # dls: no collision dampers to keep it off the post (they would: test_plan_reach).
    text = text.replace('controller = "guarded"', 'controller = "dls"')
    path = tmp_path / "straight.toml"
    path.write_text(text + "\n")
    report_path, junit = tmp_path / "r.json", tmp_path / "j.xml"
    code = main(["suite", str(path), "--report", str(report_path), "--junit", str(junit)])
    assert code == 1
    report = json.loads(report_path.read_text())
    for result in report["results"]:
        assert result["plan"] is None and result["metrics"]["planner"] == "none"
        contacts = [v for v in result["violations"] if v["bound"] == "obstacle_contacts"]
        assert len(contacts) == 1, result["key"]
        steps = result["metrics"]["arm_obstacle_contacts"]
        assert steps > 0 and contacts[0]["steps_over"] == steps and contacts[0]["limit"] == 0
        assert contacts[0]["message"].startswith(
            f"obstacle_contacts: reach {result['reach']!r}: the arm touched the obstacles at "
            f"{steps} control steps")
    failures = ET.parse(junit).getroot().findall(".//failure")
    assert len(failures) == len(report["results"])
    assert all("obstacle_contacts: reach" in f.text for f in failures)
    out = capsys.readouterr().out
    assert "VIOLATION straight/post-prm: obstacle_contacts: reach 'post-prm'" in out


def test_no_plan_found_is_an_expectation_violation_naming_the_reason(tmp_path):
    """ur5_wall's plane closes under the inflated footprint: visibility finds no path."""
    path = _write(tmp_path, f'robot = "ur5"\nobstacles = "{OBSTACLES / "ur5_wall.toml"}"\n'
                            '[[reach]]\nname = "a"\ntarget = [0.35, 0.5, 0.2]\n'
                            'plan = "visibility"\n')
    report_path = tmp_path / "r.json"
    assert main(["suite", str(path), "--report", str(report_path)]) == 1
    [result] = json.loads(report_path.read_text())["results"]
    [violation] = result["violations"]
    assert violation["bound"] == "expectation"
    assert violation["message"].startswith("expectation reach: planner 'visibility' found no "
                                           "path: ")
    assert result["metrics"] == {}
