"""`ppad bench data|eval|model|refine [--out out/bench] [--overwrite]`: the `bench` subcommand.

Each benchmark's result files under `--out` (`bench.bench_outputs`) follow the output rule
(`jobs.checks.output`); the bench caches it builds there once are reused by every benchmark.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from ppad_opt.jobs.checks import int_at_least, output

__all__ = ["add_bench_parser", "cmd_bench"]


def add_bench_parser(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add the `bench` subcommand (handler `cmd_bench` in `func`)."""
    p = subparsers.add_parser("bench", help="benchmarks, printed as ratios against named baselines")
    p.add_argument("what", choices=["closedloop", "data", "eval", "model", "refine"])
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
    p.set_defaults(func=cmd_bench)


def cmd_bench(args: argparse.Namespace) -> int:
    """Check the benchmark's outputs, then run it (`bench.run_bench`)."""
    from ppad_opt.jobs.bench import bench_outputs, run_bench

    for path, kind in bench_outputs(args.what, Path(args.out)):
        output(path, args.overwrite, kind=kind, inputs={"--data": args.data})
    return run_bench(args.what, Path(args.out), args)
