"""Every exception the project raises on purpose, under one root.

User errors (a bad robot name, a malformed target, a non-positive cap...) are
`InvalidInput` subclasses: the command line turns them into one line on stderr
and exit code 2. Their message always names the field and what is allowed.
"""

from __future__ import annotations

import re
from collections.abc import Iterable

_CONTROL = re.compile(r"[\x00-\x1f\x7f]")


def one_line(text: str) -> str:
    """``text`` with its control characters (a newline in a key, an escape) written out."""
    return _CONTROL.sub(lambda m: m.group(0).encode("unicode_escape").decode("ascii"), text)


class RrcError(Exception):
    """Root of every error raised on purpose by this project."""


class InvalidInput(RrcError, ValueError):
    """A value given by the user is not allowed.

    Args:
        field: The name of the offending field, as the user wrote it
            (e.g. ``--target`` or ``velocity_caps``).
        message: What is wrong and what is allowed, one line.
    """

    def __init__(self, field: str, message: str):
        self.field = field
        super().__init__(one_line(f"{field}: {message}"))


class UnknownName(InvalidInput):
    """A name (robot, controller, policy...) that is not one of the known ones."""

    def __init__(self, field: str, name: str, allowed: Iterable[str]):
        self.allowed = tuple(allowed)
        shown = repr(name) if len(repr(name)) <= 40 else repr(name)[:37] + "..."
        super().__init__(field, f"unknown {shown}; allowed: {', '.join(self.allowed)}")


class NonFiniteInput(InvalidInput):
    """An input array holds NaN or inf."""

    def __init__(self, field: str):
        super().__init__(field, "must be finite numbers (got NaN or inf)")


class ModelError(RrcError):
    """A robot description could not be found or built (an installation problem)."""


class DataFileError(InvalidInput):
    """A data file (TOML: a suite, obstacles, a robot) is malformed.

    The message names the file, where in it (a reach, an obstacle) and the field:
    ``suite.toml: reach 'wrist-flip': target: needs 3 numbers x y z [m] (got 2)``.

    Args:
        path: The file, as the user named it.
        section: Where in the file (e.g. ``reach 'wrist-flip'``), or None for the
            file level.
        field: The offending key (``target``, ``params.velocity_caps``...).
        message: What is wrong and what is allowed, one line.
    """

    def __init__(self, path: str, section: str | None, field: str, message: str):
        self.path = path
        self.section = section
        super().__init__(field, message)
        where = f"{path}: " + (f"{section}: " if section is not None else "")
        self.args = (one_line(where) + self.args[0],)


class TaskFileError(DataFileError):
    """A suite task file is malformed; its sections are reaches.

    Args:
        path: The file, as the user named it.
        task: The reach's name (or ``"#3"`` when it has none yet), or None for a
            file-level field.
        field: The offending key.
        message: What is wrong and what is allowed, one line.
    """

    def __init__(self, path: str, task: str | None, field: str, message: str):
        self.task = task
        super().__init__(path, None if task is None else f"reach {task!r}", field, message)


class RobotFileError(DataFileError):
    """A robot file (TOML), or a bare URDF/MJCF given as a robot, is bad input.

    The message names the file and the key, on one line (a parser's multi-line
    message is joined): ``arm.toml: tcp: no frame 'tool9' in arm.urdf; closest:
    tool0, tool_link``. A source that does not parse, a mesh that is missing, a
    cap that is missing or not positive are all this error.

    Args:
        path: The robot file (or the bare URDF/MJCF), as the user named it.
        section: Always None (a robot file has no sections); there for `Fields`.
        field: The offending key (``source``, ``tcp``, ``velocity_caps.joint3``...).
        message: What is wrong and what is allowed.
    """

    def __init__(self, path: str, section: str | None, field: str, message: str):
        super().__init__(path, section, field, " ".join(str(message).split()))


class RunInterrupted(KeyboardInterrupt):
    """Ctrl-C stopped a batch of reaches (a suite) before its end, or while it was reported.

    A ``KeyboardInterrupt``, so that whatever does not know it still stops; the
    command line prints its message as one line and exits 130.

    Args:
        done: Reaches finished before the interrupt.
        total: Reaches in the batch.
        written: The outputs written whole before it (e.g. ``("--report", "--junit")``);
            empty when none was.
    """

    def __init__(self, done: int, total: int, written: tuple[str, ...] = ()):
        self.done, self.total, self.written = done, total, tuple(written)
        outputs = (f"{', '.join(self.written)} written in full" if self.written
                   else "no report written")
        super().__init__(f"interrupted (Ctrl-C) after {done} of {total} reaches; {outputs}")
