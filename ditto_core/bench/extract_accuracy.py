"""Extraction accuracy of single rendered episodes against their ground truth (the docs/core.md table).

``python -m ditto_core.bench.extract_accuracy EPISODE_DIR... [--no-refine] [--own-masks] [--json OUT]``
extracts each episode with the default :class:`~ditto_core.trajectory.ExtractConfig` (masks: the GT masks, as
``ditto bench eval`` uses them; ``--own-masks``: the episode's ``masks/``, e.g. from segmentation) and
prints, per episode, the largest per-step error and the largest chained error (start -> every sampled
frame), rotation in rad and translation in mm at the object, with the median per-step rotation, and the
extraction's CPU seconds.
"""

from __future__ import annotations

import argparse
import json
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ditto_core.rigid import rotation_angle
from ditto_core.trajectory import ExtractConfig, extract_trajectory

__all__ = ["ExtractAccuracy", "extract_accuracy", "trajectory_accuracy", "main"]


@dataclass(frozen=True)
class ExtractAccuracy:
    """Errors of one extraction against the ground truth (rad; mm at the object)."""

    episode: str
    step_rot_max: float
    step_rot_median: float
    step_mm_max: float
    chain_rot_max: float
    chain_mm_max: float
    cpu_seconds: float
    step_rot: list[float]
    step_mm: list[float]

    @property
    def meets_step(self) -> bool:  # issue 2: per step < 2 mm / 0.01 rad
        return self.step_rot_max < 0.01 and self.step_mm_max < 2.0

    @property
    def meets_chain(self) -> bool:  # issue 2: chained < 5 mm / 0.03 rad
        return self.chain_rot_max < 0.03 and self.chain_mm_max < 5.0


def _err(est: np.ndarray, true: np.ndarray, p: np.ndarray) -> tuple[float, float]:
    ph = np.append(p, 1.0)
    return rotation_angle(est[:3, :3] @ true[:3, :3].T), 1000.0 * float(np.linalg.norm((est @ ph - true @ ph)[:3]))


def extract_accuracy(
    episode: str | Path, config: ExtractConfig | None = None, *, gt_masks: bool = True
) -> ExtractAccuracy:
    """Extract ``episode`` (with its GT masks, or its own with ``gt_masks=False``) and compare each step and
    each chained pose with ``<episode>/gt``."""
    from ditto_core.bench.gt import with_gt_masks
    from ditto_core.io import load_recording

    rec = load_recording(episode)
    if gt_masks:
        rec = with_gt_masks(rec, episode)
    t = time.process_time()
    traj = extract_trajectory(rec, config or ExtractConfig())
    return trajectory_accuracy(traj, episode, time.process_time() - t)


def trajectory_accuracy(traj: Any, episode: str | Path, cpu_seconds: float = float("nan")) -> ExtractAccuracy:
    """The errors of an extracted trajectory (a TRAJ document: ``poses()`` and ``frames``) of ``episode`` against
    its ``gt/``, each step and each chained pose (start -> every sampled frame)."""
    from ditto_core.bench.gt import load_ground_truth

    gt = load_ground_truth(episode)
    P, fr = traj.poses(), traj.frames
    step = [_err(P[k + 1] @ np.linalg.inv(P[k]), gt.motion(fr[k], fr[k + 1]), P[k][:3, 3]) for k in range(len(fr) - 1)]
    chain = [_err(P[k] @ np.linalg.inv(P[0]), gt.motion(fr[0], fr[k]), P[0][:3, 3]) for k in range(1, len(fr))]
    s, c = np.array(step), np.array(chain)
    return ExtractAccuracy(
        episode=str(episode),
        step_rot_max=float(s[:, 0].max()),
        step_rot_median=float(np.median(s[:, 0])),
        step_mm_max=float(s[:, 1].max()),
        chain_rot_max=float(c[:, 0].max()),
        chain_mm_max=float(c[:, 1].max()),
        cpu_seconds=cpu_seconds,
        step_rot=[round(float(x), 5) for x in s[:, 0]],
        step_mm=[round(float(x), 3) for x in s[:, 1]],
    )


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m ditto_core.bench.extract_accuracy", description=__doc__)
    p.add_argument("episodes", nargs="+", help="rendered episode directories (with gt/)")
    p.add_argument("--no-refine", action="store_true", help="ExtractConfig(refine=False): flow + RANSAC only")
    p.add_argument("--own-masks", action="store_true", help="the episode's masks/ instead of the GT masks")
    p.add_argument("--json", type=Path, help="also write every result to this JSON file")
    args = p.parse_args(argv)
    cfg = ExtractConfig(refine=not args.no_refine)
    rows = []
    print("| episode | step rad max (median) / mm | chained rad / mm | CPU s |")
    print("|---|---|---|---|")
    for ep in args.episodes:
        a = extract_accuracy(ep, cfg, gt_masks=not args.own_masks)
        rows.append(a)
        b1, b2 = ("**", "**") if a.meets_step else ("", "")
        c1, c2 = ("**", "**") if a.meets_chain else ("", "")
        print(
            f"| {Path(ep).name} | {b1}{a.step_rot_max:.4f} ({a.step_rot_median:.4f}) / {a.step_mm_max:.1f}{b2} | "
            f"{c1}{a.chain_rot_max:.4f} / {a.chain_mm_max:.1f}{c2} | {a.cpu_seconds:.2f} |",
            flush=True,
        )
    print(f"step targets met: {sum(a.meets_step for a in rows)}/{len(rows)}; "
          f"chained targets met: {sum(a.meets_chain for a in rows)}/{len(rows)}")  # fmt: skip
    if args.json:
        args.json.write_text(json.dumps([asdict(a) for a in rows], indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
