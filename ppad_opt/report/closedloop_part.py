"""The closed-loop part of `ppad report`: a `ppad closedloop` output folder, raw vs refined.

Read from the run folder (`closedloop.job`): `closedloop.json` (what was driven, the aggregates
per variant, the refiner's status counts), `per_scenario.csv` (one row per scenario and
variant), `calls.csv` (the planner's and the refiner's wall time per call) and
`trajectories/*.npz`. Every number shown comes from these files. The part's blocks:

1. what was driven (planner, world, seed, agents, refine obstacles) and the aggregate table
   raw vs refined;
2. the per-scenario scores raw | refined side by side;
3. histograms of the executed trajectories' peak / limit per kinematic constraint
   (`closedloop_plots.kinematic_histograms_png`);
4. the scenarios where refinement changed the outcome (`outcome_changes`): a collision
   avoided (at-fault collisions raw > 0, refined 0) or caused (the reverse), a kerb strike
   avoided (drivable-area compliance raw 0, refined 1) or caused (the reverse); each drawn as
   a BEV strip around the event and, with ffmpeg, an mp4 of both drives;
5. the refiner in the loop: status counts, and the refiner's and planner's time per call
   (median, p95 with linear interpolation, max).
"""

from __future__ import annotations

import csv
import re
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np
from tqdm import tqdm

from ppad_opt.closedloop.config import ClosedLoopConfig
from ppad_opt.closedloop.metrics import RoadIndex
from ppad_opt.config import from_dict
from ppad_opt.refine_status import ACCEPTED_STATUSES
from ppad_opt.report.closedloop_plots import (
    event_step,
    ffmpeg_available,
    kinematic_histograms_png,
    outcome_mp4,
    step_flags,
    strip_png,
    strip_steps,
)
from ppad_opt.report.document import Block, Heading, Image, Table, Text
from ppad_opt.viz.closedloop_frames import load_run_scene, read_run_summary, read_tracks

__all__ = [
    "ClosedLoopPart",
    "ClosedLoopRun",
    "OutcomeChange",
    "closedloop_part",
    "outcome_changes",
    "read_closedloop_run",
]

Event = Literal["collision", "kerb strike"]


@dataclass(frozen=True)
class ClosedLoopRun:
    """A `ppad closedloop` output folder as read: path; summary (closedloop.json); rows
    (per_scenario.csv) and calls (calls.csv) as CSV dicts of strings."""

    path: Path
    summary: dict[str, Any]
    rows: tuple[dict[str, str], ...]
    calls: tuple[dict[str, str], ...]

    @property
    def variants(self) -> tuple[str, ...]:
        """The driven variants in closedloop.json's order (`raw`, then `refined`)."""
        return tuple(sorted(self.summary["variants"], key=lambda v: (v != "raw", v)))

    def row(self, scenario: str, variant: str) -> dict[str, str] | None:
        """The per_scenario.csv row of (scenario, variant), None if the run has none."""
        for r in self.rows:
            if r["scenario"] == scenario and r["variant"] == variant:
                return r
        return None


def _read_csv(path: Path) -> tuple[dict[str, str], ...]:
    with open(path, newline="") as f:
        return tuple(csv.DictReader(f))


def read_closedloop_run(run_dir: str | Path) -> ClosedLoopRun:
    """Read a run folder (module docstring); FileNotFoundError naming `--closedloop` when it is
    not one or lacks one of its files."""
    run = Path(run_dir)
    summary = read_run_summary(run)
    for name in ("per_scenario.csv", "calls.csv", "trajectories"):
        if not (run / name).exists():
            raise FileNotFoundError(f"--closedloop {run}: no {name} (an incomplete run folder)")
    return ClosedLoopRun(
        run, summary, _read_csv(run / "per_scenario.csv"), _read_csv(run / "calls.csv")
    )


@dataclass(frozen=True)
class OutcomeChange:
    """A scenario whose outcome refinement changed: event, change ("avoided": the raw drive
    has it, the refined one not; "caused": the reverse), and the deciding value of each drive
    (at-fault collisions, or drivable-area compliance)."""

    scenario: str
    event: Event
    change: Literal["avoided", "caused"]
    raw: float
    refined: float

    @property
    def variant_with_event(self) -> str:
        """The drive in which the event happens."""
        return "raw" if self.change == "avoided" else "refined"


def outcome_changes(rows: Iterable[Mapping[str, Any]]) -> tuple[OutcomeChange, ...]:
    """Every changed outcome (module docstring, item 4) of per-scenario rows (`scenario`,
    `variant`, `collisions_at_fault`, `drivable_area_compliance`), in the scenarios' order;
    a scenario without both variants has none."""
    by: dict[str, dict[str, Mapping[str, Any]]] = {}
    for r in rows:
        by.setdefault(str(r["scenario"]), {})[str(r["variant"])] = r
    out: list[OutcomeChange] = []
    for name, v in by.items():
        if "raw" not in v or "refined" not in v:
            continue
        raw_c, ref_c = (float(v[k]["collisions_at_fault"]) for k in ("raw", "refined"))
        if (raw_c > 0) != (ref_c > 0):
            out.append(
                OutcomeChange(name, "collision", "avoided" if raw_c > 0 else "caused", raw_c, ref_c)
            )
        raw_d, ref_d = (float(v[k]["drivable_area_compliance"]) for k in ("raw", "refined"))
        if (raw_d == 0.0) != (ref_d == 0.0):
            change: Literal["avoided", "caused"] = "avoided" if raw_d == 0.0 else "caused"
            out.append(OutcomeChange(name, "kerb strike", change, raw_d, ref_d))
    return tuple(out)


@dataclass(frozen=True)
class ClosedLoopPart:
    """What `closedloop_part` made: the blocks (paths relative to the report folder), the
    PNGs and mp4s it wrote, the changed outcomes, and why there are no mp4s ("" if made)."""

    blocks: tuple[Block, ...]
    images: tuple[Path, ...]
    videos: tuple[Path, ...]
    changes: tuple[OutcomeChange, ...]
    mp4_message: str


def _num(v: Any, digits: int = 3) -> str:
    return "-" if v is None or v == "" else f"{float(v):.{digits}f}"


# label, closedloop.json key, digits
_AGGREGATES: tuple[tuple[str, str, int], ...] = (
    ("nuPlan closed-loop score", "score_nuplan", 3),
    ("NAVSIM PDM score (PDMS)", "score_pdms", 3),
    ("route completion", "route_completion", 3),
    ("ego progress along the expert route (EP)", "ego_progress_along_expert_route", 3),
    ("at-fault collision rate [share of scenarios]", "collision_at_fault_rate", 3),
    ("collisions per km (all)", "collisions_per_km", 2),
    ("at-fault collisions per km", "at_fault_collisions_per_km", 2),
    ("no at-fault collisions (NC)", "no_ego_at_fault_collisions", 3),
    ("drivable-area compliance (DAC)", "drivable_area_compliance", 3),
    ("driving-direction compliance (DDC)", "driving_direction_compliance", 3),
    ("time to collision within bound (TTC)", "time_to_collision_within_bound", 3),
    ("speed-limit compliance (SLC)", "speed_limit_compliance", 3),
    ("comfort (C)", "ego_is_comfortable", 3),
    ("making progress", "ego_is_making_progress", 3),
    ("kinematic violation rate [share of scenarios]", "kinematic_violation_rate", 3),
    ("junction right-of-way violation rate", "junction_right_of_way_violation_rate", 3),
    ("distance driven [km]", "distance_km", 3),
)


def _driven(run: ClosedLoopRun) -> list[Block]:
    s, cfg = run.summary, run.summary.get("config", {})
    privileged = " (privileged: a reference, not a fair competitor)" if s.get("privileged") else ""
    refine = s.get("refine")
    if refine is None:
        refined = "none (the run has the raw variant only)."
    else:
        config = refine["config"] if isinstance(refine["config"], str) else "custom"
        refined = f"every plan refined against {refine['obstacles']} obstacles ({config})."
    what = (
        f"Planner {s['planner']}{privileged} on world preset {s['world']['preset']}, seed "
        f"{s['world']['seed']}: {len(s['scenarios'])} scenarios of "
        f"{_num(cfg.get('duration_s'), 1)} s, replanning every "
        f"{_num(cfg.get('replan_every_s'), 1)} s; agents {s['agents']}. Refinement: {refined}"
    )
    variants = run.variants
    agg = s["variants"]
    rows = [
        (label, *(_num(agg[v].get(key), digits) for v in variants))
        for label, key, digits in _AGGREGATES
    ]
    rows.append(
        (
            "planner failures [of calls]",
            *(f"{agg[v]['planner_failures']} of {agg[v]['planner_calls']}" for v in variants),
        )
    )
    return [Text(f"{what} Source: {run.path}."), Table(("metric", *variants), tuple(rows))]


def _pair(run: ClosedLoopRun, scenario: str, key: str, digits: int) -> str:
    cells = []
    for v in run.variants:
        r = run.row(scenario, v)
        cells.append("-" if r is None else _num(r[key], digits))
    return " | ".join(cells)


def _per_scenario(run: ClosedLoopRun) -> Table:
    keys = (("nuPlan", "score_nuplan", 3), ("PDMS", "score_pdms", 3),
            ("at-fault collisions", "collisions_at_fault", 0),
            ("DAC", "drivable_area_compliance", 0))  # fmt: skip
    pair = " | ".join(run.variants)
    rows = []
    for name in run.summary["scenarios"]:
        kin = []
        for v in run.variants:
            r = run.row(name, v)
            steps = (
                sum(int(r[k]) for k in r if k.startswith("kinematic_") and k.endswith("_steps"))
                if r
                else None
            )
            kin.append("-" if steps is None else str(steps))
        rows.append((name, *(_pair(run, name, k, d) for _, k, d in keys), " | ".join(kin)))
    header = tuple(f"{label} {pair}" for label, _, _ in keys)
    return Table(("scenario", *header, f"kinematic violating steps {pair}"), tuple(rows))


def _stats(values: Sequence[float]) -> tuple[str, str, str, str]:
    if not values:
        return "0", "-", "-", "-"
    a = np.asarray(values, dtype=np.float64)
    med, p95, top = np.percentile(a, 50), np.percentile(a, 95), a.max()
    return str(a.size), f"{med:.2f}", f"{p95:.2f}", f"{top:.2f}"


def _refiner(run: ClosedLoopRun) -> list[Block]:
    rows = []
    for v in run.variants:
        ms = [float(c["planner_ms"]) for c in run.calls if c["variant"] == v]
        rows.append((f"planner ({v} drive)", *_stats(ms)))
    refined = [c for c in run.calls if c["refine_status"]]
    rows.append(("refiner (refined drive)", *_stats([float(c["refine_ms"]) for c in refined])))
    times = Table(("per call [ms]", "calls", "median", "p95", "max"), tuple(rows))
    counts: Mapping[str, int] = (
        run.summary["variants"].get("refined", {}).get("refine_status_counts", {})
    )
    if not counts:
        return [Text("The run has no refined drive: no refiner statuses."), times]
    total = sum(counts.values())
    accepted = sum(n for s, n in counts.items() if s in ACCEPTED_STATUSES)
    statuses = Table(("refiner status", "calls"), tuple((s, str(n)) for s, n in counts.items()))
    return [
        Text(
            f"{total} refiner calls in the refined drives: {accepted} accepted, "
            f"{total - accepted} fell back to the raw plan (fallback rate "
            f"{100.0 * (total - accepted) / max(total, 1):.1f}%). Times are wall clock from "
            "calls.csv."
        ),
        statuses,
        times,
    ]


def _file_stem(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9._-]+", "_", text)


_WHAT = {"collision": "first at-fault collision", "kerb strike": "first step off the drivable area"}


def _changed(
    run: ClosedLoopRun, out: Path, mp4: bool, progress: bool
) -> tuple[list[Block], list[Path], list[Path], tuple[OutcomeChange, ...], str]:
    """Blocks, PNGs, mp4s, changes and the mp4 message of item 4 (module docstring)."""
    changes = outcome_changes(run.rows)
    if "refined" not in run.variants:
        return [Text("The run has no refined drive: no outcome to compare.")], [], [], (), ""
    table = Table(
        ("scenario", "event", "refinement", "raw", "refined"),
        tuple((c.scenario, c.event, c.change, _num(c.raw, 0), _num(c.refined, 0))
              for c in changes),
    )  # fmt: skip
    intro = Text(
        f"{len(changes)} changed outcomes: a collision avoided (at-fault collisions raw > 0, "
        "refined 0) or caused (the reverse), a kerb strike avoided (DAC raw 0, refined 1) or "
        "caused (the reverse)."
    )
    if not changes:
        return [intro], [], [], changes, ""
    scene = load_run_scene(run.summary)
    road = RoadIndex.from_road_map(scene.road_map)
    cfg = from_dict(ClosedLoopConfig, run.summary["config"], "closedloop.json").metrics
    blocks: list[Block] = [intro, table]
    images: list[Path] = []
    videos: list[Path] = []
    make_mp4 = mp4 and ffmpeg_available()
    message = "" if make_mp4 or not mp4 else "ffmpeg is not available on this machine"
    done_mp4: set[str] = set()
    for c in tqdm(changes, desc="closed-loop strips", unit="strip", disable=not progress):
        tracks = {v: read_tracks(run.path, c.scenario, v) for v in ("raw", "refined")}
        flags = {v: step_flags(tr, scene, road, cfg) for v, tr in tracks.items()}
        who = c.variant_with_event
        event = event_step(flags[who], c.event)
        n = min(len(tr["ego_xy"]) for tr in tracks.values())
        dt = float(tracks[who]["dt_s"])
        found = event is not None
        k = event if event is not None else n - 1
        when = f"at t={k * dt:.1f} s" if found else "not found in the trajectories"
        title = (
            f"{c.scenario}: {c.event} {c.change} by refinement ({_WHAT[c.event]} of {who} {when})"
        )
        png = out / f"closedloop_{_file_stem(c.scenario)}_{c.event.replace(' ', '_')}.png"
        images.append(strip_png(tracks, flags, scene, strip_steps(k, n), k, title, png))
        blocks.append(Image(png.name, f"{title}; raw above, refined below"))
        if make_mp4 and c.scenario not in done_mp4:
            done_mp4.add(c.scenario)
            video = out / f"closedloop_{_file_stem(c.scenario)}.mp4"
            videos.append(outcome_mp4(tracks, flags, scene, f"{c.scenario}: raw | refined", video))
            blocks.append(Text(f"Video of both drives, raw left, refined right: {video.name}"))
    if message:
        blocks.append(Text(f"No mp4 of the drives: {message}; install ffmpeg and rerun "
                           "ppad report to get one per changed scenario."))  # fmt: skip
    return blocks, images, videos, changes, message


def closedloop_part(
    run_dir: str | Path, out_dir: str | Path, mp4: bool = True, progress: bool = True
) -> ClosedLoopPart:
    """Write the part's pictures into `out_dir` and return its blocks (module docstring);
    FileNotFoundError naming `--closedloop` when `run_dir` is not a run folder."""
    run = read_closedloop_run(run_dir)
    out = Path(out_dir)
    hist = kinematic_histograms_png(run.rows, run.variants, out / "closedloop_histograms.png")
    changed, strips, videos, changes, message = _changed(run, out, mp4, progress)
    pair = " | ".join(run.variants)
    blocks: list[Block] = [
        Heading(f"Closed loop: {run.summary['planner']}, {pair}"),
        Heading("What was driven", 3),
        *_driven(run),
        Heading(f"Per scenario, {pair}", 3),
        _per_scenario(run),
        Heading("Each kinematic constraint of the executed trajectories", 3),
        Image(hist.name, f"per-scenario peak / limit of each kinematic quantity, {pair}"),
        Heading("Where refinement changed the outcome", 3),
        *changed,
        Heading("The refiner in the loop", 3),
        *_refiner(run),
    ]
    return ClosedLoopPart(tuple(blocks), (hist, *strips), tuple(videos), changes, message)
