"""``rrc suite``: run scripted reach suites headless and gate them for CI.

Every reach of every file runs in MuJoCo with its controller in the loop (in
parallel processes with ``--jobs``; results keep file order). Each is checked
against the hard bounds and its expectation (``controllers/gate.py``) and, with
``--baseline``, compared with the committed baseline. Exit codes: 0 all passed,
1 a bound was violated or a metric regressed, 2 bad input (nothing ran).
"""

from __future__ import annotations

import argparse
import math
import os
import shutil
import sys
import time
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from controllers.gate import (
    REGRESSION_TOLERANCES,
    Bounds,
    Regression,
    Violation,
    baseline_metrics,
    baseline_payload,
    compare,
    read_baseline,
)
from controllers.task_file import ReachSpec, SuiteFile, load_suites, params_arrays
from models.exceptions import InvalidInput, RunInterrupted, UnknownName

EXIT_PASSED, EXIT_FAILED = 0, 1
REPORT_SCHEMA = 1


class Job(NamedTuple):
    """One reach to run, self-contained so a worker process can run it.

    Attributes:
        suite: Its file.
        index: The reach's index in ``suite.reaches``.
        bounds: Slack on the hard bounds.
        plots: Folder for its PNG, or None.
        rerun: Folder for its rerun recording (``.rrd``), or None.
    """

    suite: SuiteFile
    index: int
    bounds: Bounds
    plots: str | None = None
    rerun: str | None = None

    @property
    def reach(self) -> ReachSpec:
        """The reach."""
        return self.suite.reaches[self.index]

    @property
    def key(self) -> str:
        """``<file stem>/<reach name>``."""
        return self.suite.key(self.reach)


class ReachOutcome(NamedTuple):
    """What a worker sends back for one reach.

    Attributes:
        key: ``<file stem>/<reach name>``.
        file: The suite file.
        reach: The reach's name.
        metrics: Deterministic metrics (``metrics.summarize`` without the wall
            time, plus per-joint peaks); empty when the reach could not run.
        violations: Hard bounds broken.
        wall_time_s: Wall-clock time of the reach [s] (not deterministic).
        plot: The PNG written, or None.
        planning_time_s: Wall-clock planning time [s] of a reach in a file with
            obstacles (not deterministic), else None.
    """

    key: str
    file: str
    reach: str
    metrics: dict[str, Any]
    violations: tuple[Violation, ...]
    wall_time_s: float
    plot: str | None
    planning_time_s: float | None = None


def run_job(job: Job) -> ReachOutcome:
    """Run one reach and check its hard bounds (in a worker or in-process)."""
    wall_start = time.perf_counter()
    try:
        metrics, violations, plot, planning_time = _run_checked(job)
    except Exception as error:  # noqa: BLE001 -- one broken reach must not hide the others
        metrics, plot, planning_time = {}, None, None
        text = " ".join(str(error).split())  # one line
        violations = [Violation("error", None, None, None, None, 0,
                                f"error: the reach could not run: {type(error).__name__}: "
                                f"{text}")]
    return ReachOutcome(job.key, job.suite.path, job.reach.name, metrics, tuple(violations),
                        time.perf_counter() - wall_start, plot, planning_time)


def _run_checked(job: Job
                 ) -> tuple[dict[str, Any], list[Violation], str | None, float | None]:
    from controllers.closed_loop import run_reach
    from controllers.controller import make_controller
    from controllers.gate import check_bounds
    from controllers.metrics import accel_ratios, speed_ratios, summarize
    from models import get_robot

    suite, reach = job.suite, job.reach
    robot = get_robot(suite.robot)
    controller = make_controller(suite.controller, robot, reach.mask,
                                 **params_arrays(suite.params))
    start = np.array(reach.start)
    target = _target(robot, reach, start)
    planning_time = None
    extra: dict[str, Any] = {}
    if suite.has_obstacles:  # among the obstacles, planned or straight, contacts counted
        from controllers.gate import no_plan, obstacle_contacts
        from planners.execution import plan_fields, run_planned_reach

        planned = run_planned_reach(robot, target, start, suite.obstacles, reach.plan,
                                    controller=suite.controller,
                                    overrides=params_arrays(suite.params),
                                    settings=reach.settings, mask=reach.mask)
        if job.rerun is not None:
            from planners.plan_recording import record_planned_reach

            record_planned_reach(Path(job.rerun) / f"{suite.name}__{reach.name}.rrd", planned,
                                 planned.controller or controller, target, suite.obstacles)
        extra = plan_fields(planned)
        planning_time = extra.pop("planning_time_s")  # wall clock: reported under timing
        if planned.run is None:
            return {}, no_plan(reach, extra["plan_reason"], extra["plan_detail"]), None, \
                planning_time
        run = planned.run
        violations = check_bounds(run, reach, robot, job.bounds)
        violations += obstacle_contacts(reach, planned.arm_obstacle_contacts,
                                        planned.arm_obstacle_pairs)
    else:
        simulation = _simulation(robot, controller.params.dt)
        if job.rerun is None:
            run = run_reach(controller, target, start, reach.settings, simulation)
        else:  # the same run, recorded (controllers/recording.py)
            from controllers.recording import record_reach

            run = record_reach(Path(job.rerun) / f"{suite.name}__{reach.name}.rrd", controller,
                               target, start, reach.settings, simulation)
        violations = check_bounds(run, reach, robot, job.bounds)

    metrics = summarize(run)
    metrics.pop("wall_time_s")
    trace = run.trace
    with np.errstate(invalid="ignore"):
        metrics["peak_commanded_speed_ratio_per_joint"] = np.max(
            speed_ratios(trace.qdot, run.velocity_caps), axis=0).tolist()
        metrics["peak_measured_speed_ratio_per_joint"] = np.max(
            speed_ratios(trace.qdot_measured, run.velocity_caps), axis=0).tolist()
        metrics["peak_accel_ratio_per_joint"] = np.max(
            accel_ratios(trace.qdot, run.acceleration_caps, run.dt), axis=0).tolist()
        metrics["max_position_error_m"] = float(np.max(trace.position_error))
        metrics["min_joint_limit_margin_rad"] = float(np.min(
            np.minimum(trace.q - robot.lower, robot.upper - trace.q)))
    metrics["velocity_caps_rad_s"] = run.velocity_caps.tolist()
    metrics["acceleration_caps_rad_s2"] = run.acceleration_caps.tolist()
    metrics.update(extra)  # plan fields (planner, path_length_m, arm_obstacle_contacts...)

    plot = None
    if job.plots is not None:
        from controllers.plots import plot_reach

        plot = str(Path(job.plots) / f"{suite.name}__{reach.name}.png")
        plot_reach(run, robot, job.key, violations, job.bounds, Path(plot))
    return _finite(metrics), violations, plot, planning_time


def _target(robot: Any, reach: ReachSpec, start: np.ndarray) -> Any:
    from controllers.task import Target

    if reach.expect != "hold":
        return Target.from_rpy(np.array(reach.target), None if reach.rpy is None
                               else np.array(reach.rpy))
    position, rotation = _kinematics(robot).tcp_pose(start)
    return Target(position, None if robot.planar else rotation)


# One simulation and one kinematics per robot and process, reused across reaches
# (run_reach resets the simulation; compiling a scene costs more than a short reach).
_SIMULATIONS: dict[tuple[str, float], Any] = {}
_KINEMATICS: dict[str, Any] = {}


def _simulation(robot: Any, dt: float) -> Any:
    from scenes.simulation import Simulation

    key = (robot.name, dt)
    if key not in _SIMULATIONS:
        _SIMULATIONS[key] = Simulation(robot, control_dt=dt)
    return _SIMULATIONS[key]


def _kinematics(robot: Any) -> Any:
    from models import Kinematics

    if robot.name not in _KINEMATICS:
        _KINEMATICS[robot.name] = Kinematics(robot)
    return _KINEMATICS[robot.name]


def _finite(value: Any) -> Any:
    """``value`` with every NaN or inf float replaced by None (JSON has neither)."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: _finite(v) for k, v in value.items()}
    if isinstance(value, list):
        return [_finite(v) for v in value]
    return value


def run_suites(suites: Sequence[SuiteFile], *, jobs: int = 1, bounds: Bounds | None = None,
               plots: str | Path | None = None, rerun: str | Path | None = None,
               progress: Callable[[int, int, str], None] | None = None) -> list[ReachOutcome]:
    """Run every reach of every suite; the outcomes come back in file order.

    Args:
        suites: Validated suite files.
        jobs: Worker processes; 1 runs in this process.
        bounds: Slack on the hard bounds; default ``Bounds()``.
        plots: Folder for one PNG per reach, or None.
        rerun: Folder for one rerun recording per reach, or None.
        progress: Called with (done, total, key) after each reach finishes.
    """
    bounds = bounds or Bounds()
    folders = [None if f is None else str(f) for f in (plots, rerun)]
    for folder in folders:
        if folder is not None:
            Path(folder).mkdir(parents=True, exist_ok=True)
    work = [Job(suite, i, bounds, *folders)
            for suite in suites for i in range(len(suite.reaches))]
    outcomes: list[ReachOutcome | None] = [None] * len(work)
    done = 0

    def finished(i: int, outcome: ReachOutcome) -> None:
        # A reach ended by Ctrl-C (``run_reach`` keeps its steps) stops the whole batch.
        nonlocal done
        if outcome.metrics.get("end_reason") == "interrupted":
            raise RunInterrupted(done, len(work))
        outcomes[i] = outcome
        done += 1
        if progress:
            progress(done, len(work), work[i].key)

    try:
        if jobs <= 1 or len(work) <= 1:
            for i, job in enumerate(work):
                finished(i, run_job(job))
        else:
            pool = ProcessPoolExecutor(max_workers=min(jobs, len(work)))
            try:
                futures = {pool.submit(run_job, job): i for i, job in enumerate(work)}
                for future in as_completed(futures):
                    finished(futures[future], future.result())
            except BaseException:
                pool.shutdown(wait=False, cancel_futures=True)  # no queued reach starts
                raise
            pool.shutdown()
    except RunInterrupted:
        raise
    except KeyboardInterrupt:
        raise RunInterrupted(done, len(work)) from None
    return [outcome for outcome in outcomes if outcome is not None]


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


class _Progress:
    """A one-line progress bar on a terminal; silent when stdout is not a TTY."""

    def __init__(self, stream: Any = None):
        self.stream = stream or sys.stdout
        self.enabled = self.stream.isatty()
        self.start = time.perf_counter()

    def __call__(self, done: int, total: int, key: str) -> None:
        if not self.enabled:
            return
        width = 30
        filled = round(width * done / total)
        line = (f"[{'#' * filled}{'.' * (width - filled)}] {done}/{total} "
                f"{time.perf_counter() - self.start:5.1f} s  {key}")
        columns = shutil.get_terminal_size().columns
        self.stream.write("\r" + line[: columns - 1].ljust(columns - 1))
        self.stream.flush()

    def close(self) -> None:
        if self.enabled:
            columns = shutil.get_terminal_size().columns
            self.stream.write("\r" + " " * (columns - 1) + "\r")
            self.stream.flush()


def print_summary(results: Sequence[ReachResult], report: dict[str, Any]) -> None:
    """The summary table, then every violation and regression, one line each."""
    width = max([len(r.outcome.key) for r in results] + [5])
    print(f"{'reach':<{width}}  {'expect':<7} {'end':<8} {'t [s]':>6} {'err [mm]':>9} "
          f"{'cmd':>6} {'meas':>6} {'acc':>6} {'sig min':>8} {'guard':>5}  result")
    for result in results:
        m = result.outcome.metrics
        verdict = "ok" if result.passed else "FAIL"
        if not m:
            print(f"{result.outcome.key:<{width}}  {result.spec.expect:<7} {'-':<8}  {verdict}")
            continue
        ttr = m["time_to_reach_s"]
        print(f"{result.outcome.key:<{width}}  {result.spec.expect:<7} {m['end_reason']:<8} "
              f"{'-' if ttr is None else f'{ttr:.3f}':>6} "
              f"{_fmt(m['final_position_error_m'], 1e3, '.3f'):>9} "
              f"{_fmt(m['peak_commanded_speed_ratio'], 1, '.3f'):>6} "
              f"{_fmt(m['peak_measured_speed_ratio'], 1, '.3f'):>6} "
              f"{_fmt(m['peak_accel_ratio'], 1, '.3f'):>6} "
              f"{_fmt(m['min_sigma'], 1, '.1e'):>8} {m['guard_engaged_steps']:>5}  {verdict}")
    for result in results:
        for violation in result.outcome.violations:
            print(f"VIOLATION {result.outcome.key}: {violation.message}")
        for regression in result.regressions:
            print(f"REGRESSION {result.outcome.key}: {regression.message}")
    summary = report["summary"]
    baseline = report["baseline"]
    compared = (f"baseline {baseline}" if baseline is not None
                else "no baseline: regressions not checked")
    missing = summary["missing_from_baseline"]
    print(f"{summary['reaches']} reaches: {summary['passed']} passed, {summary['failed']} failed; "
          f"{summary['violations']} bound violations, {summary['regressions']} regressions "
          f"({compared}{f', {len(missing)} not in it' if missing else ''}); "
          f"{report['timing']['wall_time_s']:.1f} s wall, {report['timing']['jobs']} jobs")


def _fmt(value: float | None, scale: float, spec: str) -> str:
    return "nan" if value is None else format(value * scale, spec)


def _suite_command(args: argparse.Namespace) -> int:
    from controllers.cli import output_file, write_json_atomic

    if args.jobs < 1:
        raise InvalidInput("--jobs", f"must be >= 1 (got {args.jobs})")
    if args.update_baseline and args.baseline is None:
        raise InvalidInput("--update-baseline", "needs --baseline FILE to write")
    if not (math.isfinite(args.measured_tolerance) and args.measured_tolerance >= 0):
        raise InvalidInput("--measured-tolerance", f"must be a finite fraction >= 0 "
                                                   f"(got {args.measured_tolerance})")
    bounds = Bounds(measured_tolerance=args.measured_tolerance)
    if args.controller is not None:
        from controllers.controller import CONTROLLER_NAMES

        if args.controller not in CONTROLLER_NAMES:
            raise UnknownName("--controller", args.controller, CONTROLLER_NAMES)
    suites = load_suites(args.files, args.controller)  # all valid before anything runs
    for option, folder in (("--plots", args.plots), ("--rerun", args.rerun)):
        _writable_folder(option, folder)
    for option, file in (("--report", args.report), ("--junit", args.junit),
                         ("--baseline", args.update_baseline and args.baseline)):
        if file:
            output_file(option, file)
    baseline_path = None if args.baseline is None else Path(args.baseline)
    old = {} if baseline_path is None else read_baseline(baseline_path)
    compare_with = None if baseline_path is None or args.update_baseline else old

    wall_start = time.perf_counter()
    progress = _Progress()
    try:
        outcomes = run_suites(suites, jobs=args.jobs, bounds=bounds, plots=args.plots,
                              rerun=args.rerun, progress=progress)
    finally:
        progress.close()
    wall_time = time.perf_counter() - wall_start

    results = gate(suites, outcomes, compare_with)
    report = build_report(results, files=[s.path for s in suites], controller=args.controller,
                          bounds=bounds, baseline=None if compare_with is None else args.baseline,
                          jobs=args.jobs, wall_time_s=wall_time)
    if args.report is not None:
        write_json_atomic(Path(args.report), report, "--report")
    if args.junit is not None:
        from controllers.junit import write_junit

        write_junit(Path(args.junit), results)
    print_summary(results, report)

    failed = any(not r.passed for r in results)
    if args.update_baseline:
        if failed:
            print(f"baseline not written: hard bounds were violated ({args.baseline} unchanged)")
        else:
            write_json_atomic(baseline_path, baseline_payload(updated_baseline(results, old,
                                                                               suites)),
                              "--baseline")
            print(f"baseline written: {args.baseline} ({len(results)} reaches)")
    return EXIT_FAILED if failed else EXIT_PASSED


def _writable_folder(option: str, folder: str | Path | None) -> None:
    """Create ``folder`` now, so an unwritable output path is bad input before any reach runs."""
    if folder is None:
        return
    try:
        Path(folder).mkdir(parents=True, exist_ok=True)
    except OSError as error:
        raise InvalidInput(option, f"cannot create {folder} ({error.strerror})") from None
    if not os.access(folder, os.W_OK):
        raise InvalidInput(option, f"{folder} is not writable")


def add_parser(commands: Any) -> argparse.ArgumentParser:
    """Register ``rrc suite`` on the ``rrc`` subcommands."""
    suite = commands.add_parser("suite", help="run reach suites (TOML) headless: the CI gate",
                                description=__doc__.splitlines()[0])
    suite.add_argument("files", nargs="+", metavar="FILE", help="suite task files (TOML)")
    suite.add_argument("--jobs", type=int, default=1,
                       help="worker processes (default 1: in this process)")
    suite.add_argument("--report", metavar="PATH", help="write the JSON report here")
    suite.add_argument("--junit", metavar="PATH", help="write JUnit XML here (a testcase a reach)")
    suite.add_argument("--baseline", metavar="FILE",
                       help="compare with this baseline JSON (e.g. scenes/suites/baseline.json)")
    suite.add_argument("--update-baseline", action="store_true",
                       help="rewrite --baseline from this run instead of comparing")
    suite.add_argument("--plots", metavar="DIR",
                       help="write a PNG a reach: joint rates against caps, singular values")
    suite.add_argument("--rerun", metavar="DIR",
                       help="write a rerun recording (.rrd) a reach, named like the plots")
    suite.add_argument("--controller", help="run every file with this controller instead")
    suite.add_argument("--measured-tolerance", type=float, default=Bounds.measured_tolerance,
                       help="measured joint speed may exceed its cap by this fraction "
                            "(default 0.05)")
    suite.set_defaults(run=_suite_command)
    return suite
