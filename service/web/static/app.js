// The page: sign-in, submission (volume upload or CSG spec) with the options form, the live
// job list, and a job's result (statistics, histograms, downloads, 3-D preview).
import { ApiError, auth, download, getJSON, request, upload } from "./api.js";
import { OptionsForm, resolve } from "./form.js";
import { readHeader } from "./headers.js";
import { histogram } from "./plots.js";
import { PALETTE, Viewer, parseExtract, qColour } from "./viewer.js";

const $ = (s) => document.querySelector(s);
const state = { me: null, form: null, file: null, header: null, tab: "volume", jobs: [], selected: null,
  timer: null, viewer: null, shownResult: null, tets: {}, asking: new Set() };

function text(el, s) { el.textContent = s; }
function cell(row, s) { const td = row.insertCell(); td.textContent = s; return td; }
function fmtInt(n) { return n == null ? "–" : Number(n).toLocaleString("en-US"); }
function fmtNum(x, d = 4) { return x == null ? "–" : Number(x).toPrecision(d); }
function fmtBytes(n) {
  const u = ["B", "KB", "MB", "GB"]; let i = 0;
  while (n >= 1000 && i < u.length - 1) { n /= 1000; i++; }
  return `${n.toFixed(i ? 1 : 0)} ${u[i]}`;
}
function age(iso) {
  const s = Math.max(0, (Date.now() - Date.parse(iso)) / 1000);
  if (s < 60) return `${Math.round(s)} s`;
  if (s < 3600) return `${Math.round(s / 60)} min`;
  if (s < 86400) return `${Math.round(s / 3600)} h`;
  return `${Math.round(s / 86400)} d`;
}

// --- errors next to what caused them --------------------------------------------------------

function clearErrors() {
  state.form?.clearErrors();
  for (const el of document.querySelectorAll("[data-field-error]")) el.textContent = "";
  text($("#submit-error"), "");
}

function showProblem(err, fallback = $("#submit-error")) {
  if (!(err instanceof ApiError)) { text(fallback, String(err.message || err)); return; }
  const p = err.problem;
  const rest = [];
  for (const { field, message } of err.fieldErrors) {
    const path = field || "";
    const top = path.split(/[.[]/)[0];
    const spot = document.querySelector(`[data-field-error="${top}"]`);
    if (state.form?.showError(path, message)) continue;
    if (spot && top) { spot.textContent += `${path}: ${message}\n`; continue; }
    rest.push(path ? `${path}: ${message}` : message);
  }
  if (rest.length || !err.fieldErrors.length) {
    fallback.textContent = `${p.title || "Error"} (${err.status}): ${rest.join("; ") || p.detail}`;
  }
}

// --- sign-in ----------------------------------------------------------------------------------

async function signIn() {
  try {
    state.me = await getJSON("/v1/me");
  } catch (e) {
    if (e instanceof ApiError && e.status === 401) {
      const had = Boolean(auth.key);
      auth.key = "";
      $("#signin").hidden = false;
      $("#app").hidden = true;
      $("#signout").hidden = true;
      text($("#who"), "");
      text($("#signin-error"), had ? e.message : "");
      return;
    }
    // the service answers but cannot check keys (503) or is unreachable: say so, keep the form
    $("#signin").hidden = false;
    $("#app").hidden = true;
    text($("#signin-error"), e instanceof ApiError ? `${e.problem.title || "Error"} (${e.status}): ${e.message}` : e.message);
    return;
  }
  $("#signin").hidden = true;
  $("#app").hidden = false;
  $("#signout").hidden = state.me.open;
  text($("#who"), state.me.open ? "open mode: one local user, no key needed" : `signed in as ${state.me.owner}`);
  const L = state.me.limits;
  text($("#formats"), `Formats: ${state.me.volume_formats.join(" ")} · at most ${fmtBytes(L.max_upload_bytes)}, `
    + `${fmtInt(L.max_voxels)} voxels, ${fmtInt(L.max_tets)} tets, ${L.max_active_jobs_per_owner} active jobs`);
  showMeshFormats();
  refreshJobs();
}

$("#signin-form").addEventListener("submit", (e) => {
  e.preventDefault();
  auth.key = $("#key").value.trim();
  if (!auth.key) { text($("#signin-error"), "enter an API key"); return; }
  signIn().catch((err) => text($("#signin-error"), err.message));
});
$("#signout").addEventListener("click", () => {
  auth.key = "";
  clearTimeout(state.timer);
  state.jobs = []; state.selected = null; state.tets = {};
  $("#result").hidden = true;
  $("#job-table tbody").replaceChildren();
  signIn();
});

// --- submission -------------------------------------------------------------------------------

for (const b of document.querySelectorAll(".tabs button")) {
  b.addEventListener("click", () => {
    state.tab = b.dataset.tab;
    for (const o of document.querySelectorAll(".tabs button")) o.classList.toggle("active", o === b);
    $("#tab-volume").hidden = state.tab !== "volume";
    $("#tab-csg").hidden = state.tab !== "csg";
    clearErrors();
    scheduleEstimate();
  });
}

async function chooseFile(file) {
  state.file = file;
  state.header = null;
  clearErrors();
  const facts = $("#file-facts");
  const rows = [["file", file.name], ["size", fmtBytes(file.size)]];
  if (state.me && file.size > state.me.limits.max_upload_bytes) {
    rows.push(["limit", `over the upload limit of ${fmtBytes(state.me.limits.max_upload_bytes)}`]);
  }
  try {
    state.header = await readHeader(file);
  } catch (e) {
    rows.push(["header", `not read here (${e.message}); the server checks it on upload`]);
  }
  if (state.header) {
    const h = state.header;
    rows.push(["format", h.format], ["shape (Z, Y, X)", h.shape.join(" × ")], ["dtype", h.dtype],
      ["spacing (x, y, z)", h.spacing ? h.spacing.map((v) => fmtNum(v, 4)).join(", ") : "not in the header (option spacing, else 1)"]);
  } else if (!rows.some(([k]) => k === "header")) {
    rows.push(["header", "read by the server on upload (.raw: give shape and dtype below)"]);
  }
  const t = document.createElement("table");
  for (const [k, v] of rows) { const r = t.insertRow(); cell(r, k); cell(r, v); }
  facts.replaceChildren(t);
  scheduleEstimate();
}

const drop = $("#drop");
drop.addEventListener("dragover", (e) => { e.preventDefault(); drop.classList.add("over"); });
drop.addEventListener("dragleave", () => drop.classList.remove("over"));
drop.addEventListener("drop", (e) => {
  e.preventDefault();
  drop.classList.remove("over");
  if (e.dataTransfer.files.length) chooseFile(e.dataTransfer.files[0]);
});
$("#file").addEventListener("change", (e) => { if (e.target.files.length) chooseFile(e.target.files[0]); });
$("#csg-file").addEventListener("change", async (e) => {
  if (!e.target.files.length) return;
  $("#csg").value = await e.target.files[0].text();
  scheduleEstimate();
});
$("#csg").addEventListener("input", () => scheduleEstimate());

function csgSpec() {
  const s = $("#csg").value.trim();
  if (!s) return undefined;
  try { return JSON.parse(s); } catch (e) { throw new ApiError(422, { title: "Invalid input", detail: `csg: not valid JSON: ${e.message}`, field: "csg" }); }
}

let estimateTimer = null;
function scheduleEstimate() {
  clearTimeout(estimateTimer);
  estimateTimer = setTimeout(estimate, 300);
}

async function estimate() {
  const out = $("#estimate");
  const body = { options: state.form.value() };
  try {
    if (state.tab === "csg") {
      body.csg = csgSpec();
      if (!body.csg) { out.replaceChildren(); return; }
    } else {
      const shape = state.header?.shape || body.options.shape;
      if (!shape) { out.replaceChildren(); return; }
      body.shape = shape;
    }
    clearErrors();
    const est = await (await request("POST", "/v1/estimate", { json: body })).json();
    out.textContent = `Estimate: about ${fmtInt(est.estimated_tets)} tets (the job may produce up to ${fmtInt(est.max_tets)}; `
      + `service limit ${fmtInt(state.me.limits.max_tets)})` + (est.voxels ? ` · ${fmtInt(est.voxels)} voxels of at most ${fmtInt(state.me.limits.max_voxels)}` : "");
  } catch (e) {
    out.textContent = "";
    showProblem(e, out);
  }
}

// One box per download format of the service, the default ones ticked: a job writes only what it
// asks for (every writer costs time). vtu_patches comes with vtu, so it has no box of its own.
function showMeshFormats() {
  const el = $("#mesh-formats");
  el.querySelectorAll("label").forEach((l) => l.remove());
  for (const f of state.me.mesh_formats.filter((f) => f !== "vtu_patches")) {
    const l = document.createElement("label"), i = document.createElement("input");
    i.type = "checkbox"; i.value = f; i.checked = state.me.default_mesh_formats.includes(f);
    l.append(i, ` ${f} `);
    el.append(l);
  }
}

function meshFormats() {
  return [...$("#mesh-formats").querySelectorAll("input:checked")].map((i) => i.value);
}

async function submit() {
  clearErrors();
  const bar = $("#upload"), label = $("#upload-text");
  const options = state.form.value();
  const formats = meshFormats();
  let job;
  try {
    if (state.tab === "csg") {
      const csg = csgSpec();
      if (!csg) throw new ApiError(422, { title: "Invalid input", detail: "csg: paste or load a CSG spec", field: "csg" });
      job = await (await request("POST", "/v1/jobs", { json: { csg, options, formats } })).json();
    } else {
      if (!state.file) throw new ApiError(422, { title: "Invalid input", detail: "volume: drop or choose a volume file", field: "volume" });
      bar.hidden = false; bar.value = 0;
      job = await upload("/v1/jobs", state.file, JSON.stringify(options), JSON.stringify(formats), (done, total) => {
        bar.value = done / total;
        label.textContent = `uploading ${fmtBytes(done)} of ${fmtBytes(total)}`;
      });
      label.textContent = "uploaded";
    }
  } catch (e) {
    label.textContent = "";
    showProblem(e);
    return;
  } finally {
    setTimeout(() => { bar.hidden = true; }, 1500);
  }
  state.selected = job.id;
  state.shownResult = null;
  refreshJobs();
}
$("#submit-btn").addEventListener("click", submit);

// --- the job list -----------------------------------------------------------------------------

async function refreshJobs() {
  clearTimeout(state.timer);
  if (!state.me) return;
  let delay = 5;
  try {
    const list = await getJSON("/v1/jobs?limit=100");
    state.jobs = list.items;
    renderJobs();
    const active = state.jobs.find((j) => j.status === "queued" || j.status === "running");
    if (active) { // the API says when to ask again
      const resp = await request("GET", `/v1/jobs/${active.id}`);
      delay = Number(resp.headers.get("Retry-After")) || state.me.poll_s;
    }
    text($("#jobs-error"), "");
    const sel = state.jobs.find((j) => j.id === state.selected);
    if (sel && sel.status === "succeeded" && state.shownResult !== sel.id) showResult(sel.id);
  } catch (e) {
    showProblem(e, $("#jobs-error"));
    if (e instanceof ApiError && e.status === 401) { signIn(); return; }
    if (e instanceof ApiError && e.problem && e.status === 503) delay = 5;
  }
  state.timer = setTimeout(refreshJobs, delay * 1000);
}

// The list has no statistics (it stays small): a succeeded job's tet count is asked once.
function fetchTets(jobs) {
  for (const j of jobs) {
    if (j.status !== "succeeded" || j.id in state.tets || state.asking.has(j.id)) continue;
    state.asking.add(j.id);
    getJSON(`/v1/jobs/${j.id}`).then((full) => {
      state.tets[j.id] = full.stats ? full.stats.n_tets : null;
      renderJobs();
    }).catch(() => {}).finally(() => state.asking.delete(j.id));
  }
}

function renderJobs() {
  fetchTets(state.jobs);
  const body = $("#job-table tbody");
  body.replaceChildren();
  $("#jobs-empty").hidden = state.jobs.length > 0;
  for (const j of state.jobs) {
    const r = body.insertRow();
    r.dataset.id = j.id;
    r.dataset.status = j.status;
    r.classList.toggle("selected", j.id === state.selected);
    cell(r, j.input.name || j.input.kind);
    const st = cell(r, j.status);
    st.className = `status ${j.status}`;
    if (j.error) st.title = j.error.detail;
    cell(r, j.progress.stage || "");
    const pc = r.insertCell();
    const p = document.createElement("progress");
    p.max = 1; p.value = j.status === "succeeded" ? 1 : j.progress.fraction;
    pc.append(p);
    if (j.status === "succeeded") cell(r, j.id in state.tets ? fmtInt(state.tets[j.id]) : "…");
    else cell(r, `${fmtInt(j.estimated_tets)} (est.)`);
    cell(r, age(j.created_at));
    const act = r.insertCell();
    const active = j.status === "queued" || j.status === "running";
    const b = document.createElement("button");
    b.textContent = active ? "Cancel" : "Delete";
    b.className = active ? "cancel" : "delete";
    b.addEventListener("click", async (e) => {
      e.stopPropagation();
      try { await request("DELETE", `/v1/jobs/${j.id}`); } catch (err) { showProblem(err, $("#jobs-error")); }
      if (state.selected === j.id && !active) { state.selected = null; $("#result").hidden = true; }
      refreshJobs();
    });
    act.append(b);
    if (j.status === "failed" && j.error) {
      const er = body.insertRow();
      const c = er.insertCell();
      c.colSpan = 7;
      c.className = "error";
      c.textContent = `${j.error.title || "Failed"}: ${j.error.detail}`;
    }
    r.addEventListener("click", () => {
      state.selected = j.id;
      renderJobs();
      if (j.status === "succeeded") showResult(j.id); else $("#result").hidden = true;
    });
  }
}

// --- the result -------------------------------------------------------------------------------

function tableIII(stats) {
  const t = stats.table_iii, pre = stats.preprocessing || {};
  const res = pre.spacing ? (Math.min(...pre.spacing) === Math.max(...pre.spacing) ? fmtNum(pre.spacing[0], 4) : pre.spacing.map((v) => fmtNum(v, 3)).join(" × ")) : "–";
  const cols = [["Voxel size", res], ["V", fmtNum(t.volume, 5)],
    ["Volume fraction", fmtNum(t.volume_fraction, 3)], ["n_tet", fmtInt(t.n_tet)],
    ["mean q", fmtNum(t.mean_q, 4)], ["mean D", fmtNum(t.mean_diameter, 4)],
    ["min q", fmtNum(stats.quality.min, 3)],
    ["dihedral min / max (°)", `${fmtNum(stats.dihedral_deg.min, 3)} / ${fmtNum(stats.dihedral_deg.max, 4)}`],
    ["inverted", fmtInt(stats.validity.inverted)]];
  const table = $("#table-iii");
  table.replaceChildren();
  const h = table.createTHead().insertRow();
  const r = table.createTBody().insertRow();
  for (const [k, v] of cols) { const th = document.createElement("th"); th.textContent = k; h.append(th); cell(r, v); }
}

async function showResult(id) {
  state.shownResult = id;
  const job = await getJSON(`/v1/jobs/${id}`);
  const stats = job.stats;
  $("#result").hidden = false;
  $("#viewer").hidden = true;
  text($("#preview-info"), "");
  text($("#result-name"), job.input.name || "");
  const stem = (job.input.name || "mesh").replace(/(\.nii)?\.[^.]+$/, "");
  const dl = $("#downloads");
  dl.replaceChildren();
  for (const [fmt, path] of Object.entries(job.links.mesh)) {
    const b = document.createElement("button");
    b.textContent = `Download ${fmt}`;
    b.dataset.format = fmt;
    // the API's name (<id>.msh, <id>_patches.vtu ...) with the input's name for the id
    b.addEventListener("click", () => download(path, `${stem}.${fmt}`, (n) => n.replace(id, stem))
      .catch((e) => showProblem(e, $("#preview-info"))));
    dl.append(b);
  }
  const sb = document.createElement("button");
  sb.textContent = "Download stats.json";
  sb.addEventListener("click", () => download(job.links.stats, `${stem}.stats.json`));
  dl.append(sb);
  if (!stats) return;
  tableIII(stats);
  const plots = $("#plots");
  plots.replaceChildren(
    histogram({ edges: stats.quality.histogram.bin_edges, counts: stats.quality.histogram.counts, title: "Tet quality q", xlabel: "q" }),
    histogram({ edges: stats.dihedral_deg.histogram.bin_edges, counts: stats.dihedral_deg.histogram.counts, title: "Dihedral angles", xlabel: "degrees", colour: "#d68a3b" }),
    histogram({ edges: stats.diameter.histogram.bin_edges, counts: stats.diameter.histogram.counts, title: "Tet diameter D (longest edge)", xlabel: "D", colour: "#4a9a5a" }));
}

$("#preview-btn").addEventListener("click", async () => {
  const id = state.shownResult;
  if (!id) return;
  try {
    const buf = await (await request("GET", `/v1/jobs/${id}/preview`)).arrayBuffer();
    const x = parseExtract(buf);
    $("#viewer").hidden = false;
    state.viewer = new Viewer($("#gl"), x);
    const clip = $("#clip");
    clip.max = String(x.header.clip.planes.length);
    clip.value = "0";
    text($("#clip-text"), "off");
    const h = x.header;
    text($("#preview-info"), `${fmtBytes(buf.byteLength)} extract: ${fmtInt(h.arrays.surface_triangles.shape[0])} of ${fmtInt(h.n_faces)} boundary triangles`
      + `${h.surface.decimated ? " (decimated)" : ""}, clip planes across ${h.clip.axis}`);
    legend();
  } catch (e) { showProblem(e, $("#preview-info")); }
});

function qBar() {
  const stops = [0, 0.25, 0.5, 0.75, 1].map((q) => `rgb(${qColour(q).map((c) => Math.round(255 * c)).join(",")}) ${100 * q}%`);
  $("#qbar").style.background = `linear-gradient(to right, ${stops.join(", ")})`;
}

function legend() {
  qBar();
  const names = state.viewer.names();
  const el = $("#legend");
  el.replaceChildren();
  for (const [id, name] of Object.entries(names)) {
    const s = document.createElement("span");
    const i = document.createElement("i");
    i.style.background = `rgb(${PALETTE[id % PALETTE.length].map((c) => Math.round(255 * c)).join(",")})`;
    s.append(i, name);
    el.append(s);
  }
}

$("#colour-by").addEventListener("change", (e) => { state.viewer?.setColour(e.target.value); legend(); });
$("#clip").addEventListener("input", (e) => {
  const i = Number(e.target.value) - 1;
  state.viewer?.setPlane(i);
  const p = state.viewer?.x.header.clip.planes[i];
  text($("#clip-text"), p ? `${state.viewer.x.header.clip.axis} = ${fmtNum(p.position, 4)} (${fmtInt(p.count)} tets)` : "off");
});

// --- start ------------------------------------------------------------------------------------

async function main() {
  const spec = await (await fetch("/openapi.json")).json();
  const schema = resolve(spec, spec.components.schemas.MeshOptions);
  state.form = new OptionsForm($("#options"), schema);
  $("#options").addEventListener("input", scheduleEstimate);
  $("#options").addEventListener("change", scheduleEstimate);
  await signIn();
  document.body.dataset.ready = "1";
}
main().catch((e) => { document.body.textContent = `bccmesh: the page failed to start: ${e.message}`; });
