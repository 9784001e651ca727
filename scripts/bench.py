"""Guarded controller step against mink.solve_ik on panda: medians and their ratio, one run."""

from __future__ import annotations

import argparse

from controllers.bench import step_times


def main(argv: list[str] | None = None) -> int:
    """Print the median step times and the ratio to mink (see ``rrc bench`` for all of it)."""
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--repeats", type=int, default=15, help="timed batches per controller")
    parser.add_argument("--configurations", type=int, default=200,
                        help="reach configurations per batch")
    args = parser.parse_args(argv)
    # Time every controller on the same configurations, batches interleaved.
    for mask in ("position", "pose"):
        times = step_times("panda", mask, args.repeats, args.configurations)
        qp = times["mink.solve_ik"]
        guarded = times["guarded"]
        print(f"panda {mask:8s}: guarded {guarded:7.1f} us, mink.solve_ik {qp:7.1f} us, "
              f"ratio {qp / guarded:4.1f}x faster")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
