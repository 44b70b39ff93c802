"""`ppad closedloop`: the subcommand (flags, checks, the console table)."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from ppad_opt.jobs.checks import OVERWRITE_HELP, int_at_least, output

__all__ = ["add_closedloop_parser", "cmd_closedloop", "format_table"]

DEFAULT_CONFIG = Path("configs/closedloop.yaml")
TABLE_COLUMNS: tuple[tuple[str, str, str], ...] = (
    ("score_nuplan", "nuPlan", "{:.3f}"),
    ("score_pdms", "PDMS", "{:.3f}"),
    ("route_completion", "route", "{:.3f}"),
    ("collision_at_fault_rate", "at-fault coll.", "{:.3f}"),
    ("collisions_per_km", "coll./km", "{:.2f}"),
    ("drivable_area_compliance", "DAC", "{:.3f}"),
    ("ego_is_comfortable", "comfort", "{:.3f}"),
    ("planner_failures", "plan fail", "{:d}"),
)


def add_closedloop_parser(
    subparsers: argparse._SubParsersAction[argparse.ArgumentParser],
) -> None:
    """Add the `closedloop` subcommand (handler `cmd_closedloop` in `func`)."""
    p = subparsers.add_parser(
        "closedloop", help="drive the val scenes with a planner, scored as nuPlan and NAVSIM score"
    )
    p.add_argument("--world-preset", required=True, choices=["tiny", "demo", "bench"])
    p.add_argument("--seed", type=int_at_least(0), default=0)
    who = p.add_mutually_exclusive_group(required=True)
    who.add_argument("--planner", help="expert | pdm-closed | constant-velocity | go-straight")
    who.add_argument("--checkpoint", help="a checkpoint (.pt) or training run directory")
    p.add_argument(
        "--non-reactive",
        action="store_true",
        help="the other agents replay the reference run instead of reacting",
    )
    p.add_argument(
        "--refine",
        action="store_true",
        help="also drive the refined variant: every plan refined in the loop",
    )
    p.add_argument(
        "--obstacles",
        choices=["predicted", "gt"],
        default="predicted",
        help="--refine: the planner's forecasts, or the true futures (upper bound)",
    )
    p.add_argument("--refine-config", help="--refine: a RefineConfig YAML (default: its defaults)")
    p.add_argument("--workers", type=int_at_least(1), default=1, help="processes")
    p.add_argument("--out", required=True, help="results folder to create")
    p.add_argument("--config", help=f"a ClosedLoopConfig YAML (default: {DEFAULT_CONFIG})")
    p.add_argument("--overwrite", action="store_true", help=OVERWRITE_HELP)
    p.add_argument("overrides", nargs="*", metavar="key=value", help="config overrides")
    p.set_defaults(func=cmd_closedloop)


def format_table(summary: dict[str, Any]) -> str:
    """The console table: one row per variant."""
    head = ["variant", *(label for _, label, _ in TABLE_COLUMNS)]
    rows = [head]
    for variant, values in summary["variants"].items():
        rows.append([variant, *(fmt.format(values[key]) for key, _, fmt in TABLE_COLUMNS)])
    widths = [max(len(r[c]) for r in rows) for c in range(len(head))]
    lines = ["  ".join(cell.rjust(w) for cell, w in zip(r, widths, strict=True)) for r in rows]
    title = (
        f"closed loop: {summary['planner']} on {summary['world']['preset']} seed "
        f"{summary['world']['seed']}, {len(summary['scenarios'])} scenarios, "
        f"agents {summary['agents']}"
    )
    return "\n".join([title, *lines])


def cmd_closedloop(args: argparse.Namespace) -> int:
    """Check flags and outputs, drive, write, print the table; returns 0."""
    from ppad_opt.closedloop.config import ClosedLoopConfig
    from ppad_opt.closedloop.job import ClosedLoopJob, run_job
    from ppad_opt.config import apply_overrides, load_config

    inputs = {
        "--checkpoint": args.checkpoint,
        "--config": args.config,
        "--refine-config": args.refine_config,
    }
    out = output(args.out, args.overwrite, kind="dir", inputs=inputs)
    if (args.obstacles != "predicted" or args.refine_config) and not args.refine:
        raise ValueError("--obstacles and --refine-config need --refine")
    refine_cfg = None
    if args.refine_config:
        from refine.config import RefineConfig

        refine_cfg = load_config(args.refine_config, RefineConfig)
    config = args.config or (DEFAULT_CONFIG if DEFAULT_CONFIG.is_file() else None)
    cfg = (
        load_config(config, ClosedLoopConfig, args.overrides)
        if config
        else apply_overrides(ClosedLoopConfig(), args.overrides)
    )
    job = ClosedLoopJob(
        world_preset=args.world_preset,
        seed=args.seed,
        planner=args.planner,
        checkpoint=args.checkpoint,
        reactive=not args.non_reactive,
        cfg=cfg,
        refine=args.refine,
        obstacles=args.obstacles,
        refine_config=refine_cfg,
    )
    summary = run_job(job, out, workers=args.workers, overwrite=args.overwrite)
    print(format_table(summary))
    print(f"wrote {out}/closedloop.json, per_scenario.csv, calls.csv, trajectories/")
    return 0
