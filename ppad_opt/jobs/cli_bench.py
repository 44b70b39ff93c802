"""`ppad bench data|eval|model|overfit|refine [--out out/bench] [--overwrite]`: `ppad bench`.

Each benchmark's result files under `--out` (`bench.bench_outputs`) follow the output rule
(`jobs.checks.output`); the bench caches it builds there once are reused by every benchmark.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from ppad_opt.jobs.checks import int_at_least, output

__all__ = ["add_bench_parser", "bench_parser", "cmd_bench"]

_HELP = "benchmarks, printed as ratios against named baselines"


def add_bench_parser(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add the `bench` subcommand (handler `cmd_bench` in `func`), for `ppad --help`."""
    _add_arguments(subparsers.add_parser("bench", help=_HELP))


def bench_parser() -> argparse.ArgumentParser:
    """The `ppad bench` parser on its own, for `parse_intermixed_args` (the overfit overrides
    may come after the flags, which a subcommand's parser cannot do)."""
    p = argparse.ArgumentParser(prog="ppad bench", description=_HELP)
    _add_arguments(p)
    return p


def _add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("what", choices=["closedloop", "data", "eval", "model", "overfit", "refine"])
    p.add_argument("--out", default="out/bench", help="results folder (bench caches are reused)")
    p.add_argument("--overwrite", action="store_true", help="replace this benchmark's results")
    p.add_argument("--scenes", type=int_at_least(1), default=2,
                   help="data: demo-size scenes; closedloop: demo val scenarios")  # fmt: skip
    p.add_argument("--data", type=Path, help="eval/refine: a cache (default: bench preset's val)")
    p.add_argument("--samples", type=int_at_least(1),
                   help="eval: records to score (6019); refine: plans (300)")  # fmt: skip
    p.add_argument(
        "--cpu", type=int_at_least(0), help="refine, closedloop: pin the process to this core"
    )
    p.add_argument("--nlp-samples", type=int_at_least(0), default=10,
                   help="refine: bicycle NLP on the first N")  # fmt: skip
    p.add_argument("--minutes", type=float, default=30.0,
                   help="overfit: training time limit [min]")  # fmt: skip
    p.add_argument("--eval-every", type=int_at_least(1), default=200,
                   help="overfit: optimizer steps between evaluations")  # fmt: skip
    p.add_argument("overrides", nargs="*", metavar="key=value",
                   help="overfit: config overrides (after the benchmark's own)")  # fmt: skip
    p.set_defaults(func=cmd_bench)


def cmd_bench(args: argparse.Namespace) -> int:
    """Check the benchmark's outputs, then run it (`bench.run_bench`)."""
    from ppad_opt.jobs.bench import bench_outputs, run_bench

    if args.overrides and args.what != "overfit":
        raise ValueError(f"key=value overrides are for `ppad bench overfit`, not {args.what}")
    for path, kind in bench_outputs(args.what, Path(args.out)):
        output(path, args.overwrite, kind=kind, inputs={"--data": args.data})
    return run_bench(args.what, Path(args.out), args)
