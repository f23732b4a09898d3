// Mask overlays: binary mask PNGs from GET /demos/{id}/frames/{i}/masks/{kind}, colourised on a
// canvas (any non-zero pixel is "in the mask", so 0/1 and 0/255 PNGs both work).

import { loadImage } from "./api.js";

export const MASK_KINDS = ["object", "secondary", "hand"];
export const MASK_COLORS = {
  object: [37, 99, 235], // blue
  secondary: [234, 179, 8], // amber
  hand: [219, 39, 119], // magenta
};

// url -> Promise<HTMLCanvasElement> (colourised, full resolution), least recently used first; bounded
// because a 300-frame demo has up to 900 masks of 1.2 MB each as RGBA.
const cache = new Map();
const CACHE_MAX = 96;

/** Which mask kinds a frame record says exist (tolerates list of kinds, list of objects, or a map). */
export function frameMaskKinds(frame) {
  const m = frame && (frame.masks ?? frame.mask_kinds);
  if (!m) return [];
  if (Array.isArray(m)) return m.map((x) => (typeof x === "string" ? x : x && x.kind)).filter(Boolean);
  if (typeof m === "object") return Object.keys(m).filter((k) => m[k]);
  return [];
}

/** A colourised RGBA canvas of one mask (alpha 0 outside). */
export function maskCanvas(path, kind) {
  if (cache.has(path)) {
    const hit = cache.get(path);
    cache.delete(path); // refresh its place in the LRU order
    cache.set(path, hit);
    return hit;
  }
  const p = loadImage(path).then((img) => {
    const c = document.createElement("canvas");
    c.width = img.naturalWidth;
    c.height = img.naturalHeight;
    const ctx = c.getContext("2d", { willReadFrequently: true });
    ctx.drawImage(img, 0, 0);
    const data = ctx.getImageData(0, 0, c.width, c.height);
    const px = data.data;
    const w = c.width;
    const h = c.height;
    const inside = new Uint8Array(w * h);
    for (let i = 0, j = 0; i < px.length; i += 4, j++) {
      inside[j] = px[i + 3] > 0 && (px[i] > 0 || px[i + 1] > 0 || px[i + 2] > 0) ? 1 : 0;
    }
    const [r, g, b] = MASK_COLORS[kind] || [255, 0, 0];
    for (let y = 0, j = 0; y < h; y++) {
      for (let x = 0; x < w; x++, j++) {
        const i = j * 4;
        px[i] = r;
        px[i + 1] = g;
        px[i + 2] = b;
        if (!inside[j]) {
          px[i + 3] = 0;
          continue;
        }
        // The outline (a 4-neighbour outside the mask) is opaque, the inside translucent.
        const edge = x === 0 || y === 0 || x === w - 1 || y === h - 1 || !inside[j - 1] || !inside[j + 1] || !inside[j - w] || !inside[j + w];
        px[i + 3] = edge ? 255 : 120;
      }
    }
    ctx.putImageData(data, 0, 0);
    return c;
  });
  cache.set(path, p);
  while (cache.size > CACHE_MAX) cache.delete(cache.keys().next().value);
  p.catch(() => cache.delete(path));
  return p;
}

/** Forget cached masks whose path starts with prefix (after a re-segmentation). */
export function invalidateMasks(prefix) {
  for (const k of [...cache.keys()]) if (k.startsWith(prefix)) cache.delete(k);
}
