"""RGB-D views prepared for :mod:`ditto_core.registration`, and what is computed once per view or per demo.

A :class:`TableView` holds one image with its table plane (and, for the live view, the segments standing on
it). What depends on the view alone is computed once per view and shared by every registration against it
(the object's and the secondary object's): the lifted cloud, the live segments' shapes and colour histograms.
The demonstration side is the same for every live view: :func:`prepare_demo_view` keeps the last few demo
views (keyed on the image content and the configuration) and each view keeps its demo object models per
mask (:func:`view_model`), so warping many live views against one demo prepares the demo once. Nothing is
ever keyed on, or reused across, live views.
"""

from __future__ import annotations

import functools
import hashlib
import threading
from collections import OrderedDict
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import cv2
import numpy as np

from ditto_core.camera import Intrinsics, lift_depth
from ditto_core.registration_scoring import _hs_hist_hsv, _Model, _model, _to_plane
from ditto_core.segment.tabletop import Plane, Segment, fit_table_plane, segment_tabletop

if TYPE_CHECKING:
    from ditto_core.registration import RegistrationConfig

__all__ = ["TableView", "SegmentShape", "prepare_view", "prepare_demo_view", "view_model", "clear_demo_views"]


@dataclass(frozen=True)
class SegmentShape:
    """A live segment as the candidate ranking sees it: hue/saturation histogram (144,), plane-frame centre
    (2,) m, height (98th percentile) m and horizontal radius (95th percentile) m."""

    hist: np.ndarray
    centre: np.ndarray
    height: float
    radius: float


@dataclass(frozen=True)
class TableView:
    """One RGB-D image prepared for registration.

    Attributes:
        rgb: (H, W, 3) uint8; depth: (H, W) float32 metres (NaN invalid); K: intrinsics.
        plane: the table plane (camera frame); E: (3, 3) plane frame axes as columns (e1, e2, normal) and
            origin (3,) the foot of the camera centre on the plane: ``q = E^T (p - origin)``.
        gray, highpass: (H, W) float32 grey levels and their difference of Gaussians (illumination-robust).
        segments: the segments standing on the table (live view only; empty for a demo view).
        models: demo object models built on this view, per mask (:func:`view_model`; not part of equality).
    """

    rgb: np.ndarray
    depth: np.ndarray
    K: Intrinsics
    plane: Plane
    E: np.ndarray
    origin: np.ndarray
    gray: np.ndarray
    highpass: np.ndarray
    segments: list[Segment]
    models: dict[tuple[Any, ...], tuple[_Model | None, Mapping[str, Any]]] = field(
        default_factory=dict, repr=False, compare=False
    )

    @functools.cached_property
    def cloud(self) -> tuple[np.ndarray, np.ndarray]:
        """(M, 3) camera-frame and (M, 3) plane-frame points of every valid-depth pixel, computed once per view
        (the object and the secondary object are registered against the same live view)."""
        pts, _ = lift_depth(self.depth, self.K)
        return pts, _to_plane(self, pts)

    @functools.cached_property
    def lookup_planes(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(depth, grey, high-pass) as contiguous (H * W,) float32 arrays, pixel ``v * W + u``: the local
        search's gathers (views of ``depth``, ``gray``, ``highpass`` where those are contiguous)."""
        d, g, hp = (np.ascontiguousarray(a, dtype=np.float32).ravel() for a in (self.depth, self.gray, self.highpass))
        return d, g, hp

    @functools.cached_property
    def lookup(self) -> np.ndarray:
        """(H * W, 3) float32 rows (depth, grey, high-pass) per pixel ``v * W + u`` (one gather per query)."""
        return np.stack(self.lookup_planes, axis=-1)

    @functools.cached_property
    def hsv(self) -> np.ndarray:
        """(H, W, 3) uint8 HSV image (OpenCV ranges), converted once per view."""
        return cv2.cvtColor(np.ascontiguousarray(self.rgb), cv2.COLOR_RGB2HSV)

    @functools.cached_property
    def segment_shapes(self) -> list[SegmentShape]:
        """The segments with at least 20 valid-depth pixels, in ``segments`` order, computed once per view."""
        out = []
        for s in self.segments:
            pts, _ = lift_depth(self.depth, self.K, s.mask)
            if pts.shape[0] < 20:
                continue
            q = _to_plane(self, pts)
            centre = np.median(q[:, :2], axis=0)
            height = float(np.percentile(q[:, 2], 98))
            radius = float(np.percentile(np.linalg.norm(q[:, :2] - centre, axis=1), 95))
            out.append(SegmentShape(_hs_hist_hsv(self.hsv, s.mask), centre, height, radius))
        return out


def _plane_frame(plane: Plane) -> tuple[np.ndarray, np.ndarray]:
    """Axes (columns e1, e2, n) with e1 along the camera x axis projected onto the plane, and the origin."""
    n = plane.normal / np.linalg.norm(plane.normal)
    x = np.array([1.0, 0.0, 0.0]) - n[0] * n
    if np.linalg.norm(x) < 1e-6:
        x = np.array([0.0, 1.0, 0.0]) - n[1] * n
    e1 = x / np.linalg.norm(x)
    e2 = np.cross(n, e1)
    return np.stack([e1, e2, n], axis=1), -plane.offset * n


def _highpass(gray: np.ndarray) -> np.ndarray:
    return cv2.GaussianBlur(gray, (0, 0), 1.0) - cv2.GaussianBlur(gray, (0, 0), 4.0)


def prepare_view(
    rgb: np.ndarray, depth: np.ndarray, K: Intrinsics, *, segments: bool, config: RegistrationConfig | None = None
) -> TableView:
    """Fit the table plane (and, with ``segments``, the segments standing on it) of one RGB-D image.

    Raises:
        SegmentationFailed: no table plane (too little valid depth).
    """
    if config is None:
        from ditto_core.registration import RegistrationConfig

        config = RegistrationConfig()
    d = np.asarray(depth, dtype=np.float32)
    if d.ndim == 3:
        d = d[..., 0]
    if segments:
        top = segment_tabletop(d, K, config.tabletop)
        plane, segs = top.plane, top.segments
    else:
        plane, segs = fit_table_plane(d, K, config.tabletop), []
    E, origin = _plane_frame(plane)
    gray = cv2.cvtColor(np.ascontiguousarray(rgb), cv2.COLOR_RGB2GRAY).astype(np.float32)
    return TableView(np.asarray(rgb), d, K, plane, E, origin, gray, _highpass(gray), segs)


def _digest(*arrays: np.ndarray) -> bytes:
    h = hashlib.blake2b(digest_size=16)
    for a in arrays:
        a = np.ascontiguousarray(a)
        h.update(str((a.dtype.str, a.shape)).encode())
        h.update(a.data)
    return h.digest()


_DEMO_VIEWS: OrderedDict[tuple[Any, ...], TableView] = OrderedDict()
_DEMO_VIEWS_KEPT = 4
_DEMO_VIEWS_LOCK = threading.Lock()


def prepare_demo_view(
    rgb: np.ndarray, depth: np.ndarray, K: Intrinsics, config: RegistrationConfig | None = None
) -> TableView:
    """:func:`prepare_view` of a demonstration image (no segments), remembered for the last few demo images
    (key: a content hash of the image and depth, the intrinsics and the configuration), so that the demo's
    table plane and object models are computed once per demo. The view is shared: treat it as read-only."""
    if config is None:
        from ditto_core.registration import RegistrationConfig

        config = RegistrationConfig()
    key = (_digest(np.asarray(rgb), np.asarray(depth)), tuple(sorted(K.to_dict().items())), config)
    with _DEMO_VIEWS_LOCK:
        view = _DEMO_VIEWS.get(key)
        if view is not None:
            _DEMO_VIEWS.move_to_end(key)
            return view
    view = prepare_view(rgb, depth, K, segments=False, config=config)
    with _DEMO_VIEWS_LOCK:
        view = _DEMO_VIEWS.setdefault(key, view)  # a concurrent call may have prepared it first
        while len(_DEMO_VIEWS) > _DEMO_VIEWS_KEPT:
            _DEMO_VIEWS.popitem(last=False)
    return view


def clear_demo_views() -> None:
    """Forget the remembered demo views (and with them their object models)."""
    with _DEMO_VIEWS_LOCK:
        _DEMO_VIEWS.clear()


def view_model(view: TableView, mask: np.ndarray, cfg: RegistrationConfig, rng: np.random.Generator) -> _Model | None:
    """:func:`~ditto_core.registration_scoring._model` of ``mask`` on ``view``, built once per (view, mask
    content, configuration, generator state): a repeated call returns the same model and leaves ``rng`` in the
    state the build left it in, so that what the caller draws next is unchanged."""
    key = (_digest(np.asarray(mask)), cfg, str(rng.bit_generator.state))
    hit = view.models.get(key)
    if hit is None:
        model = _model(view, mask, cfg, rng)
        view.models[key] = (model, rng.bit_generator.state)
        return model
    rng.bit_generator.state = hit[1]
    return hit[0]
