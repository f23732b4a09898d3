"""``ditto segment EPISODE_DIR [--prompt object:x,y] [--box object:x0,y0,x1,y1] [--force]``."""

from __future__ import annotations

import argparse
import sys
from dataclasses import replace
from typing import Any

from ditto_core.segment.pipeline import SegmentConfig
from ditto_core.segment.prompts import Prompt, parse_prompt

__all__ = ["register"]


def register(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "segment",
        help="segment hand, object and secondary object of a demonstration; write masks/ and time_steps.yaml",
        description=(
            "Segment a demonstration (frame 0 hand-free) and write masks/{object,secondary,hand}/%05d.png and "
            "time_steps.yaml. Imported or user-edited masks and timing are kept unless --force."
        ),
    )
    p.add_argument("episode_dir", metavar="EPISODE_DIR", help="episode directory (any supported layout)")
    p.add_argument(
        "--prompt",
        action="append",
        default=[],
        metavar="KIND[-neg][@FRAME]:X,Y",
        help="point prompt, e.g. object:320,240, secondary:100,80, object-neg:300,200 (repeatable)",
    )
    p.add_argument(
        "--box",
        action="append",
        default=[],
        metavar="KIND[@FRAME]:X0,Y0,X1,Y1",
        help="box prompt, e.g. object:280,200,360,300 (repeatable)",
    )
    p.add_argument("--force", action="store_true", help="overwrite imported/edited masks and user timing")
    p.add_argument("--no-mediapipe", action="store_true", help="hand masks from the depth/motion fallback only")
    p.add_argument("--quiet", action="store_true", help="no progress output")
    p.set_defaults(func=_run)


def _prompts(args: argparse.Namespace) -> list[Prompt]:
    out = [parse_prompt(t) for t in args.prompt]
    out += [parse_prompt(t, box=True) for t in args.box]
    return out


def _run(args: argparse.Namespace) -> int:
    from ditto_core.segment.episode import segment_episode

    prompts = _prompts(args)  # InvalidConfig -> "ditto segment: error: ..." exit 2
    cfg = SegmentConfig()
    if args.no_mediapipe:
        cfg = replace(cfg, hand=replace(cfg.hand, use_mediapipe=False))
    last = [-1]

    def progress(f: float, stage: str) -> None:
        pct = int(f * 100)
        if not args.quiet and pct // 10 != last[0]:
            last[0] = pct // 10
            print(f"[{pct:3d}%] {stage}", file=sys.stderr)

    res = segment_episode(args.episode_dir, prompts=prompts, force=args.force, config=cfg, progress=progress)
    rep = res.report
    ts = res.time_steps
    no_hand = rep.frames_without_hand()
    srcs: dict[str, int] = {}
    for f in rep.frames:
        srcs[f.hand.value] = srcs.get(f.hand.value, 0) + 1
    print(
        f"segmented {len(rep.frames)} frames in {rep.seconds:.1f} s ({rep.seconds_per_frame:.3f} s/frame): "
        f"object {rep.object_source}, secondary {rep.secondary_source}, "
        f"t_start={ts.t_start} ({res.time_sources.get('t_start')}), "
        f"t_stop={ts.t_stop} ({res.time_sources.get('t_stop')})"
    )
    print("hand source per frame: " + ", ".join(f"{k} {v}" for k, v in sorted(srcs.items())))
    if no_hand:
        print(f"frames without a hand: {len(no_hand)}")
    print("written: " + ", ".join(f"{k.value} {n}" for k, n in res.written.items()))
    for m in res.messages:
        print(m)
    for w in rep.warnings[:10]:
        print(f"warning: {w}", file=sys.stderr)
    return 0
