"""Data files are read with care: every bad file is one error naming the file and the field."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from rrc.common.errors import DataFileError, TaskFileError
from rrc.common.toml_file import MAX_FILE_BYTES, Fields, read_toml
from rrc.scenes.obstacles import load_obstacle_file
from rrc.suite.task_file import load_suite

SUITE = """robot = "planar2"
[[reach]]
name = "a"
target = [1.0, 1.0]
"""
OBSTACLES = """[[obstacles]]
kind = "box"
center = [0.5, 0.0, 0.3]
size = [0.1, 0.2, 0.3]
"""

#: (what, suite text, obstacle text, field named in both errors)
BAD_VALUES = [
    ("400-digit integer", SUITE.replace("1.0, 1.0", "1" * 400 + ", 1.0"),
     OBSTACLES.replace("0.5, 0.0", "1" * 400 + ", 0.0"), ("target", "obstacles[0].center")),
    ("5000-digit integer", SUITE.replace("1.0, 1.0", "1" * 5000 + ", 1.0"),
     OBSTACLES.replace("0.5, 0.0", "1" * 5000 + ", 0.0"), ("syntax", "syntax")),
    ("arrays nested 5000 deep", SUITE.replace("[1.0, 1.0]", "[" * 5000 + "]" * 5000),
     OBSTACLES.replace("[0.5, 0.0, 0.3]", "[" * 5000 + "]" * 5000), ("syntax", "syntax")),
    ("a kind that is an array", SUITE.replace('"planar2"', "[1]"),
     OBSTACLES.replace('"box"', "[1]"), ("robot", "obstacles[0].kind")),
    ("a name of 5000 characters", SUITE.replace('name = "a"', f'name = "{"x" * 5000}"'),
     OBSTACLES.replace('kind = "box"', f'kind = "{"x" * 5000}"'),
     ("name", "obstacles[0].kind")),
]


@pytest.mark.parametrize("what,suite,obstacles,fields", BAD_VALUES, ids=[b[0] for b in BAD_VALUES])
def test_a_bad_value_is_one_short_line_naming_the_field(tmp_path, what, suite, obstacles,
                                                        fields):
    for text, loader, field in ((suite, load_suite, fields[0]),
                                (obstacles, load_obstacle_file, fields[1])):
        path = tmp_path / "bad.toml"
        path.write_text(text)
        with pytest.raises(DataFileError) as raised:
            loader(path)
        message = str(raised.value)
        assert raised.value.field == field, message
        assert "\n" not in message and len(message) < 300 + len(str(path)), message
        assert message.startswith(f"{path}: ")


def _special_files(tmp_path: Path) -> list[tuple[str, Path, str]]:
    fifo = tmp_path / "fifo.toml"
    os.mkfifo(fifo)
    big = tmp_path / "big.toml"
    with open(big, "wb") as handle:
        handle.truncate(MAX_FILE_BYTES + 1)
    return [("a device", Path("/dev/zero"), "is not a regular file"),
            ("a pipe", fifo, "is not a regular file"),
            ("a folder", tmp_path, "is not a regular file"),
            ("too large", big, "a data file may hold at most"),
            ("missing", tmp_path / "nope.toml", "cannot read it")]


def test_devices_pipes_folders_and_huge_files_are_refused_unread(tmp_path):
    for _what, path, fragment in _special_files(tmp_path):
        for loader in (load_suite, load_obstacle_file):
            with pytest.raises(DataFileError, match=fragment) as raised:
                loader(path)
            assert raised.value.field == "file"


def test_the_cli_refuses_them_in_one_line_with_exit_2_and_does_not_hang(tmp_path):
    for _what, path, fragment in _special_files(tmp_path):
        for argv in (["suite", str(path)],
                     ["reach", "--robot", "planar2", "--obstacles", str(path), "--quiet"]):
            process = subprocess.run([sys.executable, "-m", "rrc", *argv],
                                     capture_output=True, text=True, timeout=120, check=False)
            assert process.returncode == 2, (argv, process.stderr)
            lines = process.stderr.strip().splitlines()
            assert len(lines) == 1 and fragment in lines[0], (argv, process.stderr)


def test_task_file_errors_name_the_reach():
    fields = Fields("s.toml", "wrist", TaskFileError)
    error = fields.error("target", "needs 3 numbers")
    assert isinstance(error, TaskFileError) and error.task == "wrist"
    assert str(error) == "s.toml: reach 'wrist': target: needs 3 numbers"


def test_read_toml_reads_a_good_file(tmp_path):
    path = tmp_path / "ok.toml"
    path.write_text(OBSTACLES)
    assert read_toml(path)["obstacles"][0]["size"] == [0.1, 0.2, 0.3]


def test_a_control_period_the_simulation_cannot_step_is_refused_when_the_file_is_read(tmp_path):
    path = tmp_path / "s.toml"
    path.write_text(SUITE.replace('robot = "planar2"', 'robot = "planar2"\n[params]\ndt = 0.0015'))
    with pytest.raises(TaskFileError, match="params.dt: must be a positive multiple of the "
                                            "simulation's timestep 0.002 s"):
        load_suite(path)
    path.write_text(SUITE.replace('robot = "planar2"', 'robot = "planar2"\n[params]\ndt = 0.004'))
    assert load_suite(path).params["dt"] == 0.004


def test_values_too_long_to_print_are_named_by_their_kind():
    from rrc.common.toml_file import shown

    huge = int("f" * 5000, 16)
    assert shown(huge) == f"an integer of {huge.bit_length()} bits"
    assert shown([huge]) == "an array of 1"
    assert shown({"a": [huge]}) == "a table"
