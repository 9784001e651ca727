"""Rerun recordings of a reach: every control step's signals, the 3D arm, the events.

Nothing is logged inside the control loop: the loop fills its ``ReachTrace``
arrays and, once the run is over, each signal goes out as one column block
(``send_columns``, the signals of one panel in one entity) on the ``step`` and
``sim_time`` timelines. Per file, rerun's cost is mostly per chunk (an entity's
row ids, timelines and footer entry), so the styles travel with the data where
they can and the blueprint's and setup's chunks are built once per process. The 3D frames
are recomputed from the recorded ``q`` every ``frame_every`` steps (at most
``MAX_FRAMES`` a run: ``frame_interval``)
(``reach_frames.py``; the arm's links: ``arm_geometry.py``);
events are found in the trace (``controllers/loop/events.py``); entity paths and the
viewer layout stored in the file are in ``blueprint.py``.

``record_reach`` is what ``rrc reach --rerun PATH`` runs: the file gets its
footer whatever happens (a failed run, Ctrl-C), since the stream is closed in
``finally``. A recording is written under a temporary name beside its path
(``.<name>.<random>.partial``, ``temporary_path``) and renamed onto the path when
closed (``close_recording``): a process killed mid-run (kill -9) leaves whatever
file was at the path untouched and no truncated file under that name, only the
temporary one.
"""

from __future__ import annotations

import functools
import hashlib
import math
import os
import subprocess
import sys
import tempfile
import threading
import weakref
from collections.abc import Mapping
from pathlib import Path
from typing import TextIO

import numpy as np
import pyarrow as pa
import rerun as rr
from rerun.chunk import Chunk

from rrc.common.errors import InvalidInput
from rrc.common.files import output_mode
from rrc.common.signals import deferred
from rrc.control.controller import Controller
from rrc.law.guards import GUARD_NAMES
from rrc.law.names import TASK_ROWS
from rrc.law.task import Target
from rrc.loop.closed_loop import ReachRun, ReachSettings, ReachTrace, run_reach
from rrc.loop.events import Event, detect_events, row_max
from rrc.models import Kinematics
from rrc.models.robot import Robot
from rrc.recording import blueprint as paths
from rrc.recording.arm_geometry import Primitives, arm_geometry, link_poses, rotation_matrices
from rrc.recording.batch_kinematics import BatchKinematics
from rrc.recording.reach_frames import compute_frames
from rrc.scenes.simulation import Simulation

APP_ID = "rrc"
#: 3D frames every this many control steps (50 Hz at the default 500 Hz) ...
FRAME_EVERY = 10
#: ... and at most this many frames a run (a longer run's are spread over it: 3D costs
#: ~1 us a step, a third of what a recording adds per step; 250 frames: 5 s at 50 Hz).
MAX_FRAMES = 250
#: Radius of the joint-origin markers (the null-space arrows start there) and of the TCP,
#: per metre of the arm's reach (``paths.arm_reach``): planar2 0.05 m and 0.06 m, wider than
#: its links (0.04 m), so neither hides inside a link.
JOINT_RADIUS_PER_REACH = 0.025
TCP_RADIUS_PER_REACH = 0.03

_LEVELS = {"INFO": rr.TextLogLevel.INFO, "WARN": rr.TextLogLevel.WARN,
           "ERROR": rr.TextLogLevel.ERROR}
# One colour per joint (tab10), shared by every per-joint series.
_PALETTE = np.array([[31, 119, 180], [255, 127, 14], [44, 160, 44], [214, 39, 40],
                     [148, 103, 189], [140, 86, 75], [227, 119, 194], [127, 127, 127],
                     [188, 189, 34], [23, 190, 207]], dtype=np.uint8)


def recording_id(controller: Controller, target: Target, start: np.ndarray | None,
                 settings: ReachSettings | None) -> str:
    """A deterministic, readable recording id from the run's parameters.

    ``<robot>_<controller>_<start>_<hash>`` (``start``: a named configuration, or
    ``custom``; ``hash``: 16 hex digits of the parameters' SHA-256). The same
    controller, parameters, target, start and settings give the same id, so
    re-recording a reach replaces it in the viewer instead of adding a copy; the
    viewer shows the id where it has not read the recording's name yet.
    """
    parts = [controller.name, controller.robot.name, controller.mask, repr(controller.params),
             repr(settings or ReachSettings())]
    arrays = [target.position, target.rotation, start, *controller.limits]
    digest = hashlib.sha256("|".join(parts).encode())
    for array in arrays:
        digest.update(b"-" if array is None else np.ascontiguousarray(array, float).tobytes())
    start_name = _start_name(controller.robot, start)
    start_name = start_name if start_name in controller.robot.named_configurations else "custom"
    return f"{controller.robot.name}_{controller.name}_{start_name}_{digest.hexdigest()[:16]}"


def _start_name(robot: Robot, start: np.ndarray | None) -> str:
    """``home``, the name of ``start`` among the robot's named configurations, or its q."""
    if start is None:
        return "home"
    return next((name for name, q in robot.named_configurations.items()
                 if np.shape(q) == np.shape(start) and np.array_equal(q, start)),
                "q = (" + ", ".join(f"{v:.3g}" for v in np.asarray(start, float)) + ")")


def application_id(robot: Robot) -> str:
    """The application id of ``robot``'s recordings: ``rrc_<robot>``.

    The viewer keeps one layout per application id, so the recordings of one arm
    share theirs (its eye) and those of another arm opened with them keep their own.
    """
    return f"{APP_ID}_{robot.name}"


def recording_name(controller: Controller, target: Target, start: np.ndarray | None,
                   title: str | None = None) -> str:
    """What the viewer shows for a recording: robot, controller, start and target.

    E.g. ``planar2 pinv: stretched -> (1, 1)``; a start that is none of the robot's
    named configurations is given by its joint positions [rad], a target with an
    orientation task by its position and ``+ orientation``. ``title`` (a suite's
    ``suite/reach``) comes first.
    """
    robot = controller.robot
    start_name = _start_name(robot, start)
    position = target.position[:2] if robot.planar else target.position
    goal = "(" + ", ".join(f"{v:.4g}" for v in position) + ")"
    if len(TASK_ROWS[controller.mask]) > 3:
        goal += " + orientation"
    name = f"{robot.name} {controller.name}: {start_name} -> {goal}"
    return name if title is None else f"{title}: {name}"


@functools.lru_cache(maxsize=16)
def _home_chain(robot: Robot) -> np.ndarray:
    """(n + 2, 3) the base, the joint origins and the TCP at home [m]."""
    kinematics = Kinematics(robot)
    poses = BatchKinematics(kinematics.model, kinematics.frame_id).poses(robot.home[None])
    return np.concatenate([np.zeros((1, 3)), poses.joint_positions[0], poses.frame_position])


@functools.lru_cache(maxsize=16)
def arm_eye(robot: Robot) -> paths.Eye:
    """The 3D eye of ``robot``'s recordings (``paths.eye_for_arm`` at its home)."""
    return paths.eye_for_arm(_home_chain(robot), robot.planar)


@functools.lru_cache(maxsize=16)
def _arm_size(robot: Robot) -> float:
    """The arm's reach bound [m] (``paths.arm_reach`` at home): sizes the 3D markers."""
    return paths.arm_reach(_home_chain(robot))


def open_recording(path: Path, recording_id_: str, eye: paths.Eye | None = None,
                   application_id: str = APP_ID, name: str | None = None,
                   orientation: bool = False) -> rr.RecordingStream:
    """A new recording stream writing to ``path`` (parents created), the blueprint stored.

    Args:
        path: The ``.rrd`` file to write.
        recording_id_: Its recording id (``recording_id``).
        eye: The 3D view's eye (``arm_eye``); default: rerun's.
        application_id: The viewer keeps one layout per application id: one per
            robot (``application_id``), so recordings of different arms opened
            together each keep their own eye.
        name: The recording's name, shown by the viewer instead of its id
            (``recording_name``).
        orientation: The task controls orientation (the layout's units say so).

    Returns:
        The stream; close it with ``close_recording``.

    Raises:
        InvalidInput: ``path`` cannot be written (field ``--rerun``).
    """
    temporary = temporary_path(path)  # before any stream exists (a dropped one warns)
    # No properties sent by rerun (its wall-clock start time): only the name, one chunk.
    stream = rr.RecordingStream(application_id, recording_id=recording_id_,
                                send_properties=False)
    stream.set_log_time_enabled(False)  # no wall-clock timeline: smaller, reproducible files
    stream.set_log_tick_enabled(False)
    try:
        _save_with_blueprint(stream, temporary, (eye, orientation), application_id)
    except RuntimeError as error:  # rerun's file errors
        del stream
        release_threads()
        temporary.unlink(missing_ok=True)
        raise InvalidInput("--rerun", f"cannot write {path}: {error}") from None
    _RENAMES[stream] = (temporary, path)
    if name is not None:
        stream.send_recording_name(name)
        # Also the event log's first row: the name shows without opening a side panel.
        stream.send_columns(paths.RUN_NAME, indexes=_indexes(np.zeros(1, np.int64),
                                                             _nanoseconds(np.zeros(1))),
                            columns=[_component_column(rr.TextLog, "text", [name]),
                                     _component_column(rr.TextLog, "level", ["INFO"])])
    return stream


#: A temporary recording's name ends so; ``.<name>.<random>.partial`` beside its path.
PARTIAL_SUFFIX = ".partial"
#: Open streams -> (their temporary file, the path it is renamed to when closed).
_RENAMES: weakref.WeakKeyDictionary[rr.RecordingStream, tuple[Path, Path]] = (
    weakref.WeakKeyDictionary())


def temporary_path(path: Path) -> Path:
    """A new empty temporary file beside ``path`` for its recording (folders created).

    Named ``.<name>.<random>.partial``: hidden, and saying what it is where a killed
    process leaves it behind.

    Raises:
        InvalidInput: ``path`` cannot be written there (field ``--rerun``).
    """
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        if path.is_dir():
            raise IsADirectoryError(f"{path} is a folder")
        fd, name = tempfile.mkstemp(prefix=f".{path.name}.", suffix=PARTIAL_SUFFIX,
                                    dir=path.parent)
        os.close(fd)
    except OSError as error:
        raise InvalidInput("--rerun", f"cannot write {path}: {error}") from None
    return Path(name)


def _save_with_blueprint(stream: rr.RecordingStream, path: Path,
                         layout: tuple[paths.Eye | None, bool], application_id: str) -> None:
    """``stream.save(path, default_blueprint=...)``, cheaper and without leaking threads.

    ``save`` builds the blueprint's archetypes anew for every file (~2 ms) and
    logs them through a new blueprint stream it never closes (its two threads
    outlive everything: 5 recordings, 10 threads, which ``release_threads``
    does not free). Here one blueprint stream per process, application id and eye
    (``_blueprint_source``) keeps the blueprint's chunks, built once: each file
    gets a fresh memory sink on it (rerun re-sends the store's info to a new
    sink), the chunks, and ``save`` stores them with the file as ``rr.save``
    does (rerun 0.41). With another rerun it falls back to ``save``. ``layout``
    is ``reach_blueprint``'s arguments.
    """
    try:
        with _BLUEPRINT_LOCK:  # one file at a time on the shared blueprint stream
            blueprint_stream, chunks = _blueprint_source(layout, application_id)
            storage = blueprint_stream.memory_recording().storage
            rr.send_chunks(chunks, recording=blueprint_stream)
            rr.bindings.save(path=str(path), default_blueprint=storage,
                             recording=stream.to_native(), write_footer=True)
    except (AttributeError, TypeError):  # rerun's internals moved: the public call
        stream.save(path, default_blueprint=paths.reach_blueprint(*layout))


_BLUEPRINT_LOCK = threading.Lock()


@functools.lru_cache(maxsize=16)
def _blueprint_source(layout: tuple[paths.Eye | None, bool], application_id: str
                      ) -> tuple[rr.RecordingStream, tuple[Chunk, ...]]:
    """The blueprint stream for ``layout`` and ``application_id`` and its chunks (built once).

    The stream lives as long as the process (two threads, once); files of the
    same robot share its blueprint store id, with identical contents.
    """
    chunks = _blueprint_chunks(layout)
    stream = rr.RecordingStream._from_native(rr.bindings.new_blueprint(
        application_id=application_id, make_default=False, make_thread_default=False,
        default_enabled=True))
    return stream, chunks


class _ChunkCapture:
    """Stands in for a blueprint stream: turns each ``log`` into a chunk, kept for reuse."""

    def __init__(self) -> None:
        self.chunks: list[Chunk] = []

    def log(self, entity_path: str, entity, static: bool = False) -> None:
        indexes = [] if static else [rr.TimeColumn("blueprint", sequence=[0])]
        self.chunks.append(Chunk.from_columns(entity_path, indexes, _row(entity)))


@functools.lru_cache(maxsize=16)
def _blueprint_chunks(layout: tuple[paths.Eye | None, bool]) -> tuple[Chunk, ...]:
    """The reach blueprint's chunks (``paths.reach_blueprint(*layout)``), built once."""
    capture = _ChunkCapture()
    paths.reach_blueprint(*layout).to_blueprint()._log_to_stream(capture)
    return tuple(capture.chunks)


def close_recording(stream: rr.RecordingStream) -> None:
    """Flush everything logged, write the footer and rename the file onto its path.

    The file appears under its path complete, with the mode a file there had (a new
    one: the umask's). Ctrl-C (SIGINT, SIGTERM) waits until it is done.

    Raises:
        InvalidInput: The rename failed (the path became a folder...): the message
            names the temporary file, which keeps the recording.
    """
    with deferred():
        stream.disconnect()
        temporary, path = _RENAMES.pop(stream, (None, None))
        if temporary is None:  # not opened by open_recording
            return
        try:
            os.chmod(temporary, output_mode(path))
            os.replace(temporary, path)
        except OSError as error:
            raise InvalidInput("--rerun", f"cannot write {path} ({error.strerror or error}); "
                                          f"the recording is in {temporary}") from None


def release_threads() -> None:
    """Free the threads of closed recordings that are no longer referenced.

    Each closed stream otherwise keeps two threads until the process exits
    (measured: 10 recordings, 20 threads); drop the stream, then call this.
    """
    cleanup = getattr(rr.bindings, "flush_and_cleanup_orphaned_recordings", None)
    if cleanup is not None:  # an internal rerun binding: skip it if it goes away
        cleanup()


def open_reach_recording(path: Path, controller: Controller, target: Target,
                         start: np.ndarray | None = None, settings: ReachSettings | None = None,
                         title: str | None = None) -> rr.RecordingStream:
    """``open_recording`` for a reach: its id, its robot's application id and eye, its name."""
    return open_recording(Path(path), recording_id(controller, target, start, settings),
                          arm_eye(controller.robot), application_id(controller.robot),
                          recording_name(controller, target, start, title),
                          len(TASK_ROWS[controller.mask]) > 3)


def record_reach(path: Path, controller: Controller, target: Target,
                 start: np.ndarray | None = None, settings: ReachSettings | None = None,
                 simulation: Simulation | None = None, frame_every: int = FRAME_EVERY,
                 title: str | None = None) -> ReachRun:
    """Run one reach (``run_reach``) and write its recording to ``path``.

    The recording is closed (footer written) also when the run or the logging
    fails or is interrupted; a failure is logged as an ERROR event first and
    then re-raised. Ctrl-C inside the loop ends the run as ``"interrupted"``
    (``run_reach``) and the steps run are recorded; so are the steps run before
    an exception in the loop (``error.reach_run``), the ERROR event at the last.

    Args:
        path: The ``.rrd`` file to write.
        controller: The controller to run.
        target: TCP goal, world frame.
        start: Initial joint positions [rad]; default: the robot's home.
        settings: End conditions.
        simulation: A simulation to reuse.
        frame_every: 3D frames every this many steps (more on long runs: ``frame_interval``).
        title: Comes first in the recording's name (``recording_name``), e.g. a
            suite's ``suite/reach``.

    Returns:
        The run, exactly as ``run_reach`` returns it.
    """
    stream, run = None, None
    try:
        with deferred():  # Ctrl-C waits: a file begun is a file closed whole
            stream = open_reach_recording(Path(path), controller, target, start, settings,
                                          title)
        log_setup(stream, controller, target)
        run = run_reach(controller, target, start, settings, simulation)
        log_reach(stream, run, controller, frame_every=frame_every)
        return run
    except BaseException as error:
        partial = getattr(error, "reach_run", None)  # the steps run before the loop failed
        if run is None and partial is not None:
            try:
                log_reach(stream, partial, controller, frame_every=frame_every)
            except Exception:  # noqa: BLE001 - the loop's error is the one to report
                pass
        if stream is not None:
            _log_failure(stream, error, run or partial)
        raise
    finally:
        if stream is not None:
            close_recording(stream)
            del stream
            release_threads()


def log_setup(stream: rr.RecordingStream, controller: Controller, target: Target) -> None:
    """Log what is known before the run: series names and colours, the world frame, the target.

    ``record_reach`` logs it before starting the loop, so a run that fails still
    leaves a recording that opens with its layout and target. The styles depend
    only on the robot and the mask: their chunks are built once per process
    (``_setup_chunks``) and sent with the target in one call. The target's label
    sits beside it, away from the base (over the TCP's ellipsoid it was unreadable).
    """
    robot = controller.robot
    k = min(len(TASK_ROWS[controller.mask]), robot.nq)
    position = np.asarray(target.position, dtype=float)
    outward = position.copy()
    outward[2] = 0.0  # horizontal, away from the base axis
    norm = float(np.linalg.norm(outward))
    outward = outward / norm if norm > 1e-9 else np.array([1.0, 0.0, 0.0])
    size = _arm_size(robot)
    label_at = position + 0.12 * size * outward
    target_chunk = Chunk.from_columns(paths.TARGET, [], [
        _component_column(rr.Points3D, "positions", np.reshape(position, (1, 3)), [1]),
        _component_column(rr.Points3D, "radii", np.array([0.02 * size], np.float32), [1]),
        _component_column(rr.Points3D, "colors", np.array([0x2CA02CFF], np.uint32), [1])])
    label_chunk = Chunk.from_columns(paths.TARGET_LABEL, [], [
        _component_column(rr.Points3D, "positions", np.reshape(label_at, (1, 3)), [1]),
        _component_column(rr.Points3D, "radii", np.array([0.004 * size], np.float32), [1]),
        _component_column(rr.Points3D, "colors", np.array([0x2CA02CFF], np.uint32), [1]),
        _component_column(rr.Points3D, "labels", ["target"], [1])])
    rr.send_chunks([*_setup_chunks(tuple(robot.joint_names), k,
                                   len(TASK_ROWS[controller.mask]) > 3, 0.25 * size),
                    target_chunk, label_chunk],
                   recording=stream)


#: Series colours that are neither a joint's (``_PALETTE``) nor a marker's.
_CAP_LINE = np.array([[235, 235, 235, 255]], np.uint8)
_DEMANDED_LINE = np.array([[240, 228, 66, 255]], np.uint8)
_DAMPING_LINE = np.array([[160, 160, 160, 255]], np.uint8)
#: The singular values: the smallest orange (thick), the others neither red nor orange.
_SIGMA_MIN = np.array([[255, 127, 14, 255]], np.uint8)
_SIGMA_OTHERS = np.array([[31, 119, 180, 255], [44, 160, 44, 255], [148, 103, 189, 255],
                          [140, 86, 75, 255], [227, 119, 194, 255], [23, 190, 207, 255]],
                         np.uint8)
_GUARD_COLORS = np.array([[148, 103, 189, 255], [44, 160, 44, 255], [31, 119, 180, 255],
                          [255, 187, 120, 255], [140, 86, 75, 255]], np.uint8)


@functools.lru_cache(maxsize=16)
def _setup_chunks(joint_names: tuple[str, ...], k: int, orientation: bool, axis_length: float
                  ) -> tuple[Chunk, ...]:
    """Static chunks: the per-step series' names, colours and widths; the world frame.

    The world frame (``paths.WORLD``): z up, with its axes ``axis_length`` [m] long.

    Series of the same joint share its colour: commanded thick, demanded thin and
    lighter, measured thin and darker; the cap lines are white. The singular values
    take the palette in order, the smallest one (the one that vanishes at a
    singularity) drawn thickest.
    """
    n = len(joint_names)
    joints = _colors(n)
    light, dark = _tint(joints, 0.55), _tint(joints, -0.35)
    sigma_names = [f"log10 sigma_{j + 1}" for j in range(k)] + ["log10 damping λ"]
    sigma_widths = [1.5] * (k - 1) + [3.0, 1.5]
    styles = {  # entity -> (names, widths, colours), in the columns' order (``step_series``)
        paths.SPEED_RATIO: ([f"{name} commanded" for name in joint_names]
                            + ["demanded (largest joint)", "cap (every joint)"],
                            [2.5] * n + [1.5, 1.5],
                            np.concatenate([joints, _DEMANDED_LINE, _CAP_LINE])),
        paths.QDOT: ([f"{name} {kind}" for kind in ("commanded", "demanded", "measured")
                      for name in joint_names],
                     [2.5] * n + [1.0] * (2 * n), np.concatenate([joints, light, dark])),
        paths.SIGMA: (sigma_names, sigma_widths, _sigma_colors(k)),
        paths.CONDITION: (["log10 condition number [1]", "log10 manipulability"], [2.0, 2.0],
                          _colors(2)),
        paths.GUARD_SCALES: (list(GUARD_NAMES), [2.5] * len(GUARD_NAMES), _GUARD_COLORS),
        paths.NULL_SPACE: ([f"{name} null [rad/s]" for name in joint_names]
                           + [f"leak |J qdot_null| [{'m/s; rad/s' if orientation else 'm/s'}]"],
                           [1.5] * n + [2.5], np.concatenate([joints, _CAP_LINE])),
        paths.TASK_ERROR: ((["position [m]", "orientation [rad]"] if orientation
                            else ["position [m]"]), [2.0, 2.0][:1 + orientation],
                           _colors(1 + orientation)),
    }
    chunks = [Chunk.from_columns(path, [], _series_lines(*style)) for path, style in styles.items()]
    # The world frame (z up) and its axes, one chunk.
    chunks.append(Chunk.from_columns(paths.WORLD, [], [
        *_row(rr.ViewCoordinates.RIGHT_HAND_Z_UP),
        _component_column(rr.TransformAxes3D, "axis_length",
                          np.array([axis_length], np.float32))]))
    return tuple(chunks)


def _sigma_colors(k: int) -> np.ndarray:
    """Colours of sigma_1 .. sigma_k (the last ``_SIGMA_MIN``), then of the damping (white)."""
    others = _SIGMA_OTHERS[np.arange(k - 1) % len(_SIGMA_OTHERS)]
    return np.concatenate([others, _SIGMA_MIN, _DAMPING_LINE])


def _tint(colors: np.ndarray, amount: float) -> np.ndarray:
    """``colors`` (k, 4) moved ``amount`` of the way to white (> 0) or to black (< 0)."""
    rgb = colors[:, :3].astype(float)
    rgb = rgb + amount * (255.0 - rgb) if amount > 0 else rgb * (1.0 + amount)
    out = colors.copy()
    out[:, :3] = np.clip(np.round(rgb), 0, 255).astype(np.uint8)
    return out


def _static_chunk(path: str, entity) -> Chunk:
    """``entity`` as one static row, what ``log(path, entity, static=True)`` sends."""
    return Chunk.from_columns(path, [], _row(entity))


def _row(entity) -> list[rr.ComponentColumn]:
    """An archetype (or component batches) as the columns of a single row."""
    batches = (entity.as_component_batches() if hasattr(entity, "as_component_batches")
               else list(entity))
    return [batch.partition([len(batch.as_arrow_array())]) for batch in batches]


def _series_lines(names: list[str], widths: list[float], colors: np.ndarray, rows: int = 1
                  ) -> rr.ComponentColumnList:
    """``SeriesLines`` columns: one name, width [px] and RGBA colour a series, on ``rows`` rows."""
    count = len(names)
    return rr.SeriesLines.columns(names=list(names) * rows, widths=list(widths) * rows,
                                  colors=np.tile(colors, (rows, 1))).partition([count] * rows)


def log_reach(stream: rr.RecordingStream, run: ReachRun, controller: Controller,
              frame_every: int = FRAME_EVERY) -> list[Event]:
    """Log a finished run: every per-step signal, the events and the 3D frames.

    One ``send_columns`` per panel's signals (``paths.step_series``); call ``log_setup``
    first for the names and styles.

    Args:
        stream: An open recording.
        run: The run.
        controller: The controller that ran it (for the joint names, the guard
            threshold, the limits and the kinematics).
        frame_every: 3D frames every this many steps (more on long runs:
            ``frame_interval``).

    Returns:
        The events logged.
    """
    trace = run.trace
    steps = np.arange(run.steps)
    nanoseconds = _nanoseconds(trace.t)
    indexes = _indexes(steps, nanoseconds)
    ends = _indexes(steps[[0, -1]], nanoseconds[[0, -1]])  # constant lines: first and last step
    caps = run.velocity_caps
    orientation = len(TASK_ROWS[run.mask]) > 3
    # One column block a panel's signals, one entity a panel (``paths.step_series``), without
    # the rows equal to both neighbours (``changing_rows``: the lines drawn are the same).
    for path, fields in paths.step_series(orientation).items():
        values = np.column_stack([_signal(trace, field, caps) for field in fields])
        keep = changing_rows(values)
        if keep.all():  # no copy of a signal that changes at every step
            _send_scalars(stream, path, indexes, values)
        else:
            _send_scalars(stream, path, _indexes(steps[keep], nanoseconds[keep]), values[keep])
    # The caps as lines: +cap_i then -cap_i on the first and last step, styled on both rows.
    stream.send_columns(paths.CAPS, indexes=ends, columns=[
        _scalar_column(np.tile(np.concatenate([caps, -caps]), (2, 1))),
        *_cap_styles(tuple(controller.robot.joint_names))])
    sigma_guard = controller.params.sigma_guard  # a line, styled on both rows
    stream.send_columns(paths.SIGMA_GUARD, indexes=ends, columns=[
        _scalar_column(np.full(2, np.log10(max(sigma_guard, paths.LOG_FLOOR)))),
        *_guard_line_styles(sigma_guard)])

    events = detect_events(trace, caps, controller.params.sigma_guard,
                           tuple(controller.robot.joint_names), run.end_reason,
                           run.mujoco_warnings)
    _log_events(stream, events, nanoseconds)
    _log_frames(stream, run, controller, frame_interval(run.steps, frame_every), nanoseconds)
    return events


def frame_interval(steps: int, frame_every: int = FRAME_EVERY) -> int:
    """Steps between 3D frames: ``frame_every``, or more for a run of over ``MAX_FRAMES`` of them.

    A run of ``steps`` steps gets at most ``MAX_FRAMES`` frames plus its last step.
    """
    return max(frame_every, math.ceil(steps / MAX_FRAMES))


@functools.lru_cache(maxsize=16)
def _cap_styles(joint_names: tuple[str, ...]) -> rr.ComponentColumnList:
    """The cap lines' names, widths and colours (the joint's, lighter), on their two rows."""
    names = [f"{name} {sign}cap" for sign in "+-" for name in joint_names]
    colors = np.tile(_tint(_colors(len(joint_names)), 0.3), (4, 1))
    return _series_lines(names, [1.0] * len(names), colors, rows=2)


def changing_rows(values: np.ndarray) -> np.ndarray:
    """Which rows of ``values`` (N, k) to log: all but those bit-equal to both neighbours.

    A line through the rows kept is the line through all of them (a run of equal
    rows keeps its first and last; a run of NaN still breaks the line), and the
    step's value is the last row logged at or before it, as the viewer reads it.
    The first and last rows are always kept. Idle guards (NaN), an empty null
    space (0) or a halted arm then cost nothing per step.
    """
    bits = np.ascontiguousarray(values, dtype=np.float64).reshape(len(values), -1).view(np.int64)
    keep = np.ones(len(values), dtype=bool)
    same = np.all(bits[1:] == bits[:-1], axis=1)  # row i + 1 equals row i
    keep[1:-1] = ~(same[:-1] & same[1:])
    return keep


@functools.lru_cache(maxsize=16)
def _guard_line_styles(sigma_guard: float) -> rr.ComponentColumnList:
    """The sigma_guard line's name, width and colour (white), on its two rows."""
    return _series_lines([f"log10 sigma_guard ({sigma_guard:g})"], [1.5], _CAP_LINE, rows=2)


def _signal(trace: ReachTrace, field: str, caps: np.ndarray) -> np.ndarray:
    """One entry of ``paths.step_series``: a trace field as it is, or derived from one."""
    if field == "speed_ratio":  # commanded, demanded, the cap
        return np.column_stack([np.abs(trace.qdot) / caps,
                                row_max(np.abs(trace.qdot_demanded) / caps),
                                np.ones(trace.t.shape[0])])
    if field.startswith("log10:"):
        return np.log10(np.maximum(getattr(trace, field[6:]), paths.LOG_FLOOR))
    if field.startswith("log10_positive:"):
        values = getattr(trace, field[15:])
        with np.errstate(divide="ignore"):
            return np.where(values > 0.0, np.log10(np.maximum(values, paths.LOG_FLOOR)), np.nan)
    if field.startswith("denoised:"):
        values = getattr(trace, field[9:])
        return np.where(np.abs(values) < paths.NULL_NOISE, 0.0, values)
    if field.startswith("nan_idle:"):  # drawn while < 1, and on the idle step either side
        values = np.array(getattr(trace, field[9:]), dtype=float)
        acting = values < 1.0
        near = acting.copy()
        near[1:] |= acting[:-1]
        near[:-1] |= acting[1:]
        values[~near] = np.nan
        return values
    return getattr(trace, field)


def has_display(environ: Mapping[str, str] | None = None) -> bool:
    """True when ``DISPLAY`` or ``WAYLAND_DISPLAY`` is set (a viewer can open)."""
    environ = os.environ if environ is None else environ
    return bool(environ.get("DISPLAY") or environ.get("WAYLAND_DISPLAY"))


def spawn_viewer(path: Path, stderr: TextIO | None = None) -> subprocess.Popen | None:
    """Open the rerun viewer on a written recording, where a display exists.

    Without a display it prints one line on ``stderr`` and returns None (asking
    rerun for a viewer there blocks for ~20 s and drops the data).

    Returns:
        The viewer process (detached), or None.
    """
    if not has_display():
        print(f"rrc reach: --spawn: no display (neither DISPLAY nor WAYLAND_DISPLAY is set); "
              f"recording written to {path}; open it with `rerun {path}`",
              file=stderr or sys.stderr)
        return None
    return subprocess.Popen([sys.executable, "-m", "rerun", str(path)], start_new_session=True,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)


def _nanoseconds(t: np.ndarray) -> np.ndarray:
    """Times ``t`` [s] to the nearest nanosecond (rerun would truncate)."""
    return np.round(np.asarray(t) * 1e9).astype("timedelta64[ns]")


def _indexes(steps: np.ndarray, nanoseconds: np.ndarray) -> list[rr.TimeColumn]:
    """Both timelines: ``step`` and ``sim_time`` (``_nanoseconds``)."""
    return [rr.TimeColumn(paths.STEP_TIMELINE, sequence=steps),
            rr.TimeColumn(paths.SIM_TIME_TIMELINE, duration=nanoseconds)]


def _send_scalars(stream: rr.RecordingStream, path: str, indexes: list[rr.TimeColumn],
                  values: np.ndarray) -> None:
    stream.send_columns(path, indexes=indexes, columns=[_scalar_column(values)])


_SCALARS = rr.Scalars.descriptor_scalars()


class _ArrowColumn:
    """A component column already in Arrow form (what ``send_columns`` reads of a column)."""

    def __init__(self, descriptor: rr.ComponentDescriptor, array: pa.Array) -> None:
        self._descriptor, self._array = descriptor, array

    def component_descriptor(self) -> rr.ComponentDescriptor:
        return self._descriptor

    def as_arrow_array(self) -> pa.Array:
        return self._array


def _scalar_column(values: np.ndarray) -> _ArrowColumn:
    """``Scalars:scalars``, one row per step of ``values`` (N,) or (N, k), float64 as is.

    The list array is built straight from the buffer: ``rr.Scalars.columns``
    converts and checks the same data for ~0.1 ms a signal.
    """
    values = np.ascontiguousarray(values, dtype=np.float64)
    width = int(np.prod(values.shape[1:], dtype=int))
    offsets = np.arange(0, values.size + 1, max(width, 1), dtype=np.int32)
    return _ArrowColumn(_SCALARS, pa.ListArray.from_arrays(pa.array(offsets),
                                                           pa.array(values.reshape(-1))))


def _colors(count: int, alpha: int = 255) -> np.ndarray:
    colors = np.empty((count, 4), dtype=np.uint8)
    colors[:, :3] = _PALETTE[np.arange(count) % len(_PALETTE)]
    colors[:, 3] = alpha
    return colors


_MARKERS = {  # kind -> (entity, marker shape, colour): none of them a series' colour
    "spike": (paths.SPEED_MARKERS, "cross", (255, 40, 40)),
    "spike_prevented": (paths.SPEED_MARKERS, "diamond", (255, 255, 255)),
    "halt": (paths.SPEED_MARKERS, "square", (190, 190, 190)),
    "guard_engaged": (paths.GUARD_MARKERS, "down", (255, 40, 40)),
    "guard_released": (paths.GUARD_MARKERS, "up", (190, 190, 190)),
    "sigma_below": (paths.SIGMA_CROSSING_MARKERS, "down", (255, 40, 40)),
    "sigma_above": (paths.SIGMA_CROSSING_MARKERS, "up", (190, 190, 190)),
}
#: A marker entity's legend entry (its series name), in words.
_MARKER_LEGENDS = {
    paths.SPEED_MARKERS: {"spike": "spike", "spike_prevented": "spike prevented",
                          "halt": "halt"},
    paths.GUARD_MARKERS: {"guard_engaged": "guard engaged", "guard_released": "released"},
    paths.SIGMA_CROSSING_MARKERS: {"sigma_below": "σ below σ_guard", "sigma_above": "above"},
}
#: Marker kinds drawn on a log10 plot: their ``Event.value`` goes through log10.
_LOG10_MARKERS = ("sigma_below", "sigma_above")


def _log_events(stream: rr.RecordingStream, events: list[Event], nanoseconds: np.ndarray
                ) -> None:
    """The text log at ``/events`` and one marker series per marker entity."""
    if not events:
        return
    steps = np.array([event.step for event in events])
    stream.send_columns(paths.EVENTS, indexes=_indexes(steps, nanoseconds[steps]), columns=[
        _component_column(rr.TextLog, "text", [event.text for event in events]),
        _component_column(rr.TextLog, "level", [event.level for event in events])])
    by_path: dict[str, list[Event]] = {}
    for event in events:
        if event.kind in _MARKERS:
            by_path.setdefault(_MARKERS[event.kind][0], []).append(event)
    for path, group in by_path.items():
        kinds = sorted({event.kind for event in group}, key=list(_MARKERS).index)
        marker_steps = np.array([event.step for event in group])
        # Two events at one step would collide on the index: keep the last.
        keep = np.append(marker_steps[1:] != marker_steps[:-1], True)
        kept = [event for event, kept in zip(group, keep, strict=True) if kept]
        # Each marker row carries its style (the shape and colour of its own kind).
        legend = " / ".join(_MARKER_LEGENDS[path][kind] for kind in kinds)
        styles = [_marker_style(legend, event.kind) for event in kept]
        style_columns = [_ArrowColumn(descriptor, pa.concat_arrays([row[i][1] for row in styles]))
                         for i, (descriptor, _) in enumerate(styles[0])]
        stream.send_columns(path, indexes=_indexes(marker_steps[keep],
                                                   nanoseconds[marker_steps[keep]]),
                            columns=[_scalar_column(np.array([_marker_value(event)
                                                              for event in kept])),
                                     *style_columns])


def _marker_value(event: Event) -> float:
    """Where ``event``'s marker sits on its plot (``Event.value``, log10 on a log10 plot)."""
    if event.kind in _LOG10_MARKERS:
        return float(np.log10(max(event.value, paths.LOG_FLOOR)))
    return event.value


@functools.lru_cache(maxsize=64)
def _marker_style(name: str, kind: str) -> tuple[tuple[rr.ComponentDescriptor, pa.Array], ...]:
    """One row of ``SeriesPoints`` for a marker of ``kind`` in the series ``name``, in Arrow."""
    shape, color = _MARKERS[kind][1:]
    return tuple((column.component_descriptor(), column.as_arrow_array())
                 for column in rr.SeriesPoints.columns(names=[name], markers=[shape],
                                                      marker_sizes=[8.0], colors=[color]))


def _log_arm(stream: rr.RecordingStream, robot: Robot, q: np.ndarray,
             indexes: list[rr.TimeColumn]) -> None:
    """The arm's simulated geometry: each link's shapes (static) and its pose at every frame.

    A link is a rigid group of bodies (``controllers/recording/arm_geometry.py``): its entity
    (``paths.link_entity``) is named after the first body.
    """
    geometry = arm_geometry(robot)
    rr.send_chunks(_geometry_chunks(robot), recording=stream)
    positions, quaternions = link_poses(geometry, q)
    for i, link in enumerate(geometry.links):
        if link.fixed:  # the base: its static chunk holds its pose
            continue
        stream.send_columns(paths.link_entity(link.body), indexes=indexes, columns=[
            _component_column(rr.Transform3D, "translation", positions[:, i]),
            _component_column(rr.Transform3D, "quaternion", quaternions[:, i])])


@functools.lru_cache(maxsize=8)
def _geometry_chunks(robot: Robot) -> tuple[Chunk, ...]:
    """One static chunk per link: its shapes in the link frame (``arm_geometry``), built once.

    The base's (a fixed link) also holds its pose, which no configuration changes.
    """
    geometry = arm_geometry(robot)
    positions, quaternions = link_poses(geometry, robot.home[None])
    chunks = []
    for i, link in enumerate(geometry.links):
        columns = []
        if link.fixed:
            columns += _row(rr.Transform3D(translation=positions[0, i],
                                           quaternion=quaternions[0, i]))
        if link.mesh is not None:
            mesh = link.mesh
            columns += _row(rr.Mesh3D(vertex_positions=mesh.vertices,
                                      triangle_indices=mesh.triangles.astype(np.uint32),
                                      vertex_normals=mesh.normals, vertex_colors=mesh.colors))
        for kind, shapes in link.primitives.items():
            columns += _row(_primitive_archetype(kind, shapes))
        chunks.append(Chunk.from_columns(paths.link_entity(link.body), [], columns))
    return tuple(chunks)


def _primitive_archetype(kind: str, shapes: Primitives):
    """Shapes of one kind (``arm_geometry``'s, MuJoCo's sizes) as the rerun archetype, solid."""
    common = {"quaternions": shapes.quaternions, "colors": shapes.colors, "fill_mode": "solid"}
    if kind == "box":
        return rr.Boxes3D(centers=shapes.centers, half_sizes=shapes.sizes, **common)
    if kind == "ellipsoid":
        return rr.Ellipsoids3D(centers=shapes.centers, half_sizes=shapes.sizes, **common)
    radii, half_lengths = shapes.sizes[:, 0], shapes.sizes[:, 1]
    if kind == "cylinder":
        return rr.Cylinders3D(centers=shapes.centers, lengths=2.0 * half_lengths, radii=radii,
                              **common)
    # A rerun capsule runs from its origin along +z; MuJoCo's is centred on the geom.
    axes = rotation_matrices(shapes.quaternions)[:, :, 2]
    return rr.Capsules3D(translations=shapes.centers - axes * half_lengths[:, None],
                         lengths=2.0 * half_lengths, radii=radii, **common)


def _log_frames(stream: rr.RecordingStream, run: ReachRun, controller: Controller,
                frame_every: int, nanoseconds: np.ndarray) -> None:
    """The decimated 3D frames (arm, TCP, ellipsoid, null-space arrows) and the TCP trail."""
    kinematics = getattr(controller, "kinematics", None) or Kinematics(controller.robot)
    frames = compute_frames(run, kinematics, frame_every, controller.limits, controller.params)
    count, n = frames.self_motion.shape[:2]
    indexes = _indexes(frames.steps, nanoseconds[frames.steps])
    stream.send_columns(paths.TCP_TRAIL, indexes=[], columns=[  # static: the whole path
        _component_column(rr.LineStrips3D, "strips", [run.trace.tcp_position], [1]),
        _component_column(rr.LineStrips3D, "radii", np.array([0.004], np.float32), [1]),
        _component_column(rr.LineStrips3D, "colors", np.array([0xFF7F0EFF], np.uint32), [1])])
    # Each row carries its radius and colour (one chunk an entity, no separate style chunk).
    joints = frames.points[:, 1:n + 1].reshape(-1, 3)
    per_joint = [n] * count

    def style(archetype: type, radius: float | None, rgba: tuple[int, ...], rows: int = count,
              lengths: list[int] | None = None) -> list[rr.ComponentColumn]:
        red, green, blue, alpha = (*rgba, 255)[:4]
        color = np.full(rows, (red << 24) | (green << 16) | (blue << 8) | alpha, np.uint32)
        columns = [_component_column(archetype, "colors", color, lengths)]
        if radius is not None:
            columns.append(_component_column(archetype, "radii",
                                             np.full(rows, radius, np.float32), lengths))
        return columns

    points, arrows = rr.Points3D, rr.Arrows3D
    size = _arm_size(controller.robot)
    _log_arm(stream, controller.robot, run.trace.q[frames.steps], indexes)
    stream.send_columns(paths.JOINTS, indexes=indexes, columns=[
        _component_column(points, "positions", joints, per_joint),
        *style(points, JOINT_RADIUS_PER_REACH * size, (235, 235, 235), count * n, per_joint)])
    stream.send_columns(paths.TCP, indexes=indexes, columns=[
        _component_column(points, "positions", frames.tcp),
        *style(points, TCP_RADIUS_PER_REACH * size, (255, 127, 14))])
    stream.send_columns(paths.ELLIPSOID, indexes=indexes, columns=[
        _component_column(rr.Ellipsoids3D, "centers", frames.tcp),
        _component_column(rr.Ellipsoids3D, "half_sizes", frames.ellipsoid_half_sizes),
        _component_column(rr.Ellipsoids3D, "quaternions", frames.ellipsoid_quaternions),
        *style(rr.Ellipsoids3D, None, (148, 103, 189, 160))])
    stream.send_columns(paths.NULL_SELF_MOTION, indexes=indexes, columns=[
        _component_column(arrows, "origins", joints, per_joint),
        _component_column(arrows, "vectors", frames.self_motion.reshape(-1, 3), per_joint),
        *style(arrows, 0.008, (23, 190, 207), count * n, per_joint)])
    if controller.params.guarded:  # the unguarded laws have no null-space objective
        stream.send_columns(paths.NULL_UNPROJECTED, indexes=indexes, columns=[
            _component_column(arrows, "origins", frames.tcp),
            _component_column(arrows, "vectors", frames.unprojected),
            *style(arrows, 0.008, (227, 119, 194))])


@functools.lru_cache(maxsize=64)
def _component_type(archetype: type, field: str
                    ) -> tuple[rr.ComponentDescriptor, type, pa.DataType | None]:
    """``archetype``'s ``field``: its descriptor, batch class and Arrow type (or None).

    The Arrow type is given when ``_component_column`` builds the column straight
    from a NumPy array: float32 vectors and scalars, uint32 colours.
    """
    descriptor = getattr(archetype, f"descriptor_{field}")()
    name = descriptor.component_type.rsplit(".", 1)[-1]
    batch = getattr(rr.components, f"{name}Batch")
    arrow_type = getattr(batch, "_ARROW_DATATYPE", None)
    numeric = arrow_type is not None and (
        arrow_type in (pa.float32(), pa.uint32())
        or (pa.types.is_fixed_size_list(arrow_type)
            and arrow_type.value_type == pa.float32()))
    return descriptor, batch, arrow_type if numeric else None


def _component_column(archetype: type, field: str, values: np.ndarray,
                      lengths: list[int] | None = None) -> rr.ComponentColumn | _ArrowColumn:
    """One component of ``archetype`` as a column: one value a row, or ``lengths`` a row.

    What ``archetype.columns(field=values)`` builds, without validating every
    other field of the archetype (~50 us an entity); a NumPy array of a float32
    vector, a float32 or a uint32 component goes straight into Arrow (rerun's
    conversion of each costs ~40 us).
    """
    descriptor, batch, arrow_type = _component_type(archetype, field)
    if arrow_type is None or not isinstance(values, np.ndarray):
        return rr.ComponentColumn(descriptor, batch(values), lengths=lengths)
    if pa.types.is_fixed_size_list(arrow_type):
        flat = np.ascontiguousarray(values, dtype=np.float32).reshape(-1)
        array = pa.FixedSizeListArray.from_arrays(pa.array(flat), type=arrow_type)
    else:
        array = pa.array(np.ascontiguousarray(values, dtype=arrow_type.to_pandas_dtype())
                         .reshape(-1), type=arrow_type)
    offsets = (np.arange(len(array) + 1, dtype=np.int32) if lengths is None else
               np.concatenate([[0], np.cumsum(lengths, dtype=np.int32)]).astype(np.int32))
    return _ArrowColumn(descriptor, pa.ListArray.from_arrays(pa.array(offsets), array))


def _log_failure(stream: rr.RecordingStream, error: BaseException, run: ReachRun | None
                 ) -> None:
    """An ERROR event saying why the recording is incomplete, at the last step run."""
    step, t = (run.steps - 1, float(run.trace.t[-1])) if run is not None else (0, 0.0)
    reason = "interrupted (Ctrl-C)" if isinstance(error, KeyboardInterrupt) else "failed"
    stream.send_columns(paths.EVENTS, indexes=_indexes(np.array([step]),
                                                            _nanoseconds(np.array([t]))),
                        columns=rr.TextLog.columns(
                            text=[f"recording {reason}: {type(error).__name__}: {error}"],
                            level=["ERROR"]))
