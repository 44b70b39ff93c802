"""The `ppad` command: one entry point, one subcommand per job (see README.md).

Every command checks its flags, inputs and outputs before it starts (`jobs.checks`): an output
that exists is refused unless `--overwrite` is given, and no command writes over one of its own
inputs. An error is one line on stderr and exit status 2; Ctrl-C is one line and status 130.
"""

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from ppad_opt.config import ConfigError, apply_overrides, load_config
from ppad_opt.jobs.checks import (
    OVERWRITE_HELP,
    error_message,
    input_file,
    int_at_least,
    naming_plans,
    output,
    refine_csv,
)
from ppad_opt.world.world_config import WorldConfig


def _world_config(args: argparse.Namespace) -> WorldConfig:
    from ppad_opt.world.presets import preset

    cfg = load_config(args.config, WorldConfig) if args.config else preset(args.preset)
    return apply_overrides(cfg, args.overrides)


def cmd_world(args: argparse.Namespace) -> int:
    from ppad_opt.world.generate import generate_world

    out = output(args.out, args.overwrite, kind="dir", inputs={"--config": args.config})
    cfg = _world_config(args)
    stats = generate_world(cfg, args.seed, out, overwrite=args.overwrite)
    print(
        f"wrote {stats.dataroot} ({cfg.version}, {cfg.location}): {stats.scenes} scenes, "
        f"{stats.samples} samples in {stats.simulate_s + stats.export_s:.1f} s "
        f"({stats.samples_per_s:.1f} samples/s)"
    )
    return 0


def devkit_split(version: str, split: str | None) -> str | None:
    """`train`/`val` -> the devkit split of that version (`mini_train` for v1.0-mini)."""
    if split is None:
        return None
    return f"mini_{split}" if version.endswith("mini") and split in ("train", "val") else split


def cmd_convert(args: argparse.Namespace) -> int:
    from ppad_opt.data.convert_config import ConvertConfig
    from ppad_opt.data.converter import convert

    inputs = {"--dataroot": args.dataroot, "--config": args.config}
    output(args.out, args.overwrite, kind="dir", inputs=inputs)
    cfg = load_config(args.config, ConvertConfig) if args.config else ConvertConfig()
    cfg = apply_overrides(cfg, args.overrides)
    stats = convert(
        args.dataroot, args.version, args.out, split=devkit_split(args.version, args.split),
        cfg=cfg, overwrite=args.overwrite,
    )  # fmt: skip
    print(
        f"wrote {args.out}: {stats.samples} samples from {stats.scenes} scenes, "
        f"{stats.agents} agents, {stats.map_vectors} map vectors in {stats.seconds:.1f} s "
        f"({stats.convert_samples_per_s:.0f} samples/s after {stats.load_seconds:.1f} s loading)"
    )
    return 0


def cmd_summary(args: argparse.Namespace) -> int:
    from ppad_opt.data.cache import open_cache
    from ppad_opt.data.summary import dataset_summary, format_summary

    for path in args.caches:
        summary = dataset_summary(open_cache(path))
        print(format_summary(summary, title=str(path)))
    return 0


def cmd_plan(args: argparse.Namespace) -> int:
    from ppad_opt.data.cache import open_cache
    from ppad_opt.jobs.plan import plan
    from ppad_opt.planners import make_planner

    if (args.planner is None) == (args.checkpoint is None):
        raise ValueError("give exactly one of --planner NAME or --checkpoint CKPT")
    inputs = {"--data": args.data, "--checkpoint": args.checkpoint,
              "--refine-config": args.refine_config}  # fmt: skip
    out = output(args.out, args.overwrite, inputs=inputs)
    if args.refine:
        output(refine_csv(out), args.overwrite, inputs=inputs)
    planner = make_planner(name=args.planner, checkpoint=args.checkpoint, device=args.device)
    cache = open_cache(args.data)
    out = plan(cache, planner, out)
    print(f"wrote {out}")
    if args.refine:
        workers = args.workers
        return _refine_and_report(cache, out, out, args.refine_config, [], "predicted", workers)
    return 0


def _refine_and_report(
    cache: Any,
    plans: Path,
    out: Path,
    config: str | None,
    overrides: list[str],
    obstacles: str,
    workers: int,
    skip_invalid: bool = False,
    skip_flag: str | None = None,
) -> int:
    """Refine, then print what the written file holds: its statuses as `ppad eval` counts
    them (`jobs.refine.RefineRunSummary`), and the samples --skip-invalid dropped."""
    from ppad_opt.jobs.refine import refine_plans
    from refine.config import RefineConfig

    cfg = load_config(config, RefineConfig) if config else RefineConfig()
    cfg = apply_overrides(cfg, overrides)
    s = refine_plans(
        cache, plans, out, cfg, obstacles, workers,  # type: ignore[arg-type]
        skip_invalid=skip_invalid, skip_flag=skip_flag,
    )  # fmt: skip
    statuses = "; ".join(f"{v} {k}" for k, v in s.status_counts.items())
    print(
        f"refined {s.samples} plans in {s.wall_s:.1f} s ({workers} process(es)): "
        f"median {s.median_ms:.2f} ms, p95 {s.p95_ms:.2f} ms per sample; fallback "
        f"{100 * s.fallback_rate:.1f}% ({s.fallbacks}); status: {statuses}"
    )
    if s.skipped:
        print(f"skipped {s.skipped} invalid samples (not written): {s.skipped_reasons}")
    print(f"wrote {s.plans_path} and {s.report_path}")
    return 0


def cmd_refine(args: argparse.Namespace) -> int:
    from ppad_opt.data.cache import open_cache

    plans = input_file(args.plans, "--plans", "a plans file (JSON Lines)")
    inputs = {"--plans": plans, "--data": args.data, "--config": args.config,
              f"{refine_csv(plans)} (the refine report of --plans)": refine_csv(plans)}  # fmt: skip
    out = output(args.out, args.overwrite, inputs=inputs)
    output(refine_csv(out), args.overwrite, inputs=inputs)
    cache = open_cache(args.data)
    with naming_plans(plans):
        return _refine_and_report(
            cache, plans, out, args.config, args.overrides, args.obstacles,
            args.workers, skip_invalid=args.skip_invalid, skip_flag="--skip-invalid",
        )  # fmt: skip


def cmd_plans_import(args: argparse.Namespace) -> int:
    from ppad_opt.plans.format import PlanFlags
    from ppad_opt.plans.importer import default_flags, import_plans

    flags = default_flags(args.format)
    ego = flags.ego_status_in_bev, flags.ego_status_in_planner
    if args.ego_status is not None:
        ego = "bev" in args.ego_status, "planner" in args.ego_status
    flags = PlanFlags(*ego, command_source=args.command_source or flags.command_source)
    s = import_plans(
        args.data, args.in_path, args.out, args.format, planner=args.planner, flags=flags,
        overwrite=args.overwrite,
    )  # fmt: skip
    f = s.header.flags
    print(
        f"wrote {s.path}: {s.samples} plans of {s.header.producer.planner!r} "
        f"({s.commands_from_cache} commands from the cache); ego status in BEV "
        f"{f.ego_status_in_bev}, in planner {f.ego_status_in_planner}, command source "
        f"{f.command_source} (set with --ego-status / --command-source)"
    )
    return 0


def cmd_demo(args: argparse.Namespace) -> int:
    from ppad_opt.jobs.demo import run_demo

    return run_demo(Path(args.out), seed=args.seed, overwrite=args.overwrite)


def cmd_export(args: argparse.Namespace) -> int:
    from learned.training.checkpoint import latest_checkpoint
    from learned.training.export import export_checkpoint

    src = latest_checkpoint(args.checkpoint)
    if src is None:
        raise FileNotFoundError(f"--checkpoint: no checkpoint at {args.checkpoint}")
    out = output(args.out, args.overwrite, inputs={"--checkpoint": src})
    out = export_checkpoint(src, out, command=args.command)
    print(f"wrote {out} ({out.stat().st_size / 1e6:.1f} MB, model and config only)")
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="ppad", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("world", help="write a procedural nuScenes-format dataroot")
    p.add_argument("--out", required=True, help="dataroot directory to create")
    src = p.add_mutually_exclusive_group()
    src.add_argument(
        "--preset", default="demo", help="tiny | demo | bench | train40 (default: demo)"
    )
    src.add_argument("--config", help="a WorldConfig YAML file instead of a preset")
    p.add_argument("--seed", type=int_at_least(0), default=0)
    p.add_argument("--overwrite", action="store_true", help="replace an existing dataroot")
    p.add_argument("overrides", nargs="*", metavar="key=value", help="config overrides")
    p.set_defaults(func=cmd_world)

    p = sub.add_parser("convert", help="nuScenes dataroot -> cached SampleRecords")
    p.add_argument("--dataroot", required=True)
    p.add_argument("--version", required=True, help="v1.0-mini | v1.0-trainval")
    p.add_argument("--out", required=True, help="cache directory to create")
    p.add_argument("--split", choices=["train", "val"], help="default: every scene")
    p.add_argument("--config", help="a ConvertConfig YAML (default: configs/data/convert.yaml)")
    p.add_argument("--overwrite", action="store_true", help="replace an existing cache")
    p.add_argument("overrides", nargs="*", metavar="key=value")
    p.set_defaults(func=cmd_convert)

    p = sub.add_parser("summary", help="print what a converted cache contains")
    p.add_argument("caches", nargs="+")
    p.set_defaults(func=cmd_summary)

    from learned.training.train import (
        add_train_arguments,  # builds the parser without importing torch
    )

    p = sub.add_parser("train", help="train a model (plain, or under torchrun for DDP)")
    add_train_arguments(p)

    p = sub.add_parser("plan", help="write a plans file (JSON Lines) for every sample of a cache")
    p.add_argument("--data", required=True, help="a cache written by ppad convert")
    who = p.add_mutually_exclusive_group()
    who.add_argument("--planner", help="gt | constant-velocity | go-straight | pdm-closed")
    who.add_argument("--checkpoint", help="a checkpoint (.pt) or training run directory")
    p.add_argument("--device", default="cpu")
    p.add_argument("--out", required=True, help="plans file to write")
    p.add_argument(
        "--refine",
        action="store_true",
        help="also refine every plan with the OSQP layer against the plans' own forecasts "
        "(writes ego_plan_refined into --out and <out>.refine.csv)",
    )
    p.add_argument("--refine-config", help="a RefineConfig YAML (default: configs/refine.yaml)")
    p.add_argument("--workers", type=int_at_least(1), default=1, help="--refine: processes")
    p.add_argument("--overwrite", action="store_true", help=OVERWRITE_HELP)
    p.set_defaults(func=cmd_plan)

    from ppad_opt.evaluation.cli_eval import add_eval_parser

    add_eval_parser(sub)

    p = sub.add_parser("refine", help="refine the plans of a plans file with the OSQP layer")
    p.add_argument("--plans", required=True, help="plans file to refine")
    p.add_argument("--data", required=True, help="the cache the plans were made on")
    p.add_argument("--out", required=True, help="plans file to write (+ <out>.refine.csv)")
    p.add_argument(
        "--obstacles",
        choices=["predicted", "gt"],
        default="predicted",
        help="the plans' agent forecasts, or ground-truth futures (testing)",
    )
    p.add_argument("--workers", type=int_at_least(1), default=1,
                   help="processes (2 for large files)")  # fmt: skip
    p.add_argument("--overwrite", action="store_true", help=OVERWRITE_HELP)
    p.add_argument("--config", help="a RefineConfig YAML (default: configs/refine.yaml)")
    p.add_argument(
        "--skip-invalid", action="store_true", help="drop (do not write) and count bad samples"
    )
    p.add_argument("overrides", nargs="*", metavar="key=value")
    p.set_defaults(func=cmd_refine)

    p = sub.add_parser("plans", help="plans files of other planners")
    plans_sub = p.add_subparsers(dest="plans_command", required=True)
    p = plans_sub.add_parser(
        "import", help="wrap a foreign plans file in a header for a cache and validate it"
    )
    p.add_argument("--data", required=True, help="the cache the plans were made on")
    p.add_argument("--in", dest="in_path", required=True, help="the foreign plans file")
    p.add_argument("--out", required=True, help="plans file to write")
    p.add_argument(
        "--format",
        choices=["jsonl", "vad"],
        default="jsonl",
        help="jsonl: sample_token, ego_plan (6 x 2, absolute, LiDAR frame), optional command; "
        "vad: VAD's results_nusc.pkl / .json (plan_results)",
    )
    p.add_argument("--planner", help="name in tables (default: vad, or the stem of --in)")
    p.add_argument(
        "--ego-status",
        choices=["none", "bev", "planner", "bev+planner"],
        help="where the planner used ego status (default: none; vad: bev, as VAD's configs)",
    )
    p.add_argument("--command-source", choices=["gt", "predicted", "none"], help="default: gt")
    p.add_argument("--overwrite", action="store_true", help="replace an existing --out")
    p.set_defaults(func=cmd_plans_import)

    p = sub.add_parser("demo", help="the end-to-end demo on the embedded demo world")
    p.add_argument("--out", default="out/demo")
    p.add_argument("--seed", type=int_at_least(0), default=0)
    p.add_argument("--overwrite", action="store_true", help="regenerate everything")
    p.set_defaults(func=cmd_demo)

    from ppad_opt.report.cli_report import add_report_parser

    add_report_parser(sub)

    from ppad_opt.viz.cli_viz import add_viz_parser  # matplotlib is imported when it runs

    add_viz_parser(sub)

    p = sub.add_parser("export", help="slim a training checkpoint for shipping and planning")
    p.add_argument("--checkpoint", required=True, help="a checkpoint (.pt) or run directory")
    p.add_argument("--out", required=True, help="the file to write")
    p.add_argument("--command", help="how it was trained (default: the command it recorded)")
    p.add_argument("--overwrite", action="store_true", help=OVERWRITE_HELP)
    p.set_defaults(func=cmd_export)

    from ppad_opt.ablate.cli_ablate import add_ablate_parser
    from ppad_opt.closedloop.cli_closedloop import add_closedloop_parser
    from ppad_opt.jobs.cli_bench import add_bench_parser

    add_bench_parser(sub)
    add_closedloop_parser(sub)
    add_ablate_parser(sub)
    return parser


def _run(argv: list[str]) -> int:
    if argv[:1] == ["train"]:  # its own parser: --resume may follow the key=value overrides
        from learned.training.train import main as train_main

        return train_main(argv[1:])
    if argv[:1] == ["bench"]:  # its own parser: key=value overrides may follow the flags
        from ppad_opt.jobs.cli_bench import bench_parser

        args = bench_parser().parse_intermixed_args(argv[1:])
    else:
        args = build_parser().parse_args(argv)
    try:
        return int(args.func(args))
    except (ConfigError, OSError, ValueError) as exc:  # argv[0]: `export --command` hides it
        print(f"ppad {argv[0]}: error: {error_message(exc)}", file=sys.stderr)
        return 2


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the `ppad` console script: the command's status; 2 on bad input (one
    line on stderr), 130 on Ctrl-C (one line; atomic writes leave no partial output)."""
    argv = list(sys.argv[1:] if argv is None else argv)
    try:
        return _run(argv)
    except KeyboardInterrupt:
        _close_progress_bars()  # the line is the message's, not the end of a bar's
        name = f"ppad {argv[0]}" if argv else "ppad"
        print(f"{name}: interrupted", file=sys.stderr)
        return 130


def _close_progress_bars() -> None:
    """Close the tqdm bars an interrupt left open: each ends its line, so a message printed
    next starts on its own line (otherwise it lands after the bar's last redraw)."""
    from tqdm import tqdm

    for bar in list(getattr(tqdm, "_instances", ())):
        bar.close()


if __name__ == "__main__":
    sys.exit(main())
