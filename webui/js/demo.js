// Demo page: the large view with mask overlays and point prompts, the frame strip (bad/good,
// sampled frames), t_start/t_stop, then the extract panel, live scene + robot panel and the viewer.

import { get, loadImage, patch, post } from "./api.js";
import { busy, clearError, h, progressBar, showError } from "./dom.js";
import { frameCount } from "./demos.js";
import { followJob, showJob } from "./jobs.js";
import { MASK_COLORS, MASK_KINDS, frameMaskKinds, invalidateMasks, maskCanvas } from "./masks.js";
import { extractPanel } from "./trajectory.js";
import { robotPanel } from "./robot.js";
import { viewerPanel } from "./viewer.js";

const TILE_W = 128;

export function store(key, value) {
  try {
    if (value === undefined) return JSON.parse(localStorage.getItem(key) || "null");
    if (value === null) localStorage.removeItem(key);
    else localStorage.setItem(key, JSON.stringify(value));
  } catch {
    /* storage unavailable */
  }
  return null;
}

export async function renderDemoPage(root, crumbs, demoId) {
  crumbs.append(h("a", { href: "#/" }, "Demonstrations"), h("span", { class: "sep" }, "›"));
  let demo;
  let frames;
  try {
    [demo, frames] = await Promise.all([get(`demos/${demoId}`), get(`demos/${demoId}/frames`)]);
  } catch (err) {
    showError(err);
    root.append(h("p", {}, h("a", { href: "#/" }, "← back to the demonstrations")));
    return null;
  }
  frames = Array.isArray(frames) ? frames : frames.items || [];
  frames.sort((a, b) => a.index - b.index);
  crumbs.append(h("span", {}, demo.name || `demo ${demo.id}`));

  const base = `demos/${demoId}`;
  const state = {
    current: 0,
    overlays: { object: true, secondary: true, hand: true },
    promptKind: "object",
    positive: true,
    prompts: [], // {frame, kind, x, y, positive}
    sampled: new Set(),
    segmenting: false,
    pending: false,
  };
  const frameByIndex = () => new Map(frames.map((f) => [f.index, f]));
  let byIndex = frameByIndex();
  // Masks are re-fetched after a re-segmentation: the counter busts the HTTP and canvas caches.
  let maskEpoch = 0;
  const maskVersion = (f, kind) => {
    const m = f && f.masks;
    const e = Array.isArray(m) ? m.find((x) => x && typeof x === "object" && x.kind === kind) : null;
    return `${maskEpoch}${e && e.source ? e.source : ""}`;
  };
  const maskPath = (i, kind) => {
    const f = byIndex.get(i);
    const e = f && Array.isArray(f.masks) ? f.masks.find((x) => x && x.kind === kind) : null;
    const path = e && e.url ? e.url : `${base}/frames/${i}/masks/${kind}`;
    return `${path}${path.includes("?") ? "&" : "?"}v=${maskEpoch}`;
  };
  const intr = demo.intrinsics || {};
  const W = intr.width || demo.width || 640;
  const H = intr.height || demo.height || 480;

  // ---- header: name, sizes, t_start / t_stop ----------------------------------------------
  const tStart = h("input", { type: "number", min: "0", max: String(frames.length - 1), step: "1", id: "t-start", "data-testid": "t-start" });
  const tStop = h("input", { type: "number", min: "0", max: String(frames.length - 1), step: "1", id: "t-stop", "data-testid": "t-stop" });
  tStart.value = demo.t_start ?? "";
  tStop.value = demo.t_stop ?? "";
  const saveTimes = h("button", { type: "button", "data-testid": "save-times" }, "Save timing");
  saveTimes.addEventListener("click", () =>
    busy(saveTimes, async () => {
      const body = {
        t_start: tStart.value === "" ? null : Number(tStart.value),
        t_stop: tStop.value === "" ? null : Number(tStop.value),
      };
      Object.assign(demo, await patch(base, body)); // in place: the panels hold this object
      tStart.value = demo.t_start ?? "";
      tStop.value = demo.t_stop ?? "";
      refreshTiles();
      saveTimes.textContent = "Saved";
      setTimeout(() => (saveTimes.textContent = "Save timing"), 1200);
    }),
  );
  const setFromCurrent = (input) =>
    h("button", { type: "button", class: "ghost small", title: "Use the selected frame", onclick: () => (input.value = state.current) }, "← current");
  const head = h(
    "section",
    { class: "card demo-head" },
    h("div", { class: "title-row" }, h("h1", {}, demo.name || `Demo ${demo.id}`), demo.task ? h("span", { class: "pill" }, demo.task) : null,
    h(
      "span",
      { class: "muted" },
      `${frameCount(demo)} frames · ${W}×${H} px`,
      demo.layout ? ` · layout ${demo.layout}` : "",
      intr.fx ? ` · fx ${Number(intr.fx).toFixed(1)} fy ${Number(intr.fy).toFixed(1)}` : "",
    ),
    h("span", { class: "spacer" }),
    h(
      "div",
      { class: "timing" },
      h("label", { for: "t-start" }, "t_start (grasp)"),
      tStart,
      setFromCurrent(tStart),
      h("label", { for: "t-stop" }, "t_stop (release)"),
      tStop,
      setFromCurrent(tStop),
      saveTimes,
    ),
    ),
  );

  // ---- large view ---------------------------------------------------------------------------
  const canvas = h("canvas", { class: "large-view", "data-testid": "large-view", width: W, height: H });
  const ctx = canvas.getContext("2d");
  canvas.style.maxWidth = `${Math.round((340 * W) / H)}px`; // at most 340 px tall, aspect kept
  const frameInfo = h("div", { class: "frame-info" });
  const overlayToggles = MASK_KINDS.map((kind) => {
    const cb = h("input", { type: "checkbox", checked: true, "data-testid": `overlay-${kind}` });
    cb.addEventListener("change", () => {
      state.overlays[kind] = cb.checked;
      drawLarge();
      refreshTiles(true);
    });
    const [r, g, b] = MASK_COLORS[kind];
    return h("label", { class: "toggle" }, cb, h("span", { class: "swatch", style: `background: rgb(${r},${g},${b})` }), kind);
  });
  const kindSel = h("select", { "data-testid": "prompt-kind" }, h("option", { value: "object" }, "object"), h("option", { value: "secondary" }, "secondary"));
  kindSel.addEventListener("change", () => (state.promptKind = kindSel.value));
  const polarity = h(
    "select",
    { "data-testid": "prompt-polarity", title: "Shift-click adds the opposite" },
    h("option", { value: "pos" }, "positive (+)"),
    h("option", { value: "neg" }, "negative (−)"),
  );
  polarity.addEventListener("change", () => (state.positive = polarity.value === "pos"));
  const clearPrompts = h("button", { type: "button", class: "ghost small" }, "Clear prompts");
  clearPrompts.addEventListener("click", () => {
    state.prompts = state.prompts.filter((p) => p.frame !== state.current);
    drawLarge();
  });
  const segBar = progressBar("segment-progress");

  let drawToken = 0;
  async function drawLarge() {
    const token = ++drawToken;
    const i = state.current;
    const f = byIndex.get(i);
    let img;
    try {
      img = await loadImage((f && f.rgb_url) || `${base}/frames/${i}/rgb`);
    } catch (err) {
      showError(err);
      return;
    }
    if (token !== drawToken) return;
    if (canvas.width !== img.naturalWidth || canvas.height !== img.naturalHeight) {
      canvas.width = img.naturalWidth;
      canvas.height = img.naturalHeight;
    }
    const layers = [];
    for (const kind of frameMaskKinds(f)) {
      if (!state.overlays[kind]) continue;
      layers.push(maskCanvas(maskPath(i, kind), kind).catch(() => null));
    }
    const overlays = await Promise.all(layers);
    if (token !== drawToken) return;
    ctx.drawImage(img, 0, 0);
    for (const o of overlays) if (o) ctx.drawImage(o, 0, 0, canvas.width, canvas.height);
    const rad = Math.max(5, canvas.width / 110);
    for (const p of state.prompts.filter((q) => q.frame === i)) {
      ctx.beginPath();
      ctx.arc(p.x, p.y, rad, 0, 2 * Math.PI);
      ctx.fillStyle = p.positive ? "#22c55e" : "#ef4444";
      ctx.fill();
      ctx.lineWidth = 2;
      ctx.strokeStyle = p.kind === "object" ? "#1d4ed8" : "#a16207";
      ctx.stroke();
      ctx.fillStyle = "#fff";
      ctx.font = `bold ${Math.round(rad * 1.6)}px sans-serif`;
      ctx.textAlign = "center";
      ctx.textBaseline = "middle";
      ctx.fillText(p.positive ? "+" : "−", p.x, p.y + 0.5);
    }
    if (f && f.bad) {
      ctx.strokeStyle = "#dc2626";
      ctx.lineWidth = Math.max(4, canvas.width / 120);
      ctx.strokeRect(2, 2, canvas.width - 4, canvas.height - 4);
    }
    const kinds = frameMaskKinds(f);
    frameInfo.replaceChildren(
      ...[
      h("strong", {}, `Frame ${i}`),
      ` / ${frames.length - 1}`,
      f && f.bad ? h("span", { class: "pill bad" }, "bad") : h("span", { class: "pill good" }, "good"),
      state.sampled.has(i) ? h("span", { class: "pill sampled" }, "sampled") : null,
      h("span", { class: "muted" }, kinds.length ? ` masks: ${kinds.join(", ")}` : " no masks"),
      h("span", { class: "muted hint" }, " ←/→ move · b bad/good · click the image to add a prompt"),
      ].filter(Boolean),
    );
  }

  async function resegment() {
    if (state.segmenting) {
      state.pending = true;
      return;
    }
    state.segmenting = true;
    const frame = state.current;
    const prompts = state.prompts
      .filter((p) => p.frame === frame)
      .map((p) => ({ frame: p.frame, kind: p.kind, x: Math.round(p.x), y: Math.round(p.y), positive: p.positive }));
    try {
      clearError();
      const job = await post(`${base}/segment`, { frames: [frame], points: prompts });
      await followJob(job, (j) => showJob(segBar, j));
      invalidateMasks("");
      maskEpoch += 1;
      await reloadFrames();
    } catch (err) {
      showError(err);
    } finally {
      state.segmenting = false;
      if (state.pending) {
        state.pending = false;
        resegment();
      }
    }
  }

  // A click -> a prompt at that image pixel; the canvas' outer edge maps to the last pixel, not past
  // it (the server refuses points off the image).
  function addPrompt(ev, positive) {
    const r = canvas.getBoundingClientRect();
    const at = (client, origin, size, pixels) => Math.min(pixels - 1, Math.max(0, ((client - origin) / size) * pixels));
    const x = at(ev.clientX, r.left, r.width, canvas.width);
    const y = at(ev.clientY, r.top, r.height, canvas.height);
    state.prompts.push({ frame: state.current, kind: state.promptKind, x, y, positive });
    drawLarge();
    resegment();
  }
  canvas.addEventListener("click", (ev) => addPrompt(ev, ev.shiftKey ? !state.positive : state.positive));
  canvas.addEventListener("contextmenu", (ev) => {
    // Right-click: a negative prompt.
    ev.preventDefault();
    addPrompt(ev, false);
  });

  const prevBtn = h("button", { type: "button", class: "ghost", title: "Previous frame (←)", onclick: () => select(state.current - 1) }, "◀");
  const nextBtn = h("button", { type: "button", class: "ghost", title: "Next frame (→)", onclick: () => select(state.current + 1) }, "▶");
  const badBtn = h("button", { type: "button", "data-testid": "current-bad-toggle", title: "Mark the selected frame bad/good (b)", onclick: () => toggleBad(state.current) }, "Toggle bad (b)");
  const largeCard = h(
    "section",
    { class: "card large-card" },
    h("div", { class: "toolbar" }, prevBtn, nextBtn, badBtn, h("span", { class: "spacer" }), ...overlayToggles),
    canvas,
    frameInfo,
    h(
      "div",
      { class: "toolbar prompts" },
      h("span", {}, "Prompt:"),
      kindSel,
      polarity,
      clearPrompts,
      h("span", { class: "muted" }, "a click re-runs segmentation for this frame"),
    ),
    segBar,
  );

  // ---- frame strip --------------------------------------------------------------------------
  const strip = h("div", { class: "strip", "data-testid": "frame-strip", tabindex: "0" });
  const tiles = new Map();
  const observer = new IntersectionObserver(
    (entries) => {
      for (const e of entries) if (e.isIntersecting) drawTile(Number(e.target.dataset.index));
    },
    { root: strip, rootMargin: "0px 400px" },
  );
  const tileDrawn = new Map(); // index -> key of what was drawn

  function tileKey(i) {
    const f = byIndex.get(i);
    return `${frameMaskKinds(f)
      .filter((k) => state.overlays[k])
      .map((k) => k + maskVersion(f, k))
      .join(",")}`;
  }

  async function drawTile(i) {
    const tile = tiles.get(i);
    if (!tile) return;
    const key = tileKey(i);
    if (tileDrawn.get(i) === key) return;
    tileDrawn.set(i, key);
    const c = tile.querySelector("canvas");
    const g = c.getContext("2d");
    try {
      const f = byIndex.get(i);
      const img = await loadImage((f && f.thumbnail_url) || `${base}/frames/${i}/thumbnail`);
      const layers = await Promise.all(
        frameMaskKinds(f)
          .filter((k) => state.overlays[k])
          .map((k) => maskCanvas(maskPath(i, k), k).catch(() => null)),
      );
      c.width = TILE_W;
      c.height = Math.round((TILE_W * img.naturalHeight) / img.naturalWidth);
      g.drawImage(img, 0, 0, c.width, c.height);
      for (const o of layers) if (o) g.drawImage(o, 0, 0, c.width, c.height);
    } catch (err) {
      tileDrawn.delete(i);
      showError(err);
    }
  }

  function decorate(tile, i) {
    const f = byIndex.get(i) || {};
    const ts = demo.t_start;
    const te = demo.t_stop;
    tile.classList.toggle("bad", !!f.bad);
    tile.classList.toggle("sampled", state.sampled.has(i));
    tile.classList.toggle("current", i === state.current);
    tile.classList.toggle("grasp", ts !== null && ts !== undefined && te !== null && te !== undefined && i >= ts && i <= te);
    tile.dataset.bad = f.bad ? "true" : "false";
    const btn = tile.querySelector("button");
    btn.textContent = f.bad ? "bad ✕" : "good ✓";
    btn.setAttribute("aria-pressed", f.bad ? "true" : "false");
    btn.title = f.bad ? "Marked bad: click to mark good" : "Click to mark this frame bad";
    tile.setAttribute("aria-selected", i === state.current ? "true" : "false");
  }

  function refreshTiles(redraw = false) {
    for (const [i, tile] of tiles) {
      decorate(tile, i);
      if (redraw) tileDrawn.delete(i);
    }
    if (redraw) for (const tile of tiles.values()) observer.unobserve(tile), observer.observe(tile);
  }

  for (const f of frames) {
    const i = f.index;
    const toggle = h("button", { type: "button", class: "bad-toggle", "data-testid": "frame-bad-toggle" });
    toggle.addEventListener("click", (ev) => {
      ev.stopPropagation();
      toggleBad(i);
    });
    const tile = h(
      "div",
      { class: "tile", "data-testid": "frame-tile", dataset: { index: i }, role: "option" },
      h("canvas", { width: TILE_W, height: Math.round((TILE_W * H) / W) }),
      h("span", { class: "idx" }, i),
      toggle,
    );
    tile.addEventListener("click", () => select(i));
    tiles.set(i, tile);
    decorate(tile, i);
    strip.append(tile);
    observer.observe(tile);
  }

  function select(i) {
    if (!frames.length) return;
    const n = frames[frames.length - 1].index;
    const j = Math.max(frames[0].index, Math.min(n, i));
    const prev = state.current;
    state.current = j;
    if (tiles.get(prev)) decorate(tiles.get(prev), prev);
    if (tiles.get(j)) {
      const tile = tiles.get(j);
      decorate(tile, j);
      // Keep the tile in view inside the strip without scrolling the page.
      const left = tile.offsetLeft - strip.offsetLeft;
      if (left < strip.scrollLeft) strip.scrollLeft = left - 8;
      else if (left + tile.offsetWidth > strip.scrollLeft + strip.clientWidth) strip.scrollLeft = left + tile.offsetWidth - strip.clientWidth + 8;
    }
    drawLarge();
  }

  async function toggleBad(i) {
    const f = byIndex.get(i);
    if (!f) return;
    try {
      clearError();
      const upd = await patch(`${base}/frames/${i}`, { bad: !f.bad });
      Object.assign(f, upd && typeof upd === "object" ? upd : { bad: !f.bad });
      decorate(tiles.get(i), i);
      if (i === state.current) drawLarge();
    } catch (err) {
      showError(err);
    }
  }

  async function reloadFrames() {
    const fr = await get(`${base}/frames`);
    frames = (Array.isArray(fr) ? fr : fr.items || []).sort((a, b) => a.index - b.index);
    byIndex = frameByIndex();
    refreshTiles(true);
    drawLarge();
  }

  const onKey = (ev) => {
    const t = ev.target;
    if (t && (t.tagName === "INPUT" || t.tagName === "SELECT" || t.tagName === "TEXTAREA" || t.isContentEditable)) return;
    if (ev.ctrlKey || ev.metaKey || ev.altKey) return;
    if (ev.key === "ArrowLeft") {
      ev.preventDefault();
      select(state.current - 1);
    } else if (ev.key === "ArrowRight") {
      ev.preventDefault();
      select(state.current + 1);
    } else if (ev.key === "b" || ev.key === "B") {
      ev.preventDefault();
      toggleBad(state.current);
    }
  };
  document.addEventListener("keydown", onKey);

  const legend = h(
    "div",
    { class: "legend-row muted" },
    h("span", { class: "lg lg-sampled" }, "sampled for the trajectory"),
    h("span", { class: "lg lg-bad" }, "bad (excluded)"),
    h("span", { class: "lg lg-grasp" }, "t_start … t_stop"),
  );
  const stripCard = h("section", { class: "card strip-card" }, h("div", { class: "card-head" }, h("h2", {}, `Frames (${frames.length})`), legend), strip);

  // ---- side panels ----------------------------------------------------------------------------
  const ctxShared = {
    demoId,
    demo,
    store,
    badFrames: () => frames.filter((f) => f.bad).map((f) => f.index),
    selectFrame: (i) => select(i),
    onTrajectory: (traj) => {
      state.sampled = new Set((traj && traj.document && traj.document.frames) || []);
      refreshTiles();
      drawLarge();
      if (robotRef) robotRef.onTrajectory();
    },
  };
  let robotRef = null;
  const extract = extractPanel(ctxShared);
  const robot = robotPanel({ ...ctxShared, getTrajectory: () => extract.current() });
  robotRef = robot;
  const viewer = viewerPanel();

  root.append(
    head,
    stripCard,
    h("div", { class: "demo-grid" }, h("div", { class: "col-main" }, largeCard), h("div", { class: "col-side" }, extract.el, robot.el)),
    viewer.el,
  );
  if (frames.length) select(frames[0].index);
  extract.restore();
  robot.restore();

  return () => {
    document.removeEventListener("keydown", onKey);
    observer.disconnect();
    extract.dispose && extract.dispose();
  };
}
