"""Warp speed on simulated live views: CPU seconds per view and the warp's judgement (docs/core.md).

``python -m ditto_core.bench.warp_timing --demos DIR [--tasks ...] [--scenes 4] [--repeats 3] [--json OUT]``

For each task, the cached demonstration of :func:`ditto_core.sim.demo.prepare_demo` (``DIR`` holds
``<task>_640x480_segment/``; a missing one is rendered, minutes per task) is warped onto the live scenes
``render_live_scene(task, k)``, k = 0..scenes-1, by the simulator's chain (:func:`ditto_core.sim.episode.warp_live`:
``xfeat``, then ``xfeat+detect``). Per view: the process CPU seconds of the warp (object + secondary; XFeat's
live-feature cache cleared before each call, so every call computes the live view's features), the median of
``repeats`` calls, and whether the warp is judged ok against the simulator's true poses
(:func:`ditto_core.sim.evaluate.judge_warp`, the sim bench's judge). One untimed warp runs first (the model
loading and the first call of the process are excluded).

``--baseline CHECKOUT`` times another checkout's ``ditto_core/warp.py`` and ``ditto_core/registration*.py``
in the same process (loaded under their own names), alternating with this tree's per call (A/B on the same
machine state), and reports the largest transform difference between the two.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import sys
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from types import ModuleType
from typing import Any

import numpy as np

from ditto_core.bench.baseline import CheckoutFinder

__all__ = ["DEFAULT_TASKS", "ViewTiming", "load_baseline", "time_warps", "summarise", "main"]

# the pick-and-place tasks and the ring: the secondary-object tasks whose warps need the tabletop registration
DEFAULT_TASKS = ("coke_tray", "sponge_tray", "tennisball", "cleanup_box", "hanoi_ring")
# the modules a baseline checkout replaces (the warp and the registration it calls)
_SWAPPED = ("ditto_core.warp", "ditto_core.registration")

WarpFn = Callable[..., Any]


@dataclass(frozen=True)
class ViewTiming:
    """One live view: CPU seconds of each timed call (per variant), the judgement, the transforms chosen."""

    task: str
    scene: int
    cpu_s: dict[str, list[float]]
    ok: dict[str, bool]
    reason: dict[str, str]
    sources: dict[str, dict[str, str]]
    T_object: dict[str, list[list[float]] | None]
    T_secondary: dict[str, list[list[float]] | None]

    def median(self, variant: str) -> float:
        return float(np.median(self.cpu_s[variant]))


def _is_swapped(name: str) -> bool:
    return name in _SWAPPED or name.startswith("ditto_core.registration_")


def load_baseline(checkout: str | Path) -> ModuleType:
    """The ``ditto_core.warp`` module of another checkout, bound to that checkout's registration modules; this
    process's own modules stay in place (the baseline's are reachable only through the returned module).

    Functions the baseline imports lazily inside a function body resolve to this tree's modules at call time."""
    pkg = Path(checkout) / "ditto_core"
    if not (pkg / "warp.py").is_file():
        raise FileNotFoundError(f"{pkg / 'warp.py'} not found: --baseline takes a checkout of this repository")
    import ditto_core.warp  # noqa: F401  (this tree's modules first, so they can be restored)

    names = [n for n in sys.modules if _is_swapped(n)]
    saved = {n: sys.modules.pop(n) for n in names}
    finder = CheckoutFinder(Path(checkout), _is_swapped)
    sys.meta_path.insert(0, finder)
    try:
        import ditto_core.warp as base  # noqa: PLC0415  (re-imported from the baseline checkout)

        return base
    finally:
        sys.meta_path.remove(finder)
        for n in [n for n in sys.modules if _is_swapped(n)]:
            del sys.modules[n]
        sys.modules.update(saved)
        import ditto_core

        ditto_core.warp = saved["ditto_core.warp"]  # type: ignore[attr-defined]
        if "ditto_core.registration" in saved:
            ditto_core.registration = saved["ditto_core.registration"]  # type: ignore[attr-defined]


def _clear_live_feature_cache() -> None:
    from ditto_core.correspondence import xfeat

    xfeat._B_CACHE.clear()


@contextlib.contextmanager
def _without_demo_feature_cache() -> Iterator[None]:
    """XFeat's demo-crop feature cache empty inside (and restored after): the baseline's warp calls this tree's
    matcher module (imported lazily), whose demo-side cache the baseline's code did not have."""
    from collections import OrderedDict

    from ditto_core.correspondence import xfeat

    saved = xfeat._A_CACHE
    xfeat._A_CACHE = OrderedDict()
    try:
        yield
    finally:
        xfeat._A_CACHE = saved


def _warp_once(
    warp_module: ModuleType, demo: Any, live: Any, methods: Sequence[str], *, demo_cache: bool = True
) -> tuple[Any, float]:
    """(WARPED or None, CPU seconds) of the simulator's warp chain with ``warp_module``'s warp."""
    with contextlib.nullcontext() if demo_cache else _without_demo_feature_cache():
        return _warp_chain(warp_module, demo, live, methods)


def _warp_chain(warp_module: ModuleType, demo: Any, live: Any, methods: Sequence[str]) -> tuple[Any, float]:
    from ditto_core.errors import DittoError

    _clear_live_feature_cache()
    c0 = time.process_time()
    warped = None
    for spec in methods:
        name, _, det = spec.partition("+")
        cfg = warp_module.WarpConfig(method=name, detect=det == "detect")
        try:
            warped = warp_module.warp_trajectory(demo.traj, demo.recording, live.recording, cfg)
            break
        except DittoError:
            continue
    return warped, time.process_time() - c0


def time_warps(
    demos_dir: str | Path,
    tasks: Sequence[str] = DEFAULT_TASKS,
    scenes: int = 4,
    repeats: int = 3,
    *,
    baseline: ModuleType | None = None,
    resolution: tuple[int, int] = (640, 480),
    progress: Callable[[str], None] | None = None,
) -> list[ViewTiming]:
    """Time the warp of every (task, scene) view ``repeats`` times (alternating with ``baseline`` when given)."""
    import ditto_core.warp as current
    from ditto_core.sim.demo import prepare_demo
    from ditto_core.sim.episode import DEFAULT_WARP_METHODS
    from ditto_core.sim.evaluate import judge_warp
    from ditto_core.sim.live import render_live_scene

    say = progress or (lambda s: None)
    variants: dict[str, ModuleType] = {"current": current}
    if baseline is not None:
        variants = {"baseline": baseline, "current": current}
    out: list[ViewTiming] = []
    warmed = False
    for task in tasks:
        demo = prepare_demo(task, demos_dir, resolution=resolution)
        for k in range(scenes):
            live = render_live_scene(task, k, resolution=resolution)
            if not warmed:  # model loading and the first call of the process, untimed
                for v, mod in variants.items():
                    _warp_once(mod, demo, live, DEFAULT_WARP_METHODS, demo_cache=v == "current")
                warmed = True
            cpu: dict[str, list[float]] = {v: [] for v in variants}
            last: dict[str, Any] = {}
            for r in range(repeats):
                order = list(variants) if r % 2 == 0 else list(variants)[::-1]
                for v in order:
                    warped, s = _warp_once(variants[v], demo, live, DEFAULT_WARP_METHODS, demo_cache=v == "current")
                    cpu[v].append(s)
                    last[v] = warped
            ok: dict[str, bool] = {}
            reason: dict[str, str] = {}
            sources: dict[str, dict[str, str]] = {}
            T_o: dict[str, Any] = {}
            T_s: dict[str, Any] = {}
            for v, w in last.items():
                if w is None:
                    ok[v], reason[v], sources[v], T_o[v], T_s[v] = False, "the warp failed", {}, None, None
                    continue
                j = judge_warp(w, demo.traj, demo.episode_dir, live)
                ok[v], reason[v], sources[v] = bool(j.ok), j.reason, dict(w.match_source)
                T_o[v], T_s[v] = w.T_live_demo_object, w.T_live_demo_secondary
            vt = ViewTiming(task, k, cpu, ok, reason, sources, T_o, T_s)
            out.append(vt)
            say(
                f"{task} {k}: "
                + ", ".join(f"{v} {vt.median(v):.3f} s {'ok' if ok[v] else 'X'} {sources[v]}" for v in variants)
            )
    return out


def _difference(A: Any, B: Any) -> tuple[float, float]:
    """(metres, radians) between two transforms; inf when only one exists."""
    if A is None or B is None:
        return (0.0, 0.0) if A is None and B is None else (float("inf"), float("inf"))
    from ditto_core.rigid import rotation_angle

    a, b = np.asarray(A, dtype=np.float64), np.asarray(B, dtype=np.float64)
    return float(np.linalg.norm(a[:3, 3] - b[:3, 3])), float(rotation_angle(a[:3, :3].T @ b[:3, :3]))


def summarise(views: Sequence[ViewTiming]) -> dict[str, Any]:
    """Per variant: median and max over the views of the per-view median CPU seconds, the argmax view, warps
    judged ok; with two variants the largest object/secondary transform differences and judgement changes."""
    if not views:
        return {"variants": {}, "views": 0}
    names = list(views[0].cpu_s)
    per: dict[str, Any] = {}
    for v in names:
        med = np.array([x.median(v) for x in views])
        i = int(np.argmax(med))
        # the first timed call of each task's first view: the demo's caches are still empty there (except for
        # the first task, whose demo the untimed first call prepared)
        first = [x.cpu_s[v][0] for j, x in enumerate(views) if j == 0 or x.task != views[j - 1].task]
        per[v] = {
            "median_cpu_s": float(np.median(med)),
            "max_cpu_s": float(med[i]),
            "max_view": f"{views[i].task} {views[i].scene}",
            "first_call_per_demo_max_cpu_s": float(max(first)),
            "ok": int(sum(x.ok[v] for x in views)),
        }
    out: dict[str, Any] = {"views": len(views), "variants": per, "load_average": list(os.getloadavg())}
    if len(names) == 2:
        a, b = names
        d_o = [_difference(x.T_object[a], x.T_object[b]) for x in views]
        d_s = [_difference(x.T_secondary[a], x.T_secondary[b]) for x in views]
        out["max_object_difference"] = [max(d[0] for d in d_o), max(d[1] for d in d_o)]
        out["max_secondary_difference"] = [max(d[0] for d in d_s), max(d[1] for d in d_s)]
        out["judgement_changes"] = [f"{x.task} {x.scene}" for x in views if x.ok[a] != x.ok[b]]
    return out


def main(argv: Sequence[str] | None = None) -> int:
    from ditto_core.bench.make import parse_resolution

    p = argparse.ArgumentParser(prog="python -m ditto_core.bench.warp_timing", description=__doc__.split("\n")[0])
    p.add_argument("--demos", type=Path, required=True, help="prepare_demo cache (e.g. a copy of /tmp/s4/sim-demos)")
    p.add_argument("--tasks", nargs="+", default=list(DEFAULT_TASKS))
    p.add_argument("--scenes", type=int, default=4, help="live scenes per task, k = 0..scenes-1 (default 4)")
    p.add_argument("--repeats", type=int, default=3, help="timed calls per view and variant (default 3)")
    p.add_argument("--resolution", default="640x480")
    p.add_argument("--baseline", type=Path, default=None, help="another checkout to A/B against in this process")
    p.add_argument("--json", type=Path, default=None, help="write the per-view rows and the summary here")
    args = p.parse_args(argv)
    base = load_baseline(args.baseline) if args.baseline is not None else None
    load0 = list(os.getloadavg())
    t0 = time.strftime("%H:%M:%S", time.gmtime())
    views = time_warps(
        args.demos,
        args.tasks,
        args.scenes,
        args.repeats,
        baseline=base,
        resolution=parse_resolution(args.resolution),
        progress=lambda s: print(s, flush=True),
    )
    summary = summarise(views)
    summary["load_average_start"] = load0
    summary["utc"] = [t0, time.strftime("%H:%M:%S", time.gmtime())]
    for v, s in summary.get("variants", {}).items():
        print(
            f"{v}: median {s['median_cpu_s']:.3f} CPU s, max {s['max_cpu_s']:.3f} ({s['max_view']}), "
            f"first call per demo max {s['first_call_per_demo_max_cpu_s']:.3f}, ok {s['ok']}/{summary['views']}"
        )
    for key in ("max_object_difference", "max_secondary_difference", "judgement_changes"):
        if key in summary:
            print(f"{key}: {summary[key]}")
    print(f"load average start {load0}, end {summary['load_average']} ({t0}-{summary['utc'][1]} UTC)")
    if args.json is not None:
        rows = [vars(v) for v in views]
        args.json.write_text(json.dumps({"summary": summary, "views": rows}, indent=1))
    return 0


if __name__ == "__main__":
    with contextlib.suppress(BrokenPipeError):
        raise SystemExit(main())
