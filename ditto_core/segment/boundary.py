"""The object mask's boundary: the thin band the hand mask and the depth sensor take from it, and the
fingers the hand mask leaves on the object.

Three kinds of object pixels sit on (or beyond) the object's outline and are lost by the depth-based re-fit:

- pixels of the (dilated) hand mask right next to the object mask whose colour is the object's: the
  mediapipe hull is dilated by a fraction of the hand's size, so it overlaps the object by a few px all
  along the fingers (a ball's rim between them, the sponge next to the thumb). :func:`hand_band` gives
  back the pixels within ``band`` px of the object mask that are ``ratio`` times likelier under the
  object's frame-0 colours than under the hand's, pixel by pixel (no blob size: the band is thin);
- pixels without depth around the silhouette (sensors drop depth at depth discontinuities, a few px
  wide): :func:`fill_dropouts` grows the mask through depth-less pixels, up to ``rings`` px, keeping
  those whose colour is at least as likely under the object's colours as under the hand's and the
  background's (the frame-0 image outside the object), so the dropout ring's other half (the table,
  the container behind it) stays out;
- faces of the object that frame 0 did not show (a tilted cup's end face) inside the hand mask: not in the
  tracked model (no rendered surface to lie on) and not in the object's frame-0 colours, so neither the
  surface nor the colour reclaim takes them. :func:`grow_into_hand` gives back the hand-mask pixels that are
  depth-continuous with the object mask (the fingers' outline is a depth edge), not clearly hand-coloured, in
  blobs (not thin strips).

The other way, :func:`fingers_in_front`: fingers lying on the object that the hand mask left out (the depth/
motion fallback removes the tracked object from its changed regions, fingers on it included) lie in front of the
object's rendered surface and reach the hand mask; their shaded edges share a textured object's colours.
"""

from __future__ import annotations

import cv2
import numpy as np

from ditto_core.camera import mask_bounds
from ditto_core.segment.colors import ColorModel, color_veto
from ditto_core.segment.frame_arrays import box_slices, depth_valid
from ditto_core.segment.hands import skin_mask
from ditto_core.segment.propagate import PropagateConfig, grow_mask
from ditto_core.segment.track import dilate_mask, in_front, touching

__all__ = ["hand_band", "fill_dropouts", "fingers_in_front", "grow_into_hand"]


def _ring(mask: np.ndarray, r: int) -> np.ndarray:
    """(H, W) bool pixels within ``r`` px (chessboard distance) of ``mask``, not in it."""
    k = np.ones((2 * r + 1, 2 * r + 1), np.uint8)
    return cv2.dilate(mask.astype(np.uint8), k).astype(bool) & ~mask


def hand_band(
    rgb: np.ndarray,
    obj: np.ndarray,
    hand: np.ndarray,
    obj_colors: ColorModel,
    hand_colors: ColorModel,
    *,
    band: int = 3,
    ratio: float = 2.0,
    exclude: np.ndarray | None = None,
) -> np.ndarray:
    """(H, W) bool pixels of ``hand`` within ``band`` px of ``obj`` that are clearly object-coloured.

    ``rgb`` (H, W, 3) uint8; ``obj``, ``hand`` (H, W) bool masks of the frame; a pixel counts when its
    colour is ``ratio`` times likelier under ``obj_colors`` than under ``hand_colors``.
    ``exclude``: pixels never given (fingers recognised by depth, in front of the object's surface).
    Empty when either colour model is nearly empty (see :func:`~ditto_core.segment.propagate.color_veto`).
    """
    if not obj.any() or not hand.any() or band <= 0:
        return np.zeros(obj.shape, dtype=bool)
    cand = _ring(obj, band) & hand
    if exclude is not None:
        cand &= ~exclude
    return color_veto(rgb, cand, hand_colors, obj_colors, ratio)


def fill_dropouts(
    mask: np.ndarray,
    rgb: np.ndarray,
    depth: np.ndarray,
    obj_colors: ColorModel,
    others: list[ColorModel],
    *,
    rings: int = 3,
    exclude: np.ndarray | None = None,
) -> np.ndarray:
    """``mask`` (H, W) bool grown through depth-less pixels next to it, up to ``rings`` px, by colour.

    A depth-less pixel (``depth`` NaN/0) joins when it touches the growing mask and its colour is at
    least as likely under ``obj_colors`` as under every model in ``others`` (the hand, the background);
    pixels of ``exclude`` (the hand mask) never join. With no usable colour model every depth-less
    neighbour within ``rings`` px joins.
    """
    box = mask_bounds(mask)
    if box is None:
        return mask
    free = ~depth_valid(depth)
    if exclude is not None:
        free &= ~exclude
    if not free.any():
        return mask
    x0, y0, x1, y1 = box
    H, W = mask.shape
    pad = rings + 1
    sl = (slice(max(y0 - pad, 0), min(y1 + pad, H)), slice(max(x0 - pad, 0), min(x1 + pad, W)))
    m, fr = mask[sl].copy(), free[sl]
    cand = _ring(m, rings) & fr
    if not cand.any():
        return mask
    ok = cand.copy()
    for other in others:
        ok &= ~color_veto(rgb[sl], cand, obj_colors, other, 1.0)
    k3 = np.ones((3, 3), np.uint8)
    for _ in range(rings):  # ring by ring: only pixels connected to the mask through accepted pixels
        add = cv2.dilate(m.astype(np.uint8), k3).astype(bool) & ok & ~m
        if not add.any():
            break
        m |= add
    out = mask.copy()
    out[sl] = m
    return out


def fingers_in_front(
    sil: np.ndarray,
    zbuf: np.ndarray,
    depth: np.ndarray,
    rgb: np.ndarray,
    obj: np.ndarray,
    hand: np.ndarray,
    obj_colors: ColorModel,
    hand_colors: ColorModel,
    *,
    depth_margin: float = 0.006,
    reach: int = 6,
    ratio: float = 4.0,
    reach_ratio: float = 16.0,
    via: np.ndarray | None = None,
) -> np.ndarray:
    """(H, W) bool pixels of ``obj`` that are fingers: more than ``depth_margin`` m (+ 0.01 m per m^2) in front of
    the object's rendered surface (``sil``, ``zbuf``: :func:`~ditto_core.segment.propagate.render_points`) and

    - within ``reach`` px of ``hand``, unless ``reach_ratio`` times likelier under ``obj_colors`` than under
      ``hand_colors`` (the object itself where the lagging track renders it behind its measured surface: a ball
      carried in the fist; a finger's shaded side next to a wooden cube is 2-8x likelier under the cube's colours);
    - or farther, skin-coloured (:func:`~ditto_core.segment.hands.skin_mask`) and not ``ratio`` times likelier under
      ``obj_colors``, in an 8-connected blob of such pixels that comes within ``reach`` px of ``hand``: a whole
      finger, not only its first ``reach`` px (the hand mask leaves the tracked object out, so a finger lying over
      the object reaches it only at its root). The skin test keeps a door its lagging track renders behind itself
      (dark green, in front by centimetres next to the hand) out; the hand colour model alone does not (it has
      learnt the sleeve's and the fallback mask's other colours).

    ``depth`` (H, W) metres (NaN/0 invalid), ``rgb`` (H, W, 3) uint8, ``obj`` / ``hand`` (H, W) bool masks of the
    frame. ``via`` (H, W) bool, optional: pixels a finger's blob may cross to reach the hand, never returned (the
    object pixels already vetoed as hand-coloured: a finger's lit centre, between its shaded sides, which are
    left as separate strips that reach the hand mask only through it; the hand mask leaves fingers lying over a
    small object out down to their roots).
    """
    front = in_front(sil, zbuf, depth, obj, depth_margin)
    near = dilate_mask(hand, reach)
    close = front & near & ~color_veto(rgb, front & near, hand_colors, obj_colors, reach_ratio)
    far = front & ~near
    if far.any():
        sl = box_slices(far)
        assert sl is not None
        skin = np.zeros_like(far)
        skin[sl] = skin_mask(rgb[sl])
        far &= skin & ~color_veto(rgb, far, hand_colors, obj_colors, ratio)
    fingers = close | far
    if via is None or not via.any():
        return touching(fingers, near)
    return touching(fingers | via, near) & fingers


def grow_into_hand(
    obj: np.ndarray,
    hand: np.ndarray,
    rgb: np.ndarray,
    depth: np.ndarray,
    obj_colors: ColorModel,
    hand_colors: ColorModel,
    cfg: PropagateConfig,
    *,
    ratio: float = 4.0,
    min_area: int = 20,
    exclude: np.ndarray | None = None,
) -> np.ndarray:
    """(H, W) bool pixels of ``hand`` depth-continuous with ``obj`` (:func:`grow_mask`, its radius and depth edges)
    whose colour is not ``ratio`` times likelier under ``hand_colors`` than under ``obj_colors``.

    ``obj``, ``hand`` (H, W) bool masks of the frame, ``rgb`` (H, W, 3) uint8, ``depth`` (H, W) metres (NaN/0
    invalid). Fingers on the object are clearly skin-coloured or beyond a depth edge (their outline); an object
    face the frame-0 colours lack (shaded differently, or never seen) is only unclear, and joins. What grows is
    kept after a 3x3 opening in blobs of ``min_area`` px or more: a face, not the thin shaded strip of a finger's
    underside along the outline (whose shade is as unclear). ``exclude``: pixels never given (static scenery,
    fingers recognised by depth). Empty when either colour model is nearly empty (< 50 samples).
    """
    out = np.zeros(obj.shape, dtype=bool)
    if not obj.any() or not hand.any() or obj_colors.total < 50 or hand_colors.total < 50:
        return out
    cand = hand & ~color_veto(rgb, hand, obj_colors, hand_colors, ratio)
    if exclude is not None:
        cand &= ~exclude
    if not cand.any():
        return out
    grown = (grow_mask(obj, cand, depth, cfg) & cand).astype(np.uint8)
    # whole faces, not the thin shaded strips of fingers along the outline: a 3x3 opening, blobs of min_area px
    grown = cv2.morphologyEx(grown, cv2.MORPH_OPEN, np.ones((3, 3), np.uint8))
    n, lab, stats, _ = cv2.connectedComponentsWithStats(grown, connectivity=8)
    keep = np.zeros(n, dtype=bool)
    keep[1:] = stats[1:, cv2.CC_STAT_AREA] >= min_area
    return keep[lab]
