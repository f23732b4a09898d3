"""``ditto sim run``: imitate a demonstration in a simulated scene with the Panda; writes result.json + run.mp4."""

from __future__ import annotations

import argparse
from pathlib import Path

from ditto_core.errors import InvalidConfig

__all__ = ["register"]


def _resolution(text: str) -> tuple[int, int]:
    from ditto_core.bench.make import parse_resolution

    return parse_resolution(text)


def _load_demo(args: argparse.Namespace, task: str, res: tuple[int, int]):  # type: ignore[no-untyped-def]
    from ditto_core.documents import TrajDocument
    from ditto_core.io import load_recording
    from ditto_core.sim.demo import prepare_demo

    if args.demo is None:
        cache = args.cache or (args.output / "demo")
        b = prepare_demo(task, cache, resolution=res, masks=args.demo_masks, progress=_printer(args))
        return b.traj, b.recording
    p = Path(args.demo)
    if p.is_dir():
        from ditto_core.trajectory import extract_trajectory

        rec = load_recording(p)
        return extract_trajectory(rec), rec
    if not p.is_file():
        raise InvalidConfig(f"--demo {p} is neither a TRAJ.json file nor an episode directory")
    traj = TrajDocument.model_validate_json(p.read_text())
    ep = args.demo_episode or traj.episode
    if ep is None:
        raise InvalidConfig(f"{p} names no episode; pass --demo-episode DIR (the demonstration the TRAJ came from)")
    return traj, load_recording(ep)


def _printer(args: argparse.Namespace):  # type: ignore[no-untyped-def]
    def p(f: float, s: str) -> None:
        if not args.quiet:
            print(f"[{f * 100:5.1f}%] {s}", flush=True)

    return p


def _run(args: argparse.Namespace) -> int:
    from ditto_core.scenes import check_task, load_scene_file
    from ditto_core.sim.demo import live_scene_seed
    from ditto_core.sim.episode import run_episode
    from ditto_core.sim.live import live_from_spec
    from ditto_core.sim.run import RunConfig

    res = _resolution(args.resolution)
    if args.scene is not None:
        spec = load_scene_file(args.scene)
        task = check_task(args.task or spec.task)
    else:
        if args.task is None:
            raise InvalidConfig("give --task TASK or --scene scene.json")
        from ditto_core.scenes import sample_scene

        task = check_task(args.task)
        from dataclasses import replace

        spec = replace(sample_scene(task, live_scene_seed(args.seed)), seed=args.seed)
    out: Path = args.output
    traj, demo = _load_demo(args, task, res)
    live = live_from_spec(spec, resolution=res, camera=args.camera)
    doc, _ = run_episode(traj, demo, live, out, config=RunConfig(video=not args.no_video), progress=_printer(args))
    ph = doc.phases
    for name in ("warp", "grasp", "motion", "task"):
        o = getattr(ph, name)
        print(f"{name:7s} {'ok' if o.ok else 'FAILED'}{'' if o.ok or not o.reason else ': ' + o.reason}")
    print(
        f"{'SUCCESS' if doc.success else 'FAILURE'}: wrote {out / 'result.json'}"
        + (f" and {out / doc.video}" if doc.video else "")
    )
    return 0


def register(subparsers: argparse._SubParsersAction) -> None:
    from ditto_core.scenes import TASKS

    p = subparsers.add_parser("sim", help="simulated robot: execute a demonstration on the Panda in MuJoCo")
    sub = p.add_subparsers(dest="sim_command", metavar="SIM_COMMAND")
    sub.required = True
    r = sub.add_parser("run", help="warp a demonstration onto a simulated live scene and execute it")
    r.add_argument("--task", help=f"one of {', '.join(TASKS)}")
    r.add_argument("--scene", type=Path, help="scene.json / YAML (ditto_core.scenes format) instead of a sampled scene")
    r.add_argument("--seed", type=int, default=0, help="live scene seed (default 0)")
    r.add_argument(
        "--demo",
        help="TRAJ.json (its demo episode from the document or --demo-episode) or a demo episode directory; "
        "default: the benchmark demonstration of the task",
    )
    r.add_argument("--demo-episode", help="the demonstration recording a TRAJ.json was extracted from")
    r.add_argument(
        "--demo-masks",
        choices=("segment", "gt"),
        default="segment",
        help="masks of the default demo: the segmentation pipeline (default) or the renderer's",
    )
    r.add_argument("--cache", type=Path, help="where the default demo is rendered (default RUN_DIR/demo)")
    r.add_argument("--camera", choices=("static", "robot"), default="static", help="observation camera")
    r.add_argument("--resolution", default="640x480", help="WIDTHxHEIGHT of the observation (default 640x480)")
    r.add_argument("--no-video", action="store_true", help="skip the MP4")
    r.add_argument("-q", "--quiet", action="store_true")
    r.add_argument("-o", "--output", type=Path, required=True, metavar="RUN_DIR")
    r.set_defaults(func=_run)
