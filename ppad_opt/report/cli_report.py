"""`ppad report`: the subcommand (flags, checks, what it prints).

Two parts, either or both: the open-loop constraint-violation report of a plans file
(`--data CACHE --plans P.jsonl`, the two together) and the closed-loop part of a
`ppad closedloop` output folder (`--closedloop RUN`); with `--closedloop` alone the report is
the closed-loop part alone. `--closedloop` is an input: `--out` may not be it or hold it.
Everything is checked before any work starts (`jobs.checks`).
"""

from __future__ import annotations

import argparse
from pathlib import Path

from ppad_opt.jobs.checks import int_at_least, output

__all__ = ["add_report_parser", "cmd_report"]

DEFAULT_WORST = 6


def add_report_parser(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add the `report` subcommand (handler `cmd_report` in `func`)."""
    p = subparsers.add_parser(
        "report", help="the constraint-violation report, raw vs refined (open and closed loop)"
    )
    p.add_argument("--data", help="the cache the plans were made on (with --plans)")
    p.add_argument("--plans", help="a plans file, raw or raw + refined (with --data)")
    p.add_argument(
        "--closedloop", metavar="RUN", help="a `ppad closedloop` output folder: its part"
    )
    p.add_argument("--out", required=True, help="report folder (CSV, Markdown, HTML, PNGs)")
    p.add_argument("--config", help="a MetricsConfig YAML (default: configs/metrics.yaml)")
    p.add_argument(
        "--worst",
        type=int_at_least(0),
        help=f"BEV pictures of the N worst samples (default {DEFAULT_WORST})",
    )
    p.add_argument("--overwrite", action="store_true", help="replace an existing report folder")
    p.add_argument("--skip-invalid", action="store_true", help="drop and count bad samples")
    p.set_defaults(func=cmd_report)


def _check_flags(args: argparse.Namespace) -> None:
    if (args.data is None) != (args.plans is None):
        given, missing = ("--data", "--plans") if args.plans is None else ("--plans", "--data")
        raise ValueError(f"{given} needs {missing}: the open-loop part takes both")
    if args.data is None and args.closedloop is None:
        raise ValueError("give --data CACHE --plans P.jsonl, --closedloop RUN, or both")
    if args.data is None:
        open_loop = {"--config": args.config, "--worst": args.worst,
                     "--skip-invalid": args.skip_invalid or None}  # fmt: skip
        for flag, value in open_loop.items():
            if value is not None:
                raise ValueError(f"{flag} is for the open-loop part: it needs --data and --plans")


def cmd_report(args: argparse.Namespace) -> int:
    """Check flags, inputs and the output, write the report, print where it is; returns 0."""
    from ppad_opt.closedloop.cli_closedloop import format_table
    from ppad_opt.jobs.checks import input_file, naming_plans
    from ppad_opt.report.build import build_closedloop_report, build_report
    from ppad_opt.report.closedloop_part import read_closedloop_run

    _check_flags(args)
    run = None if args.closedloop is None else Path(args.closedloop)
    if run is not None:
        read_closedloop_run(run)  # not a run folder: one line naming --closedloop
    if args.data is None:
        assert run is not None
        out = output(args.out, args.overwrite, kind="dir", inputs={"--closedloop": run})
        alone = build_closedloop_report(run, out)
        print(format_table(read_closedloop_run(run).summary))
        part = alone.part
        videos = f", {len(part.videos)} mp4(s)" if part.videos else ""
        print(f"report: {alone.html} (also {alone.markdown.name}, {len(part.images)} PNG(s)"
              f"{videos} in {alone.out_dir})")  # fmt: skip
        if part.mp4_message:
            print(f"no mp4s: {part.mp4_message}")
        return 0
    from ppad_opt.config import load_config
    from ppad_opt.evaluation.tables import format_tables
    from ppad_opt.metrics.metrics_config import MetricsConfig

    plans = input_file(args.plans, "--plans", "a plans file (JSON Lines)")
    inputs = {"--plans": plans, "--data": args.data, "--config": args.config, "--closedloop": run}
    out = output(args.out, args.overwrite, kind="dir", inputs=inputs)
    cfg = load_config(args.config, MetricsConfig) if args.config else MetricsConfig()
    worst = DEFAULT_WORST if args.worst is None else args.worst
    with naming_plans(plans):
        res = build_report(
            args.data, plans, out, cfg, worst=worst, skip_invalid=args.skip_invalid,
            closedloop=run,
        )  # fmt: skip
    print(format_tables(res.evaluation))
    if res.closedloop is not None and run is not None:
        print(format_table(read_closedloop_run(run).summary))
        if res.closedloop.mp4_message:
            print(f"no mp4s: {res.closedloop.mp4_message}")
    print(f"report: {res.html} (also {res.markdown.name}, {res.samples_csv.name}, "
          f"{len(res.images)} PNG(s) in {res.out_dir})")  # fmt: skip
    return 0
