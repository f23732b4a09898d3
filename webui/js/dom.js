// Small DOM helpers shared by the pages.

/** h("div", {class: "x", dataset: {testid: "y"}, onclick}, child, ...) */
export function h(tag, attrs = {}, ...children) {
  const el = document.createElement(tag);
  for (const [k, v] of Object.entries(attrs || {})) {
    if (v === undefined || v === null || v === false) continue;
    if (k === "class") el.className = v;
    else if (k === "dataset") Object.assign(el.dataset, v);
    else if (k === "testid") el.setAttribute("data-testid", v);
    else if (k.startsWith("on") && typeof v === "function") el.addEventListener(k.slice(2), v);
    else if (k === "text") el.textContent = v;
    else if (v === true) el.setAttribute(k, "");
    else el.setAttribute(k, v);
  }
  for (const c of children.flat()) {
    if (c === undefined || c === null || c === false) continue;
    el.append(c instanceof Node ? c : document.createTextNode(String(c)));
  }
  return el;
}

/** Replace an element's children, skipping null/undefined/false (unlike Element.replaceChildren). */
export function fill(el, ...children) {
  el.replaceChildren();
  for (const c of children.flat()) {
    if (c === undefined || c === null || c === false) continue;
    el.append(c instanceof Node ? c : document.createTextNode(String(c)));
  }
  return el;
}

const banner = () => document.getElementById("error-banner");

/** Show the API's error text (or any message) in the page's error banner. */
export function showError(err) {
  const el = banner();
  const msg = err && err.message ? err.message : String(err);
  el.querySelector(".error-text").textContent = msg;
  el.hidden = false;
}

export function clearError() {
  banner().hidden = true;
  banner().querySelector(".error-text").textContent = "";
}

/** A labelled <progress> bar, hidden until first update. */
export function progressBar(testid) {
  return h(
    "div",
    { class: "progress-group", testid, hidden: true },
    h("progress", { max: "1", value: "0" }),
    h("span", { class: "progress-label" }),
  );
}

export function fmt(x, digits = 3) {
  return x === null || x === undefined || Number.isNaN(Number(x)) ? "–" : Number(x).toFixed(digits);
}

/** A metric value: integers as they are, other numbers with 3 significant decimals. */
export function fmtMetric(v) {
  if (typeof v !== "number") return String(v);
  if (Number.isInteger(v)) return String(v);
  return Math.abs(v) >= 100 ? v.toFixed(0) : Math.abs(v) >= 1 ? v.toFixed(2) : v.toPrecision(3);
}

/** A warnings list; beyond `keep` items the rest folds into a <details>. */
export function warningList(items, { keep = 4, testid } = {}) {
  const head = items.slice(0, keep).map((w) => h("li", {}, w));
  const rest = items.slice(keep);
  return h(
    "div",
    { class: "warnings", "data-testid": testid },
    h("ul", {}, ...head),
    rest.length ? h("details", {}, h("summary", {}, `${rest.length} more`), h("ul", {}, ...rest.map((w) => h("li", {}, w)))) : null,
  );
}

/** Run an async action with the button disabled; errors go to the banner. */
export async function busy(button, fn) {
  if (button) button.disabled = true;
  try {
    clearError();
    return await fn();
  } catch (err) {
    showError(err);
    return undefined;
  } finally {
    if (button) button.disabled = false;
  }
}
