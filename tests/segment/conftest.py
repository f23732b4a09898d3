"""Shared fixtures of the segmentation tests: real tabletop frames and one small rendered demonstration."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from ditto_core.camera import Intrinsics
from ditto_core.recording import Recording

from .synth import demo

DATA = Path(__file__).resolve().parents[1] / "data" / "real_tabletop"


def real_frame(name: str) -> tuple[np.ndarray, np.ndarray, Intrinsics]:
    """RGB (H, W, 3) uint8, depth (H, W) float32 metres (NaN invalid) and intrinsics of a real frame."""
    import cv2
    import yaml

    root = DATA / name
    rgb = cv2.imread(str(root / "rgb" / "00000.png"))[..., ::-1].copy()
    depth = np.load(root / "depth" / "00000.npy")[..., 0].astype(np.float32)
    depth[~(depth > 0)] = np.nan
    y = yaml.safe_load((root / "intrinsics.yaml").read_text())
    K = Intrinsics(y["f_x"], y["f_y"], y["c_x"], y["c_y"], rgb.shape[1], rgb.shape[0])
    return rgb, depth, K


@pytest.fixture(scope="session")
def synth_demo() -> tuple[Recording, dict]:
    """A 30-frame 256x192 ray-cast pick-and-place with a hand and GT (seeded)."""
    return demo(n=30, width=256, height=192, seed=0)


@pytest.fixture(scope="session")
def synth_result(synth_demo):
    from ditto_core.segment import segment_recording

    rec, _ = synth_demo
    return segment_recording(rec)
