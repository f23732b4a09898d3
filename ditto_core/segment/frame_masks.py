"""Step 6 of :func:`~ditto_core.segment.pipeline.segment_recording`: the object, secondary and hand masks of
one frame, from the tracked models, the frame's depth and the colour models.

Per frame (:class:`FrameMasker`):

1. The rendered tracked object (plus an articulated part's revealed back side, :mod:`.revealed`), re-fitted to
   the depth image (:func:`~ditto_core.segment.track.object_mask`) outside the hand and the other segments,
   and never where the frame shows the surface frame 0 showed there instead of the object (static scenery).
2. The hand/object boundary by colour and depth (:meth:`FrameMasker._hand_boundary`): hand-coloured object
   pixels are vetoed, object-coloured hand pixels on the rendered surface reclaimed, fingers in front of the
   object stay hand, and the object grows into the hand mask where it is depth-continuous.
3. Object-coloured pixels next to the mask that the re-fit left out (:meth:`FrameMasker._reclaim_free`),
   a part's revealed inside, and a lost object re-acquired after the release.
4. Edges, dropouts and pinholes filled; an object hidden in the hand carries its last visible mask
   (:func:`~ditto_core.segment.track.hidden_mask`).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import cv2
import numpy as np

from ditto_core.camera import Intrinsics, lift_depth, valid_depth
from ditto_core.recording import Recording, TimeSteps
from ditto_core.segment.articulated import StaticInside, static_while_moving
from ditto_core.segment.boundary import fill_dropouts, fingers_in_front, grow_into_hand, hand_band
from ditto_core.segment.config import SegmentConfig
from ditto_core.segment.hands import skin_mask
from ditto_core.segment.propagate import (
    ColorModel,
    color_reclaim,
    color_veto,
    complete_edges,
    depth_squared,
    fill_pinholes,
    grow_mask,
    render_points,
    visible_mask,
)
from ditto_core.segment.revealed import point_normals, reveal_back_side
from ditto_core.segment.tabletop import Plane, plane_heights
from ditto_core.segment.track import (
    Track,
    above_table,
    dilate_mask,
    hidden_mask,
    in_front,
    object_mask,
    on_surface,
    static_mask,
    subsample,
    touching,
)


@dataclass(frozen=True)
class FrameMasks:
    """One frame's masks, each (H, W) bool."""

    object: np.ndarray
    hand: np.ndarray  # the hand in front of the object; it overlaps ``object`` only where that is hidden
    secondary: np.ndarray | None  # None without a secondary object
    hidden: bool  # the object is hidden in the hand: ``object`` is its last visible mask, moved


@dataclass(frozen=True)
class Scene:
    """What every frame's masks are computed from (the tracking pass's results).

    ``recording`` serves the frames the tracking pass cached; ``heights0`` is frame 0's (H, W) height above the
    table plane (m) and ``heights`` the tracking pass's per frame (others are computed); ``hand_mask(t)`` is
    frame ``t``'s (H, W) bool hand mask; ``hand_colors`` / ``background_colors`` the hand's colours and
    frame 0's outside the object and the hand.
    """

    recording: Recording
    plane: Plane
    heights0: np.ndarray
    heights: dict[int, np.ndarray]
    hand_mask: Callable[[int], np.ndarray]
    hand_colors: ColorModel
    background_colors: ColorModel
    time_steps: TimeSteps


class FrameMasker:
    """Object/secondary/hand masks frame by frame, in order (it carries the last visible object mask).

    Args:
        scene: the recording and what the tracking pass found (:class:`Scene`).
        obj: the manipulated object's track.
        secondary: the secondary object's track (None without one).
        carcass: an articulated object's static carcass (None for a rigid object): ``obj`` is its moving part.
        cfg: options.
        rng: the random generator (subsamples the last visible mask's points).
    """

    def __init__(
        self,
        scene: Scene,
        obj: Track,
        secondary: Track | None,
        carcass: Track | None,
        cfg: SegmentConfig,
        rng: np.random.Generator,
    ) -> None:
        self.scene, self.obj, self.sec, self.carcass, self.cfg, self.rng = scene, obj, secondary, carcass, cfg, rng
        self.K: Intrinsics = scene.recording.intrinsics
        # last frame with a visible object: (t, points (N, 3) in the camera frame (m), pixels)
        self.good: tuple[int, np.ndarray, int] | None = None
        # (N, 3) frame-0 normals of an articulated part's model (reveal_back_side)
        self.normals = point_normals(obj.model) if carcass is not None else np.zeros((0, 3))
        self.inside = StaticInside(obj.mask0.shape)  # pixels seen static while the part moved (the carcass's inside)
        # frame 0's object pixels and their dropout ring: elsewhere frame 0 showed other surfaces
        self.near0 = dilate_mask(obj.mask0, cfg.dropout_ring)

    def frame(self, t: int) -> FrameMasks:
        """Frame ``t``'s masks; call for t = 0, 1, ... in order."""
        obj, sec, cfg, K = self.obj, self.sec, self.cfg, self.K
        depth = self.scene.recording.depth(t)
        hm = self.scene.hand_mask(t)
        heights = self.scene.heights0 if t == 0 else self.scene.heights.get(t)
        heights = plane_heights(depth, K, self.scene.plane) if heights is None else heights
        if t == 0:
            om = obj.mask0 & ~hm
            sm = (sec.mask0 & ~om & ~hm) if sec is not None and sec.source != "last-frame" else None
            if sec is not None and sm is None:
                sm = static_mask(sec, depth, hm | om, cfg)
        else:
            om, hm, sm = self._moving_frame(t, depth, hm, heights)
        om = complete_edges(om, depth, hm)
        colors = self.scene.hand_colors
        if obj.colors.total and colors.total:  # the sensor's dropout ring, a few px wide: object-coloured
            rgb_t = self.scene.recording.rgb(t)
            om = fill_dropouts(om, rgb_t, depth, obj.colors, [colors, self.scene.background_colors], exclude=hm)
        om = fill_pinholes(om, cfg.max_pinhole)
        if sm is not None:
            sm = complete_edges(sm & ~om, depth, hm | om)
        hid = None
        if self.good is not None and om.sum() < cfg.hidden_fraction * self.good[2]:
            # between grasp and release the object is in the hand by definition, wherever the hand mask is
            ts = self.scene.time_steps
            held = ts.t_start is not None and ts.t_stop is not None and ts.t_start <= t <= ts.t_stop
            hid = hidden_mask(obj, self.good[0], self.good[1], t, hm, K, cfg, held=held, depth=depth, heights=heights)
        if hid is not None:  # hidden in the hand: the last visible mask moved with the object's tracked motion
            return FrameMasks(object=hid, hand=hm, secondary=sm, hidden=True)  # the hand is in front of it
        if om.sum() >= cfg.hidden_fraction * obj.mask0.sum():
            self.good = (t, subsample(lift_depth(depth, K, om)[0], 5000, self.rng), int(om.sum()))
        return FrameMasks(object=om, hand=hm & ~om, secondary=sm, hidden=False)

    def _moving_frame(
        self, t: int, depth: np.ndarray, hm: np.ndarray, heights: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
        """Frame ``t`` > 0 before the edge fills: (object, hand, secondary) masks."""
        obj, sec, carcass, cfg, K = self.obj, self.sec, self.carcass, self.cfg, self.K
        sec_vis = sec_all = None
        if sec is not None and sec.source != "last-frame":
            sil, zb = render_points(sec.points_at(t), K, cfg.propagate.splat_close)
            sec_all = visible_mask(sil, zb, depth, None, cfg.propagate)  # the hand's pixels on it too
            sec_vis = sec_all & ~hm
        other = sec_vis
        carc = None
        if carcass is not None:
            carc = static_mask(carcass, depth, hm, cfg)
            other = carc if other is None else other | carc
        pts_t = obj.points_at(t)
        sil, zb = render_points(pts_t, K, cfg.propagate.splat_close)
        # an articulated part's other side where its frame-0 surface has turned away (a door past edge-on): on the
        # back-facing model (a thin part) even under the hand mask (the fallback's changed region swallows the
        # revealed face, whose colours the object model never saw), in front of it within a part's thickness
        # elsewhere
        rev_on, rev_front = np.zeros(depth.shape, dtype=bool), np.zeros(depth.shape, dtype=bool)
        if carcass is not None:  # a thin part about a joint; a solid's far side is no face to take
            rev_on, rev_front = reveal_back_side(
                pts_t,
                self.normals @ obj.poses[t][:3, :3].T,
                zb,
                depth,
                K,
                close=cfg.propagate.splat_close,
                on_tolerance=cfg.reclaim_tolerance,
                tolerance=cfg.propagate.depth_tolerance,
                slab=cfg.reveal_slab,
            )
        if other is not None:
            rev_on, rev_front = rev_on & ~other, rev_front & ~other
        rev_front &= ~hm
        if rev_front.any():
            sil, zb = sil | rev_front, np.where(rev_front, depth, zb).astype(np.float32)
        om = object_mask(obj, t, depth, heights, hm, other, K, cfg, rendered=(sil, zb))
        # the depth of the hand-free frame 0 at the same pixel: the same surface (static scenery)
        with np.errstate(invalid="ignore"):
            same = np.abs(depth - self.scene.recording.depth(0)) < cfg.reclaim_tolerance + 0.01 * depth_squared(depth)
        # where frame 0 showed another surface, still there, the object is not: a drifted track's rendered lower
        # faces lie within the depth tolerance of the floor they rest on (the sponge on the tray's floor: sponge_tray
        # held-out demo_4 frames 33-46 +300-700 px of the floor). Removed after the hand boundary, which is decided
        # as before (removed first, 9-50 background px per frame left tennisball's hand mask at the grasp and its
        # T = 11 point error went 0.24 -> 0.35 mm against 0.27 x 1.2 with the GT masks: the extraction's 1-px
        # sensitivity)
        colored = bool(obj.colors.total and self.scene.hand_colors.total)
        if colored:
            rgb_t = self.scene.recording.rgb(t)
            om, hm, near = self._hand_boundary(t, rgb_t, depth, heights, om, hm, sil, zb, rev_on, sec_all, same)
        om &= ~(same & ~self.near0)
        if colored:
            om = self._reclaim_free(t, rgb_t, depth, heights, om, hm, near, other, carc, same)
        sm = None
        if sec is not None:
            if sec.source == "last-frame":
                sm = static_mask(sec, depth, hm | om, cfg)
            else:
                assert sec_vis is not None
                region = above_table(heights, depth, cfg) & ~hm & ~om
                sm = grow_mask(sec_vis & ~om, region, depth, cfg.propagate) & ~om & ~hm
        return om, hm, sm

    def _hand_boundary(
        self,
        t: int,
        rgb_t: np.ndarray,
        depth: np.ndarray,
        heights: np.ndarray,
        om: np.ndarray,
        hm: np.ndarray,
        sil: np.ndarray,
        zb: np.ndarray,
        rev_on: np.ndarray,
        sec_all: np.ndarray | None,
        same: np.ndarray,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The object/hand boundary by colour and depth: (object, hand, near) masks, ``near`` being the
        pixels within ``cfg.reclaim_radius`` of the rendered object or its mask.

        ``sil``/``zb`` are the rendered object's silhouette and z-buffer (m), ``rev_on`` an articulated part's
        revealed back side on its model, ``sec_all`` the rendered secondary's visible pixels (hand included),
        ``same`` the pixels at frame 0's depth (static scenery).
        """
        obj, cfg = self.obj, self.cfg
        hand_colors = self.scene.hand_colors
        vetoed = color_veto(rgb_t, om, obj.colors, hand_colors)
        # ... but not on the rendered surface far from the hand, where no finger can be (a dark drawer handle has
        # the sleeve's colours: drawer_open seed-11 demo_1 lost it in every frame), unless skin-coloured (a finger
        # the hand mask missed lies on the surface it wraps: paperroll seed-11 demo_0, +700 px of fingers)
        far = on_surface(sil, zb, depth, ~dilate_mask(hm, cfg.reclaim_radius), cfg.reclaim_tolerance) & vetoed
        if far.any():
            vetoed &= ~(far & ~skin_mask(rgb_t))
        # and the other way round: object-coloured pixels inside the (dilated) hand mask that lie on the tracked
        # object's rendered surface belong to it (the gaps between the fingers)
        on_obj = visible_mask(sil, zb, depth, None, cfg.propagate) & hm
        reclaim = color_veto(rgb_t, on_obj, hand_colors, obj.colors)
        # ... and pixels of the hand mask lying on the rendered surface within a tight tolerance whose colour the
        # object has too (a hand-coloured sponge, an arm mask that swallowed a pulled drawer); fingers lie in
        # front of the surface, and skin on a blue mug is not the mug's colour
        surf = on_surface(sil, zb, depth, hm, cfg.reclaim_tolerance)
        reclaim |= surf & ~color_veto(rgb_t, surf, obj.colors, hand_colors)
        # ... and clearly object-coloured blobs of the hand mask near the object, wherever the track is (a ball
        # showing between the fingers of the fist that carries it: the hand-carried track lags)
        near = dilate_mask(sil | om, cfg.reclaim_radius)
        reclaim |= color_reclaim(rgb_t, hm & near & ~om, obj.colors, hand_colors)
        reclaim |= rev_on  # neither vetoed for colour (the hand model may hold the revealed face)
        # ... the other way: object pixels clearly in front of the rendered surface next to the hand, and the blobs
        # they reach, are fingers unless clearly of the object's colours (whole fingers the fallback hand mask left
        # on the object; their shaded edges have the colours of a textured object)
        vetoed |= fingers_in_front(
            sil,
            zb,
            depth,
            rgb_t,
            om & ~vetoed,
            hm,
            obj.colors,
            hand_colors,
            depth_margin=cfg.finger_depth,
            reach=cfg.finger_margin,
            ratio=cfg.finger_color_ratio,
            reach_ratio=cfg.finger_reach_ratio,
            via=vetoed,
        )
        om = (om & ~vetoed) | reclaim
        # vetoed pixels are hand only where they join the hand; elsewhere (hand-like colours of a wooden base next
        # to the object) they are just not the object
        hm = (hm | touching(vetoed, hm)) & ~reclaim
        # the dilated hand hull overlaps the object's outline by a few px: object-coloured pixels there are object,
        # except fingers lying in front of its rendered surface
        fingers = in_front(sil, zb, depth, hm, cfg.finger_depth)  # never in the band: hm loses none of them
        band = hand_band(rgb_t, om, hm, obj.colors, hand_colors, exclude=fingers)
        om, hm = om | band, hm & ~band
        # object faces frame 0 did not show (a tilted cup's end face) swallowed by the hand mask: depth-continuous
        # with the object and not clearly hand-coloured, never the static scenery the hand covers (its depth is
        # frame 0's), the secondary's surface, or fingers in front of the object
        keep_out = fingers | ~above_table(heights, depth, cfg) | same
        if sec_all is not None:
            keep_out |= sec_all
        grown = grow_into_hand(om, hm, rgb_t, depth, obj.colors, hand_colors, cfg.propagate, exclude=keep_out)
        return om | grown, hm & ~grown, near

    def _reclaim_free(
        self,
        t: int,
        rgb_t: np.ndarray,
        depth: np.ndarray,
        heights: np.ndarray,
        om: np.ndarray,
        hm: np.ndarray,
        near: np.ndarray,
        other: np.ndarray | None,
        carc: np.ndarray | None,
        same: np.ndarray,
    ) -> np.ndarray:
        """Object-coloured pixels next to the mask that the depth re-fit left out, an articulated part's revealed
        inside, and a lost object re-acquired after the release: the object mask.

        ``other`` is the other segments' visible pixels (secondary, carcass), ``carc`` the carcass's, ``same``
        the pixels at frame 0's depth (static scenery).
        """
        obj, sec, carcass, cfg, K = self.obj, self.sec, self.carcass, self.cfg, self.K
        hand_colors, ts = self.scene.hand_colors, self.scene.time_steps
        # object-coloured pixels above the table next to the mask that the depth re-fit left out (the lit rim of a
        # ball emerging from the fist, where the lagging track's depth disagrees); after the release anywhere
        # connected to it (a dropped ball falls away from where its track let go).
        # Lower down (the strip of an object resting on a tray's floor below the table test's 12 mm) and on the
        # secondary's depth (that sponge's side face lies within the tolerances of the tray's floor behind it),
        # what is clearly the object's colour rather than the secondary's (without one, the frame-0
        # background's), away from the hand (a yellow sponge fails the test against the hand)
        with np.errstate(invalid="ignore"):
            free = valid_depth(depth) & (heights > cfg.bottom_height) & (heights < cfg.table.max_height)
        free &= ~om & ~hm
        if ts.t_stop is None or t <= ts.t_stop:
            free &= near
        if carcass is not None:
            assert carc is not None
            # nor the carcass's inside where it still shows the surface seen static while the part moved (a door's
            # revealed inside, of the door's grey rather than the hand's colours, that the colour test below
            # leaves: the dark side wall; cabinet_open frame 45)
            free &= ~carc & ~self.inside.still(depth, cfg.parts.depth_tolerance)
        plain = free & above_table(heights, depth, cfg)
        if other is not None:
            plain &= ~other
        rec = color_reclaim(rgb_t, plain, obj.colors, hand_colors)
        low = free & ~plain & ~dilate_mask(hm, cfg.finger_margin)
        rec |= color_reclaim(rgb_t, low, obj.colors, sec.colors if sec is not None else self.scene.background_colors)
        if carcass is not None:
            # and clearly the part's colours rather than the carcass's: the inside a swinging door reveals (not in
            # the frame-0 carcass model) has the door's grey rather than the hand's colours (cabinet_open frame 45:
            # +13 700 px of the cabinet's inside joined the door)
            rec &= color_reclaim(rgb_t, rec, obj.colors, carcass.colors)
        om |= touching(rec, om)
        if carcass is not None:
            assert carc is not None
            # the part's inside, revealed as it is pulled out (a drawer's walls and floor: not in the frame-0 model,
            # behind the front's top edge): new surface (not the frame-0 depth) next to the part, never seen static
            # while the part moved (the carcass's inside that a swinging door reveals), clearly of the part's
            # colours rather than the carcass's and the hand's
            depth0 = self.scene.recording.depth(0)
            with np.errstate(invalid="ignore"):
                new = ~(np.abs(depth - depth0) < cfg.reclaim_tolerance + 0.01 * depth_squared(depth))
            cand = above_table(heights, depth, cfg) & new & ~om & ~hm & ~carc
            M = obj.poses[t] @ np.linalg.inv(obj.poses[t - 1])
            tol = cfg.parts.depth_tolerance
            self.inside.add(static_while_moving(cand, depth, self.scene.recording.depth(t - 1), M, K, tol), depth)
            cand &= ~self.inside.seen
            rev = color_reclaim(rgb_t, cand, obj.colors, carcass.colors)
            rev &= color_reclaim(rgb_t, rev, obj.colors, hand_colors)
            # next to it across the edge's dropout ring (no depth along the front's top edge)
            om |= touching(rev, dilate_mask(om, cfg.dropout_ring))
        lost = self.good is not None and om.sum() < cfg.hidden_fraction * self.good[2]
        if lost and ts.t_stop is not None and t > ts.t_stop:
            om = reacquire(
                om,
                rgb_t,
                depth,
                heights,
                hm,
                same,
                self.near0,
                other,
                obj.colors,
                hand_colors,
                self.scene.background_colors,
                cfg,
            )
        return om


def reacquire(
    om: np.ndarray,
    rgb: np.ndarray,
    depth: np.ndarray,
    heights: np.ndarray,
    hm: np.ndarray,
    same: np.ndarray,
    near0: np.ndarray,
    other: np.ndarray | None,
    colors: ColorModel,
    hand_colors: ColorModel,
    background_colors: ColorModel,
    cfg: SegmentConfig,
) -> np.ndarray:
    """A lost object re-acquired after the release: the new object mask (H, W) bool.

    A dropped object falls out of where its track let go (a ball off the fist, a cube into a box), so what the
    track still renders there, next to the hand that let go, is fingers: the blobs of ``om`` that touch the hand
    mask ``hm`` are dropped. The object is the largest blob clearly of its ``colors`` rather than the hand's and
    the frame-0 background's, off the static scenery (``same``: at frame 0's depth, away from the frame-0
    object ``near0``), grown over the new surface it joins (not at frame 0's depth, above the table, off the
    hand mask and the other segments' visible pixels ``other``, not clearly hand-coloured): a cube whose faces
    share the table's and the hand's colours shows only a corner of clear colour (cleanup_box held-out demo_2).
    ``depth`` (H, W) m, ``heights`` (H, W) m above the table, ``rgb`` (H, W, 3) uint8.
    """
    om = om & ~touching(om, hm)
    with np.errstate(invalid="ignore"):
        cand = valid_depth(depth) & (heights > cfg.bottom_height) & ~hm & ~om & ~(same & ~near0)
    blob = color_reclaim(rgb, cand, colors, hand_colors)
    blob &= color_reclaim(rgb, blob, colors, background_colors)
    seed = largest_blob(blob)
    if not seed.any():
        return om
    region = cand & ~same if other is None else cand & ~same & ~other
    region &= ~color_veto(rgb, region, colors, hand_colors)
    return om | seed | touching(region, seed)


def largest_blob(mask: np.ndarray) -> np.ndarray:
    """(H, W) bool: the largest 8-connected blob of ``mask`` (empty when the mask is)."""
    if not mask.any():
        return mask
    n, lab, stats, _ = cv2.connectedComponentsWithStats(mask.astype(np.uint8), connectivity=8)
    return lab == 1 + int(np.argmax(stats[1:, cv2.CC_STAT_AREA]))
