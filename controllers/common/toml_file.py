"""TOML data files (suites, obstacles, robots): read with care, validated field by field.

``read_toml`` reads a file the user named and turns everything that can go wrong into
one ``DataFileError`` naming the file: not there, not a regular file (a folder, a
device such as ``/dev/zero``, a pipe that would block), too large, not UTF-8, not TOML,
nested too deep for the parser, an integer with more digits than Python converts.

``Fields`` checks the values, each error one line naming the file, the section (a
reach, an obstacle) and the field, with what is allowed. Values are shown cut short,
so a 5,000-character string or a 400-digit integer never makes a long message.
"""

from __future__ import annotations

import math
import os
import stat
import tomllib
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from rrc.common.errors import DataFileError, InvalidInput

#: A data file larger than this is refused unread [bytes] (a 10,000-reach suite is ~1.5 MB).
MAX_FILE_BYTES = 16 * 2**20
#: How many characters of a bad value an error message shows.
SHOWN = 40


def read_text(path: str | Path, error_class: type[DataFileError] = DataFileError) -> str:
    """The UTF-8 text of the data file ``path``, read safely.

    Raises:
        DataFileError: (or ``error_class``) field ``file``: it is missing, not a regular
            file (a folder, a device, a pipe), larger than ``MAX_FILE_BYTES``, not UTF-8.
    """
    name = str(path)

    def error(message: str) -> DataFileError:
        return error_class(name, None, "file", message)

    try:
        status = os.stat(path)
    except OSError as problem:
        raise error(f"cannot read it ({problem.strerror or problem})") from None
    if not stat.S_ISREG(status.st_mode):
        raise error("is not a regular file (a folder, a device or a pipe)")
    if status.st_size > MAX_FILE_BYTES:
        raise error(f"is {status.st_size / 2**20:.0f} MiB; a data file may hold at most "
                    f"{MAX_FILE_BYTES // 2**20} MiB")
    try:
        with open(path, "rb") as handle:
            raw = handle.read(MAX_FILE_BYTES + 1)
    except OSError as problem:
        raise error(f"cannot read it ({problem.strerror or problem})") from None
    if len(raw) > MAX_FILE_BYTES:  # it grew while being read
        raise error(f"holds more than {MAX_FILE_BYTES // 2**20} MiB")
    try:
        return raw.decode("utf-8")
    except UnicodeDecodeError:
        raise error("is not UTF-8 text") from None


def read_toml(path: str | Path, error_class: type[DataFileError] = DataFileError
              ) -> dict[str, Any]:
    """The TOML document in ``path``, read safely (``read_text``).

    Raises:
        DataFileError: (or ``error_class``) field ``file`` when it cannot be read as a
            data file, ``syntax`` when it is not TOML.
    """
    text = read_text(path, error_class)
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as problem:
        raise error_class(str(path), None, "syntax", str(problem)) from None
    except RecursionError:
        raise error_class(str(path), None, "syntax",
                          "arrays or tables nest too deep to read") from None
    except ValueError as problem:  # e.g. an integer of more than 4,300 digits
        raise error_class(str(path), None, "syntax",
                          f"a value cannot be read ({_cut(str(problem), 80)})") from None


def kind(value: object) -> str:
    """How the user would name a TOML value's type (``a number``, ``an array of 3``...)."""
    if isinstance(value, bool):
        return "a boolean"
    if isinstance(value, int | float):
        return "a number"
    if isinstance(value, str):
        return "a string"
    if isinstance(value, list):
        return f"an array of {len(value)}"
    if isinstance(value, Mapping):
        return "a table"
    return "a date or time"


def shown(value: object) -> str:
    """``value``'s repr, cut to ``SHOWN`` characters (an integer too long to print: its size)."""
    if isinstance(value, int) and not isinstance(value, bool) and value.bit_length() > 128:
        return f"an integer of {value.bit_length()} bits"
    try:
        return _cut(repr(value), SHOWN)
    except ValueError:  # an integer inside it too long to print
        return kind(value)


def _cut(text: str, length: int) -> str:
    return text if len(text) <= length else text[:length - 3] + "..."


def is_number(value: object) -> bool:
    """An int or a float, not a boolean."""
    return isinstance(value, int | float) and not isinstance(value, bool)


class Fields:
    """The checks of one data file's values, errors naming the file, section and field.

    Args:
        path: The file, as the user named it.
        section: Where in it (e.g. ``obstacles[2]``; a ``TaskFileError`` takes the reach's
            name), or None for the file level; handed to ``error_class`` as it is.
        error_class: The error raised: a ``DataFileError`` or a subclass taking
            ``(path, section, field, message)``.
    """

    def __init__(self, path: str, section: str | None = None,
                 error_class: type[DataFileError] = DataFileError):
        self.path = path
        self.section = section
        self.error_class = error_class

    def at(self, section: str | None) -> Fields:
        """The same checks for another section of the file."""
        return Fields(self.path, section, self.error_class)

    def error(self, field: str, message: str) -> DataFileError:
        """The error for ``field``; raise it."""
        return self.error_class(self.path, self.section, field, message)

    def wrap(self, error: InvalidInput, prefix: str = "") -> DataFileError:
        """A validation error from elsewhere (a constructor), placed in this file."""
        message = str(error).removeprefix(f"{error.field}: ")
        return self.error(prefix + error.field, message)

    def required(self, table: Mapping[str, Any], key: str, prefix: str = "") -> Any:
        """``table[key]``; its absence is an error."""
        if key not in table:
            raise self.error(prefix + key, "is required")
        return table[key]

    def known_keys(self, table: Mapping[str, Any], allowed: Sequence[str],
                   prefix: str = "") -> None:
        """Every key of ``table`` is one of ``allowed``."""
        for key in table:
            if key not in allowed:
                name = key if key.isidentifier() else shown(key)
                raise self.error(f"{prefix}{name}",
                                 f"unknown key; allowed: {', '.join(allowed)}")

    def table(self, field: str, value: object) -> dict[str, Any]:
        """``value`` if it is a table."""
        if not isinstance(value, dict):
            raise self.error(field, f"must be a table (got {kind(value)})")
        return value

    def string(self, field: str, value: object) -> str:
        """``value`` if it is a string."""
        if not isinstance(value, str):
            raise self.error(field, f"must be a string (got {kind(value)} {shown(value)})")
        return value

    def choice(self, field: str, value: object, allowed: Sequence[str]) -> str:
        """``value`` if it is one of the ``allowed`` names."""
        name = self.string(field, value)
        if name not in allowed:
            raise self.error(field, f"unknown {shown(name)}; allowed: {', '.join(allowed)}")
        return name

    def number(self, field: str, value: object, *, minimum: float | None = None,
               open_minimum: bool = False, maximum: float = math.inf) -> float:
        """``value`` as a finite float, at least ``minimum``, at most ``maximum`` in magnitude."""
        if not is_number(value):
            raise self.error(field, f"must be a number (got {kind(value)} {shown(value)})")
        number = as_finite(value, maximum)
        if number is None:
            raise self.error(field, f"must be {_range(maximum)} (got {shown(value)})")
        if minimum is not None and (number < minimum or (open_minimum and number == minimum)):
            raise self.error(field, f"must be {'>' if open_minimum else '>='} {minimum:g} "
                                    f"(got {number:g})")
        return number

    def numbers(self, field: str, value: object, sizes: tuple[int, ...], what: str,
                also: str | None = None, maximum: float = math.inf
                ) -> tuple[float, ...]:
        """``value`` as ``sizes`` finite floats (``what`` says what they are, with units)."""
        needs = " or ".join(str(s) for s in sizes)
        if not isinstance(value, list):
            alternative = f" (or {also})" if also else ""
            raise self.error(field, f"needs {needs} numbers {what}{alternative} "
                                    f"(got {kind(value)})")
        if len(value) not in sizes:
            raise self.error(field, f"needs {needs} numbers {what} (got {len(value)})")
        numbers = []
        for i, item in enumerate(value):
            if not is_number(item):
                raise self.error(field, f"entry {i + 1} must be a number (got {kind(item)} "
                                        f"{shown(item)})")
            number = as_finite(item, maximum)
            if number is None:
                raise self.error(field, f"entry {i + 1} must be {_range(maximum)} "
                                        f"(got {shown(item)})")
            numbers.append(number)
        return tuple(numbers)


def as_finite(value: int | float, maximum: float = math.inf) -> float | None:
    """``value`` as a float when finite and within ``maximum``, else None.

    An integer too large for a float (TOML integers have any number of digits) is None.
    """
    try:
        number = float(value)
    except OverflowError:
        return None
    return number if math.isfinite(number) and abs(number) <= maximum else None


def _range(maximum: float) -> str:
    return "finite" if maximum == math.inf else f"finite and within +-{maximum:g}"
