"""Encoding frames for the blob store and decoding them back.

- RGB: 8-bit PNG (lossless), served as ``image/png``.
- Depth: 16-bit PNG in millimetres (the core's generic layout; 0 = invalid), served as ``image/png``.
  Quantisation to 1 mm is below the noise of the sensors the paper uses.
- Masks: 8-bit PNG, 255 inside and 0 outside.
- Thumbnails: JPEG, ``thumbnail_width`` pixels wide.
"""

from __future__ import annotations

import cv2
import numpy as np

from ditto_core.errors import InvalidRecording

__all__ = [
    "encode_rgb",
    "decode_rgb",
    "encode_depth",
    "decode_depth",
    "encode_mask",
    "decode_mask",
    "encode_thumbnail",
    "DEPTH_SCALE_M",
]

DEPTH_SCALE_M = 0.001  # metres per unit of the stored 16-bit depth


def _png(img: np.ndarray) -> bytes:
    ok, buf = cv2.imencode(".png", img, [cv2.IMWRITE_PNG_COMPRESSION, 1])
    if not ok:
        raise InvalidRecording(f"could not encode an image of shape {img.shape} as PNG")
    return buf.tobytes()


def encode_rgb(rgb: np.ndarray) -> bytes:
    """(H, W, 3) uint8 RGB -> PNG bytes."""
    return _png(cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))


def decode_rgb(data: bytes) -> np.ndarray:
    """PNG/JPEG bytes -> (H, W, 3) uint8 RGB."""
    img = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR)
    if img is None:
        raise InvalidRecording("stored RGB image is not decodable")
    return cv2.cvtColor(img, cv2.COLOR_BGR2RGB)


def encode_depth(depth: np.ndarray) -> bytes:
    """(H, W) float depth in metres (NaN/<=0 invalid) -> 16-bit PNG in millimetres (0 invalid)."""
    d = np.asarray(depth, dtype=np.float64)
    mm = np.where(np.isfinite(d) & (d > 0), np.round(d / DEPTH_SCALE_M), 0)
    mm = np.where(mm > 65535, 0, mm).astype(np.uint16)
    return _png(mm)


def decode_depth(data: bytes) -> np.ndarray:
    """16-bit PNG millimetres -> (H, W) float32 metres, NaN where invalid."""
    img = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED)
    if img is None or img.dtype != np.uint16 or img.ndim != 2:
        raise InvalidRecording("stored depth image is not a 16-bit single-channel PNG")
    out = img.astype(np.float32) * np.float32(DEPTH_SCALE_M)
    out[img == 0] = np.nan
    return out


def encode_mask(mask: np.ndarray) -> bytes:
    """(H, W) bool -> 8-bit PNG (255 inside)."""
    return _png(np.asarray(mask, dtype=bool).astype(np.uint8) * 255)


def decode_mask(data: bytes, shape: tuple[int, int] | None = None) -> np.ndarray:
    """PNG bytes -> (H, W) bool (any non-zero channel is inside); checks ``shape`` = (H, W) when given."""
    img = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED) if data else None
    if img is None:
        raise InvalidRecording("the mask is not a decodable PNG image")
    if img.ndim == 3:
        if img.shape[2] == 4:  # RGBA: transparent pixels are outside
            img = np.where(img[..., 3:4] > 0, img[..., :3], 0)
        img = img.max(axis=2)
    m = img > 0
    if shape is not None and m.shape != tuple(shape):
        raise InvalidRecording(f"mask is {m.shape[1]}x{m.shape[0]} but frames are {shape[1]}x{shape[0]}")
    return m


def encode_thumbnail(rgb: np.ndarray, width: int) -> bytes:
    """(H, W, 3) uint8 RGB -> JPEG ``width`` pixels wide (aspect kept)."""
    h, w = rgb.shape[:2]
    tw = max(1, min(int(width), w))
    th = max(1, round(h * tw / w))
    small = cv2.resize(rgb, (tw, th), interpolation=cv2.INTER_AREA)
    ok, buf = cv2.imencode(".jpg", cv2.cvtColor(small, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_JPEG_QUALITY, 85])
    if not ok:
        raise InvalidRecording("could not encode a thumbnail")
    return buf.tobytes()
