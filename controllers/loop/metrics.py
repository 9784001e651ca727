"""Scalar results of a reach, with stable names: what the JSON report holds.

The fields, documented in the README:

=============================== ===============================================
``robot``, ``controller``       names
``success``                     target reached and settled
``end_reason``                  ``reached``, ``stalled``, ``timeout`` or ``interrupted``
``stall_reason``                why it stalled: ``joint limit j (name)``, ``singularity``,
                                ``closest point``; null unless stalled
``steps``, ``sim_time_s``       control steps run and simulated time [s]
``wall_time_s``                 wall-clock time of the loop [s] (not deterministic)
``final_position_error_m``      TCP position error at the end [m]
``final_orientation_error_rad`` [rad], null when orientation is not controlled
``time_to_reach_s``             start of the settled window [s], null if not reached
``peak_commanded_speed_ratio``  max over steps and joints of |q_dot_i| / cap_i
``peak_measured_speed_ratio``   the same from MuJoCo's measured qvel
``peak_demanded_speed_ratio``   the same for the command before the guards
``peak_accel_ratio``            max |q_dot_k - q_dot_{k-1}| / (a_max_i dt), from rest
``min_sigma``                   smallest singular value seen
``max_condition``               largest condition number seen (saturated)
``guard_engaged_steps``         steps in which the singularity guard acted
``guard_steps``                 steps in which each guard acted, by guard name
``halted_steps``                steps commanded to (near) zero while a motion was demanded
``max_null_leak``               max |J q_dot_null|
``mujoco_warnings``             MuJoCo warnings raised in the run (``mjtWarning`` names)
``arm_contact_steps``           control steps that ended with an arm contact (table,
                                floor, obstacle, the arm itself)
``arm_contact_at_start``        the start state already had an arm contact
``first_arm_contact_s``         time of the first state in contact [s], null if none
``arm_contact_pairs``           body-name pairs seen in contact, sorted
``max_arm_penetration_m``       deepest penetration seen [m]
=============================== ===============================================
"""

from __future__ import annotations

from typing import Any

import numpy as np

from rrc.control.factory import non_default_params
from rrc.control.names import PRESETS
from rrc.law.guards import GUARD_NAMES
from rrc.loop.closed_loop import ReachRun
from rrc.loop.reach_time import progress

#: A step is "halted" when the command is below this while the demand is above HALT_DEMAND.
HALT_COMMAND = 1e-6  # [rad/s]
HALT_DEMAND = 1e-3  # [rad/s]


def speed_ratios(qdot: np.ndarray, caps: np.ndarray) -> np.ndarray:
    """|q_dot_i| / cap_i per step and joint."""
    return np.abs(qdot) / caps


def accel_ratios(qdot: np.ndarray, acceleration_caps: np.ndarray, dt: float) -> np.ndarray:
    """|q_dot_k - q_dot_{k-1}| / (a_max dt) per step and joint, starting from rest."""
    previous = np.vstack([np.zeros((1, qdot.shape[1])), qdot[:-1]])
    return np.abs(qdot - previous) / (acceleration_caps * dt)


def summarize(run: ReachRun) -> dict[str, Any]:
    """The JSON-ready scalar results of a reach (see the module docstring)."""
    trace = run.trace
    contacts = run.arm_contacts
    first_contact_s = 0.0 if contacts.at_start else (
        None if contacts.first_step is None else (contacts.first_step + 1) * run.dt)
    orientation = run.mask == "pose"
    acted = trace.scales < 1.0
    moving = progress(run)
    halted = ((np.max(np.abs(trace.qdot), axis=1) < HALT_COMMAND)
              & (np.max(np.abs(trace.qdot_demanded), axis=1) > HALT_DEMAND))
    return {
        "robot": run.robot,
        "controller": run.controller,
        "policy": run.params.policy if run.controller in PRESETS else None,
        "params": non_default_params(run.controller, run.params),
        "success": run.reached,
        "end_reason": run.end_reason,
        "stall_reason": run.stall_reason,
        "steps": run.steps,
        "sim_time_s": run.steps * run.dt,
        "wall_time_s": run.wall_time_s,
        "final_position_error_m": float(trace.position_error[-1]),
        "final_orientation_error_rad": float(trace.orientation_error[-1]) if orientation
        else None,
        "time_to_reach_s": run.time_to_reach_s,
        "closing_speed_m_s": moving.rate_m_s,
        "still_progressing": moving.still_progressing,
        "suggested_duration_s": moving.suggested_duration_s,
        "peak_commanded_speed_ratio": float(speed_ratios(trace.qdot, run.velocity_caps).max()),
        "peak_measured_speed_ratio": float(
            speed_ratios(trace.qdot_measured, run.velocity_caps).max()),
        "peak_demanded_speed_ratio": float(
            speed_ratios(trace.qdot_demanded, run.velocity_caps).max()),
        "peak_accel_ratio": float(accel_ratios(trace.qdot, run.acceleration_caps, run.dt).max()),
        "min_sigma": float(trace.sigma[:, -1].min()),
        "max_condition": float(trace.condition.max()),
        "guard_engaged_steps": int(acted[:, 0].sum()),
        "guard_steps": {name: int(acted[:, i].sum()) for i, name in enumerate(GUARD_NAMES)},
        "halted_steps": int(halted.sum()),
        "max_null_leak": float(trace.leak.max()),
        "mujoco_warnings": list(run.mujoco_warnings),
        "arm_contact_steps": contacts.steps,
        "arm_contact_at_start": contacts.at_start,
        "first_arm_contact_s": first_contact_s,
        "arm_contact_pairs": [list(pair) for pair in contacts.pairs],
        "max_arm_penetration_m": contacts.deepest,
        "target_position_m": run.target.position.tolist(),
        "final_tcp_position_m": trace.tcp_position[-1].tolist(),
        "start_q_rad": run.start.tolist(),
        "final_q_rad": trace.q[-1].tolist(),
    }
