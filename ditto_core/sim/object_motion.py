"""What a warped trajectory does to the object, in the robot's +z-up base frame: how far it tilts it and how high
it lifts it. These select the grasp rules that apply in :func:`ditto_core.sim.run.run_on_robot` (the seen-edge rule
for tilting trajectories, the mass-centre term of the ranking for lifted objects)."""

from __future__ import annotations

import numpy as np

__all__ = ["max_lift", "max_tilt_deg"]


def max_tilt_deg(T_base_object: np.ndarray) -> float:
    """Largest angle (deg) between the object's first and any later up direction, (T, 4, 4) poses in a +z-up frame:
    how far the trajectory tilts it (a pour ~75-165 deg; carrying or turning it about the vertical ~0)."""
    R = np.asarray(T_base_object)[:, :3, :3]
    up0 = R[0].T @ np.array([0.0, 0.0, 1.0])  # the world's up in the object's first frame
    c = np.einsum("tij,j->ti", R, up0)[:, 2]  # that direction carried by the object, its z in the world
    return float(np.degrees(np.arccos(np.clip(c.min(), -1.0, 1.0))))


def max_lift(T_base_object: np.ndarray) -> float:
    """Metres the (T, 4, 4) poses (+z up) raise the object's origin above its first pose at most (0 for a drawer
    pulled level): where it is lifted, the grasp carries its weight."""
    z = np.asarray(T_base_object)[:, 2, 3]
    return float(max(z.max() - z[0], 0.0))
