"""track.object_mask: the rendered model re-fitted to the depth image, never the table."""

from __future__ import annotations

import numpy as np

from ditto_core.camera import Intrinsics
from ditto_core.segment.config import SegmentConfig
from ditto_core.segment.track import Track, hidden_mask, object_mask


def test_object_mask_leaves_the_table_behind_a_lifted_objects_bottom_edge() -> None:
    """A cube (rows 20-39, cols 20-49) at 0.70 m rendered 6 px too low (the model a few px off, or the cube lifted
    1.5 cm): the rendered rows 40-45 show the table 1.5 cm behind the rendered surface, within the 2 cm depth
    tolerance. The table (height 0) is not the object; the cube's pixels are, down to its lowest 5 mm, and so is a
    pixel on the table plane that the rendered surface lies on (within 5 mm: a resting object's bottom edge)."""
    H, W = 60, 70
    depth = np.full((H, W), 0.715, np.float32)
    depth[20:40, 20:50] = 0.70
    heights = np.zeros((H, W), np.float32)
    heights[20:40, 20:50] = np.linspace(0.06, 0.005, 20)[:, None]  # its bottom row 5 mm above the table
    sil = np.zeros((H, W), bool)
    sil[20:46, 20:50] = True
    zbuf = np.where(sil, 0.70, np.inf).astype(np.float32)
    tr = Track(mask0=np.zeros((H, W), bool), model=np.zeros((0, 3)), sample=np.zeros((0, 3)))
    K = Intrinsics(fx=600.0, fy=600.0, cx=W / 2, cy=H / 2, width=W, height=H)
    got = object_mask(tr, 1, depth, heights, np.zeros((H, W), bool), None, K, SegmentConfig(), rendered=(sil, zbuf))
    assert got[20:40, 20:50].all()  # the cube, its low rows (below the 12 mm growth threshold) included
    assert not got[40:].any()  # the rendered table rows
    # on the table plane but on the rendered surface (4 mm behind it): the object's bottom edge, kept
    d2 = depth.copy()
    d2[40, 20:50] = 0.704
    got2 = object_mask(tr, 1, d2, heights, np.zeros((H, W), bool), None, K, SegmentConfig(), rendered=(sil, zbuf))
    assert got2[40, 20:50].all() and not got2[41:].any()
    # the hand is never the object either
    hand = np.zeros((H, W), bool)
    hand[20:25] = True
    assert not object_mask(tr, 1, depth, heights, hand, None, K, SegmentConfig(), rendered=(sil, zbuf))[20:25].any()


def test_hidden_mask_leaves_the_table_behind_the_moved_outline() -> None:
    """The last visible mask of a ball hidden in the fist, moved by the track: where its splat covers the table
    (height 0) 1.5 cm behind the moved surface (within the 2 cm tolerance) the object cannot be; under the hand it
    is hidden; without ``heights`` the table stays in the mask."""
    H, W = 60, 70
    K = Intrinsics(fx=600.0, fy=600.0, cx=W / 2, cy=H / 2, width=W, height=H)
    u, v = np.meshgrid(np.arange(20, 40), np.arange(20, 40))
    z = np.full(u.size, 0.70)
    pts = np.stack([(u.ravel() - K.cx) * z / K.fx, (v.ravel() - K.cy) * z / K.fy, z], 1)
    tr = Track(mask0=np.zeros((H, W), bool), model=pts, sample=pts, poses=[np.eye(4), np.eye(4)])
    depth = np.full((H, W), 0.715, np.float32)  # the table 1.5 cm behind the moved ball ...
    depth[20:34] = 0.66  # ... except where the fist (rows 20-33, in the hand mask) is in front of it
    heights = np.where(depth < 0.7, 0.08, 0.0).astype(np.float32)
    hand = np.zeros((H, W), bool)
    hand[20:34] = True
    cfg = SegmentConfig()
    got = hidden_mask(tr, 0, pts, 1, hand, K, cfg, held=True, depth=depth, heights=heights)
    assert got is not None and got[20:34, 20:40].all() and not got[34:].any()
    old = hidden_mask(tr, 0, pts, 1, hand, K, cfg, held=True, depth=depth)
    assert old is not None and old[34:40, 20:40].all()
