"""Guarded controller step against mink.solve_ik on panda: medians and their ratio, one run.

``guarded`` is the step the closed loop calls (the packed row); ``guarded.solve``
also builds the ``Solution`` record.
"""

from __future__ import annotations

from rrc.bench.bench import step_times
from rrc.cli.arguments import Parser, positive_integer


def main(argv: list[str] | None = None) -> int:
    """Print the median step times and the ratio to mink (see ``rrc bench`` for all of it)."""
    parser = Parser(description=__doc__)
    parser.add_argument("--repeats", type=positive_integer, default=15,
                        help="timed batches per controller")
    parser.add_argument("--configurations", type=positive_integer, default=200,
                        help="reach configurations per batch")
    args = parser.parse_args(argv)
    # Time every controller on the same configurations, batches interleaved.
    for mask in ("position", "pose"):
        times = step_times("panda", mask, args.repeats, args.configurations)
        qp = times["mink.solve_ik"]
        guarded, record = times["guarded"], times["guarded.solve"]
        print(f"panda {mask:8s}: guarded {guarded:5.1f} us ({qp / guarded:4.1f}x faster), "
              f"guarded.solve {record:5.1f} us ({qp / record:4.1f}x), "
              f"mink.solve_ik {qp:6.1f} us")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
