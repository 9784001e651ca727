"""The CI gate: hard bounds on every step of a reach.

Hard bounds (any violation fails the suite), at every step of every reach:

- commanded ``|q_dot_i| <= cap_i``;
- MuJoCo-measured ``|q_dot_i| <= cap_i (1 + measured_tolerance)`` (servo lag);
- commanded ``|q_dot_k - q_dot_{k-1}| / (a_max_i dt) <= 1 + accel_slack``
  (``metrics.accel_ratios``, from rest);
- every recorded joint value and error finite;
- no MuJoCo warning during the run (``simulation``: on a bad control or state MuJoCo
  zeroes the control or resets the state by itself, so the run is not to be trusted);
- the reach's expectation (``reach``, ``closest``, ``hold``) and its claims
  (``sigma_below``, ``limit_within``) met;
- in a file with ``obstacles``: no control step with an arm-obstacle contact
  (``obstacle_contacts``), and a ``plan`` found (else an ``expectation`` violation).

Regressions against a committed baseline are ``baseline.py``'s.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np

from rrc.common.errors import InvalidInput
from rrc.law.names import TASK_ROWS
from rrc.loop.closed_loop import ReachRun, describe_mujoco_warnings
from rrc.loop.metrics import accel_ratios, speed_ratios
from rrc.models import Robot
from rrc.suite.task_file import ReachSpec

#: What ``closest`` accepts as the end of an unreachable reach.
CLOSEST_END_REASONS = ("stalled", "timeout")


@dataclass(frozen=True)
class Bounds:
    """Slack allowed on the hard bounds.

    Attributes:
        measured_tolerance: Measured joint speed may exceed its cap by this fraction [-].
        accel_slack: Float slack on the acceleration ratio [-].
    """

    measured_tolerance: float = 0.05
    accel_slack: float = 1e-9

    def __post_init__(self) -> None:
        for name in ("measured_tolerance", "accel_slack"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0.0):
                raise InvalidInput(name, f"must be a finite number >= 0 (got {value!r})")


class Violation(NamedTuple):
    """One hard bound broken in one reach.

    Attributes:
        bound: ``commanded_speed``, ``measured_speed``, ``acceleration``, ``finite``,
            ``simulation``, ``expectation``, ``claim``, ``obstacle_contacts`` or ``error``
            (the reach could not run).
        joint: Joint name, or None when the bound is not per joint.
        step: The control step of the worst value (0-based), or None.
        value: The worst value (a ratio to the cap for speeds and accelerations).
        limit: What it had to stay within.
        steps_over: How many steps broke the bound.
        message: One line for people.
    """

    bound: str
    joint: str | None
    step: int | None
    value: float | None
    limit: float | None
    steps_over: int
    message: str

    def as_json(self) -> dict[str, Any]:
        """JSON-ready (NaN becomes null)."""
        value = self.value if self.value is None or math.isfinite(self.value) else None
        return {"bound": self.bound, "joint": self.joint, "step": self.step, "value": value,
                "limit": self.limit, "steps_over": self.steps_over, "message": self.message}


def check_bounds(run: ReachRun, spec: ReachSpec, robot: Robot, bounds: Bounds
                 ) -> list[Violation]:
    """Every hard bound ``run`` breaks (see the module docstring), worst step per bound."""
    trace = run.trace
    joint_names = robot.joint_names
    violations: list[Violation] = []
    arrays = {"q": trace.q, "qdot": trace.qdot, "qdot_measured": trace.qdot_measured,
              "position_error": trace.position_error,
              "orientation_error": trace.orientation_error, "sigma": trace.sigma}
    for label, array in arrays.items():
        bad = ~np.isfinite(array)
        if bad.any():
            step = int(np.argwhere(bad)[0][0])
            joint = (joint_names[int(np.argwhere(bad)[0][1])]
                     if label.startswith("q") and array.ndim == 2 else None)
            rows = int(bad.reshape(bad.shape[0], -1).any(axis=1).sum())
            violations.append(Violation(
                "finite", joint, step, math.nan, None, rows,
                f"{label} is NaN or inf from step {step}" + (f" ({joint})" if joint else "")
                + f", {rows} steps"))
    if run.mujoco_warnings:
        violations.append(Violation("simulation", None, None, None, None, 0,
                                    describe_mujoco_warnings(run.mujoco_warnings)))
    with np.errstate(invalid="ignore"):
        violations += _ratio_bound("commanded_speed", speed_ratios(trace.qdot, run.velocity_caps),
                                   1.0, trace.qdot, run.velocity_caps, "rad/s", joint_names)
        violations += _ratio_bound(
            "measured_speed", speed_ratios(trace.qdot_measured, run.velocity_caps),
            1.0 + bounds.measured_tolerance, trace.qdot_measured, run.velocity_caps, "rad/s",
            joint_names)
        accel = accel_ratios(trace.qdot, run.acceleration_caps, run.dt)
        previous = np.vstack([np.zeros((1, trace.qdot.shape[1])), trace.qdot[:-1]])
        violations += _ratio_bound("acceleration", accel, 1.0 + bounds.accel_slack,
                                   (trace.qdot - previous) / run.dt, run.acceleration_caps,
                                   "rad/s^2", joint_names)
    violations += _expectation(run, spec)
    violations += _claims(run, spec, robot)
    return violations


def _ratio_bound(bound: str, ratios: np.ndarray, limit: float, values: np.ndarray,
                 caps: np.ndarray, unit: str, joint_names: tuple[str, ...]) -> list[Violation]:
    over = ratios > limit
    if not over.any():
        return []
    step, joint = np.unravel_index(int(np.nanargmax(np.where(over, ratios, -np.inf))),
                                   ratios.shape)
    first = int(np.argwhere(over)[0][0])
    ratio = float(ratios[step, joint])
    steps_over = int(over.any(axis=1).sum())
    name = joint_names[joint]
    return [Violation(
        bound, name, int(step), ratio, limit, steps_over,
        f"{bound}: joint {name} at step {step}: ratio {ratio:.4g} > {limit:.4g} "
        f"(|value| {abs(float(values[step, joint])):.4g} {unit}, cap {float(caps[joint]):.4g} "
        f"{unit}); first at step {first}, {steps_over} steps over")]


def _expectation(run: ReachRun, spec: ReachSpec) -> list[Violation]:
    trace = run.trace
    settings = spec.settings
    final = float(trace.position_error[-1])
    if spec.expect == "reach":
        if run.reached:
            return []
        oriented = len(TASK_ROWS[run.mask]) > 3  # a position task has no orientation error
        return [Violation("expectation", None, run.steps - 1, final,
                          settings.position_tolerance, 1,
                          f"expectation reach: ended {run.end_reason!r} after "
                          f"{run.steps * run.dt:.3f} s, position error {final * 1e3:.3f} mm"
                          + (f", orientation error {float(trace.orientation_error[-1]):.4f} rad"
                             if oriented else ""))]
    if spec.expect == "hold":
        problems = []
        for label, error, tolerance, unit in (
                ("position", trace.position_error, settings.position_tolerance, "m"),
                ("orientation", trace.orientation_error, settings.orientation_tolerance, "rad")):
            step = int(np.argmax(error))
            if not error[step] <= tolerance:
                problems.append(Violation(
                    "expectation", None, step, float(error[step]), tolerance,
                    int((error > tolerance).sum()),
                    f"expectation hold: {label} drifted {float(error[step]):.3g} {unit} at step "
                    f"{step} (tolerance {tolerance:g} {unit})"))
        if not problems and not run.reached:
            problems.append(Violation("expectation", None, run.steps - 1, final,
                                      settings.position_tolerance, 1,
                                      f"expectation hold: ended {run.end_reason!r}"))
        return problems
    # closest: unreachable, converged to the closest point and stayed there.
    residual, tolerance = spec.residual, spec.residual_tolerance
    window = max(1, round(settings.stall_time / run.dt))
    tail = trace.position_error[-window:]
    gap = np.abs(tail - residual)
    if run.end_reason not in CLOSEST_END_REASONS:
        return [Violation("expectation", None, run.steps - 1, final, residual, 1,
                          f"expectation closest: ended {run.end_reason!r} (expected one of "
                          f"{', '.join(CLOSEST_END_REASONS)}), position error "
                          f"{final * 1e3:.3f} mm")]
    worst = int(np.argmax(gap))
    if gap[worst] <= tolerance:
        return []
    step = run.steps - tail.shape[0] + worst
    return [Violation("expectation", None, step, float(tail[worst]), residual,
                      int((gap > tolerance).sum()),
                      f"expectation closest: position error {float(tail[worst]):.6f} m at step "
                      f"{step} is not within {tolerance:g} m of the residual {residual:.6f} m "
                      f"over the last {window} steps")]


def _claims(run: ReachRun, spec: ReachSpec, robot: Robot) -> list[Violation]:
    trace = run.trace
    claims = []
    if spec.sigma_below is not None:
        smallest = trace.sigma[:, -1]
        step = int(np.argmin(smallest))
        if not smallest[step] < spec.sigma_below:
            claims.append(Violation("claim", None, step, float(smallest[step]), spec.sigma_below,
                                    0, f"claim sigma_below: smallest sigma "
                                       f"{float(smallest[step]):.3g} (step {step}) is not "
                                       f"below {spec.sigma_below:g}"))
    if spec.limit_within is not None:
        margin = np.minimum(trace.q - robot.lower, robot.upper - trace.q)
        step, joint = np.unravel_index(int(np.argmin(margin)), margin.shape)
        closest = float(margin[step, joint])
        if not closest < spec.limit_within:
            name = robot.joint_names[joint]
            claims.append(Violation("claim", name, int(step), closest, spec.limit_within, 0,
                                    f"claim limit_within: closest approach to a joint limit "
                                    f"{closest:.4f} rad ({name}, step {step}) is not within "
                                    f"{spec.limit_within:g} rad"))
    return claims


def obstacle_contacts(spec: ReachSpec, contact_steps: int,
                      pairs: Sequence[Sequence[str]] = ()) -> list[Violation]:
    """The ``obstacle_contacts`` bound: no control step with an arm-obstacle contact.

    Args:
        spec: The reach (of a file with obstacles).
        contact_steps: Control steps with at least one arm-obstacle contact.
        pairs: The (robot body, obstacle geom) pairs seen in contact.
    """
    if contact_steps <= 0:
        return []
    touched = ", ".join(f"{body} on {geom}" for body, geom in pairs)
    return [Violation("obstacle_contacts", None, None, float(contact_steps), 0.0,
                      contact_steps,
                      f"obstacle_contacts: reach {spec.name!r}: the arm touched the obstacles "
                      f"at {contact_steps} control steps (allowed 0)"
                      + (f"; {touched}" if touched else ""))]


def no_plan(spec: ReachSpec, reason: str | None, detail: str) -> list[Violation]:
    """The ``expectation`` violation of a reach whose planner found no path (nothing ran)."""
    return [Violation("expectation", None, None, None, None, 1,
                      f"expectation reach: planner {spec.plan!r} found no path: {reason} "
                      f"({' '.join(detail.split())})")]


