"""Files written so that a reader never sees half of one: a temporary file, then a rename.

Every output of ``rrc`` (JSON results and reports, JUnit XML, baselines, Markdown) goes
through ``write_text_atomic``; ``output_file`` checks a path before any work is done, so
an output that cannot be written is bad input, not a traceback after the run.
"""

from __future__ import annotations

import errno
import json
import os
import tempfile
from pathlib import Path
from typing import Any

from rrc.common.errors import InvalidInput


def output_file(option: str, path: str | Path) -> Path:
    """``path`` checked before any work is done: an output that cannot be written is bad input.

    Its folders are created; it must not be a folder itself, and a temporary file
    must be creatable next to it (what ``write_text_atomic`` renames into place).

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


def write_json_atomic(path: Path, payload: dict[str, Any], option: str = "output") -> None:
    """Write ``payload`` to ``path`` atomically: a temporary file, then a rename.

    NaN or inf anywhere in the payload raises instead of writing invalid JSON.
    """
    write_text_atomic(path, json.dumps(payload, indent=2, allow_nan=False) + "\n", option)


def write_text_atomic(path: Path, text: str, option: str = "output") -> None:
    """Write ``text`` to ``path`` atomically, UTF-8: a temporary file, then a rename.

    Raises:
        InvalidInput: ``path`` cannot be written (field ``option``); nothing is left behind.
    """
    tmp = None
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", dir=path.parent)
        with os.fdopen(fd, "w", encoding="utf-8") as handle:
            handle.write(text)
        os.replace(tmp, path)  # onto a folder: IsADirectoryError
    except BaseException as error:
        if tmp is not None:
            Path(tmp).unlink(missing_ok=True)
        if isinstance(error, OSError):
            raise InvalidInput(option, f"cannot write {path} "
                                       f"({error.strerror or error})") from None
        raise
