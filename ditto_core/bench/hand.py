"""A kinematic human hand-and-forearm made of capsules (skin colour) for rendered demonstrations.

Hand frame ``H`` (origin at the grasp centre, the middle of the held cross-section):
+z_H is the approach direction (palm -> object), +x_H points from the thumb to the fingers, +y_H = z × x
(the finger stacking direction). The palm lies behind the object at ``z_H = -(depth + palm)``, the fingers
wrap the object on the +x_H side, the thumb on the -x_H side, the wrist and forearm leave towards -x_H / -z_H.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["HandShape", "hand_xml", "HAND_BODY", "palm_centre"]

HAND_BODY = "hand"
SKIN = "0.87 0.68 0.56 1"
SLEEVE = "0.25 0.3 0.45 1"
PALM_HALF = 0.012  # half thickness of the palm (metres)


@dataclass(frozen=True)
class HandShape:
    """Grip geometry: ``width`` half grip width along x_H, ``depth`` object extent from the centre to the palm
    along -z_H, ``curl`` how far the fingertips reach past the centre along +z_H (metres)."""

    width: float
    depth: float
    curl: float


def palm_centre(shape: HandShape) -> np.ndarray:
    """(3,) palm centre in the hand frame, metres."""
    return np.array([0.0, 0.0, -(shape.depth + PALM_HALF)])


def _f(*v: float) -> str:
    return " ".join(f"{x:.5g}" for x in v)


def hand_xml(shape: HandShape, *, name: str = HAND_BODY) -> str:
    """MJCF of a mocap body ``name`` (no collisions) with palm, four fingers, thumb and forearm."""
    w, d, c = shape.width, shape.depth, shape.curl
    zp = -(d + PALM_HALF)
    geoms = [
        f'<geom name="{name}/palm" type="box" size="{_f(0.045, 0.04, PALM_HALF)}" pos="{_f(0.005, 0, zp)}" '
        f'rgba="{SKIN}"/>'
    ]
    xf = w + 0.011
    for i, y in enumerate((-0.027, -0.009, 0.009, 0.027)):
        k = 1.0 - 0.12 * abs(i - 1.5)  # outer fingers slightly shorter
        p0 = (0.045, y, zp)
        p1 = (xf, y, zp + 0.5 * (d + PALM_HALF))
        p2 = (xf, y, 0.1 * d)
        p3 = (0.45 * w + 0.006, y, c * k)
        for j, (a, b) in enumerate(((p0, p1), (p1, p2), (p2, p3))):
            geoms.append(
                f'<geom name="{name}/f{i}{j}" type="capsule" fromto="{_f(*a, *b)}" size="0.0085" rgba="{SKIN}"/>'
            )
    t0 = (-0.03, -0.03, zp)
    t1 = (-(w + 0.012), -0.02, zp + 0.5 * (d + PALM_HALF))
    t2 = (-(0.5 * w + 0.006), -0.012, 0.6 * c)
    geoms.append(f'<geom name="{name}/t0" type="capsule" fromto="{_f(*t0, *t1)}" size="0.0105" rgba="{SKIN}"/>')
    geoms.append(f'<geom name="{name}/t1" type="capsule" fromto="{_f(*t1, *t2)}" size="0.0095" rgba="{SKIN}"/>')
    wrist = np.array([-0.05, 0.0, zp - 0.004])
    arm_dir = np.array([-0.88, 0.0, -0.47])
    elbow = wrist + 0.30 * arm_dir
    sleeve = wrist + 0.12 * arm_dir
    geoms.append(f'<geom name="{name}/wrist" type="sphere" size="0.027" pos="{_f(*wrist)}" rgba="{SKIN}"/>')
    geoms.append(
        f'<geom name="{name}/forearm" type="capsule" fromto="{_f(*wrist, *sleeve)}" size="0.028" rgba="{SKIN}"/>'
    )
    geoms.append(
        f'<geom name="{name}/sleeve" type="capsule" fromto="{_f(*sleeve, *elbow)}" size="0.036" rgba="{SLEEVE}"/>'
    )
    body = "".join(g.replace("/>", ' contype="0" conaffinity="0" group="1"/>') for g in geoms)
    return f'<body name="{name}" mocap="true" pos="0 -3 3">{body}</body>'
