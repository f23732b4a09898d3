"""DITTO-Sim: rendered RGB-D demonstrations of the ten tasks in the DITTO episode layout, with ground truth.

Episode layout (read by ``ditto_core.io.load_recording`` exactly like the real dataset)::

    <episode>/rgb/%05d.png            RGB
    <episode>/depth/%05d.npy          float32 metres, (H, W, 1); NaN and 0 are invalid (stereo-like noise)
    <episode>/intrinsics.yaml         f_x f_y c_x c_y
    <episode>/time_steps.yaml         t_start (grasp) t_stop (release)
    <episode>/gt/...                  ground truth, never read by the pipeline (see ditto_core.bench.gt)

A benchmark is ``<out>/<task>/demo_<k>/`` for k = 0..demos-1. Every episode is deterministic for its
``(task, seed, demo_index)``: the scene is ``sample_scene(task, demo_seed(seed, demo_index))``.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np
import yaml

from ditto_core.bench.gt import load_ground_truth, pipeline_poses
from ditto_core.bench.hand import palm_centre
from ditto_core.bench.motion import plan_demo
from ditto_core.bench.render import LABEL_HAND, LABEL_OBJECT, LABEL_SECONDARY, SceneRenderer, add_depth_noise
from ditto_core.camera import lift_depth
from ditto_core.errors import InvalidConfig
from ditto_core.scenes import TASKS, check_task, dump_scene_file, sample_scene
from ditto_core.scenes._se3 import inv

__all__ = ["make_episode", "make_benchmark", "demo_seed", "episode_dirs", "parse_resolution", "RESOLUTIONS"]

Progress = Callable[[float, str], None]
RESOLUTIONS = {"320x240": (320, 240), "640x480": (640, 480), "1280x720": (1280, 720)}


def demo_seed(seed: int, demo_index: int) -> int:
    """The scene seed of demonstration ``demo_index`` of a benchmark made with ``seed``."""
    return int(seed) * 1000 + int(demo_index)


def parse_resolution(text: str) -> tuple[int, int]:
    """``"640x480"`` -> (640, 480); raises InvalidConfig on malformed text."""
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError as exc:
        raise InvalidConfig(f"resolution must look like 640x480, got {text!r}") from exc
    if not (16 <= w <= 4096 and 16 <= h <= 4096):
        raise InvalidConfig(f"resolution {w}x{h} is outside 16..4096 pixels")
    return w, h


def _nested(T: np.ndarray) -> list:
    return np.round(np.asarray(T, dtype=np.float64), 9).tolist()


def make_episode(
    out_dir: str | Path,
    task: str,
    *,
    demo_index: int = 0,
    seed: int = 0,
    resolution: tuple[int, int] = (640, 480),
    progress: Progress | None = None,
    depth_noise: float = 0.0018,
    write_masks: bool = False,
) -> Path:
    """Render one demonstration of ``task`` into the episode directory ``out_dir`` (created).

    Args:
        out_dir: the episode directory to write (``rgb/``, ``depth/``, yaml files, ``gt/``).
        task: one of :data:`ditto_core.scenes.TASKS`.
        demo_index, seed: which demonstration (deterministic for the pair).
        resolution: (width, height) in pixels.
        progress: optional ``(fraction, stage)`` callback.
        depth_noise: k of the depth noise sigma = k z² (metres); 0 disables noise and dropouts.
        write_masks: also write the GT masks as ``masks/{object,secondary,hand}`` (the pipeline's own mask
            layout, which it then uses instead of running segmentation).

    Returns:
        The episode directory.
    """
    import cv2

    check_task(task)
    width, height = int(resolution[0]), int(resolution[1])
    out = Path(out_dir)
    for sub in ("rgb", "depth", "gt/masks/object", "gt/masks/secondary", "gt/masks/hand"):
        (out / sub).mkdir(parents=True, exist_ok=True)
    scene_seed = demo_seed(seed, demo_index)
    spec = sample_scene(task, scene_seed)
    rng = np.random.default_rng([TASKS.index(task), scene_seed & 0xFFFFFFFF, 7])
    motion = plan_demo(spec, rng)
    noise_rng = np.random.default_rng([TASKS.index(task), scene_seed & 0xFFFFFFFF, 11])
    n = motion.num_frames
    sec = spec.secondary
    png = [cv2.IMWRITE_PNG_COMPRESSION, 1]
    T_cam_obj, T_cam_sec, hand_cam, hand_grasp, centroids, pixels = [], [], [], [], [], []
    with SceneRenderer(spec, width=width, height=height, hand=motion.hand_shape) as r:
        K = r.intrinsics
        for i in range(n):
            jv = None if motion.joint_value is None else float(motion.joint_value[i])
            r.set_state(motion.T_world_object[i], motion.T_world_hand[i], jv)
            T_cw = inv(r.T_world_cam())
            f = r.render()
            T_cam_obj.append(T_cw @ r.body_pose(spec.manipulated.name))
            if sec is not None:
                T_cam_sec.append(T_cw @ r.body_pose(sec.name))
            Th = T_cw @ motion.T_world_hand[i]
            vis = bool(motion.hand_visible[i])
            hand_cam.append((Th[:3, :3] @ palm_centre(motion.hand_shape) + Th[:3, 3]).tolist() if vis else None)
            hand_grasp.append(Th[:3, 3].tolist() if vis else None)
            obj_mask = f.labels == LABEL_OBJECT
            pts, _ = lift_depth(f.depth, K, obj_mask)
            centroids.append(pts.mean(axis=0).tolist() if len(pts) else None)
            pixels.append(int(obj_mask.sum()))
            rgb = f.rgb.astype(np.float32) + noise_rng.normal(scale=1.5, size=f.rgb.shape)
            rgb8 = np.clip(rgb, 0, 255).astype(np.uint8)
            depth = add_depth_noise(f.depth, noise_rng, k=depth_noise) if depth_noise > 0 else f.depth.copy()
            if depth_noise <= 0:
                depth[depth <= 0] = np.nan
            cv2.imwrite(str(out / "rgb" / f"{i:05d}.png"), rgb8[..., ::-1], png)
            np.save(out / "depth" / f"{i:05d}.npy", depth[..., None].astype(np.float32))
            for kind, lab in (("object", LABEL_OBJECT), ("secondary", LABEL_SECONDARY), ("hand", LABEL_HAND)):
                if kind == "secondary" and sec is None:
                    continue
                m = ((f.labels == lab) * 255).astype(np.uint8)
                cv2.imwrite(str(out / "gt" / "masks" / kind / f"{i:05d}.png"), m, png)
                if write_masks:
                    (out / "masks" / kind).mkdir(parents=True, exist_ok=True)
                    cv2.imwrite(str(out / "masks" / kind / f"{i:05d}.png"), m, png)
            if progress is not None:
                progress((i + 1) / n, f"rendering {task} demo {demo_index}: frame {i + 1}/{n}")
        T_cam_world = inv(r.T_world_cam())
    if sec is None:
        (out / "gt" / "masks" / "secondary").rmdir()
    (out / "intrinsics.yaml").write_text(
        yaml.safe_dump({"f_x": float(K.fx), "f_y": float(K.fy), "c_x": float(K.cx), "c_y": float(K.cy)})
    )
    (out / "time_steps.yaml").write_text(yaml.safe_dump({"t_start": motion.t_grasp, "t_stop": motion.t_release}))
    dump_scene_file(spec, out / "gt" / "scene.json")
    gt = {
        "version": 1,
        "task": task,
        "seed": int(seed),
        "demo_index": int(demo_index),
        "scene_seed": scene_seed,
        "num_frames": n,
        "width": width,
        "height": height,
        "intrinsics": K.to_dict(),
        "t_grasp": motion.t_grasp,
        "t_release": motion.t_release,
        "depth_noise_k": depth_noise,
        "T_cam_world": _nested(T_cam_world),
        "T_cam_object": [_nested(T) for T in T_cam_obj],
        "T_cam_secondary": [_nested(T) for T in T_cam_sec] if sec is not None else None,
        "joint_value": None if motion.joint_value is None else [float(v) for v in motion.joint_value],
        "hand_cam": hand_cam,
        "hand_grasp_cam": hand_grasp,
        "hand_visible": [bool(v) for v in motion.hand_visible],
        "object_centroid_cam": centroids,
        "object_pixels": pixels,
        "object_name": spec.manipulated.name,
        "secondary_name": sec.name if sec is not None else None,
        "pipeline_anchor_frame": motion.t_grasp,
        "T_cam_object_pipeline": [],
    }
    path = out / "gt" / "ground_truth.json"
    path.write_text(json.dumps(gt))
    g = load_ground_truth(out)
    gt["T_cam_object_pipeline"] = [_nested(T) for T in pipeline_poses(g, motion.t_grasp)]
    path.write_text(json.dumps(gt))
    return out


def episode_dirs(data_dir: str | Path, tasks: Sequence[str] | None = None) -> dict[str, list[Path]]:
    """The episodes of a benchmark (or a real DITTO dataset): ``{task: [episode dirs]}``, sorted.

    An episode is any directory holding ``rgb/``; the task is its parent directory's name.
    """
    root = Path(data_dir)
    if not root.is_dir():
        raise InvalidConfig(f"{root} is not a directory")
    found: dict[str, list[Path]] = {}
    for rgb in sorted(root.rglob("rgb")):
        if not rgb.is_dir() or "gt" in rgb.parts[len(root.parts) :]:
            continue
        ep = rgb.parent
        task = ep.parent.name if ep != root else ep.name
        if tasks and task not in tasks:
            continue
        found.setdefault(task, []).append(ep)
    return found


def make_benchmark(
    out_dir: str | Path,
    tasks: Sequence[str] = TASKS,
    demos: int = 5,
    seed: int = 0,
    resolution: tuple[int, int] = (640, 480),
    progress: Progress | None = None,
    *,
    show_bar: bool = True,
) -> dict[str, list[Path]]:
    """Render ``demos`` demonstrations of every task into ``out_dir/<task>/demo_<k>``.

    Returns ``{task: [episode dirs]}``; writes ``out_dir/benchmark.json`` (what was made, timings).
    """
    from tqdm import tqdm

    for t in tasks:
        check_task(t)
    if demos < 1:
        raise InvalidConfig(f"demos must be >= 1, got {demos}")
    root = Path(out_dir)
    root.mkdir(parents=True, exist_ok=True)
    jobs = [(t, k) for t in tasks for k in range(demos)]
    made: dict[str, list[Path]] = {}
    timings: dict[str, float] = {}
    bar = tqdm(jobs, desc="bench make", unit="demo", disable=not show_bar)
    for j, (t, k) in enumerate(bar):
        t0 = time.perf_counter()
        ep = make_episode(root / t / f"demo_{k}", t, demo_index=k, seed=seed, resolution=resolution)
        timings[f"{t}/demo_{k}"] = round(time.perf_counter() - t0, 3)
        made.setdefault(t, []).append(ep)
        if progress is not None:
            progress((j + 1) / len(jobs), f"{t} demo {k}")
    meta = {
        "tasks": list(tasks),
        "demos": demos,
        "seed": seed,
        "resolution": list(resolution),
        "seconds": timings,
        "total_seconds": round(sum(timings.values()), 2),
    }
    (root / "benchmark.json").write_text(json.dumps(meta, indent=1))
    return made
