"""Random-reach benchmark (issue 13): every controller on the same seeded reaches, or a few again.

The whole benchmark, written to a results file (reaches, one record per reach and
controller, the guarded failures with their causes) and its tables::

    python scripts/random_bench.py --jobs 2 --classify guarded \\
        --out docs/random_reaches.json --markdown /tmp/random_reaches.md

Single reaches again, by id, from that file (seconds): each rerun is printed beside
the stored record of the same reach and controller::

    python scripts/random_bench.py --from docs/random_reaches.json \\
        --only panda-random_pair-011 ur5-boundary-002 --controllers guarded mink-1e-3
    python scripts/random_bench.py --from docs/random_reaches.json --failed-by guarded \\
        --controllers guarded --jobs 2          # every stored guarded failure again

After a change to the law, guarded again on every reach with the stored peers kept
(minutes, not the peers' hour): the file a full run would write, timings aside::

    python scripts/random_bench.py --from docs/random_reaches.json --controllers guarded \\
        --keep --classify guarded --out /tmp/random_reaches.json
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from rrc.bench.random_bench import (
    CAUSES,
    CONFIGS,
    ROBOTS,
    benchmark,
    causes_markdown,
    check_labels,
    classify_failures,
    keep_others,
    make_tasks,
    markdown,
    read_results,
    select,
    write_results,
)
from rrc.bench.random_reaches import DEFAULT_SEED, check_seed
from rrc.cli.arguments import Parser, integer, positive_integer
from rrc.common.errors import InvalidInput, RunInterrupted


def _parser() -> argparse.ArgumentParser:
    parser = Parser(description=__doc__.splitlines()[0],
                    formatter_class=argparse.RawDescriptionHelpFormatter,
                    epilog="\n".join(__doc__.splitlines()[2:]))
    parser.add_argument("--robots", nargs="+", default=None, metavar="ROBOT",
                        help=f"shipped arms or .toml robot files (default: {' '.join(ROBOTS)}; "
                             f"with --from, every robot of the file)")
    parser.add_argument("--controllers", nargs="+", default=list(CONFIGS), metavar="LABEL",
                        help=f"configurations (default: all of {' '.join(CONFIGS)})")
    parser.add_argument("--jobs", type=positive_integer, default=2, help="worker processes")
    parser.add_argument("--seed", type=integer, default=DEFAULT_SEED, help="benchmark seed")
    parser.add_argument("--per-kind", type=positive_integer, default=None,
                        help="at most this many reaches of each kind (tiny settings)")
    parser.add_argument("--from", dest="source", type=Path, metavar="RESULTS",
                        help="take the reaches from this results file instead of generating")
    parser.add_argument("--only", nargs="+", metavar="ID", help="only these reach ids")
    parser.add_argument("--failed-by", metavar="LABEL",
                        help="only the reaches LABEL failed in the --from file")
    parser.add_argument("--classify", metavar="LABEL",
                        help="explain LABEL's failures (three confirming re-runs each)")
    parser.add_argument("--keep", action="store_true",
                        help="with --from: keep the file's records of the other controllers "
                             "(rerun yours against the stored peers)")
    parser.add_argument("--out", type=Path, metavar="RESULTS", help="write the results file")
    parser.add_argument("--markdown", type=Path, metavar="PATH", help="write the tables")
    return parser


def main(argv: list[str] | None = None) -> int:
    """Generate (or read) the reaches, run them, print and write the tables."""
    args = _parser().parse_args(argv)
    try:
        return _run(args)
    except InvalidInput as error:
        print(f"random_bench: {error}", file=sys.stderr)
        return 2
    except RunInterrupted as error:
        print(f"random_bench: {error}", file=sys.stderr)
        return 130


def _run(args: argparse.Namespace) -> int:
    from rrc.bench.bench import machine
    from rrc.common.files import output_file, write_text_atomic

    # Check everything before minutes of work (--jobs and --per-kind: their argparse types).
    check_seed(args.seed)
    labels = check_labels(args.controllers)
    for label in (args.failed_by, args.classify):
        if label is not None:
            check_labels([label])
    for option, given in (("--failed-by", args.failed_by), ("--keep", args.keep)):
        if given and not args.source:
            raise InvalidInput(option, "reads the records of a results file: give --from")
    for option, path in (("--out", args.out), ("--markdown", args.markdown)):
        if path is not None:
            output_file(option, path)

    # The reaches: read from a results file, or generated from the seed.
    start = time.perf_counter()
    stored = read_results(args.source) if args.source else None
    if stored is not None:
        tasks = [t for t in stored["reaches"] if args.robots is None or t.robot in args.robots]
    else:
        tasks = make_tasks(args.robots or ROBOTS, args.seed, args.jobs, args.per_kind)
    if args.only:
        tasks = select(tasks, args.only)
    if args.failed_by:
        failed = {r["id"] for r in stored["records"]
                  if r["controller"] == args.failed_by and r["outcome"] == "failed"}
        tasks = [t for t in tasks if t.id in failed]
    generated = time.perf_counter() - start

    # Every reach with every configuration, in worker processes.
    def progress(done: int, total: int) -> None:
        if done % 200 == 0 or done == total:
            print(f"  {done}/{total} runs, {time.perf_counter() - start:.0f} s", file=sys.stderr)

    records = benchmark(tasks, labels, args.jobs, progress)
    ran = time.perf_counter() - start - generated
    fresh, failures = records, {}
    if args.keep:  # the stored records of the other controllers, in task then label order
        records, labels, failures = keep_others(stored, tasks, records, labels)
    text = markdown(records, labels)
    text += (f"\n{len(tasks)} reaches x {len(labels)} configurations: {len(fresh)} runs in "
             f"{ran:.0f} s with --jobs {args.jobs} (reaches {'read' if stored else 'generated'} "
             f"in {generated:.0f} s)"
             + (f"; {len(records) - len(fresh)} records kept from {args.source}" if args.keep
                else "")
             + ".\n")
    if stored is not None:
        text += "\n" + _against(stored, fresh)

    # One configuration's failures, each re-run three ways, classified.
    if args.classify:
        begun = time.perf_counter()
        failures[args.classify] = classify_failures(tasks, records, args.classify, args.jobs)
        counts = {cause: sum(f["cause"] == cause for f in failures[args.classify])
                  for cause in CAUSES}
        text += (f"\n{args.classify}'s {len(failures[args.classify])} failures by main cause "
                 f"({time.perf_counter() - begun:.0f} s of re-runs): "
                 + ", ".join(f"{cause} {n}" for cause, n in counts.items() if n) + "\n\n"
                 + causes_markdown(failures[args.classify]))
    print(text, end="")
    if args.out:
        write_results(args.out, {"seed": args.seed if stored is None else stored.get("seed"),
                                 "machine": machine(), "jobs": args.jobs,
                                 "configs": {k: list(v) for k, v in CONFIGS.items()
                                             if k in labels},
                                 "generation_s": round(generated, 1), "runs_s": round(ran, 1),
                                 "reaches": tasks, "records": records, "failures": failures})
    if args.markdown:
        write_text_atomic(args.markdown, text, "--markdown")
    return 0


def _against(stored: dict, records: list[dict]) -> str:
    """Each new record beside the stored one of the same reach and configuration."""
    before = {(r["id"], r["controller"]): r for r in stored["records"]}
    causes = {(f["id"], label): f["cause"] for label, items in stored["failures"].items()
              for f in items}
    lines = ["| reach | controller | stored | now |", "|---|---|---|---|"]
    for record in records:
        key = (record["id"], record["controller"])
        old = before.get(key)
        was = "–" if old is None else _outcome(old) + (f", {causes[key]}" if key in causes
                                                        else "")
        lines.append(f"| {record['id']} | {record['controller']} | {was} | "
                     f"{_outcome(record)} |")
    return "\n".join(lines) + "\n"


def _outcome(record: dict) -> str:
    time_s = record["time_to_reach_s"]
    detail = f"{time_s:.2f} s" if time_s is not None else \
        f"{record['end_reason']}, {1e3 * record['final_position_error_m']:.1f} mm"
    return f"{record['outcome']} ({detail})"


if __name__ == "__main__":
    raise SystemExit(main())
