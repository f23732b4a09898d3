// Extract panel: the Extract button, the job's live progress, then the trajectory: per-step
// inliers and RMSE, the translation/rotation plot and warnings on weak steps.

import { get, post } from "./api.js";
import { busy, fill, fmt, h, progressBar, warningList } from "./dom.js";
import { followJob, showJob } from "./jobs.js";
import { trajectoryPlot } from "./plot.js";

export const METHODS = [
  ["dis", "DIS optical flow (default)"],
  ["xfeat", "XFeat"],
  ["sift", "SIFT"],
  ["xfeat-lighterglue", "XFeat + LighterGlue"],
];

/** The id at the end of a result_url such as /api/v1/trajectories/7. */
export function resultId(job) {
  if (job.result_id !== undefined && job.result_id !== null) return job.result_id;
  const m = String(job.result_url || "").match(/(\d+)\/?$/);
  return m ? Number(m[1]) : null;
}

export function extractPanel(ctx) {
  let current = null;
  const method = h("select", { "data-testid": "extract-method" }, ...METHODS.map(([v, t]) => h("option", { value: v }, t)));
  const nFrames = h("input", {
    type: "number",
    min: "2",
    step: "1",
    placeholder: "11",
    class: "seed",
    "data-testid": "extract-frames",
    title: "how many frames to sample between t_start and t_stop (the paper uses 11)",
  });
  const masked = h("input", { type: "checkbox", checked: true, "data-testid": "extract-masked" });
  // Fast demonstrations (like the rendered ones) track better frame by frame on whole images.
  const everyFrame = h("button", {
    type: "button",
    class: "ghost small",
    title: "sample every frame from t_start to t_stop and track on whole images",
    onclick: () => {
      const d = ctx.demo;
      if (d.t_start !== null && d.t_start !== undefined && d.t_stop !== null && d.t_stop !== undefined) {
        nFrames.value = String(Math.max(2, d.t_stop - d.t_start + 1));
      }
      masked.checked = false;
    },
  }, "every frame");
  const button = h("button", { type: "button", class: "primary", "data-testid": "extract-button" }, "Extract trajectory");
  const bar = progressBar("job-progress");
  const out = h("div", { class: "traj-out" });

  function render(traj) {
    const doc = traj.document;
    const steps = doc.steps || [];
    const weak = steps.map((s, t) => (s.weak ? t : -1)).filter((t) => t >= 0);
    const warnings = [];
    for (const t of weak) {
      const s = steps[t];
      warnings.push(`weak step ${t} (frames ${doc.frames[t]}→${doc.frames[t + 1]}): ${s.inliers} inliers of ${s.correspondences}, RMSE ${fmt(s.rmse * 1000, 1)} mm`);
    }
    warnings.push(...(doc.warnings || []));
    const meanIn = steps.length ? steps.reduce((a, s) => a + s.inliers, 0) / steps.length : 0;
    const meanRmse = steps.length ? steps.reduce((a, s) => a + s.rmse, 0) / steps.length : 0;
    const total = Object.values(doc.timings || {}).reduce((a, b) => a + Number(b || 0), 0);
    const rows = steps.map((s, t) =>
      h(
        "tr",
        { class: s.weak ? "weak" : "" , "data-testid": "traj-step"},
        h("td", { class: "num" }, t),
        h("td", {}, `${doc.frames[t]}→${doc.frames[t + 1]}`),
        h("td", { class: "num" }, s.correspondences),
        h("td", { class: "num" }, s.inliers),
        h("td", { class: "num" }, fmt(s.inlier_ratio, 2)),
        h("td", { class: "num" }, fmt(s.rmse * 1000, 2)),
        h("td", {}, s.weak ? "weak" : ""),
      ),
    );
    fill(out,
      h(
        "p",
        { class: "traj-summary" },
        h("strong", {}, `Trajectory ${traj.id}`),
        ` · ${doc.method || traj.method} · ${doc.frames.length} sampled frames · mean ${fmt(meanIn, 0)} inliers · mean RMSE ${fmt(meanRmse * 1000, 2)} mm`,
        total ? ` · ${fmt(total, 1)} s` : "",
        doc.hand_in_object ? ` · hand at (${doc.hand_in_object.map((v) => fmt(v * 100, 1)).join(", ")}) cm in the object frame` : "",
      ),
      warnings.length
        ? warningList(warnings, { testid: "traj-warnings" })
        : h("p", { class: "ok" }, "No weak steps."),
      trajectoryPlot(doc, { onFrame: ctx.selectFrame }),
      h(
        "details",
        { class: "steps", open: steps.length <= 12 },
        h("summary", {}, `Per-step inliers and RMSE (${steps.length} steps)`),
        h(
          "table",
          { class: "steps-table" },
          h("thead", {}, h("tr", {}, ...["step", "frames", "corr.", "inliers", "ratio", "RMSE mm", ""].map((x) => h("th", {}, x)))),
          h("tbody", {}, ...rows),
        ),
      ),
    );
  }

  function setTrajectory(traj) {
    current = traj;
    if (traj) render(traj);
    else fill(out);
    ctx.onTrajectory(traj);
  }

  button.addEventListener("click", () =>
    busy(button, async () => {
      const options = {};
      if (nFrames.value !== "") options.frames = Number(nFrames.value);
      if (!masked.checked) options.mask_images = false;
      const job = await post(`demos/${ctx.demoId}/extract`, { method: method.value, options });
      const done = await followJob(job, (j) => showJob(bar, j));
      const id = resultId(done);
      setTrajectory(await get(done.result_url && done.result_url.startsWith("/") ? done.result_url : `trajectories/${id}`));
    }),
  );

  async function restore() {
    // The latest trajectory of this demo (the list is oldest first).
    try {
      const list = await get(`demos/${ctx.demoId}/trajectories`);
      const items = Array.isArray(list) ? list : list.items || [];
      if (items.length) setTrajectory(items[items.length - 1]);
    } catch {
      /* none yet */
    }
  }

  const el = h(
    "section",
    { class: "card extract-card" },
    h("h2", {}, "Trajectory"),
    h(
      "div",
      { class: "toolbar" },
      method,
      h("label", { title: nFrames.title }, "frames ", nFrames),
      h("label", { class: "toggle", title: "track on images masked to the object (off: whole images)" }, masked, "masked"),
      everyFrame,
      button,
    ),
    h(
      "p",
      { class: "muted small" },
      "Bad frames are skipped when sampling frames. If tracking fails on a fast demonstration, try “every frame”.",
    ),
    bar,
    out,
  );
  return { el, current: () => current, restore };
}
