"""Low-level readers and atomic writers for image, array and YAML/JSON files (the edge of the core).

Every reader raises :class:`~ditto_core.errors.InvalidRecording` naming the file and the problem.
"""

from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import yaml

from ditto_core.errors import InvalidRecording

__all__ = [
    "read_rgb",
    "read_mask",
    "read_depth_png_mm",
    "read_npy",
    "read_mapping",
    "atomic_write_bytes",
    "atomic_write_text",
    "IMAGE_SUFFIXES",
]

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg")


def _imread(path: Path, flags: int) -> np.ndarray:
    try:
        data = np.fromfile(str(path), dtype=np.uint8)
    except OSError as exc:
        raise InvalidRecording(f"{path}: cannot read file ({exc.strerror or exc})") from exc
    img = cv2.imdecode(data, flags) if data.size else None
    if img is None:
        raise InvalidRecording(f"{path}: unreadable image (not a valid PNG/JPEG file)")
    return img


def read_rgb(path: Path) -> np.ndarray:
    """(H, W, 3) uint8 RGB from a PNG/JPEG file (8-bit; 16-bit colour is scaled down)."""
    img = _imread(path, cv2.IMREAD_UNCHANGED)
    if img.dtype == np.uint16:
        img = (img // 257).astype(np.uint8)
    if img.dtype != np.uint8:
        raise InvalidRecording(f"{path}: expected an 8-bit colour image, got dtype {img.dtype}")
    if img.ndim == 2:
        return cv2.cvtColor(img, cv2.COLOR_GRAY2RGB)
    if img.shape[2] == 4:
        return cv2.cvtColor(img, cv2.COLOR_BGRA2RGB)
    return cv2.cvtColor(img, cv2.COLOR_BGR2RGB)


def read_mask(path: Path, shape: tuple[int, int]) -> np.ndarray:
    """(H, W) bool mask from an 8-bit image: non-zero in any channel = inside; size must equal ``shape``."""
    img = _imread(path, cv2.IMREAD_UNCHANGED)
    m = img > 0 if img.ndim == 2 else np.any(img > 0, axis=2)
    if m.shape != tuple(shape):
        raise InvalidRecording(f"{path}: mask is {m.shape[1]}x{m.shape[0]} but the images are {shape[1]}x{shape[0]}")
    return m


def read_depth_png_mm(path: Path) -> np.ndarray:
    """(H, W) float32 metres from a 16-bit PNG in millimetres; 0 becomes NaN."""
    img = _imread(path, cv2.IMREAD_UNCHANGED)
    if img.ndim != 2 or img.dtype != np.uint16:
        raise InvalidRecording(
            f"{path}: depth PNG must be single-channel 16-bit millimetres, got dtype {img.dtype} shape {img.shape}"
        )
    d = img.astype(np.float32) / 1000.0
    d[img == 0] = np.nan
    return d


def read_npy(path: Path) -> np.ndarray:
    """A numeric array from a ``.npy`` file; pickled (object) arrays are refused."""
    try:
        arr = np.load(str(path), allow_pickle=False)
    except ValueError as exc:
        raise InvalidRecording(f"{path}: pickled arrays are refused (allow_pickle=False): {exc}") from exc
    except OSError as exc:
        raise InvalidRecording(f"{path}: cannot read array ({exc})") from exc
    return np.asarray(arr)


def read_mapping(path: Path) -> dict[str, Any]:
    """A YAML or JSON file whose top level is a mapping."""
    try:
        text = path.read_text()
    except OSError as exc:
        raise InvalidRecording(f"{path}: cannot read file ({exc.strerror or exc})") from exc
    try:
        data = json.loads(text) if path.suffix == ".json" else yaml.safe_load(text)
    except (yaml.YAMLError, json.JSONDecodeError) as exc:
        raise InvalidRecording(f"{path}: not valid {'JSON' if path.suffix == '.json' else 'YAML'}: {exc}") from exc
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise InvalidRecording(f"{path}: expected a mapping at the top level, got {type(data).__name__}")
    return data


def atomic_write_bytes(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path`` through a temporary file in the same folder and an atomic rename."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=str(path.parent))
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def atomic_write_text(path: Path, text: str) -> None:
    atomic_write_bytes(path, text.encode("utf-8"))
