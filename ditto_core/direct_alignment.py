"""Direct RGB-D refinement of one rigid object motion: photometric + point-to-plane Gauss-Newton.

Dense flow (DIS) estimates each pixel's displacement from an 8-12 px patch: on fast steps between sampled
frames it lags the true motion by a few tenths of a pixel and follows the shading of curved surfaces under the
benchmark's positional lights, and the RANSAC + SVD fit (5 mm threshold) keeps those biased pairs, so the
step's rotation is off by up to 0.04-0.08 rad (docs/core.md). This module refines the fitted motion ``M`` with
the rigid model itself, as dense RGB-D odometry does for a camera (Steinbruecker et al. 2011, Kerl et al.
2013), restricted to the object:

- **photometric term**: every object pixel ``p`` of image a (mask eroded by ``erode`` px, valid depth) is
  lifted to ``X_p`` and must look the same at ``pi(M X_p)`` in image b, up to an affine brightness change
  (gain, bias) that absorbs a global shading change: ``r_p = I_b(pi(M X_p)) - (g I_a(p) + c)``; residuals are
  only counted where ``pi(M X_p)`` lies inside b's (eroded) object mask, which drops pixels hidden by the hand
  in b;
- **geometric term**: point-to-plane distance of ``M X_p`` to b's depth surface at the same pixel (projective
  association, normals from the organised cloud), which fixes the motion's components that the surface shape
  observes, with the photometric term fixing the rest (e.g. the turn of a can about its axis).

Both terms use Huber weights scaled by their residuals' MAD; Gauss-Newton on a left perturbation
``M <- exp(xi) M``, coarse to fine over Gaussian blurs ``sigmas``. Pure numpy/OpenCV, on crops around the
masks; ~10-40 ms per step at 640x480.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np

from ditto_core.camera import Intrinsics, lift_pixels, mask_bounds, valid_depth
from ditto_core.rigid import rotation_angle

__all__ = ["DirectRefinement", "refine_motion_direct", "photometric_agreement", "se3_exp", "motion_change"]


@dataclass(frozen=True)
class DirectRefinement:
    """Result of :func:`refine_motion_direct`.

    Attributes:
        T_b_a: (4, 4) refined motion, camera a -> camera b, metres.
        pixels: object pixels of a used (eroded mask, valid depth, after subsampling).
        used: pixels whose projection fell inside b's mask at the last iteration.
        iterations: Gauss-Newton iterations run over all scales.
        gain, bias: the affine brightness change of the photometric term (b ~ gain * a + bias).
        sample: (N, 2) int pixels (u, v) of a that the optimisation used (the held-out check leaves them out).
    """

    T_b_a: np.ndarray
    pixels: int
    used: int
    iterations: int
    gain: float
    bias: float
    sample: np.ndarray = field(default_factory=lambda: np.zeros((0, 2), np.int64))


def se3_exp(omega: np.ndarray, v: np.ndarray) -> np.ndarray:
    """(4, 4) transform with rotation ``exp([omega]x)`` (Rodrigues) and translation ``v`` (first-order SE(3))."""
    th = float(np.linalg.norm(omega))
    W = np.array([[0.0, -omega[2], omega[1]], [omega[2], 0.0, -omega[0]], [-omega[1], omega[0], 0.0]])
    a, b = (1.0, 0.5) if th < 1e-12 else (np.sin(th) / th, (1.0 - np.cos(th)) / th**2)
    R = np.eye(3) + a * W + b * (W @ W)
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = v
    return T


def _sample(field: np.ndarray, u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Bilinear samples (N,) or (N, C) of an (H, W[, C]) float32 field at pixels (u, v); borders replicated."""
    n = len(u)
    cols = 1024  # cv2.remap needs map sides below 32767
    rows = max(1, -(-n // cols))
    mu = np.zeros(rows * cols, np.float32)
    mv = np.zeros(rows * cols, np.float32)
    mu[:n], mv[:n] = u, v
    out = cv2.remap(field, mu.reshape(rows, cols), mv.reshape(rows, cols), cv2.INTER_LINEAR,
                    borderMode=cv2.BORDER_REPLICATE)  # fmt: skip
    return out.reshape(rows * cols, -1)[:n] if out.ndim == 3 else out.reshape(-1)[:n]


def _box(mask: np.ndarray, pad: int) -> tuple[int, int, int, int]:
    """The box (x0, y0, x1, y1) of a non-empty mask grown by ``pad`` px, clipped to the image."""
    h, w = mask.shape
    x0, y0, x1, y1 = mask_bounds(mask) or (0, 0, w, h)
    return max(0, x0 - pad), max(0, y0 - pad), min(w, x1 + pad), min(h, y1 + pad)


def _median(x: np.ndarray) -> float:
    """``np.median`` of a non-empty 1-D array (the same order statistics and mean), without its overhead."""
    n = len(x)
    h = n // 2
    p = np.partition(x, [h - 1, h, n - 1] if n % 2 == 0 and n > 1 else [h, n - 1])
    if np.isnan(p[-1]):
        return float("nan")
    return float((p[h - 1] + p[h]) / 2) if n % 2 == 0 else float(p[h])


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise cross product of (N, 3) arrays: ``np.cross``'s arithmetic (same values), without its overhead."""
    a0, a1, a2 = a[:, 0], a[:, 1], a[:, 2]
    b0, b1, b2 = b[:, 0], b[:, 1], b[:, 2]
    return np.stack([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0], axis=1)


def _huber_weights(r: np.ndarray, k: float = 1.345) -> np.ndarray:
    """Huber IRLS weights divided by the squared robust scale (1.4826 MAD), so terms of different units add."""
    scale = 1.4826 * _median(np.abs(r - _median(r))) + 1e-9
    return np.minimum(1.0, k * scale / np.maximum(np.abs(r), 1e-12)) / scale**2


def _organised_cloud(depth: np.ndarray, K: Intrinsics, x0: int, y0: int) -> tuple[np.ndarray, np.ndarray]:
    """(h, w, 3) points and unit normals (NaN where invalid) of a depth crop whose top-left pixel is (x0, y0).

    The depth is smoothed (normalised Gaussian, sigma 1 px, valid pixels only) before the normals are taken
    from central differences, so the depth noise does not swamp them. (The arithmetic of ``np.cross`` and
    ``np.linalg.norm`` written out per component: the same float32 values, without their temporaries.)"""
    ok = valid_depth(depth)
    d = np.where(ok, depth, 0.0).astype(np.float32)
    wsum = cv2.GaussianBlur(ok.astype(np.float32), (0, 0), 1.0)
    d = (cv2.GaussianBlur(d, (0, 0), 1.0) / np.maximum(wsum, 1e-6)).astype(np.float32)
    d[~ok] = np.nan
    h, w = d.shape
    # planar components (contiguous rows), interleaved once at the end
    X = ((np.arange(w, dtype=np.float32) + x0) - K.cx) / K.fx * d
    Y = ((((np.arange(h, dtype=np.float32) + y0) - K.cy) / K.fy)[:, None]) * d
    P = cv2.merge([X, Y, d])
    N = np.full((h, w, 3), np.nan, np.float32)
    if h > 2 and w > 2:  # central differences where both exist (the border stays NaN)
        a0, a1, a2 = (c[1:-1, 2:] - c[1:-1, :-2] for c in (X, Y, d))
        b0, b1, b2 = (c[2:, 1:-1] - c[:-2, 1:-1] for c in (X, Y, d))
        n0, n1, n2 = a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0
        length = np.maximum(np.sqrt(n0 * n0 + n1 * n1 + n2 * n2), np.float32(1e-12))
        N[1:-1, 1:-1] = cv2.merge([n0 / length, n1 / length, n2 / length])
    return P, N


def refine_motion_direct(
    gray_a: np.ndarray,
    depth_a: np.ndarray,
    mask_a: np.ndarray,
    gray_b: np.ndarray,
    depth_b: np.ndarray,
    mask_b: np.ndarray,
    K: Intrinsics,
    T_b_a: np.ndarray,
    *,
    sigmas: tuple[float, ...] = (1.5, 0.8),
    iterations: int = 8,
    erode: int = 2,
    geometric_weight: float = 1.0,
    max_pixels: int | None = 2000,
    seed: int = 0,
    support_a: np.ndarray | None = None,
    support_b: np.ndarray | None = None,
    support_weight: float = 1.0,
    support_photometric: float | None = None,
    photometric: float = 1.0,
    stop_rotation: float = 1e-4,
    stop_translation: float = 1e-5,
) -> DirectRefinement:
    """Refine the object motion ``T_b_a`` (a -> b, camera frames, one camera ``K``) on the images themselves.

    Args:
        gray_a, gray_b: (H, W) uint8 or float grey images.
        depth_a, depth_b: (H, W) float depth, metres (NaN/0 invalid).
        mask_a, mask_b: (H, W) bool object masks in a and b.
        K: intrinsics of both images.
        T_b_a: (4, 4) initial motion (e.g. the flow + RANSAC fit); must be within about a pixel.
        sigmas: Gaussian blurs (pixels) of the coarse-to-fine passes.
        iterations: most Gauss-Newton iterations per pass.
        erode: object masks are eroded by this many pixels (the silhouette and occlusion borders mix colours).
        geometric_weight: weight of the point-to-plane term relative to the photometric one (both are
            normalised by their robust scales); 0 = photometric only.
        max_pixels: at most this many object pixels (seeded subset); None = all.
        support_a, support_b: (H, W) bool masks of a region that moves rigidly with the object (the hand holding
            it), or None: their pixels (eroded, outside ``mask_a``, at most ``max_pixels`` more) join both terms
            with their residual weights scaled by ``support_weight``, and count only where they project inside
            ``support_b`` (the object's pixels: inside ``mask_b``). A small weight lets the support decide only
            what the object's own pixels leave unobserved (the turn of a plain ring about its axis).
        support_photometric: the support pixels' factor in the photometric term instead of ``support_weight``
            (None: the same); 0 = the support joins the point-to-plane term only (its grey values are left out,
            also from the photometric term's robust scale): a textureless hand's grey values are its shading,
            which changes as it turns under the lights.
        photometric: the object pixels' factor in the photometric term (0: point-to-plane only).
        stop_rotation, stop_translation: a pass stops when an update turns less than this (rad) and moves less
            than this (m; 0.1 mrad and 0.01 mm by default).

    Returns:
        :class:`DirectRefinement`; ``T_b_a`` is the input unchanged when fewer than 6 pixels can be used.
    """
    ker = np.ones((2 * erode + 1, 2 * erode + 1), np.uint8)
    has_support = support_a is not None and support_b is not None and support_weight > 0
    # everything below happens on the masks' boxes (grown by the crop pad and the erosion), not the whole images:
    # the same pixels, in the same (row-major) order, and the same erosions (a mask pixel's window stays inside)
    pad = int(np.ceil(3 * max(sigmas))) + 2
    grow = pad + max(erode, 0) + 1
    fa = _box(mask_a | support_a if has_support else mask_a, grow)  # type: ignore[operator]
    fb = _box(mask_b | support_b if has_support else mask_b, grow)  # type: ignore[operator]

    def eroded(m: np.ndarray, box: tuple[int, int, int, int]) -> np.ndarray:
        c = m[box[1] : box[3], box[0] : box[2]]
        return cv2.erode(c.astype(np.uint8), ker) > 0 if erode > 0 else c.astype(bool)

    ma, mb = eroded(mask_a, fa), eroded(mask_b, fb)
    vd_a = valid_depth(depth_a[fa[1] : fa[3], fa[0] : fa[2]])
    ma &= vd_a
    M = np.asarray(T_b_a, dtype=np.float64).copy()
    if not has_support and (np.count_nonzero(ma) < 6 or np.count_nonzero(mb) < 6):
        return DirectRefinement(M, int(np.count_nonzero(ma)), 0, 0, 1.0, 0.0)
    rng = np.random.default_rng(seed)
    va, ua = np.nonzero(ma)
    if max_pixels is not None and len(va) > max_pixels:
        keep = np.sort(rng.choice(len(va), size=max_pixels, replace=False))
        va, ua = va[keep], ua[keep]
    n_obj = len(va)
    sa, sb = ma, np.zeros_like(mb)
    if has_support:
        assert support_a is not None and support_b is not None
        sa = eroded(support_a, fa) & ~ma & vd_a
        sb = eroded(support_b, fb) & ~mb
        vs, us = np.nonzero(sa)
        if max_pixels is not None and len(vs) > max_pixels:
            keep = np.sort(rng.choice(len(vs), size=max_pixels, replace=False))
            vs, us = vs[keep], us[keep]
        va, ua = np.concatenate([va, vs]), np.concatenate([ua, us])
        if len(va) < 6:
            return DirectRefinement(M, len(va), 0, 0, 1.0, 0.0)
    va, ua = va + fa[1], ua + fa[0]  # full-image pixels
    pix_w = np.ones(len(va))
    pix_w[n_obj:] = support_weight
    # photometric weights: the support's own factor (0: the support joins the geometric term only)
    pix_p = pix_w.copy()
    pix_p[:n_obj] = photometric
    if support_photometric is not None:
        pix_p[n_obj:] = support_photometric
    photo_all = bool(np.all(pix_p == pix_w))
    X = lift_pixels(np.stack([ua, va], axis=1), depth_a[va, ua], K)
    # work on crops: b's around its mask (the projections must land inside it anyway), a's around its mask
    with_support = n_obj < len(va)
    ax0, ay0, ax1, ay1 = _box(ma | sa if with_support else ma, pad)
    bx0, by0, bx1, by1 = _box(mb | sb if with_support else mb, pad)
    # where each pixel's projection must land: b's object mask (object pixels) or b's support mask (support)
    mb_c = mb[by0:by1, bx0:bx1].astype(np.float32)
    sb_c = sb[by0:by1, bx0:bx1].astype(np.float32)
    ax0, ay0, ax1, ay1 = ax0 + fa[0], ay0 + fa[1], ax1 + fa[0], ay1 + fa[1]  # full-image boxes
    bx0, by0, bx1, by1 = bx0 + fb[0], by0 + fb[1], bx1 + fb[0], by1 + fb[1]
    hb, wb = mb_c.shape
    P, Nrm = _organised_cloud(depth_b[by0:by1, bx0:bx1], K, bx0, by0) if geometric_weight > 0 else (None, None)
    fx, fy, cx, cy = K.fx, K.fy, K.cx - bx0, K.cy - by0  # principal point in b's crop
    gain, bias = 1.0, 0.0
    used, its = 0, 0
    ga = np.asarray(gray_a[ay0:ay1, ax0:ax1], dtype=np.float32)
    gb = np.asarray(gray_b[by0:by1, bx0:bx1], dtype=np.float32)
    for s in sigmas:
        A = cv2.GaussianBlur(ga, (0, 0), s)
        B = cv2.GaussianBlur(gb, (0, 0), s)
        gx = cv2.Sobel(B, cv2.CV_32F, 1, 0, ksize=3) / 8.0
        gy = cv2.Sobel(B, cv2.CV_32F, 0, 1, ksize=3) / 8.0
        # one 4-channel field, sampled once per iteration (cv2.remap gives each channel the same values as alone)
        F = np.dstack([B, gx, gy, mb_c])
        Ia = A[va - ay0, ua - ax0].astype(np.float64)
        for _ in range(iterations):
            its += 1
            Y = np.einsum("ij,nj->ni", M[:3, :3], X) + M[:3, 3]
            z = Y[:, 2]
            u = fx * Y[:, 0] / z + cx
            v = fy * Y[:, 1] / z + cy
            ok = (z > 0) & (u > 1) & (u < wb - 2) & (v > 1) & (v < hb - 2)
            Fs = _sample(F, u, v)
            if with_support:  # support pixels must land inside b's support mask instead
                Fs[n_obj:, 3] = _sample(sb_c, u[n_obj:], v[n_obj:])
            ok &= Fs[:, 3] > 0.99
            used = int(ok.sum())
            if used < 6:
                break
            u, v, Y, z, Iao, Fs, pw = u[ok], v[ok], Y[ok], z[ok], Ia[ok], Fs[ok], pix_w[ok]
            H, g = np.zeros((8, 8)), np.zeros(8)
            ph = slice(None) if photo_all else pix_p[ok] > 0  # the pixels of the photometric term
            Fp, Yp, zp, Iap = Fs[ph], Y[ph], z[ph], Iao[ph]
            if len(zp) >= 6:
                r = Fp[:, 0].astype(np.float64) - (gain * Iap + bias)
                Gx, Gy = Fp[:, 1], Fp[:, 2]
                Jp = np.stack([Gx * fx / zp, Gy * fy / zp, -(Gx * fx * Yp[:, 0] + Gy * fy * Yp[:, 1]) / zp**2], axis=1)
                J = np.empty((len(zp), 8))  # [Y x Jp, Jp, -I_a, -1]: the columns filled in place
                J[:, :3], J[:, 3:6], J[:, 6], J[:, 7] = _cross(Yp, Jp), Jp, -Iap, -1.0
                w = _huber_weights(r) * (pw if photo_all else pix_p[ok][ph])
                Jw = J * w[:, None]
                H = Jw.T @ J
                g = Jw.T @ r
            else:  # no photometric pixels: gain and bias stay
                H[6, 6] = H[7, 7] = 1.0
            if P is not None and Nrm is not None:
                Pb = _sample(P, u, v).astype(np.float64)
                Nb = _sample(Nrm, u, v).astype(np.float64)
                # a point's and a normal's channels are NaN together (_organised_cloud), so one channel tells
                og = np.isfinite(Pb[:, 2]) & np.isfinite(Nb[:, 2])
                n_g = int(np.count_nonzero(og))
                if n_g >= 6:
                    Yg, Ng, Pg, pg = (Y, Nb, Pb, pw) if n_g == used else (Y[og], Nb[og], Pb[og], pw[og])
                    rg = np.einsum("ij,ij->i", Ng, Yg - Pg)
                    Jg = np.empty((n_g, 6))
                    Jg[:, :3], Jg[:, 3:] = _cross(Yg, Ng), Ng
                    wg = _huber_weights(rg) * geometric_weight * pg
                    Jgw = Jg * wg[:, None]
                    H[:6, :6] += Jgw.T @ Jg
                    g[:6] += Jgw.T @ rg
            try:
                dx = -np.linalg.solve(H + 1e-9 * np.trace(H) * np.eye(8), g)
            except np.linalg.LinAlgError:
                break
            M = se3_exp(dx[:3], dx[3:6]) @ M
            gain, bias = gain + float(dx[6]), bias + float(dx[7])
            if np.linalg.norm(dx[:3]) < stop_rotation and np.linalg.norm(dx[3:6]) < stop_translation:
                break
    return DirectRefinement(M, len(va), used, its, gain, bias, np.stack([ua, va], axis=1))


def photometric_agreement(
    gray_a: np.ndarray,
    depth_a: np.ndarray,
    mask_a: np.ndarray,
    gray_b: np.ndarray,
    mask_b: np.ndarray,
    K: Intrinsics,
    motions: list[np.ndarray],
    *,
    margin: float = 5.0,
    sigma: float = 0.8,
    exclude: np.ndarray | None = None,
    min_pixels: int = 100,
) -> tuple[list[float], int]:
    """Held-out check of candidate motions a -> b: correlation of a's interior pixels with b at their projections.

    The direct refinement minimises a Huber-weighted affine photometric + point-to-plane cost near the masks'
    borders too (2 px erosion, blurred images); this score is a different residual on other pixels: pixels of
    a at least ``margin`` px inside ``mask_a`` with valid depth, minus ``exclude`` (the refinement's own
    sample) when at least ``min_pixels`` remain, whose projections land at least ``margin`` px inside
    ``mask_b`` under *every* candidate (one common set, so the scores compare), scored by the Pearson
    correlation of a's and b's grey values (``sigma`` px blur; invariant to a global gain and bias).

    Args:
        gray_a, gray_b: (H, W) grey images; depth_a: (H, W) metres; mask_a, mask_b: (H, W) bool object masks.
        K: intrinsics of both images.
        motions: (4, 4) candidate motions a -> b (camera frames, metres).

    Returns:
        (one correlation per motion, in [-1, 1]; NaN when fewer than 10 pixels are common), pixels used.
    """
    pad = int(np.ceil(3 * sigma)) + 2
    if not mask_a.any() or not mask_b.any():
        return [float("nan")] * len(motions), 0
    ax0, ay0, ax1, ay1 = _box(mask_a, pad)
    bx0, by0, bx1, by1 = _box(mask_b, pad)
    da = cv2.distanceTransform(mask_a[ay0:ay1, ax0:ax1].astype(np.uint8), cv2.DIST_L2, 5)
    db = cv2.distanceTransform(mask_b[by0:by1, bx0:bx1].astype(np.uint8), cv2.DIST_L2, 5)
    sel = (da > margin) & valid_depth(depth_a[ay0:ay1, ax0:ax1])
    if exclude is not None and len(exclude):
        held = sel.copy()
        eu, ev = exclude[:, 0] - ax0, exclude[:, 1] - ay0
        inb = (eu >= 0) & (eu < ax1 - ax0) & (ev >= 0) & (ev < ay1 - ay0)
        held[ev[inb], eu[inb]] = False
        if held.sum() >= min_pixels:
            sel = held
    v, u = np.nonzero(sel)
    if len(v) < 10:
        return [float("nan")] * len(motions), 0
    X = lift_pixels(np.stack([u + ax0, v + ay0], axis=1), depth_a[v + ay0, u + ax0], K)
    A = cv2.GaussianBlur(np.asarray(gray_a[ay0:ay1, ax0:ax1], np.float32), (0, 0), sigma)
    B = cv2.GaussianBlur(np.asarray(gray_b[by0:by1, bx0:bx1], np.float32), (0, 0), sigma)
    ok = np.ones(len(v), bool)
    uvs = []
    hb, wb = db.shape
    for M in motions:
        Y = np.einsum("ij,nj->ni", M[:3, :3], X) + M[:3, 3]
        z = np.maximum(Y[:, 2], 1e-9)
        pu, pv = K.fx * Y[:, 0] / z + K.cx - bx0, K.fy * Y[:, 1] / z + K.cy - by0
        inside = (Y[:, 2] > 0) & (pu >= 0) & (pu <= wb - 1) & (pv >= 0) & (pv <= hb - 1)
        ok &= inside & (_sample(db, pu, pv) > margin)
        uvs.append((pu, pv))
    n = int(ok.sum())
    if n < 10:
        return [float("nan")] * len(motions), n
    ia = A[v[ok], u[ok]].astype(np.float64)
    out = []
    for pu, pv in uvs:
        ib = _sample(B, pu[ok], pv[ok]).astype(np.float64)
        sa, sb = ia.std(), ib.std()
        out.append(float(np.mean((ia - ia.mean()) * (ib - ib.mean())) / (sa * sb)) if sa > 0 and sb > 0 else 0.0)
    return out, n


def motion_change(T1: np.ndarray, T2: np.ndarray, point: np.ndarray) -> tuple[float, float]:
    """(rotation angle rad, displacement m of ``point``) between two motions: how far a refinement moved."""
    p = np.append(np.asarray(point, dtype=np.float64), 1.0)
    return rotation_angle(T1[:3, :3] @ T2[:3, :3].T), float(np.linalg.norm((T1 @ p - T2 @ p)[:3]))
