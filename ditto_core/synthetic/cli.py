"""The command line of the generator: ``python -m ditto_core.synthetic OUT_DIR``."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ditto_core.synthetic.config import SyntheticConfig
from ditto_core.synthetic.scene import make_live_scene, make_sequence


def main(argv: list[str] | None = None) -> int:
    """``python -m ditto_core.synthetic OUT_DIR``: write a demo episode (``OUT_DIR/demo``) and a live view
    (``OUT_DIR/live``) in the DITTO layout with our ``masks/``, plus the ground truth as ``OUT_DIR/truth.npz``."""
    import argparse

    from ditto_core.io import save_episode

    ap = argparse.ArgumentParser(prog="python -m ditto_core.synthetic", description=main.__doc__)
    ap.add_argument("out_dir")
    ap.add_argument("--resolution", default="640x480")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    w, h = (int(x) for x in args.resolution.split("x"))
    cfg = SyntheticConfig(width=w, height=h, fx=600.0 * w / 640, fy=600.0 * w / 640, seed=args.seed)
    seq = make_sequence(cfg)
    live = make_live_scene(
        seq, object_shift=(0.06, -0.08), object_yaw=0.35, secondary_shift=(-0.06, 0.08), secondary_yaw=0.7
    )
    out = Path(args.out_dir)
    save_episode(out / "demo", seq.recording)
    save_episode(out / "live", live.recording)
    np.savez(
        out / "truth.npz",
        T_cam_body=seq.T_cam_body,
        T_live_demo_object=live.T_live_demo_object,
        T_live_demo_secondary=live.T_live_demo_secondary if live.T_live_demo_secondary is not None else np.eye(4),
    )
    print(f"wrote {out / 'demo'} ({cfg.num_frames} frames), {out / 'live'} and {out / 'truth.npz'}")
    return 0
