// The 3D viewer (viser, its own port): embedded in an iframe on demand, or opened in a new tab.

import { get } from "./api.js";
import { h } from "./dom.js";

export function viewerPanel() {
  const frameHolder = h("div", { class: "viewer-holder" });
  const link = h("a", { href: "#", target: "_blank", rel: "noopener", hidden: true }, "open in a new tab ↗");
  const button = h("button", { type: "button", "data-testid": "viewer-open" }, "Show 3D viewer");
  const note = h("span", { class: "muted" }, "point clouds, object frames along the trajectory, warped paths and the Panda");
  let shown = false;
  button.addEventListener("click", async () => {
    if (shown) {
      frameHolder.replaceChildren();
      button.textContent = "Show 3D viewer";
      shown = false;
      return;
    }
    let info = null;
    try {
      info = await get("viewer");
    } catch (err) {
      note.textContent = `viewer unavailable: ${err.message}`;
      return;
    }
    if (!info || !info.url) {
      note.textContent = "The server runs no 3D viewer.";
      return;
    }
    link.href = info.url;
    link.hidden = false;
    const iframe = h("iframe", { src: info.url, "data-testid": "viewer-frame", title: "3D viewer", allow: "fullscreen" });
    frameHolder.replaceChildren(iframe);
    // Bring it into view: browsers do not render an off-screen cross-origin frame.
    iframe.scrollIntoView({ block: "nearest" });
    button.textContent = "Hide 3D viewer";
    shown = true;
  });
  const el = h("section", { class: "card viewer-card" }, h("div", { class: "card-head" }, h("h2", {}, "3D viewer"), button, link, note), frameHolder);
  return { el };
}
