// Following a background job: server-sent events from GET /jobs/{id}/events, with polling of
// GET /jobs/{id} as the fallback (a bearer token cannot be sent by EventSource, and proxies may
// drop event streams). Resolves with the final job; rejects with the job's error text.

import { ApiError, get, getToken, url } from "./api.js";

export const TERMINAL = new Set(["succeeded", "failed", "cancelled"]);

function finish(job, resolve, reject) {
  if (job.status === "succeeded") resolve(job);
  else if (job.status === "cancelled") reject(new ApiError(`Job ${job.id} was cancelled`, 0));
  else reject(new ApiError(job.error || `Job ${job.id} failed`, 0));
}

/** Parse one SSE payload into a job-like object (tolerates {job: {...}} and bare objects). */
function parseEvent(data) {
  try {
    const obj = JSON.parse(data);
    if (obj && typeof obj === "object") return obj.job && typeof obj.job === "object" ? obj.job : obj;
  } catch {
    /* not JSON */
  }
  return null;
}

async function poll(jobId, onUpdate, resolve, reject, signal) {
  for (;;) {
    if (signal && signal.aborted) return reject(new ApiError("stopped following the job", 0));
    let job;
    try {
      job = await get(`jobs/${jobId}`);
    } catch (err) {
      return reject(err);
    }
    onUpdate(job);
    if (TERMINAL.has(job.status)) return finish(job, resolve, reject);
    await new Promise((r) => setTimeout(r, 400));
  }
}

/**
 * Follow a job until it ends. onUpdate(job) gets every update ({status, progress, stage, ...}).
 * @returns {Promise<object>} the finished job (status "succeeded").
 */
export function followJob(job, onUpdate = () => {}, { signal } = {}) {
  onUpdate(job);
  return new Promise((resolve, reject) => {
    if (TERMINAL.has(job.status)) return finish(job, resolve, reject);
    if (getToken() || typeof EventSource === "undefined") {
      poll(job.id, onUpdate, resolve, reject, signal);
      return;
    }
    const es = new EventSource(url(`jobs/${job.id}/events`));
    let done = false;
    let current = job;
    const handle = (ev) => {
      const upd = parseEvent(ev.data);
      if (!upd) return;
      current = { ...current, ...upd };
      onUpdate(current);
      if (TERMINAL.has(current.status)) {
        done = true;
        es.close();
        // Re-read the job once: the final record carries result_url and error for sure.
        get(`jobs/${job.id}`)
          .then((j) => {
            onUpdate(j);
            finish(j, resolve, reject);
          })
          .catch(() => finish(current, resolve, reject));
      }
    };
    es.onmessage = handle;
    for (const name of ["job", "progress", "status", "update", "done", "end", "result"]) es.addEventListener(name, handle);
    es.onerror = () => {
      if (done) return;
      // Stream closed or unavailable: fall back to polling from here.
      es.close();
      done = true;
      poll(job.id, onUpdate, resolve, reject, signal);
    };
    if (signal) signal.addEventListener("abort", () => es.close());
  });
}

/** Render a job update into a progress element group created by progressBar(). */
export function showJob(bar, job) {
  const frac = Math.max(0, Math.min(1, Number(job.progress) || 0));
  bar.hidden = false;
  bar.dataset.status = job.status || "";
  bar.querySelector("progress").value = job.status === "succeeded" ? 1 : frac;
  const label = job.status === "succeeded" ? "done" : job.status === "failed" ? `failed: ${job.error || ""}` : job.stage || job.status || "";
  bar.querySelector(".progress-label").textContent = `${Math.round((job.status === "succeeded" ? 1 : frac) * 100)}% ${label}`;
}
