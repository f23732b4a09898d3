"""Per-pair runtime of the correspondence methods: ``python -m ditto_core.correspondence.timing``.

A synthetic 640x480 pair (a textured disk of radius 100 px over a textured background, moved by a known
small rotation and shift, like two frames of a demonstration) is matched ``--runs`` times per method after
one warm-up call (which loads the model and is reported apart); the table gives the median wall time, the
median CPU time of the process (all threads; less sensitive to other jobs on a shared machine), the
number of correspondences and their median error against the known warp. RAFT and LoFTR need weight
files (DITTO_RAFT_WEIGHTS, DITTO_LOFTR_WEIGHTS); ``--random-weights`` times them with randomly
initialised weights instead (same architecture and cost, meaningless matches: no accuracy is reported).
"""

from __future__ import annotations

import argparse
import os
import statistics
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path

import cv2
import numpy as np

from ditto_core.correspondence.registry import all_specs, get_method, parse_spec
from ditto_core.errors import DittoError

__all__ = ["synthetic_pair", "time_method", "main"]

DEFAULT_SPECS = ("dis", "sift", "xfeat", "xfeat-lighterglue", "aliked-lightglue", "raft", "loftr",
                 "dis+detect", "xfeat+detect")  # fmt: skip


def _texture(rng: np.random.Generator, h: int, w: int) -> np.ndarray:
    acc = np.zeros((h, w, 3))
    for sigma, weight in ((1.0, 0.5), (3.0, 1.0), (8.0, 1.0)):
        acc += weight * sigma * cv2.GaussianBlur(rng.standard_normal((h, w, 3)), (0, 0), sigma)
    acc = (acc - acc.min()) / (acc.max() - acc.min())
    return (acc * 255).astype(np.uint8)


def synthetic_pair(
    size: tuple[int, int] = (640, 480),
    *,
    angle_deg: float = 3.0,
    shift: tuple[float, float] = (4.3, -2.7),
    seed: int = 0,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(image_a, image_b, mask_a, A): a textured disk moved by the (2, 3) affine ``A`` (a's pixels -> b's)."""
    rng = np.random.default_rng(seed)
    w, h = size
    bg, obj = _texture(rng, h, w), _texture(rng, h, w)
    yy, xx = np.mgrid[0:h, 0:w]
    radius = 0.21 * min(w, h)
    mask_a = (xx - w / 2) ** 2 + (yy - h / 2) ** 2 <= radius**2
    A = cv2.getRotationMatrix2D((w / 2, h / 2), angle_deg, 1.0)
    A[:, 2] += np.asarray(shift, dtype=np.float64)
    mask_b = cv2.warpAffine(mask_a.astype(np.uint8), A, (w, h), flags=cv2.INTER_NEAREST) > 0
    image_a = np.where(mask_a[..., None], obj, bg)
    image_b = np.where(mask_b[..., None], cv2.warpAffine(obj, A, (w, h), borderMode=cv2.BORDER_REFLECT), bg)
    return image_a, image_b, mask_a, A


def time_method(spec: str, pair: tuple[np.ndarray, ...], runs: int, **opts: object) -> dict[str, float]:
    """Warm-up time, median/min wall time and median CPU time (all threads) over ``runs`` calls, correspondence
    count and median error [px]."""
    image_a, image_b, mask_a, A = pair
    method = get_method(spec, **opts)
    start = time.perf_counter()
    c = method(image_a, image_b, mask_a)
    warmup = time.perf_counter() - start
    times, cpu = [], []
    for _ in range(runs):
        start, start_cpu = time.perf_counter(), time.process_time()
        c = method(image_a, image_b, mask_a)
        times.append(time.perf_counter() - start)
        cpu.append(time.process_time() - start_cpu)
    error = np.linalg.norm(c.points_b - (c.points_a @ A[:, :2].T + A[:, 2]), axis=1)
    return {
        "warmup_s": warmup,
        "median_s": statistics.median(times),
        "min_s": min(times),
        "cpu_s": statistics.median(cpu),
        "count": float(len(c)),
        "median_error_px": float(np.median(error)) if len(c) else float("nan"),
    }


def _random_weights(folder: Path) -> dict[str, dict[str, object]]:
    import torch
    from kornia.feature import LoFTR

    from ditto_core.correspondence.raft_model import build_raft

    torch.manual_seed(0)
    raft_path, loftr_path = folder / "raft_small_random.pth", folder / "loftr_random.ckpt"
    torch.save(build_raft("small").state_dict(), raft_path)
    torch.save({"state_dict": LoFTR(pretrained=None).state_dict()}, loftr_path)
    return {"raft": {"weights": str(raft_path)}, "loftr": {"weights": str(loftr_path)}}


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m ditto_core.correspondence.timing", description=__doc__)
    parser.add_argument(
        "--methods", nargs="+", default=list(DEFAULT_SPECS), help=f"specs, from {', '.join(all_specs())}"
    )
    parser.add_argument("--runs", type=int, default=5, help="timed calls per method (after one warm-up)")
    parser.add_argument("--size", default="640x480", help="image size WxH")
    parser.add_argument("--angle", type=float, default=3.0, help="in-plane rotation of the object [deg]")
    parser.add_argument("--random-weights", action="store_true", help="time raft/loftr with random weights")
    args = parser.parse_args(argv)
    w, h = (int(v) for v in args.size.lower().split("x"))
    pair = synthetic_pair((w, h), angle_deg=args.angle)
    import torch

    print(f"# {w}x{h} pair, object rotated {args.angle} deg, median of {args.runs} runs after 1 warm-up")
    threads = torch.get_num_threads()
    print(f"# {os.cpu_count()} CPUs, torch {torch.__version__} with {threads} threads, OpenCV {cv2.__version__}")
    print("# load average before: " + ", ".join(f"{v:.1f}" for v in os.getloadavg()))
    print("| method | median s/pair | min s | CPU s/pair | warm-up s (load) | correspondences | median error px |")
    print("|---|---|---|---|---|---|---|")
    with tempfile.TemporaryDirectory() as tmp:
        extra = _random_weights(Path(tmp)) if args.random_weights else {}
        for spec in args.methods:
            name, _ = parse_spec(spec)
            opts = extra.get(name, {})
            try:
                r = time_method(spec, pair, args.runs, **opts)
            except DittoError as exc:
                print(f"| {spec} | - | - | - | - | - | skipped: {exc} |")
                continue
            error = "(random weights)" if opts else f"{r['median_error_px']:.2f}"
            cells = [
                spec,
                f"{r['median_s']:.3f}",
                f"{r['min_s']:.3f}",
                f"{r['cpu_s']:.3f}",
                f"{r['warmup_s']:.2f}",
                str(int(r["count"])),
                error,
            ]
            print("| " + " | ".join(cells) + " |")
    print("# load average after: " + ", ".join(f"{v:.1f}" for v in os.getloadavg()))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
