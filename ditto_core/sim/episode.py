"""One simulated episode end to end: demo (given or the benchmark's) -> live scene -> warp -> robot run.

Shared by ``ditto sim run`` and ``ditto bench sim``; the API's run service calls
:func:`ditto_core.sim.run_on_robot` directly with its own WARPED document.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from pathlib import Path

from ditto_core.documents import PhaseOutcome, RunDocument, RunPhases, TrajDocument
from ditto_core.errors import DittoError
from ditto_core.recording import Recording
from ditto_core.sim.live import LiveScene
from ditto_core.sim.run import RunConfig, demo_object_view, run_on_robot

__all__ = ["run_episode", "DEFAULT_WARP_METHODS"]

# Demo -> live matching for simulated runs, tried in order until one warps. Each goes through the warp's
# tabletop registration (WarpConfig.registration, the API's default), which transfers the small rendered
# objects where XFeat finds 1-13 matches: plain XFeat first (cheapest; its matches seed and support the
# registration), then XFeat after re-detection (the paper's CNOS step) when that is not convincing.
DEFAULT_WARP_METHODS = ("xfeat", "xfeat+detect")

Progress = Callable[[float, str], None]


def run_episode(
    traj: TrajDocument,
    demo: Recording,
    live: LiveScene,
    out_dir: str | Path,
    *,
    config: RunConfig | None = None,
    warp_methods: tuple[str, ...] = DEFAULT_WARP_METHODS,
    progress: Progress | None = None,
) -> tuple[RunDocument, object | None]:
    """Warp ``traj`` onto ``live`` (the API's code path) and execute it; returns (RUN, WARPED or None).

    A :class:`~ditto_core.errors.DittoError` of the warp becomes a RUN document whose warp phase failed.
    Writes ``out_dir/result.json``, ``out_dir/warped.json`` and ``out_dir/run.mp4``.
    """
    from ditto_core.warp import WarpConfig, warp_trajectory

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    report = progress or (lambda f, s: None)
    t0 = time.perf_counter()
    report(0.0, "warping the demonstration onto the live view")
    warped = None
    errors: list[str] = []
    for spec in warp_methods:
        name, _, det = spec.partition("+")
        wcfg = WarpConfig(method=name, detect=det == "detect")
        try:
            warped = warp_trajectory(traj, demo, live.recording, wcfg, progress=lambda f, s: report(0.2 * f, s))
            break
        except DittoError as exc:
            errors.append(f"{spec}: {exc}")
    if warped is None:
        na = PhaseOutcome(ok=False, reason="not attempted")
        doc = RunDocument(
            task=live.task,
            seed=live.seed,
            success=False,
            phases=RunPhases(warp=PhaseOutcome(ok=False, reason="; ".join(errors)), grasp=na, motion=na, task=na),
            timings={"warp": time.perf_counter() - t0},
        )
        (out / "result.json").write_text(json.dumps(doc.model_dump(mode="json"), indent=1))
        return doc, None
    t_warp = time.perf_counter() - t0
    (out / "warped.json").write_text(json.dumps(warped.model_dump(mode="json")))
    doc = run_on_robot(
        warped,
        live,
        out_dir=out,
        progress=lambda f, s: report(0.2 + 0.8 * f, s),
        config=config,
        demo=demo_object_view(demo, traj),
    )
    doc = doc.model_copy(update={"timings": {"warp": t_warp, **doc.timings}, "warnings": [*errors, *doc.warnings]})
    (out / "result.json").write_text(json.dumps(doc.model_dump(mode="json"), indent=1))
    return doc, warped
