"""Mask files of an episode directory, by priority.

1. Our own layout (wins when present): ``masks/{object,secondary,hand}/%05d.png``, 8-bit, non-zero = inside.
   A ``masks/<kind>/`` folder is authoritative for its kind: a frame without a file there has no mask.
2. The DITTO dataset: ``sam_refined/object_seg_%03d.png`` / ``sam_refined/container_seg_%03d.png``, else
   the Hands23 predictions ``hands23/{left_hand,right_hand}/masks/{2|3|5}_{0|1}_%05d.png``
   (2 hand, 3 object, 5 container/secondary), merged over both hands.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from functools import lru_cache
from pathlib import Path

import cv2
import numpy as np

from ditto_core.errors import InvalidRecording
from ditto_core.io._files import atomic_write_bytes, read_mask
from ditto_core.recording import MaskKind

__all__ = ["MASKS_DIR", "mask_path", "make_mask_loader", "write_masks"]

MASKS_DIR = "masks"
_SAM = {MaskKind.OBJECT: "object_seg", MaskKind.SECONDARY: "container_seg"}
_HANDS23 = {MaskKind.HAND: 2, MaskKind.OBJECT: 3, MaskKind.SECONDARY: 5}


def mask_path(episode_dir: Path, kind: MaskKind, frame: int) -> Path:
    """Path of our own mask file for ``kind`` at ``frame``."""
    return episode_dir / MASKS_DIR / kind.value / f"{frame:05d}.png"


def make_mask_loader(root: Path, shape: tuple[int, int]) -> Callable[[MaskKind, int], np.ndarray | None]:
    """A cached ``(kind, frame) -> (H, W) bool | None`` reader over the mask sources of ``root``."""
    ours = {k: (root / MASKS_DIR / k.value).is_dir() for k in MaskKind}

    @lru_cache(maxsize=256)
    def load(kind: MaskKind, i: int) -> np.ndarray | None:
        if ours[kind]:
            p = mask_path(root, kind, i)
            return read_mask(p, shape) if p.is_file() else None
        if kind in _SAM:
            p = root / "sam_refined" / f"{_SAM[kind]}_{i:03d}.png"
            if p.is_file():
                return read_mask(p, shape)
        out: np.ndarray | None = None
        for hand in ("left_hand", "right_hand"):
            for hand_id in (0, 1):
                p = root / "hands23" / hand / "masks" / f"{_HANDS23[kind]}_{hand_id}_{i:05d}.png"
                if p.is_file():
                    m = read_mask(p, shape)
                    out = m if out is None else (out | m)
        return out

    def loader(kind: MaskKind, i: int) -> np.ndarray | None:
        m = load(MaskKind(kind), int(i))
        return None if m is None else m.copy()

    return loader


def write_masks(episode_dir: str | Path, kind: MaskKind | str, masks: Mapping[int, np.ndarray]) -> list[Path]:
    """Write masks as ``masks/<kind>/%05d.png`` (0/255 8-bit), each atomically (temp file + rename).

    Args:
        episode_dir: the episode directory.
        kind: object, secondary or hand.
        masks: frame index -> (H, W) bool (or 0/non-zero) mask.

    Returns:
        The written paths, in frame order.
    """
    root = Path(episode_dir)
    k = MaskKind(kind)
    out = []
    for frame, mask in sorted(masks.items()):
        m = np.asarray(mask)
        if m.ndim == 3 and m.shape[2] == 1:
            m = m[..., 0]
        if m.ndim != 2:
            raise InvalidRecording(f"{k.value} mask for frame {frame} must be (H, W), got shape {m.shape}")
        ok, buf = cv2.imencode(".png", np.where(m.astype(bool), 255, 0).astype(np.uint8))
        if not ok:  # pragma: no cover - cv2 encodes any uint8 image
            raise InvalidRecording(f"could not encode the {k.value} mask of frame {frame}")
        p = mask_path(root, k, int(frame))
        atomic_write_bytes(p, buf.tobytes())
        out.append(p)
    return out
