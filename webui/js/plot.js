// The trajectory plot, drawn as inline SVG: object translation (cm, relative to the first sampled
// frame) and rotation (degrees, axis-angle components and total angle relative to the first frame)
// against the frame index, weak steps shaded.

const NS = "http://www.w3.org/2000/svg";
const COLORS = { x: "#dc2626", y: "#16a34a", z: "#2563eb", angle: "#111827" };

function s(tag, attrs = {}, text) {
  const el = document.createElementNS(NS, tag);
  for (const [k, v] of Object.entries(attrs)) el.setAttribute(k, String(v));
  if (text !== undefined) el.textContent = text;
  return el;
}

const matmul3 = (A, B) => A.map((r, i) => [0, 1, 2].map((j) => r[0] * B[0][j] + r[1] * B[1][j] + r[2] * B[2][j]));
const transpose3 = (A) => [0, 1, 2].map((i) => [0, 1, 2].map((j) => A[j][i]));

/** Axis-angle vector (radians) of a 3x3 rotation matrix. */
export function rotationVector(R) {
  const c = Math.max(-1, Math.min(1, (R[0][0] + R[1][1] + R[2][2] - 1) / 2));
  const angle = Math.acos(c);
  const v = [R[2][1] - R[1][2], R[0][2] - R[2][0], R[1][0] - R[0][1]];
  const n = Math.hypot(...v);
  if (angle < 1e-9 || n < 1e-12) return [0, 0, 0];
  if (Math.PI - angle < 1e-6) {
    // Near 180 degrees: take the axis from the diagonal.
    const ax = [0, 1, 2].map((i) => Math.sqrt(Math.max(0, (R[i][i] + 1) / 2)));
    return ax.map((a) => a * angle);
  }
  return v.map((x) => (x / n) * angle);
}

/** Series derived from the TRAJ document's T_cam_object (4x4 nested lists). */
export function trajectorySeries(doc) {
  const T = doc.T_cam_object;
  const R0 = T[0].slice(0, 3).map((r) => r.slice(0, 3));
  const p0 = T[0].slice(0, 3).map((r) => r[3]);
  const out = { frames: doc.frames, x: [], y: [], z: [], rx: [], ry: [], rz: [], angle: [] };
  for (const M of T) {
    const R = M.slice(0, 3).map((r) => r.slice(0, 3));
    const p = M.slice(0, 3).map((r) => r[3]);
    out.x.push((p[0] - p0[0]) * 100);
    out.y.push((p[1] - p0[1]) * 100);
    out.z.push((p[2] - p0[2]) * 100);
    const rv = rotationVector(matmul3(R, transpose3(R0))).map((a) => (a * 180) / Math.PI);
    out.rx.push(rv[0]);
    out.ry.push(rv[1]);
    out.rz.push(rv[2]);
    out.angle.push(Math.hypot(...rv));
  }
  return out;
}

function niceRange(values) {
  let lo = Math.min(...values);
  let hi = Math.max(...values);
  if (!Number.isFinite(lo) || !Number.isFinite(hi)) return [-1, 1];
  if (hi - lo < 1e-6) {
    lo -= 1;
    hi += 1;
  }
  const pad = (hi - lo) * 0.08;
  return [lo - pad, hi + pad];
}

function panel(svg, { x0, y0, w, h, frames, series, title, unit, weak }) {
  const all = series.flatMap((sr) => sr.values);
  const [lo, hi] = niceRange(all);
  const f0 = frames[0];
  const f1 = frames[frames.length - 1] === f0 ? f0 + 1 : frames[frames.length - 1];
  const X = (f) => x0 + ((f - f0) / (f1 - f0)) * w;
  const Y = (v) => y0 + h - ((v - lo) / (hi - lo)) * h;
  const g = s("g", { class: "panel" });
  g.append(s("rect", { x: x0, y: y0, width: w, height: h, fill: "#fff", stroke: "#d1d5db" }));
  // Weak steps: shade the interval frames[t]..frames[t+1].
  weak.forEach((isWeak, t) => {
    if (!isWeak) return;
    g.append(
      s("rect", {
        class: "weak-step",
        x: X(frames[t]),
        y: y0,
        width: Math.max(2, X(frames[t + 1]) - X(frames[t])),
        height: h,
        fill: "#fecaca",
        opacity: 0.7,
      }),
    );
  });
  // Grid and tick labels.
  for (let k = 0; k <= 4; k++) {
    const v = lo + ((hi - lo) * k) / 4;
    g.append(s("line", { x1: x0, x2: x0 + w, y1: Y(v), y2: Y(v), stroke: "#eef0f3" }));
    g.append(s("text", { x: x0 - 6, y: Y(v) + 4, "text-anchor": "end", class: "tick" }, v.toFixed(1)));
  }
  const nx = Math.min(8, frames.length);
  for (let k = 0; k < nx; k++) {
    const f = Math.round(f0 + ((f1 - f0) * k) / Math.max(1, nx - 1));
    g.append(s("text", { x: X(f), y: y0 + h + 14, "text-anchor": "middle", class: "tick" }, f));
  }
  if (lo < 0 && hi > 0) g.append(s("line", { x1: x0, x2: x0 + w, y1: Y(0), y2: Y(0), stroke: "#9ca3af" }));
  g.append(s("text", { x: x0, y: y0 - 6, class: "panel-title" }, `${title} [${unit}]`));
  let lx = x0 + w;
  for (const sr of [...series].reverse()) {
    const pts = sr.values.map((v, i) => `${X(frames[i]).toFixed(1)},${Y(v).toFixed(1)}`).join(" ");
    g.append(s("polyline", { points: pts, fill: "none", stroke: sr.color, "stroke-width": sr.width || 1.8, class: `series series-${sr.name}` }));
    for (let i = 0; i < sr.values.length; i++) {
      g.append(s("circle", { cx: X(frames[i]), cy: Y(sr.values[i]), r: 2, fill: sr.color }));
    }
    lx -= 8 + sr.label.length * 7;
    g.append(s("text", { x: lx, y: y0 - 6, fill: sr.color, class: "legend" }, sr.label));
  }
  svg.append(g);
}

/** Build the <svg data-testid="trajectory-plot"> for a TRAJ document. */
export function trajectoryPlot(doc, { width = 560, height = 360, onFrame = null } = {}) {
  const ser = trajectorySeries(doc);
  const weak = (doc.steps || []).map((st) => !!st.weak);
  const svg = s("svg", {
    "data-testid": "trajectory-plot",
    viewBox: `0 0 ${width} ${height}`,
    width: "100%",
    role: "img",
    "aria-label": "Object translation and rotation over the sampled frames",
  });
  const left = 48;
  const w = width - left - 12;
  const ph = (height - 24 - 3 * 26) / 2;
  panel(svg, {
    x0: left,
    y0: 24,
    w,
    h: ph,
    frames: ser.frames,
    weak,
    title: "translation from start",
    unit: "cm",
    series: [
      { name: "x", label: "x", values: ser.x, color: COLORS.x },
      { name: "y", label: "y", values: ser.y, color: COLORS.y },
      { name: "z", label: "z", values: ser.z, color: COLORS.z },
    ],
  });
  panel(svg, {
    x0: left,
    y0: 24 + ph + 44,
    w,
    h: ph,
    frames: ser.frames,
    weak,
    title: "rotation from start (axis-angle)",
    unit: "deg",
    series: [
      { name: "rx", label: "rx", values: ser.rx, color: COLORS.x },
      { name: "ry", label: "ry", values: ser.ry, color: COLORS.y },
      { name: "rz", label: "rz", values: ser.rz, color: COLORS.z },
      { name: "angle", label: "|r|", values: ser.angle, color: COLORS.angle, width: 2.4 },
    ],
  });
  svg.append(s("text", { x: left + w / 2, y: height - 4, "text-anchor": "middle", class: "tick" }, "frame"));
  // One invisible column per sampled frame: hovering names it, a click selects it (onFrame).
  const f0 = ser.frames[0];
  const f1 = ser.frames[ser.frames.length - 1] === f0 ? f0 + 1 : ser.frames[ser.frames.length - 1];
  const X = (f) => left + ((f - f0) / (f1 - f0)) * w;
  ser.frames.forEach((f, i) => {
    const prev = i > 0 ? (X(ser.frames[i - 1]) + X(f)) / 2 : left;
    const next = i < ser.frames.length - 1 ? (X(ser.frames[i + 1]) + X(f)) / 2 : left + w;
    const col = s("rect", { x: prev, y: 24, width: Math.max(1, next - prev), height: height - 48, fill: "transparent", class: "frame-hit", "data-frame": f });
    col.append(s("title", {}, `frame ${f}: x ${ser.x[i].toFixed(1)} y ${ser.y[i].toFixed(1)} z ${ser.z[i].toFixed(1)} cm, ${ser.angle[i].toFixed(1)}°`));
    if (onFrame) col.addEventListener("click", () => onFrame(f));
    svg.append(col);
  });
  return svg;
}
