"""Every rule of the CI gate on doctored runs that break it (and only it), and its boundary.

A synthetic run (no simulation, no law: the gate alone is under test) passes every hard
bound; each test changes one thing in its trace and checks that exactly the rule it
breaks reports it, with its joint and worst step, and that the value at the bound passes.
Issue 11 point 15: gate claims off, the acceleration bound off, the measured-speed bound
reading commanded rates and hold drift never flagged all survived the previous tests.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from rrc.law.params import ControllerParams
from rrc.law.task import Target
from rrc.loop.closed_loop import ReachRun, ReachSettings, ReachTrace
from rrc.models import load_robot
from rrc.suite.baseline import REGRESSION_TOLERANCES, Tolerance, compare
from rrc.suite.gate import Bounds, check_bounds, no_plan, obstacle_contacts
from rrc.suite.task_file import ReachSpec

ROBOT = load_robot("planar2")
DT = 0.002
STEPS = 500
CAPS = np.array([2.0, 2.0])
ACCEL = np.array([10.0, 10.0])
STEP_LIMIT = ACCEL * DT  # the largest change of the command per step [rad/s]


def _trace(position_error: np.ndarray) -> ReachTrace:
    t = np.arange(STEPS) * DT
    # A smooth command well inside the caps and the acceleration bound, from rest.
    qdot = 0.5 * np.sin(np.pi * np.arange(STEPS) / STEPS)[:, None] * np.array([1.0, -0.5])
    q = ROBOT.home + np.cumsum(qdot, axis=0) * DT
    trace = ReachTrace.allocate(STEPS, 2, 2)
    return trace._replace(t=t, q=q, qdot=qdot, qdot_demanded=qdot.copy(),
                          qdot_measured=np.vstack([np.zeros((1, 2)), qdot[:-1]]),
                          sigma=np.tile([2.0, 0.5], (STEPS, 1)),
                          position_error=position_error, orientation_error=np.zeros(STEPS),
                          tcp_position=np.zeros((STEPS, 3)))


def _run(trace: ReachTrace, *, reached: bool = True, end_reason: str = "reached") -> ReachRun:
    settings = ReachSettings(duration=STEPS * DT)
    return ReachRun(controller="guarded", robot="planar2", mask="planar_xy",
                    target=Target([1.2, 0.9, 0.0]), start=ROBOT.home, settings=settings,
                    trace=trace, reached=reached, end_reason=end_reason,
                    time_to_reach_s=0.8 if reached else None, dt=DT, velocity_caps=CAPS,
                    acceleration_caps=ACCEL, wall_time_s=0.01, params=ControllerParams())


def _spec(expect: str = "reach", **kwargs) -> ReachSpec:
    settings = ReachSettings(duration=STEPS * DT,
                             settle_time=STEPS * DT if expect == "hold" else 0.1)
    fields = {"name": "r", "note": "", "expect": expect, "mask": "planar_xy",
              "target": None if expect == "hold" else (1.2, 0.9, 0.0), "rpy": None,
              "start": tuple(ROBOT.home), "start_label": "home", "settings": settings}
    return ReachSpec(**{**fields, **kwargs})


REACH = _run(_trace(np.linspace(0.5, 1e-4, STEPS)))
HOLD = _run(_trace(np.full(STEPS, 1e-5)))


def _doctored(run: ReachRun, **arrays) -> ReachRun:
    return dataclasses.replace(run, trace=run.trace._replace(**arrays))


def _bounds(violations) -> list[str]:
    return sorted(v.bound for v in violations)


def test_the_undoctored_runs_pass_every_rule():
    assert check_bounds(REACH, _spec(), ROBOT, Bounds()) == []
    assert check_bounds(HOLD, _spec("hold"), ROBOT, Bounds()) == []


# -- speed bounds ---------------------------------------------------------------------------


def _one_sample(array: np.ndarray, step: int, joint: int, value: float) -> np.ndarray:
    out = array.copy()
    out[step, joint] = value
    return out


def test_commanded_speed_over_its_cap_is_reported_with_joint_and_step():
    # A plateau at 1.01 cap reached within the acceleration bound: only the speed bound breaks.
    qdot = REACH.trace.qdot.copy()
    qdot[:, 1] = np.clip(np.arange(STEPS) * 0.9 * STEP_LIMIT[1], 0.0, 1.01 * CAPS[1])
    qdot[300:, 1] = 1.0 * CAPS[1]
    violations = check_bounds(_doctored(REACH, qdot=qdot), _spec(), ROBOT, Bounds())
    assert _bounds(violations) == ["commanded_speed"]
    (v,) = violations
    first = int(np.argmax(qdot[:, 1] > CAPS[1]))
    assert v.joint == "joint2" and v.value == pytest.approx(1.01) and v.limit == 1.0
    assert v.step == int(np.argmax(qdot[:, 1])) and f"first at step {first}," in v.message
    assert v.steps_over == int((qdot[:, 1] > CAPS[1]).sum())


def test_commanded_speed_exactly_at_its_cap_passes():
    qdot = REACH.trace.qdot.copy()
    qdot[:, 0] = np.clip(np.arange(STEPS) * 0.9 * STEP_LIMIT[0], 0.0, CAPS[0])
    assert check_bounds(_doctored(REACH, qdot=qdot), _spec(), ROBOT, Bounds()) == []


@pytest.mark.parametrize("over", [1.06, 2.0])
def test_measured_speed_over_cap_and_tolerance_is_reported(over):
    measured = _one_sample(REACH.trace.qdot_measured, 250, 0, over * CAPS[0])
    violations = check_bounds(_doctored(REACH, qdot_measured=measured), _spec(), ROBOT,
                              Bounds(measured_tolerance=0.05))
    assert _bounds(violations) == ["measured_speed"]
    assert violations[0].step == 250 and violations[0].joint == "joint1"
    assert violations[0].limit == pytest.approx(1.05)


def test_measured_speed_within_its_tolerance_passes():
    measured = _one_sample(REACH.trace.qdot_measured, 250, 0, 1.049 * CAPS[0])
    assert check_bounds(_doctored(REACH, qdot_measured=measured), _spec(), ROBOT,
                        Bounds(measured_tolerance=0.05)) == []


def test_the_measured_bound_reads_the_measured_rates_not_the_commanded():
    # Commanded over its cap, measured fine: a commanded-speed violation only (the measured
    # bound reading the commanded rates would report both).
    qdot = _one_sample(REACH.trace.qdot, 250, 0, 1.5 * CAPS[0])
    violations = check_bounds(_doctored(REACH, qdot=qdot), _spec(), ROBOT, Bounds())
    assert "measured_speed" not in _bounds(violations)
    assert "commanded_speed" in _bounds(violations)


# -- acceleration ---------------------------------------------------------------------------


def test_a_jump_beyond_the_acceleration_bound_within_the_caps_is_reported():
    qdot = REACH.trace.qdot.copy()
    qdot[200:, 1] += 1.5 * STEP_LIMIT[1]  # one jump, then the same smooth profile
    violations = check_bounds(_doctored(REACH, qdot=qdot), _spec(), ROBOT, Bounds())
    assert _bounds(violations) == ["acceleration"]
    (v,) = violations
    assert v.joint == "joint2" and v.step == 200 and v.steps_over == 1
    assert v.value == pytest.approx(abs(qdot[200, 1] - qdot[199, 1]) / STEP_LIMIT[1])
    assert v.value > 1.4


def test_the_acceleration_bound_counts_from_rest():
    qdot = REACH.trace.qdot.copy()
    qdot[0] = [1.2 * STEP_LIMIT[0], 0.0]  # the first command, from a standing start
    violations = check_bounds(_doctored(REACH, qdot=qdot), _spec(), ROBOT, Bounds())
    assert _bounds(violations) == ["acceleration"] and violations[0].step == 0


def test_a_change_just_within_the_acceleration_bound_passes():
    qdot = REACH.trace.qdot.copy()
    qdot[200:, 1] += 0.9 * STEP_LIMIT[1] - (qdot[200, 1] - qdot[199, 1])
    assert check_bounds(_doctored(REACH, qdot=qdot), _spec(), ROBOT, Bounds()) == []


# -- finiteness and the simulation --------------------------------------------------------


@pytest.mark.parametrize("array,joint", [("q", "joint2"), ("qdot_measured", "joint2"),
                                         ("sigma", None)])
def test_a_non_finite_value_is_reported_at_its_first_step(array, joint):
    values = getattr(REACH.trace, array).copy()
    values[40:45, 1] = np.nan
    violations = check_bounds(_doctored(REACH, **{array: values}), _spec(), ROBOT, Bounds())
    finite = [v for v in violations if v.bound == "finite"]
    assert len(finite) == 1 and finite[0].step == 40 and finite[0].joint == joint
    assert finite[0].steps_over == 5


def test_a_mujoco_warning_fails_the_reach():
    run = dataclasses.replace(REACH, mujoco_warnings=("mjWARN_BADCTRL",))
    violations = check_bounds(run, _spec(), ROBOT, Bounds())
    assert _bounds(violations) == ["simulation"]
    assert "mjWARN_BADCTRL" in violations[0].message


# -- expectations -------------------------------------------------------------------------


@pytest.mark.parametrize("end_reason", ["timeout", "stalled", "interrupted"])
def test_a_reach_that_did_not_reach_breaks_its_expectation(end_reason):
    run = dataclasses.replace(REACH, reached=False, end_reason=end_reason, time_to_reach_s=None)
    violations = check_bounds(run, _spec(), ROBOT, Bounds())
    assert _bounds(violations) == ["expectation"] and end_reason in violations[0].message


@pytest.mark.parametrize("array,tolerance", [("position_error", 1e-3),
                                             ("orientation_error", 0.01)])
def test_hold_drift_is_flagged_at_its_worst_step(array, tolerance):
    values = getattr(HOLD.trace, array).copy()
    values[120] = 1.5 * tolerance
    values[121] = 3.0 * tolerance
    violations = check_bounds(_doctored(HOLD, **{array: values}), _spec("hold"), ROBOT,
                              Bounds())
    assert _bounds(violations) == ["expectation"]
    (v,) = violations
    assert "drifted" in v.message and v.step == 121 and v.steps_over == 2
    assert v.value == pytest.approx(3.0 * tolerance) and v.limit == tolerance


def test_a_hold_exactly_at_its_tolerance_passes():
    values = HOLD.trace.position_error.copy()
    values[120] = 1e-3
    assert check_bounds(_doctored(HOLD, position_error=values), _spec("hold"), ROBOT,
                        Bounds()) == []


def test_a_hold_that_did_not_settle_breaks_its_expectation():
    run = dataclasses.replace(HOLD, reached=False, end_reason="timeout", time_to_reach_s=None)
    violations = check_bounds(run, _spec("hold"), ROBOT, Bounds())
    assert _bounds(violations) == ["expectation"] and "ended 'timeout'" in violations[0].message


def _closest_run(tail_error: float, end_reason: str = "stalled") -> ReachRun:
    error = np.linspace(1.5, tail_error, STEPS)
    error[-300:] = tail_error
    return dataclasses.replace(_run(_trace(error), reached=False, end_reason=end_reason),
                               time_to_reach_s=None)


def test_closest_within_its_residual_tolerance_passes():
    spec = _spec("closest", residual=1.04, residual_tolerance=1e-3)
    assert check_bounds(_closest_run(1.0405), spec, ROBOT, Bounds()) == []


def test_closest_away_from_its_residual_breaks_its_expectation():
    spec = _spec("closest", residual=1.04, residual_tolerance=1e-3)
    violations = check_bounds(_closest_run(1.0425), spec, ROBOT, Bounds())
    assert _bounds(violations) == ["expectation"] and "not within" in violations[0].message


@pytest.mark.parametrize("end_reason", ["reached", "interrupted"])
def test_closest_must_end_stalled_or_at_the_timeout(end_reason):
    spec = _spec("closest", residual=1.04, residual_tolerance=1e-3)
    violations = check_bounds(_closest_run(1.04, end_reason), spec, ROBOT, Bounds())
    assert _bounds(violations) == ["expectation"] and end_reason in violations[0].message


# -- claims ---------------------------------------------------------------------------------


def test_a_sigma_below_claim_is_checked_both_ways():
    sigma = REACH.trace.sigma.copy()
    sigma[77, 1] = 1e-7
    run = _doctored(REACH, sigma=sigma)
    assert check_bounds(run, _spec(sigma_below=1e-6), ROBOT, Bounds()) == []
    violations = check_bounds(run, _spec(sigma_below=1e-8), ROBOT, Bounds())
    assert _bounds(violations) == ["claim"] and violations[0].step == 77
    assert violations[0].value == pytest.approx(1e-7)


def test_a_limit_within_claim_is_checked_both_ways():
    q = REACH.trace.q.copy()
    q[300, 1] = ROBOT.upper[1] - 0.02
    run = _doctored(REACH, q=q)
    assert check_bounds(run, _spec(limit_within=0.03), ROBOT, Bounds()) == []
    violations = check_bounds(run, _spec(limit_within=0.01), ROBOT, Bounds())
    assert _bounds(violations) == ["claim"]
    assert violations[0].joint == "joint2" and violations[0].step == 300
    assert violations[0].value == pytest.approx(0.02)


# -- obstacles and plans -------------------------------------------------------------------


def test_obstacle_contacts_fail_and_none_pass():
    assert obstacle_contacts(_spec(), 0) == []
    (v,) = obstacle_contacts(_spec(), 3, [("link2", "obstacle/post/0")])
    assert v.bound == "obstacle_contacts" and v.steps_over == 3
    assert "link2 on obstacle/post/0" in v.message


def test_no_plan_is_an_expectation_violation():
    (v,) = no_plan(_spec(plan="prm"), "no_path", "roadmap\nexhausted")
    assert v.bound == "expectation" and "\n" not in v.message and "'prm'" in v.message


# -- regressions ------------------------------------------------------------------------------


@pytest.mark.parametrize("metric", sorted(REGRESSION_TOLERANCES))
def test_each_metric_regresses_just_past_its_tolerance(metric):
    tolerance = REGRESSION_TOLERANCES[metric]
    baseline = {metric: 2.0}
    allowed = tolerance.allowed(2.0)
    assert allowed == 2.0 + max(tolerance.absolute, tolerance.relative * 2.0)
    assert compare(baseline, {metric: allowed}) == []
    (regression,) = compare(baseline, {metric: math.nextafter(allowed, math.inf)})
    assert regression.metric == metric and regression.allowed == allowed
    (gone,) = compare(baseline, {metric: None})  # was a number, now none: no longer reached
    assert gone.value is None
    assert compare({metric: None}, {metric: 1e9}) == []  # not in the baseline: not compared


def test_tolerance_takes_the_larger_of_absolute_and_relative():
    t = Tolerance(0.05, 0.10, "s")
    assert t.allowed(0.1) == pytest.approx(0.15) and t.allowed(10.0) == pytest.approx(11.0)
    assert t.allowed(-10.0) == pytest.approx(-9.0)
    assert t.describe() == "+10% or +0.05 s, whichever is larger"
    assert Tolerance(0.02).describe() == "+0.02"


@pytest.mark.parametrize("field", ["measured_tolerance", "accel_slack"])
@pytest.mark.parametrize("value", [-1e-9, math.inf, math.nan])
def test_bounds_refuse_negative_or_non_finite_slack(field, value):
    from rrc.common.errors import InvalidInput

    with pytest.raises(InvalidInput, match=field):
        Bounds(**{field: value})


# -- the exact violations: every field and message (what the report, JUnit and CLI show) -----


def _only(run: ReachRun, spec: ReachSpec) -> tuple:
    (v,) = check_bounds(run, spec, ROBOT, Bounds())
    return tuple(v)


@pytest.mark.parametrize("label", ["q", "qdot", "qdot_measured", "position_error",
                                   "orientation_error", "sigma"])
def test_the_finite_violation_names_the_array_its_first_step_and_joint(label):
    values = getattr(REACH.trace, label).copy()
    per_joint = values.ndim == 2
    if per_joint:
        values[40, 1] = np.inf
        values[41:45, 0] = np.nan  # the first bad entry's joint is named, not a later one's
    else:
        values[40:45] = np.nan
    violations = [v for v in check_bounds(_doctored(REACH, **{label: values}), _spec(), ROBOT,
                                          Bounds()) if v.bound == "finite"]
    (v,) = violations
    joint = "joint2" if label.startswith("q") else None
    assert v[:3] == ("finite", joint, 40) and math.isnan(v.value) and v[4:6] == (None, 5)
    assert v.message == (f"{label} is NaN or inf from step 40"
                         + (f" ({joint})" if joint else "") + ", 5 steps")


def test_the_speed_and_acceleration_violations_word_for_word():
    qdot = _one_sample(REACH.trace.qdot, 250, 0, 1.5 * CAPS[0])
    commanded, accel = check_bounds(_doctored(REACH, qdot=qdot), _spec(), ROBOT, Bounds())
    assert tuple(commanded) == (
        "commanded_speed", "joint1", 250, 1.5, 1.0, 1,
        "commanded_speed: joint joint1 at step 250: ratio 1.5 > 1 (|value| 3 rad/s, cap 2 "
        "rad/s); first at step 250, 1 steps over")
    assert accel[:3] == ("acceleration", "joint1", 250) and accel.steps_over == 2
    assert accel.limit == 1.0 + Bounds().accel_slack
    jump = abs(qdot[250, 0] - qdot[249, 0])
    assert accel.value == pytest.approx(jump / STEP_LIMIT[0])
    assert accel.message == (
        f"acceleration: joint joint1 at step 250: ratio {jump / STEP_LIMIT[0]:.4g} > 1 "
        f"(|value| {jump / DT:.4g} rad/s^2, cap 10 rad/s^2); first at step 250, 2 steps over")
    measured = _one_sample(REACH.trace.qdot_measured, 250, 0, 1.06 * CAPS[0])
    assert _only(_doctored(REACH, qdot_measured=measured), _spec()) == (
        "measured_speed", "joint1", 250, pytest.approx(1.06), 1.05, 1,
        "measured_speed: joint joint1 at step 250: ratio 1.06 > 1.05 (|value| 2.12 rad/s, cap 2 "
        "rad/s); first at step 250, 1 steps over")


def test_the_simulation_and_reach_violations_word_for_word():
    assert _only(dataclasses.replace(REACH, mujoco_warnings=("mjWARN_BADCTRL",)), _spec()) == (
        "simulation", None, None, None, None, 0,
        "MuJoCo warned: mjWARN_BADCTRL (it zeroes a bad control or resets the state by itself: "
        "the run is not to be trusted)")
    error = REACH.trace.position_error.copy()
    error[-2:] = [0.004, 0.0025]
    orientation = REACH.trace.orientation_error.copy()
    orientation[-2:] = [0.5, 0.25]
    run = dataclasses.replace(_doctored(REACH, position_error=error,
                                        orientation_error=orientation),
                              reached=False, end_reason="timeout", time_to_reach_s=None)
    assert _only(run, _spec()) == (  # a position task: no orientation error to speak of
        "expectation", None, STEPS - 1, 0.0025, 1e-3, 1,
        "expectation reach: ended 'timeout' after 1.000 s, position error 2.500 mm")
    assert _only(dataclasses.replace(run, mask="pose"), _spec())[-1] == (
        "expectation reach: ended 'timeout' after 1.000 s, position error 2.500 mm, "
        "orientation error 0.2500 rad")


def test_the_hold_violations_word_for_word():
    error = HOLD.trace.position_error.copy()
    error[119] = 1e-3  # at the tolerance: not counted
    error[120:122] = [1.5e-3, 3e-3]
    assert _only(_doctored(HOLD, position_error=error), _spec("hold")) == (
        "expectation", None, 121, 3e-3, 1e-3, 2,
        "expectation hold: position drifted 0.003 m at step 121 (tolerance 0.001 m)")
    orientation = HOLD.trace.orientation_error.copy()
    orientation[120:122] = [0.015, 0.03]
    assert _only(_doctored(HOLD, orientation_error=orientation), _spec("hold")) == (
        "expectation", None, 121, 0.03, 0.01, 2,
        "expectation hold: orientation drifted 0.03 rad at step 121 (tolerance 0.01 rad)")
    both = check_bounds(_doctored(HOLD, position_error=error, orientation_error=orientation),
                        _spec("hold"), ROBOT, Bounds())
    assert [v.message.split(" drifted")[0] for v in both] == ["expectation hold: position",
                                                              "expectation hold: orientation"]
    error = HOLD.trace.position_error.copy()
    error[-1] = 4e-4
    run = dataclasses.replace(_doctored(HOLD, position_error=error), reached=False,
                              end_reason="timeout", time_to_reach_s=None)
    assert _only(run, _spec("hold")) == ("expectation", None, STEPS - 1, 4e-4, 1e-3, 1,
                                         "expectation hold: ended 'timeout'")


def test_the_closest_violations_word_for_word():
    spec = _spec("closest", residual=1.04, residual_tolerance=1e-3)
    run = _closest_run(1.04)
    error = run.trace.position_error.copy()
    error[STEPS - 200] = 1.04 + 1e-3  # at the tolerance: not counted
    error[STEPS - 100:STEPS - 98] = [1.0425, 1.043]
    assert _only(_doctored(run, position_error=error), spec) == (
        "expectation", None, STEPS - 99, 1.043, 1.04, 2,
        "expectation closest: position error 1.043000 m at step 401 is not within 0.001 m of "
        "the residual 1.040000 m over the last 250 steps")
    error[STEPS - 100:STEPS - 98] = 1.04
    error[STEPS - 300] = 2.0  # before the stall window (0.5 s = 250 steps): not checked
    assert check_bounds(_doctored(run, position_error=error), spec, ROBOT, Bounds()) == []
    assert _only(_closest_run(1.0405, "reached"), spec) == (
        "expectation", None, STEPS - 1, 1.0405, 1.04, 1,
        "expectation closest: ended 'reached' (expected one of stalled, timeout), position "
        "error 1040.500 mm")


def test_the_claim_violations_word_for_word_and_at_their_bound():
    sigma = np.tile([2.0, 0.5, 0.1], (STEPS, 1))  # three singular values: the last is read
    sigma[77, 2] = 1e-7
    run = _doctored(REACH, sigma=sigma)
    assert _only(run, _spec(sigma_below=1e-7)) == (  # not below: at the bound fails
        "claim", None, 77, 1e-7, 1e-7, 0,
        "claim sigma_below: smallest sigma 1e-07 (step 77) is not below 1e-07")
    assert check_bounds(run, _spec(sigma_below=1.1e-7), ROBOT, Bounds()) == []
    q = REACH.trace.q.copy()
    q[300, 1] = ROBOT.upper[1] - 0.02
    margin = float(ROBOT.upper[1] - q[300, 1])
    assert _only(_doctored(REACH, q=q), _spec(limit_within=margin)) == (
        "claim", "joint2", 300, margin, margin, 0,
        "claim limit_within: closest approach to a joint limit 0.0200 rad (joint2, step 300) "
        f"is not within {margin:g} rad")


def test_the_obstacle_and_plan_violations_word_for_word():
    assert tuple(obstacle_contacts(_spec(), 3, [("link2", "obstacle/post/0"),
                                                ("link1", "obstacle/wall")])[0]) == (
        "obstacle_contacts", None, None, 3.0, 0.0, 3,
        "obstacle_contacts: reach 'r': the arm touched the obstacles at 3 control steps "
        "(allowed 0); link2 on obstacle/post/0, link1 on obstacle/wall")
    assert obstacle_contacts(_spec(), 2)[0].message.endswith("(allowed 0)")
    assert tuple(no_plan(_spec(plan="prm"), "no_path", "roadmap\n  exhausted")[0]) == (
        "expectation", None, None, None, None, 1,
        "expectation reach: planner 'prm' found no path: no_path (roadmap exhausted)")


def test_the_regressions_word_for_word():
    assert [tuple(r) for r in compare({"time_to_reach_s": 2.0}, {"time_to_reach_s": 2.5})] == [
        ("time_to_reach_s", 2.0, 2.5, pytest.approx(2.2),
         "time_to_reach_s: baseline 2, now 2.5 (allowed up to 2.2: +10% or +0.05 s, whichever "
         "is larger)")]
    assert [tuple(r) for r in compare({"time_to_reach_s": 2.0}, {"time_to_reach_s": None})] == [
        ("time_to_reach_s", 2.0, None, None, "time_to_reach_s: baseline 2, now none")]
    # A metric absent from the baseline does not stop the comparison of the others.
    baseline = {"peak_commanded_speed_ratio": None, "time_to_reach_s": 1.0}
    assert [r.metric for r in compare(baseline, {"peak_commanded_speed_ratio": 9.0,
                                                 "time_to_reach_s": 2.0})] == ["time_to_reach_s"]


def test_violations_as_json_turn_nan_into_null():
    from rrc.suite.gate import Violation

    v = Violation("finite", "joint1", 3, math.nan, None, 2, "m")
    assert v.as_json() == {"bound": "finite", "joint": "joint1", "step": 3, "value": None,
                           "limit": None, "steps_over": 2, "message": "m"}
    assert Violation("x", None, None, 1.5, 1.0, 1, "m").as_json()["value"] == 1.5
    assert Violation("x", None, None, None, 1.0, 1, "m").as_json()["value"] is None
    assert Violation("x", None, None, math.inf, 1.0, 1, "m").as_json()["value"] is None


def test_a_baseline_is_read_and_written_back_sorted(tmp_path):
    import json

    from rrc.common.errors import InvalidInput
    from rrc.suite.baseline import BASELINE_SCHEMA, baseline_payload, read_baseline

    absent = tmp_path / "absent.json"
    assert read_baseline(absent, missing_ok=True) == {}  # being created (--update-baseline)
    with pytest.raises(InvalidInput) as caught:
        read_baseline(absent)  # a gate with no baseline would pass unchecked
    assert str(caught.value) == (f"--baseline: {absent}: no such file (a gate compares with an "
                                 "existing baseline; create one with --update-baseline)")
    metrics = {name: 0.5 for name in REGRESSION_TOLERANCES} | {"guard_engaged_steps": 5}
    entries = {"b/x": {"controller": "guarded", **metrics, "time_to_reach_s": 1.0},
               "a/y": {"controller": "pinv", **metrics, "time_to_reach_s": None}}
    payload = baseline_payload(entries)
    assert payload == {
        "schema": BASELINE_SCHEMA, "written_by": "rrc suite --update-baseline",
        "tolerances": {name: t.describe() for name, t in REGRESSION_TOLERANCES.items()},
        "reaches": {"a/y": entries["a/y"], "b/x": entries["b/x"]}}
    assert list(payload["reaches"]) == ["a/y", "b/x"]
    path = tmp_path / "b.json"
    path.write_text(json.dumps(payload))
    assert read_baseline(path) == payload["reaches"]
    for text in ("{", "[]", '{"schema": 2, "reaches": {}}', '{"schema": 1}',
                 '{"schema": 1, "reaches": []}'):
        path.write_text(text)
        with pytest.raises(InvalidInput, match=r"^--baseline .*b\.json: (syntax|schema): not"):
            read_baseline(path)


def test_every_metric_gone_is_a_regression_not_only_the_first():
    baseline = {"peak_commanded_speed_ratio": 0.5, "time_to_reach_s": 1.0}
    assert [r.metric for r in compare(baseline, {})] == ["peak_commanded_speed_ratio",
                                                         "time_to_reach_s"]


def test_closest_at_exactly_its_tolerance_passes_and_the_window_is_the_last_stall_time():
    # Binary-exact numbers: the gap equals the tolerance to the bit.
    spec = _spec("closest", residual=1.0, residual_tolerance=0.0625,
                 settings=ReachSettings(duration=STEPS * DT, stall_time=0.2))  # 100 steps
    error = np.full(STEPS, 1.0)
    error[STEPS - 50] = 1.0625
    run = _doctored(_closest_run(1.0), position_error=error)
    assert check_bounds(run, spec, ROBOT, Bounds()) == []
    error[STEPS - 40:STEPS - 38] = 1.125
    (v,) = check_bounds(_doctored(run, position_error=error), spec, ROBOT, Bounds())
    assert v.step == STEPS - 40 and v.steps_over == 2 and "last 100 steps" in v.message
    error = np.full(STEPS, 1.0)
    error[STEPS - 150] = 3.0  # before the window
    assert check_bounds(_doctored(run, position_error=error), spec, ROBOT, Bounds()) == []


@pytest.mark.parametrize("stall_time", [DT / 4, DT])  # rounds to 0 steps, then to 1
def test_a_stall_time_under_two_steps_checks_the_last_step_only(stall_time):
    # The window is at least one step, and one step is one step (not two).
    spec = _spec("closest", residual=1.0, residual_tolerance=0.0625,
                 settings=ReachSettings(duration=STEPS * DT, stall_time=stall_time))
    error = np.full(STEPS, 1.0)
    error[STEPS - 2] = 3.0  # the step before the window
    run = _doctored(_closest_run(1.0), position_error=error)
    assert check_bounds(run, spec, ROBOT, Bounds()) == []
    error[STEPS - 1] = 3.0
    (v,) = check_bounds(_doctored(run, position_error=error), spec, ROBOT, Bounds())
    assert v.step == STEPS - 1 and v.steps_over == 1 and "last 1 steps" in v.message


def test_one_contact_step_is_a_violation():
    (v,) = obstacle_contacts(_spec(), 1)
    assert v.steps_over == 1


def test_bounds_accept_zero_slack_and_refuse_with_a_message():
    from rrc.common.errors import InvalidInput

    assert Bounds(measured_tolerance=0.0, accel_slack=0.0).measured_tolerance == 0.0
    with pytest.raises(InvalidInput) as caught:
        Bounds(measured_tolerance=-1.0)
    assert str(caught.value) == "measured_tolerance: must be a finite number >= 0 (got -1.0)"


def test_a_file_that_is_not_a_baseline_is_named_with_what_it_needs(tmp_path):
    from rrc.common.errors import InvalidInput
    from rrc.suite.baseline import read_baseline

    path = tmp_path / "b.json"
    path.write_text("[]")
    with pytest.raises(InvalidInput) as caught:
        read_baseline(path)
    assert str(caught.value) == (f"--baseline {path}: schema: not a schema-1 baseline (needs "
                                 "'schema' and 'reaches')")


@pytest.mark.parametrize(("mask", "oriented"), [("planar_xy", False), ("position", False),
                                                ("pose", True)])
def test_a_failed_reach_names_its_orientation_error_only_for_an_oriented_task(mask, oriented):
    run = dataclasses.replace(REACH, mask=mask, reached=False, end_reason="timeout",
                              time_to_reach_s=None)
    violations = check_bounds(run, _spec(mask=mask), ROBOT, Bounds())
    assert _bounds(violations) == ["expectation"]
    assert ("orientation error" in violations[0].message) == oriented
