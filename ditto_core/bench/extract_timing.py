"""Extraction speed on rendered demonstrations: wall and CPU seconds per demo and task, split by stage
(docs/core.md, issue 2's "extraction <= 1.5 s").

``python -m ditto_core.bench.extract_timing DATA_DIR [--tasks ...] [--demos 0-4] [--repeats 3]
[--baseline CHECKOUT] [--json OUT] [--no-bar]``

For every ``DATA_DIR/<task>/demo_<k>`` (a rendered benchmark with ``gt/``), ``repeats`` timed calls of what the
pipeline does for one demonstration: ``extract_trajectory(with_gt_masks(load_recording(EP), EP),
ExtractConfig())`` (the recording loaded afresh each time: frame decoding is part of the time). Per demo: the
medians of the wall-clock and of the process CPU seconds (all threads), the per-stage split of the extraction's
own ``timings`` (wall seconds: ``load`` = frame decoding, ``correspondences`` = the dense flow on the crops,
``fit`` = lifting + RANSAC, ``refine`` = the direct refinement, ``hand_gate`` = the hand-support slip check,
``retrack`` = the part of these spent on re-tracked sub-steps), and the errors against the ground truth
(:func:`ditto_core.bench.extract_accuracy.trajectory_accuracy`: whether the step and chained targets are met).
Per task: the medians over its demos of the per-demo medians. One untimed extraction per variant runs first.

``--baseline CHECKOUT`` extracts with another checkout's extraction modules (:data:`EXTRACTION_MODULES`,
:class:`ditto_core.bench.baseline.Checkout`) in the same process, alternating with this tree's per call (A/B on
the same machine state), and reports the largest pose difference between the two trajectories of each demo.
"""

from __future__ import annotations

import argparse
import contextlib
import gc
import json
import os
import re
import sys
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from types import ModuleType
from typing import Any

import numpy as np

from ditto_core.bench.baseline import Checkout

__all__ = ["EXTRACTION_MODULES", "STAGES", "Variant", "DemoTiming", "parse_demos", "time_extractions", "summarise",
           "main"]  # fmt: skip

# the modules of the extraction that a baseline checkout replaces (recordings, I/O, masks and errors are shared)
EXTRACTION_MODULES = (
    "ditto_core.trajectory",
    "ditto_core.extract_config",
    "ditto_core.extract_refine",
    "ditto_core.extract_steps",
    "ditto_core.extract_origin",
    "ditto_core.tracking",
    "ditto_core.direct_alignment",
    "ditto_core.sampling",
    "ditto_core.rigid",
    "ditto_core.correspondence",
    "ditto_core.documents",
)
# the extraction's timings keys reported per stage (a missing key, e.g. in an older baseline, reads 0)
STAGES = ("load", "correspondences", "fit", "refine", "hand_gate", "retrack")


@dataclass(frozen=True)
class Variant:
    """A version of the extraction: its ``ditto_core.trajectory`` module and the context it runs in."""

    name: str
    trajectory: ModuleType
    context: Callable[[], contextlib.AbstractContextManager[Any]] = contextlib.nullcontext

    @staticmethod
    def current() -> Variant:
        import ditto_core.trajectory

        return Variant("current", ditto_core.trajectory)

    @staticmethod
    def baseline(checkout: str | Path) -> Variant:
        ck = Checkout(checkout, EXTRACTION_MODULES)
        if not (ck.root / "ditto_core" / "trajectory.py").is_file():
            raise FileNotFoundError(f"{ck.root / 'ditto_core' / 'trajectory.py'} not found")
        return Variant("baseline", ck.import_module("ditto_core.trajectory"), ck.active)


@dataclass
class DemoTiming:
    """One demonstration: per variant the seconds of each timed call, the stage split and the accuracy."""

    task: str
    episode: str
    wall_s: dict[str, list[float]] = field(default_factory=dict)
    cpu_s: dict[str, list[float]] = field(default_factory=dict)
    stages: dict[str, dict[str, list[float]]] = field(default_factory=dict)
    accuracy: dict[str, dict[str, Any]] = field(default_factory=dict)
    # with two variants: the largest (mm at the object, rad) difference between their poses
    difference: list[float] | None = None

    def median(self, variant: str, what: str = "cpu") -> float:
        return float(np.median((self.cpu_s if what == "cpu" else self.wall_s)[variant]))

    def stage_median(self, variant: str, stage: str) -> float:
        return float(np.median(self.stages[variant][stage]))


def parse_demos(spec: str) -> list[int]:
    """Demo indices from ``"0-4"``, ``"0,2,3"`` or a mix (``"0-2,4"``)."""
    out: list[int] = []
    for part in spec.split(","):
        m = re.fullmatch(r"\s*(\d+)\s*(?:-\s*(\d+)\s*)?", part)
        if m is None:
            raise ValueError(f"bad demo list {spec!r}: use e.g. 0-4 or 0,2,3")
        a, b = int(m.group(1)), int(m.group(2) or m.group(1))
        out.extend(range(a, b + 1))
    return sorted(set(out))


def _episodes(data_dir: str | Path, tasks: Sequence[str] | None, demos: Sequence[int]) -> list[tuple[str, Path]]:
    from ditto_core.bench.make import episode_dirs

    wanted = {f"demo_{k}" for k in demos}
    found = episode_dirs(data_dir, tasks or None)
    order = list(tasks) if tasks else sorted(found)
    return [(t, ep) for t in order for ep in found.get(t, []) if ep.name in wanted]


def _extract_once(variant: Variant, episode: Path) -> tuple[Any, float, float]:
    """(TRAJ document, wall s, CPU s) of one extraction of ``episode`` (loading included) with ``variant``."""
    from ditto_core.bench.gt import with_gt_masks
    from ditto_core.io import load_recording

    gc.collect()
    with variant.context():
        w, c = time.perf_counter(), time.process_time()
        rec = with_gt_masks(load_recording(episode), episode)
        traj = variant.trajectory.extract_trajectory(rec, variant.trajectory.ExtractConfig())
        return traj, time.perf_counter() - w, time.process_time() - c


def _pose_difference(a: Any, b: Any) -> list[float]:
    """Largest (mm at the object's origin, rad) difference between two trajectories' poses (inf when their
    sampled frames differ)."""
    from ditto_core.rigid import rotation_angle

    if list(a.frames) != list(b.frames):
        return [float("inf"), float("inf")]
    mm, rad = 0.0, 0.0
    for Pa, Pb in zip(a.poses(), b.poses(), strict=True):
        mm = max(mm, 1000.0 * float(np.linalg.norm(Pa[:3, 3] - Pb[:3, 3])))
        rad = max(rad, float(rotation_angle(Pa[:3, :3].T @ Pb[:3, :3])))
    return [mm, rad]


def time_extractions(
    episodes: Sequence[tuple[str, Path]],
    variants: Sequence[Variant],
    repeats: int = 3,
    *,
    accuracy: bool = True,
    progress: Callable[[DemoTiming], None] | None = None,
    show_bar: bool = True,
) -> list[DemoTiming]:
    """Time every (task, episode) ``repeats`` times per variant, alternating their order from repeat to repeat."""
    from tqdm import tqdm

    from ditto_core.bench.extract_accuracy import trajectory_accuracy

    if not episodes:
        return []
    for v in variants:  # untimed: imports, the method's set-up, the first call of the process
        _extract_once(v, episodes[0][1])
    out: list[DemoTiming] = []
    bar = tqdm(total=len(episodes) * repeats * len(variants), desc="extract timing", unit="run",
               disable=not show_bar, file=sys.stderr)  # fmt: skip
    for task, ep in episodes:
        d = DemoTiming(task, str(ep))
        last: dict[str, Any] = {}
        for v in variants:
            d.wall_s[v.name], d.cpu_s[v.name] = [], []
            d.stages[v.name] = {s: [] for s in STAGES}
        for r in range(repeats):
            for v in variants if r % 2 == 0 else variants[::-1]:
                bar.set_postfix_str(f"{task} {ep.name} {v.name}")
                traj, wall, cpu = _extract_once(v, ep)
                d.wall_s[v.name].append(wall)
                d.cpu_s[v.name].append(cpu)
                for s in STAGES:
                    d.stages[v.name][s].append(float(traj.timings.get(s, 0.0)))
                last[v.name] = traj
                bar.update(1)
        if accuracy:
            for v in variants:
                a = trajectory_accuracy(last[v.name], ep)
                d.accuracy[v.name] = {
                    "step_rot_max": a.step_rot_max, "step_mm_max": a.step_mm_max, "chain_rot_max": a.chain_rot_max,
                    "chain_mm_max": a.chain_mm_max, "meets_step": a.meets_step, "meets_chain": a.meets_chain,
                }  # fmt: skip
        if len(variants) == 2:
            d.difference = _pose_difference(last[variants[0].name], last[variants[1].name])
        out.append(d)
        if progress is not None:
            with bar.external_write_mode():
                progress(d)
    bar.close()
    return out


def summarise(rows: Sequence[DemoTiming]) -> dict[str, Any]:
    """Per variant and task: medians over the demos of the per-demo median wall / CPU seconds and stages, the
    demos meeting the step / chained targets; over all demos: median and max CPU (and the argmax demo); with
    two variants the largest pose difference and the demos whose targets changed."""
    if not rows:
        return {"demos": 0, "variants": {}}
    names = list(rows[0].cpu_s)
    per: dict[str, Any] = {}
    for v in names:
        tasks: dict[str, Any] = {}
        for t in dict.fromkeys(r.task for r in rows):
            rs = [r for r in rows if r.task == t]
            tasks[t] = {
                "demos": len(rs),
                "wall_s": float(np.median([r.median(v, "wall") for r in rs])),
                "cpu_s": float(np.median([r.median(v) for r in rs])),
                "stages": {s: float(np.median([r.stage_median(v, s) for r in rs])) for s in STAGES},
            }
            if all(v in r.accuracy for r in rs):
                tasks[t]["meets_step"] = int(sum(r.accuracy[v]["meets_step"] for r in rs))
                tasks[t]["meets_chain"] = int(sum(r.accuracy[v]["meets_chain"] for r in rs))
        cpu = np.array([r.median(v) for r in rows])
        i = int(np.argmax(cpu))
        per[v] = {
            "tasks": tasks,
            "median_cpu_s": float(np.median(cpu)),
            "max_cpu_s": float(cpu[i]),
            "max_demo": f"{rows[i].task} {Path(rows[i].episode).name}",
            "median_wall_s": float(np.median([r.median(v, "wall") for r in rows])),
        }
        if all(v in r.accuracy for r in rows):
            per[v]["meets_step"] = int(sum(r.accuracy[v]["meets_step"] for r in rows))
            per[v]["meets_chain"] = int(sum(r.accuracy[v]["meets_chain"] for r in rows))
    out: dict[str, Any] = {"demos": len(rows), "variants": per, "load_average": list(os.getloadavg())}
    if len(names) == 2:
        a, b = names
        diffs = [r.difference for r in rows if r.difference is not None]
        out["max_pose_difference"] = [max(d[0] for d in diffs), max(d[1] for d in diffs)] if diffs else None
        out["target_changes"] = [
            f"{r.task} {Path(r.episode).name}"
            for r in rows
            if r.accuracy and any(r.accuracy[a][k] != r.accuracy[b][k] for k in ("meets_step", "meets_chain"))
        ]
    return out


def _demo_line(d: DemoTiming) -> str:
    parts = []
    for v in d.cpu_s:
        acc = d.accuracy.get(v)
        err = f" step {acc['step_rot_max']:.4f} rad / {acc['step_mm_max']:.2f} mm" if acc else ""
        parts.append(f"{v} wall {d.median(v, 'wall'):.2f} CPU {d.median(v):.2f}{err}")
    diff = f" | diff {d.difference[0]:.2f} mm / {d.difference[1]:.4f} rad" if d.difference is not None else ""
    return f"{d.task} {Path(d.episode).name}: " + " | ".join(parts) + diff


def report(summary: dict[str, Any]) -> Iterator[str]:
    """The summary as Markdown table rows and totals (what the command prints)."""
    yield "| task | variant | wall s | CPU s | " + " | ".join(STAGES) + " | step ok | chained ok |"
    yield "|---|---|---|---|" + "---|" * len(STAGES) + "---|---|"
    variants = summary["variants"]
    tasks = list(next(iter(variants.values()))["tasks"]) if variants else []
    for t in tasks:
        for v, s in variants.items():
            r = s["tasks"][t]
            stages = " | ".join(f"{r['stages'][k]:.2f}" for k in STAGES)
            ok = f"{r.get('meets_step', '-')}/{r['demos']} | {r.get('meets_chain', '-')}/{r['demos']}"
            yield f"| {t} | {v} | {r['wall_s']:.2f} | {r['cpu_s']:.2f} | {stages} | {ok} |"
    for v, s in variants.items():
        acc = f", step targets {s['meets_step']}/{summary['demos']}, chained {s['meets_chain']}/{summary['demos']}"
        yield (
            f"{v}: CPU median {s['median_cpu_s']:.2f} s, max {s['max_cpu_s']:.2f} ({s['max_demo']}); wall median "
            f"{s['median_wall_s']:.2f} s" + (acc if "meets_step" in s else "")
        )
    if summary.get("max_pose_difference") is not None:
        mm, rad = summary["max_pose_difference"]
        yield f"largest pose difference baseline vs current: {mm:.3f} mm, {rad:.5f} rad"
        yield f"demos whose targets changed: {summary['target_changes'] or 'none'}"


def main(argv: Sequence[str] | None = None) -> int:
    doc = __doc__ or ""
    p = argparse.ArgumentParser(prog="python -m ditto_core.bench.extract_timing", description=doc.split("\n\n")[0])
    p.add_argument("data_dir", type=Path, help="a rendered benchmark: DATA_DIR/<task>/demo_<k> with gt/")
    p.add_argument("--tasks", nargs="+", default=None, help="default: every task under DATA_DIR")
    p.add_argument("--demos", default="0-4", help="demo indices, e.g. 0-4 or 0,2 (default 0-4)")
    p.add_argument("--repeats", type=int, default=3, help="timed calls per demo and variant (default 3)")
    p.add_argument("--baseline", type=Path, default=None, help="another checkout to A/B against in this process")
    p.add_argument("--no-accuracy", action="store_true", help="skip the comparison with the ground truth")
    p.add_argument("--json", type=Path, default=None, help="write the per-demo rows and the summary here")
    p.add_argument("--no-bar", action="store_true", help="no progress bar (stderr)")
    args = p.parse_args(argv)
    episodes = _episodes(args.data_dir, args.tasks, parse_demos(args.demos))
    if not episodes:
        p.error(f"no episodes demo_{{{args.demos}}} under {args.data_dir}")
    variants = [Variant.current()]
    if args.baseline is not None:
        variants = [Variant.baseline(args.baseline), *variants]
    load0 = list(os.getloadavg())
    t0 = time.strftime("%H:%M:%S", time.gmtime())
    rows = time_extractions(
        episodes,
        variants,
        args.repeats,
        accuracy=not args.no_accuracy,
        progress=lambda d: print(_demo_line(d), flush=True),
        show_bar=not args.no_bar,
    )
    summary = summarise(rows)
    summary.update(load_average_start=load0, utc=[t0, time.strftime("%H:%M:%S", time.gmtime())])
    for line in report(summary):
        print(line)
    print(f"load average start {load0}, end {summary['load_average']} ({t0}-{summary['utc'][1]} UTC)")
    if args.json is not None:
        args.json.write_text(json.dumps({"summary": summary, "demos": [asdict(r) for r in rows]}, indent=1))
    return 0


if __name__ == "__main__":
    with contextlib.suppress(BrokenPipeError):
        raise SystemExit(main())
