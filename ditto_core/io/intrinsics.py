"""Reading camera intrinsics files: ``intrinsics.yaml``/``.json`` with ``f_x f_y c_x c_y`` (the DITTO
dataset), ``fx fy cx cy``, or a 3x3 ``K``."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from ditto_core.camera import Intrinsics
from ditto_core.errors import InvalidRecording
from ditto_core.io._files import read_mapping

__all__ = ["INTRINSICS_FILES", "find_intrinsics_file", "read_intrinsics"]

INTRINSICS_FILES = ("intrinsics.yaml", "intrinsics.yml", "intrinsics.json")
_KEYS = (("f_x", "f_y", "c_x", "c_y"), ("fx", "fy", "cx", "cy"))


def find_intrinsics_file(root: Path) -> Path:
    """The intrinsics file of an episode directory, or :class:`InvalidRecording` when there is none."""
    for name in INTRINSICS_FILES:
        if (root / name).is_file():
            return root / name
    raise InvalidRecording(f"{root}: no intrinsics: expected one of {', '.join(INTRINSICS_FILES)}")


def _number(path: Path, key: str, value: object) -> float:
    try:
        x = float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError) as exc:
        raise InvalidRecording(f"{path}: intrinsic {key} must be a number, got {value!r}") from exc
    if not math.isfinite(x):
        raise InvalidRecording(f"{path}: non-finite intrinsics: {key} = {value!r}")
    return x


def read_intrinsics(path: Path, width: int, height: int) -> Intrinsics:
    """Parse an intrinsics file for images of ``width`` x ``height`` pixels.

    Accepted keys: ``f_x, f_y, c_x, c_y`` | ``fx, fy, cx, cy`` | ``K`` (3x3 nested list or 9 numbers).
    Optional ``width``/``height`` keys must match the images.
    """
    data = read_mapping(path)
    if "K" in data:
        try:
            K = np.asarray(data["K"], dtype=np.float64).reshape(3, 3)
        except (TypeError, ValueError) as exc:
            raise InvalidRecording(f"{path}: K must be a 3x3 matrix, got {data['K']!r}") from exc
        if not np.all(np.isfinite(K)):
            raise InvalidRecording(f"{path}: non-finite intrinsics: K = {K.tolist()}")
        vals: tuple[float, ...] = (float(K[0, 0]), float(K[1, 1]), float(K[0, 2]), float(K[1, 2]))
    else:
        for keys in _KEYS:
            if all(k in data for k in keys):
                vals = tuple(_number(path, k, data[k]) for k in keys)
                break
        else:
            raise InvalidRecording(
                f"{path}: expected keys f_x, f_y, c_x, c_y (or fx, fy, cx, cy, or a 3x3 K), found {sorted(data)}"
            )
    for key, expected in (("width", width), ("height", height)):
        if key in data and int(data[key]) != expected:
            raise InvalidRecording(f"{path}: {key} is {data[key]} but the images are {width}x{height}")
    try:
        return Intrinsics(float(vals[0]), float(vals[1]), float(vals[2]), float(vals[3]), int(width), int(height))
    except InvalidRecording as exc:
        raise InvalidRecording(f"{path}: {exc}") from exc
