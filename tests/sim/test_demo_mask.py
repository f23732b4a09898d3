"""The demonstration's object mask, moved by the warp, tells the live object from what touches it."""

import numpy as np

from ditto_core.camera import Intrinsics, lift_depth
from ditto_core.documents import IntrinsicsDoc, WarpedDocument, as_nested
from ditto_core.sim.run import DemoView, demo_labels, live_object_mask

K = Intrinsics(500.0, 500.0, 80.0, 60.0, 160, 120)  # 2 mm pixels at 1 m
SHIFT_PX = 25  # the demo saw the block 25 pixels to the right


def _live() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A camera 1 m above a table, looking down: a 6 x 6 cm block 4 cm tall pressed against a 24 cm long
    wall 4.5 cm tall (a container's side): one image-space segment."""
    depth = np.full((120, 160), 1.0)
    block = np.zeros((120, 160), dtype=bool)
    block[45:75, 50:80] = True
    wall = np.zeros_like(block)
    wall[:, 80:95] = True
    depth[block] = 0.96
    depth[wall] = 0.955  # 5 mm taller: no depth edge between them
    return depth, block, wall


def _demo(cols: slice = slice(50 + SHIFT_PX, 80 + SHIFT_PX)) -> DemoView:
    """The demonstration's start frame: the block alone, elsewhere on the table, with its mask."""
    depth = np.full((120, 160), 1.0)
    mask = np.zeros((120, 160), dtype=bool)
    mask[45:75, cols] = True
    depth[mask] = 0.96
    return DemoView(depth=depth, mask=mask, K=K)


def _T_live_demo(dx: float = 0.0) -> np.ndarray:
    T = np.eye(4)
    T[0, 3] = -SHIFT_PX * 0.96 / K.fx + dx  # the block's top moved back onto the live block
    return T


def _warped(centre: np.ndarray, T_live_demo: np.ndarray) -> WarpedDocument:
    T = np.eye(4)
    T[:3, 3] = centre
    return WarpedDocument(
        frames=[0],
        T_cam_object=[as_nested(T)],
        T_cam_object_object_anchored=[as_nested(T)],
        T_live_demo_object=as_nested(T_live_demo),
        alpha=[1.0],
        mixing="none",
        method="test",
        intrinsics=IntrinsicsDoc(**K.to_dict()),  # type: ignore[arg-type]
    )


def test_demo_labels_object_other_and_unseen() -> None:
    depth, block, wall = _live()
    view = _demo()
    pb, _ = lift_depth(depth, K, block)
    pw, _ = lift_depth(depth, K, wall)
    lb = demo_labels(pb, view, _T_live_demo())
    lw = demo_labels(pw, view, _T_live_demo())
    assert (lb == 1).mean() > 0.9
    assert (lw == -1).mean() > 0.9  # the demo saw the table (and free space above it) where the wall is
    # a point 3 cm below the demo's block top is hidden by it: unknown, not "something else"
    hidden = pb[:5] + np.array([0.0, 0.0, 0.03])
    assert (demo_labels(hidden, view, _T_live_demo()) == 0).all()


def test_moved_demo_object_separates_the_block_from_the_wall_it_touches() -> None:
    depth, block, wall = _live()
    centre = lift_depth(depth, K, block)[0].mean(axis=0)
    plain = live_object_mask(depth, K, _warped(centre, _T_live_demo()))
    assert plain[wall].mean() > 0.5  # one segment: the block and the wall (cut to 15 cm around the centre)

    mask = live_object_mask(depth, K, _warped(centre, _T_live_demo()), demo=_demo())
    assert mask[block].mean() > 0.95
    assert mask[wall].mean() < 0.1  # the silhouette band the demo mask is widened by (3 px)
    assert not mask[:40, 80:95].any() and not mask[80:, 80:95].any()

    # a warp 8 mm off still finds the block and not the wall
    off = live_object_mask(depth, K, _warped(centre, _T_live_demo(0.008)), demo=_demo())
    assert off[block].mean() > 0.8
    assert off[wall].mean() < 0.2  # the band grows by the warp error (4 px)
    assert not off[:40, 80:95].any() and not off[80:, 80:95].any()


def test_part_the_demo_did_not_see_is_kept_when_connected() -> None:
    """The demo saw the block at its image border: the other half is unseen (outside the image), not 'other'."""
    depth, block, _ = _live()
    depth[~block] = 1.0
    view = _demo(cols=slice(145, 160))  # the block's left half at the right image border
    T = np.eye(4)
    T[0, 3] = -(145 - 50) * 0.96 / K.fx
    centre = lift_depth(depth, K, block)[0].mean(axis=0)
    mask = live_object_mask(depth, K, _warped(centre, T), demo=view)
    assert mask[block].mean() > 0.95
