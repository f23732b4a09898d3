"""Grasp candidates for the Panda hand on a live point cloud, and their ranking (paper Sec. III-C).

The paper detects grasps with Contact-GraspNet over the live scene, keeps those on the re-detected
object mask, filters them by IK reachability and picks the one closest to the warped hand position.
Our CPU default replaces the network by an **antipodal sampler** on the single-view object cloud:

1. approach directions on a hemisphere around "down" (world +z up) and rolls about each approach;
2. for each, the tool centre point is placed ``depth`` past the first object surface met along the
   approach; the object points between the pads give the contact patches, the grasp is re-centred
   between them and the width between the fingers is measured on the whole swept finger length;
3. antipodality: the visible surface normals at the two contact patches must be parallel to the
   closing axis (friction cone); width must fit the 8 cm stroke with clearance;
4. collision: no scene point (object, table, neighbours) inside the open fingers or the palm,
   over the whole straight approach from the pre-grasp pose.

Frames: everything in one frame with +z up (the arm base), metres. The tool frame is the Panda's
``panda_hand_tcp``: +z approach, +y finger closing axis, origin between the pads.
:class:`ContactGraspNet` is the adapter for the paper's network; it needs local weights.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from ditto_core.errors import InvalidConfig, MissingWeights, NoReachableGrasp
from ditto_core.robot.cloud import FreeSpace, estimate_normals, mass_centre_estimate, voxel_downsample
from ditto_core.weights import resolve_weight_file

__all__ = [
    "Grasp",
    "GraspConfig",
    "GripperGeometry",
    "estimate_normals",
    "sample_antipodal_grasps",
    "rank_grasps",
    "closing_line_offset",
    "mass_centre_estimate",
    "ContactGraspNet",
    "voxel_downsample",
    "FreeSpace",
]


@dataclass(frozen=True)
class GripperGeometry:
    """The Panda hand in the tcp frame (from the URDF's collision boxes), metres."""

    max_opening: float = 0.08  # between the pad faces when open
    pad_half_height: float = 0.009  # pads span z in [-h, +h] around the tcp
    pad_half_width: float = 0.009  # along x
    finger_thickness: float = 0.02  # along y, outside the pad faces
    finger_half_width: float = 0.0115
    finger_length: float = 0.045  # from the finger base (palm) to the tcp
    tip_beyond_tcp: float = 0.0115  # the fingertip extends past the tcp along +z
    palm_half_x: float = 0.035
    palm_half_y: float = 0.105
    palm_depth: float = 0.11  # behind the finger bases


@dataclass(frozen=True)
class GraspConfig:
    elevations_deg: tuple[float, ...] = (-90.0, -65.0, -40.0, -15.0, 0.0)  # approach elevation (down = -90)
    azimuths: int = 12  # approach azimuths per elevation
    rolls: int = 8  # rotations about the approach over 180 deg
    x_step: float = 0.012  # lateral spacing of grasp centres along the finger width axis (over the object)
    max_x_positions: int = 15  # at most this many lateral positions per orientation
    depths: tuple[float, ...] = (0.008, 0.016, 0.024, 0.034)  # tcp past the first surface point
    # on a low column (less than low_extent along the approach: a 2 cm ring lying on the table) the tcp also
    # goes only shallow_depth past the top, so the fingertips (1.15 cm past the tcp) stay off the table
    shallow_depth: float = 0.004
    low_extent: float = 0.03
    clearance: float = 0.006  # free space required on each side of the object when open
    min_width: float = 0.004  # thinner is not a grasp (noise)
    min_contact_points: int = 6  # object points between the pads
    friction_cone_deg: float = 40.0  # normals at the contacts within this angle of the closing axis
    pregrasp_distance: float = 0.1  # straight approach length checked for collisions
    collision_margin: float = 0.003
    voxel: float = 0.004  # downsampling of the clouds
    scene_radius: float = 0.3  # scene points this close to the object are checked for collisions
    max_grasps: int = 200
    min_quality: float = 0.15  # weaker candidates are dropped
    min_antipodal: float = 0.3  # contacts this far from antipodal (edge and corner pinches) are dropped
    # a contact side is a *seen edge* when none of its normals is inside the friction cone, most of them face the
    # palm (the pad meets the face the hand comes from: the top of a mug at its rim) and the space just beyond it
    # along the closing axis is seen to be free: the pad holds an edge (a line or point contact), which resists
    # no torque about the grasp axis. Such grasps are dropped when the trajectory tilts the object (the run
    # sets reject_seen_edges from edge_tilt_deg); a side whose far face is hidden from the camera is no evidence
    reject_seen_edges: bool = True
    edge_tilt_deg: float = 30.0  # the run applies the seen-edge rule only to trajectories tilting the object this much
    edge_palm_facing: float = 0.6  # mean normal component towards the palm above this: the side faces the palm
    edge_probe: float = 0.003  # metres beyond the side's outermost contact point where free space is probed
    edge_hidden_margin: float = 0.005  # a probe this far behind the observed surface counts as hidden (unknown)
    rank_quality_weight: float = 0.05  # metres of hand distance one unit of quality is worth
    # metres of hand distance one metre of closing-line offset from the object's estimated mass centre costs (when
    # the ranking is given a centre: the run gives it where the trajectory lifts the object, so the grasp carries
    # its weight): a closing line far off the centre holds it with a torque about the grasp axis and pinches its
    # edge or corner, which turns and shifts the object as the fingers close (plug_charger, docs/robot.md)
    rank_centre_weight: float = 1.0
    part_gap: float = 0.012  # a gap this wide along the closing axis separates two graspable parts
    pad_straddle: float = 0.3  # contact points needed on both sides of the pad centre, this share of its half width
    # grasps on one part of a column: "fallback" (only when the object offers no grasp across a whole column,
    # e.g. a ring wider than the stroke), "always" or "never"
    split_parts: str = "fallback"
    preshape_clearance: float = 0.012  # per side: when the wide-open fingers collide, open to width + 2x this


@dataclass(frozen=True)
class Grasp:
    """One grasp: ``T_frame_tcp`` (4, 4) in the frame of the input clouds, fingers' ``width`` (m),
    ``quality`` in [0, 1], ``depth`` of the tcp past the first surface point (m), the ``opening`` of the
    hand on the approach (m; less than the stroke where the open fingers would hit a neighbouring part)."""

    T_frame_tcp: np.ndarray
    width: float
    quality: float
    depth: float
    opening: float = 0.08  # metres between the pads on the approach (pre-shaped below the full stroke)
    sides: tuple[float, float] = (1.0, 1.0)  # antipodality of the two contact patches (-y, +y side), each in [0, 1]

    @property
    def position(self) -> np.ndarray:
        return self.T_frame_tcp[:3, 3]

    @property
    def approach(self) -> np.ndarray:
        return self.T_frame_tcp[:3, 2]


def _finger_samples(T: np.ndarray, g: GripperGeometry, cfg: GraspConfig, opening: float | None = None) -> np.ndarray:
    """Points (N, 3) filling both open fingers over the straight approach, in the frame of ``T``."""
    half = (g.max_opening if opening is None else opening) / 2
    xs = np.linspace(-g.finger_half_width, g.finger_half_width, 3)
    ys = half + np.array([0.25, 0.75]) * g.finger_thickness
    zs = np.linspace(-g.finger_length, g.tip_beyond_tcp, 6)
    zs = np.concatenate([zs, -g.finger_length - np.linspace(0.01, cfg.pregrasp_distance, 4)])
    X, Y, Z = np.meshgrid(xs, np.concatenate([ys, -ys]), zs, indexing="ij")
    local = np.stack([X.ravel(), Y.ravel(), Z.ravel()], axis=1)
    return local @ T[:3, :3].T + T[:3, 3]


def _approach_frames(cfg: GraspConfig) -> list[np.ndarray]:
    Rs = []
    for el in cfg.elevations_deg:
        e = np.deg2rad(el)
        n_az = 1 if abs(el + 90.0) < 1e-6 else cfg.azimuths
        for i in range(n_az):
            az = 2 * np.pi * i / n_az
            a = np.array([np.cos(e) * np.cos(az), np.cos(e) * np.sin(az), np.sin(e)])
            a /= np.linalg.norm(a)
            u = np.cross(a, [0.0, 0.0, 1.0]) if abs(a[2]) < 0.99 else np.array([1.0, 0.0, 0.0])
            u -= a * (u @ a)
            u /= np.linalg.norm(u)
            v = np.cross(a, u)
            for j in range(cfg.rolls):
                psi = np.pi * j / cfg.rolls
                y = np.cos(psi) * u + np.sin(psi) * v
                x = np.cross(y, a)
                Rs.append(np.stack([x, y, a], axis=1))
    return Rs


def sample_antipodal_grasps(
    object_points: np.ndarray,
    scene_points: np.ndarray,
    *,
    viewpoint: np.ndarray,
    config: GraspConfig | None = None,
    gripper: GripperGeometry | None = None,
    object_normals: np.ndarray | None = None,
    free_space: FreeSpace | None = None,
    reach_origin: np.ndarray | None = None,
) -> list[Grasp]:
    """Antipodal grasps on a single-view object cloud, free of collisions with the scene cloud.

    Args:
        object_points: (N, 3) float64 metres, points of the object to grasp (inside its mask), +z up.
        scene_points: (M, 3) float64, every observed point (table, other objects, the object itself).
        viewpoint: (3,) camera centre in the same frame (orients the normals).
        free_space: the depth image's view of free space; fingers must not enter space hidden behind
            observed surfaces (a single view does not show the back of the object).
        reach_origin: (3,) the arm's base; approaches from the far side of the object (pointing back at
            the arm) are skipped as unreachable.
    Returns:
        grasps sorted by quality, best first (possibly empty; :func:`rank_grasps` raises on empty).
    """
    cfg = config or GraspConfig()
    if cfg.split_parts == "fallback":
        kw = dict(
            viewpoint=viewpoint,
            gripper=gripper,
            object_normals=object_normals,
            free_space=free_space,
            reach_origin=reach_origin,
        )
        whole = sample_antipodal_grasps(object_points, scene_points, config=replace(cfg, split_parts="never"), **kw)  # type: ignore[arg-type]
        if whole:
            return whole
        return sample_antipodal_grasps(object_points, scene_points, config=replace(cfg, split_parts="always"), **kw)  # type: ignore[arg-type]
    g = gripper or GripperGeometry()
    obj = voxel_downsample(object_points, cfg.voxel * 0.75)
    if len(obj) < cfg.min_contact_points:
        raise NoReachableGrasp(
            f"the object cloud has {len(obj)} valid points; at least {cfg.min_contact_points} needed"
        )
    normals = estimate_normals(obj, viewpoint) if object_normals is None else np.asarray(object_normals)
    centroid = obj.mean(axis=0)
    scene = np.asarray(scene_points, dtype=np.float64).reshape(-1, 3)
    scene = scene[np.linalg.norm(scene - centroid, axis=1) < cfg.scene_radius]
    scene = voxel_downsample(scene, cfg.voxel)
    cos_cone = np.cos(np.deg2rad(cfg.friction_cone_deg))
    out: list[Grasp] = []
    base_dir = None if reach_origin is None else np.asarray(centroid - reach_origin, dtype=np.float64)
    if base_dir is not None:
        base_dir[2] = 0.0
        n_bd = float(np.linalg.norm(base_dir))
        base_dir = base_dir / n_bd if n_bd > 1e-6 else None
    m = cfg.collision_margin
    for R in _approach_frames(cfg):
        a = R[:, 2]
        if base_dir is not None and a[2] > -0.95 and float(a @ base_dir) < -0.3:
            continue  # the hand would have to come from behind the object, away from the arm
        Po = (obj - centroid) @ R  # object in the rotated frame (x width, y closing, z approach)
        Ps = (scene - centroid) @ R
        No = normals @ R
        # points sorted along x: each lateral position works on a thin slice (fast)
        oo = np.argsort(Po[:, 0])
        Po, No = Po[oo], No[oo]
        so = np.argsort(Ps[:, 0])
        Ps = Ps[so]
        pox, psx = Po[:, 0], Ps[:, 0]
        # lateral grasp positions across the object (a drawer front is wider than its handle)
        x_lo, x_hi = np.percentile(pox, [1, 99])
        n_x = int(min(cfg.max_x_positions, max(1, np.floor((x_hi - x_lo) / cfg.x_step) + 1)))
        xs = np.linspace(x_lo, x_hi, n_x) if n_x > 1 else np.array([0.5 * (x_lo + x_hi)])
        for cx in np.unique(np.concatenate([xs, [0.0]])):
            i0, i1 = np.searchsorted(pox, [cx - g.pad_half_width, cx + g.pad_half_width])
            if i1 - i0 < cfg.min_contact_points:
                continue
            C = Po[i0:i1]  # the column between the pads
            NC = No[i0:i1]
            j0, j1 = np.searchsorted(psx, [cx - g.palm_half_x - m, cx + g.palm_half_x + m])
            S = Ps[j0:j1] - np.array([cx, 0.0, 0.0])  # scene slab the hand sweeps, x centred
            z_first = float(C[:, 2].min())
            z_last = float(C[:, 2].max())
            depths = cfg.depths if z_last - z_first >= cfg.low_extent else (cfg.shallow_depth, *cfg.depths)
            for depth in depths:
                if depth > (z_last - z_first) + g.pad_half_height:
                    continue
                tz = z_first + depth
                pad = np.abs(C[:, 2] - tz) < g.pad_half_height
                if pad.sum() < cfg.min_contact_points:
                    continue
                # the whole column between the pads first; when that is no grasp (too wide, the open fingers
                # hit), each part separated by a gap along the closing axis (a ring's two sides)
                all_pad = np.ones(int(pad.sum()), dtype=bool)
                grasp = _grasp_on_part(C, NC, pad, all_pad, S, tz, depth, cx, R, centroid, g, cfg, cos_cone, free_space)
                if grasp is not None:
                    out.append(grasp)
                    continue
                ypad_all = C[pad, 1]
                ys_sorted = np.sort(ypad_all)
                cuts = np.nonzero(np.diff(ys_sorted) > cfg.part_gap)[0]
                if len(cuts) == 0 or cfg.split_parts == "never":
                    continue
                for part in np.split(ys_sorted, cuts + 1):
                    if len(part) < cfg.min_contact_points:
                        continue
                    sel = (ypad_all >= part[0]) & (ypad_all <= part[-1])
                    grasp = _grasp_on_part(C, NC, pad, sel, S, tz, depth, cx, R, centroid, g, cfg, cos_cone, free_space)
                    if grasp is not None:
                        out.append(grasp)
    out.sort(key=lambda gr: -gr.quality)
    return out[: cfg.max_grasps]


def _grasp_on_part(
    C: np.ndarray,
    NC: np.ndarray,
    pad: np.ndarray,
    sel: np.ndarray,
    S: np.ndarray,
    tz: float,
    depth: float,
    cx: float,
    R: np.ndarray,
    centroid: np.ndarray,
    g: GripperGeometry,
    cfg: GraspConfig,
    cos_cone: float,
    free_space: FreeSpace | None,
) -> Grasp | None:
    """The grasp centred on one part of the pad column (``sel`` of the pad points), or None: width, antipodality,
    finger and palm collisions along the approach (pre-shaping the opening when the open fingers hit), quality,
    free space. Frame: the rotated frame of ``R`` around ``centroid`` (x width, y closing, z approach)."""
    half_open = g.max_opening / 2
    m = cfg.collision_margin
    ypad = C[pad, 1][sel]
    cy = 0.5 * (ypad.max() + ypad.min())
    swept = (C[:, 2] > tz - g.finger_length) & (C[:, 2] < tz + g.tip_beyond_tcp)
    # the part between the open fingers must fit; object points beyond the fingers are
    # obstacles like any other (the scene cloud holds them: the finger check rejects)
    swept &= np.abs(C[:, 1] - cy) < half_open
    if not swept.any():
        return None
    ys = C[swept, 1] - cy
    width = float(ys.max() - ys.min())
    pad_width = float(ypad.max() - ypad.min())
    if width < cfg.min_width or width > g.max_opening - 2 * cfg.clearance:
        return None
    if pad_width < 0.7 * width:  # the widest part must be between the pads, not above them
        return None
    # the contact must straddle the pads' centre line: a column at the object's edge holds the pads' rim only
    xpad = C[pad, 0][sel]
    q = cfg.pad_straddle * g.pad_half_width
    if not ((xpad < cx - q).any() and (xpad > cx + q).any()):
        return None
    # antipodality: normals at the two contact patches along -/+ closing axis;
    # 1 for normals along the closing axis, 0 at the friction cone's border and beyond
    npad = NC[pad][sel]
    left = ypad < ypad.min() + 0.004
    right = ypad > ypad.max() - 0.004
    al = float(np.mean(np.clip((-npad[left, 1] - cos_cone) / (1 - cos_cone), 0, 1))) if left.any() else 0.0
    ar = float(np.mean(np.clip((npad[right, 1] - cos_cone) / (1 - cos_cone), 0, 1))) if right.any() else 0.0
    antipodal = max(al, ar) * 0.6 + min(al, ar) * 0.4
    if antipodal < cfg.min_antipodal:
        return None
    if free_space is not None and cfg.reject_seen_edges:
        for score, side, sign in ((al, left, -1.0), (ar, right, 1.0)):
            if score == 0.0 and _seen_edge(npad[side], sign, ypad, cx, tz, R, centroid, g, cfg, free_space):
                return None
    # collisions of the open fingers and the palm along the approach corridor
    qy = np.abs(S[:, 1] - cy)
    qz = S[:, 2] - tz
    zlo = -g.finger_length - cfg.pregrasp_distance

    def hits(half: float) -> bool:
        return bool(
            (
                (np.abs(S[:, 0]) < g.finger_half_width + m)
                & (qz > zlo)
                & (qz < g.tip_beyond_tcp + m)
                & (qy > half - m)
                & (qy < half + g.finger_thickness + m)
            ).any()
        )

    opening = g.max_opening
    if hits(half_open):
        # pre-shape: open only as far as the part needs (a ring's side, a handle next to a body)
        opening = min(g.max_opening, width + 2 * cfg.preshape_clearance)
        if opening >= g.max_opening or hits(opening / 2):
            return None
    palm = (
        (qy < g.palm_half_y + m)
        & (qz < -g.finger_length + m)
        & (qz > -g.finger_length - g.palm_depth - cfg.pregrasp_distance)
    )
    if palm.any():
        return None
    # quality: antipodal contacts, a vertical approach, the grasp axis near the centroid
    offset = float(np.hypot(cx, cy))
    verticality = float(-R[2, 2])  # 1 for straight down
    quality = (
        0.35 * antipodal
        + 0.35 * max(verticality, 0.0) ** 2
        + 0.2 * np.exp(-offset / 0.02)
        + 0.1 * min(depth / 0.024, 1.0)
    )
    if quality < cfg.min_quality:
        return None
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = centroid + R @ np.array([cx, cy, tz])
    if free_space is not None and free_space.hidden_fraction(_finger_samples(T, g, cfg, opening)) > 0.0:
        return None
    return Grasp(T, width, float(quality), float(depth), float(opening), (al, ar))


def _seen_edge(
    n_side: np.ndarray,
    sign: float,
    ypad: np.ndarray,
    cx: float,
    tz: float,
    R: np.ndarray,
    centroid: np.ndarray,
    g: GripperGeometry,
    cfg: GraspConfig,
    free_space: FreeSpace,
) -> bool:
    """True when one contact side (normals ``n_side`` (K, 3) in the rotated frame, on the ``sign`` side of the
    closing axis) is an edge seen as such: its normals face the palm (-z of the rotated frame) and a 3 x 3 grid of
    probes ``edge_probe`` beyond its outermost point, over the pad's area, is all in observed free space."""
    if len(n_side) == 0 or float(np.mean(-n_side[:, 2])) < cfg.edge_palm_facing:
        return False
    y = (ypad.max() if sign > 0 else ypad.min()) + sign * cfg.edge_probe
    xs = cx + np.array([-0.5, 0.0, 0.5]) * g.pad_half_width
    zs = tz + np.array([-0.5, 0.0, 0.5]) * g.pad_half_height
    X, Z = np.meshgrid(xs, zs, indexing="ij")
    local = np.stack([X.ravel(), np.full(X.size, y), Z.ravel()], axis=1)
    probes = centroid + local @ R.T
    return not bool(free_space.hidden(probes, margin=cfg.edge_hidden_margin).any())


def closing_line_offset(grasp: Grasp, centre: np.ndarray) -> float:
    """Metres between the point ``centre`` (3,) and the grasp's closing line (through the tcp along the tool's +y)."""
    y = grasp.T_frame_tcp[:3, 1]
    d = np.asarray(centre, dtype=np.float64) - grasp.position
    return float(np.linalg.norm(d - (d @ y) * y))


def rank_grasps(
    grasps: list[Grasp],
    *,
    hand_position: np.ndarray | None,
    config: GraspConfig | None = None,
    centre: np.ndarray | None = None,
) -> list[Grasp]:
    """Order grasps by distance to the warped hand position (paper: the affordance step), ties by quality.

    The key is ``|p_grasp - p_hand| + w (1 - quality)`` with ``w = rank_quality_weight`` metres; without a
    hand position the order is by quality. ``centre`` (3,): the object's estimated mass centre
    (:func:`mass_centre_estimate`); the key then adds ``rank_centre_weight`` times the closing line's offset from it
    (:func:`closing_line_offset`). Raises :class:`NoReachableGrasp` when ``grasps`` is empty.
    """
    cfg = config or GraspConfig()
    if not grasps:
        raise NoReachableGrasp(
            "no collision-free antipodal grasp on the object: the object may be wider than the 8 cm stroke, "
            "too thin, or surrounded by obstacles"
        )

    def centre_cost(g: Grasp) -> float:
        return 0.0 if centre is None else cfg.rank_centre_weight * closing_line_offset(g, centre)

    if hand_position is None:
        if centre is None:
            return sorted(grasps, key=lambda g: -g.quality)
        return sorted(grasps, key=lambda g: cfg.rank_quality_weight * (1 - g.quality) + centre_cost(g))
    h = np.asarray(hand_position, dtype=np.float64)
    w = cfg.rank_quality_weight
    return sorted(grasps, key=lambda g: float(np.linalg.norm(g.position - h)) + w * (1 - g.quality) + centre_cost(g))


class ContactGraspNet:
    """Adapter for Contact-GraspNet (Sundermeyer et al. 2021), the paper's grasp network.

    Weights are never downloaded: pass ``weights`` or set ``DITTO_CGN_WEIGHTS`` to a local checkpoint of
    the PyTorch port (module ``contact_graspnet_pytorch``). Without them, :class:`MissingWeights`.
    """

    ENV = "DITTO_CGN_WEIGHTS"

    def __init__(self, weights: str | Path | None = None) -> None:
        hint = f"set {self.ENV}=/path/to/checkpoint or use the default 'antipodal' sampler"
        p = resolve_weight_file(weights, env=self.ENV, what="Contact-GraspNet", hint=hint)
        try:
            import contact_graspnet_pytorch  # type: ignore[import-not-found]
        except ImportError as exc:
            raise MissingWeights(
                f"weights {p} are configured but the package contact_graspnet_pytorch is not installed"
            ) from exc
        self.weights = p
        self._module = contact_graspnet_pytorch

    def predict(self, object_points: np.ndarray, scene_points: np.ndarray) -> list[Grasp]:  # pragma: no cover
        raise MissingWeights(f"Contact-GraspNet inference with {self.weights} is not wired in this build")


def make_sampler_config(**overrides: object) -> GraspConfig:
    """A :class:`GraspConfig` with overrides; unknown names raise :class:`InvalidConfig`."""
    valid = set(GraspConfig.__dataclass_fields__)
    bad = sorted(set(overrides) - valid)
    if bad:
        raise InvalidConfig(f"unknown grasp options {bad}; valid options are {sorted(valid)}")
    return replace(GraspConfig(), **overrides)  # type: ignore[arg-type]
