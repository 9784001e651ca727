"""A suite run judged: each reach paired with its baseline entry, and the JSON report.

``check_suites`` is the whole gate in one call (what ``rrc suite`` does, without
writing any file): load the task files, run every reach, check its hard bounds, compare
it with a baseline.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any, NamedTuple

from rrc.suite.baseline import (
    REGRESSION_TOLERANCES,
    Regression,
    baseline_metrics,
    compare,
    read_baseline,
)
from rrc.suite.gate import Bounds
from rrc.suite.runner import ReachOutcome, run_suites
from rrc.suite.task_file import ReachSpec, SuiteFile, load_suites

EXIT_PASSED, EXIT_FAILED = 0, 1
REPORT_SCHEMA = 1


class ReachResult(NamedTuple):
    """One reach after the gate: its outcome, its regressions, whether it passed."""

    spec: ReachSpec
    suite: SuiteFile
    outcome: ReachOutcome
    regressions: tuple[Regression, ...]
    baseline: str  # "compared", "missing" (no entry) or "not checked"

    @property
    def passed(self) -> bool:
        """No violation and no regression."""
        return not self.outcome.violations and not self.regressions


def gate(suites: Sequence[SuiteFile], outcomes: Sequence[ReachOutcome],
         baseline: dict[str, dict[str, Any]] | None) -> list[ReachResult]:
    """Pair outcomes with their reaches and compare them with ``baseline`` (None: skip)."""
    specs = [(suite, reach) for suite in suites for reach in suite.reaches]
    results = []
    for (suite, reach), outcome in zip(specs, outcomes, strict=True):
        regressions: list[Regression] = []
        if baseline is None:
            status = "not checked"
        elif outcome.key not in baseline:
            status = "missing"
        else:
            status = "compared"
            if outcome.metrics:
                regressions = compare(baseline[outcome.key], outcome.metrics)
        results.append(ReachResult(reach, suite, outcome, tuple(regressions), status))
    return results


def build_report(results: Sequence[ReachResult], *, files: Sequence[str],
                 controller: str | None, bounds: Bounds, baseline: str | None, jobs: int,
                 wall_time_s: float) -> dict[str, Any]:
    """The JSON report. Everything but ``timing`` is deterministic for a given input."""
    entries = []
    for result in results:
        spec, outcome = result.spec, result.outcome
        entries.append({
            "key": outcome.key,
            "file": outcome.file,
            "reach": spec.name,
            "note": spec.note,
            "robot": result.suite.robot,
            "controller": result.suite.controller,
            "mask": spec.mask,
            "expect": spec.expect,
            "start": spec.start_label,
            "obstacles": result.suite.obstacles_file,
            "plan": spec.plan,
            "residual_m": spec.residual,
            "passed": result.passed,
            "baseline": result.baseline,
            "metrics": outcome.metrics,
            "violations": [v.as_json() for v in outcome.violations],
            "regressions": [r.as_json() for r in result.regressions],
        })
    failed = [r for r in results if not r.passed]
    return {
        "schema": REPORT_SCHEMA,
        "files": list(files),
        "controller_override": controller,
        "bounds": {
            "commanded_speed": "|q_dot_i| <= cap_i",
            "measured_speed": "|q_dot_i| <= cap_i (1 + measured_tolerance)",
            "measured_tolerance": bounds.measured_tolerance,
            "acceleration": "|q_dot_k - q_dot_k-1| / (a_max_i dt) <= 1 + accel_slack",
            "accel_slack": bounds.accel_slack,
            "obstacle_contacts": "no control step with an arm-obstacle contact (files with "
                                 "obstacles)",
        },
        "regression_tolerances": {
            name: {"absolute": t.absolute, "relative": t.relative, "unit": t.unit,
                   "rule": t.describe()} for name, t in REGRESSION_TOLERANCES.items()},
        "baseline": baseline,
        "summary": {
            "reaches": len(results),
            "passed": len(results) - len(failed),
            "failed": len(failed),
            "violations": sum(len(r.outcome.violations) for r in results),
            "regressions": sum(len(r.regressions) for r in results),
            "missing_from_baseline": [r.outcome.key for r in results if r.baseline == "missing"],
            "exit_code": EXIT_FAILED if failed else EXIT_PASSED,
        },
        "results": entries,
        "timing": {  # wall-clock times: the only part that differs between identical runs
            "jobs": jobs,
            "wall_time_s": wall_time_s,
            "reaches_s": {r.outcome.key: r.outcome.wall_time_s for r in results},
            "planning_s": {r.outcome.key: r.outcome.planning_time_s for r in results
                           if r.outcome.planning_time_s is not None},
        },
    }


def updated_baseline(results: Sequence[ReachResult], old: dict[str, dict[str, Any]],
                     suites: Sequence[SuiteFile]) -> dict[str, dict[str, Any]]:
    """``old`` with every entry of the files run replaced by this run's metrics."""
    ran = {suite.name for suite in suites}
    entries = {key: value for key, value in old.items() if key.split("/", 1)[0] not in ran}
    for result in results:
        entries[result.outcome.key] = {"controller": result.suite.controller,
                                       **baseline_metrics(result.outcome.metrics)}
    return entries


class SuiteCheck(NamedTuple):
    """Suites run through the gate.

    Attributes:
        suites: The task files, validated.
        results: One per reach, in file order.
        report: The JSON report (``build_report``).
    """

    suites: tuple[SuiteFile, ...]
    results: tuple[ReachResult, ...]
    report: dict[str, Any]

    @property
    def passed(self) -> bool:
        """No reach broke a hard bound or regressed."""
        return all(result.passed for result in self.results)


def check_suites(files: Sequence[str | Path | SuiteFile], *, controller: str | None = None,
                 jobs: int = 1,
                 bounds: Bounds | None = None, baseline: str | Path | None = None,
                 plots: str | Path | None = None, rerun: str | Path | None = None,
                 progress: Callable[[int, int, str], None] | None = None) -> SuiteCheck:
    """Load the suite files, run every reach, check it, compare it with ``baseline``.

    Args:
        files: Suite task files (TOML), or suites already loaded (``load_suites``).
        controller: Run every file with this controller instead of its own (files only:
            loaded suites carry theirs).
        jobs: Worker processes; 1 runs in this process.
        bounds: Slack on the hard bounds; default ``Bounds()``.
        baseline: A baseline file to compare with, which must exist (None: regressions
            not checked).
        plots: Folder for one PNG per reach, or None.
        rerun: Folder for one rerun recording per reach, or None.
        progress: Called with (done, total, key) after each reach finishes.

    Raises:
        TaskFileError: A file is malformed (nothing runs).
        InvalidInput: The baseline is absent or not one.
        RunInterrupted: Ctrl-C during the run.
    """
    bounds = bounds or Bounds()
    suites = tuple(file for file in files if isinstance(file, SuiteFile))
    if len(suites) != len(files):  # all valid before anything runs
        suites = tuple(load_suites(files, controller))
    entries = None if baseline is None else read_baseline(Path(baseline))
    wall_start = time.perf_counter()
    outcomes = run_suites(suites, jobs=jobs, bounds=bounds, plots=plots, rerun=rerun,
                          progress=progress)
    wall_time = time.perf_counter() - wall_start
    results = gate(suites, outcomes, entries)
    report = build_report(results, files=[s.path for s in suites], controller=controller,
                          bounds=bounds, baseline=None if baseline is None else str(baseline),
                          jobs=jobs, wall_time_s=wall_time)
    return SuiteCheck(suites, tuple(results), report)
