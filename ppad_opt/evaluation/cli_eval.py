"""`ppad eval --data CACHE --plans P.jsonl [P2.jsonl ...] --out DIR`: the `eval` subcommand.

Several plans files go to `--out/<name>` each (so their names must differ) and are all read and
validated before the first is scored: a bad one is named (`--plans B.jsonl: ...`) and nothing
is written. `--out` follows the output rule (`jobs.checks.output`); in one process the results
folder is assembled under a temporary name and swapped in whole (`atomic_directory`), so an
interrupted run leaves the old results as they were. Under torchrun rank 0 writes the files
into `--out` directly (every rank must see the same folder).
"""

from __future__ import annotations

import argparse
import contextlib
import os
from pathlib import Path

from ppad_opt.atomic import atomic_directory
from ppad_opt.config import apply_overrides, load_config
from ppad_opt.jobs.checks import OVERWRITE_HELP, input_file, naming_plans, output

__all__ = ["add_eval_parser", "cmd_eval"]


def add_eval_parser(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add the `eval` subcommand (handler `cmd_eval` in `func`)."""
    p = subparsers.add_parser("eval", help="nuScenes planning metrics, every convention, one table")
    p.add_argument("--data", required=True, help="the cache the plans were made on")
    p.add_argument("--plans", required=True, nargs="+", help="one or more plans files")
    p.add_argument("--out", required=True, help="results directory (metrics.json, CSV)")
    p.add_argument("--config", help="a MetricsConfig YAML (default: configs/metrics.yaml)")
    p.add_argument("--skip-invalid", action="store_true", help="drop and count bad samples")
    p.add_argument("--overwrite", action="store_true", help=OVERWRITE_HELP)
    p.add_argument("overrides", nargs="*", metavar="key=value")
    p.set_defaults(func=cmd_eval)


def _plans_files(paths: list[str]) -> list[Path]:
    """The --plans files, each an existing file, no two with the same name (results folder)."""
    files = [input_file(p, "--plans", "a plans file (JSON Lines)") for p in paths]
    by_stem: dict[str, Path] = {}
    for p in files:
        if p.stem in by_stem:
            raise ValueError(
                f"--plans {by_stem[p.stem]} and {p} have the same name {p.stem!r}: the "
                "results of each go to --out/<name>; rename one"
            )
        by_stem[p.stem] = p
    return files


def cmd_eval(args: argparse.Namespace) -> int:
    """Score every plans file, print one table (rank 0 of a torchrun launch); returns 0."""
    from ppad_opt.data.cache import open_cache
    from ppad_opt.evaluation.evaluate import evaluate
    from ppad_opt.evaluation.tables import compare_tables, format_tables
    from ppad_opt.metrics.metrics_config import MetricsConfig
    from ppad_opt.plans.format import read_plans
    from ppad_opt.plans.validation import validate_plans

    files = _plans_files(args.plans)
    out = Path(args.out)
    for p in files:
        inputs = {"--plans": p, "--data": args.data, "--config": args.config}
        out = output(args.out, args.overwrite, kind="dir", inputs=inputs)
    cfg = load_config(args.config, MetricsConfig) if args.config else MetricsConfig()
    cfg = apply_overrides(cfg, args.overrides)
    cache = open_cache(args.data)
    if len(files) > 1:  # a bad file is named before any result is written
        for p in files:
            with naming_plans(p):
                validate_plans(*read_plans(p), cache, skip_invalid=args.skip_invalid)
    distributed = int(os.environ.get("WORLD_SIZE", "1")) > 1
    results = {}
    swap = contextlib.nullcontext(out) if distributed else atomic_directory(out, overwrite=True)
    with swap as folder:
        for p in files:
            target = folder if len(files) == 1 else folder / p.stem
            with naming_plans(p):
                results[p.stem] = evaluate(cache, p, target, cfg, skip_invalid=args.skip_invalid)
    first = next(iter(results.values()))
    if first.rank == 0:
        print(format_tables(first) if len(results) == 1 else compare_tables(results))
        print(f"results: {out}")
    return 0
