"""Point and box prompts (from the UI or the CLI) that select or correct a mask.

The paper verifies masks by hand and discards bad frames (Sec. III-A); here the user may also fix
them. A positive point selects the tabletop segment under it (or, off every segment, the
depth-continuous region around it); a box takes what stands on the table inside it; negative
points mark background. The selection then seeds OpenCV GrabCut, with depth deciding the sure
labels: table-plane pixels are sure background, the points' neighbourhoods sure foreground.
"""

from __future__ import annotations

import re
from collections.abc import Iterable, Sequence
from dataclasses import dataclass

import cv2
import numpy as np

from ditto_core.camera import valid_depth
from ditto_core.errors import InvalidConfig
from ditto_core.recording import MaskKind
from ditto_core.segment.tabletop import Tabletop, depth_edges

__all__ = ["Prompt", "parse_prompt", "check_prompts", "refine_mask"]


@dataclass(frozen=True)
class Prompt:
    """A user prompt on one frame.

    Attributes:
        kind: which mask it corrects (object, secondary or hand).
        point: (u, v) pixel, or None for a box prompt.
        box: (u0, v0, u1, v1) pixels, or None for a point prompt.
        positive: False for "this is not the object" points.
        frame: frame index the pixel coordinates refer to (0 = the hand-free start image).
    """

    kind: MaskKind
    point: tuple[float, float] | None = None
    box: tuple[float, float, float, float] | None = None
    positive: bool = True
    frame: int = 0

    def __post_init__(self) -> None:
        if (self.point is None) == (self.box is None):
            raise InvalidConfig("a prompt has exactly one of point=(u, v) or box=(u0, v0, u1, v1)")
        if self.box is not None and not self.positive:
            raise InvalidConfig("box prompts are positive; use negative points to exclude regions")


_PROMPT_RE = re.compile(r"^(object|secondary|hand)(-neg)?(?:@(\d+))?:(.+)$")


def parse_prompt(text: str, *, box: bool = False) -> Prompt:
    """Parse ``KIND[-neg][@FRAME]:x,y`` (point) or, with ``box=True``, ``KIND[@FRAME]:x0,y0,x1,y1``.

    Examples: ``object:320,240``, ``secondary:100,50``, ``object-neg:300,200``, ``object@12:310,260``.
    """
    m = _PROMPT_RE.match(text.strip())
    if not m:
        raise InvalidConfig(
            f"prompt {text!r} is not KIND[-neg][@FRAME]:x,y{',x1,y1' if box else ''}; "
            "valid kinds are object, secondary, hand"
        )
    kind, neg, frame, coords = m.groups()
    try:
        vals = [float(c) for c in coords.split(",")]
    except ValueError as exc:
        raise InvalidConfig(f"prompt {text!r}: coordinates must be numbers") from exc
    n = 4 if box else 2
    if len(vals) != n:
        raise InvalidConfig(f"prompt {text!r}: expected {n} comma-separated coordinates, got {len(vals)}")
    f = int(frame) if frame else 0
    if box:
        if neg:
            raise InvalidConfig(f"prompt {text!r}: box prompts cannot be negative")
        u0, v0, u1, v1 = vals
        return Prompt(MaskKind(kind), box=(min(u0, u1), min(v0, v1), max(u0, u1), max(v0, v1)), frame=f)
    return Prompt(MaskKind(kind), point=(vals[0], vals[1]), positive=not neg, frame=f)


def _disk(shape: tuple[int, int], u: float, v: float, r: int) -> np.ndarray:
    m = np.zeros(shape, dtype=np.uint8)
    cv2.circle(m, (int(round(u)), int(round(v))), int(r), 1, -1)
    return m.astype(bool)


def _continuous_region(depth: np.ndarray, u: float, v: float, radius: int) -> np.ndarray:
    """Depth-continuous pixels within ``radius`` of (u, v) connected to it (when off every segment)."""
    shape = depth.shape
    disk = _disk(shape, u, v, radius)
    cand = disk & ~depth_edges(depth, 0.02)
    n, lab = cv2.connectedComponents(cand.astype(np.uint8), connectivity=4)
    ui = int(np.clip(round(u), 0, shape[1] - 1))
    vi = int(np.clip(round(v), 0, shape[0] - 1))
    lab0 = lab[vi, ui]
    return (lab == lab0) if lab0 > 0 else _disk(shape, u, v, 5)


def check_prompts(
    prompts: Sequence[Prompt], *, num_frames: int, width: int, height: int, label: str = "the recording"
) -> None:
    """Refuse prompts that cannot refer to the recording: on a frame it lacks, a point off its ``width`` x
    ``height`` image (0 <= u < width, 0 <= v < height, pixels), a box without area or not overlapping it (a
    box drawn past an edge is fine). ``label`` names the recording in the messages.

    Raises:
        InvalidConfig: the first such prompt, with what was expected.
    """
    for p in prompts:
        if not 0 <= p.frame < num_frames:
            raise InvalidConfig(f"prompt on frame {p.frame}, but {label} has frames 0..{num_frames - 1}")
        if p.point is not None:
            u, v = p.point
            if not (0 <= u < width and 0 <= v < height):
                raise InvalidConfig(f"point ({u:g}, {v:g}) on frame {p.frame} is outside the {width}x{height} image")
        if p.box is not None:
            u0, v0, u1, v1 = p.box
            where = f"box ({u0:g}, {v0:g}, {u1:g}, {v1:g}) on frame {p.frame}"
            if u0 == u1 or v0 == v1:
                raise InvalidConfig(f"{where} is empty")
            if not (min(u0, u1) < width and min(v0, v1) < height and max(u0, u1) > 0 and max(v0, v1) > 0):
                raise InvalidConfig(f"{where} does not overlap the {width}x{height} image")


def refine_mask(
    rgb: np.ndarray,
    depth: np.ndarray,
    tabletop: Tabletop,
    prompts: Sequence[Prompt],
    initial: np.ndarray | None = None,
    *,
    exclude: np.ndarray | None = None,
    iterations: int = 3,
) -> np.ndarray:
    """A mask that satisfies the prompts of one kind on one frame.

    Args:
        rgb: (H, W, 3) uint8 RGB; depth: (H, W) float metres.
        tabletop: that frame's table plane and segments.
        prompts: the prompts (same kind and frame).
        initial: (H, W) bool automatic mask, kept as the base when every positive point lies inside it.
        exclude: (H, W) bool pixels that are never foreground (e.g. the hand for an object mask).

    Returns:
        (H, W) bool mask; empty when no positive prompt and no initial mask.
    """
    shape = depth.shape[:2]
    pos = [p for p in prompts if p.positive and p.point is not None]
    neg = [p for p in prompts if not p.positive]
    boxes = [p for p in prompts if p.box is not None]
    base = np.zeros(shape, dtype=bool) if initial is None else np.asarray(initial, dtype=bool).copy()
    if pos and not all(base[_clip_v(p, shape), _clip_u(p, shape)] for p in pos):
        base = np.zeros(shape, dtype=bool)
        for p in pos:
            assert p.point is not None
            seg = tabletop.segment_at(*p.point)
            base |= seg.mask if seg is not None else _continuous_region(depth, *p.point, radius=25)
    box_region = np.zeros(shape, dtype=bool)
    for p in boxes:
        assert p.box is not None
        u0, v0, u1, v1 = (int(round(c)) for c in p.box)
        r = np.zeros(shape, dtype=bool)
        r[max(v0, 0) : max(v1 + 1, 0), max(u0, 0) : max(u1 + 1, 0)] = True
        box_region |= r
        inner = r & tabletop.above
        base = (base & r) | (inner if inner.any() else r)
    if not base.any() and not pos:
        return base
    # GrabCut on a padded region of interest around the candidate
    ys, xs = np.nonzero(base | box_region | _points_mask(shape, pos, 1))
    pad = 25
    y0, y1 = max(int(ys.min()) - pad, 0), min(int(ys.max()) + pad + 1, shape[0])
    x0, x1 = max(int(xs.min()) - pad, 0), min(int(xs.max()) + pad + 1, shape[1])
    sl = (slice(y0, y1), slice(x0, x1))
    gc = np.full((y1 - y0, x1 - x0), cv2.GC_PR_BGD, dtype=np.uint8)
    b = base[sl]
    gc[b] = cv2.GC_PR_FGD
    inner = cv2.erode(b.astype(np.uint8), np.ones((7, 7), np.uint8)).astype(bool) & tabletop.above[sl]
    gc[inner] = cv2.GC_FGD
    with np.errstate(invalid="ignore"):
        table = valid_depth(depth[sl]) & (tabletop.heights[sl] < 0.004)
    gc[table] = cv2.GC_BGD
    if boxes:
        gc[~box_region[sl]] = cv2.GC_BGD
    gc[_points_mask(shape, pos, 4)[sl]] = cv2.GC_FGD
    neg_mask = _points_mask(shape, neg, 6)
    gc[neg_mask[sl]] = cv2.GC_BGD
    if exclude is not None:
        gc[np.asarray(exclude, dtype=bool)[sl]] = cv2.GC_BGD
    out = base.copy()
    fg_like = (gc == cv2.GC_FGD) | (gc == cv2.GC_PR_FGD)
    bg_like = (gc == cv2.GC_BGD) | (gc == cv2.GC_PR_BGD)
    if fg_like.sum() >= 10 and bg_like.sum() >= 10:
        bgd, fgd = np.zeros((1, 65), np.float64), np.zeros((1, 65), np.float64)
        img = cv2.cvtColor(np.ascontiguousarray(rgb[sl]), cv2.COLOR_RGB2BGR)
        cv2.grabCut(img, gc, None, bgd, fgd, int(iterations), cv2.GC_INIT_WITH_MASK)  # type: ignore[call-overload]
        res = np.zeros(shape, dtype=bool)
        res[sl] = (gc == cv2.GC_FGD) | (gc == cv2.GC_PR_FGD)
        out = res
    if neg:  # a negative point also removes the connected part of the mask under it
        n, lab = cv2.connectedComponents(out.astype(np.uint8), connectivity=8)
        pos_labels = {int(lab[_clip_v(q, shape), _clip_u(q, shape)]) for q in pos}
        for p in neg:
            assert p.point is not None
            near = _disk(shape, p.point[0], p.point[1], 8)
            for lab0 in set(np.unique(lab[near]).tolist()) - {0} - pos_labels:
                out &= lab != lab0
        out &= ~neg_mask
    if exclude is not None:
        out &= ~np.asarray(exclude, dtype=bool)
    return _keep_prompted(out, pos, base)


def _clip_u(p: Prompt, shape: tuple[int, int]) -> int:
    assert p.point is not None
    return int(np.clip(round(p.point[0]), 0, shape[1] - 1))


def _clip_v(p: Prompt, shape: tuple[int, int]) -> int:
    assert p.point is not None
    return int(np.clip(round(p.point[1]), 0, shape[0] - 1))


def _points_mask(shape: tuple[int, int], prompts: Iterable[Prompt], r: int) -> np.ndarray:
    m = np.zeros(shape, dtype=bool)
    for p in prompts:
        if p.point is not None:
            m |= _disk(shape, p.point[0], p.point[1], r)
    return m


def _keep_prompted(mask: np.ndarray, pos: Sequence[Prompt], base: np.ndarray) -> np.ndarray:
    """Drop stray GrabCut islands: keep components with a positive point or mostly inside ``base``."""
    n, lab, stats, _ = cv2.connectedComponentsWithStats(mask.astype(np.uint8), connectivity=8)
    if n <= 2:
        return mask
    keep = {int(lab[_clip_v(p, mask.shape), _clip_u(p, mask.shape)]) for p in pos} - {0}
    if not keep:
        keep = {int(np.argmax(stats[1:, cv2.CC_STAT_AREA])) + 1}
    # also keep the parts of the selection (an object split by a handle or an occluder)
    inside = np.bincount(lab[base].ravel(), minlength=n)
    keep |= {i for i in range(1, n) if inside[i] >= 0.5 * stats[i, cv2.CC_STAT_AREA]}
    return np.isin(lab, list(keep))
