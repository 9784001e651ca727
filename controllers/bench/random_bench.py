"""The random-reach benchmark (issue 13): every controller on the same seeded reaches.

Every reach of ``rrc.bench.random_reaches.generate`` runs through the same
``run_reach`` with each controller configuration of ``CONFIGS``, default caps and
tolerances, the reach's timeout (6 s, planar2 15 s), in MuJoCo. One record per
(reach, configuration), deterministic for a seed except ``wall_time_s``:

- ``outcome``: ``reached``; ``closest`` (an unreachable target: ended ``stalled`` or
  ``timeout`` with the position error within ``RESIDUAL_TOLERANCE`` of the true
  closest distance over the last ``stall_time``, the gate's ``closest`` rule);
  ``refused`` (servo only: from the start MoveIt Servo halts by design, its
  condition number >= 30 on the 6-row Jacobian at the group tip; such reaches
  are left out of its success rate); else ``failed``.
- contacts: control steps that ended with an arm contact (``ReachRun.arm_contacts``),
  the pairs, and whether the start was collision-free (every generated one is).
- bounds: peak commanded ``|q_dot|/cap`` and its excess over the cap [rad/s]; a
  reach is *over the cap* when the excess passes ``cap_tolerance_rad_s``: the QP
  solver's primal tolerance for mink and pink (daqp's 1e-6 on ``dq = q_dot dt``,
  i.e. 5e-4 rad/s at 2 ms), 1e-12 relative round-off for the others; peak
  ``|q_ddot|/a_max``; peak MuJoCo-measured ``|q_dot|/cap`` and whether it passed
  ``1 + MEASURED_TOLERANCE``.
- ``features``: what the trace shows, for the failure classification (``classify``).

``benchmark`` runs it all (``--jobs`` worker processes that Ctrl-C stops at once,
records in task order), ``classify_failures`` explains one controller's failures
with confirming re-runs, ``markdown`` writes the tables, ``write_results`` /
``read_results`` the results file any single reach can be rerun from
(``scripts/random_bench.py``; ``rrc bench --random-reaches``).
"""

from __future__ import annotations

import json
import math
import statistics
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from rrc.bench.random_reaches import (
    DEFAULT_SEED,
    SIGMA_GUARD,
    RandomReach,
    canonical,
    check_home,
    check_seed,
    generate,
    kinds_of,
)
from rrc.common.errors import DataFileError, InvalidInput, RunInterrupted, UnknownName

#: Controller configurations: label -> (controller name, overrides).
CONFIGS: dict[str, tuple[str, dict[str, Any]]] = {
    "guarded": ("guarded", {}),
    "dls": ("dls", {}),
    "mink-0": ("mink", {"posture_cost": 0.0}),
    "mink-1e-3": ("mink", {"posture_cost": 1e-3}),
    "mink-1e-2": ("mink", {"posture_cost": 1e-2}),
    "pink": ("pink", {"posture_cost": 1e-3}),
    "pink-acc": ("pink", {"posture_cost": 1e-3, "acceleration_limit": True}),
    "servo": ("servo", {}),
}
#: The QP peers' configurations (velocity limits judged with the solver's tolerance).
QP_PEERS = ("mink", "pink")
ROBOTS = ("panda", "ur5", "planar2")
#: The gate's ``closest`` tolerance on |error - residual| [m].
RESIDUAL_TOLERANCE = 1e-3
#: MuJoCo-measured speed may pass the cap by this fraction (servo lag), as in the gate.
MEASURED_TOLERANCE = 0.05
#: The QP peers' velocity limit holds to the solver's primal tolerance on dq [rad]
#: (daqp's default ``primal_tol``, qpsolvers ``solvers/daqp_.py``).
QP_PRIMAL_TOLERANCE = 1e-6
#: Relative round-off allowed on a cap by a law that scales onto it exactly [-].
ROUND_OFF = 1e-12
#: Version of the results file's layout.
SCHEMA = 1

# One simulation, one controller per configuration and robot, per process.
_SIMULATIONS: dict[str, Any] = {}
_CONTROLLERS: dict[tuple[str, str, str, tuple], Any] = {}


def _simulation(robot: Any, dt: float) -> Any:
    from rrc.scenes.simulation import Simulation

    if (robot.name, dt) not in _SIMULATIONS:
        _SIMULATIONS[robot.name, dt] = Simulation(robot, control_dt=dt)
    return _SIMULATIONS[robot.name, dt]


def _controller(label: str, robot: Any, mask: str, extra: dict[str, Any]) -> Any:
    from rrc.control.factory import make_controller

    name, overrides = CONFIGS[label]
    key = (label, robot.name, mask, tuple(sorted(extra.items())))
    if key not in _CONTROLLERS:
        _CONTROLLERS[key] = make_controller(name, robot, mask, **{**overrides, **extra})
    return _CONTROLLERS[key]


def check_labels(labels: Sequence[str]) -> tuple[str, ...]:
    """``labels`` if every one is a key of ``CONFIGS`` (and there is one), else ``InvalidInput``."""
    if not labels:
        raise InvalidInput("--controllers", f"needs at least one of: {', '.join(CONFIGS)}")
    for label in labels:
        if label not in CONFIGS:
            raise UnknownName("--controllers", label, CONFIGS)
    return tuple(dict.fromkeys(labels))


def applicable(label: str, robot_name: str) -> bool:
    """False for rows that would not measure the peer: servo on an arm of under 6 joints.

    MoveIt Servo's singularity test reads the sixth singular value of the 6-row
    Jacobian, which a 2-joint arm does not have (``ServoController.full_jacobian``).
    """
    if CONFIGS[label][0] != "servo":
        return True
    from rrc.models import load_robot

    robot = load_robot(robot_name)
    return robot.nq >= 6 and not robot.planar


def run_one(reach: RandomReach, label: str, *, stall: bool = True, duration: float | None = None,
            extra: dict[str, Any] | None = None) -> dict[str, Any]:
    """Run one reach with one configuration; its record (see the module docstring).

    Args:
        reach: The reach.
        label: A key of ``CONFIGS``.
        stall: False turns the stall detector off (a confirmation re-run).
        duration: Another timeout [s] (a confirmation re-run), default the reach's.
        extra: Further controller overrides (a confirmation re-run, e.g. ``null_gain=0``).
    """
    from rrc.law.task import Target
    from rrc.loop.closed_loop import ReachSettings, run_reach
    from rrc.loop.metrics import accel_ratios, speed_ratios, summarize
    from rrc.models import load_robot

    robot = load_robot(reach.robot)
    controller = _controller(label, robot, reach.mask, extra or {})
    simulation = _simulation(robot, controller.params.dt)
    timeout = reach.duration if duration is None else duration
    settings = ReachSettings(duration=timeout) if stall else \
        ReachSettings(duration=timeout, stall_time=timeout + 1.0)
    target = Target.from_rpy(np.array(reach.target),
                             None if reach.rpy is None else np.array(reach.rpy))
    start = np.array(reach.start)
    run = run_reach(controller, target, start, settings, simulation)
    if run.end_reason == "interrupted":
        raise KeyboardInterrupt
    summary = summarize(run)
    trace, caps, contacts = run.trace, run.velocity_caps, run.arm_contacts
    ratios = speed_ratios(trace.qdot, caps)
    excess = float(np.max(np.abs(trace.qdot) - caps))
    # QP peers: the solver's primal tolerance; the others: float round-off of one scale.
    tolerance = QP_PRIMAL_TOLERANCE / run.dt if CONFIGS[label][0] in QP_PEERS \
        else ROUND_OFF * float(caps.max())
    refused = CONFIGS[label][0] == "servo" and applicable(label, reach.robot) \
        and controller.refuses(start) and not run.reached
    outcome = "refused" if refused else _outcome(reach, run)
    return {
        "id": reach.id, "robot": reach.robot, "kind": reach.kind, "mask": reach.mask,
        "controller": label, "expect": reach.expect, "outcome": outcome,
        "success": outcome in ("reached", "closest"),
        "end_reason": run.end_reason, "steps": run.steps,
        "time_to_reach_s": run.time_to_reach_s,
        "final_position_error_m": summary["final_position_error_m"],
        "final_orientation_error_rad": summary["final_orientation_error_rad"],
        "residual_m": reach.residual,
        "arm_contact_steps": contacts.steps, "first_arm_contact_step": contacts.first_step,
        "arm_contact_pairs": [list(pair) for pair in contacts.pairs],
        "start_collision_free": not contacts.at_start,
        "peak_commanded_speed_ratio": float(ratios.max()),
        "peak_cap_excess_rad_s": excess,
        "cap_tolerance_rad_s": tolerance,
        "over_cap": bool(excess > tolerance),
        "peak_accel_ratio": float(accel_ratios(trace.qdot, run.acceleration_caps,
                                               run.dt).max()),
        "peak_measured_speed_ratio": summary["peak_measured_speed_ratio"],
        "measured_over": bool(summary["peak_measured_speed_ratio"] > 1 + MEASURED_TOLERANCE),
        "start_condition": float(trace.condition[0]),
        "mujoco_warnings": list(run.mujoco_warnings),
        "features": _features(reach, run, robot),
        "wall_time_s": run.wall_time_s,
    }


def _outcome(reach: RandomReach, run: Any) -> str:
    from rrc.suite.gate import CLOSEST_END_REASONS

    if reach.expect == "reach":
        return "reached" if run.reached else "failed"
    window = max(1, round(run.settings.stall_time / run.dt))
    tail = run.trace.position_error[-window:]
    converged = run.end_reason in CLOSEST_END_REASONS and \
        bool(np.all(np.abs(tail - reach.residual) <= RESIDUAL_TOLERANCE))
    return "closest" if converged else "failed"


def _features(reach: RandomReach, run: Any, robot: Any) -> dict[str, Any]:
    """What a failure's trace shows (for ``classify``), from the last 0.5 s and the whole run."""
    from rrc.law.guards import GUARD_NAMES

    trace, dt = run.trace, run.dt
    caps = run.velocity_caps
    tail = max(1, round(0.5 / dt))
    q_tail = trace.q[-tail:]
    margin = np.minimum(q_tail - robot.lower, robot.upper - q_tail).min(axis=0)
    pinned = int(np.argmin(margin))
    speed_tail = np.abs(trace.qdot[-tail:]) / caps
    signs = np.sign(trace.qdot[-tail:])
    moving = np.abs(trace.qdot[-tail:]) > 1e-3 * caps
    reversals = ((signs[1:] * signs[:-1] < 0) & moving[1:] & moving[:-1]).sum(axis=0)
    error = trace.position_error
    best = int(np.argmin(error))
    null = np.linalg.norm(trace.qdot_null[-tail:], axis=1)
    task = np.linalg.norm(trace.qdot[-tail:] - trace.qdot_null[-tail:], axis=1)
    binding = {name: int((trace.binding == i).sum()) for i, name in enumerate(GUARD_NAMES)}
    binding_tail = {name: int((trace.binding[-tail:] == i).sum())
                    for i, name in enumerate(GUARD_NAMES)}
    window = max(1, round(1.0 / dt))
    progress = float(error[-window] - error[-1]) if error.shape[0] > window else None
    return {
        "min_position_error_m": float(error[best]), "min_error_time_s": best * dt,
        "error_rise_m": float(error[-1] - error[best]),
        "progress_last_1s_m": progress,
        "final_sigma_min": float(trace.sigma[-1, -1]),
        "min_limit_margin_tail_rad": float(margin[pinned]),
        "pinned_joint": robot.joint_names[pinned],
        "tail_peak_speed_ratio": float(speed_tail.max()),
        "tail_reversals_max": int(reversals.max()),
        "tail_null_ratio": float(np.max(null / np.maximum(task, 1e-9))) if null.size else 0.0,
        "tail_null_speed": float(null.max()) if null.size else 0.0,
        "binding_steps": binding, "binding_steps_tail": binding_tail,
        "goal_sigma": reach.goal_sigma, "start_sigma": reach.start_sigma,
    }


# --- Running ------------------------------------------------------------------------------

def _in_pool(function: Callable[[Any], Any], work: list[Any], jobs: int,
             progress: Callable[[int, int], None] | None = None) -> list[Any]:
    """``function`` on every item, in ``jobs`` stoppable worker processes; results in order.

    Raises:
        RunInterrupted: Ctrl-C (no queued item starts, the running reaches end at once).
    """
    from rrc.suite.workers import run_each

    results: list[Any] = [None] * len(work)
    done = 0

    def finished(i: int, result: Any) -> None:
        nonlocal done
        if result is None:  # the pool was stopped before it started
            raise RunInterrupted(done, len(work))
        results[i] = result
        done += 1
        if progress:
            progress(done, len(work))

    try:
        run_each(function, work, jobs, finished)
    except RunInterrupted:
        raise
    except KeyboardInterrupt:
        raise RunInterrupted(done, len(work)) from None
    return results


def _generate_kind(arguments: tuple[str, str, int, int | None]) -> list[dict[str, Any]]:
    robot, kind, seed, per_kind = arguments
    return [r.as_json() for r in generate(robot, seed, kinds=[kind], per_kind=per_kind)]


def _keyed(progress: Callable[[int, int, str], None] | None, key: str
           ) -> Callable[[int, int], None] | None:
    """``progress`` as an (done, total) callback saying ``key``."""
    if progress is None:
        return None
    return lambda done, total: progress(done, total, key)


def make_tasks(robots: Sequence[str] = ROBOTS, seed: int = DEFAULT_SEED, jobs: int = 2,
               per_kind: int | None = None,
               progress: Callable[[int, int], None] | None = None) -> list[RandomReach]:
    """The benchmark's reaches for ``robots``: ``generate``'s, one kind per worker job."""
    check_seed(seed)
    robots = [canonical(robot) for robot in robots]
    work = [(robot, kind, seed, per_kind) for robot in robots
            for kind, _ in kinds_of(robot, "--robots")]
    for robot in robots:
        check_home(robot, "--robots")
    parts = _in_pool(_generate_kind, work, jobs, progress)
    return [RandomReach.from_json(item) for part in parts for item in part]


def _run_job(arguments: tuple[dict[str, Any], str, dict[str, Any]]) -> dict[str, Any]:
    reach, label, options = arguments
    return run_one(RandomReach.from_json(reach), label, **options)


def benchmark(tasks: Sequence[RandomReach], labels: Sequence[str] = tuple(CONFIGS),
              jobs: int = 2, progress: Callable[[int, int], None] | None = None
              ) -> list[dict[str, Any]]:
    """Every applicable (reach, configuration), in task then label order; their records."""
    labels = check_labels(labels)
    work = [(reach.as_json(), label, {}) for reach in tasks for label in labels
            if applicable(label, reach.robot)]
    return _in_pool(_run_job, work, jobs, progress)


# --- Failure classification ---------------------------------------------------------------

#: Causes, in the order ``classify`` tests them.
CAUSES = ("stall detector ended early", "chatter at the closest point", "contact",
          "posture fighting the task", "joint limit pinned", "rest on a singularity",
          "slow near singular goal", "other")
#: The confirming re-runs of a failed reach: name -> ``run_one`` options.
RERUNS: dict[str, Callable[[RandomReach], dict[str, Any]]] = {
    "no_stall": lambda reach: {"stall": False},
    "no_posture": lambda reach: {"extra": {"null_gain": 0.0}},
    "longer": lambda reach: {"duration": 2.5 * reach.duration},
}


def flags(record: dict[str, Any], confirmed: dict[str, bool]) -> list[str]:
    """Every cause of ``CAUSES`` whose signature a failed reach's trace and re-runs show.

    Args:
        record: The failed reach's record (``run_one``).
        confirmed: Which re-runs of ``RERUNS`` succeeded.
    """
    f = record["features"]
    found = []
    if record["end_reason"] == "stalled" and confirmed.get("no_stall"):
        found.append("stall detector ended early")
    if (record["expect"] == "closest" and f["tail_reversals_max"] >= 2
            and f["tail_peak_speed_ratio"] > 0.01):
        found.append("chatter at the closest point")
    if record["arm_contact_steps"] > 0:
        found.append("contact")
    if confirmed.get("no_posture") or (f["min_position_error_m"] < 5e-3
                                       and f["error_rise_m"] > 1e-3):
        found.append("posture fighting the task")
    if f["min_limit_margin_tail_rad"] < 0.02:
        found.append("joint limit pinned")
    if f["final_sigma_min"] < 1e-3 and f["tail_peak_speed_ratio"] < 0.01:
        found.append("rest on a singularity")
    if confirmed.get("longer") or (f["goal_sigma"] is not None and f["goal_sigma"] < SIGMA_GUARD
                                   and record["end_reason"] == "timeout"):
        found.append("slow near singular goal")
    return found


def classify(record: dict[str, Any], confirmed: dict[str, bool]) -> str:
    """The main cause of a failed reach: the first of ``CAUSES`` that ``flags`` finds.

    The order puts what a re-run confirmed first: the stall detector (the run
    succeeds without it), then chatter, contact, the posture term (succeeds with
    ``null_gain = 0``), a joint pinned at its limit in the last 0.5 s, rest on a
    singularity, a slow singular goal (succeeds in 2.5 x the time).
    """
    found = flags(record, confirmed)
    return next((cause for cause in CAUSES if cause in found), "other")


def classify_failures(tasks: Sequence[RandomReach], records: Sequence[dict[str, Any]],
                      label: str = "guarded", jobs: int = 2) -> list[dict[str, Any]]:
    """``label``'s failed reaches, each re-run the ``RERUNS`` ways, with causes and peers.

    Returns:
        One entry per failure, in task order: ``id``, ``cause``, ``flags``,
        ``confirmed`` (re-run name -> success), ``end_reason``,
        ``final_position_error_m``, ``arm_contact_steps``, ``arm_contact_pairs``,
        ``peers_succeeding`` (the other configurations that made it), ``features``.
    """
    by_id = {t.id: t for t in tasks}
    failed = [r for r in records if r["controller"] == label and r["outcome"] == "failed"]
    work = [(by_id[r["id"]].as_json(), label, options(by_id[r["id"]]))
            for r in failed for options in RERUNS.values()]
    reruns = _in_pool(_run_job, work, jobs)
    successes: dict[str, list[str]] = {}
    for r in records:
        if r["success"] and r["controller"] != label:
            successes.setdefault(r["id"], []).append(r["controller"])
    failures = []
    for k, record in enumerate(failed):
        results = reruns[k * len(RERUNS):(k + 1) * len(RERUNS)]
        confirmed = {name: result["success"] for name, result in zip(RERUNS, results,
                                                                     strict=True)}
        failures.append({
            "id": record["id"], "cause": classify(record, confirmed),
            "flags": flags(record, confirmed), "confirmed": confirmed,
            "end_reason": record["end_reason"],
            "final_position_error_m": record["final_position_error_m"],
            "arm_contact_steps": record["arm_contact_steps"],
            "arm_contact_pairs": record["arm_contact_pairs"],
            "peers_succeeding": successes.get(record["id"], []),
            "features": record["features"]})
    return failures


# --- Tables -------------------------------------------------------------------------------

def _pct(part: int, whole: int) -> str:
    return "–" if whole == 0 else f"{100.0 * part / whole:.1f} %"


def _median_p90(values: list[float]) -> tuple[float | None, float | None]:
    if not values:
        return None, None
    ordered = sorted(values)
    p90 = ordered[min(len(ordered) - 1, math.ceil(0.9 * len(ordered)) - 1)]
    return statistics.median(ordered), p90


def _singular(record: dict[str, Any]) -> bool:
    f = record["features"]
    return f["start_sigma"] < SIGMA_GUARD or (f["goal_sigma"] is not None
                                              and f["goal_sigma"] < SIGMA_GUARD)


def summary(records: Sequence[dict[str, Any]]) -> dict[str, dict[str, dict[str, Any]]]:
    """Per robot and configuration: the tables' figures.

    Times to reach are compared on the reaches both configurations reached:
    ``time_ratio_to_guarded`` is guarded's median time over this one's there (the
    issue's target: at most 1.05 against the best peer). ``clean_success`` counts
    the successes with no arm contact on the way (a QP peer can "reach" by pressing a
    link through the table or the arm's own links).
    """
    robots = list(dict.fromkeys(r["robot"] for r in records))
    labels = list(dict.fromkeys(r["controller"] for r in records))
    table: dict[str, dict[str, dict[str, Any]]] = {}
    for robot in robots:
        rows = [r for r in records if r["robot"] == robot]
        by = {label: {r["id"]: r for r in rows if r["controller"] == label} for label in labels}
        by = {label: values for label, values in by.items() if values}
        ids = list(dict.fromkeys(r["id"] for r in rows))
        guarded = by.get("guarded", {})
        table[robot] = {}
        for label, mine in by.items():
            counted = [r for r in mine.values() if r["outcome"] != "refused"]
            reach_rows = [r for r in counted if r["expect"] == "reach"]
            closest_rows = [r for r in counted if r["expect"] == "closest"]
            pose_rows = [r for r in counted if r["mask"] == "pose"]
            singular_rows = [r for r in counted if _singular(r)]
            median, p90 = _median_p90([r["time_to_reach_s"] for r in mine.values()
                                       if r["outcome"] == "reached"])
            both = [i for i in ids if mine.get(i, {}).get("outcome") == "reached"
                    and guarded.get(i, {}).get("outcome") == "reached"]
            g_median, _ = _median_p90([guarded[i]["time_to_reach_s"] for i in both])
            m_median, _ = _median_p90([mine[i]["time_to_reach_s"] for i in both])
            ends: dict[str, int] = {}
            for r in counted:
                ends[r["end_reason"]] = ends.get(r["end_reason"], 0) + 1
            free = [r for r in mine.values() if r["start_collision_free"]]
            table[robot][label] = {
                "reaches": len(mine), "counted": len(counted),
                "refused": len(mine) - len(counted),
                "success": sum(r["success"] for r in counted),
                "clean_success": sum(r["success"] and r["arm_contact_steps"] == 0
                                     for r in counted),
                "reach_success": sum(r["success"] for r in reach_rows),
                "reach_count": len(reach_rows),
                "closest_success": sum(r["success"] for r in closest_rows),
                "closest_count": len(closest_rows),
                "pose_success": sum(r["success"] for r in pose_rows),
                "pose_count": len(pose_rows),
                "singular_success": sum(r["success"] for r in singular_rows),
                "singular_count": len(singular_rows),
                "median_time_s": median, "p90_time_s": p90,
                "both_with_guarded": len(both),
                "time_ratio_to_guarded": g_median / m_median if both and m_median else None,
                "end_reasons": ends,
                "contact_reaches": sum(r["arm_contact_steps"] > 0 for r in mine.values()),
                "contact_steps": sum(r["arm_contact_steps"] for r in mine.values()),
                "peak_cap_excess_rad_s": max(r["peak_cap_excess_rad_s"] for r in mine.values()),
                "over_cap": sum(r["over_cap"] for r in mine.values()),
                "peak_accel_ratio": max(r["peak_accel_ratio"] for r in mine.values()),
                "accel_over": sum(r["peak_accel_ratio"] > 1 + 1e-9 for r in mine.values()),
                "peak_measured_speed_ratio": max(r["peak_measured_speed_ratio"]
                                                 for r in mine.values()),
                "measured_over": sum(r["measured_over"] for r in free),
                "measured_over_with_contact": sum(r["measured_over"]
                                                  and r["arm_contact_steps"] > 0 for r in free),
                "wall_time_s": sum(r["wall_time_s"] for r in mine.values()),
                "steps": sum(r["steps"] for r in mine.values()),
            }
    return table


def _num(value: float | None, digits: int = 2) -> str:
    return "–" if value is None else f"{value:.{digits}f}"


def _excess(value: float) -> str:
    return "≤ 0" if value <= 0.0 else f"{value:.2g}"


def markdown(records: Sequence[dict[str, Any]], labels: Sequence[str] | None = None) -> str:
    """The benchmark's two tables: success and time; contacts and bounds."""
    labels = list(CONFIGS) if labels is None else list(labels)
    table = summary(records)
    not_applicable = [(robot, label) for robot in table for label in labels
                      if label not in table[robot] and not applicable(label, robot)]
    success = [
        "| robot | controller | success | without arm contact | reachable | "
        "unreachable (closest) | pose | near-singular | refused by design | end reasons | "
        "median / p90 time to reach [s] | "
        "guarded's median time / this one's (reaches both made) |",
        "|---|---|---:|---:|---:|---:|---:|---:|---:|---|---:|---:|"]
    bounds = [
        "| robot | controller | reaches with arm contact (steps) | peak cap excess [rad/s] | "
        "over the cap | peak \\|q̈\\|/a_max (reaches over 1) | peak measured \\|q̇\\|/cap | "
        "measured > 1.05 cap (of those, with contact) |",
        "|---|---|---:|---:|---:|---:|---:|---:|"]
    # A robot file by the name its reach ids carry, not by its path.
    names = {record["robot"]: record["id"].rsplit("-", 2)[0] for record in records}
    for robot, rows in table.items():
        name = names.get(robot, robot)
        for label in labels:
            if (robot, label) in not_applicable:
                success.append(f"| {name} | {label} | n/a: fewer than 6 joints, MoveIt's "
                               f"6-row test is undefined | | | | | | | | | |")
                continue
            if label not in rows:
                continue
            r = rows[label]
            ends = ", ".join(f"{k} {v}" for k, v in sorted(r["end_reasons"].items()))
            ratio = "1" if label == "guarded" else _num(r["time_ratio_to_guarded"], 3)
            success.append(
                f"| {name} | {label} | {_pct(r['success'], r['counted'])} "
                f"({r['success']}/{r['counted']}) | {_pct(r['clean_success'], r['counted'])} | "
                f"{_pct(r['reach_success'], r['reach_count'])}"
                f" | {_pct(r['closest_success'], r['closest_count'])} | "
                f"{_pct(r['pose_success'], r['pose_count'])} | "
                f"{_pct(r['singular_success'], r['singular_count'])} | {r['refused']} | "
                f"{ends} | {_num(r['median_time_s'])} / {_num(r['p90_time_s'])} | "
                f"{ratio} ({r['both_with_guarded']}) |")
            bounds.append(
                f"| {name} | {label} | {r['contact_reaches']} ({r['contact_steps']}) | "
                f"{_excess(r['peak_cap_excess_rad_s'])} | {r['over_cap']} | "
                f"{r['peak_accel_ratio']:.3g} ({r['accel_over']}) | "
                f"{r['peak_measured_speed_ratio']:.3g} | "
                f"{r['measured_over']} ({r['measured_over_with_contact']}) |")
    return "\n".join(success) + "\n\n" + "\n".join(bounds) + "\n"


def causes_markdown(failures: Sequence[dict[str, Any]]) -> str:
    """Failures by main cause and robot, with their ids (a peer's success in bold)."""
    if not failures:
        return "No failures.\n"
    robots = list(dict.fromkeys(f["id"].split("-")[0] for f in failures))
    lines = ["| cause | " + " | ".join(robots) + " | reaches (in bold: a peer makes it) |",
             "|---|" + "---:|" * len(robots) + "---|"]
    for cause in CAUSES:
        mine = [f for f in failures if f["cause"] == cause]
        if not mine:
            continue
        counts = [sum(f["id"].startswith(robot + "-") for f in mine) for robot in robots]
        ids = ", ".join(f"**{f['id']}**" if f["peers_succeeding"] else f["id"] for f in mine)
        lines.append(f"| {cause} | " + " | ".join(str(c) for c in counts) + f" | {ids} |")
    return "\n".join(lines) + "\n"


# --- The results file ---------------------------------------------------------------------

#: Record fields the results file keeps (``features`` only for the classified failures).
KEPT = ("id", "controller", "outcome", "success", "end_reason", "steps", "time_to_reach_s",
        "final_position_error_m", "final_orientation_error_rad", "arm_contact_steps",
        "first_arm_contact_step", "arm_contact_pairs", "start_collision_free",
        "peak_commanded_speed_ratio", "peak_cap_excess_rad_s", "cap_tolerance_rad_s",
        "over_cap", "peak_accel_ratio", "peak_measured_speed_ratio", "measured_over",
        "start_condition", "mujoco_warnings", "wall_time_s")


def compact(record: dict[str, Any]) -> dict[str, Any]:
    """A record as the results file keeps it: ``KEPT``, floats to 6 significant digits."""
    def rounded(value: Any) -> Any:
        if isinstance(value, float) and math.isfinite(value) and value != 0.0:
            return float(f"{value:.6g}")
        return value

    return {key: rounded(record[key]) for key in KEPT}


def write_results(path: Path, results: dict[str, Any]) -> None:
    """Write the results file (atomically): one reach or record per line.

    The records are a table, ``{"fields": KEPT, "rows": [...]}`` (the keys once, not
    3,120 times); ``read_results`` gives them back as dicts. ``results`` holds
    ``seed``, ``machine``, ``configs``, ``reaches`` (``RandomReach``), ``records``
    (``run_one``'s, compacted here) and ``failures`` (label -> the
    ``classify_failures`` list), plus any further scalar fields (timings).
    """
    from rrc.common.files import write_text_atomic

    head = {key: value for key, value in results.items()
            if key not in ("reaches", "records", "failures")}
    reaches = [r.as_json() for r in results["reaches"]]
    records = [compact(r) for r in results["records"]]
    failures = results.get("failures", {})
    lines = ["{", f' "schema": {SCHEMA},']
    lines += [f" {json.dumps(key)}: {json.dumps(value, allow_nan=False)}," for key, value
              in head.items() if key != "schema"]
    lines.append(' "reaches": [')
    lines += [f"  {json.dumps(item, allow_nan=False)}," for item in reaches]
    if reaches:
        lines[-1] = lines[-1].rstrip(",")
    lines += [" ],", f' "records": {{"fields": {json.dumps(list(KEPT))}, "rows": [']
    lines += [f"  {json.dumps([record[key] for key in KEPT], allow_nan=False)},"
              for record in records]
    if records:
        lines[-1] = lines[-1].rstrip(",")
    lines.append(" ]},")
    lines.append(' "failures": {')
    for k, (label, items) in enumerate(failures.items()):
        lines.append(f"  {json.dumps(label)}: [")
        lines += [f"   {json.dumps(item, allow_nan=False)}," for item in items]
        if items:
            lines[-1] = lines[-1].rstrip(",")
        lines.append("  ]" + ("," if k < len(failures) - 1 else ""))
    lines += [" }", "}"]
    write_text_atomic(Path(path), "\n".join(lines) + "\n", "--out")


def read_results(path: str | Path) -> dict[str, Any]:
    """The results file ``write_results`` wrote, its reaches as ``RandomReach``.

    Raises:
        DataFileError: The file cannot be read or is not such a file (one line, naming it).
    """
    from rrc.common.toml_file import read_text

    name = str(path)
    try:
        data = json.loads(read_text(path))
    except json.JSONDecodeError as error:
        raise DataFileError(name, None, "file", f"is not JSON ({error.msg}, line "
                                                f"{error.lineno})") from None
    if not isinstance(data, dict) or data.get("schema") != SCHEMA \
            or not isinstance(data.get("reaches"), list):
        raise DataFileError(name, None, "schema", f"is not a random-reach results file of "
                                                  f"schema {SCHEMA} (scripts/random_bench.py "
                                                  f"--out writes one)")
    reaches = []
    for k, item in enumerate(data["reaches"]):
        try:
            reaches.append(RandomReach.from_json(item))
        except (TypeError, ValueError, KeyError) as error:
            raise DataFileError(name, f"reach #{k}", "reaches", f"is not a reach ({error})"
                                ) from None
    data["reaches"] = reaches
    table = data.get("records", {"fields": [], "rows": []})
    try:
        data["records"] = [dict(zip(table["fields"], row, strict=True))
                           for row in table["rows"]]
    except (TypeError, ValueError, KeyError):
        raise DataFileError(name, None, "records", "is not a table of fields and rows"
                            ) from None
    data.setdefault("failures", {})
    return data


def select(reaches: Sequence[RandomReach], ids: Sequence[str]) -> list[RandomReach]:
    """The reaches with these ids, in ``ids``' order.

    Raises:
        InvalidInput: An id that is not among ``reaches``.
    """
    by_id = {r.id: r for r in reaches}
    for reach_id in ids:
        if reach_id not in by_id:
            from rrc.bench.random_reaches import parse_id

            parse_id(reach_id)  # a malformed id says so
            raise InvalidInput("--only", f"no reach {reach_id!r} in the set")
    return [by_id[i] for i in dict.fromkeys(ids)]


def keep_others(stored: dict[str, Any], tasks: Sequence[RandomReach],
                records: Sequence[dict[str, Any]], labels: Sequence[str]
                ) -> tuple[list[dict[str, Any]], tuple[str, ...], dict[str, list]]:
    """``records`` of ``labels`` joined by ``stored``'s records of the other configurations.

    For rerunning one configuration against stored peers (``--keep``): the records
    of ``tasks`` in task then label order (``benchmark``'s; the labels in the stored
    file's order, new ones last), those labels, and the stored failure
    classifications of the labels kept (those of ``labels`` are stale). Every run is
    deterministic, so the result is the file a full run of those labels would give,
    timings aside.
    """
    rerun = set(labels)
    reaches = {task.id: task for task in tasks}
    # A stored record keeps ``KEPT`` only; the tables also read the reach's own fields.
    kept = [{**r, "robot": reach.robot, "kind": reach.kind, "mask": reach.mask,
             "expect": reach.expect, "residual_m": reach.residual,
             "features": {"start_sigma": reach.start_sigma, "goal_sigma": reach.goal_sigma}}
            for r in stored["records"] if r["controller"] not in rerun
            and (reach := reaches.get(r["id"])) is not None]
    by_key = {(r["id"], r["controller"]): r for r in [*kept, *records]}
    # The stored file's label order, the new labels after it.
    order = tuple(dict.fromkeys([*(r["controller"] for r in stored["records"]), *labels]))
    joined = [by_key[(task.id, label)] for task in tasks for label in order
              if (task.id, label) in by_key]
    failures = {label: items for label, items in stored.get("failures", {}).items()
                if label not in rerun}
    return joined, order, failures


def run_random_bench(jobs: int = 2, seed: int = DEFAULT_SEED, robots: Sequence[str] = ROBOTS,
                     labels: Sequence[str] = tuple(CONFIGS), per_kind: int | None = None,
                     progress: Callable[[int, int, str], None] | None = None
                     ) -> dict[str, Any]:
    """``rrc bench``'s random-reach section: generate, run every configuration, tabulate.

    ``progress(done, total, key)`` is called as the generation's jobs, then the
    runs, finish (``key`` says which of the two).

    Returns:
        ``seed``, ``reaches`` (the ``RandomReach`` list), ``records``, ``markdown``,
        ``generation_s`` and ``runs_s`` (wall times [s]).
    """
    labels = check_labels(labels)
    start = time.perf_counter()
    tasks = make_tasks(robots, seed, jobs, per_kind, progress=_keyed(progress, "generated"))
    generated = time.perf_counter()
    records = benchmark(tasks, labels, jobs, _keyed(progress, "reaches run"))
    done = time.perf_counter()
    return {"seed": seed, "reaches": tasks, "records": records,
            "markdown": markdown(records, labels),
            "generation_s": generated - start, "runs_s": done - generated}
