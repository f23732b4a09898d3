"""DITTO-Sim: rendered demonstrations of the ten tasks with ground truth (``make``) and the paper's offline
evaluation plus true-ground-truth errors (``eval``). See docs/benchmark.md."""

from ditto_core.bench.gt import GroundTruth, has_ground_truth, load_ground_truth, load_gt_mask, with_gt_masks
from ditto_core.bench.make import demo_seed, episode_dirs, make_benchmark, make_episode

__all__ = [
    "GroundTruth",
    "demo_seed",
    "episode_dirs",
    "has_ground_truth",
    "load_ground_truth",
    "load_gt_mask",
    "make_benchmark",
    "make_episode",
    "with_gt_masks",
]
