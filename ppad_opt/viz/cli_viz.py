"""`ppad viz`: bird's-eye-view PNGs of one sample or of a whole scene (plus an mp4).

    ppad viz --data CACHE [--plans PLANS.jsonl] (--sample TOKEN | --index I | --scene NAME)
             --out DIR [--mp4] [--camera] [--overwrite] [--no-progress]
    ppad viz --closedloop RUN --scene SCENARIO [--variant raw|refined] [--every 5]
             --out DIR [--mp4] [--overwrite]

The second form draws a closed-loop run (`ppad closedloop --out RUN`): the frames of one driven
scenario (`ppad_opt.viz.closedloop_frames`).

--out is a folder that may hold other pictures; a PNG (or mp4) that this run would write and
that exists already is refused before anything is drawn, unless --overwrite.

With --plans the file is validated against the cache (`validate_plans`, skip_invalid: a
sample whose plan is invalid is drawn without plans; plans of another dataset are an error),
and the waypoints of the raw / refined plans that collide with the predicted agents or the
GT boxes, or cross the curb, are crossed out (`plan_marks`). Errors are ValueErrors (PlansError,
CacheError), reported by the `ppad` entry point.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from ppad_opt.data.cache import Cache, open_cache
from ppad_opt.jobs.checks import OVERWRITE_HELP, input_file, int_at_least, output
from ppad_opt.plans.format import PlanRecord, read_plans
from ppad_opt.plans.validation import validate_plans
from ppad_opt.viz.camera import render_camera
from ppad_opt.viz.scene import (
    frame_filename,
    plan_marks,
    render_sample,
    render_scene,
    sample_index,
    scene_indices,
)

__all__ = ["add_viz_parser", "run_viz"]

USAGE = (
    "ppad viz --data CACHE [--plans PLANS.jsonl] (--sample TOKEN | --index I | --scene NAME) "
    "--out DIR [--mp4] [--camera] [--overwrite] [--no-progress]\n"
    "       ppad viz --closedloop RUN --scene SCENARIO [--variant raw|refined] [--every 5] "
    "--out DIR [--mp4] [--overwrite]"
)


def add_viz_parser(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add the `viz` subcommand (handler `run_viz` in `func`) to an argparse subparsers."""
    p = subparsers.add_parser(
        "viz", help="bird's-eye-view PNGs of a sample or a scene (and an mp4)", usage=USAGE
    )
    p.add_argument("--data", help="a cache written by ppad convert")
    p.add_argument("--closedloop", metavar="RUN", help="a `ppad closedloop` output folder")
    p.add_argument(
        "--variant",
        choices=["raw", "refined"],
        default="raw",
        help="--closedloop: which variant's drive",
    )
    p.add_argument(
        "--every",
        type=int_at_least(1),
        default=5,
        help="--closedloop: one frame every N 0.1 s steps (5: 2 Hz)",
    )
    p.add_argument("--plans", help="a plans file of that cache (plans, forecasts, map, marks)")
    which = p.add_mutually_exclusive_group(required=True)
    which.add_argument("--sample", metavar="TOKEN", help="one sample, by token")
    which.add_argument("--index", type=int, metavar="I", help="one sample, by cache index")
    which.add_argument(
        "--scene",
        metavar="NAME",
        help="every sample of a scene, in frame order (--closedloop: a scenario)",
    )
    p.add_argument("--out", required=True, help="directory for the PNGs (and the mp4)")
    p.add_argument("--mp4", action="store_true", help="--scene: also an mp4 (needs ffmpeg)")
    p.add_argument("--camera", action="store_true",
                   help="--sample / --index: also the plans projected into CAM_FRONT")  # fmt: skip
    p.add_argument("--overwrite", action="store_true", help=OVERWRITE_HELP)
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=run_viz)


def _load_plans(path: str, cache: Cache) -> tuple[dict[str, PlanRecord], int]:
    """The valid plans by token and the number of cache samples without one."""
    header, records = read_plans(path)
    report = validate_plans(header, records, cache, skip_invalid=True)
    return {r.sample_token: r for r in report.records}, report.skipped


def _marks(
    cache: Cache, indices: list[int], plans: dict[str, PlanRecord]
) -> dict[str, dict[str, np.ndarray]]:
    out = {}
    for i in indices:
        token = cache.tokens[i]
        if token in plans:
            out[token] = plan_marks(cache.record(i), plans[token])
    return out


def _targets(args: argparse.Namespace, cache: Cache, out: Path) -> tuple[list[int], list[Path]]:
    """The cache indices to draw and every file this run would write for them."""
    if args.scene is not None:
        indices = scene_indices(cache, args.scene)
        frames = [out / frame_filename(cache.record(i)) for i in indices]
        return indices, frames + ([out / f"{args.scene}.mp4"] if args.mp4 else [])
    if args.sample is not None:
        index = sample_index(cache, args.sample)
    elif not 0 <= args.index < len(cache):
        raise ValueError(f"--index {args.index} out of range: the cache has {len(cache)} samples")
    else:
        index = args.index
    png = out / frame_filename(cache.record(index))
    return [index], [png] + ([png.with_name(png.stem + "_cam.png")] if args.camera else [])


def run_viz(args: argparse.Namespace) -> int:
    """Render what `args` asks for (module docstring), print where it went; returns 0."""
    if args.closedloop is not None:
        return _run_closedloop_viz(args)
    if args.data is None:
        raise ValueError("give --data CACHE (or --closedloop RUN)")
    if args.mp4 and args.scene is None:
        raise ValueError("--mp4 needs --scene (an mp4 of one frame is not a video)")
    if args.plans:
        input_file(args.plans, "--plans", "a plans file (JSON Lines)")
    cache = open_cache(args.data)
    out = output(args.out, True, kind="dir")  # a folder (it may hold other pictures) or none
    indices, files = _targets(args, cache, out)
    for f in files:
        output(f, args.overwrite, inputs={"--data": args.data, "--plans": args.plans})
    plans: dict[str, PlanRecord] = {}
    if args.plans:
        plans, skipped = _load_plans(args.plans, cache)
        if skipped:
            print(f"{skipped} sample(s) have no valid plan in {args.plans}: drawn without plans")
    if args.scene is not None:
        res = render_scene(
            cache, args.scene, plans, out, mp4=args.mp4,
            marks_by_token=_marks(cache, indices, plans), progress=not args.no_progress,
        )  # fmt: skip
        print(f"wrote {len(res.frames)} frame(s) of {args.scene} to {out}")
        if res.mp4 is not None:
            print(f"wrote {res.mp4}")
        elif res.message:
            print(res.message)
        return 0
    index = indices[0]
    record = cache.record(index)
    plan = plans.get(record.sample_token)
    marks = _marks(cache, [index], plans).get(record.sample_token)
    png = render_sample(cache, index, plan, out_png=out / frame_filename(record), marks=marks)
    print(f"wrote {png}")
    if args.camera:
        cam = render_camera(cache, index, plan, out_png=png.with_name(png.stem + "_cam.png"),
                            marks=marks)  # fmt: skip
        print(f"wrote {cam}")
    return 0


def _run_closedloop_viz(args: argparse.Namespace) -> int:
    from ppad_opt.viz.closedloop_frames import closedloop_frame_paths, render_closedloop

    if args.scene is None or args.data is not None or args.plans is not None:
        raise ValueError("--closedloop RUN takes --scene SCENARIO and no --data / --plans")
    out = output(args.out, True, kind="dir", inputs={"--closedloop": args.closedloop})
    npz = Path(args.closedloop) / "trajectories" / f"{args.scene}_{args.variant}.npz"
    if npz.is_file():
        with np.load(npz) as z:
            steps = range(0, len(z["ego_xy"]), args.every)
        for f in closedloop_frame_paths(out, args.scene, args.variant, steps):
            output(f, args.overwrite, inputs={"--closedloop": args.closedloop})
    res = render_closedloop(
        args.closedloop,
        args.scene,
        args.variant,
        out,
        mp4=args.mp4,
        every=args.every,
        progress=not args.no_progress,
    )
    print(f"wrote {len(res.frames)} frame(s) of {args.scene} ({args.variant}) to {out}")
    if res.mp4 is not None:
        print(f"wrote {res.mp4}")
    elif res.message:
        print(res.message)
    return 0
