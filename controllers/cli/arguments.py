"""What every ``rrc`` command shares: exit codes, a one-line-error parser, number lists."""

from __future__ import annotations

import argparse
import math
import re
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any, NoReturn

from rrc.common.errors import InvalidInput

if TYPE_CHECKING:
    import numpy as np

EXIT_REACHED, EXIT_NOT_REACHED, EXIT_BAD_INPUT = 0, 1, 2
#: Ctrl-C outside a reach's loop (or during a suite): one line on stderr, 128 + SIGINT.
EXIT_INTERRUPTED = 130
#: An unsigned ASCII decimal or scientific literal (``5``, ``.5``, ``5.``, ``2.5e-3``).
_DECIMAL = r"(?:[0-9]+(?:\.[0-9]*)?|\.[0-9]+)(?:[eE][+-]?[0-9]+)?"
#: What a number flag takes: a signed `_DECIMAL`, or nan/inf spelled out (then refused as
#: not finite). ``float`` also takes ``1_0`` and non-ASCII digits (``١``).
NUMBER = re.compile(rf"[+-]?(?:{_DECIMAL}|nan|inf|infinity)", re.IGNORECASE)
#: What a whole-number flag takes (``int`` also takes ``1_0`` and non-ASCII digits).
INTEGER = re.compile(r"[+-]?[0-9]+")
#: A value that starts with '-' and is a number, not an option: argparse's own test
#: (``-1``, ``-.5``) misses scientific literals, so ``--target -4.9e-1 0 0.3`` read ``-4.9e-1``
#: as an unknown option ("expected at least one argument").
NEGATIVE_NUMBER = re.compile(rf"^-{_DECIMAL}$")


class Parser(argparse.ArgumentParser):
    """An argument parser whose errors are one line and exit 2.

    A value such as ``-4.9e-1`` counts as a negative number (`NEGATIVE_NUMBER`), as
    ``-0.49`` does for argparse itself.
    """

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self._negative_number_matcher = NEGATIVE_NUMBER

    def error(self, message: str) -> NoReturn:
        """Print one line and exit with the bad-input code."""
        self.exit(EXIT_BAD_INPUT, f"{self.prog}: error: {message}\n")


def number(text: str) -> float:
    """The ``type`` of a one-number argparse flag (``--duration``...): a `NUMBER` literal.

    Raises:
        argparse.ArgumentTypeError: It is not one (argparse names the flag, exit 2).
    """
    return float(_literal(text, NUMBER, "a number"))


def integer(text: str) -> int:
    """The ``type`` of a whole-number argparse flag (``--jobs``, ``--seed``...): ASCII digits.

    Raises:
        argparse.ArgumentTypeError: It is not one (argparse names the flag, exit 2).
    """
    return int(_literal(text, INTEGER, "a whole number"))


def positive_number(text: str) -> float:
    """The ``type`` of a flag that takes a finite number > 0 (a script's ``--duration``...).

    Raises:
        argparse.ArgumentTypeError: It is not a number, not finite or not > 0 (one line
            naming the flag).
    """
    value = number(text)
    if not (math.isfinite(value) and value > 0.0):
        raise argparse.ArgumentTypeError(f"must be a finite number > 0 (got {text!r})")
    return value


def positive_integer(text: str) -> int:
    """The ``type`` of a flag that takes a count >= 1 (a script's ``--repeats``, ``--jobs``...).

    Raises:
        argparse.ArgumentTypeError: It is not a whole number, or is 0 (one line naming the flag).
    """
    value = integer(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be a whole number >= 1 (got {text!r})")
    return value


def percentage(text: str) -> float:
    """The ``type`` of a flag that takes a percentage, a number in [0, 100] (``--min-rate``).

    Raises:
        argparse.ArgumentTypeError: It is not a number or lies outside [0, 100] (nan
            included; one line naming the flag).
    """
    value = number(text)
    if not 0.0 <= value <= 100.0:
        raise argparse.ArgumentTypeError(f"must be a percentage from 0 to 100 (got {text!r})")
    return value


def _literal(text: str, pattern: re.Pattern[str], kind: str) -> str:
    """``text`` when ``pattern`` matches all of it, else argparse's error saying ``kind``."""
    if not pattern.fullmatch(text):
        raise argparse.ArgumentTypeError(f"must be {kind} (got {text!r})")
    return text


def floats(field: str, values: Sequence[str] | None) -> np.ndarray | None:
    """The numbers given to option ``field`` (None when it was not given).

    Each is a `NUMBER` literal: ``1_0``, ``١`` (an Arabic-Indic one) or `` 1`` are not,
    though ``float`` takes them. The message speaks of one number when one was given
    (``--eps``), else of numbers.

    Raises:
        InvalidInput: One is not a number, or not finite.
    """
    if values is None:
        return None
    import numpy as np

    numbers = "numbers" if len(values) != 1 else "a number"
    if not all(NUMBER.fullmatch(v) for v in values):
        raise InvalidInput(field, f"must be {numbers} (got {' '.join(values)})")
    array = np.array([float(v) for v in values])
    if not np.all(np.isfinite(array)):
        finite = "finite numbers" if len(values) != 1 else "a finite number"
        raise InvalidInput(field, f"must be {finite} (got NaN or inf)")
    return array


def positive(field: str, value: str | float) -> float:
    """The number given to option ``field``, checked by `floats` (a finite number) and > 0.

    Raises:
        InvalidInput: It is not a number, not finite, or not positive.
    """
    number = float(floats(field, [str(value)])[0])
    if not number > 0.0:
        raise InvalidInput(field, f"must be a finite number > 0 (got {value})")
    return number


def seed(value: int, field: str = "--seed") -> int:
    """``value``, checked to be a seed numpy's generators take (an integer >= 0).

    Raises:
        InvalidInput: It is negative.
    """
    if value < 0:
        raise InvalidInput(field, f"must be an integer >= 0 (got {value})")
    return value


def add_robot_arguments(parser: argparse.ArgumentParser, required: bool = True) -> None:
    """``--robot`` (a built-in name, a robot file or a URDF/MJCF file) and ``--tcp``."""
    from rrc.models.names import ROBOT_HELP

    parser.add_argument("--robot", required=required, help=ROBOT_HELP)
    parser.add_argument("--tcp", metavar="FRAME", help="with a URDF/MJCF --robot: its TCP "
                        "frame (a link, a frame, an MJCF body or site)")


def robot_from(args: argparse.Namespace) -> Any:
    """The robot ``--robot`` and ``--tcp`` name (`rrc.models.load_robot`).

    Raises:
        InvalidInput: Unknown name, a bad robot file (one line naming it and its key),
            ``--tcp`` missing for a URDF/MJCF or given for a built-in or robot file.
    """
    from rrc.models import load_robot

    return load_robot(args.robot, args.tcp, tcp_key="--tcp")


def robot_inputs(robot: Any, named_by: str = "--robot") -> list[tuple[str, Any]]:
    """The files `robot` was read from (its robot file, its URDF/MJCF), named by `named_by`.

    As `rrc.common.files.distinct_outputs` takes inputs.
    """
    return [(f"robot file {named_by} names", robot.robot_file),
            (f"robot source {named_by} names", robot.source)]
