// Entry point: hash router (#/ demo list, #/demos/{id} demo page), header controls.

import { get, getToken, setToken } from "./api.js";
import { clearError } from "./dom.js";
import { renderDemoList } from "./demos.js";
import { renderDemoPage } from "./demo.js";

let cleanup = null;

async function route() {
  if (cleanup) {
    try {
      cleanup();
    } catch {
      /* page already gone */
    }
    cleanup = null;
  }
  clearError();
  const root = document.getElementById("app");
  const crumbs = document.getElementById("crumbs");
  const m = location.hash.match(/^#\/demos\/(\d+)/);
  root.replaceChildren();
  crumbs.replaceChildren();
  if (m) cleanup = await renderDemoPage(root, crumbs, Number(m[1]));
  else cleanup = await renderDemoList(root, crumbs);
}

async function setupViewerLink() {
  const link = document.getElementById("viewer-link");
  try {
    const info = await get("viewer");
    if (info && info.url) {
      link.href = info.url;
      link.hidden = false;
    }
  } catch {
    /* no viewer running: the link stays hidden */
  }
}

document.getElementById("token-button").addEventListener("click", () => {
  const t = window.prompt("API token (leave empty for none):", getToken());
  if (t !== null) {
    setToken(t.trim());
    route();
    setupViewerLink();
  }
});
document.querySelector("#error-banner .close").addEventListener("click", clearError);
window.addEventListener("hashchange", route);
route();
setupViewerLink();
