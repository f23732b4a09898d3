"""Pinhole camera intrinsics, lifting of pixels with depth to 3D and projection back.

Frames: the camera frame uses OpenCV axes (+x right, +y down, +z forward), metres.
Pixel coordinates are (u, v) = (column, row), with the centre of the top-left pixel at (0, 0).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ditto_core.errors import InvalidRecording

__all__ = ["Intrinsics", "valid_depth", "mask_bounds", "lift_pixels", "lift_depth", "project_points"]


@dataclass(frozen=True)
class Intrinsics:
    """Pinhole intrinsics in pixels; ``width``/``height`` are the image size in pixels."""

    fx: float
    fy: float
    cx: float
    cy: float
    width: int
    height: int

    def __post_init__(self) -> None:
        vals = np.array([self.fx, self.fy, self.cx, self.cy], dtype=np.float64)
        if not np.all(np.isfinite(vals)):
            raise InvalidRecording(
                f"intrinsics must be finite, got fx={self.fx} fy={self.fy} cx={self.cx} cy={self.cy}"
            )
        if self.fx <= 0 or self.fy <= 0:
            raise InvalidRecording(f"focal lengths must be positive, got fx={self.fx} fy={self.fy}")
        if self.width <= 0 or self.height <= 0:
            raise InvalidRecording(f"image size must be positive, got {self.width}x{self.height}")

    @property
    def K(self) -> np.ndarray:
        """(3, 3) float64 camera matrix."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    @classmethod
    def from_K(cls, K: np.ndarray, width: int, height: int) -> Intrinsics:
        """Build from a (3, 3) camera matrix."""
        K = np.asarray(K, dtype=np.float64)
        if K.shape != (3, 3):
            raise InvalidRecording(f"camera matrix K must be 3x3, got shape {K.shape}")
        return cls(float(K[0, 0]), float(K[1, 1]), float(K[0, 2]), float(K[1, 2]), int(width), int(height))

    def scaled(self, sx: float, sy: float) -> Intrinsics:
        """Intrinsics of the image resized by factors (sx, sy)."""
        return Intrinsics(
            self.fx * sx,
            self.fy * sy,
            (self.cx + 0.5) * sx - 0.5,
            (self.cy + 0.5) * sy - 0.5,
            round(self.width * sx),
            round(self.height * sy),
        )

    def cropped(self, x0: int, y0: int, width: int, height: int) -> Intrinsics:
        """Intrinsics of the crop whose top-left pixel is (x0, y0)."""
        return Intrinsics(self.fx, self.fy, self.cx - x0, self.cy - y0, int(width), int(height))

    def to_dict(self) -> dict[str, float | int]:
        return {"fx": self.fx, "fy": self.fy, "cx": self.cx, "cy": self.cy, "width": self.width, "height": self.height}


def valid_depth(depth: np.ndarray) -> np.ndarray:
    """(H, W) bool: depth that is finite and > 0 (NaN, ±inf and 0 are invalid)."""
    d = np.asarray(depth)
    return np.isfinite(d) & (d > 0)


def mask_bounds(mask: np.ndarray) -> tuple[int, int, int, int] | None:
    """The tight box ``(x0, y0, x1, y1)`` (x1, y1 exclusive) of the non-zero pixels of an (H, W) mask, or None
    when it is empty. ``cv2.boundingRect`` on the mask's bytes: ~20x faster than ``np.nonzero`` on 640x480."""
    import cv2

    m = np.ascontiguousarray(mask)
    m = m.view(np.uint8) if m.dtype == np.bool_ else (m != 0).view(np.uint8)
    x, y, w, h = cv2.boundingRect(m)
    if w == 0 or h == 0:
        return None
    return int(x), int(y), int(x + w), int(y + h)


def lift_pixels(uv: np.ndarray, z: np.ndarray, K: Intrinsics) -> np.ndarray:
    """Lift pixels with their depths to camera-frame points.

    Args:
        uv: (N, 2) pixel coordinates (u = column, v = row).
        z: (N,) depth in metres along +z; invalid entries (NaN, inf, <= 0) give NaN points.
        K: the camera intrinsics.

    Returns:
        (N, 3) float64 points in metres, camera frame; rows with invalid depth are NaN.
    """
    uv = np.asarray(uv, dtype=np.float64).reshape(-1, 2)
    z = np.asarray(z, dtype=np.float64).reshape(-1)
    if z.shape[0] != uv.shape[0]:
        raise ValueError(f"uv has {uv.shape[0]} rows but z has {z.shape[0]}")
    z = np.where(np.isfinite(z) & (z > 0), z, np.nan)
    x = (uv[:, 0] - K.cx) / K.fx * z
    y = (uv[:, 1] - K.cy) / K.fy * z
    return np.stack([x, y, z], axis=1)


def lift_depth(depth: np.ndarray, K: Intrinsics, mask: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Lift every (masked) pixel with valid depth.

    Args:
        depth: (H, W) float depth in metres.
        K: intrinsics matching the image size.
        mask: optional (H, W) bool; only pixels inside are lifted.

    Returns:
        points (M, 3) float64 metres camera frame, and uv (M, 2) int pixel coordinates of those points.
    """
    depth = np.asarray(depth)
    if depth.ndim == 3 and depth.shape[2] == 1:
        depth = depth[..., 0]
    if mask is None:
        v, u = np.nonzero(valid_depth(depth))
    else:
        box = mask_bounds(mask)
        if box is None:
            return np.zeros((0, 3)), np.zeros((0, 2), np.int64)
        x0, y0, x1, y1 = box  # only the mask's box is read: the same pixels, in the same (row-major) order
        v, u = np.nonzero(valid_depth(depth[y0:y1, x0:x1]) & np.asarray(mask[y0:y1, x0:x1], dtype=bool))
        u, v = u + x0, v + y0
    uv = np.stack([u, v], axis=1)
    return lift_pixels(uv, depth[v, u], K), uv


def project_points(points: np.ndarray, K: Intrinsics) -> np.ndarray:
    """Project (N, 3) camera-frame points (metres) to (N, 2) pixels; points with z <= 0 give NaN."""
    p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    z = np.where(p[:, 2] > 0, p[:, 2], np.nan)
    u = K.fx * p[:, 0] / z + K.cx
    v = K.fy * p[:, 1] / z + K.cy
    return np.stack([u, v], axis=1)
