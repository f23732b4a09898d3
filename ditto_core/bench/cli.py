"""``ditto bench make`` (render DITTO-Sim demonstrations) and ``ditto bench eval`` (Tables I/II + GT errors)."""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from ditto_core.scenes import TASKS, check_task

__all__ = ["register"]


def _tasks(values: list[str] | None) -> list[str]:
    if not values:
        return list(TASKS)
    out: list[str] = []
    for v in values:
        for t in v.split(","):
            if t.strip():
                out.append(check_task(t.strip()))
    return out


def _make(args: argparse.Namespace) -> int:
    from ditto_core.bench.make import make_benchmark, parse_resolution

    tasks = _tasks(args.tasks)
    res = parse_resolution(args.resolution)
    t0 = time.perf_counter()
    made = make_benchmark(args.out_dir, tasks, args.demos, args.seed, res)
    n = sum(len(v) for v in made.values())
    print(f"wrote {n} demonstrations of {len(made)} tasks to {args.out_dir} in {time.perf_counter() - t0:.1f} s")
    return 0


def _eval(args: argparse.Namespace) -> int:
    from ditto_core.bench.eval import EvalConfig, evaluate

    methods = [m for v in (args.methods or []) for m in v.split(",") if m.strip()]
    cfg = EvalConfig(
        within_methods=tuple(methods) if methods else EvalConfig().within_methods,
        between_methods=tuple(methods) if methods else EvalConfig().between_methods,
        pairs_per_demo=args.pairs,
        frames=args.frames,
        within_modes=tuple(args.within_modes),
        max_live_per_demo=args.max_live,
        within_only=args.within_only,
    )
    t0 = time.perf_counter()
    out = evaluate(args.data_dir, args.output, cfg, tasks=_tasks(args.tasks) if args.tasks else None)
    print(f"wrote {out / 'results.md'} ({time.perf_counter() - t0:.1f} s)")
    return 0


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser("bench", help="DITTO-Sim benchmark: render demonstrations, evaluate the pipeline")
    sub = p.add_subparsers(dest="bench_command", metavar="BENCH_COMMAND")
    sub.required = True

    m = sub.add_parser("make", help="render demonstrations with ground truth in the DITTO episode layout")
    m.add_argument("out_dir", type=Path, metavar="OUT_DIR")
    m.add_argument("--tasks", nargs="+", help=f"tasks (default: all ten): {', '.join(TASKS)}")
    m.add_argument("--demos", type=int, default=5, help="demonstrations per task (default 5)")
    m.add_argument("--seed", type=int, default=0, help="benchmark seed (default 0)")
    m.add_argument("--resolution", default="640x480", help="WIDTHxHEIGHT, e.g. 640x480 (default) or 1280x720")
    m.set_defaults(func=_make)

    e = sub.add_parser("eval", help="paper Tables I/II and ground-truth errors on a benchmark or DITTO dataset")
    e.add_argument("data_dir", type=Path, metavar="DATA_DIR")
    e.add_argument("-o", "--output", type=Path, required=True, metavar="RESULTS_DIR")
    e.add_argument(
        "--methods",
        nargs="+",
        help="correspondence specs, e.g. dis dis+detect xfeat xfeat+detect (default: dis, xfeat with/without detect)",
    )
    e.add_argument("--tasks", nargs="+", help="only these tasks")
    e.add_argument("--pairs", type=int, default=10, help="within-demo frame pairs per demonstration (default 10)")
    e.add_argument("--frames", type=int, default=11, help="sampled trajectory frames T (default 11, the paper's)")
    e.add_argument(
        "--within-modes",
        nargs="+",
        default=["full"],
        choices=["full", "pipeline"],
        help="Table I(a) modes: full = whole images (the paper), pipeline = crop + fill as extraction does",
    )
    e.add_argument(
        "--within-only", action="store_true", help="only Table I(a) (skip extraction, Tables I(b)/II, GT warp errors)"
    )
    e.add_argument("--max-live", type=int, default=None, help="at most this many live demos per demo (default all)")
    e.set_defaults(func=_eval)
    __import__("ditto_core.sim.bench", fromlist=["register_bench_sim"]).register_bench_sim(sub)  # ditto bench sim
