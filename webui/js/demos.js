// Demo list page: every stored demonstration, drag-and-drop upload with a progress bar.

import { del, get, upload } from "./api.js";
import { busy, clearError, h, progressBar, showError } from "./dom.js";
import { TERMINAL, followJob, showJob } from "./jobs.js";

export const frameCount = (d) => d.num_frames ?? d.frame_count ?? d.n_frames ?? d.frames ?? "?";

function demoRow(demo, onDelete) {
  const del_btn = h("button", { class: "ghost danger", type: "button", title: "Delete this demonstration" }, "Delete");
  del_btn.addEventListener("click", (ev) => {
    ev.preventDefault();
    if (window.confirm(`Delete demonstration “${demo.name || demo.id}” and everything made from it?`)) {
      busy(del_btn, async () => {
        await del(`demos/${demo.id}`);
        onDelete();
      });
    }
  });
  return h(
    "tr",
    { testid: "demo-row", dataset: { demoId: demo.id } },
    h("td", {}, h("a", { href: `#/demos/${demo.id}` }, demo.name || `demo ${demo.id}`)),
    h("td", {}, demo.task || "–"),
    h("td", { class: "num" }, frameCount(demo)),
    h("td", {}, demo.t_start == null && demo.t_stop == null ? "not set" : `${demo.t_start ?? "?"} – ${demo.t_stop ?? "?"}`),
    h("td", { class: "muted" }, demo.created_at ? new Date(demo.created_at).toLocaleString() : ""),
    h("td", {}, del_btn),
  );
}

/** A drop zone around a file input; calls onFile(file). `testid` goes on the <input>. */
export function dropZone(testid, accept, text, onFile) {
  const input = h("input", { type: "file", accept, testid, class: "file-input" });
  const zone = h("label", { class: "drop-zone" }, input, h("span", {}, text));
  input.addEventListener("change", () => {
    if (input.files && input.files[0]) onFile(input.files[0]);
    input.value = "";
  });
  zone.addEventListener("dragover", (ev) => {
    ev.preventDefault();
    zone.classList.add("drag");
  });
  zone.addEventListener("dragleave", () => zone.classList.remove("drag"));
  zone.addEventListener("drop", (ev) => {
    ev.preventDefault();
    zone.classList.remove("drag");
    const f = ev.dataTransfer && ev.dataTransfer.files && ev.dataTransfer.files[0];
    if (f) onFile(f);
  });
  return zone;
}

export async function renderDemoList(root, crumbs) {
  crumbs.append(h("span", {}, "Demonstrations"));
  const tbody = h("tbody");
  const table = h(
    "table",
    { class: "demo-table" },
    h("thead", {}, h("tr", {}, ...["Name", "Task", "Frames", "t_start – t_stop", "Uploaded", ""].map((t) => h("th", {}, t)))),
    tbody,
  );
  const empty = h("p", { class: "muted empty" }, "No demonstrations yet: drop one above.");
  const bar = progressBar("upload-progress");
  const status = h("span", { class: "muted upload-status" });

  async function refresh() {
    try {
      const demos = await get("demos");
      const list = Array.isArray(demos) ? demos : demos.items || [];
      tbody.replaceChildren(...list.map((d) => demoRow(d, refresh)));
      empty.hidden = list.length > 0;
    } catch (err) {
      showError(err);
    }
  }

  async function onFile(file) {
    clearError();
    bar.hidden = false;
    bar.querySelector("progress").value = 0;
    bar.querySelector(".progress-label").textContent = `uploading ${file.name}`;
    try {
      const demo = await upload("demos", file, {
        onProgress: (f) => {
          bar.querySelector("progress").value = f;
          bar.querySelector(".progress-label").textContent =
            f >= 1 ? `validating ${file.name}…` : `${Math.round(f * 100)}% ${file.name}`;
        },
      });
      bar.querySelector("progress").value = 1;
      bar.querySelector(".progress-label").textContent = `uploaded ${demo.name || file.name}`;
      status.textContent = "";
      await refresh();
    } catch (err) {
      bar.hidden = true;
      showError(err);
    }
  }

  root.append(
    h(
      "section",
      { class: "card" },
      h("h2", {}, "Upload a demonstration"),
      dropZone(
        "demo-upload",
        ".zip,.npz,application/zip",
        "Drop a .zip episode (DITTO, masks/ or PNG-mm layout) or an .npz here, or click to choose",
        onFile,
      ),
      bar,
      status,
    ),
    h("section", { class: "card" }, h("h2", {}, "Demonstrations"), table, empty),
  );
  await refresh();
  // On a first start the server renders a sample demonstration in the background: show its progress.
  let stopped = false;
  try {
    const jobs = await get("jobs?kind=sample_demo");
    const job = (Array.isArray(jobs) ? jobs : []).find((j) => !TERMINAL.has(j.status));
    if (job) {
      const sampleBar = progressBar("sample-progress");
      const note = h("p", { class: "muted" }, "Rendering the sample demonstration…");
      root.querySelector(".card:last-child").append(note, sampleBar);
      followJob(job, (j) => !stopped && showJob(sampleBar, j))
        .then(() => !stopped && refresh())
        .catch((err) => !stopped && showError(err))
        .finally(() => {
          note.remove();
          sampleBar.remove();
        });
    }
  } catch {
    /* job listing unavailable: nothing to show */
  }
  return () => {
    stopped = true;
  };
}
