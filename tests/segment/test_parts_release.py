"""Articulated parts (static carcass vs moving part), release timing cues, hidden-object masks."""

from __future__ import annotations

import cv2
import numpy as np

from ditto_core.camera import Intrinsics, lift_pixels
from ditto_core.segment.articulated import StaticInside, fill_nearest, part_labels, part_votes, refine_motion
from ditto_core.segment.config import SegmentConfig
from ditto_core.segment.propagate import PropagateConfig, render_points, split_static
from ditto_core.segment.timing import estimate_time_steps
from ditto_core.segment.track import Track, drop_hand_steps, hidden_mask

from .synth import carry_profile

K = Intrinsics(200.0, 200.0, 79.5, 59.5, 160, 120)


def _translation(t) -> np.ndarray:
    T = np.eye(4)
    T[:3, 3] = t
    return T


def _rot_y(a: float) -> np.ndarray:
    T = np.eye(4)
    c, s = np.cos(a), np.sin(a)
    T[:3, :3] = [[c, 0, s], [0, 1, 0], [-s, 0, c]]
    return T


def test_split_static_follows_the_moving_part() -> None:
    rng = np.random.default_rng(0)
    cfg = PropagateConfig()
    A = rng.uniform(-0.2, 0.2, size=(600, 3)) + [0, 0, 0.8]
    M = _rot_y(0.05) @ _translation([0.0, 0.0, -0.02])  # the door swings / the drawer is pulled
    B = A.copy()
    B[:250] = A[:250] @ M[:3, :3].T + M[:3, 3]  # the moving part; the rest (the carcass) stays
    B += rng.normal(scale=0.001, size=B.shape)
    step = split_static(A, B, cfg, rng)
    assert step is not None and step.ok and step.inliers >= 200
    assert np.allclose(step.T, M, atol=5e-3)
    # one rigid object (everything moves) or everything static: no split
    assert split_static(A, A @ M[:3, :3].T + M[:3, 3], cfg, rng) is None
    assert split_static(A, A + rng.normal(scale=0.001, size=A.shape), cfg, rng) is None
    # a small moving fringe (a few hand pixels) does not split a static object
    C = A.copy()
    C[:40] += [0.05, 0, 0]
    assert split_static(A, C, cfg, rng) is None


def test_split_static_follows_a_minority_part_that_keeps_its_velocity() -> None:
    """A door turning edge-on: 40 of 600 correspondences are the door's strip, the rest the carcass's inside."""
    rng = np.random.default_rng(1)
    cfg = PropagateConfig()
    A = rng.uniform(-0.2, 0.2, size=(600, 3)) + [0, 0, 0.8]
    hinge = np.eye(4)
    hinge[:3, 3] = [-0.2, 0.0, 0.8]
    M = hinge @ _rot_y(0.06) @ np.linalg.inv(hinge)  # 3.4 deg about a vertical hinge
    A[:40] = [-0.2, 0, 0.8] + np.stack([rng.uniform(0.3, 0.4, 40), rng.uniform(-0.2, 0.2, 40), np.zeros(40)], axis=1)
    B = A.copy()
    B[:40] = A[:40] @ M[:3, :3].T + M[:3, 3]
    B += rng.normal(scale=0.001, size=B.shape)
    # the moving part is under two_motion_fraction: without the prior the static carcass wins
    assert split_static(A, B, cfg, rng) is None
    prior = hinge @ _rot_y(0.065) @ np.linalg.inv(hinge)  # the previous step: a little faster
    step = split_static(A, B, cfg, rng, prior=prior)
    assert step is not None and step.ok and step.inliers >= 35
    moved = A[:40] @ step.T[:3, :3].T + step.T[:3, 3]
    assert np.max(np.linalg.norm(moved - B[:40], axis=1)) < 0.006
    # a minority moving some other way (a hand fringe, a part that stopped while something else moves) is no door
    C = A.copy()
    C[:40] += [0.0, 0.03, 0.0]
    assert split_static(A, C, cfg, rng, prior=prior) is None
    # no static part at all: one rigid object, the prior is not used
    D = A @ M[:3, :3].T + M[:3, 3]
    assert split_static(A, D, cfg, rng, prior=prior) is None


def _flush_drawer_wall() -> tuple[np.ndarray, np.ndarray]:
    """A wall at 1 m seen head-on, every pixel lifted: (H*W, 3) points and the (H*W,) drawer-front mask
    (pixels 50 < u < 110, 40 < v < 80, flush with the wall at frame 0)."""
    us, vs = np.meshgrid(np.arange(K.width), np.arange(K.height))
    uv = np.stack([us.ravel(), vs.ravel()], axis=1).astype(np.float64)
    drawer = (us > 50) & (us < 110) & (vs > 40) & (vs < 80)
    return lift_pixels(uv, np.full(uv.shape[0], 1.0), K), drawer.ravel()


def test_part_votes_separate_carcass_and_drawer() -> None:
    # frame 0: a wall at 1.0 m (the carcass) with a drawer front flush in its middle; later the drawer
    # is pulled 10 cm towards the camera. Depth maps are rendered from the points (z-buffer).
    h, w = K.height, K.width
    P, is_drawer = _flush_drawer_wall()
    depths, hands, motions = [], [], []
    for pull in (0.06, 0.08, 0.1):
        M = _translation([0.0, 0.0, -pull])
        Q = P.copy()
        Q[is_drawer] = P[is_drawer] @ M[:3, :3].T + M[:3, 3]
        _, zb = render_points(Q, K, close=3)
        zb[~np.isfinite(zb)] = np.nan
        depths.append(zb)
        hand = np.zeros((h, w), bool)
        hand[60:80, 70:90] = True  # the hand on the handle covers part of the drawer
        hands.append(hand)
        motions.append(M)
    s, m = part_votes(P, motions, depths, hands, K, tolerance=0.01)
    static = (s > m) & (s > 0)
    moving = m > s
    # the carcass votes static (except where the pulled drawer hides it), the drawer votes moving
    assert moving[is_drawer].mean() > 0.85 and not moving[~is_drawer].any()
    assert static[~is_drawer].mean() > 0.6 and not static[is_drawer].any()


def test_part_votes_with_colours_keep_the_flush_carcass_rim_static() -> None:
    # a white carcass wall at 1 m with a brown drawer front flush in it, pulled 10 cm towards the camera:
    # moved with the drawer, the wall's rim next to the front lands on the moved front's plane (depth agrees,
    # a "moving" vote); its colour does not agree there
    h, w = K.height, K.width
    P, is_drawer = _flush_drawer_wall()
    white, brown = np.array([230.0, 230.0, 230.0]), np.array([110.0, 60.0, 30.0])
    colors = np.where(is_drawer[:, None], brown, white)
    depths, images, motions = [], [], []
    for pull in (0.06, 0.08, 0.1):
        M = _translation([0.0, 0.3 * pull, -pull])  # the camera looks down at it: the front moves down in the image
        Q = P.copy()
        Q[is_drawer] = P[is_drawer] @ M[:3, :3].T + M[:3, 3]
        _, zb = render_points(Q, K, close=3)
        sil, _ = render_points(Q[is_drawer], K, close=3)
        # around the pulled front its brown box shows (side walls, at about the front's depth)
        box = cv2.dilate(sil.astype(np.uint8), np.ones((9, 9), np.uint8)).astype(bool) & ~sil
        zb[box] = 1.0 - pull
        zb[~np.isfinite(zb)] = np.nan
        depths.append(zb)
        images.append(np.where((sil | box)[..., None], brown, white).astype(np.float32))
        motions.append(M)
    hands = [np.zeros((h, w), bool)] * 3
    s0, m0 = part_votes(P, motions, depths, hands, K, tolerance=0.01)
    rim = ~is_drawer & (m0 > s0)
    assert rim.sum() > 50  # the ambiguity exists with depth alone
    s, m = part_votes(P, motions, depths, hands, K, tolerance=0.01, colors=colors, images=images)
    assert not (~is_drawer & (m > s)).any()  # with colours no carcass point votes "moving" ...
    assert (m > s)[is_drawer].mean() > 0.85  # ... and the drawer still does


def test_refine_motion_removes_the_tracking_lag() -> None:
    # a wall at 1 m with a box-shaped drawer (front + handle ridge) that is pulled 8 cm towards the
    # camera and 2 cm sideways; the tracked motion lags (3 cm short). ICP against the changed depth fixes it.
    rng = np.random.default_rng(3)
    h, w = K.height, K.width
    us, vs = np.meshgrid(np.arange(w), np.arange(h))
    uv = np.stack([us.ravel(), vs.ravel()], axis=1).astype(np.float64)
    drawer = ((us > 40) & (us < 120) & (vs > 30) & (vs < 90)).ravel()
    handle = ((us > 70) & (us < 90) & (vs > 55) & (vs < 62)).ravel()
    z0 = np.where(handle, 0.97, 1.0)
    P = lift_pixels(uv, z0, K)
    M = _translation([0.02, 0.0, -0.08])
    Q = P.copy()
    Q[drawer] = P[drawer] @ M[:3, :3].T + M[:3, 3]
    _, z_t = render_points(Q, K, close=3)
    _, z_0 = render_points(P, K, close=3)
    lagged = _translation([0.005, 0.0, -0.05])
    T, frac = refine_motion(P[drawer], lagged, z_0, z_t, K, 0.01, rng)
    err = np.abs(P[drawer] @ T[:3, :3].T + T[:3, 3] - (P[drawer] @ M[:3, :3].T + M[:3, 3])).max(axis=0)
    assert frac > 0.8 and err[2] < 0.004, (frac, err)
    # nothing changed near the part (it did not move): the initial motion comes back
    T0, f0 = refine_motion(P[drawer], lagged, z_0, z_0, K, 0.01, rng)
    assert f0 == 0.0 and np.allclose(T0, lagged)


def test_release_of_a_dropped_object_and_of_one_hidden_in_the_hand() -> None:
    n, grasp, release = 40, 10, 28
    d, x, rel = carry_profile(n, grasp, release)
    # a ball dropped into a cup: the hand opens at the release and the ball falls (fast) for 3 frames
    xd = x.copy()
    xd[release + 1 : release + 4] += np.cumsum([0.01, 0.02, 0.03])
    xd[release + 4 :] = xd[release + 3]
    reld = rel.copy()
    reld[release + 1 :] = 10.0
    speed = np.abs(np.diff(xd, prepend=0.0))
    est = estimate_time_steps(d, xd, hand_motion=reld, speed=speed)
    assert est.time_steps.t_stop == release
    # the object hidden in a fist: the steps came from the hand's pixels, which then carry it away again
    xh = x.copy()
    xh[release + 1 : release + 4] += 0.03 * np.arange(1, 4)  # ... until the track loses it
    xh[release + 4 :] = xh[release + 3]
    carried = np.zeros(n, bool)
    carried[grasp + 2 :] = True
    speed_h = np.abs(np.diff(xh, prepend=0.0))
    est_h = estimate_time_steps(d, xh, hand_motion=rel, speed=speed_h, carried=carried)
    assert est_h.time_steps.t_stop == release
    # without the carried flags the hand-only cue never sees the release
    assert estimate_time_steps(d, xh, hand_motion=rel, speed=speed_h).time_steps.t_stop != release


def _track(n: int) -> Track:
    pts = np.array([[0.0, 0.0, 0.6], [0.01, 0.0, 0.6], [0.0, 0.01, 0.6]])
    return Track(mask0=np.zeros((K.height, K.width), bool), model=pts, sample=pts, poses=[np.eye(4)] * n)


def test_drop_hand_steps_keeps_the_released_object_at_rest() -> None:
    tr = _track(8)
    tr.poses = [_translation([0.01 * t, 0, 0]) for t in range(8)]
    tr.carried = [2, 3, 6, 7]
    assert drop_hand_steps(tr, 5) == [6, 7]
    assert np.allclose(tr.poses[5], tr.poses[6]) and np.allclose(tr.poses[7], tr.poses[5])
    assert np.allclose(tr.poses[3][:3, 3], [0.03, 0, 0])  # before the release nothing changes
    assert drop_hand_steps(tr, 7) == []


def test_hidden_mask_moves_the_last_visible_pixels_behind_the_hand() -> None:
    cfg = SegmentConfig()
    tr = _track(3)
    tr.poses = [np.eye(4), np.eye(4), _translation([0.03, 0.0, 0.0])]
    us, vs = np.meshgrid(np.arange(60, 80), np.arange(50, 70))
    good = lift_pixels(np.stack([us.ravel(), vs.ravel()], 1).astype(np.float64), np.full(us.size, 0.6), K)
    hand = np.zeros((K.height, K.width), bool)
    hand[45:75, 65:95] = True  # the fist, where the object moved to (3 cm = 10 px to the right)
    m = hidden_mask(tr, 1, good, 2, hand, K, cfg)
    assert m is not None
    ys, xs = np.nonzero(m)
    assert abs(xs.mean() - 79.5) < 1.5 and abs(ys.mean() - 59.5) < 1.5
    # not behind the hand: no invented mask
    assert hidden_mask(tr, 1, good, 2, np.zeros_like(hand), K, cfg) is None
    # ... unless the frame lies between grasp and release (the object is in the hand by definition)
    assert hidden_mask(tr, 1, good, 2, np.zeros_like(hand), K, cfg, held=True) is not None
    # where the measured surface lies behind the moved object (the table at 0.9 m), it cannot be there
    depth = np.full((K.height, K.width), 0.58, np.float32)  # the fist in front of it ...
    depth[:, 80:] = 0.9  # ... except the right half: background
    m_d = hidden_mask(tr, 1, good, 2, hand, K, cfg, held=True, depth=depth)
    assert m_d is not None and m_d.any() and not m_d[:, 80:].any() and m_d[:, 70:80].any()


def test_a_surface_the_drawer_slides_along_stays_with_the_carcass() -> None:
    # seen from above at 45 deg: the carcass top (plane through c spanned by x and the pull direction d,
    # 40 cm deep) and the drawer front below its rim (normal d, facing the camera); the drawer is pulled
    # 8 cm along d. Moved with the drawer, a point of the top still lies on the top: both hypotheses agree
    # (a tie), which is no evidence of motion, so the top is static; the front is moving.
    rng = np.random.default_rng(1)
    c = np.array([0.0, 0.0, 1.0])
    x, d = np.array([1.0, 0.0, 0.0]), np.array([0.0, 0.5, -0.5]) * np.sqrt(2)
    n = np.cross(x, d)
    s_top, r_top = rng.uniform(0.0, 0.4, 40000), rng.uniform(-0.2, 0.2, 40000)
    top = c - s_top[:, None] * d + r_top[:, None] * x
    front = c + rng.uniform(-0.2, 0.2, (20000, 1)) * x + rng.uniform(0.0, 0.2, (20000, 1)) * n
    M = _translation(0.08 * d)
    _, zb = render_points(np.vstack([top, front + M[:3, 3]]), K, close=3)
    zb[~np.isfinite(zb)] = np.nan
    P = np.vstack([top, front])
    s, m = part_votes(P, [M], [zb], [np.zeros(zb.shape, bool)], K, tolerance=0.01)
    static, moving = part_labels(s, m)
    is_top = np.arange(P.shape[0]) < top.shape[0]
    deep = np.zeros(P.shape[0], bool)
    deep[: top.shape[0]] = (s_top > 0.12) & (np.abs(r_top) < 0.15)  # away from the rim and the sides
    assert static[deep].mean() > 0.9 and moving[deep].mean() < 0.05
    assert moving[~is_top].mean() > 0.9
    # a point with no vote (hidden in every frame) is neither
    st, mv = part_labels(np.array([0, 2, 1]), np.array([0, 1, 3]))
    assert st.tolist() == [False, True, False] and mv.tolist() == [False, False, True]


def test_pixels_hidden_in_every_test_frame_join_the_nearer_part() -> None:
    region = np.zeros((40, 60), bool)
    region[5:35, 5:55] = True
    a = np.zeros_like(region)
    a[5:35, 5:15] = True  # the labelled drawer pixels (left)
    b = np.zeros_like(region)
    b[5:35, 45:55] = True  # the labelled carcass pixels (right); columns 15..44 were hidden by the arm
    fa, fb = fill_nearest(region, a, b)
    assert not (fa & fb).any() and ((fa | fb) == region).all()
    assert fa[5:35, 15:29].all() and fb[5:35, 31:45].all()
    assert (fa & a).sum() == a.sum() and (fb & b).sum() == b.sum()
    # nothing labelled on one side: nothing is invented
    fa2, fb2 = fill_nearest(region, a, np.zeros_like(region))
    assert (fa2 == a).all() and not fb2.any()


def test_unvoted_pixels_join_the_part_of_their_colour() -> None:
    from ditto_core.segment.articulated import fill_by_color

    rgb = np.zeros((40, 60, 3), np.uint8)
    rgb[:] = (230, 230, 230)  # the white carcass ...
    rgb[10:30, 10:50] = (110, 60, 30)  # ... around a brown drawer front
    region = np.zeros((40, 60), bool)
    region[5:35, 5:55] = True  # the frame-0 segment: front + carcass rails
    moving = np.zeros_like(region)
    moving[12:28, 12:48] = True  # the voted front, its 2 px rim unvoted
    static = np.zeros_like(region)
    static[5:8, 5:55] = True  # the voted top rail; the side and bottom rails next to the front unvoted
    a, b = fill_by_color(rgb, region, moving, static)
    assert a[10:30, 10:50].all() and not (a & ~moving)[:10].any()  # the front's rim joins the front ...
    assert b[30:35, 5:55].all() and b[10:30, 5:10].all()  # ... the rails (nearer the front) the carcass
    assert not (a & b).any()
    # the nearest-part rule alone would give the rails next to the front to the front
    from ditto_core.segment.articulated import fill_nearest

    a2, _ = fill_nearest(region, moving, static)
    assert a2[30:35, 20:40].any()
    # a ratio of 0 assigns nothing
    a4, b4 = fill_by_color(rgb, region, moving, static, ratio=0)
    assert (a4 == moving).all() and (b4 == static).all()


def test_static_inside_needs_two_frames_and_the_same_surface() -> None:
    inside = StaticInside((2, 3))
    depth = np.full((2, 3), 1.0, np.float32)  # the carcass's inside wall at 1 m
    first = np.array([[True, True, False], [False, False, False]])
    inside.add(first, depth)
    assert not inside.still(depth, 0.01).any()  # one frame's verdict is no evidence (a drawer's floor)
    inside.add(np.array([[True, False, False], [False, False, False]]), depth)
    assert inside.still(depth, 0.01).tolist() == [[True, False, False], [False, False, False]]
    assert inside.seen.tolist() == first.tolist()
    moved_over = depth.copy()
    moved_over[0, 0] = 0.9  # a part moved in front of that pixel later: it shows the part, not the wall
    assert not inside.still(moved_over, 0.01).any()
    assert inside.still(depth + 0.02, 0.01)[0, 0]  # within 1 cm + 2 cm/m^2 at 1 m
