"""Outputs land whole, together or not at all, with the modes users expect; baselines merge."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

from rrc.cli import main
from rrc.common import files
from rrc.common.errors import InvalidInput
from rrc.common.files import Output, write_files

ROOT = Path(__file__).resolve().parents[1]
SHORT = """robot = "planar2"
[[reach]]
name = "a"
target = [1.2, 0.8]
"""


def test_a_failed_output_writes_none_of_them(tmp_path):
    good, bad = tmp_path / "a.json", tmp_path / "folder"
    bad.mkdir()
    with pytest.raises(InvalidInput, match="--junit: cannot write"):
        write_files([Output(good, "{}\n", "--report"), Output(bad, "x", "--junit")])
    assert not good.exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["folder"]  # no temporary left


def test_ctrl_c_during_the_renames_waits_until_every_file_is_in_place(tmp_path, monkeypatch):
    real = os.replace
    calls = []

    def replace_and_interrupt(source, destination):
        calls.append(destination)
        signal.raise_signal(signal.SIGINT)  # Ctrl-C between the renames
        real(source, destination)

    monkeypatch.setattr(files.os, "replace", replace_and_interrupt)
    landed = []
    outputs = [Output(tmp_path / f"{n}.txt", n) for n in "abc"]
    with pytest.raises(KeyboardInterrupt):
        write_files(outputs, lambda: landed.append(True))
    assert len(calls) == 3 and landed == [True]
    assert [(tmp_path / f"{n}.txt").read_text() for n in "abc"] == ["a", "b", "c"]


def test_new_files_follow_the_umask_and_old_ones_keep_their_mode(tmp_path):
    previous = os.umask(0o027)
    try:
        new = tmp_path / "new.json"
        files.write_text_atomic(new, "{}\n")
        assert new.stat().st_mode & 0o777 == 0o640
        old = tmp_path / "old.json"
        old.write_text("x")
        old.chmod(0o604)
        files.write_text_atomic(old, "{}\n")
        assert old.stat().st_mode & 0o777 == 0o604
    finally:
        os.umask(previous)


def test_update_baseline_keeps_the_file_mode(tmp_path):
    suite = tmp_path / "s.toml"
    suite.write_text(SHORT)
    baseline = tmp_path / "b.json"
    baseline.write_text(json.dumps({"schema": 1, "reaches": {}}))
    baseline.chmod(0o644)
    assert main(["suite", str(suite), "--baseline", str(baseline), "--update-baseline"]) == 0
    assert baseline.stat().st_mode & 0o777 == 0o644
    assert list(json.loads(baseline.read_text())["reaches"]) == ["s/a"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["b.json", "s.toml"]  # no stray lock


def test_the_baseline_lock_excludes_a_second_holder(tmp_path):
    """While one process holds the lock on a baseline, another cannot take it."""
    baseline = tmp_path / "b.json"
    probe = ("import fcntl, os, sys; fd = os.open(sys.argv[1], os.O_RDONLY)\n"
             "try:\n    fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)\n"
             "except BlockingIOError:\n    sys.exit(3)\n")
    with files.locked(baseline, "--baseline"):
        held = subprocess.run([sys.executable, "-c", probe, str(tmp_path)], check=False)
    free = subprocess.run([sys.executable, "-c", probe, str(tmp_path)], check=False)
    assert (held.returncode, free.returncode) == (3, 0)
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("when", ["before the outputs", "after the outputs"])
def test_ctrl_c_after_the_run_says_what_was_written(tmp_path, monkeypatch, capsys, when):
    from rrc.cli import suite as suite_command
    from rrc.suite import junit

    suite = tmp_path / "s.toml"
    suite.write_text(SHORT)
    report, xml, baseline = tmp_path / "r.json", tmp_path / "j.xml", tmp_path / "b.json"

    def interrupt(*args, **kwargs):
        raise KeyboardInterrupt

    if when == "before the outputs":
        monkeypatch.setattr(junit, "junit_text", interrupt)
    else:  # just after the summary line
        monkeypatch.setattr(suite_command, "print_summary", interrupt)
    code = main(["suite", str(suite), "--report", str(report), "--junit", str(xml),
                 "--baseline", str(baseline), "--update-baseline"])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 130 and len(err) == 1
    written = [path.exists() for path in (report, xml, baseline)]
    if when == "before the outputs":
        assert written == [False, False, False]
        assert err[0].endswith("no report written")
    else:
        assert written == [True, True, True]
        assert err[0].endswith("--report, --junit, --baseline written in full")


def test_two_baseline_updates_at_once_keep_both_runs_entries(tmp_path):
    """A long run that read the baseline first must not drop what a short one wrote meanwhile."""
    short = tmp_path / "short.toml"
    short.write_text(SHORT)
    long = tmp_path / "long.toml"
    long.write_text(SHORT.replace('name = "a"', 'name = "b"\nexpect = "hold"\nduration = 60.0')
                    .replace("target = [1.2, 0.8]\n", ""))
    baseline = tmp_path / "b.json"
    command = [sys.executable, "-m", "rrc", "suite", "--baseline", str(baseline),
               "--update-baseline"]
    slow = subprocess.Popen([*command, str(long)], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    fast = subprocess.run([*command, str(short)], capture_output=True, text=True, check=False)
    out, err = slow.communicate(timeout=600)
    assert fast.returncode == 0 and slow.returncode == 0, (fast.stderr, err)
    assert sorted(json.loads(baseline.read_text())["reaches"]) == ["long/b", "short/a"]


def _entry(**metrics: object) -> str:
    from rrc.suite.baseline import REGRESSION_TOLERANCES

    values = {name: 0.5 for name in REGRESSION_TOLERANCES} | {"guard_engaged_steps": 5}
    values.update(metrics)
    body = ", ".join(f'"{k}": {v}' for k, v in values.items())
    return '{"schema": 1, "reaches": {"s/a": {"controller": "guarded", ' + body + "}}}"


BAD_BASELINES = [
    ("Infinity", _entry(peak_commanded_speed_ratio="Infinity"), "Infinity"),
    ("an entry that is a string", '{"schema": 1, "reaches": {"s/a": "fast"}}',
     "must be an object of metrics"),
    ("an entry that is a list", '{"schema": 1, "reaches": {"s/a": [1, 2]}}',
     "must be an object of metrics"),
    ("a metric missing", '{"schema": 1, "reaches": {"s/a": {"controller": "guarded"}}}',
     "is required"),
    ("a metric that is a table", _entry(peak_accel_ratio='{"a": 1}'), "must be a finite number"),
    ("a 400-digit metric", _entry(peak_accel_ratio="9" * 400), "must be a finite number"),
    ("a metric that is true", _entry(peak_accel_ratio="true"), "must be a finite number"),
    ("a negative time", _entry(time_to_reach_s=-1),
     "reaches['s/a'].time_to_reach_s: must be >= 0 or null (got -1)"),
    ("a negative ratio", _entry(peak_accel_ratio=-0.5),
     "reaches['s/a'].peak_accel_ratio: must be >= 0 or null (got -0.5)"),
    ("a fraction of a step", _entry(guard_engaged_steps=1.5),
     "reaches['s/a'].guard_engaged_steps: must be an integer >= 0 (a count of control steps) "
     "or null (got 1.5)"),
    ("a negative step count", _entry(guard_engaged_steps=-3),
     "reaches['s/a'].guard_engaged_steps: must be >= 0 or null (got -3)"),
    ("nested 5000 deep", "[" * 5000 + "]" * 5000, "nest too deep"),
    ("not JSON", "{", "not readable JSON"),
]


@pytest.mark.parametrize("what,text,fragment", BAD_BASELINES, ids=[b[0] for b in BAD_BASELINES])
def test_a_bad_baseline_is_one_line_before_any_reach_runs(tmp_path, what, text, fragment):
    suite = tmp_path / "s.toml"
    suite.write_text(SHORT)
    baseline = tmp_path / "b.json"
    baseline.write_text(text)
    recordings = tmp_path / "rrd"
    process = subprocess.run([sys.executable, "-m", "rrc", "suite", str(suite), "--baseline",
                              str(baseline), "--rerun", str(recordings)], capture_output=True,
                             text=True, timeout=300, check=False)
    assert process.returncode == 2, process.stderr
    lines = process.stderr.strip().splitlines()
    assert len(lines) == 1 and fragment in lines[0] and str(baseline) in lines[0], lines
    assert not list(recordings.glob("*.rrd"))  # nothing ran


def test_junit_is_well_formed_whatever_the_file_name(tmp_path):
    suite = tmp_path / "s\x1bx\x07.toml"
    suite.write_text(SHORT)
    xml = tmp_path / "j.xml"
    assert main(["suite", str(suite), "--junit", str(xml)]) == 0
    root = ET.fromstring(xml.read_bytes())
    assert root.find("testsuite").get("name") == "s\\x1bx\\x07"


CLASHES = [
    ("the suite as --report", ["suite", "{suite}", "--report", "{suite}"],
     "--report: {suite} is an input of this command (the suite file)"),
    ("--report onto --baseline", ["suite", "{suite}", "--baseline", "{baseline}", "--report",
                                  "{baseline}"],
     "--report: {baseline} is an input of this command (the --baseline file)"),
    ("--junit onto the updated baseline", ["suite", "{suite}", "--baseline", "{baseline}",
                                           "--update-baseline", "--junit", "{baseline}"],
     "--baseline: {baseline} is also --junit's path"),
    ("--report and --junit on one path", ["suite", "{suite}", "--report", "{out}", "--junit",
                                          "{tmp}/./out.json"],
     "--junit: {tmp}/./out.json is also --report's path"),
    ("gauntlet --out onto its robot file", ["gauntlet", "--robot", "{robot}", "--count", "1",
                                            "--starts", "2", "--out", "{robot}"],
     "--out: {robot} is an input of this command (the robot file --robot names)"),
    ("reach --json onto the robot's MJCF, by a link", ["reach", "--robot", "{robot}", "--json",
                                                       "{link}"],
     "--json: {link} is an input of this command (the robot source --robot names)"),
    ("reach --json and --rerun on one path", ["reach", "--robot", "planar2", "--json", "{out}",
                                              "--rerun", "{out}"],
     "--rerun: {out} is also --json's path"),
    ("bench --json and --markdown on one path", ["bench", "--json", "{out}", "--markdown",
                                                 "{out}"],
     "--markdown: {out} is also --json's path"),
]


@pytest.mark.parametrize("what,argv,fragment", CLASHES, ids=[c[0] for c in CLASHES])
def test_an_output_onto_an_input_or_another_output_is_refused(tmp_path, capsys, what, argv,
                                                              fragment):
    suite, baseline = tmp_path / "s.toml", tmp_path / "b.json"
    suite.write_text(SHORT)
    baseline.write_text("{}\n")  # refused before it is read
    robot = tmp_path / "arm.toml"
    robot.write_text((ROOT / "models" / "robots" / "planar2.toml").read_text())
    (tmp_path / "planar2.xml").write_text((ROOT / "models" / "robots" / "planar2.xml")
                                          .read_text())
    (tmp_path / "link.xml").symlink_to(tmp_path / "planar2.xml")
    names = {"suite": suite, "baseline": baseline, "robot": robot, "out": tmp_path / "out.json",
             "link": tmp_path / "link.xml", "tmp": tmp_path}
    before = {path: path.read_text() for path in tmp_path.iterdir() if path.is_file()}
    assert main([a.format(**names) for a in argv]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and fragment.format(**names) in err, err
    assert {path: path.read_text() for path in tmp_path.iterdir() if path.is_file()} == before
