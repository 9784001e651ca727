"""Running suites: every reach of every file in MuJoCo, in this process or in workers.

Each reach is a self-contained ``Job`` (so a worker process can run it); its
``ReachOutcome`` holds the deterministic metrics and the hard-bound violations
(``gate.py``). Outcomes come back in file order whatever ``jobs`` is.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from rrc.common.errors import RunInterrupted
from rrc.suite.gate import Bounds, Violation
from rrc.suite.task_file import ReachSpec, SuiteFile, params_arrays
from rrc.suite.workers import run_each


class Job(NamedTuple):
    """One reach to run, self-contained so a worker process can run it.

    Attributes:
        suite: Its file (``run_suites`` sends a copy holding this reach only).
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
    from rrc.control.factory import make_controller
    from rrc.loop.closed_loop import run_reach
    from rrc.loop.metrics import accel_ratios, speed_ratios, summarize
    from rrc.suite.gate import check_bounds

    suite, reach = job.suite, job.reach
    robot = suite.load_robot()
    controller = make_controller(suite.controller, robot, reach.mask,
                                 **params_arrays(suite.params))
    start = np.array(reach.start)
    target = _target(robot, reach, start)
    planning_time = None
    extra: dict[str, Any] = {}
    if suite.has_obstacles:  # among the obstacles, planned or straight, contacts counted
        from rrc.loop.planned_reach import plan_fields, run_planned_reach
        from rrc.suite.gate import no_plan, obstacle_contacts

        planned = run_planned_reach(robot, target, start, suite.obstacles, reach.plan,
                                    controller=suite.controller,
                                    overrides=params_arrays(suite.params),
                                    settings=reach.settings, mask=reach.mask)
        if job.rerun is not None:
            from rrc.recording.plan_recording import record_planned_reach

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
        else:  # the same run, recorded (controllers/recording/recording.py)
            from rrc.recording.recording import record_reach

            run = record_reach(Path(job.rerun) / f"{suite.name}__{reach.name}.rrd", controller,
                               target, start, reach.settings, simulation,
                               title=f"{suite.name}/{reach.name}")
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
        from rrc.suite.plots import plot_reach

        plot = str(Path(job.plots) / f"{suite.name}__{reach.name}.png")
        plot_reach(run, robot, job.key, violations, job.bounds, Path(plot))
    return _finite(metrics), violations, plot, planning_time


def _target(robot: Any, reach: ReachSpec, start: np.ndarray) -> Any:
    from rrc.law.task import Target

    if reach.expect != "hold":
        return Target.from_rpy(np.array(reach.target), None if reach.rpy is None
                               else np.array(reach.rpy))
    position, rotation = _kinematics(robot).tcp_pose(start)
    return Target(position, None if robot.planar else rotation)


# One simulation and one kinematics per robot and process, reused across reaches
# (run_reach resets the simulation; compiling a scene costs more than a short reach).
# Keyed by the Robot object itself (load_robot shares one per name or file): two robot
# files may give their robots one name.
_SIMULATIONS: dict[tuple[Any, float], Any] = {}
_KINEMATICS: dict[Any, Any] = {}


def _simulation(robot: Any, dt: float) -> Any:
    from rrc.scenes.simulation import Simulation

    key = (robot, dt)
    if key not in _SIMULATIONS:
        _SIMULATIONS[key] = Simulation(robot, control_dt=dt)
    return _SIMULATIONS[key]


def _kinematics(robot: Any) -> Any:
    from rrc.models import Kinematics

    if robot not in _KINEMATICS:
        _KINEMATICS[robot] = Kinematics(robot)
    return _KINEMATICS[robot]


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

    With ``jobs > 1`` the reaches run in worker processes (``workers.StoppablePool``):
    each job carries its own reach only, so the work sent grows with the suite, not with
    its square. Ctrl-C stops the batch: no queued reach starts, the running ones end as
    ``interrupted``, and ``RunInterrupted`` says how many finished.

    Args:
        suites: Validated suite files.
        jobs: Worker processes; 1 runs in this process.
        bounds: Slack on the hard bounds; default ``Bounds()``.
        plots: Folder for one PNG per reach, or None.
        rerun: Folder for one rerun recording per reach, or None.
        progress: Called with (done, total, key) after each reach finishes.

    Raises:
        RunInterrupted: Ctrl-C (or a reach ended as ``interrupted``).
    """
    bounds = bounds or Bounds()
    folders = [None if f is None else str(f) for f in (plots, rerun)]
    for folder in folders:
        if folder is not None:
            Path(folder).mkdir(parents=True, exist_ok=True)
    work = [Job(replace(suite, reaches=(reach,)), 0, bounds, *folders)
            for suite in suites for reach in suite.reaches]
    outcomes: list[ReachOutcome | None] = [None] * len(work)
    done = 0

    def finished(i: int, outcome: ReachOutcome | None) -> None:
        # A reach ended by Ctrl-C (``run_reach`` keeps its steps) stops the whole batch.
        nonlocal done
        if outcome is None or outcome.metrics.get("end_reason") == "interrupted":
            raise RunInterrupted(done, len(work))
        outcomes[i] = outcome
        done += 1
        if progress:
            progress(done, len(work), work[i].key)

    try:
        run_each(run_job, work, jobs, finished)
    except RunInterrupted:
        raise
    except KeyboardInterrupt:
        raise RunInterrupted(done, len(work)) from None
    return [outcome for outcome in outcomes if outcome is not None]
