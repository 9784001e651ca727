"""Every code block of the README and of docs/ runs, as written, and says what it does.

- ``bash`` blocks: each command runs in a shell (the venv's ``rrc`` and ``python`` first on
  PATH) in a scratch folder holding the repository's ``scenes/`` and ``scripts/``; it must exit
  with the code its comment names (``# exit 1: ...``), else 0, and print no traceback. The
  viewer (``rerun FILES``) cannot open on a headless machine: its files are checked with
  ``rerun rrd verify`` instead. The set-up block is what ``.ci/run`` runs; its demo reach runs.
- ``python`` blocks run as scripts in the same folder.
- ``toml`` blocks are read like the files they show (suite, obstacle or robot files).
- ``text`` blocks are output and synopses: not run. Every other language is an error, so no
  block is left out by a typo.

Every relative link of those pages points at a file that exists.
"""

from __future__ import annotations

import os
import re
import shlex
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PAGES = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
LANGUAGES = ("bash", "python", "toml", "text")
FENCE = re.compile(r"^```(\w*)\n(.*?)^```", re.S | re.M)


def _blocks() -> list[tuple[str, int, str, str]]:
    found = []
    for page in PAGES:
        text = page.read_text(encoding="utf-8")
        for match in FENCE.finditer(text):
            line = text[:match.start()].count("\n") + 1
            found.append((page.relative_to(ROOT).as_posix(), line, match.group(1),
                          match.group(2)))
    return found


BLOCKS = _blocks()


def _id(block: tuple[str, int, str, str]) -> str:
    return f"{block[0]}:{block[1]}"


def test_every_block_is_of_a_known_language():
    unknown = [f"{_id(b)} ({b[2] or 'no language'})" for b in BLOCKS if b[2] not in LANGUAGES]
    assert not unknown, "say bash, python, toml or text: " + ", ".join(unknown)
    assert sum(b[2] == "bash" for b in BLOCKS) >= 5 and any(b[2] == "python" for b in BLOCKS)


def _commands(body: str) -> list[tuple[str, int]]:
    """The block's commands (continuations joined, comments dropped) and their exit codes."""
    commands, pending = [], ""
    for raw in body.splitlines():
        line = raw.rstrip()
        if not pending and (not line.strip() or line.lstrip().startswith("#")):
            continue
        if line.endswith("\\"):
            pending += line[:-1] + " "
            continue
        command = pending + line
        pending = ""
        code, comment = 0, ""
        if "  #" in command:
            command, comment = command.split("  #", 1)
        if (found := re.search(r"\bexit (\d+)", comment)) is not None:
            code = int(found.group(1))
        commands.append((command.strip(), code))
    return commands


@pytest.fixture(scope="module")
def scratch(tmp_path_factory) -> Path:
    folder = tmp_path_factory.mktemp("docs")
    for name in ("scenes", "scripts", "models"):
        (folder / name).symlink_to(ROOT / name)
    (folder / "results").mkdir()
    (folder / "docs").mkdir()  # scripts that draw figures write here, not into the checkout
    # ... and read the random-reach results from here (docs/benchmarks.md reruns reaches).
    (folder / "docs" / "random_reaches.json").symlink_to(ROOT / "docs" / "random_reaches.json")
    return folder


def _environment() -> dict[str, str]:
    environment = dict(os.environ)
    environment["PATH"] = f"{Path(sys.executable).parent}{os.pathsep}{environment['PATH']}"
    environment.pop("DISPLAY", None)  # headless, as in CI
    environment.pop("WAYLAND_DISPLAY", None)
    return environment


def _run(command: str, cwd: Path) -> subprocess.CompletedProcess:
    if command.startswith("rerun ") and not command.startswith("rerun rrd"):
        files = shlex.split(command)[1:]
        command = "rerun rrd verify " + " ".join(shlex.quote(f) for f in files)
    return subprocess.run(["bash", "-c", command], cwd=cwd, env=_environment(),
                          capture_output=True, text=True, timeout=600, check=False)


def _setup(body: str, scratch: Path) -> None:
    """The set-up block: the install and test commands are .ci/run's; the demo reach runs."""
    ci = (ROOT / ".ci" / "run").read_text()
    assert "python3 -m venv .venv" in body and "python3 -m venv .venv" in ci
    assert "pip install -e '.[dev]'" in body and "pip install --quiet -e '.[dev]'" in ci
    test = ".venv/bin/python -m pytest -q -n 2"
    assert test in body and test in ci
    demo = re.search(r"\.venv/bin/(rrc reach [^\n&]+)", body).group(1).strip()
    process = _run(demo, scratch)
    assert process.returncode == 0, process.stderr
    assert (scratch / "results" / "panda.json").is_file()


@pytest.mark.parametrize("block", [b for b in BLOCKS if b[2] == "bash"], ids=_id)
def test_bash_block_runs_as_written(block, scratch):
    _page, _line, _language, body = block
    if "python3 -m venv" in body:
        _setup(body, scratch)
        return
    commands = _commands(body)
    assert commands
    for command, code in commands:
        process = _run(command, scratch)
        assert process.returncode == code, (command, process.stdout[-2000:],
                                            process.stderr[-2000:])
        assert "Traceback" not in process.stderr, (command, process.stderr)


@pytest.mark.parametrize("block", [b for b in BLOCKS if b[2] == "python"], ids=_id)
def test_python_block_runs_as_written(block, scratch):
    process = subprocess.run([sys.executable, "-c", block[3]], cwd=scratch,
                             env=_environment(), capture_output=True, text=True, timeout=600,
                             check=False)
    assert process.returncode == 0, process.stderr[-3000:]


@pytest.mark.parametrize("block", [b for b in BLOCKS if b[2] == "toml"], ids=_id)
def test_toml_block_reads_as_the_file_it_shows(block, tmp_path):
    from rrc.scenes.obstacles import load_obstacle_file
    from rrc.suite.task_file import load_suite

    data = tomllib.loads(block[3])
    (tmp_path / "obstacles").symlink_to(ROOT / "scenes" / "obstacles")
    (tmp_path / "suites").mkdir()
    path = tmp_path / "suites" / "shown.toml"
    path.write_text(block[3])
    if "reach" in data:
        suite = load_suite(path)
        assert len(suite.reaches) == len(data["reach"])
    elif "source" in data and "tcp" in data:  # a robot file
        from rrc.models.robot_file import load_robot_file

        robot = load_robot_file(path)
        assert robot.tcp_frame == data["tcp"]
    else:
        assert "obstacles" in data, "a toml block shows a suite, an obstacle or a robot file"
        assert len(load_obstacle_file(path).obstacles) == len(data["obstacles"])


def test_every_relative_link_points_at_a_file():
    link = re.compile(r"\]\(([^)#\s]+)(#[^)]*)?\)")
    broken = []
    for page in PAGES:
        for target, _anchor in link.findall(page.read_text(encoding="utf-8")):
            if "://" in target:
                continue
            if not (page.parent / target).exists():
                broken.append(f"{page.relative_to(ROOT)}: {target}")
    assert not broken
