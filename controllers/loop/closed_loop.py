"""The closed loop: read q from MuJoCo, call the controller, apply the command, step.

Runs at the controller's fixed rate (``params.dt``, default 500 Hz). Per-step
signals go into preallocated arrays (a ``ReachTrace``); the run ends when the
target is reached and settled, when the arm has stalled short of it, or at the
timeout.

Stalled means no bounded motion reduces the error, and is decided from the
error, the joints and the law together, over the last ``stall_time``: the errors
improved by less than ``stall_progress``, every commanded joint speed stayed
below ``REST_FRACTION`` of its cap (at rest: slow progress while re-routing is
motion, not a stall), and the law's last step saw no first-order descent left
to the joints free to move: at rest speed along it they would not gain
``stall_progress`` in ``stall_time`` (``Solution.descent``, at the caps, below
``stall_progress / (REST_FRACTION stall_time)``; along thin directions it counts
only what the singularity guard lets through; a controller that does not
report it is judged on the first two). The run's ``stall_reason`` says which:
``joint limit j (name)`` when the error's gradient points into joints pinned
at their limits, ``closest point`` when no small motion along the Jacobian's
thin directions reduces it either (an unreachable target's closest point),
``singularity`` when one would (the arm rests on a singularity while the
target lies off it: a law that should have escaped).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import NamedTuple

import mujoco
import numpy as np

from rrc.common.errors import InvalidInput, NonFiniteInput
from rrc.control.controller import Controller, row_solver
from rrc.law.guards import GUARD_NAMES
from rrc.law.names import TASK_ROWS
from rrc.law.params import ControllerParams
from rrc.law.solution import (
    I_BINDING,
    I_BLOCKED_DESCENT,
    I_BLOCKER,
    I_COLLISION,
    I_CONDITION,
    I_DAMPING,
    I_DESCENT,
    I_LEAK,
    I_MANIPULABILITY,
    I_ORIENTATION_ERROR,
    I_POSITION_ERROR,
    I_SINGULARITY,
    NO_BINDING,
    RowLayout,
    row_layout,
)
from rrc.law.task import Target, task_error
from rrc.models import Kinematics, Robot
from rrc.scenes.contacts import NO_CONTACTS, ArmContacts, ContactCounter
from rrc.scenes.simulation import Simulation

#: Joints count as at rest below this fraction of their caps (the stall rule) [-].
REST_FRACTION = 0.01
#: Step along a thin singular direction the stall reason probes with [rad].
PROBE_STEP = 0.02

#: Longest reach timeout [s]: 300,000 control steps at 500 Hz, a trace of ~300 MB for
#: a 7-joint pose task (its buffers are allocated for the whole timeout up front).
MAX_DURATION = 600.0


@dataclass(frozen=True)
class ReachSettings:
    """When a reach ends.

    Attributes:
        duration: Timeout [s], at most ``MAX_DURATION``.
        position_tolerance: Reached when the position error is below it [m].
        orientation_tolerance: ... and the orientation error below it [rad].
        settle_time: ... continuously for this long [s].
        stall_time: The arm counts as stalled when, outside the tolerance, the
            errors have improved by less than ``stall_progress`` over this long [s],
            the joints stayed at rest and the law saw no descent left (the module
            docstring).
        stall_progress: Position progress below which the arm is stalled [m]; the
            orientation counterpart is ``10 * stall_progress`` [rad].
    """

    duration: float = 5.0
    position_tolerance: float = 1e-3
    orientation_tolerance: float = 0.01
    settle_time: float = 0.1
    stall_time: float = 0.5
    stall_progress: float = 1e-5

    def __post_init__(self) -> None:
        for name in ("duration", "position_tolerance", "orientation_tolerance",
                     "settle_time", "stall_time", "stall_progress"):
            value = getattr(self, name)
            if not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
                raise InvalidInput(name, f"must be a finite number > 0 (got {value!r})")
        if self.duration > MAX_DURATION:  # the trace is allocated for the whole timeout
            raise InvalidInput("duration", f"must be at most {MAX_DURATION:g} s (got "
                                           f"{self.duration!r}): the trace is allocated "
                                           f"for the whole timeout")


class ReachTrace(NamedTuple):
    """Per-step arrays of one reach, all of length ``steps`` (first axis).

    Attributes:
        t: Time at the start of each control step [s].
        q: Joint positions read from MuJoCo [rad].
        qdot: Commanded joint velocities [rad/s].
        qdot_demanded: Command before the guards [rad/s].
        qdot_measured: MuJoCo's joint velocities after the step [rad/s].
        qdot_null: Null-space part of the command [rad/s].
        leak: |J q_dot_null| (task units per second).
        sigma: Singular values of the masked Jacobian.
        manipulability: Product of the singular values.
        condition: Condition number (saturated).
        damping: Damping applied by the inverse policy.
        scales: Guard scales, columns in ``GUARD_NAMES`` order.
        binding: Index into ``GUARD_NAMES`` of the binding guard, -1 for none.
        position_error: TCP position error [m].
        orientation_error: TCP orientation error [rad].
        tcp_position: TCP position (Pinocchio at the measured q) [m].
    """

    t: np.ndarray
    q: np.ndarray
    qdot: np.ndarray
    qdot_demanded: np.ndarray
    qdot_measured: np.ndarray
    qdot_null: np.ndarray
    leak: np.ndarray
    sigma: np.ndarray
    manipulability: np.ndarray
    condition: np.ndarray
    damping: np.ndarray
    scales: np.ndarray
    binding: np.ndarray
    position_error: np.ndarray
    orientation_error: np.ndarray
    tcp_position: np.ndarray

    @staticmethod
    def allocate(steps: int, n: int, k: int) -> ReachTrace:
        """Zeroed arrays for ``steps`` steps, ``n`` joints, ``k`` singular values."""
        return ReachTrace(
            t=np.zeros(steps), q=np.zeros((steps, n)), qdot=np.zeros((steps, n)),
            qdot_demanded=np.zeros((steps, n)), qdot_measured=np.zeros((steps, n)),
            qdot_null=np.zeros((steps, n)), leak=np.zeros(steps), sigma=np.zeros((steps, k)),
            manipulability=np.zeros(steps), condition=np.zeros(steps), damping=np.zeros(steps),
            scales=np.ones((steps, len(GUARD_NAMES))), binding=np.full(steps, -1, np.int8),
            position_error=np.zeros(steps), orientation_error=np.zeros(steps),
            tcp_position=np.zeros((steps, 3)),
        )


@dataclass(frozen=True)
class ReachRun:
    """The outcome of one reach.

    Attributes:
        controller: The controller's name.
        robot: The robot's name.
        mask: Task mask name.
        target: The goal.
        start: Initial joint positions [rad].
        settings: End conditions used.
        trace: Per-step arrays.
        reached: True when the target was reached and settled.
        end_reason: ``"reached"``, ``"stalled"``, ``"timeout"`` or ``"interrupted"``
            (Ctrl-C: the trace holds the steps run until then). When the loop
            raises, the exception carries the steps run as ``error.reach_run``,
            with ``"failed"``.
        time_to_reach_s: Time the settled window began [s], or None.
        dt: Control period [s].
        velocity_caps: Caps the ratios are measured against [rad/s].
        acceleration_caps: [rad/s^2].
        wall_time_s: Wall-clock time of the loop [s] (not deterministic).
        params: The controller's law parameters (e.g. ``sigma_guard`` for plots).
        mujoco_warnings: The MuJoCo warnings raised during the run (``mjtWarning`` names,
            e.g. ``"mjWARN_BADCTRL"``); empty when the simulation stayed sound.
        arm_contacts: The arm's contacts with anything (table, floor, obstacles,
            itself) at the start and after each control step (``rrc.scenes.contacts``).
        stall_reason: Why a ``"stalled"`` run stalled (the module docstring), else None.
    """

    controller: str
    robot: str
    mask: str
    target: Target
    start: np.ndarray
    settings: ReachSettings
    trace: ReachTrace
    reached: bool
    end_reason: str
    time_to_reach_s: float | None
    dt: float
    velocity_caps: np.ndarray
    acceleration_caps: np.ndarray
    wall_time_s: float
    params: ControllerParams
    mujoco_warnings: tuple[str, ...] = ()
    arm_contacts: ArmContacts = NO_CONTACTS
    stall_reason: str | None = None

    @property
    def steps(self) -> int:
        """Number of control steps run."""
        return int(self.trace.t.shape[0])


def start_configuration(robot: Robot, start: np.ndarray | None, check_limits: bool = True
                        ) -> np.ndarray:
    """The configuration [rad] a reach starts from: ``start``, or the robot's home when None.

    Raises:
        InvalidInput: Not one finite number per joint, or (``check_limits``) outside the
            joints' limits (a start the joints cannot hold would snap back at the first step).
    """
    start = np.asarray(robot.home if start is None else start, dtype=float).reshape(-1)
    if start.shape != (robot.nq,):
        raise InvalidInput("start", f"needs {robot.nq} joint positions [rad] for {robot.name} "
                                    f"(got {start.size})")
    if not np.all(np.isfinite(start)):
        raise NonFiniteInput("start")
    if check_limits and (outside := robot.limits_violation(start)) is not None:
        raise InvalidInput("start", outside)
    return start


def run_reach(controller: Controller, target: Target, start: np.ndarray | None = None,
              settings: ReachSettings | None = None, simulation: Simulation | None = None,
              *, reset: bool = True) -> ReachRun:
    """Run one reach in MuJoCo, the controller in the loop.

    Args:
        controller: Any controller with ``solve(q, target, qdot_prev)``.
        target: TCP goal, world frame.
        start: Initial joint positions [rad]; default: the robot's home.
        settings: End conditions; default ``ReachSettings()``.
        simulation: A simulation to reuse (it is reset); default: a new one. It must
            simulate the controller's robot at the controller's ``dt``.
        reset: Reset the simulation to ``start`` at rest first (the default). False
            continues from the simulation's current state (positions, velocities,
            servo references) and takes its held velocity command as the previous
            command, so the acceleration cap holds across consecutive reaches
            (e.g. the waypoints of a plan); ``start`` must then be None and a
            ``simulation`` given.

    Returns:
        The run, with its trace.
    """
    robot = controller.robot
    settings = settings or ReachSettings()
    dt = controller.params.dt
    if simulation is not None and simulation.robot is not robot:  # one object per robot
        simulated, driven = simulation.robot.name, robot.name
        if simulated == driven:  # two robots of one name (robot files in two folders)
            simulated = f"{simulated} of {simulation.robot.robot_file or simulation.robot.source}"
            driven = f"{driven} of {robot.robot_file or robot.source}"
        raise InvalidInput("simulation", f"simulates {simulated}; the controller drives "
                                         f"{driven}")
    if simulation is not None and abs(simulation.control_dt - dt) > 1e-12:
        raise InvalidInput("simulation", f"steps {simulation.control_dt:g} s per control step; "
                                         f"the controller's dt is {dt:g} s")
    if not reset:
        if simulation is None:
            raise InvalidInput("reset", "False needs the simulation to continue from")
        if start is not None:
            raise InvalidInput("start", "must be None when reset is False (the simulation's "
                                        "state is the start)")
        start = simulation.q
    start = start_configuration(robot, start, check_limits=reset)
    if simulation is None:
        simulation = Simulation(robot, control_dt=dt)
    if reset:
        simulation.reset(start)
    qdot_prev = np.zeros(robot.nq) if reset else simulation.velocity_command
    simulation.set_target(target.position)
    warnings_before = simulation.warning_counts()
    touched_before = simulation.data.maxuse_con > 0  # a contact since the last reset

    max_steps = max(1, round(settings.duration / dt))
    settle_steps = max(1, round(settings.settle_time / dt))
    layout = row_layout(robot.nq, len(TASK_ROWS[controller.mask]))
    steps = _Steps.allocate(max_steps, dt, layout, start)
    done = [0]  # steps completed, kept up to date so an interrupt knows where it stopped

    def run(end_reason: str) -> ReachRun:
        trace = _trace(steps, layout, max(done[0], 1))
        wall_time_s = time.perf_counter() - wall_start  # the contacts' replay is not the loop
        count = trace.t.shape[0]
        reached = end_reason == "reached"
        return ReachRun(
            controller=controller.name, robot=robot.name, mask=controller.mask, target=target,
            start=start, settings=settings, trace=trace, reached=reached,
            end_reason=end_reason,
            time_to_reach_s=(count - settle_steps) * dt if reached else None,
            dt=dt, velocity_caps=controller.limits.velocity,
            acceleration_caps=controller.limits.acceleration,
            wall_time_s=wall_time_s, params=controller.params,
            mujoco_warnings=_new_warnings(warnings_before, simulation.warning_counts()),
            arm_contacts=_arm_contacts(simulation, steps.q, done[0], touched_before),
            stall_reason=stall_reason(controller, steps.q[count - 1], target,
                                      steps.rows[count - 1], layout)
            if end_reason == "stalled" else None,
        )

    wall_start = time.perf_counter()
    try:
        end_reason = _loop(controller, simulation, target, steps, layout, settings, done,
                           qdot_prev)
    except KeyboardInterrupt:  # keep what was run: the caller still writes its reports
        end_reason = "interrupted"
    except Exception as error:
        # The steps run until the failure travel with it, for whoever reports it
        # (a recording logs them before the error).
        error.reach_run = run("failed")
        raise
    return run(end_reason)


def _arm_contacts(simulation: Simulation, qs: np.ndarray, done: int, touched_before: bool
                  ) -> ArmContacts:
    """The run's arm contacts, found after the loop: it pays nothing for them.

    MuJoCo keeps the most contacts any collision pass found since the last reset
    (``MjData.maxuse_con``). When that stayed 0, no state of the run had a contact;
    else the positions are replayed through ``ContactCounter`` (~10-30 us a state):
    the start, then the state each step ended at (the next step's q, and the
    simulation's q after the last one).
    """
    if not touched_before and simulation.data.maxuse_con == 0:
        return NO_CONTACTS
    after = np.vstack([qs[1:done], simulation.q[None, :]]) if done else qs[:0]
    return ContactCounter(simulation).replay(qs[0], after)


def describe_mujoco_warnings(names: tuple[str, ...] | list[str]) -> str:
    """One line for people about a run's ``mujoco_warnings`` (the CLI, the gate, the events)."""
    return (f"MuJoCo warned: {', '.join(names)} (it zeroes a bad control or resets the state "
            f"by itself: the run is not to be trusted)")


def _new_warnings(before: np.ndarray, after: np.ndarray) -> tuple[str, ...]:
    """Names of the MuJoCo warnings whose counts grew between ``before`` and ``after``."""
    return tuple(mujoco.mjtWarning(i).name for i in np.flatnonzero(after > before))


class _Steps(NamedTuple):
    """What the loop fills per step: times [s], q [rad], measured q_dot [rad/s], packed rows."""

    t: np.ndarray
    q: np.ndarray
    qdot_measured: np.ndarray
    rows: np.ndarray

    @staticmethod
    def allocate(count: int, dt: float, layout: RowLayout, start: np.ndarray) -> _Steps:
        """Zeroed buffers for ``count`` steps, the first row "at start, no guard acting".

        The first step overwrites that row; a run stopped before it keeps it.
        """
        steps = _Steps(t=np.arange(count) * dt, q=np.zeros((count, layout.n)),
                       qdot_measured=np.zeros((count, layout.n)),
                       rows=np.zeros((count, layout.size)))
        steps.q[0] = start
        steps.rows[0, layout.info + I_SINGULARITY:layout.info + I_COLLISION + 1] = 1.0
        steps.rows[0, layout.info + I_BINDING] = NO_BINDING
        return steps


def _loop(controller: Controller, simulation: Simulation, target: Target, steps: _Steps,
          layout: RowLayout, settings: ReachSettings, done: list[int], qdot_prev: np.ndarray
          ) -> str:
    """Step until an end condition; return its name. ``done[0]`` counts finished steps.

    The controller's result is kept as it comes, one packed row per step
    (``controllers/law/solution.py``); ``_trace`` cuts the columns out afterwards.
    """
    dt = controller.params.dt
    max_steps = steps.t.shape[0]
    settle_steps = max(1, round(settings.settle_time / dt))
    stall_steps = max(1, round(settings.stall_time / dt))
    solve = row_solver(controller)
    rows, qs, measured = steps.rows, steps.q, steps.qdot_measured
    n = layout.n
    position_errors = rows[:, layout.info + I_POSITION_ERROR]  # column views
    orientation_errors = rows[:, layout.info + I_ORIENTATION_ERROR]
    position_tolerance = settings.position_tolerance
    orientation_tolerance = settings.orientation_tolerance
    descents = rows[:, layout.info + I_DESCENT]
    # Joints at rest speed along the descent would not gain stall_progress in stall_time.
    least_descent = settings.stall_progress / (REST_FRACTION * settings.stall_time)  # [m/s]
    rest = REST_FRACTION * controller.limits.velocity
    within = 0
    for i in range(max_steps):
        # Read the plant, solve, command, step, record.
        q = simulation.read_q(qs[i])
        row = solve(q, target, qdot_prev)
        qdot_prev = row[:n]
        simulation.set_velocity_command(qdot_prev)
        simulation.step()
        rows[i] = row
        simulation.read_qvel(measured[i])
        done[0] = i + 1

        # End conditions: settled inside tolerance, or stalled outside it (checked in
        # the order of their cost: the errors, the law's descent, then the joints).
        inside = (position_errors[i] <= position_tolerance
                  and orientation_errors[i] <= orientation_tolerance)
        within = within + 1 if inside else 0
        if within >= settle_steps:
            return "reached"
        if (not inside and i >= stall_steps
                and position_errors[i - stall_steps] - position_errors[i] < settings.stall_progress
                and orientation_errors[i - stall_steps] - orientation_errors[i]
                < 10 * settings.stall_progress
                and descents[i] < least_descent
                and (np.abs(rows[i - stall_steps:i + 1, :n]) < rest).all()):
            return "stalled"
    return "timeout"


def stall_reason(controller: Controller, q: np.ndarray, target: Target, row: np.ndarray,
                 layout: RowLayout) -> str:
    """Why the arm stalled at ``q`` [rad] (the module docstring), from the last packed row.

    ``joint limit j (name)`` when the error's gradient into joints pinned at their
    limits outweighs the rest; else the error is probed a small step
    (``PROBE_STEP``) both ways along each right singular vector whose singular
    value is below the guard threshold: ``singularity`` if one lowers it,
    ``closest point`` if none does.
    """
    info = layout.info
    robot = controller.robot
    blocker = int(row[info + I_BLOCKER])
    if blocker >= 0 and row[info + I_BLOCKED_DESCENT] > row[info + I_DESCENT]:
        return f"joint limit {blocker + 1} ({robot.joint_names[blocker]})"
    sigma = row[layout.sigma:layout.tcp]
    thin = np.flatnonzero(sigma < controller.params.sigma_guard)
    if thin.size:
        kinematics = Kinematics(robot)
        vt = row[layout.vt:layout.size].reshape(layout.k, layout.n)

        def error(at: np.ndarray) -> float:
            position, rotation = kinematics.tcp_pose(at)
            return float(np.sum(task_error(position, rotation, target)[:layout.m] ** 2))

        here = error(q)
        for i in thin:
            for sign in (1.0, -1.0):
                probe = np.clip(q + sign * PROBE_STEP * vt[i], robot.lower, robot.upper)
                if error(probe) < here * (1.0 - 1e-6):
                    return "singularity"
    return "closest point"


def _trace(steps: _Steps, layout: RowLayout, count: int) -> ReachTrace:
    """The first ``count`` steps as a ``ReachTrace``: the packed rows' columns, copied."""
    rows = steps.rows[:count]
    n, info = layout.n, layout.info

    def column(start: int, stop: int | None = None) -> np.ndarray:
        return rows[:, start].copy() if stop is None else rows[:, start:stop].copy()

    binding = rows[:, info + I_BINDING].astype(np.int8)
    binding[binding == NO_BINDING] = -1
    return ReachTrace(
        t=steps.t[:count].copy(), q=steps.q[:count].copy(), qdot=column(0, n),
        qdot_demanded=column(n, 2 * n), qdot_measured=steps.qdot_measured[:count].copy(),
        qdot_null=column(2 * n, info), leak=column(info + I_LEAK),
        sigma=column(layout.sigma, layout.tcp),
        manipulability=column(info + I_MANIPULABILITY), condition=column(info + I_CONDITION),
        damping=column(info + I_DAMPING),
        scales=column(info + I_SINGULARITY, info + I_COLLISION + 1), binding=binding,
        position_error=column(info + I_POSITION_ERROR),
        orientation_error=column(info + I_ORIENTATION_ERROR),
        tcp_position=column(layout.tcp, layout.u),
    )
