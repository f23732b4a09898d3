// Live scene, warp and run-on-robot panel: upload a live RGB-D observation or generate a
// simulated one, warp the current trajectory onto it, run the warp on the simulated Panda and
// show the per-phase outcome, the metrics and the video.

import { get, mediaUrl, post, upload } from "./api.js";
import { busy, clearError, fill, fmt, fmtMetric, h, progressBar, showError, warningList } from "./dom.js";
import { dropZone } from "./demos.js";
import { followJob, showJob } from "./jobs.js";
import { resultId } from "./trajectory.js";

export const PHASES = ["warp", "grasp", "motion", "task"];

const resolve = (job, fallback) =>
  job.result_url && job.result_url.startsWith("/") ? job.result_url : `${fallback}/${resultId(job)}`;

function phaseOk(p) {
  if (p === true || p === false) return p;
  if (p && typeof p === "object") return p.ok ?? p.success ?? p.passed ?? null;
  return null;
}
function phaseText(p) {
  if (p && typeof p === "object") return p.message ?? p.reason ?? p.detail ?? "";
  return "";
}

export function robotPanel(ctx) {
  const key = (k) => `ditto.demo.${ctx.demoId}.${k}`;
  let live = null;
  let warp = null;
  let run = null;
  const liveSource = new Map(); // live scene id -> "upload" | "simulated", for the scenes this page has shown

  const liveInfo = h("div", { class: "live-info", "data-testid": "live-info" });
  const liveBar = progressBar("live-progress");
  // The tasks the server can simulate (GET /tasks, the paper's ten); the demo's own task is preselected.
  const taskSel = h("select", { "data-testid": "live-task" });
  get("tasks")
    .then((tasks) => {
      taskSel.replaceChildren(...tasks.map((t) => h("option", { value: t.name, title: t.description }, t.name)));
      if (tasks.some((t) => t.name === ctx.demo.task)) taskSel.value = ctx.demo.task;
    })
    .catch(showError);
  const seed = h("input", { type: "number", value: "1", min: "0", step: "1", class: "seed", "data-testid": "live-seed", title: "scene seed" });
  const simBtn = h("button", { type: "button", "data-testid": "live-simulate" }, "Generate simulated scene");

  const warpMethod = h(
    "select",
    { "data-testid": "warp-method", title: "demo → live correspondences (+detect: re-detect the object first)" },
    ...["xfeat", "xfeat+detect", "sift", "sift+detect", "xfeat-lighterglue"].map((m) => h("option", { value: m }, m)),
  );
  const minInliers = h("input", {
    type: "number",
    min: "3",
    step: "1",
    placeholder: "12",
    class: "seed",
    "data-testid": "warp-min-inliers",
    title: "fewest RANSAC inliers accepted for the demo → live match",
  });
  const warpBtn = h("button", { type: "button", class: "primary", "data-testid": "warp-button" }, "Warp");
  const warpBar = progressBar("warp-progress");
  const warpOut = h("div", { class: "warp-out", "data-testid": "warp-result" });
  const runBtn = h("button", { type: "button", class: "primary", "data-testid": "run-button" }, "Run on robot");
  const runBar = progressBar("run-progress");
  const runOut = h("div", { class: "run-out" });

  async function showLive(scene) {
    live = scene;
    if (scene) liveSource.set(scene.id, scene.source);
    ctx.store(key("live"), scene ? scene.id : null);
    if (!scene) return fill(liveInfo);
    const img = h("img", { class: "live-thumb", alt: `live scene ${scene.id}` });
    fill(liveInfo,
      img,
      h(
        "div",
        {},
        h("strong", {}, `Live scene ${scene.id}`),
        h("br"),
        h("span", { class: "muted" }, `${scene.name || ""} ${scene.source ? `· ${scene.source}` : ""} ${scene.task ? `· ${scene.task}` : ""}${scene.seed !== undefined && scene.seed !== null ? ` · seed ${scene.seed}` : ""}`),
      ),
    );
    try {
      img.src = await mediaUrl(scene.thumbnail_url || scene.rgb_url || `live/${scene.id}/thumbnail`);
    } catch {
      img.remove();
    }
    updateButtons();
  }

  function renderWarp(w) {
    warp = w;
    ctx.store(key("warp"), w ? w.id : null);
    if (!w) return fill(warpOut);
    const d = w.document || {};
    const om = d.object_match || {};
    const alpha = d.alpha || [];
    fill(warpOut,
      h(
        "p",
        {},
        h("strong", {}, `Warp ${w.id}`),
        ` · ${d.method || w.method || ""}${d.detect ? "+detect" : ""} · ${(d.frames || []).length} poses · mixing ${d.mixing || "–"}`,
        om.inliers !== undefined ? ` · object match ${fmt(om.inliers, 0)}/${fmt(om.correspondences, 0)} inliers, RMSE ${fmt((om.rmse || 0) * 1000, 1)} mm` : "",
        alpha.length ? ` · α ${fmt(alpha[0], 2)}→${fmt(alpha[alpha.length - 1], 2)}` : "",
      ),
      d.warnings && d.warnings.length ? warningList(d.warnings) : null,
    );
    updateButtons();
  }

  async function renderRun(r) {
    run = r;
    ctx.store(key("run"), r ? r.id : null);
    if (!r) return fill(runOut);
    const doc = r.document || {};
    const phases = r.phases && Object.keys(r.phases).length ? r.phases : doc.phases || {};
    const metrics = r.metrics && Object.keys(r.metrics).length ? r.metrics : doc.metrics || {};
    const success = r.success ?? doc.success;
    const video = h("video", { "data-testid": "run-video", controls: true, muted: true, loop: true, playsinline: true, preload: "auto" });
    video.muted = true;
    const rows = PHASES.map((name) => {
      const p = phases[name];
      const ok = phaseOk(p);
      return h(
        "tr",
        { class: ok === true ? "ok" : ok === false ? "fail" : "", "data-phase": name },
        h("td", {}, name),
        h("td", {}, ok === true ? "✓ ok" : ok === false ? "✕ failed" : "– not reached"),
        h("td", { class: "muted" }, phaseText(p)),
      );
    });
    const metricRows = Object.entries(metrics).map(([k, v]) =>
      h("tr", {}, h("td", {}, k), h("td", { class: "num" }, fmtMetric(v))),
    );
    fill(runOut,
      h(
        "div",
        { class: `run-result ${success ? "success" : "failure"}`, "data-testid": "run-result", "data-success": success ? "true" : "false" },
        h("p", { class: "run-verdict" }, h("strong", {}, `Run ${r.id}: ${success ? "task succeeded" : "task failed"}`)),
        h("table", { class: "phases" }, h("thead", {}, h("tr", {}, h("th", {}, "phase"), h("th", {}, "outcome"), h("th", {}, ""))), h("tbody", {}, ...rows)),
        metricRows.length ? h("table", { class: "metrics" }, h("tbody", {}, ...metricRows)) : null,
      ),
      video,
    );
    if (r.video_url) {
      try {
        video.src = await mediaUrl(r.video_url);
        video.play().catch(() => {
          /* autoplay can be refused; the controls stay */
        });
      } catch (err) {
        showError(err);
      }
    } else {
      video.replaceWith(h("p", { class: "muted" }, "This run stored no video."));
    }
  }

  function updateButtons() {
    warpBtn.disabled = !(ctx.getTrajectory() && live);
    warpBtn.title = !ctx.getTrajectory() ? "Extract a trajectory first" : !live ? "Add a live scene first" : "";
    // The robot runs in simulation: a warp onto an uploaded observation cannot run (the server says 409).
    const onUpload = Boolean(warp) && liveSource.get(warp.live_id) === "upload";
    runBtn.disabled = !warp || onUpload;
    runBtn.title = !warp ? "Warp first" : onUpload ? "The robot runs in simulation: warp onto a simulated scene" : "";
  }

  async function onLiveFile(file) {
    clearError();
    liveBar.hidden = false;
    try {
      const scene = await upload("live", file, {
        onProgress: (f) => showJob(liveBar, { status: "running", progress: f, stage: f >= 1 ? "validating…" : `uploading ${file.name}` }),
      });
      showJob(liveBar, { status: "succeeded", progress: 1 });
      await showLive(scene);
    } catch (err) {
      liveBar.hidden = true;
      showError(err);
    }
  }

  simBtn.addEventListener("click", () =>
    busy(simBtn, async () => {
      // The simulated camera gets the demonstration's resolution.
      const intr = ctx.demo.intrinsics || {};
      const body = { task: taskSel.value, seed: Number(seed.value) || 0 };
      if (intr.width && intr.height) Object.assign(body, { width: intr.width, height: intr.height });
      const res = await post("live", body);
      // Either the scene itself (201) or a job (202) that makes it.
      if (res && res.status && res.kind) {
        const done = await followJob(res, (j) => showJob(liveBar, j));
        await showLive(await get(resolve(done, "live")));
      } else {
        await showLive(res);
      }
    }),
  );

  warpBtn.addEventListener("click", () =>
    busy(warpBtn, async () => {
      const traj = ctx.getTrajectory();
      const job = await post(`trajectories/${traj.id}/warp`, {
        live_id: live.id,
        method: warpMethod.value,
        options: minInliers.value === "" ? {} : { min_inliers: Number(minInliers.value) },
      });
      const done = await followJob(job, (j) => showJob(warpBar, j));
      renderWarp(await get(resolve(done, "warps")));
      renderRun(null);
    }),
  );

  runBtn.addEventListener("click", () =>
    busy(runBtn, async () => {
      const job = await post("runs", { warp_id: warp.id });
      const done = await followJob(job, (j) => showJob(runBar, j));
      await renderRun(await get(resolve(done, "runs")));
    }),
  );

  async function restore() {
    updateButtons();
    // What this browser last used for the demo, checked against the server's lists; without it the
    // newest run of one of the demo's trajectories (and its warp and live scene).
    const ids = { live: ctx.store(key("live")), warp: ctx.store(key("warp")), run: ctx.store(key("run")) };
    try {
      const [runs, lives, trajs] = await Promise.all([get("runs"), get("live"), get(`demos/${ctx.demoId}/trajectories`)]);
      const trajIds = new Set(trajs.map((t) => t.id));
      let r = runs.find((x) => x.id === ids.run) || null;
      let w = null;
      if (r) w = await get(`warps/${r.warp_id}`);
      else if (ids.warp) w = await get(`warps/${ids.warp}`).catch(() => null);
      if (!w) {
        for (const cand of [...runs].reverse().slice(0, 5)) {
          const cw = await get(`warps/${cand.warp_id}`);
          if (trajIds.has(cw.trajectory_id)) {
            [w, r] = [cw, cand];
            break;
          }
        }
      }
      if (w && !trajIds.has(w.trajectory_id)) [w, r] = [null, null];
      if (r && w && r.warp_id !== w.id) r = null;
      if (!r && w) r = [...runs].reverse().find((x) => x.warp_id === w.id) || null;
      const liveId = w ? w.live_id : ids.live;
      const l = lives.find((x) => x.id === liveId);
      if (l) await showLive(l);
      if (w) renderWarp(w);
      if (r) await renderRun(r);
    } catch {
      /* nothing to restore */
    }
    updateButtons();
  }

  const el = h(
    "section",
    { class: "card robot-card" },
    h("h2", {}, "Live scene"),
    dropZone("live-upload", ".zip,.npz,application/zip", "Drop a live RGB-D observation (.zip or .npz), or click", onLiveFile),
    h("div", { class: "toolbar" }, h("span", {}, "or simulate:"), taskSel, h("label", {}, "seed ", seed), simBtn),
    liveBar,
    liveInfo,
    h("h2", {}, "Warp and run"),
    h("div", { class: "toolbar" }, warpMethod, h("label", { title: minInliers.title }, "min inliers ", minInliers), warpBtn, runBtn),
    warpBar,
    warpOut,
    runBar,
    runOut,
  );
  return { el, restore, onTrajectory: updateButtons };
}
