// The API client of the page: every request carries the API key kept in session storage, and
// every error is turned into an ApiError holding the problem JSON the API sent (RFC 9457).
const KEY = "bccmesh.key";

export const auth = {
  get key() { return sessionStorage.getItem(KEY) || ""; },
  set key(k) { if (k) sessionStorage.setItem(KEY, k); else sessionStorage.removeItem(KEY); },
  headers() { return this.key ? { Authorization: `Bearer ${this.key}` } : {}; },
};

export class ApiError extends Error {
  constructor(status, problem) {
    super(problem.detail || problem.title || `HTTP ${status}`);
    this.status = status;
    this.problem = problem;
  }
  // [{field, message}] of a validation problem, or the problem's one field
  get fieldErrors() {
    if (Array.isArray(this.problem.errors)) return this.problem.errors;
    return [{ field: this.problem.field || null, message: this.problem.detail || this.message }];
  }
}

async function problemOf(resp) {
  const text = await resp.text();
  try { return JSON.parse(text); } catch { return { title: resp.statusText, detail: text || `HTTP ${resp.status}` }; }
}

export async function request(method, path, { json, headers = {} } = {}) {
  const init = { method, headers: { ...auth.headers(), ...headers } };
  if (json !== undefined) {
    init.body = JSON.stringify(json);
    init.headers["Content-Type"] = "application/json";
  }
  const resp = await fetch(path, init);
  if (!resp.ok) throw new ApiError(resp.status, await problemOf(resp));
  return resp;
}

export async function getJSON(path) { return (await request("GET", path)).json(); }

// Multipart upload with progress (fetch has no upload progress; XMLHttpRequest does).
export function upload(path, file, optionsJSON, formatsJSON, onProgress) {
  return new Promise((resolve, reject) => {
    const form = new FormData();
    form.append("options", new Blob([optionsJSON], { type: "application/json" }));
    form.append("formats", new Blob([formatsJSON], { type: "application/json" }));
    form.append("volume", file, file.name);
    const xhr = new XMLHttpRequest();
    xhr.open("POST", path);
    for (const [k, v] of Object.entries(auth.headers())) xhr.setRequestHeader(k, v);
    xhr.upload.onprogress = (e) => { if (e.lengthComputable) onProgress(e.loaded, e.total); };
    xhr.onload = () => {
      let body;
      try { body = JSON.parse(xhr.responseText); } catch { body = { detail: xhr.responseText }; }
      if (xhr.status >= 200 && xhr.status < 300) resolve(body);
      else reject(new ApiError(xhr.status, body));
    };
    xhr.onerror = () => reject(new ApiError(0, { title: "Network error", detail: "the upload failed: no answer from the server" }));
    xhr.send(form);
  });
}

// A file download with the key (a plain link cannot send Authorization). The file name is
// the one the API gives (Content-Disposition), passed through ``rename``; else ``fallback``.
export async function download(path, fallback, rename = (n) => n) {
  const resp = await request("GET", path);
  const disp = resp.headers.get("Content-Disposition") || "";
  const m = /filename\*?=(?:UTF-8'')?"?([^";]+)"?/i.exec(disp);
  const filename = m ? rename(decodeURIComponent(m[1])) : fallback;
  const blob = await resp.blob();
  const url = URL.createObjectURL(blob);
  const a = document.createElement("a");
  a.href = url;
  a.download = filename;
  document.body.appendChild(a);
  a.click();
  a.remove();
  setTimeout(() => URL.revokeObjectURL(url), 60_000);
}
