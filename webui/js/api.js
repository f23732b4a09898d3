// Thin client for the DITTO Studio REST API (/api/v1). Every error becomes an ApiError whose
// message is the API's own `detail` text, so the page can show it verbatim.

export const API = "/api/v1";
const TOKEN_KEY = "ditto.apiToken";

export class ApiError extends Error {
  constructor(message, status) {
    super(message);
    this.name = "ApiError";
    this.status = status;
  }
}

export function getToken() {
  try {
    return localStorage.getItem(TOKEN_KEY) || "";
  } catch {
    return "";
  }
}

export function setToken(token) {
  try {
    if (token) localStorage.setItem(TOKEN_KEY, token);
    else localStorage.removeItem(TOKEN_KEY);
  } catch {
    /* storage unavailable: token only lives for this page */
  }
}

function authHeaders(extra = {}) {
  const token = getToken();
  return token ? { ...extra, Authorization: `Bearer ${token}` } : extra;
}

/** Turn a FastAPI error body into one readable line. */
export function detailText(body, status, statusText = "") {
  if (body && typeof body === "object" && "detail" in body) {
    const d = body.detail;
    if (typeof d === "string") return d;
    if (Array.isArray(d)) {
      return d
        .map((e) => (e && typeof e === "object" ? `${(e.loc || []).slice(1).join(".") || "request"}: ${e.msg}` : String(e)))
        .join("; ");
    }
    return JSON.stringify(d);
  }
  if (typeof body === "string" && body.trim()) return body.trim().slice(0, 500);
  return `HTTP ${status}${statusText ? ` ${statusText}` : ""}`;
}

async function parseBody(resp) {
  const type = resp.headers.get("content-type") || "";
  if (resp.status === 204) return null;
  if (type.includes("application/json")) return resp.json();
  return resp.text();
}

/** fetch() JSON from the API; throws ApiError with the API's detail on non-2xx. */
export async function request(method, path, body, { signal } = {}) {
  const opts = { method, headers: authHeaders(), signal };
  if (body instanceof FormData) {
    opts.body = body;
  } else if (body !== undefined) {
    opts.headers["Content-Type"] = "application/json";
    opts.body = JSON.stringify(body);
  }
  let resp;
  try {
    resp = await fetch(path.startsWith("/") ? path : `${API}/${path}`, opts);
  } catch (err) {
    throw new ApiError(`Cannot reach the server (${err.message || err})`, 0);
  }
  const data = await parseBody(resp);
  if (!resp.ok) throw new ApiError(detailText(data, resp.status, resp.statusText), resp.status);
  return data;
}

export const get = (path, opts) => request("GET", path, undefined, opts);
export const post = (path, body, opts) => request("POST", path, body, opts);
export const patch = (path, body, opts) => request("PATCH", path, body, opts);
export const del = (path, opts) => request("DELETE", path, undefined, opts);

/** Absolute API URL for a path relative to /api/v1 (or an absolute server path). */
export function url(path) {
  return path.startsWith("/") ? path : `${API}/${path}`;
}

/**
 * Upload a file with multipart/form-data through XHR so the page can show upload progress.
 * onProgress(fraction) is called while the body is sent. Resolves with the parsed JSON body.
 */
export function upload(path, file, { fields = {}, onProgress } = {}) {
  return new Promise((resolve, reject) => {
    const xhr = new XMLHttpRequest();
    xhr.open("POST", url(path));
    const token = getToken();
    if (token) xhr.setRequestHeader("Authorization", `Bearer ${token}`);
    xhr.responseType = "text";
    if (onProgress) {
      xhr.upload.onprogress = (ev) => {
        if (ev.lengthComputable && ev.total > 0) onProgress(ev.loaded / ev.total);
      };
    }
    xhr.onload = () => {
      let data = xhr.responseText;
      try {
        data = JSON.parse(xhr.responseText);
      } catch {
        /* not JSON: keep the text */
      }
      if (xhr.status >= 200 && xhr.status < 300) resolve(data);
      else reject(new ApiError(detailText(data, xhr.status, xhr.statusText), xhr.status));
    };
    xhr.onerror = () => reject(new ApiError("Upload failed: the connection to the server was lost", 0));
    xhr.onabort = () => reject(new ApiError("Upload cancelled", 0));
    const form = new FormData();
    for (const [k, v] of Object.entries(fields)) form.append(k, v);
    form.append("file", file, file.name);
    xhr.send(form);
  });
}

/**
 * Fetch a binary resource (image, video) as an object URL; needed when a bearer token is set,
 * because <img>/<video> cannot send Authorization headers. Without a token the plain URL is used.
 */
export async function mediaUrl(path) {
  const full = url(path);
  if (!getToken()) return full;
  const resp = await fetch(full, { headers: authHeaders() });
  if (!resp.ok) throw new ApiError(detailText(await parseBody(resp), resp.status), resp.status);
  return URL.createObjectURL(await resp.blob());
}

/** Load an image element from an API path (resolves when decoded). */
export async function loadImage(path) {
  const src = await mediaUrl(path);
  const img = new Image();
  img.decoding = "async";
  img.src = src;
  await img.decode();
  return img;
}
