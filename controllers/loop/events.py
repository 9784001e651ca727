"""Events of a reach, found in its trace: spikes, the guard engaging, singular crossings, halts.

Pure functions of the recorded arrays; the recorder (``controllers/recording/recording.py``)
logs them as a text log and as markers on the plots. Kinds:

================== ==================================================================
``spike``          a commanded |q_dot_i| exceeds its cap (unguarded controllers);
                   one event per episode of consecutive steps, at its peak
``spike_prevented`` a demanded |q_dot_i| exceeds its cap while the command stays
                   within every cap (the guards held it); one per episode, at its peak
``guard_engaged``  the singularity guard starts acting (its scale drops below 1)
``guard_released`` ... and stops
``sigma_below``    a singular value falls below the guard threshold ``sigma_guard``
                   (or starts below it)
``sigma_above``    ... and rises back above it
``halt``           the command is ~0 while a motion is demanded (``rrc.loop.metrics``)
``end``            how the run ended
================== ==================================================================
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from rrc.loop.closed_loop import ReachTrace, describe_mujoco_warnings
from rrc.loop.metrics import HALT_COMMAND, HALT_DEMAND

EVENT_KINDS = ("spike", "spike_prevented", "guard_engaged", "guard_released", "sigma_below",
               "sigma_above", "halt", "end")

#: A command counts as within its cap up to this relative excess (the guards clip to the cap).
CAP_TOLERANCE = 1e-9


class Event(NamedTuple):
    """One event, placed at a control step.

    Attributes:
        step: Control step index it is logged at.
        kind: One of ``EVENT_KINDS``.
        level: Text log level: ``"INFO"``, ``"WARN"`` or ``"ERROR"``.
        text: One line for the event log.
        value: Where its marker sits on its plot: the joint's speed / cap [1] at the
            peak for spikes (commanded) and prevented spikes (demanded), 0 for halts,
            the guard scale for guard events, ``sigma_guard`` for crossings.
    """

    step: int
    kind: str
    level: str
    text: str
    value: float


def episodes(flags: np.ndarray) -> list[tuple[int, int]]:
    """Runs of consecutive True values as ``(first, last)`` step indices, inclusive."""
    flags = np.asarray(flags, dtype=bool)
    edges = np.diff(np.concatenate(([False], flags, [False])).astype(np.int8))
    starts = np.flatnonzero(edges == 1)
    stops = np.flatnonzero(edges == -1) - 1
    return list(zip(starts.tolist(), stops.tolist(), strict=True))


def detect_events(trace: ReachTrace, velocity_caps: np.ndarray, sigma_guard: float,
                  joint_names: tuple[str, ...] | None = None, end_reason: str | None = None,
                  mujoco_warnings: tuple[str, ...] = ()) -> list[Event]:
    """Every event of a reach, sorted by step.

    Args:
        trace: The run's per-step arrays.
        velocity_caps: (n,) joint velocity caps [rad/s].
        sigma_guard: Singularity guard threshold (the singular values' units).
        joint_names: Names for the text; default ``q1``, ``q2``...
        end_reason: The run's end reason; when given an ``end`` event closes the log.
        mujoco_warnings: The MuJoCo warnings raised in the run (``ReachRun``): the
            ``end`` event then says so, at level ERROR.

    Returns:
        The events, sorted by step (ties keep the ``EVENT_KINDS`` order).
    """
    n = trace.qdot.shape[1]
    names = joint_names or tuple(f"q{i + 1}" for i in range(n))
    events = _spikes(trace, velocity_caps, names)
    events += _guard(trace)
    events += _sigma_crossings(trace.sigma, sigma_guard)
    events += _halts(trace)
    if end_reason is not None and trace.t.shape[0] > 0:
        last = trace.t.shape[0] - 1
        level = "INFO" if end_reason == "reached" else "WARN"
        text = (f"run ended: {end_reason} after {last + 1} steps ({(last + 1) * _dt(trace):.3f} "
                f"s), position error {trace.position_error[last] * 1e3:.3f} mm")
        if mujoco_warnings:
            level = "ERROR"
            text += f"; {describe_mujoco_warnings(mujoco_warnings)}"
        events.append(Event(last, "end", level, text, 0.0))
    order = {kind: i for i, kind in enumerate(EVENT_KINDS)}
    return sorted(events, key=lambda e: (e.step, order[e.kind]))


def _dt(trace: ReachTrace) -> float:
    return float(trace.t[1] - trace.t[0]) if trace.t.shape[0] > 1 else 0.0


def _spikes(trace: ReachTrace, caps: np.ndarray, names: tuple[str, ...]) -> list[Event]:
    commanded = np.abs(trace.qdot) / caps
    demanded = np.abs(trace.qdot_demanded) / caps
    over = row_max(commanded) > 1.0 + CAP_TOLERANCE
    prevented = (row_max(demanded) > 1.0 + CAP_TOLERANCE) & ~over
    events = []
    for first, last in episodes(over):
        step, joint = _peak(commanded, first, last)
        value = float(trace.qdot[step, joint])
        events.append(Event(step, "spike", "ERROR",
                            f"spike: {names[joint]} commanded {commanded[step, joint]:.4g}x "
                            f"its cap ({value:.4g} rad/s, cap {caps[joint]:.4g})"
                            f"{_span(first, last)}", float(commanded[step, joint])))
    for first, last in episodes(prevented):
        step, joint = _peak(demanded, first, last)
        value = float(trace.qdot_demanded[step, joint])
        events.append(Event(step, "spike_prevented", "WARN",
                            f"spike prevented: {names[joint]} demanded "
                            f"{demanded[step, joint]:.4g}x its cap, commanded "
                            f"{commanded[step, joint]:.3g}x ({value:.3g} -> "
                            f"{trace.qdot[step, joint]:.3g} rad/s){_span(first, last)}",
                            float(demanded[step, joint])))
    return events


def row_max(values: np.ndarray) -> np.ndarray:
    """The largest entry of each row of (N, n): n - 1 elementwise maxima, for a few columns.

    ``values.max(axis=1)`` reduces along the short axis ~10x slower (~50 us at 1879 x 2).
    """
    largest = values[:, 0].copy()
    for column in range(1, values.shape[1]):
        np.maximum(largest, values[:, column], out=largest)
    return largest


def _peak(ratios: np.ndarray, first: int, last: int) -> tuple[int, int]:
    """Step and joint of the largest ratio within steps ``first..last``."""
    window = ratios[first:last + 1]
    step, joint = np.unravel_index(int(np.argmax(window)), window.shape)
    return first + int(step), int(joint)


def _span(first: int, last: int) -> str:
    return f", step {first}" if first == last else f", steps {first}-{last}"


def _guard(trace: ReachTrace) -> list[Event]:
    scale = trace.scales[:, 0]
    steps = scale.shape[0]
    events = []
    for first, last in episodes(scale < 1.0):
        lowest = float(scale[first:last + 1].min())
        events.append(Event(first, "guard_engaged", "WARN",
                            f"singularity guard engaged at step {first}: scale "
                            f"{scale[first]:.3g}, sigma_min {trace.sigma[first, -1]:.3g}",
                            float(scale[first])))
        if last + 1 < steps:
            events.append(Event(last + 1, "guard_released", "INFO",
                                f"singularity guard released at step {last + 1} after "
                                f"{last - first + 1} steps (lowest scale {lowest:.3g}), sigma_min "
                                f"{trace.sigma[last + 1, -1]:.3g}", float(scale[last + 1])))
    return events


def _sigma_crossings(sigma: np.ndarray, sigma_guard: float) -> list[Event]:
    events = []
    steps = sigma.shape[0]
    for j in range(sigma.shape[1]):
        for first, last in episodes(sigma[:, j] < sigma_guard):
            when = "starts below" if first == 0 else "fell below"
            at = "" if first == 0 else f" at step {first}"
            events.append(Event(first, "sigma_below", "WARN",
                                f"sigma_{j + 1} {when} sigma_guard {sigma_guard:g}{at}: "
                                f"{sigma[first, j]:.3g}", sigma_guard))
            if last + 1 < steps:
                events.append(Event(last + 1, "sigma_above", "INFO",
                                    f"sigma_{j + 1} rose above sigma_guard {sigma_guard:g} at "
                                    f"step {last + 1}: {sigma[last + 1, j]:.3g} after "
                                    f"{last - first + 1} steps",
                                    sigma_guard))
    return events


def _halts(trace: ReachTrace) -> list[Event]:
    commanded = row_max(np.abs(trace.qdot))
    demanded = row_max(np.abs(trace.qdot_demanded))
    halted = (commanded < HALT_COMMAND) & (demanded > HALT_DEMAND)
    return [Event(first, "halt", "WARN",
                  f"halted: command below {HALT_COMMAND:g} rad/s while "
                  f"{demanded[first]:.3g} rad/s is demanded{_span(first, last)}", 0.0)
            for first, last in episodes(halted)]
