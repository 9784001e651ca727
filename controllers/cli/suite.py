"""``rrc suite``: run scripted reach suites headless and gate them for CI.

Every reach of every file runs in MuJoCo with its controller in the loop (in
parallel processes with ``--jobs``; results keep file order). Each is checked
against the hard bounds and its expectation (``rrc.suite.gate``) and, with
``--baseline``, compared with the committed baseline. Exit codes: 0 all passed,
1 a bound was violated or a metric regressed, 2 bad input (nothing ran).
"""

from __future__ import annotations

import argparse
import math
import os
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

from rrc.cli.arguments import integer, number
from rrc.cli.progress import Progress
from rrc.common.errors import InvalidInput, RunInterrupted, UnknownName
from rrc.common.files import (
    Output,
    distinct_outputs,
    json_text,
    locked,
    output_file,
    write_files,
)

if TYPE_CHECKING:
    from rrc.suite.report import ReachResult


def add_parser(commands: Any) -> None:
    """Register ``rrc suite`` on the ``rrc`` subcommands."""
    suite = commands.add_parser("suite", help="run reach suites (TOML) headless: the CI gate",
                                description=__doc__.splitlines()[0])
    suite.add_argument("files", nargs="+", metavar="FILE", help="suite task files (TOML)")
    suite.add_argument("--jobs", type=integer, default=1,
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
    suite.add_argument("--measured-tolerance", type=number, default=0.05,
                       help="measured joint speed may exceed its cap by this fraction "
                            "(default 0.05)")
    suite.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    """Run ``rrc suite``; returns the exit code."""
    from rrc.suite.baseline import baseline_payload, read_baseline
    from rrc.suite.gate import Bounds
    from rrc.suite.report import EXIT_FAILED, EXIT_PASSED, check_suites, updated_baseline
    from rrc.suite.task_file import load_suites

    if args.jobs < 1:
        raise InvalidInput("--jobs", f"must be >= 1 (got {args.jobs})")
    if args.update_baseline and args.baseline is None:
        raise InvalidInput("--update-baseline", "needs --baseline FILE to write")
    if not (math.isfinite(args.measured_tolerance) and args.measured_tolerance >= 0):
        raise InvalidInput("--measured-tolerance", f"must be a finite fraction >= 0 "
                                                   f"(got {args.measured_tolerance})")
    bounds = Bounds(measured_tolerance=args.measured_tolerance)
    if args.controller is not None:
        from rrc.control.names import CONTROLLER_NAMES

        if args.controller not in CONTROLLER_NAMES:
            raise UnknownName("--controller", args.controller, CONTROLLER_NAMES)
    outputs = [("--report", args.report), ("--junit", args.junit),
               ("--baseline", args.update_baseline and args.baseline)]
    baseline_input = None if args.update_baseline else args.baseline
    distinct_outputs(outputs, [("--baseline file", baseline_input)])
    baseline_path = None if args.baseline is None else Path(args.baseline)
    if baseline_path is not None:  # a bad or absent one is bad input before anything runs
        read_baseline(baseline_path, missing_ok=args.update_baseline)
    # All valid before anything runs (building their controllers may compile the law's
    # kernels, announced on stderr: the flags' own errors are told first, alone).
    suites = load_suites(args.files, args.controller)
    for option, folder in (("--plots", args.plots), ("--rerun", args.rerun)):
        _writable_folder(option, folder)
    for option, file in (("--report", args.report), ("--junit", args.junit),
                         ("--baseline", args.update_baseline and args.baseline)):
        if file:
            output_file(option, file)
    distinct_outputs(outputs, _suite_inputs(suites))

    progress = Progress("rrc suite", lines=False)  # the bar on a terminal only
    try:
        check = check_suites(suites, controller=args.controller, jobs=args.jobs, bounds=bounds,
                             baseline=None if args.update_baseline else baseline_path,
                             plots=args.plots, rerun=args.rerun, progress=progress)
    finally:
        progress.close()
    results, report = check.results, check.report
    failed = not check.passed

    # Every output lands whole, all together or none (Ctrl-C waits for the renames).
    outputs: list[Output] = []
    update = args.update_baseline and not failed
    written: tuple[str, ...] = ()

    def landed() -> None:
        nonlocal written
        written = tuple(output.option for output in outputs)

    try:
        if args.report is not None:
            outputs.append(Output(Path(args.report), json_text(report), "--report"))
        if args.junit is not None:
            from rrc.suite.junit import junit_text

            outputs.append(Output(Path(args.junit), junit_text(results), "--junit"))
        if update:  # merged into the file as it is now: concurrent updates take turns
            with locked(baseline_path, "--baseline"):
                current = read_baseline(baseline_path, missing_ok=True)
                payload = baseline_payload(updated_baseline(results, current, suites))
                outputs.append(Output(baseline_path, json_text(payload), "--baseline"))
                write_files(outputs, landed)
        else:
            write_files(outputs, landed)
        print_summary(results, report)
        if args.update_baseline:
            print(f"baseline written: {args.baseline} ({len(results)} reaches)" if update else
                  f"baseline not written: hard bounds were violated ({args.baseline} unchanged)")
    except KeyboardInterrupt:
        raise RunInterrupted(len(results), len(results), written) from None
    return EXIT_FAILED if failed else EXIT_PASSED


def _suite_inputs(suites: Sequence[Any]) -> list[tuple[str, Any]]:
    """The files a suite run reads besides the baseline: the suites, their robots, obstacles."""
    from rrc.cli.arguments import robot_inputs

    inputs: list[tuple[str, Any]] = []
    for suite in suites:
        inputs.append(("suite file", suite.path))
        inputs += robot_inputs(suite.load_robot(), suite.path)
        if suite.obstacles_file is not None:
            inputs.append((f"obstacle file {suite.path} names",
                           Path(suite.path).parent / suite.obstacles_file))
    return inputs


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
