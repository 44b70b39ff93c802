"""The `ppad` command: one entry point, one subcommand per job (see README.md)."""

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from ppad_opt.config import ConfigError, apply_overrides, load_config
from ppad_opt.world.world_config import WorldConfig


def _world_config(args: argparse.Namespace) -> WorldConfig:
    from ppad_opt.world.presets import preset

    cfg = load_config(args.config, WorldConfig) if args.config else preset(args.preset)
    return apply_overrides(cfg, args.overrides)


def cmd_world(args: argparse.Namespace) -> int:
    from ppad_opt.world.generate import generate_world

    cfg = _world_config(args)
    stats = generate_world(cfg, args.seed, Path(args.out), overwrite=args.overwrite)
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
    from ppad_opt.pipeline import plan
    from ppad_opt.planners import make_planner

    if (args.planner is None) == (args.checkpoint is None):
        raise ValueError("give exactly one of --planner NAME or --checkpoint CKPT")
    planner = make_planner(name=args.planner, checkpoint=args.checkpoint, device=args.device)
    cache = open_cache(args.data)
    out = plan(cache, planner, args.out)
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
) -> int:
    from ppad_opt.refine_pipeline import refine_plans
    from refine.config import RefineConfig

    cfg = load_config(config, RefineConfig) if config else RefineConfig()
    cfg = apply_overrides(cfg, overrides)
    s = refine_plans(cache, plans, out, cfg, obstacles, workers)  # type: ignore[arg-type]
    statuses = ", ".join(f"{k} {v}" for k, v in sorted(s.status_counts.items()))
    print(
        f"refined {s.samples} plans in {s.wall_s:.1f} s ({workers} process(es)): "
        f"median {s.median_ms:.2f} ms, p95 {s.p95_ms:.2f} ms per sample; fallback "
        f"{100 * s.fallback_rate:.1f}%; status: {statuses}"
    )
    print(f"wrote {s.plans_path} and {s.report_path}")
    return 0


def cmd_eval(args: argparse.Namespace) -> int:
    from ppad_opt.data.cache import open_cache
    from ppad_opt.eval_report import compare_tables, format_tables
    from ppad_opt.evaluate import evaluate
    from ppad_opt.metrics.metrics_config import MetricsConfig

    cfg = load_config(args.config, MetricsConfig) if args.config else MetricsConfig()
    cfg = apply_overrides(cfg, args.overrides)
    cache = open_cache(args.data)
    out = Path(args.out)
    results = {}
    for plans in args.plans:
        target = out if len(args.plans) == 1 else out / Path(plans).stem
        res = evaluate(cache, plans, target, cfg, skip_invalid=args.skip_invalid)
        results[Path(plans).stem] = res
    first = next(iter(results.values()))
    if first.rank == 0:
        print(format_tables(first) if len(results) == 1 else compare_tables(results))
        print(f"results: {out}")
    return 0


def cmd_refine(args: argparse.Namespace) -> int:
    from ppad_opt.data.cache import open_cache

    cache = open_cache(args.data)
    return _refine_and_report(
        cache, Path(args.plans), Path(args.out), args.config, args.overrides, args.obstacles,
        args.workers,
    )  # fmt: skip


def cmd_demo(args: argparse.Namespace) -> int:
    from ppad_opt.demo import run_demo

    return run_demo(Path(args.out), seed=args.seed, overwrite=args.overwrite)


def cmd_bench(args: argparse.Namespace) -> int:
    from ppad_opt.bench import run_bench

    return run_bench(args.what, Path(args.out), args)


def cmd_report(args: argparse.Namespace) -> int:
    from ppad_opt.eval_report import format_tables
    from ppad_opt.metrics.metrics_config import MetricsConfig
    from ppad_opt.report import build_report

    cfg = load_config(args.config, MetricsConfig) if args.config else MetricsConfig()
    res = build_report(args.data, args.plans, args.out, cfg, worst=args.worst)
    print(format_tables(res.evaluation))
    print(f"report: {res.html} (also {res.markdown.name}, {res.samples_csv.name}, "
          f"{len(res.images)} PNGs in {res.out_dir})")  # fmt: skip
    return 0


def cmd_export(args: argparse.Namespace) -> int:
    from learned.export import export_checkpoint

    out = export_checkpoint(args.checkpoint, args.out, command=args.command)
    print(f"wrote {out} ({out.stat().st_size / 1e6:.1f} MB, model and config only)")
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="ppad", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("world", help="write a procedural nuScenes-format dataroot")
    p.add_argument("--out", required=True, help="dataroot directory to create")
    src = p.add_mutually_exclusive_group()
    src.add_argument("--preset", default="demo", help="tiny | demo | bench (default: demo)")
    src.add_argument("--config", help="a WorldConfig YAML file instead of a preset")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--overwrite", action="store_true", help="replace an existing dataroot")
    p.add_argument("overrides", nargs="*", metavar="key=value", help="config overrides")
    p.set_defaults(func=cmd_world)

    p = sub.add_parser("convert", help="nuScenes dataroot -> cached SampleRecords")
    p.add_argument("--dataroot", required=True)
    p.add_argument("--version", required=True, help="v1.0-mini | v1.0-trainval")
    p.add_argument("--out", required=True, help="cache directory to create")
    p.add_argument("--split", choices=["train", "val"], help="default: every scene")
    p.add_argument("--config", help="a ConvertConfig YAML (default: configs/data/convert.yaml)")
    p.add_argument("--overwrite", action="store_true")
    p.add_argument("overrides", nargs="*", metavar="key=value")
    p.set_defaults(func=cmd_convert)

    p = sub.add_parser("summary", help="print what a converted cache contains")
    p.add_argument("caches", nargs="+")
    p.set_defaults(func=cmd_summary)

    from learned.train import add_train_arguments  # builds the parser without importing torch

    p = sub.add_parser("train", help="train a model (plain, or under torchrun for DDP)")
    add_train_arguments(p)

    p = sub.add_parser("plan", help="write a plans file (JSON Lines) for every sample of a cache")
    p.add_argument("--data", required=True, help="a cache written by ppad convert")
    who = p.add_mutually_exclusive_group()
    who.add_argument("--planner", help="gt | constant-velocity | go-straight")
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
    p.add_argument("--workers", type=int, default=1, help="--refine: processes")
    p.set_defaults(func=cmd_plan)

    p = sub.add_parser("eval", help="nuScenes planning metrics, every convention, one table")
    p.add_argument("--data", required=True, help="the cache the plans were made on")
    p.add_argument("--plans", required=True, nargs="+", help="one or more plans files")
    p.add_argument("--out", required=True, help="results directory (metrics.json, CSV)")
    p.add_argument("--config", help="a MetricsConfig YAML (default: configs/metrics.yaml)")
    p.add_argument("--skip-invalid", action="store_true", help="drop and count bad samples")
    p.add_argument("overrides", nargs="*", metavar="key=value")
    p.set_defaults(func=cmd_eval)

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
    p.add_argument("--workers", type=int, default=1, help="processes (2 for large files)")
    p.add_argument("--config", help="a RefineConfig YAML (default: configs/refine.yaml)")
    p.add_argument("overrides", nargs="*", metavar="key=value")
    p.set_defaults(func=cmd_refine)

    p = sub.add_parser("demo", help="the end-to-end demo on the embedded demo world")
    p.add_argument("--out", default="out/demo")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--overwrite", action="store_true", help="regenerate everything")
    p.set_defaults(func=cmd_demo)

    p = sub.add_parser("report", help="the constraint-violation report, raw vs refined")
    p.add_argument("--data", required=True, help="the cache the plans were made on")
    p.add_argument("--plans", required=True, help="a plans file (raw, or raw + refined)")
    p.add_argument("--out", required=True, help="report folder (CSV, Markdown, HTML, PNGs)")
    p.add_argument("--config", help="a MetricsConfig YAML (default: configs/metrics.yaml)")
    p.add_argument("--worst", type=int, default=6, help="BEV pictures of the N worst samples")
    p.set_defaults(func=cmd_report)

    from ppad_opt.viz.cli_viz import add_viz_parser  # matplotlib is imported when it runs

    add_viz_parser(sub)

    p = sub.add_parser("export", help="slim a training checkpoint for shipping and planning")
    p.add_argument("--checkpoint", required=True, help="a checkpoint (.pt) or run directory")
    p.add_argument("--out", required=True, help="the file to write")
    p.add_argument("--command", help="how it was trained (default: the command it recorded)")
    p.set_defaults(func=cmd_export)

    p = sub.add_parser("bench", help="benchmarks, printed as ratios against named baselines")
    p.add_argument("what", choices=["data", "eval", "model", "refine"])
    p.add_argument("--out", default="out/bench")
    p.add_argument("--scenes", type=int, default=2, help="data: demo-size scenes to generate")
    p.add_argument("--data", type=Path, help="eval/refine: a cache (default: bench preset's val)")
    p.add_argument("--samples", type=int, help="eval: records to score (6019); refine: plans (300)")
    p.add_argument("--cpu", type=int, help="refine: pin the process to this core")
    p.add_argument("--nlp-samples", type=int, default=10, help="refine: bicycle NLP on the first N")
    p.set_defaults(func=cmd_bench)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the `ppad` console script."""
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv[:1] == ["train"]:  # its own parser: --resume may follow the key=value overrides
        from learned.train import main as train_main

        return train_main(argv[1:])
    args = build_parser().parse_args(argv)
    try:
        return int(args.func(args))
    except (ConfigError, FileExistsError, FileNotFoundError, ValueError) as exc:
        print(f"ppad {args.command}: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
