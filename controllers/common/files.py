"""Files written so that a reader never sees half of one: a temporary file, then a rename.

Every output of ``rrc`` (JSON results and reports, JUnit XML, baselines, Markdown) goes
through ``write_files``: each file is written next to its target under a temporary name,
then all are renamed into place together, Ctrl-C held back meanwhile
(``signals.deferred``), so a set of outputs lands whole or not at all. A new file gets the
mode the user's umask gives (as ``open`` would); a file written over keeps its mode.
``output_file`` checks a path before any work is done, so an output that cannot be written
is bad input, not a traceback after the run. ``locked`` serialises the read-merge-write of
a file that several runs update (a baseline).
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import json
import os
import stat
import tempfile
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import Any, NamedTuple

from rrc.common.errors import InvalidInput
from rrc.common.signals import deferred


class Output(NamedTuple):
    """One file to write: where, what (UTF-8 text), and the option that named it."""

    path: Path
    text: str
    option: str = "output"


def output_file(option: str, path: str | Path) -> Path:
    """``path`` checked before any work is done: an output that cannot be written is bad input.

    Its folders are created; it must not be a folder itself, and a temporary file
    must be creatable next to it (what ``write_files`` renames into place).

    Raises:
        InvalidInput: It cannot be written (field ``option``).
    """
    path = Path(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        if path.is_dir():
            raise IsADirectoryError(errno.EISDIR, "it is a folder")
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", dir=path.parent)
        os.close(fd)
        os.unlink(tmp)
    except OSError as error:
        raise InvalidInput(option, f"cannot write {path} ({error.strerror or error})") from None
    return path


def same_file(a: str | Path, b: str | Path) -> bool:
    """True when paths ``a`` and ``b`` name one file.

    `os.path.samefile` when both exist (a link, another spelling), else their resolved
    absolute paths are compared.
    """
    a, b = Path(a), Path(b)
    try:
        if a.exists() and b.exists():
            return os.path.samefile(a, b)
    except OSError:
        pass
    return a.resolve() == b.resolve()


def distinct_outputs(outputs: Sequence[tuple[str, str | Path | None]],
                     inputs: Sequence[tuple[str, str | Path | None]] = ()) -> None:
    """Refuse an output path that is one of the command's inputs or another of its outputs.

    Checked before any work, so that neither an input nor an output is lost to a rename.

    Args:
        outputs: ``(option, path)`` of each output file (``--report``...); path None or
            empty where the option was not given.
        inputs: ``(what, path)`` of each file the command reads (``"suite file"``,
            ``"--baseline"``, ``"robot file"``...); path None where there is none.

    Raises:
        InvalidInput: An output is an input, or an earlier output (field: its option).
    """
    given = [(option, path) for option, path in outputs if path]
    for i, (option, path) in enumerate(given):
        for what, other in inputs:
            if other and same_file(path, other):
                raise InvalidInput(option, f"{path} is an input of this command (the {what}); "
                                           f"write the output elsewhere")
        for other_option, other in given[:i]:
            if same_file(path, other):
                raise InvalidInput(option, f"{path} is also {other_option}'s path; give each "
                                           f"output its own file")


def json_text(payload: dict[str, Any]) -> str:
    """``payload`` as the project writes JSON (indented); NaN or inf raises ``ValueError``."""
    return json.dumps(payload, indent=2, allow_nan=False) + "\n"


def write_json_atomic(path: Path, payload: dict[str, Any], option: str = "output") -> None:
    """Write ``payload`` to ``path`` atomically: a temporary file, then a rename."""
    write_files([Output(Path(path), json_text(payload), option)])


def write_text_atomic(path: Path, text: str, option: str = "output") -> None:
    """Write ``text`` to ``path`` atomically, UTF-8: a temporary file, then a rename."""
    write_files([Output(Path(path), text, option)])


def write_files(outputs: Sequence[Output], on_written: Callable[[], None] | None = None
                ) -> None:
    """Write every output, all or none: the temporary files first, then the renames.

    Args:
        outputs: The files.
        on_written: Called once every file is in place, before a Ctrl-C held back
            meanwhile is let through (so the caller can say what was written).

    Raises:
        InvalidInput: One cannot be written (its option names it); none is written then,
            and no temporary file is left behind.
    """
    temporaries: list[tuple[str, Output]] = []
    try:
        for output in outputs:
            temporaries.append((_temporary(output), output))
        with deferred():  # Ctrl-C waits until every file is in place
            for temporary, output in temporaries:
                try:
                    os.replace(temporary, output.path)  # onto a folder: IsADirectoryError
                except OSError as error:
                    raise _cannot(output, error) from None
            if on_written is not None:
                on_written()
    finally:
        for temporary, _output in temporaries:
            Path(temporary).unlink(missing_ok=True)


def _temporary(output: Output) -> str:
    """``output`` written under a temporary name next to its path, with the mode it gets."""
    path = output.path
    tmp = None
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        if path.is_dir():  # found now, not at the rename after the others
            raise IsADirectoryError(errno.EISDIR, "it is a folder")
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", dir=path.parent)
        with os.fdopen(fd, "w", encoding="utf-8") as handle:
            handle.write(output.text)
        os.chmod(tmp, _mode(path))
    except BaseException as error:
        if tmp is not None:
            Path(tmp).unlink(missing_ok=True)
        if isinstance(error, OSError):
            raise _cannot(output, error) from None
        raise
    return tmp


def output_mode(path: Path) -> int:
    """The mode a file written to ``path`` gets: an existing file's own, else 0666 less the umask.

    For files written under a temporary name elsewhere (a recording) and renamed into place.
    """
    return _mode(path)


def _mode(path: Path) -> int:
    """The mode ``path`` keeps (it exists) or gets (0666 less the umask)."""
    try:
        return stat.S_IMODE(os.stat(path).st_mode)
    except OSError:
        return 0o666 & ~current_umask()


def current_umask() -> int:
    """This process's umask (read without changing it where Linux tells it)."""
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("Umask:"):
                return int(line.split()[1], 8)
    except OSError:
        pass
    mask = os.umask(0o022)  # elsewhere: set and restore (not thread-safe, but brief)
    os.umask(mask)
    return mask


def _cannot(output: Output, error: OSError) -> InvalidInput:
    return InvalidInput(output.option, f"cannot write {output.path} "
                                       f"({error.strerror or error})")


@contextlib.contextmanager
def locked(path: Path, option: str = "output") -> Iterator[None]:
    """Hold an exclusive lock on ``path``'s folder for the block.

    Runs that read, merge and rewrite the same file take turns instead of losing each
    other's changes. The lock is the operating system's (``flock`` on the folder itself,
    so no lock file is left beside ``path``): it goes with the process, also when it is
    killed. (The file itself cannot carry it: it is replaced by a rename.)
    """
    path = Path(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        handle = os.open(path.parent, os.O_RDONLY)
    except OSError as error:
        raise InvalidInput(option, f"cannot lock {path} ({error.strerror or error})") from None
    try:
        fcntl.flock(handle, fcntl.LOCK_EX)
        yield
    finally:
        os.close(handle)  # releases the lock
