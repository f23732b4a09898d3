"""A small procedural RGB-D sequence generator with known rigid motion (for tests and benchmarks).

A textured box or cylinder (the manipulated object) and optionally a second shape (the secondary object,
e.g. a container) stand on a textured table plane, seen by a pinhole camera with OpenCV axes. Between
``t_start`` and ``t_stop`` the object moves rigidly (lifted, shifted, tilted with a smooth profile),
optionally held by an occluding skin-coloured "hand" ellipsoid that appears shortly before ``t_start``.
Depth gets Gaussian noise whose standard deviation grows with z^2 (like a stereo/ToF sensor) and random
dropouts (NaN). Colours come from a solid 3D value-noise texture fixed to each body, so the appearance moves
rigidly with the body (no UV mapping needed) and shading is mild Lambertian.

Frames are rendered lazily on first access (about 0.1-0.3 s per 640x480 frame), so extracting 11 sampled
frames of a 40-frame recording renders only those. Everything is deterministic given the seed.

Frames: world z up, the table is z = 0; ``T_cam_world`` maps world to camera (OpenCV axes); body frames
have their origin at the shape's centre.
"""

from __future__ import annotations

from ditto_core.synthetic.cli import main
from ditto_core.synthetic.config import LiveScene, Shape, SyntheticConfig, SyntheticSequence, look_at, pose
from ditto_core.synthetic.scene import make_live_scene, make_sequence

__all__ = [
    "Shape",
    "SyntheticConfig",
    "SyntheticSequence",
    "LiveScene",
    "make_sequence",
    "make_live_scene",
    "look_at",
    "pose",
    "main",
]
