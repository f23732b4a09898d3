"""``ditto bench sim``: success per task and phase over simulated episodes (markdown + JSON).

For each task the benchmark's demonstration 0 is rendered, segmented and extracted once
(:func:`ditto_core.sim.demo.prepare_demo`); episode ``k`` is the live scene
``sample_scene(task, live_scene_seed(k))``. Each episode runs the same loop as ``ditto sim run``.
The loop itself never sees ground truth; the table's *warp* column additionally judges the warp
against the simulator's true object poses (:func:`ditto_core.sim.evaluate.judge_warp`), as the paper
judged "correctly warped" runs by inspection.
"""

from __future__ import annotations

import argparse
import json
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ditto_core.documents import PhaseOutcome
from ditto_core.errors import DittoError

__all__ = ["register_bench_sim", "run_sim_benchmark", "write_sim_report"]

PHASES = ("warp", "grasp", "motion", "task")


def run_sim_benchmark(
    out_dir: str | Path,
    tasks: Sequence[str],
    episodes: int,
    *,
    resolution: tuple[int, int] = (640, 480),
    demo_masks: str = "segment",
    video: bool = False,
    first_seed: int = 0,
    oracle: bool = False,
    progress: Callable[[str], None] | None = None,
) -> dict[str, Any]:
    """Run ``episodes`` live scenes per task; writes ``out_dir/<task>/ep_<k>/`` and the reports.

    ``oracle``: replace the estimated warp by :func:`ditto_core.sim.evaluate.oracle_warp` (true poses) to
    measure the robot part alone; the report says so.
    """
    from ditto_core.sim.demo import prepare_demo
    from ditto_core.sim.episode import run_episode
    from ditto_core.sim.evaluate import judge_warp
    from ditto_core.sim.live import render_live_scene
    from ditto_core.sim.run import RunConfig

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    say = progress or (lambda s: None)
    rows: list[dict[str, Any]] = []
    t_all = time.perf_counter()
    for task in tasks:
        try:
            demo = prepare_demo(task, out / "demos", resolution=resolution, masks=demo_masks)  # type: ignore[arg-type]
        except DittoError as exc:
            # the demonstration itself could not be processed (segmentation / extraction): every episode
            # of the task fails at the warp phase, with the reason
            for k in range(first_seed, first_seed + episodes):
                failed: dict[str, Any] = {
                    "task": task,
                    "episode": k,
                    "success": False,
                    "warp_ok": False,
                    "warp_reason": f"demonstration not usable: {exc}",
                }
                for n in PHASES[1:]:
                    failed[f"{n}_ok"] = False
                    failed[f"{n}_reason"] = "not attempted"
                rows.append(failed)
            say(f"{task}: demonstration not usable: {exc}")
            continue
        for k in range(first_seed, first_seed + episodes):
            t0 = time.perf_counter()
            live = render_live_scene(task, k, resolution=resolution)
            ep_dir = out / task / f"ep_{k:03d}"
            if oracle:
                from ditto_core.sim.evaluate import oracle_warp
                from ditto_core.sim.run import demo_object_view, run_on_robot

                oracle_doc = oracle_warp(demo.traj, demo.episode_dir, live)
                warped: object | None = oracle_doc
                doc = run_on_robot(
                    oracle_doc,
                    live,
                    out_dir=ep_dir,
                    config=RunConfig(video=video),
                    demo=demo_object_view(demo.recording, demo.traj),
                )
            else:
                doc, warped = run_episode(demo.traj, demo.recording, live, ep_dir, config=RunConfig(video=video))
            row: dict[str, Any] = {"task": task, "episode": k, "success": doc.success}
            phases = {n: getattr(doc.phases, n) for n in PHASES}
            if warped is not None and not oracle:
                j = judge_warp(warped, demo.traj, demo.episode_dir, live)  # type: ignore[arg-type]
                row["warp_start_error_m"] = j.start_error_m
                row["warp_end_error_m"] = j.end_error_m
                row["warp_end_error_deg"] = j.end_error_deg
                if not j.ok:
                    phases["warp"] = PhaseOutcome(ok=False, reason="judged against the true poses: " + j.reason)
            for n, o in phases.items():
                row[f"{n}_ok"] = o.ok
                row[f"{n}_reason"] = o.reason
            row["plan_s"] = doc.timings.get("plan")
            row["grasp_s"] = doc.timings.get("grasp")
            row["warp_s"] = doc.timings.get("warp")
            row["real_time_factor"] = doc.metrics.get("real_time_factor")
            row["sim_time_s"] = doc.metrics.get("sim_time_s")
            row["episode_s"] = time.perf_counter() - t0
            rows.append(row)
            (out / "rows.json").write_text(json.dumps(rows, indent=1))
            say(
                f"{task} ep {k}: {'SUCCESS' if doc.success else 'failure'} "
                + " ".join(f"{n}={'ok' if row[f'{n}_ok'] else 'X'}" for n in PHASES)
                + f" ({row['episode_s']:.0f} s)"
            )
    summary = write_sim_report(
        out,
        rows,
        meta={
            "episodes": episodes,
            "resolution": list(resolution),
            "demo_masks": demo_masks,
            "oracle_warp": oracle,
            "seconds": time.perf_counter() - t_all,
        },
    )
    return summary


def _pct(xs: list[bool]) -> float:
    return 100.0 * float(np.mean(xs)) if xs else float("nan")


def write_sim_report(out: Path, rows: list[dict[str, Any]], meta: dict[str, Any]) -> dict[str, Any]:
    """``results.json`` and ``results.md``: per task, the share of episodes passing each phase and succeeding."""
    from ditto_core.sim.success import PICK_PLACE_TASKS

    tasks = list(dict.fromkeys(r["task"] for r in rows))
    per_task = {}
    for t in tasks:
        rs = [r for r in rows if r["task"] == t]
        per_task[t] = {"episodes": len(rs), **{n: _pct([r[f"{n}_ok"] for r in rs]) for n in PHASES}}
        per_task[t]["success"] = _pct([r["success"] for r in rs])
    pp = [r for r in rows if r["task"] in PICK_PLACE_TASKS]
    plan = [r["plan_s"] for r in rows if r.get("plan_s") is not None]
    rtf = [r["real_time_factor"] for r in rows if r.get("real_time_factor")]
    summary = {
        "meta": meta,
        "per_task": per_task,
        "overall_success": _pct([r["success"] for r in rows]),
        "mean_task_success": float(np.mean([v["success"] for v in per_task.values()])) if per_task else float("nan"),
        "pick_place_success": _pct([r["success"] for r in pp]),
        "plan_ik_s_median": float(np.median(plan)) if plan else float("nan"),
        "plan_ik_s_max": float(np.max(plan)) if plan else float("nan"),
        "real_time_factor_min": float(np.min(rtf)) if rtf else float("nan"),
        "real_time_factor_median": float(np.median(rtf)) if rtf else float("nan"),
    }
    (out / "results.json").write_text(json.dumps({"summary": summary, "rows": rows}, indent=1))
    lines = [
        "| task | episodes | warp ok | grasp ok | motion ok | task success |",
        "|---|---:|---:|---:|---:|---:|",
    ]
    for t, v in per_task.items():
        lines.append(
            f"| {t} | {v['episodes']} | {v['warp']:.0f} % | {v['grasp']:.0f} % | {v['motion']:.0f} % | "
            f"{v['success']:.0f} % |"
        )
    lines += [
        "",
        f"- overall success: {summary['overall_success']:.1f} % of {len(rows)} episodes "
        f"(mean over tasks {summary['mean_task_success']:.1f} %); pick and place "
        f"({', '.join(PICK_PLACE_TASKS)}): {summary['pick_place_success']:.1f} %",
        f"- grasp selection + IK + time parameterisation per trajectory: median {summary['plan_ik_s_median']:.2f} s, "
        f"max {summary['plan_ik_s_max']:.2f} s",
        f"- physics speed: {summary['real_time_factor_min']:.1f}x real time at worst, "
        f"{summary['real_time_factor_median']:.1f}x median (rendering excluded)",
        "",
        "Phase columns are cumulative outcomes: a phase after a failed one counts as failed. "
        "`warp ok` is judged against the simulator's true poses (start within 2 cm, end within 5 cm / 15 deg)"
        + (
            " -- ORACLE WARP: the true poses replaced the estimated warp (robot part only)."
            if meta.get("oracle_warp")
            else "."
        ),
    ]
    (out / "results.md").write_text("\n".join(lines) + "\n")
    return summary


def _cmd(args: argparse.Namespace) -> int:
    from ditto_core.bench.make import parse_resolution
    from ditto_core.scenes import TASKS, check_task

    names = [t for v in args.tasks for t in v.split(",") if t.strip()]
    tasks = list(TASKS) if names in ([], ["all"]) else [check_task(t) for t in names]
    s = run_sim_benchmark(
        args.output,
        tasks,
        args.episodes,
        resolution=parse_resolution(args.resolution),
        demo_masks=args.demo_masks,
        video=args.video,
        first_seed=args.first_seed,
        oracle=args.oracle_warp,
        progress=lambda m: print(m, flush=True),
    )
    print((Path(args.output) / "results.md").read_text())
    print(f"overall {s['overall_success']:.1f} %, pick and place {s['pick_place_success']:.1f} %")
    return 0


def register_bench_sim(bench_subparsers: argparse._SubParsersAction) -> None:
    """Add ``sim`` to the ``ditto bench`` sub-commands."""
    p = bench_subparsers.add_parser("sim", help="success per task and phase of the simulated robot (markdown + JSON)")
    p.add_argument("--tasks", nargs="+", default=["all"], help="task names or 'all' (default)")
    p.add_argument("--episodes", type=int, default=10, help="live scenes per task (default 10)")
    p.add_argument("--first-seed", type=int, default=0, help="seed of the first live scene (default 0)")
    p.add_argument("--resolution", default="640x480")
    p.add_argument("--demo-masks", choices=("segment", "gt"), default="segment")
    p.add_argument("--video", action="store_true", help="also write run.mp4 per episode (slower)")
    p.add_argument(
        "--oracle-warp",
        action="store_true",
        help="use the true demo->live poses instead of the estimated warp (measures the robot part alone)",
    )
    p.add_argument("-o", "--output", type=Path, default=Path("bench-sim"), metavar="OUT_DIR")
    p.set_defaults(func=_cmd)
