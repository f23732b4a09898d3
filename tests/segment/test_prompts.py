"""Point and box prompts select and correct masks (GrabCut seeded with depth)."""

from __future__ import annotations

import numpy as np
import pytest

from ditto_core.errors import InvalidConfig
from ditto_core.recording import MaskKind
from ditto_core.segment.prompts import Prompt, check_prompts, parse_prompt, refine_mask
from ditto_core.segment.tabletop import segment_tabletop

from .conftest import real_frame


def iou(a: np.ndarray, b: np.ndarray) -> float:
    return float((a & b).sum()) / max(float((a | b).sum()), 1.0)


@pytest.fixture(scope="module")
def mustard():
    rgb, depth, K = real_frame("mustard")
    return rgb, depth, segment_tabletop(depth, K)


def test_point_prompt_on_the_object_selects_it(mustard) -> None:
    rgb, depth, top = mustard
    seg = top.segments[0]
    ys, xs = np.nonzero(seg.mask)
    m = refine_mask(rgb, depth, top, [Prompt(MaskKind.OBJECT, point=(float(xs.mean()), float(ys.mean())))])
    assert iou(m, seg.mask) > 0.8
    assert m[int(ys.mean()), int(xs.mean())]


def test_point_prompt_elsewhere_selects_another_region(mustard) -> None:
    rgb, depth, top = mustard
    obj = top.segments[0].mask
    # the far-away jelly box (top left of the image) instead of the automatic choice
    p = Prompt(MaskKind.OBJECT, point=(225.0, 38.0))
    m = refine_mask(rgb, depth, top, [p], initial=obj)
    assert m[38, 225]
    assert (m & obj).sum() == 0
    assert 50 < m.sum() < 20000


def test_negative_point_removes_and_box_restricts(mustard) -> None:
    rgb, depth, top = mustard
    obj = top.segments[0].mask
    ys, xs = np.nonzero(obj)
    u, v = float(xs.mean()), float(ys.mean())
    neg = refine_mask(rgb, depth, top, [Prompt(MaskKind.OBJECT, point=(u, v), positive=False)], initial=obj)
    assert not neg[int(v), int(u)] and neg.sum() < 0.2 * obj.sum()
    x0, y0, x1, y1 = xs.min(), ys.min(), xs.max(), ys.max()
    box = refine_mask(rgb, depth, top, [Prompt(MaskKind.OBJECT, box=(x0 - 10, y0 - 10, x1 + 10, y1 + 10))])
    assert iou(box, obj) > 0.8
    assert not box[: max(y0 - 11, 0)].any()


def test_parse_prompt() -> None:
    assert parse_prompt("object:320,240") == Prompt(MaskKind.OBJECT, point=(320.0, 240.0))
    neg = Prompt(MaskKind.SECONDARY, point=(1.0, 2.0), positive=False, frame=12)
    assert parse_prompt("secondary-neg@12:1,2") == neg
    assert parse_prompt("object:3,4,1,2", box=True).box == (1.0, 2.0, 3.0, 4.0)
    with pytest.raises(InvalidConfig, match="valid kinds are object, secondary, hand"):
        parse_prompt("mug:1,2")
    with pytest.raises(InvalidConfig, match="expected 2"):
        parse_prompt("object:1,2,3")
    with pytest.raises(InvalidConfig, match="cannot be negative"):
        parse_prompt("object-neg:1,2,3,4", box=True)


def test_check_prompts_accepts_the_image_and_refuses_what_lies_off_it() -> None:
    O = MaskKind.OBJECT
    ok = [Prompt(O, point=(0, 0)), Prompt(O, point=(31.9, 23.9), frame=3), Prompt(O, box=(-5, -5, 2, 2), frame=1)]
    check_prompts(ok, num_frames=4, width=32, height=24)
    for prompt, message in [
        (Prompt(O, point=(32, 5)), "point (32, 5) on frame 0 is outside the 32x24 image"),
        (Prompt(O, point=(-1, 5)), "point (-1, 5) on frame 0 is outside the 32x24 image"),
        (Prompt(O, point=(3, 4), frame=4), "prompt on frame 4, but demo 7 has frames 0..3"),
        (Prompt(O, box=(5, 5, 5, 9)), "box (5, 5, 5, 9) on frame 0 is empty"),
        (Prompt(O, box=(32, 0, 40, 9)), "box (32, 0, 40, 9) on frame 0 does not overlap the 32x24 image"),
    ]:
        with pytest.raises(InvalidConfig) as err:
            check_prompts([prompt], num_frames=4, width=32, height=24, label="demo 7")
        assert str(err.value) == message
