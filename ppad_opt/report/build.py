"""`build_report`: evaluate a plans file and write its constraint-violation report.

Files in the report folder (each written atomically): `eval/` (metrics.json, per_sample.csv,
timing.json of `ppad eval`), `samples.csv` (`rows.sample_rows`: every constraint, raw and
refined, and the solver status per sample), `histograms.png` (`plots`), `worst_<k>_<token>.png`
(BEV pictures of the `worst` samples by `rows.severity`, violating steps crossed),
`worst_<k>_<token>_cam.png` (their plans projected into CAM_FRONT), and
`summary.md` / `summary.html` (the same content: headline table raw vs refined, the refiner's
statuses, fallbacks, times and L2 shift, the pictures and every table of `ppad eval`).

The folder is assembled under a temporary name and swapped in whole (`atomic_directory`): an
interrupted run leaves the previous report as it was, and no file of an older report (a
`worst_3_*` of a run with more pictures) survives a new one. `ppad report` refuses an existing
folder unless `--overwrite`; `build_report` itself always replaces it.

With `closedloop=RUN` (a `ppad closedloop` output folder) the closed-loop part
(`closedloop_part`) is appended: its blocks to the summary, its `closedloop_*.png` (and, with
ffmpeg, `closedloop_*.mp4`) to the folder. `build_closedloop_report` writes a report of that
part alone (summary.md / summary.html and its pictures), the same atomic way.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from tqdm import tqdm

from ppad_opt.atomic import atomic_directory, atomic_write_text, csv_text
from ppad_opt.data.cache import Cache, open_cache
from ppad_opt.evaluation.evaluate import EvalResult, evaluate
from ppad_opt.evaluation.tables import format_tables
from ppad_opt.metrics.metrics_config import MetricsConfig
from ppad_opt.outputs import check_output
from ppad_opt.plans.format import read_plans
from ppad_opt.report.closedloop_part import ClosedLoopPart, closedloop_part, read_closedloop_run
from ppad_opt.report.document import Block, Heading, Image, Pre, Table, Text, to_html, to_markdown
from ppad_opt.report.plots import histograms_png
from ppad_opt.report.rows import sample_rows, severity, violating_steps, worst_samples

__all__ = ["ClosedLoopReportResult", "ReportResult", "build_closedloop_report", "build_report"]


@dataclass(frozen=True)
class ReportResult:
    """What `build_report` wrote: the folder, its files, and the evaluation behind them;
    closedloop: the closed-loop part (its images are among `images`), None without one."""

    out_dir: Path
    samples_csv: Path
    markdown: Path
    html: Path
    images: tuple[Path, ...]
    evaluation: EvalResult
    closedloop: ClosedLoopPart | None = None


@dataclass(frozen=True)
class ClosedLoopReportResult:
    """What `build_closedloop_report` wrote: the folder, its summaries and the part."""

    out_dir: Path
    markdown: Path
    html: Path
    part: ClosedLoopPart


_PICTURE = "GT, raw and refined plans with map, agents and forecasts; crosses: violating steps"


def _caption(png: Path) -> str:
    rank = png.stem.split("_")[1]
    if png.stem.endswith("_cam"):
        return f"worst sample {rank} in CAM_FRONT: the plans on the ground"
    return f"worst sample {rank}: {_PICTURE}"


def _pct(v: float | None) -> str:
    return "-" if v is None else f"{100.0 * v:.2f}"


def _num(v: float | None, digits: int = 3) -> str:
    return "-" if v is None else f"{v:.{digits}f}"


def _headline(res: EvalResult) -> Table:
    """Raw vs refined on the numbers a reader looks at first."""
    m, kinds = res.metrics, res.kinds
    conv = m["convention"]
    rows: list[tuple[str, ...]] = []

    def add(label: str, get: Any, fmt: Any) -> None:
        rows.append((label, *(fmt(get(k)) for k in kinds)))

    for c in ("stp3", "uniad"):
        add(f"L2 {c} avg [m]", lambda k, c=c: conv[c][k]["l2"]["avg"], _num)
    for key in ("collision_box", "collision_grid", "collision_grid_uniad", "curb"):
        add(f"{key} stp3 avg [%]", lambda k, key=key: conv["stp3"][k][key]["avg"], _pct)
    if "predicted_collision" in m:
        add(
            "collision with predicted agents by 3 s [%]",
            lambda k: m["predicted_collision"][k].get("3s"),
            _pct,
        )
    add(
        "kinematic violation, any [% samples]",
        lambda k: m["kinematics"][k]["any_violation_rate"],
        _pct,
    )
    for q, info in m["kinematics"]["raw"]["quantities"].items():
        add(
            f"  {q} [% samples]",
            lambda k, q=q: m["kinematics"][k]["quantities"][q]["violation_rate"],
            _pct,
        )
        del info
    return Table(("metric", *kinds), tuple(rows))


def _skipped(samples: dict[str, Any]) -> str:
    """The summary's note on the samples --skip-invalid dropped ("" when none were)."""
    n = samples["skipped"]
    return f", {n} invalid samples skipped ({samples['skipped_reasons']})" if n else ""


def _refine_blocks(res: EvalResult) -> list[Block]:
    r = res.metrics.get("refine")
    if r is None:
        return [Text("The plans carry no refined plans (plan with --refine or run ppad refine).")]
    ms = res.timing.get("refine_ms") or {"median": None, "p95": None}
    shift, kin = r["l2_shift_m"]["all"], r["kinematics_accepted"]
    statuses = Table(
        ("refiner status", "samples"), tuple((k, str(v)) for k, v in r["status_counts"].items())
    )
    return [
        Text(
            f"{r['samples']} samples: {r['accepted']} refined plans accepted "
            f"({r['collision_not_avoided']} of them still colliding with a predicted "
            f"agent: collision not avoided; {r.get('collision_unavoidable', 0)} colliding "
            f"with one no plan can escape: collision unavoidable), {r['fallbacks']} "
            f"fell back to the raw plan (fallback rate {_pct(r['fallback_rate'])}%). Refine "
            f"time per sample: median {_num(ms['median'], 1)} ms, p95 {_num(ms['p95'], 1)} ms. "
            f"L2 shift refined vs raw: mean {_num(shift['mean'])} m, max {_num(shift['max'])} m. "
            f"Accepted plans violating a kinematic limit: {kin['violating']} of "
            f"{kin['samples']}."
        ),
        statuses,
    ]


def build_report(
    cache: Cache | str | Path,
    plans_path: str | Path,
    out_dir: str | Path,
    cfg: MetricsConfig | None = None,
    worst: int = 6,
    progress: bool = True,
    camera: bool = True,
    skip_invalid: bool = False,
    closedloop: str | Path | None = None,
) -> ReportResult:
    """Evaluate `plans_path` on `cache` and write the report as the folder `out_dir`, replacing
    it whole (module docstring); OutputError if `out_dir` holds the plans file or is or holds
    the closed-loop run. camera: also project the worst samples' plans into CAM_FRONT
    (`viz.camera`; skipped, with a line in the summary, when the cache's dataroot has no
    images). Raises what `evaluate` raises for plans that do not fit the cache; skip_invalid:
    drop and count the bad samples instead (`ppad eval --skip-invalid`; the summary says how
    many); closedloop: a `ppad closedloop` output folder whose part is appended (checked
    before any work: FileNotFoundError naming `--closedloop` when it is not one)."""
    inputs = {"plans": plans_path, "--closedloop": closedloop}
    final = check_output(out_dir, overwrite=True, kind="dir", inputs=inputs)
    if closedloop is not None:
        read_closedloop_run(closedloop)
    with atomic_directory(final, overwrite=True) as tmp:
        res = _write_report(cache, plans_path, tmp, cfg, worst, progress, camera, skip_invalid,
                            closedloop)  # fmt: skip

    def moved(path: Path) -> Path:
        return final / path.relative_to(tmp)

    return ReportResult(
        out_dir=final,
        samples_csv=moved(res.samples_csv),
        markdown=moved(res.markdown),
        html=moved(res.html),
        images=tuple(moved(p) for p in res.images),
        evaluation=replace(res.evaluation, out_dir=moved(res.evaluation.out_dir)),
        closedloop=None if res.closedloop is None else _moved_part(res.closedloop, moved),
    )


def _moved_part(part: ClosedLoopPart, moved: Any) -> ClosedLoopPart:
    return replace(part, images=tuple(moved(p) for p in part.images),
                   videos=tuple(moved(p) for p in part.videos))  # fmt: skip


def build_closedloop_report(
    run_dir: str | Path, out_dir: str | Path, mp4: bool = True, progress: bool = True
) -> ClosedLoopReportResult:
    """Write the closed-loop part of the run folder `run_dir` alone as the report folder
    `out_dir` (summary.md, summary.html, its PNGs and mp4s), replacing it whole; OutputError if
    `out_dir` is or holds `run_dir`, FileNotFoundError naming `--closedloop` when `run_dir`
    is not a run folder (both before any work)."""
    final = check_output(out_dir, overwrite=True, kind="dir", inputs={"--closedloop": run_dir})
    read_closedloop_run(run_dir)
    with atomic_directory(final, overwrite=True) as tmp:
        part = closedloop_part(run_dir, tmp, mp4=mp4, progress=progress)
        blocks: list[Block] = [Heading("ppad-opt closed-loop report", 1), *part.blocks]
        atomic_write_text(tmp / "summary.md", to_markdown(blocks))
        atomic_write_text(tmp / "summary.html", to_html(blocks, "ppad-opt closed-loop report"))

    def moved(path: Path) -> Path:
        return final / path.relative_to(tmp)

    return ClosedLoopReportResult(
        final, final / "summary.md", final / "summary.html", _moved_part(part, moved)
    )


def _write_report(
    cache: Cache | str | Path,
    plans_path: str | Path,
    out_dir: Path,
    cfg: MetricsConfig | None,
    worst: int,
    progress: bool,
    camera: bool,
    skip_invalid: bool,
    closedloop: str | Path | None = None,
) -> ReportResult:
    """Write every file of the report into the (new, empty) folder `out_dir`."""
    from ppad_opt.viz.camera import render_camera
    from ppad_opt.viz.scene import render_sample

    cfg = cfg or MetricsConfig()
    cache = cache if isinstance(cache, Cache) else open_cache(cache)
    out = Path(out_dir)
    res = evaluate(cache, plans_path, out / "eval", cfg, skip_invalid=skip_invalid,
                   progress=progress)  # fmt: skip
    evals = list(res.samples)
    rows = sample_rows(evals)
    samples_csv = atomic_write_text(out / "samples.csv", csv_text(rows))
    limits = cfg.kinematics.as_dict()
    images = [histograms_png(evals, limits, out / "histograms.png")]
    _, records = read_plans(plans_path)
    by_token = {r.sample_token: r for r in records}
    chosen = worst_samples(evals, limits, worst)
    picked_rows = []
    missing: list[str] = []
    for rank, s in enumerate(tqdm(chosen, desc="report pictures", disable=not progress), 1):
        token = cache.tokens[s.index]
        marks = {k: violating_steps(s, k) for k in s.metrics}
        png = out / f"worst_{rank}_{token[:8]}.png"
        plans = by_token[token]
        images.append(render_sample(cache, s.index, plans=plans, out_png=png, marks=marks))
        if camera:
            cam_png = png.with_name(png.stem + "_cam.png")
            try:
                images.append(render_camera(cache, s.index, plans, out_png=cam_png, marks=marks))
            except (FileNotFoundError, ValueError) as exc:  # a cache without images
                missing.append(str(exc))
        kin = s.kinematics["raw"]
        broken = ", ".join(q for q in kin.excess if kin.violating_knots[q]) or "none"
        picked_rows.append(
            (
                str(rank),
                token[:8],
                s.scene,
                str(s.frame),
                f"{severity(s, limits):.2f}",
                broken,
                s.refine_status or "-",
            )
        )
    header, m = res.header, res.metrics
    blocks: list[Block] = [
        Heading("ppad-opt constraint-violation report", 1),
        Text(
            f"Plans {plans_path} (planner {header.producer.planner}, checkpoint "
            f"{header.producer.checkpoint_sha256 or '-'}) on {header.dataset.version}/"
            f"{header.dataset.split}: {m['samples']['evaluated']} samples, "
            f"{m['samples']['fut_valid']} with a full 3 s future"
            f"{_skipped(m['samples'])}. Flags: ego_status_in_bev="
            f"{header.flags.ego_status_in_bev}, ego_status_in_planner="
            f"{header.flags.ego_status_in_planner}, command_source="
            f"{header.flags.command_source}."
        ),
        Heading("Raw vs refined"),
        _headline(res),
        Heading("Refinement"),
        *_refine_blocks(res),
        Heading("Each constraint, raw vs refined"),
        Image(
            images[0].name,
            "per-sample peak / limit of each kinematic quantity, L2, L2 shift and refine time",
        ),
        Heading(f"The {len(chosen)} worst samples (raw plan)"),
        Table(
            (
                "rank",
                "sample",
                "scene",
                "frame",
                "severity",
                "raw kinematic violations",
                "refiner status",
            ),
            tuple(picked_rows),
        ),
        *(Image(p.name, _caption(p)) for p in images[1:]),
        *([Text(f"No CAM_FRONT pictures: {missing[0]}")] if missing else []),
        Heading("Every table of ppad eval"),
        Pre(format_tables(res)),
        Text(f"Per-sample data: {samples_csv.name}; metrics: eval/metrics.json."),
    ]
    part = None if closedloop is None else closedloop_part(closedloop, out, progress=progress)
    if part is not None:
        blocks += part.blocks
        images += part.images
    md = atomic_write_text(out / "summary.md", to_markdown(blocks))
    page = atomic_write_text(out / "summary.html", to_html(blocks, "ppad-opt report"))
    return ReportResult(out, samples_csv, md, page, tuple(images), res, part)
