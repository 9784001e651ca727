"""Mutation check of the guards, the control law and the gate (mutmut 3.8.1, issue 11 point 15).

Builds a workspace (a temporary folder, or --workspace; the checkout is only read), runs
mutmut there on the modules to mutate with the selected tests, then prints the kill rate per
module and every mutant not killed (module, mutant, the changed line before -> after) as
markdown, also written to --out. mutmut is an optional extra, not in dev (CI does not run
this): install it with

    .venv/bin/pip install -e '.[mutation]'

Why a workspace, and why pure Python (docs/testing.md says more):

- mutmut 3 does not mutate decorated functions, and every kernel is ``@kernel`` (numba's
  ``njit(cache=True)``). mutmut switches mutants at run time through Python trampolines,
  which numba cannot compile, so the tests run with ``NUMBA_DISABLE_JIT=1``, under which
  ``@kernel`` returns the function itself: the workspace's copies of the modules to mutate
  have their ``@kernel`` lines deleted, the same code.
- mutmut names a mutant after its file's path and activates it only when the running
  function's ``__module__`` is that name, so the workspace lays the package out as it is
  imported: ``rrc/`` (the checkout's ``controllers/``) with ``rrc/models``, ``rrc/scenes``
  and ``rrc/planners`` (from pyproject's package-dir). ``tests/pure_python_law.py`` (a
  pytest plugin) makes the tests import that copy, not the editable install's, and binds
  the SVD's LAPACK calls through ctypes (numba's ExternalFunction does nothing uncompiled).
- Pure Python is ~100x slower than the kernels: the workspace's property tests draw at
  most --max-examples examples.

Exit status: 0 when the run completed (and the kill rate is >= --min-rate, if given), 1
below --min-rate, 2 on bad input or when mutmut fails.
"""

from __future__ import annotations

import argparse
import ast
import collections
import contextlib
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
import tomllib
from dataclasses import dataclass
from pathlib import Path

from rrc.cli.arguments import Parser, percentage, positive_integer

ROOT = Path(__file__).resolve().parents[1]
MUTMUT_VERSION = "3.8.1"
DEFAULT_MODULES = ("controllers/law/guards.py", "controllers/law/resolved_rate.py",
                   "controllers/law/null_space.py", "controllers/law/inverse_policies.py",
                   "controllers/suite/gate.py")
#: Mutated too when they exist (the joint box, saturation and collision guards).
OPTIONAL_MODULES = ("controllers/law/joint_box.py", "controllers/law/saturation.py",
                    "controllers/law/collision.py")
#: The default selection: the law's (with the joint box's and the re-solve's, and the
#: collision dampers' math), the guard bounds' and the gate rules' tests ...
DEFAULT_TEST_GLOBS = ("test_*law*.py", "test_guard*.py", "test_gate*.py",
                      "test_saturation.py", "test_mutation_kills.py")
#: ... and the gate's two regression-tolerance tests of the suite tests.
DEFAULT_TEST_IDS = ("tests/test_suite.py::test_tolerance_rules",
                    "tests/test_suite.py::test_compare_flags_only_growth_beyond_tolerance")
PLUGIN = "tests.pure_python_law"
KERNEL_LINE = re.compile(r"^[ \t]*@kernel[ \t]*\n", re.M)
MAX_EXAMPLES = re.compile(r"max_examples=(\d+)")
IGNORED = shutil.ignore_patterns("__pycache__", "*.pyc", "*.nbi", "*.nbc", "kernels.sha256",
                                 ".hypothesis", "*.orig", "*.rej")


class BadInput(Exception):
    """A one-line error for the user (exit 2)."""


def default_modules(checkout: Path = ROOT) -> list[str]:
    """The modules mutated by default: the law's, the guards', the gate's (those that exist)."""
    return [*DEFAULT_MODULES, *(m for m in OPTIONAL_MODULES if (checkout / m).is_file())]


def default_tests(checkout: Path = ROOT) -> list[str]:
    """The law, guard-bound and gate-rule tests under ``tests/``, and two suite tests."""
    found = sorted({path.relative_to(checkout).as_posix() for pattern in DEFAULT_TEST_GLOBS
                    for path in (checkout / "tests").glob(pattern)})
    suite = [t for t in DEFAULT_TEST_IDS if (checkout / t.split("::")[0]).is_file()]
    return found + suite


def package_dirs(checkout: Path) -> dict[str, str]:
    """pyproject's ``[tool.setuptools] package-dir``: import name -> checkout folder."""
    try:
        with (checkout / "pyproject.toml").open("rb") as handle:
            mapping = tomllib.load(handle)["tool"]["setuptools"]["package-dir"]
    except (OSError, KeyError, tomllib.TOMLDecodeError) as error:
        raise BadInput(f"{checkout / 'pyproject.toml'}: no [tool.setuptools] package-dir "
                       f"({error})") from None
    if "rrc" not in mapping:
        raise BadInput("pyproject.toml: package-dir has no 'rrc'")
    return dict(mapping)


def workspace_path(source: str, mapping: dict[str, str]) -> str:
    """Where checkout file ``source`` is in the workspace: ``controllers/x.py`` -> ``rrc/x.py``."""
    best = None
    for name, folder in mapping.items():
        prefix = folder.rstrip("/") + "/"
        if source.startswith(prefix) and (best is None or len(prefix) > len(best[1])):
            best = (name, prefix)
    if best is None:
        raise BadInput(f"--modules: {source} is not inside a package folder "
                       f"({', '.join(sorted(mapping.values()))})")
    name, prefix = best
    return "/".join(name.split(".")) + "/" + source[len(prefix):]


def _strip_kernels(path: Path) -> list[str]:
    """Delete ``@kernel`` lines; return the decorators left (mutmut skips those functions)."""
    text = KERNEL_LINE.sub("", path.read_text(encoding="utf-8"))
    path.write_text(text, encoding="utf-8")
    return [f"{node.name} (@{ast.unparse(node.decorator_list[0])})"
            for node in ast.walk(ast.parse(text))
            if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef) and node.decorator_list
            and ast.unparse(node.decorator_list[0]) not in ("staticmethod", "classmethod")]


def _cut_examples(path: Path, most: int) -> None:
    text = path.read_text(encoding="utf-8")
    cut = MAX_EXAMPLES.sub(lambda m: f"max_examples={min(int(m.group(1)), most)}", text)
    if cut != text:
        path.write_text(cut, encoding="utf-8")


def _toml_list(items: list[str]) -> str:
    return "[" + ", ".join(f'"{item}"' for item in items) + "]"


def prepare(workspace: Path, *, checkout: Path = ROOT, modules: list[str] | None = None,
            tests: list[str] | None = None, max_examples: int = 40) -> list[str]:
    """Build the mutation workspace in the empty or new folder ``workspace``.

    Copies the package folders into their import layout (``rrc/``, ``rrc/models``, ...)
    and ``tests/``, deletes the ``@kernel`` lines of the modules to mutate, cuts the
    property tests' ``max_examples`` and writes a ``pyproject.toml`` holding mutmut's
    configuration. The checkout is only read.

    Returns:
        The modules to mutate as workspace paths (``rrc/law/guards.py``, ...).

    Raises:
        BadInput: A module or test that does not exist, or a workspace that is not empty.
    """
    modules = default_modules(checkout) if modules is None else modules
    tests = default_tests(checkout) if tests is None else tests
    if not modules:
        raise BadInput("--modules: no module to mutate")
    if not tests:
        raise BadInput("--tests: no test selected")
    for module in modules:
        if not module.endswith(".py") or not (checkout / module).is_file():
            raise BadInput(f"--modules: {module} is not a Python file of the checkout")
    for test in tests:
        if not (checkout / test.split("::")[0]).is_file():
            raise BadInput(f"--tests: {test} is not a test file of the checkout")
    if max_examples < 1:
        raise BadInput(f"--max-examples: must be >= 1 (got {max_examples})")
    if workspace.exists() and (not workspace.is_dir() or any(workspace.iterdir())):
        raise BadInput(f"--workspace: {workspace} exists and is not an empty folder")
    mapping = package_dirs(checkout)
    mutated = [workspace_path(module, mapping) for module in modules]
    workspace.mkdir(parents=True, exist_ok=True)
    # Outer packages first: rrc/, then rrc/models, rrc/scenes, ... inside it.
    for name, folder in sorted(mapping.items(), key=lambda item: item[0].count(".")):
        shutil.copytree(checkout / folder, workspace.joinpath(*name.split(".")),
                        ignore=IGNORED, dirs_exist_ok=True)
    shutil.copytree(checkout / "tests", workspace / "tests", ignore=IGNORED)
    for module in mutated:
        left = _strip_kernels(workspace / module)
        if left:
            print(f"mutation_check: mutmut will not mutate the decorated functions of "
                  f"{module}: {', '.join(left)}", file=sys.stderr)
    for path in (workspace / "tests").glob("test_*.py"):
        _cut_examples(path, max_examples)
    (workspace / "pyproject.toml").write_text(
        "# Written by scripts/mutation_check.py: the mutation workspace's configuration.\n"
        "[tool.pytest.ini_options]\n"
        'testpaths = ["tests"]\n\n'
        "[tool.mutmut]\n"
        'source_paths = ["rrc"]\n'
        f"only_mutate = {_toml_list(mutated)}\n"
        f'pytest_add_cli_args = ["-p", "{PLUGIN}", "-p", "no:cacheprovider"]\n'
        f"pytest_add_cli_args_test_selection = {_toml_list(tests)}\n"
        "use_git_change_detection = false\n",
        encoding="utf-8")
    return mutated


def workspace_environment() -> dict[str, str]:
    """The environment of the tests in the workspace: no JIT, no mutant preselected."""
    environment = {k: v for k, v in os.environ.items()
                   if k not in ("MUTANT_UNDER_TEST", "PYTHONPATH")}
    environment["NUMBA_DISABLE_JIT"] = "1"
    return environment


def _check_mutmut() -> None:
    try:
        from importlib.metadata import PackageNotFoundError, version

        found = version("mutmut")
    except PackageNotFoundError:
        raise BadInput("mutmut is not installed: .venv/bin/pip install -e '.[mutation]'"
                       ) from None
    if found != MUTMUT_VERSION:
        raise BadInput(f"mutmut {found} installed, this check is written for "
                       f"{MUTMUT_VERSION}: .venv/bin/pip install -e '.[mutation]'")


def run_mutmut(workspace: Path, max_children: int) -> float:
    """``mutmut run --max-children N`` in ``workspace``; its wall time [s]."""
    start = time.perf_counter()
    command = [sys.executable, "-c", "import sys; from mutmut.__main__ import cli; sys.exit(cli())",
               "run", "--max-children", str(max_children)]
    process = subprocess.run(command, cwd=workspace, env=workspace_environment(), check=False)
    if process.returncode != 0:
        raise BadInput(f"mutmut run failed (exit {process.returncode}) in {workspace}")
    return time.perf_counter() - start


@dataclass(frozen=True)
class Survivor:
    """A mutant the tests did not kill."""

    module: str
    name: str
    status: str
    before: str
    after: str


def _changed_lines(diff: str, sign: str) -> str:
    lines = [line[1:].strip() for line in diff.splitlines()
             if line.startswith(sign) and not line.startswith(sign * 3)]
    return " | ".join(lines)


def collect(workspace: Path) -> tuple[dict[str, collections.Counter], list[Survivor]]:
    """mutmut's results in ``workspace``: status counts per module and the mutants not killed."""
    previous = Path.cwd()
    os.chdir(workspace)
    try:
        from mutmut.__main__ import SourceFileMutationData, walk_mutatable_files
        from mutmut.mutation.diff_apply import get_diff_for_mutant
        from mutmut.stats import status_by_exit_code

        counts: dict[str, collections.Counter] = {}
        survivors: list[Survivor] = []
        for path in walk_mutatable_files():
            data = SourceFileMutationData(path=path)
            data.load()
            counter = counts.setdefault(path.as_posix(), collections.Counter())
            for key, code in sorted(data.exit_code_by_key.items(), key=_mutant_order):
                status = status_by_exit_code[code]
                counter[status] += 1
                if status != "killed":
                    diff = get_diff_for_mutant(key, path=path)
                    survivors.append(Survivor(path.as_posix(), key, status,
                                              _changed_lines(diff, "-"),
                                              _changed_lines(diff, "+")))
    finally:
        os.chdir(previous)
    return counts, survivors


def _mutant_order(item: tuple[str, object]) -> tuple[str, int]:
    name, _ = item
    stem, _, number = name.rpartition("__mutmut_")
    return stem, int(number) if number.isdigit() else 0


def _rate(counter: collections.Counter) -> str:
    total = sum(counter.values())
    return f"{100.0 * counter['killed'] / total:.1f} %" if total else "-"


def _cell(text: str) -> str:
    return "`" + text.replace("|", "\\|").replace("`", "'")[:160] + "`" if text else "(none)"


def markdown(counts: dict[str, collections.Counter], survivors: list[Survivor],
             heading: str) -> str:
    """The kill rates per module and the survivors, as markdown."""
    total: collections.Counter = collections.Counter()
    lines = [heading, "", "| module | mutants | killed | kill rate | not killed |",
             "|---|---|---|---|---|"]
    for module, counter in sorted(counts.items()):
        total.update(counter)
        others = ", ".join(f"{v} {k}" for k, v in sorted(counter.items()) if k != "killed")
        lines.append(f"| `{module}` | {sum(counter.values())} | {counter['killed']} | "
                     f"{_rate(counter)} | {others or '0'} |")
    others = ", ".join(f"{v} {k}" for k, v in sorted(total.items()) if k != "killed")
    lines += [f"| **all** | {sum(total.values())} | {total['killed']} | **{_rate(total)}** | "
              f"{others or '0'} |", "", f"Not killed: {len(survivors)}.", ""]
    if survivors:
        lines += ["| module | mutant | status | before -> after |", "|---|---|---|---|"]
        lines += [f"| `{s.module}` | `{s.name.rpartition('.')[2]}` | {s.status} | "
                  f"{_cell(s.before)} -> {_cell(s.after)} |" for s in survivors]
    return "\n".join(lines) + "\n"


def kill_rate(counts: dict[str, collections.Counter]) -> float:
    """Killed mutants over all mutants, in percent."""
    killed = sum(c["killed"] for c in counts.values())
    total = sum(sum(c.values()) for c in counts.values())
    return 100.0 * killed / total if total else 0.0


def _parser() -> argparse.ArgumentParser:
    parser = Parser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--workspace", type=Path, default=None,
                        help="an empty or new folder for the workspace (default: a new "
                             "temporary folder, kept, its path printed)")
    parser.add_argument("--modules", nargs="+", default=None, metavar="FILE",
                        help="checkout paths of the modules to mutate (default: "
                             + ", ".join(DEFAULT_MODULES) + ", and of "
                             + ", ".join(OPTIONAL_MODULES) + " those that exist)")
    parser.add_argument("--tests", nargs="+", default=None, metavar="TEST",
                        help="the tests mutmut runs (files or node ids; default: "
                             "tests/" + ", tests/".join(DEFAULT_TEST_GLOBS)
                             + " and the suite's two tolerance tests)")
    parser.add_argument("--max-children", type=positive_integer, default=2,
                        help="mutants tested at once (default 2)")
    parser.add_argument("--max-examples", type=positive_integer, default=40,
                        help="at most this many hypothesis examples per property test in "
                             "the workspace (default 40)")
    parser.add_argument("--min-rate", type=percentage, default=None, metavar="PERCENT",
                        help="exit 1 when the overall kill rate is below this")
    parser.add_argument("--out", type=Path, default=None, help="also write the markdown here")
    parser.add_argument("--prepare-only", action="store_true",
                        help="build the workspace and stop (no mutmut needed)")
    parser.add_argument("--report-only", action="store_true",
                        help="only report the results of a finished run in --workspace")
    return parser


def main(argv: list[str] | None = None) -> int:
    """Build, run, report; see the module docstring."""
    args = _parser().parse_args(argv)
    try:
        if args.max_children < 1:
            raise BadInput(f"--max-children: must be >= 1 (got {args.max_children})")
        if args.prepare_only and args.report_only:
            raise BadInput("--prepare-only and --report-only exclude each other")
        if args.out is not None and not args.out.resolve().parent.is_dir():
            raise BadInput(f"--out: the folder of {args.out} does not exist")
        if args.report_only:
            if args.workspace is None or not (args.workspace / "mutants").is_dir():
                raise BadInput("--report-only needs the --workspace of a finished run")
            _check_mutmut()
            workspace, wall = args.workspace.resolve(), None
        else:
            if not args.prepare_only:
                _check_mutmut()
            workspace = (args.workspace.resolve() if args.workspace is not None
                         else Path(tempfile.mkdtemp(prefix="rrc-mutation-")))
            prepare(workspace, modules=args.modules, tests=args.tests,
                    max_examples=args.max_examples)
            print(f"mutation_check: workspace {workspace}", file=sys.stderr)
            if args.prepare_only:
                return 0
            wall = run_mutmut(workspace, args.max_children)
        counts, survivors = collect(workspace)
    except BadInput as error:
        print(f"mutation_check: {error}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("mutation_check: interrupted", file=sys.stderr)
        return 130
    heading = (f"## Mutation check: {kill_rate(counts):.1f} % killed"
               + (f" (mutmut {MUTMUT_VERSION}, --max-children {args.max_children}, "
                  f"wall {wall / 60:.1f} min)" if wall is not None else ""))
    report = markdown(counts, survivors, heading)
    with contextlib.suppress(BrokenPipeError):
        sys.stdout.write(report)
        sys.stdout.flush()
    if args.out is not None:
        args.out.write_text(report, encoding="utf-8")
    if args.min_rate is not None and kill_rate(counts) < args.min_rate:
        print(f"mutation_check: kill rate {kill_rate(counts):.1f} % below --min-rate "
              f"{args.min_rate}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
