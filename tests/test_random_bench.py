"""The random-reach benchmark (rrc.bench.random_bench, scripts/random_bench.py), tiny settings."""

import functools
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import rrc.bench.random_bench as random_bench
from rrc.bench.random_bench import (
    benchmark,
    classify,
    flags,
    markdown,
    read_results,
    run_one,
    summary,
    write_results,
)
from rrc.bench.random_reaches import RandomReach
from rrc.cli import main
from rrc.common.errors import DataFileError
from rrc.models import load_robot

ROOT = Path(__file__).resolve().parents[1]
SCRIPT = ROOT / "scripts" / "random_bench.py"
SELF_HIT = (-0.4908924466761853, 0.23516167097555618, 0.2498891613019288)  # issue 13, case 7


def _reach(**changes):
    robot = load_robot("planar2")
    values = {"id": "planar2-random_home-000", "robot": "planar2", "kind": "random_home",
              "mask": "planar_xy", "start": tuple(robot.home), "target": (1.2, 0.9, 0.0),
              "rpy": None, "expect": "reach", "residual": None, "duration": 4.0,
              "start_sigma": 0.9, "goal_sigma": 0.5, "goal_q": None, "seed": 0}
    values.update(changes)
    return RandomReach(**values)


def _hole():
    inner = 2.0 * np.cos(2.9 / 2.0)  # folded radius of planar2 (joint 2 at its 2.9 rad limit)
    return _reach(id="planar2-hole-000", kind="hole", target=(0.05, 0.0, 0.0), expect="closest",
                  residual=inner - 0.05, duration=15.0)


def test_records_are_deterministic_with_two_jobs_except_wall_time():
    tasks = [_reach(), _hole()]
    serial = benchmark(tasks, ("guarded", "mink-1e-3"), jobs=1)
    parallel = benchmark(tasks, ("guarded", "mink-1e-3"), jobs=2)
    for a, b in zip(serial, parallel, strict=True):
        assert a.pop("wall_time_s") > 0 and b.pop("wall_time_s") > 0
        assert a == b
    assert [(r["id"], r["controller"]) for r in serial] == [
        ("planar2-random_home-000", "guarded"), ("planar2-random_home-000", "mink-1e-3"),
        ("planar2-hole-000", "guarded"), ("planar2-hole-000", "mink-1e-3")]


def test_an_unreachable_reach_counts_only_at_its_true_closest_distance():
    right = _hole()
    wrong = RandomReach(**{**right.__dict__, "residual": right.residual + 0.01})
    assert run_one(right, "mink-1e-3")["outcome"] == "closest"
    assert run_one(wrong, "mink-1e-3")["outcome"] == "failed"


def test_servo_past_its_hard_stop_is_refused_and_planar2_is_not_applicable():
    robot = load_robot("ur5")
    reach = RandomReach(id="ur5-singular_start-000", robot="ur5", kind="singular_start",
                        mask="position",
                        start=tuple(robot.named_configurations["wrist_singular"]),
                        target=tuple(robot.demo_target), rpy=None, expect="reach",
                        residual=None, duration=1.0, start_sigma=0.0, goal_sigma=0.2,
                        goal_q=None, seed=0)
    record = run_one(reach, "servo")
    assert record["outcome"] == "refused" and not record["success"]
    table = summary([record])
    assert table["ur5"]["servo"]["refused"] == 1 and table["ur5"]["servo"]["counted"] == 0
    records = benchmark([_reach()], ("guarded", "servo"), jobs=1)
    assert [r["controller"] for r in records] == ["guarded"]
    assert "| planar2 | servo | n/a" in markdown(records, ("guarded", "servo"))


def test_contacts_and_bounds_are_recorded():
    robot = load_robot("panda")
    reach = RandomReach(id="panda-random_home-000", robot="panda", kind="random_home",
                        mask="position", start=tuple(robot.home), target=SELF_HIT, rpy=None,
                        expect="reach", residual=None, duration=6.0, start_sigma=0.2,
                        goal_sigma=None, goal_q=None, seed=0)
    record = run_one(reach, "guarded", extra={"collision": False})  # dampers off: it hits
    assert record["arm_contact_steps"] > 100 and record["start_collision_free"]
    assert ["robot/panda_leftfinger", "robot/panda_link2"] in record["arm_contact_pairs"]
    assert record["peak_commanded_speed_ratio"] <= 1.0 and not record["over_cap"]
    assert record["peak_accel_ratio"] <= 1.0 + 1e-9
    assert record["measured_over"]  # the hit pushes the arm past its caps
    row = summary([record])["panda"]["guarded"]
    assert row["contact_reaches"] == 1 and row["measured_over_with_contact"] == 1
    damped = run_one(reach, "guarded")  # the collision dampers keep the hand off link 2
    assert damped["success"] and damped["arm_contact_steps"] == 0 and not damped["measured_over"]
    # A success through contact counts as a success, not as one without arm contact.
    pressed = {**damped, "controller": "pressed", "arm_contact_steps": 7}
    rows = summary([damped, pressed])["panda"]
    assert (rows["guarded"]["success"], rows["guarded"]["clean_success"]) == (1, 1)
    assert (rows["pressed"]["success"], rows["pressed"]["clean_success"]) == (1, 0)
    assert "| panda | pressed | 100.0 % (1/1) | 0.0 % |" in markdown([damped, pressed],
                                                                  ["guarded", "pressed"])


def test_classification_puts_the_confirmed_cause_first():
    features = {"tail_reversals_max": 0, "tail_peak_speed_ratio": 0.2,
                "min_position_error_m": 0.03, "error_rise_m": 0.0,
                "min_limit_margin_tail_rad": 0.001, "final_sigma_min": 0.1, "goal_sigma": None}
    record = {"end_reason": "stalled", "expect": "reach", "arm_contact_steps": 12,
              "features": features}
    assert flags(record, {}) == ["contact", "joint limit pinned"]
    assert classify(record, {}) == "contact"
    assert classify(record, {"no_stall": True}) == "stall detector ended early"
    assert classify({**record, "arm_contact_steps": 0}, {"no_posture": True}) \
        == "posture fighting the task"
    assert classify({**record, "arm_contact_steps": 0,
                     "features": {**features, "min_limit_margin_tail_rad": 0.5}}, {}) == "other"


def test_the_results_file_round_trips_and_rejects_what_it_is_not(tmp_path):
    tasks = [_reach()]
    records = benchmark(tasks, ("guarded",), jobs=1)
    path = tmp_path / "results.json"
    write_results(path, {"seed": 0, "reaches": tasks, "records": records,
                         "failures": {"guarded": []}})
    stored = read_results(path)
    assert stored["reaches"] == tasks and stored["seed"] == 0
    assert stored["records"][0]["outcome"] == records[0]["outcome"]
    assert "features" not in stored["records"][0]
    json.loads(path.read_text())  # plain JSON
    (tmp_path / "other.json").write_text('{"schema": 7}')
    with pytest.raises(DataFileError, match="other.json: schema"):
        read_results(tmp_path / "other.json")


def _assert_rerun_matches(results, reach_id, folder):
    """The script reruns ``reach_id`` from ``results`` and prints it beside the same record."""
    again = subprocess.run([sys.executable, str(SCRIPT), "--from", str(results), "--only",
                            reach_id, "--controllers", "guarded", "--jobs", "1"],
                           capture_output=True, text=True, timeout=300, check=False, cwd=folder)
    assert again.returncode == 0, again.stderr
    (row,) = [line for line in again.stdout.splitlines()
              if line.startswith(f"| {reach_id} | guarded |")]
    stored_cell, now_cell = row.split(" | ")[2:4]
    assert stored_cell == now_cell.rstrip(" |")  # deterministic


def test_the_script_reruns_single_reaches_by_id_beside_the_stored_records(tmp_path):
    out = tmp_path / "results.json"
    first = subprocess.run([sys.executable, str(SCRIPT), "--robots", "planar2", "--controllers",
                            "guarded", "--per-kind", "1", "--jobs", "2", "--out", str(out)],
                           capture_output=True, text=True, timeout=600, check=False, cwd=tmp_path)
    assert first.returncode == 0, first.stderr
    assert "| planar2 | guarded | " in first.stdout
    stored = read_results(out)
    assert len(stored["reaches"]) == 7 and len(stored["records"]) == 7
    _assert_rerun_matches(out, "planar2-hole-000", tmp_path)
    bad = subprocess.run([sys.executable, str(SCRIPT), "--from", str(out), "--only",
                          "planar2-hole-099"], capture_output=True, text=True, timeout=300,
                         check=False, cwd=tmp_path)
    assert bad.returncode == 2 and bad.stderr.count("\n") == 1 and "reach id" in bad.stderr


def test_keep_reruns_one_controller_against_the_stored_others(tmp_path):
    # A file of guarded and dls; guarded rerun with --keep: the file a full run gives.
    full, kept = tmp_path / "full.json", tmp_path / "kept.json"
    common = [sys.executable, str(SCRIPT), "--robots", "planar2", "--per-kind", "1",
              "--jobs", "2"]
    first = subprocess.run([*common, "--controllers", "dls", "guarded", "--out", str(full)],
                           capture_output=True, text=True, timeout=600, check=False, cwd=tmp_path)
    assert first.returncode == 0, first.stderr
    again = subprocess.run([*common, "--from", str(full), "--controllers", "guarded", "--keep",
                            "--out", str(kept)], capture_output=True, text=True, timeout=600,
                           check=False, cwd=tmp_path)
    assert again.returncode == 0, again.stderr
    assert "7 runs in" in again.stdout and "7 records kept from" in again.stdout
    assert "| planar2 | dls | " in again.stdout  # the kept controller in the tables
    a, b = read_results(full), read_results(kept)
    assert list(b["configs"]) == list(a["configs"]) == ["guarded", "dls"]
    assert [(r["id"], r["controller"]) for r in b["records"]] == \
        [(r["id"], r["controller"]) for r in a["records"]]
    for x, y in zip(a["records"], b["records"], strict=True):
        if x["controller"] == "dls":
            assert x == y  # kept as stored, timings included
        else:
            assert x.pop("wall_time_s") > 0 and y.pop("wall_time_s") > 0 and x == y
    alone = subprocess.run([*common, "--keep"], capture_output=True, text=True, timeout=300,
                           check=False, cwd=tmp_path)
    assert alone.returncode == 2 and alone.stderr.count("\n") == 1 and "--keep" in alone.stderr


def test_rrc_bench_random_reaches_on_a_tiny_set(tmp_path, monkeypatch, capsys):
    import rrc.bench.bench as bench

    monkeypatch.setattr(bench, "CASES", (("planar2", "planar_xy"),))
    monkeypatch.setattr(random_bench, "run_random_bench", functools.partial(
        random_bench.run_random_bench, robots=("planar2",), labels=("guarded", "servo"),
        per_kind=1))
    out = tmp_path / "b.json"
    assert main(["bench", "--repeats", "1", "--configurations", "3", "--no-gauntlet",
                 "--random-reaches", "--seed", "3", "--json", str(out)]) == 0
    text = capsys.readouterr().out
    assert "Random reaches (`rrc.bench.random_reaches`, seed 3)" in text
    assert "| planar2 | guarded | " in text and "| planar2 | servo | n/a" in text
    section = json.loads(out.read_text())["random_reaches"]
    assert section["seed"] == 3 and len(section["reaches"]) == 7 == len(section["records"])


@pytest.mark.parametrize(("argv", "field"), [
    (["bench", "--seed", "3"], "--seed"),
    (["bench", "--random-reaches", "--seed", "-1"], "--seed"),
])
def test_rrc_bench_random_reaches_bad_input(argv, field, capsys):
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert f"error: {field}: " in err and err.count("\n") == 1


def test_the_script_runs_a_robot_file_s_random_reaches(tmp_path):
    # A user's arm (z1 under another name): generated, run, stored, rerun by id from the
    # file without naming the robot again; a URDF alone is one line naming --robots.
    arm = tmp_path / "arm.toml"
    arm.write_text('name = "my-z1"\nsource = "example-robot-data:z1_description/urdf/z1.urdf"'
                   '\ntcp = "gripperStator"\n')
    out = tmp_path / "results.json"
    first = subprocess.run([sys.executable, str(SCRIPT), "--robots", str(arm), "--controllers",
                            "guarded", "--per-kind", "1", "--jobs", "2", "--out", str(out)],
                           capture_output=True, text=True, timeout=900, check=False, cwd=tmp_path)
    assert first.returncode == 0, first.stderr
    assert "| my_z1 | guarded | " in first.stdout and str(arm) not in first.stdout
    stored = read_results(out)
    assert len(stored["reaches"]) == 9 == len(stored["records"])  # the nine spatial kinds
    assert {r.id.split("-")[0] for r in stored["reaches"]} == {"my_z1"}
    assert all(r["over_cap"] is False and r["peak_accel_ratio"] <= 1.0 + 1e-9
               for r in stored["records"])
    _assert_rerun_matches(out, "my_z1-random_home-000", tmp_path)
    bad = subprocess.run([sys.executable, str(SCRIPT), "--robots", "arm.urdf"],
                         capture_output=True, text=True, timeout=300, check=False, cwd=tmp_path)
    assert bad.returncode == 2 and bad.stderr.count("\n") == 1 and "--robots" in bad.stderr


def test_rrc_bench_names_a_robot_file_s_random_reaches_by_its_file(tmp_path):
    from rrc.bench.bench import random_reach_robot
    from rrc.common.errors import InvalidInput

    assert random_reach_robot(load_robot("z1")) == "z1"
    arm = tmp_path / "arm.toml"
    arm.write_text('name = "my-z1"\nsource = "example-robot-data:z1_description/urdf/z1.urdf"'
                   '\ntcp = "gripperStator"\n')
    assert random_reach_robot(load_robot(str(arm))) == str(arm.resolve())
    bare = load_robot("example-robot-data:z1_description/urdf/z1.urdf", "gripperStator")
    with pytest.raises(InvalidInput, match="--robot: random reaches need a shipped arm or a "
                                           ".toml robot file"):
        random_reach_robot(bare)
