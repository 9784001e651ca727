"""``rrc``: the command line (argparse lives here and nowhere else).

``rrc reach`` runs one headless reach in MuJoCo (optionally planned around obstacles:
``--plan``, ``--obstacles``) and writes its JSON result;
``rrc inspect`` prints a robot, the SVD of its TCP Jacobian at a configuration, or its
singular configurations; ``rrc suite`` runs reach suites and gates them for CI;
``rrc gauntlet`` writes a suite for any arm from its model; ``rrc bench`` measures speed.
Exit codes: 0 reached, 1 not reached, 2 bad input (one line on stderr), 130
interrupted (Ctrl-C outside a reach's loop, or during a suite; one line on stderr).
"""

from __future__ import annotations

import os
import sys
from collections.abc import Sequence

from rrc.cli.arguments import EXIT_BAD_INPUT, EXIT_INTERRUPTED, Parser
from rrc.common.errors import RrcError

#: What ``rrc --help`` opens with.
DESCRIPTION = ("A resolved-rate arm controller in MuJoCo that keeps every joint rate under its "
               "cap near singularities: run reaches, inspect a robot's Jacobian, gate reach "
               "suites in CI, generate suites for an arm, benchmark against the peers.")


def build_parser() -> Parser:
    """The ``rrc`` argument parser."""
    from rrc.cli import bench, gauntlet, inspect, reach, suite
    from rrc.common.version import __version__

    parser = Parser(prog="rrc", description=DESCRIPTION)
    parser.add_argument("--version", action="version", version=f"rrc {__version__}")
    commands = parser.add_subparsers(dest="command", required=True, parser_class=Parser)
    for command in (reach, inspect, suite, gauntlet, bench):
        command.add_parser(commands)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``rrc``; returns the exit code."""
    name = "rrc"
    try:
        parser = build_parser()
        args = parser.parse_args(argv)
        name = f"rrc {args.command}"
        code = args.run(args)
        sys.stdout.flush()  # a reader that left before the buffered output is a broken pipe now
        return code
    except RrcError as error:
        print(f"{name}: error: {error}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt as error:  # a reach's own loop keeps its steps (run_reach)
        print(f"{name}: {str(error) or 'interrupted (Ctrl-C)'}", file=sys.stderr)
        return EXIT_INTERRUPTED
    except BrokenPipeError:  # e.g. `rrc inspect ... | head -1`: the reader left early
        _drop_stdout()
        print(f"{name}: error: stdout was closed before everything was written (broken "
              f"pipe)", file=sys.stderr)
        return EXIT_BAD_INPUT


def _drop_stdout() -> None:
    """Point stdout at /dev/null, so that flushing it at exit raises nothing more."""
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
    except (OSError, ValueError):
        pass
