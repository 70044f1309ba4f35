// The site page: maps, section, revision timeline, progress, actions, downloads, live events.
// Talks only to the public REST API and the SSE stream (docs/service.md).
"use strict";

const state = {
  token: "", role: null, site: null, design: null, designs: [], revisions: [], sites: [],
  current: null, previous: null, original: null, desired: null, parts: null, line: null, error: null,
  changed: null, station: null, stream: null, lastEventId: null, views: {}, shared: null,
  // the section sliders: parameter ranges, moved values, the preview shown (TUNE)
  tune: { params: [], overrides: {}, seq: 0, shownSeq: 0, inFlight: false, pending: false, movedAt: 0, timings: [] },
  preview: null, previewParts: null, previewEdges: null,
  // the machine on the map: the revision's planned driving path, each machine's poses
  path: null, tracks: {},
};
const $ = (id) => document.getElementById(id);
const EVENT_KINDS = ["revision", "progress", "checks", "survey", "survey_failed", "job_failed", "spec", "pose", "unauthorized", "forbidden"];
const TRACK_POSES = 2000; // poses per machine kept on the map
// a machine's track breaks where more than this passed between two of its poses: three
// periods of the slowest default pose rate (1 Hz, the HTTP worker's publish_hz; the ROS
// worker sends 2 Hz), so a missed pose or two still join, a lost stretch does not
const TRACK_GAP_S = 3;
const MAP_IDS = ["current", "desired", "cutfill", "error"];
// the desired surface in every format GET .../revisions/{n}/desired offers (docs/service.md)
// every format GET .../revisions/{n}/desired offers (service/http/routes/revisions.py)
const DOWNLOADS = [
  ["3dm", "3dm", "Rhino"], ["compas", "compas.json", "COMPAS JSON"], ["ply", "ply", "PLY"], ["obj", "obj", "OBJ"],
  ["stl", "stl", "STL"], ["glb", "glb", "glTF binary"], ["landxml", "xml", "LandXML"], ["tif", "tif", "GeoTIFF"],
  ["npy", "npy", "NumPy"], ["json", "json", "map JSON"], ["png", "png", "PNG picture"],
];
// what a survey file's extension says about its body (POST .../surveys)
const UPLOAD_TYPES = {
  json: ["json", "application/json"], tif: ["tif", "image/tiff"], tiff: ["tif", "image/tiff"],
  npy: ["npy", "application/x-npy"], las: ["las", "application/vnd.las"],
  laz: ["laz", "application/vnd.laszip"], ply: ["ply", "application/x-ply"],
};
// roles that may do each kind of write (service/auth.py PERMISSIONS)
const MAY = { "write-survey": ["admin", "designer", "excavator"], "write-design": ["admin", "designer"] };
const PART_KEYS = ["swale", "front_face", "crest", "back_face"];
// "#rrggbb" by part key, one table for the page, the PNGs and the .3dm/GLB materials
// (terrain/part_colours.py), read from GET /v1/spec/part-colours
const PART_LINE_COLOURS = {};

// --- the API ---------------------------------------------------------------------------
function headers(extra = {}) { return state.token ? { Authorization: `Bearer ${state.token}`, ...extra } : extra; }

function problemText(status, statusText, body) {
  try { const p = JSON.parse(body); if (p.detail || p.title) return `${p.title || status}: ${p.detail || ""}`.trim(); } catch (_) { /* not JSON */ }
  return `${status} ${statusText}`;
}

async function request(path, { method = "GET", body, type, kind = "json" } = {}) {
  const init = { method, headers: headers(type ? { "Content-Type": type } : {}) };
  if (body !== undefined) init.body = body;
  const res = await fetch(path, init);
  if (!res.ok) {
    const error = new Error(problemText(res.status, res.statusText, await res.text()));
    error.status = res.status; throw error;
  }
  return kind === "json" ? res.json() : kind === "response" ? res : res.blob();
}
const api = (path, kind = "json") => request(path, { kind });
const sitePath = () => `/v1/sites/${encodeURIComponent(state.site)}`;
const designPath = () => `${sitePath()}/designs/${state.design}`;
const latest = () => state.revisions[state.revisions.length - 1];

function say(text) { const m = $("message"); m.textContent = text || ""; m.hidden = !text; }

async function loadPartColours() {
  const colours = await api("/v1/spec/part-colours");
  Object.assign(PART_LINE_COLOURS, colours);
  Charts.PART_COLOURS.splice(0, Charts.PART_COLOURS.length, ...["outside", ...PART_KEYS].map((k) => colours[k]));
  for (const s of document.querySelectorAll(".swatch[data-part]")) s.style.background = colours[s.dataset.part];
}

// --- role: hide what the token may not do --------------------------------------------------
async function loadRole() {
  try { state.role = (await api("/v1/tokens/me")).role; } catch (e) { state.role = e.status === 401 ? null : "unknown"; }
  $("role").textContent = state.role ? `role: ${state.role}` : "role ?";
  $("role").className = `badge ${state.role ? "on" : "off"}`;
  let any = false;
  for (const [cls, roles] of Object.entries(MAY)) {
    // an unknown role (an older service) shows every control; the API still refuses
    const may = state.role === "unknown" || roles.includes(state.role);
    for (const el of document.querySelectorAll(`.${cls}`)) el.hidden = !may;
    any = any || may;
  }
  $("read-only").hidden = any || !state.role;
}

// --- sites and designs -----------------------------------------------------------------
async function loadSites() {
  state.sites = await api("/v1/sites");
  const tbody = $("sites").tBodies[0];
  tbody.innerHTML = "";
  fillSelect($("site-select"), state.sites.map((s) => [s.name, s.name]), state.site);
  for (const s of state.sites) {
    const tr = row(tbody, [s.name, `${s.frame.cols} x ${s.frame.rows} @ ${s.frame.resolution_m} m`, s.survey_count]);
    tr.dataset.name = s.name;
    tr.classList.toggle("selected", s.name === state.site);
    tr.onclick = () => selectSite(s.name);
  }
}

async function loadDesigns() {
  state.designs = await api(`${sitePath()}/designs`);
  fillSelect($("design-select"), state.designs.map((d) => [d.id, `${d.id}: ${d.name}${d.state === "archived" ? " (archived)" : ""}`]), state.design);
  fillTimelineDesigns();
  const tbody = $("designs").tBodies[0];
  tbody.innerHTML = "";
  for (const d of state.designs) {
    const locked = (d.locked_parts || []).join(", ").replace(/_/g, " ");
    const tr = row(tbody, [d.id, d.name, d.state, d.swell_factor ?? "", locked, d.latest_revision]);
    tr.dataset.design = d.id;
    tr.classList.toggle("selected", d.id === state.design);
    tr.onclick = () => selectDesign(d.id);
  }
  showArchiveButton();
  return state.designs;
}

function fillSelect(select, options, value) {
  select.innerHTML = "";
  for (const [v, label] of options) select.add(new Option(label, v, false, String(v) === String(value)));
}

function row(tbody, cells) {
  const tr = tbody.insertRow();
  for (const c of cells) tr.insertCell().textContent = c === null || c === undefined ? "" : c;
  return tr;
}

async function selectSite(name) {
  Object.assign(state, { site: name, design: null, revisions: [], desired: null, parts: null, line: null, error: null, original: null, station: null, path: null, tracks: {} });
  state.shared.fitted = false;
  rememberInUrl();
  openEvents();
  await loadSites();
  const designs = await loadDesigns();
  const wanted = Number(new URLSearchParams(location.search).get("design"));
  const pick = designs.find((d) => d.id === wanted) || designs[designs.length - 1];
  await loadCurrent();
  if (pick) await selectDesign(pick.id); else clearDesign();
  await loadSiteTimeline();
}

async function selectDesign(id) {
  Object.assign(state, { design: Number(id), revisions: [], desired: null, parts: null, line: null, error: null, original: null, path: null, tracks: {} });
  rememberInUrl();
  $("timeline").tBodies[0].innerHTML = "";
  await loadDesigns();
  buildSliders();
  await loadTracks();
  await loadOriginal();
  await refreshDesign();
}

function clearDesign() {
  buildSliders();
  $("timeline").tBodies[0].innerHTML = "";
  $("progress-text").textContent = "no design yet";
  drawAll();
}

function rememberInUrl() {
  const q = new URLSearchParams();
  if (state.site) q.set("site", state.site);
  if (state.design) q.set("design", state.design);
  history.replaceState(null, "", `${location.pathname}?${q}`);
}

const designRow = () => state.designs.find((d) => d.id === state.design);

// --- revisions, maps, progress ---------------------------------------------------------
async function refreshDesign() {
  if (!state.design) return;
  const after = state.revisions.length ? latest().number : 0;
  const fresh = await api(`${designPath()}/revisions?after=${after}`);
  for (const r of fresh) addRevision(r, after > 0);
  drawTimeline();
  fillCompare();
  if (!latest()) { $("progress-text").textContent = "no revision yet"; drawAll(); return; }
  const n = latest().number;
  $("maps-revision").textContent = `design ${state.design}, revision ${n}`;
  $("downloads-revision").textContent = `design ${state.design}, revision ${n}`;
  showDownloads(n);
  showReport(n);
  await Promise.all([loadRevisionMaps(n), loadProgress(), loadChecks(n), loadPath(n)]);
}

// the design checks of a revision (docs/design.md, Design checks): findings and picture
async function loadChecks(number) {
  const list = $("checks-messages");
  const path = `${designPath()}/revisions/${number}/checks`;
  const revision = state.revisions.find((r) => r.number === number);
  if (revision && revision.checks && revision.checks.state === "pending") {
    // the map went out first; the "checks" event brings the report (docs/service.md)
    list.replaceChildren();
    $("checks-label").textContent = `revision ${number}: checks pending`;
    return;
  }
  try {
    const c = await api(path);
    const drains = c.counts.drains === null ? "no swale" : c.counts.drains ? "swale drains" : "swale does NOT drain";
    $("checks-label").textContent = `revision ${number}: ${drains}${c.stops_draining ? " (stopped draining)" : ""}`;
    list.replaceChildren(...c.messages.map((m) => { const li = document.createElement("li"); li.textContent = m; return li; }));
    const picture = await api(`${path}?format=png`, "blob");
    const img = $("checks-picture");
    if (img.src) URL.revokeObjectURL(img.src);
    img.src = URL.createObjectURL(picture);
  } catch (e) { list.replaceChildren(); $("checks-label").textContent = `not available: ${e.message}`; }
}

// a revision's checks ended: its stored state changes, and the shown report if it is the latest
async function onChecks(data) {
  const revision = state.revisions.find((r) => r.number === data.number);
  if (revision) revision.checks = { ...(revision.checks || {}), state: data.state };
  if (latest() && latest().number === data.number) await loadChecks(data.number);
}

function addRevision(r, fresh) {
  if (state.revisions.some((x) => x.number === r.number)) return; // two refreshes raced
  state.revisions.push(r);
  const v = r.volumes || {};
  const tr = $("timeline").tBodies[0].insertRow(0);
  const parts = Object.entries(r.mean_error_by_part_m || {}).map(([k, e]) => `${k.replace("_", " ")} ${mm(e)}`).join(", ");
  const cells = [
    r.number, dated(r.created_at), r.cause, r.survey_id ?? "",
    fixed(v.cut_m3, 2), fixed(v.fill_m3, 2), `${r.free_parameter} = ${fixed(r.free_value, 3)}`,
    r.balanced ? "yes" : `no (${fixed(r.imbalance_m3, 2)} m\u00b3)`, mm(r.mean_error_m), parts,
    r.moved_share === null || r.moved_share === undefined ? "" : `${(100 * r.moved_share).toFixed(0)} %`,
  ];
  for (const c of cells) tr.insertCell().textContent = c;
  tr.cells[1].title = r.created_at;
  tr.insertCell().append(...reportControls(r.number));
  tr.dataset.number = r.number;
  if (fresh) tr.classList.add("fresh");
}

// a time in the browser's zone with its date and zone: "Fri 25 Dec 2026 14:05 CET"
const DATED = new Intl.DateTimeFormat("en-GB", {
  weekday: "short", day: "numeric", month: "short", year: "numeric", hour: "2-digit", minute: "2-digit",
  hourCycle: "h23", timeZoneName: "short",
});
function dated(iso) {
  const at = new Date(iso);
  if (Number.isNaN(at.getTime())) return "";
  const p = Object.fromEntries(DATED.formatToParts(at).map((x) => [x.type, x.value]));
  return `${p.weekday} ${p.day} ${p.month} ${p.year} ${p.hour}:${p.minute} ${p.timeZoneName}`;
}
const localZone = () => `${Intl.DateTimeFormat().resolvedOptions().timeZone}, ${dated(new Date().toISOString()).split(" ").pop()}`;

function fixed(value, digits) { return typeof value === "number" ? value.toFixed(digits) : ""; }
function mm(m) { return typeof m === "number" ? `${(1000 * m).toFixed(1)} mm` : ""; }

// the site's coordinate system, which the axes and the hover readout are written in
function showCrs(frame) {
  const el = $("map-crs");
  el.dataset.crs = frame && frame.crs ? frame.crs : "";
  el.textContent = !frame ? "" : frame.crs
    ? `Coordinates: ${frame.crs}, east (E) and north (N) in metres.`
    : "Coordinates: site-local x and y in metres (the site has no CRS).";
}

async function loadCurrent() {
  const site = state.sites.find((s) => s.name === state.site);
  state.shared.frame = site ? site.frame : null;
  showCrs(state.shared.frame);
  if (!site || !site.latest_survey_id) { state.current = null; state.changed = null; drawAll(); return; }
  $("current-survey").textContent = `#${site.latest_survey_id}`;
  state.current = Maps.decode(await api(`${sitePath()}/surveys/${site.latest_survey_id}/map?format=json`));
  await loadChanged();
  if (!state.shared.fitted) fitViews();
  drawAll();
}

// the cells the latest survey changed against the one before (the machine's work shows here)
async function loadChanged() {
  state.changed = null;
  const surveys = await api(`${sitePath()}/surveys?limit=1000`);
  state.changedFrom = surveys.length < 2 ? null : surveys[surveys.length - 2].id;
  if (surveys.length < 2) { machineNote(); return; }
  const prev = surveys[surveys.length - 2];
  state.previous = Maps.decode(await api(`${sitePath()}/surveys/${prev.id}/map?format=json`));
  const { rows, cols } = state.current.frame, out = [];
  for (let r = 0; r < rows; r++) for (let c = 0; c < cols; c++) {
    const i = r * cols + c;
    if (Math.abs(state.current.z[i] - state.previous.z[i]) >= 0.05) out.push([r, c]);
  }
  state.changed = out;
  machineNote();
}

function machineNote() {
  const p = state.path, parts = [];
  if (p && p.error) parts.push(`No driving path: ${p.error}.`);
  else if (p) parts.push(`Planned driving path (revision ${p.revision}): ${fixed(p.length_m, 1)} m, ${fixed(Math.abs(p.offset_m), 2)} m ${p.offset_m >= 0 ? "left" : "right"} of the ${p.base.replace("_", " ")}, ${fixed(p.clearance_m, 1)} m clear of the design, every worked cell within ${fixed(p.reach_max_m, 1)} m.`);
  const tracks = Object.values(state.tracks).filter((t) => t.poses.length);
  for (const t of tracks) {
    const [x, y, h, at] = t.poses[t.poses.length - 1], runs = Maps.trackRuns(t.poses, TRACK_GAP_S).length;
    parts.push(`Machine ${t.name}: at x ${x.toFixed(2)} m, y ${y.toFixed(2)} m, heading ${Math.round((h * 180) / Math.PI) + 0}\u00b0 (0 = east) at ${dated(new Date(at).toISOString())}, ${t.poses.length} poses${runs > 1 ? ` in ${runs} runs (${runs - 1} gap${runs > 2 ? "s" : ""} of over ${TRACK_GAP_S} s)` : ""}.`);
  }
  if (!tracks.length && state.design) parts.push("No machine has reported a pose for this design yet (a worker with --machine NAME reports it).");
  parts.push(state.changed ? `Magenta: ${state.changed.length} cells changed by at least 5 cm since survey #${state.changedFrom}.` : "Changed cells appear once a second survey arrives.");
  const el = $("machine-note");
  el.textContent = parts.join(" ");
  el.dataset.poses = tracks.reduce((n, t) => n + t.poses.length, 0);
  el.dataset.runs = tracks.reduce((n, t) => n + Maps.trackRuns(t.poses, TRACK_GAP_S).length, 0);
}

async function loadOriginal() {
  const d = designRow();
  state.original = null;
  if (d && d.original_survey_id) {
    try { state.original = Maps.decode(await api(`${sitePath()}/surveys/${d.original_survey_id}/map?format=json`)); } catch (e) { say(`original survey: ${e.message}`); }
  }
}

async function loadRevisionMaps(n) {
  const base = `${designPath()}/revisions/${n}`;
  const get = (path) => api(path).catch((e) => { say(`${path}: ${e.message}`); return null; });
  const [desired, parts, line, error] = await Promise.all([
    get(`${base}/desired?format=json`), get(`${base}/parts?format=json`), get(`${base}/line`),
    api(`${designPath()}/progress/error-map?format=json`).catch(() => null),
  ]);
  state.desired = desired && Maps.decode(desired);
  state.parts = parts && Maps.decode(parts);
  state.partEdges = state.parts ? Maps.partEdges(state.parts) : null;
  state.line = line ? line.design_line_xy : null;
  state.error = error && Maps.decode(error);
  if (state.station === null) state.station = defaultStation();
  drawAll();
}

async function loadProgress() {
  try {
    const p = await api(`${designPath()}/progress`);
    $("progress-bar").style.width = `${(100 * p.moved_share).toFixed(1)}%`;
    $("progress-revision").textContent = `revision ${p.revision}, survey ${p.survey_id}`;
    const err = p.mean_error_m === null ? "n/a" : mm(p.mean_error_m);
    $("progress-text").textContent =
      `${(100 * p.moved_share).toFixed(1)} % of the volume moved; mean error ${err} over ${p.error_cells} worked cells`;
    const tbody = $("progress-parts").tBodies[0];
    tbody.innerHTML = "";
    const by = p.mean_error_by_part_m || {}, top = Math.max(0.001, ...Object.values(by));
    for (const key of PART_KEYS) {
      if (!(key in by)) continue;
      const tr = row(tbody, [key.replace("_", " "), mm(by[key]), ""]);
      tr.dataset.part = key;
      const bar = document.createElement("span"); bar.className = "part-bar";
      bar.style.width = `${(100 * by[key]) / top}%`; bar.style.background = PART_LINE_COLOURS[key];
      tr.cells[2].appendChild(bar);
    }
  } catch (e) { $("progress-text").textContent = e.message; }
}

// --- drawing ----------------------------------------------------------------------------
// The height scale spans every height map shown, widened to whole steps of a tenth of its
// span or so: a preview that moves a crest by centimetres keeps the scale, and with it the
// current map's picture and every legend as they are.
function scales() {
  const desired = shownDesired();
  const lohi = heightRange(state.current, desired, state.original) || [0, 1];
  const cutfill = state.current && desired ? difference(desired, state.current) : null;
  const was = state.scales || {};
  return {
    height: sameScale(was.height, Maps.heightScale(Maps.roundedOut(lohi, 8))), cutfill,
    cutfillScale: sameScale(was.cutfillScale, Maps.cutFillScale(Maps.absMax(cutfill))),
    error: sameScale(was.error, Maps.errorScale()),
  };
}

// the [lo, hi] of the heights of maps, each map's found once
const ranges = new WeakMap();
function heightRange(...maps) {
  let lo = Infinity, hi = -Infinity;
  for (const m of maps.filter(Boolean)) {
    if (!ranges.has(m)) ranges.set(m, Maps.range(m));
    const r = ranges.get(m);
    if (r) { lo = Math.min(lo, r[0]); hi = Math.max(hi, r[1]); }
  }
  return Number.isFinite(lo) ? [lo, hi] : null;
}

// the scale shown before when it is the same (its colour table made already), else s
function sameScale(old, s) { return old && old.name === s.name && old.lo === s.lo && old.hi === s.hi ? old : s; }

// desired - current, once per pair of maps (a redraw without a new preview makes none)
const differences = new WeakMap();
function difference(desired, current) {
  const known = differences.get(desired);
  if (known && known.current === current) return known.map;
  const map = Maps.difference(desired, current);
  differences.set(desired, { current, map });
  return map;
}

// milliseconds of each step of the last drawAll (the slider's timings carry them)
function timed(steps, name, fn) { const t0 = performance.now(), v = fn(); steps[name] = performance.now() - t0; return v; }

function drawAll() {
  const steps = {};
  const s = timed(steps, "scales", scales);
  const desired = shownDesired(), saved = state.desired || desired;
  const [shadeCurrent, shadeDesired, shadeSaved] = timed(steps, "hillshade", () => [
    state.current && shade(state.current), desired && shade(desired), saved && shade(saved),
  ]);
  const previewed = state.preview && state.desired; // a preview is drawn from the saved maps
  const savedCutfill = previewed && state.current ? difference(state.desired, state.current) : null;
  const layers = timed(steps, "pictures", () => ({
    current: state.current && picture(state.current, s.height, shadeCurrent),
    desired: desired && picture(desired, s.height, shadeDesired, previewed && { map: state.desired, shade: shadeSaved }),
    cutfill: s.cutfill && picture(s.cutfill, s.cutfillScale, shadeDesired, savedCutfill && { map: savedCutfill, shade: shadeSaved }),
    // the error is the survey's against the saved revision: a preview leaves it as it is
    error: state.error && picture(state.error, s.error, shadeSaved),
  }));
  timed(steps, "legends", () => {
    legend("current-legend", s.height); legend("desired-legend", s.height);
    legend("cutfill-legend", s.cutfillScale); legend("error-legend", s.error);
  });
  state.scales = s;
  const sect = sectionLine();
  for (const id of MAP_IDS) {
    const v = state.views[id];
    v.layer = layers[id];
    v.emptyText = id === "current" ? "no survey yet" : state.design ? "no revision yet" : "no design yet";
    v.overlays = {
      line: state.line, partEdges: shownEdges(), section: sect && [sect.a, sect.b], cursor: state.cursor,
      changed: id === "current" ? state.changed : null, path: state.path && state.path.path_xy_m,
      machines: Object.values(state.tracks),
    };
  }
  $("desired-preview").hidden = !state.preview;
  timed(steps, "views", redraw);
  timed(steps, "section", () => drawSection(sect));
  state.drawSteps = steps;
}

// a legend drawn again only when its scale changed
function legend(id, s) {
  const el = $(id);
  if (el.dataset.scale === s.name && Number(el.dataset.lo) === s.lo && Number(el.dataset.hi) === s.hi && el.firstChild) return;
  Maps.legend(el, s);
}

// the hillshade of a map, made once per map; a preview's is the saved desired map's with
// only the cells it changed (and their neighbours) shaded again
const shades = new WeakMap();
function shade(map) {
  if (!shades.has(map)) {
    const base = map === state.preview && state.desired && Maps.sameGrid(map, state.desired) && shades.get(state.desired);
    shades.set(map, base ? Maps.hillshadeChanged(map, state.desired, base) : Maps.hillshade(map));
  }
  return shades.get(map);
}

// a map's picture in a scale and shade, kept while they stay (a preview leaves the current
// map's and, while the height scale holds, its picture as they were); given base, the map
// it was made from ({map, shade}: the saved one under a preview), and base's picture in the
// same scale, only the cells that differ from base are painted again
const pictures = new WeakMap();
function picture(map, s, shadeOf, base) {
  const key = `${s.name} ${s.lo} ${s.hi}`, kept = pictures.get(map);
  if (kept && kept.key === key && kept.shade === shadeOf) return kept.canvas;
  const from = base && base.map !== map && Maps.sameGrid(map, base.map) && pictures.get(base.map);
  const canvas = from && from.key === key && from.shade === base.shade && shadeOf
    ? Maps.pictureChanged(map, s, shadeOf, base.map, base.shade, from.canvas)
    : Maps.picture(map, s, shadeOf);
  pictures.set(map, { key, shade: shadeOf, canvas });
  return canvas;
}

function redraw() { for (const id of MAP_IDS) state.views[id].draw(); }

function sizeCanvases() {
  const f = state.shared.frame;
  for (const id of MAP_IDS) {
    const c = $(`${id}-map`), w = c.clientWidth;
    const aspect = f ? (f.rows / f.cols) : 0.6;
    // at most half the window's height: a whole map fits in the first screen below the notes
    const top = Math.max(200, Math.min(560, window.innerHeight / 2));
    c.style.height = `${Math.round(Math.min(top, Math.max(200, (w - 62) * aspect + 42)))}px`;
  }
}

function fitViews() {
  sizeCanvases();
  const f = state.shared.frame, c = $("current-map");
  if (!f) return;
  state.shared.view = Maps.fitView(f, c.clientWidth, c.clientHeight);
  state.shared.fitted = true;
}

// --- the section: across the design line at a station, or along x without a line --------
function defaultStation() {
  const f = state.shared.frame;
  if (state.line && state.line.length > 1) {
    const mid = state.line[Math.floor(state.line.length / 2)];
    return { x: mid[0], y: mid[1] };
  }
  return f ? { x: f.origin_x_m + (f.cols * f.resolution_m) / 2, y: f.origin_y_m + (f.rows * f.resolution_m) / 2 } : null;
}

function nearestOnLine(line, x, y) {
  let best = null, chain = 0;
  for (let i = 0; i + 1 < line.length; i++) {
    const [ax, ay] = line[i], [bx, by] = line[i + 1], dx = bx - ax, dy = by - ay, len = Math.hypot(dx, dy);
    if (!len) continue;
    const t = Math.min(1, Math.max(0, ((x - ax) * dx + (y - ay) * dy) / (len * len)));
    const px = ax + t * dx, py = ay + t * dy, d = Math.hypot(x - px, y - py);
    if (!best || d < best.d) best = { d, px, py, ux: dx / len, uy: dy / len, station: chain + t * len };
    chain += len;
  }
  return best;
}

function sectionLine() {
  const f = state.shared.frame, at = state.station;
  if (!f || !at) return null;
  const W = f.cols * f.resolution_m, H = f.rows * f.resolution_m;
  const near = state.line && state.line.length > 1 ? nearestOnLine(state.line, at.x, at.y) : null;
  if (!near) {
    const y = at.y;
    return { a: [f.origin_x_m, y], b: [f.origin_x_m + W, y], marker: null, label: `along x at y = ${y.toFixed(2)} m (no design line)` };
  }
  // perpendicular to the line, clipped to the site, up to a third of the site's diagonal each side
  const nx = -near.uy, ny = near.ux, half = Math.hypot(W, H) / 3, inside = (t) => {
    const x = near.px + nx * t, y = near.py + ny * t;
    return x >= f.origin_x_m && x <= f.origin_x_m + W && y >= f.origin_y_m && y <= f.origin_y_m + H;
  };
  let t0 = -half, t1 = half;
  while (t0 < 0 && !inside(t0)) t0 += f.resolution_m / 2;
  while (t1 > 0 && !inside(t1)) t1 -= f.resolution_m / 2;
  [t0, t1] = trimToFootprint([near.px, near.py], [nx, ny], t0, t1);
  return {
    a: [near.px + nx * t0, near.py + ny * t0], b: [near.px + nx * t1, near.py + ny * t1], marker: -t0,
    label: `across the design line at station ${near.station.toFixed(2)} m (x = ${near.px.toFixed(2)} m, y = ${near.py.toFixed(2)} m)`,
  };
}

// the stretch [t0, t1] of a section (P + n t) over the design's footprint, with a margin
// of half the footprint's width on each side
function trimToFootprint(p, n, t0, t1) {
  const parts = shownParts();
  if (!parts) return [t0, t1];
  const step = parts.frame.resolution_m / 2, ts = [];
  for (let t = t0; t <= t1; t += step) ts.push(t);
  const labels = Charts.sample(parts, ts.map((t) => [p[0] + n[0] * t, p[1] + n[1] * t]));
  const inside = ts.filter((t, i) => labels[i] > 0);
  if (!inside.length) return [t0, t1];
  const a = inside[0], b = inside[inside.length - 1], margin = Math.max(1, (b - a) / 2);
  return [Math.max(t0, a - margin), Math.min(t1, b + margin)];
}

function drawSection(sect) {
  const svg = $("section");
  if (!sect || !state.current) { svg.innerHTML = ""; $("section-label").textContent = ""; return; }
  $("section-label").textContent = sect.label;
  const f = state.shared.frame, step = f.resolution_m / 2;
  const length = Math.hypot(sect.b[0] - sect.a[0], sect.b[1] - sect.a[1]);
  const n = Math.max(2, Math.floor(length / step) + 1), distances = [], points = [];
  for (let i = 0; i < n; i++) {
    const t = (i * step) / length;
    distances.push(i * step);
    points.push([sect.a[0] + t * (sect.b[0] - sect.a[0]), sect.a[1] + t * (sect.b[1] - sect.a[1])]);
  }
  const series = [["original", state.original], ["current", state.current], ["desired", shownDesired()]]
    .filter(([, m]) => m).map(([name, m]) => ({ name, values: Charts.sample(m, points) }));
  const pick = $("exaggeration").value, parts = shownParts() ? Charts.sample(shownParts(), points) : null;
  const used = Charts.section(svg, {
    distances, series, parts, exaggeration: pick === "auto" ? "auto" : Number(pick), marker: sect.marker,
  });
  state.sectionShown = used && { distances, series, parts, used };
  if (state.sectionProbe !== undefined) sectionReadout(state.sectionProbe);
  $("exaggeration-used").textContent = used
    ? `drawn at vertical exaggeration ${used.exaggeration}:1${used.exaggeration === 1 ? " (true to scale)" : ""}${used.clipped ? "; heights beyond the plot are cut off" : ""}`
    : "";
}

// --- the timeline charts ----------------------------------------------------------------
function drawTimeline() {
  const revs = state.revisions, numbers = revs.map((r) => r.number);
  Charts.series($("volumes"), {
    numbers, unit: "m\u00b3",
    lines: [
      { name: "cut", label: "cut", colour: "#c53030", values: revs.map((r) => r.volumes && r.volumes.cut_m3) },
      { name: "fill", label: "fill", colour: "#2b6cb0", values: revs.map((r) => r.volumes && r.volumes.fill_m3) },
    ],
  });
  const free = revs.length ? latest().free_parameter : "";
  $("free-name").textContent = free;
  const unit = /_deg$/.test(free) ? "deg" : /_m$/.test(free) ? "m" : "";
  Charts.series($("free-chart"), {
    numbers, unit, lines: [{ name: "free", label: free, colour: "#4a5560", values: revs.map((r) => r.free_value) }],
  });
  const toMm = (v) => (typeof v === "number" ? 1000 * v : null);
  const lines = [{ name: "overall", label: "worked parts", colour: "#1d2329", values: revs.map((r) => toMm(r.mean_error_m)) }];
  for (const key of PART_KEYS) {
    if (revs.some((r) => r.mean_error_by_part_m && key in r.mean_error_by_part_m)) {
      lines.push({ name: key, label: key.replace("_", " "), colour: PART_LINE_COLOURS[key], values: revs.map((r) => toMm((r.mean_error_by_part_m || {})[key])) });
    }
  }
  Charts.series($("error-chart"), { numbers, unit: "mm", lines });
  $("error-key").innerHTML = "";
  for (const l of lines) {
    const k = document.createElement("span"); k.className = "key"; k.style.setProperty("--key", l.colour);
    k.textContent = l.label; $("error-key").append(k, " ");
  }
}

// --- hover ------------------------------------------------------------------------------
function onHover(at) {
  const el = $("hover"), f = state.shared.frame;
  const cell = at && f ? Maps.cellAt(f, at[0], at[1]) : null;
  state.cursor = cell ? at : null;
  for (const id of MAP_IDS) state.views[id].overlays.cursor = state.cursor;
  redraw();
  if (!cell) { el.textContent = "hover or tap a map for its position and the cell's values"; delete el.dataset.row; delete el.dataset.col; delete el.dataset.x; delete el.dataset.y; return; }
  const i = cell.row * f.cols + cell.col, val = (m) => (m ? m.z[i] : NaN);
  const num = (v, unit, sign) => (Number.isNaN(v) ? "unknown" : `${sign && v >= 0 ? "+" : ""}${v.toFixed(3)} ${unit}`);
  const desired = shownDesired();
  const cut = Math.fround(val(desired) - val(state.current));
  const part = shownParts() ? Charts.PART_NAMES[val(shownParts())] || "" : "";
  el.dataset.row = cell.row; el.dataset.col = cell.col; el.dataset.x = at[0]; el.dataset.y = at[1];
  el.textContent = [
    `${Maps.positionText(f, at[0], at[1])} (row ${cell.row}, col ${cell.col})`,
    `current ${num(val(state.current), "m")}`, `desired ${num(val(desired), "m")}${state.preview ? " (preview)" : ""}`,
    `cut/fill ${num(cut, "m", true)}`, `error ${num(val(state.error), "m", true)}`,
    part ? `part ${part}` : "",
  ].filter(Boolean).join(" \u00b7 ");
}

// --- the charts' readout: the value of the point nearest a tap or the mouse, within 30 px
// (a point's title is a tooltip that a finger cannot reach, and a 7 px dot is hard to hit)
function setUpChartReadout() {
  const el = $("chart-readout");
  const show = (svg, e) => {
    let best = null, bestPx = 30;
    for (const c of svg.querySelectorAll("circle")) {
      const b = c.getBoundingClientRect(), px = Math.hypot(b.x + b.width / 2 - e.clientX, b.y + b.height / 2 - e.clientY);
      if (px < bestPx) { best = c; bestPx = px; }
    }
    const title = best && best.querySelector("title");
    if (title) { el.textContent = title.textContent; el.dataset.point = title.textContent; }
  };
  for (const id of ["volumes", "free-chart", "error-chart"]) {
    const svg = $(id);
    svg.addEventListener("pointerdown", (e) => show(svg, e));
    svg.addEventListener("pointermove", (e) => { if (e.pointerType === "mouse") show(svg, e); });
  }
}

// --- the section's readout: the heights at a distance, under a mouse or a finger ----------
function setUpSectionReadout() {
  const svg = $("section");
  const at = (e) => {
    const box = svg.getBoundingClientRect(), w = svg.viewBox.baseVal.width || box.width;
    return ((e.clientX - box.left) * w) / box.width;
  };
  svg.addEventListener("pointermove", (e) => { if (e.pointerType === "mouse") sectionReadout(at(e)); });
  svg.addEventListener("pointerdown", (e) => sectionReadout(at(e)));
  svg.addEventListener("pointerleave", (e) => { if (e.pointerType === "mouse") sectionReadout(undefined); });
}

// the readout at x px of the section's plot (undefined: none), a probe line drawn there
function sectionReadout(px) {
  const el = $("section-readout"), shown = state.sectionShown, svg = $("section");
  state.sectionProbe = px;
  svg.querySelector(".probe")?.remove();
  const u = shown && px !== undefined ? (px - shown.used.x0) / (shown.used.x1 - shown.used.x0) : NaN;
  if (!(u >= 0 && u <= 1)) {
    el.textContent = "hover or tap the section for the heights there"; delete el.dataset.distance; return;
  }
  const { distances, series, parts, used } = shown;
  const d = used.d0 + u * (used.d1 - used.d0);
  let i = 0;
  distances.forEach((x, k) => { if (Math.abs(x - d) < Math.abs(distances[i] - d)) i = k; });
  const line = document.createElementNS("http://www.w3.org/2000/svg", "line");
  const x = used.x0 + ((distances[i] - used.d0) / (used.d1 - used.d0)) * (used.x1 - used.x0);
  for (const [k, v] of Object.entries({ class: "probe", x1: x, x2: x, y1: used.top, y2: used.bottom })) line.setAttribute(k, v);
  svg.appendChild(line);
  const heights = series.map((s) => `${s.name} ${Number.isNaN(s.values[i]) ? "unknown" : `${s.values[i].toFixed(3)} m`}`);
  const part = parts && !Number.isNaN(parts[i]) ? `part ${Charts.PART_NAMES[parts[i]]}` : "";
  el.dataset.distance = distances[i];
  el.textContent = [`${distances[i].toFixed(2)} m from A`, ...heights, part].filter(Boolean).join(" \u00b7 ");
}

// --- panels that fold away, each remembered in this browser ---------------------------------
// folded on a first visit from a phone (the page would be several screens of them)
const FOLDED_ON_A_PHONE = ["actions-panel", "checks-panel", "overview", "events-panel"];

function setUpFolds() {
  const phone = window.matchMedia("(max-width: 600px)").matches;
  for (const fold of document.querySelectorAll("details.fold")) {
    const key = `embank-fold:${fold.dataset.fold}`, kept = localStorage.getItem(key);
    fold.open = kept !== null ? kept === "open" : !(phone && FOLDED_ON_A_PHONE.includes(fold.dataset.fold));
    // the reader's choice is kept (a click or a key on the heading), never a default
    fold.querySelector("summary").addEventListener("click", () => localStorage.setItem(key, fold.open ? "closed" : "open"));
    fold.addEventListener("toggle", () => {
      // drawn while folded at no width: draw again at the panel's size
      if (fold.open) { if (fold.dataset.fold === "maps") fitViews(); drawAll(); drawTimeline(); }
    });
  }
}

// the height of the header where it stays on top (desktop), which a sticky readout sits under
function headerHeight() {
  const h = document.querySelector("header"), sticky = getComputedStyle(h).position === "sticky";
  document.documentElement.style.setProperty("--header-h", `${sticky ? h.offsetHeight : 0}px`);
}

// a click (or a tap, where there is no hover) places the section and shows the cell
function onPick(at) {
  state.station = { x: at[0], y: at[1] };
  drawAll();
  onHover(at);
}

// --- actions ----------------------------------------------------------------------------
function status(id, text, bad) { const el = $(id); el.textContent = text; el.classList.toggle("bad", !!bad); }

function uploadSurvey(event) {
  event.preventDefault();
  const file = $("upload-file").files[0];
  if (!file) return;
  const ext = file.name.split(".").pop().toLowerCase(), kind = UPLOAD_TYPES[ext];
  if (!kind) { status("upload-status", `unknown file type .${ext}`, true); return; }
  const xhr = new XMLHttpRequest(), bar = $("upload-progress");
  window.__uploadProgress = [];
  bar.value = 0;
  xhr.open("POST", `${sitePath()}/surveys?source=${encodeURIComponent($("upload-source").value)}&format=${kind[0]}`);
  for (const [k, v] of Object.entries(headers({ "Content-Type": kind[1] }))) xhr.setRequestHeader(k, v);
  xhr.upload.onprogress = (e) => {
    if (!e.lengthComputable) return;
    bar.value = e.loaded / e.total; window.__uploadProgress.push(e.loaded / e.total);
    status("upload-status", `sending ${(100 * bar.value).toFixed(0)} % of ${(file.size / 1e6).toFixed(2)} MB`);
  };
  xhr.onload = () => {
    if (xhr.status === 201) {
      bar.value = 1;
      const s = JSON.parse(xhr.responseText);
      status("upload-status", `survey #${s.id} accepted`);
    } else status("upload-status", problemText(xhr.status, xhr.statusText, xhr.responseText), true);
  };
  xhr.onerror = () => status("upload-status", "the upload failed: no answer from the service", true);
  status("upload-status", "sending ...");
  xhr.send(file);
}

async function createDesign(event) {
  event.preventDefault();
  const file = $("design-spec").files[0];
  let spec;
  try { spec = JSON.parse(await file.text()); } catch (e) { status("design-status", `${file.name} is not JSON: ${e.message}`, true); return; }
  status("design-status", "computing revision 1 ...");
  try {
    const d = await request(`${sitePath()}/designs`, { method: "POST", type: "application/json", body: JSON.stringify({ name: $("design-name").value.trim(), spec }) });
    status("design-status", `design ${d.id} created`);
    await selectDesign(d.id);
  } catch (e) { status("design-status", e.message, true); }
}

function showArchiveButton() {
  const d = designRow(), b = $("archive-button");
  b.disabled = !d;
  b.textContent = d && d.state === "archived" ? `make design ${d.id} active again` : d ? `archive design ${d.id}` : "archive design";
}

async function archiveDesign() {
  const d = designRow();
  if (!d) return;
  const next = d.state === "archived" ? "active" : "archived";
  try {
    const done = await request(designPath(), { method: "PATCH", type: "application/json", body: JSON.stringify({ state: next }) });
    status("archive-status", `design ${done.id} is ${done.state}`);
    await loadDesigns();
  } catch (e) { status("archive-status", e.message, true); }
}

// --- TUNE: section sliders -> preview -> save as a spec revision --------------------------
// One preview in flight at a time: moves made meanwhile wait and go as one request with the
// newest values, so answers arrive in the order sent and an older one never replaces a newer.
// No debounce: a drag's first move goes at once, the ones during its answer wait as one.
const shownDesired = () => state.preview || state.desired;
// the part layer and its outlines of what the desired map shows (the preview's, when it has them)
const shownParts = () => (state.preview && state.previewParts) || state.parts;
const shownEdges = () => (state.preview && state.previewParts ? state.previewEdges : state.partEdges);

async function loadParameters() {
  try { state.tune.params = await api("/v1/spec/section-parameters"); } catch (_) { state.tune.params = []; }
}

function tuneText(v, unit) { return unit === "deg" ? `${v.toFixed(1)}\u00b0` : `${v.toFixed(2)} m`; }

// one slider per section parameter the spec gives as a number or a {value, ...} base
function buildSliders() {
  const t = state.tune, box = $("tune-sliders"), d = designRow();
  Object.assign(t, { overrides: {}, epoch: (t.epoch || 0) + 1, pending: false });
  clearPreview();
  box.innerHTML = "";
  const free = d && d.spec.balance ? d.spec.balance.free_parameter : null, skipped = [];
  for (const p of d ? t.params : []) {
    const [part, name] = p.path.split(".");
    const given = (d.spec[part] || {})[name];
    const modulated = given !== null && typeof given === "object" && typeof given.value === "number";
    const value = modulated ? given.value : given;
    if (typeof value !== "number") { skipped.push(p.path); continue; }
    const path = modulated ? `${p.path}.value` : p.path, step = p.unit === "deg" ? 0.1 : 0.01;
    const label = document.createElement("label"), caption = document.createElement("span");
    const out = document.createElement("output"), input = document.createElement("input");
    caption.textContent = p.path.replace(".", " ").replace(/_/g, " ") + (p.path === free ? " (balanced, free)" : "");
    out.textContent = tuneText(value, p.unit);
    Object.assign(input, {
      type: "range", step, value,
      min: p.minimum + (p.exclusive_minimum ? step : 0), max: p.maximum - (p.exclusive_maximum ? step : 0),
      disabled: p.path === free,
    });
    input.setAttribute("aria-label", path);
    Object.assign(input.dataset, { path, saved: value, unit: p.unit });
    input.oninput = () => onSlide(input);
    label.dataset.path = path;
    label.append(caption, out, input);
    box.appendChild(label);
  }
  $("tune-state").textContent = d ? `design ${d.id}${skipped.length ? `; not in the spec as a number: ${skipped.join(", ")}` : ""}` : "";
  $("tune-volumes").textContent = "move a slider to preview";
  $("tune-save").disabled = $("tune-reset").disabled = true;
}

function onSlide(input) {
  const t = state.tune, value = Number(input.value), saved = Number(input.dataset.saved);
  if (value === saved) delete t.overrides[input.dataset.path]; else t.overrides[input.dataset.path] = value;
  input.parentElement.classList.toggle("moved", value !== saved);
  input.parentElement.querySelector("output").textContent = tuneText(value, input.dataset.unit);
  t.movedAt = performance.now();
  $("tune-save").disabled = $("tune-reset").disabled = !Object.keys(t.overrides).length;
  sendPreview(); // at once, or with the newest values when the one in flight is answered
}

async function sendPreview() {
  const t = state.tune;
  if (t.inFlight) { t.pending = true; return; }
  const seq = ++t.seq, epoch = t.epoch, movedAt = t.movedAt, overrides = { ...t.overrides };
  if (!Object.keys(overrides).length) { t.shownSeq = seq; clearPreview(); $("tune-volumes").textContent = "the saved spec"; drawAll(); return; }
  t.inFlight = true; t.pending = false;
  try {
    const sent = performance.now();
    const p = await request(`${designPath()}/preview?format=json`, { method: "POST", type: "application/json", body: JSON.stringify({ overrides }) });
    if (epoch !== t.epoch || seq <= t.shownSeq) return; // an answer for another spec or older than the one shown
    const answered = performance.now();
    t.shownSeq = seq;
    takePreview(p);
    const decoded = performance.now();
    showPreview(p, seq, overrides);
    drawAll();
    const drawn = performance.now();
    // per move: from the newest move this request carries to its answer drawn
    t.timings.push({
      seq, ms: drawn - movedAt, waitMs: sent - movedAt, answerMs: answered - sent, drawMs: drawn - answered,
      steps: { decode: decoded - answered, ...state.drawSteps },
    });
    status("tune-status", "");
  } catch (e) {
    if (epoch === t.epoch && seq > t.shownSeq) status("tune-status", e.message, true);
  } finally {
    t.inFlight = false;
    if (t.pending) sendPreview();
  }
}

// the preview's desired map and part layer; its outlines are the saved ones while its parts
// are the saved revision's (a slope move leaves them, a width move moves them)
function takePreview(p) {
  const parts = p.parts ? Maps.decode(p.parts) : null;
  state.preview = p.desired ? Maps.decode(p.desired) : null;
  const same = (a, b) => a && b && Maps.sameGrid(a, b) && Maps.sameValues(a.z, b.z);
  if (!parts || !state.preview) { state.previewParts = state.previewEdges = null; return; }
  if (same(parts, state.parts)) { state.previewParts = state.parts; state.previewEdges = state.partEdges; return; }
  if (!same(parts, state.previewParts)) { state.previewParts = parts; state.previewEdges = Maps.partEdges(parts); }
}

function clearPreview() { state.preview = state.previewParts = state.previewEdges = null; }

function showPreview(p, seq, overrides) {
  const v = p.volumes, saved = latest() && latest().volumes, el = $("tune-volumes");
  const balance = p.balanced ? "balanced" : `NOT balanced: ${fixed(p.imbalance_m3, 2)} m\u00b3 off`;
  el.textContent = [
    `preview on survey #${p.survey_id}: cut ${fixed(v.cut_m3, 2)} m\u00b3`, `fill ${fixed(v.fill_m3, 2)} m\u00b3`,
    `fill \u2212 cut ${fixed(v.net_m3, 2)} m\u00b3`, `${p.free_parameter} = ${fixed(p.free_value, 3)} (${balance})`,
    saved ? `saved revision ${latest().number}: cut ${fixed(saved.cut_m3, 2)}, fill ${fixed(saved.fill_m3, 2)} m\u00b3` : "",
  ].filter(Boolean).join(" \u00b7 ");
  Object.assign(el.dataset, { seq, cut: v.cut_m3, fill: v.fill_m3, free: p.free_value, overrides: JSON.stringify(overrides) });
  const freeInput = document.querySelector(`#tune-sliders input[data-path^="${p.free_parameter}"]`);
  if (freeInput) freeInput.parentElement.querySelector("output").textContent = `${fixed(p.free_value, 3)} m`;
}

async function saveTune() {
  const overrides = { ...state.tune.overrides };
  if (!Object.keys(overrides).length) return;
  status("tune-status", "computing the spec revision ...");
  try {
    await request(designPath(), {
      method: "PATCH", type: "application/json",
      body: JSON.stringify({ overrides, confirm_locked_change: $("tune-confirm").checked }),
    });
    await loadDesigns();
    await refreshDesign();
    buildSliders();
    drawAll();
    status("tune-status", `saved as revision ${latest().number} (cause ${latest().cause})`);
  } catch (e) { status("tune-status", e.message, true); }
}

function resetTune() { buildSliders(); status("tune-status", ""); drawAll(); }

// --- the machine on the map: planned driving path, poses live over SSE ---------------------
async function loadPath(n) {
  try { state.path = await api(`${designPath()}/revisions/${n}/driving-path`); } catch (e) { state.path = { error: e.message }; }
  showMachines();
}

// the path and the machines on every map (they arrive after the maps, and live)
function showMachines() {
  for (const id of MAP_IDS) {
    Object.assign(state.views[id].overlays, { path: state.path && state.path.path_xy_m, machines: Object.values(state.tracks) });
  }
  redraw();
  machineNote();
}

async function loadTracks() {
  const tracks = {}, design = state.design;
  const machines = await api(`${sitePath()}/machines`).catch(() => []);
  for (const m of machines.filter((x) => x.design_id === design)) {
    const poses = await api(`${sitePath()}/machines/${encodeURIComponent(m.name)}/poses?limit=${TRACK_POSES}`).catch(() => []);
    tracks[m.name] = { name: m.name, poses: poses.map(poseOf), lastId: poses.length ? poses[poses.length - 1].id : 0 };
  }
  if (design === state.design) state.tracks = tracks;
  showMachines();
}

// [x, y, heading, time in ms since the epoch] of a stored pose (PosePublic)
const poseOf = (p) => [p.x_m, p.y_m, p.heading_rad, Date.parse(p.created_at)];

function onPose(p) {
  if (p.design_id !== state.design) return;
  const track = state.tracks[p.machine] || (state.tracks[p.machine] = { name: p.machine, poses: [], lastId: 0 });
  if (p.id <= track.lastId) return; // already drawn (the stream resumed)
  track.poses.push(poseOf(p));
  track.lastId = p.id;
  if (track.poses.length > TRACK_POSES) track.poses.shift();
  showMachines();
}

function showDownloads(n) {
  const box = $("downloads");
  box.innerHTML = "";
  for (const [fmt, ext, label] of DOWNLOADS) {
    const b = document.createElement("button");
    b.type = "button"; b.dataset.format = fmt; b.textContent = `${label} (.${ext})`;
    b.onclick = () => download(n, fmt, ext);
    box.appendChild(b);
  }
}

// the file name the API gives (Content-Disposition: attachment; filename="..."), else fallback
function fileName(disposition, fallback) {
  const m = /filename="([^"]+)"/.exec(disposition || "");
  return m ? m[1] : fallback;
}

// GET path (with the token) and save its body under the API's file name; said in status
async function saveFrom(path, fallback, status, what) {
  try {
    const res = await request(path, { kind: "response" });
    const name = fileName(res.headers.get("content-disposition"), fallback);
    const blob = await res.blob();
    const a = document.createElement("a"), url = URL.createObjectURL(blob);
    a.href = url; a.download = name; document.body.appendChild(a); a.click(); a.remove();
    setTimeout(() => URL.revokeObjectURL(url), 10000);
    status.textContent = `${name}: ${blob.type}, ${blob.size} bytes`;
    Object.assign(status.dataset, { type: blob.type, name, format: what });
  } catch (e) { status.textContent = `${what}: ${e.message}`; }
}

function download(n, fmt, ext) {
  const path = `${designPath()}/revisions/${n}/desired?format=${fmt}`;
  return saveFrom(path, `${state.site}-d${state.design}-r${n}-desired.${ext}`, $("download-status"), fmt);
}

// --- the progress report of a revision (GET .../revisions/{n}/report?format=pdf|html) ----
const reportPath = (n, fmt) => `${designPath()}/revisions/${n}/report?format=${fmt}`;

function saveReport(n, fmt) {
  return saveFrom(reportPath(n, fmt), `${state.site}-d${state.design}-r${n}-report.${fmt}`, $("download-status"), `report-${fmt}`);
}

// a link that saves its file with the token (a plain link cannot send the header)
function savingLink(a, path, fallback, what) {
  a.href = path;
  a.onclick = (e) => { e.preventDefault(); saveFrom(path, fallback, $("download-status"), what); };
}

// a "report" button (the PDF) and an HTML link for revision n (a row of the revision table)
function reportControls(n) {
  const b = document.createElement("button"), a = document.createElement("a");
  b.type = "button"; b.className = "report-pdf"; b.textContent = "PDF"; b.dataset.number = n;
  b.onclick = () => saveReport(n, "pdf");
  a.textContent = "HTML"; a.className = "report-html";
  savingLink(a, reportPath(n, "html"), `${state.site}-d${state.design}-r${n}-report.html`, "report-html");
  return [b, a];
}

function showReport(n) {
  $("report-pdf").onclick = () => saveReport(n, "pdf");
  $("report-pdf").dataset.number = n;
  savingLink($("report-html"), reportPath(n, "html"), `${state.site}-d${state.design}-r${n}-report.html`, "report-html");
}

// --- the site's dated timeline (GET /v1/sites/{site}/timeline?source=&design=) ------------
// TimelinePublic (schemas/timeline.py): entries oldest first, shown newest first
const TIMELINE_KINDS = { survey: "survey", revision: "revision", spec: "spec change", checks: "checks" };

function timelineQuery(format) {
  const q = new URLSearchParams({ format });
  if ($("site-timeline-source").value) q.set("source", $("site-timeline-source").value);
  if ($("site-timeline-design").value) q.set("design", $("site-timeline-design").value);
  return `${sitePath()}/timeline?${q}`;
}

function fillTimelineDesigns() {
  const select = $("site-timeline-design"), was = select.value;
  fillSelect(select, [["", "all designs"], ...state.designs.map((d) => [d.id, `${d.id}: ${d.name}`])], was);
}

async function loadSiteTimeline() {
  if (!state.site) return;
  const tbody = $("site-timeline").tBodies[0], label = $("site-timeline-label"), path = timelineQuery("json");
  $("site-timeline-zone").textContent = localZone();
  savingLink($("site-timeline-csv"), timelineQuery("csv"), `${state.site}-timeline.csv`, "timeline-csv");
  try {
    const doc = await api(path), entries = doc.entries;
    if (path !== timelineQuery("json")) return; // a filter changed meanwhile: its answer draws
    tbody.replaceChildren();
    for (const e of [...entries].reverse()) {
      const design = e.design === null || e.design === undefined ? "" : `design ${e.design}${e.revision ? `, rev ${e.revision}` : ""}`;
      const source = e.source ? `${e.source}${e.machine ? ` (${e.machine})` : ""}` : "";
      const tr = row(tbody, [dated(e.at), TIMELINE_KINDS[e.kind] || e.kind, source, design, e.sentence]);
      tr.cells[0].title = e.at; tr.cells[1].className = "kind";
      Object.assign(tr.dataset, { event: e.event_id, kind: e.kind, at: e.at, source: e.source || "", design: e.design ?? "" });
    }
    label.textContent = `${entries.length} entries${doc.next_after !== null && doc.next_after !== undefined ? ", the oldest first page of them (the CSV has the same)" : ""}`;
  } catch (e) { tbody.replaceChildren(); label.textContent = `not available: ${e.message}`; }
}

// --- compare two revisions (GET .../designs/{d}/compare?from=&to=) ------------------------
function fillCompare() {
  const numbers = state.revisions.map((r) => r.number);
  const options = numbers.map((n) => [n, `revision ${n}`]);
  const kept = (select, fallback) => (numbers.includes(Number(select.value)) ? select.value : fallback);
  fillSelect($("compare-from"), options, kept($("compare-from"), numbers[Math.max(numbers.length - 2, 0)]));
  fillSelect($("compare-to"), options, kept($("compare-to"), numbers[numbers.length - 1]));
}

async function compareRevisions(event) {
  event.preventDefault();
  const from = $("compare-from").value, to = $("compare-to").value, out = $("compare-volumes");
  if (!from || !to) { out.textContent = "no revision to compare yet"; return; }
  const path = `${designPath()}/compare?from=${from}&to=${to}`;
  try {
    const c = await api(path);
    $("compare-label").textContent = `revision ${to} against revision ${from}`;
    const errors = (r) => `${mm(r.mean_error_m)}${Object.keys(r.mean_error_by_part_m || {}).length ? ` (${Object.entries(r.mean_error_by_part_m).map(([k, e]) => `${k.replace("_", " ")} ${mm(e)}`).join(", ")})` : ""}`;
    out.textContent = `cut ${fixed(c.cut_m3, 2)} m\u00b3, fill ${fixed(c.fill_m3, 2)} m\u00b3, net ${fixed(c.net_m3, 2)} m\u00b3 ` +
      `over ${c.known_cells} of ${c.cells} cells; mean error: revision ${from} ${errors(c.from)}, revision ${to} ${errors(c.to)}`;
    Object.assign(out.dataset, { cut: c.cut_m3, fill: c.fill_m3, net: c.net_m3 });
    const img = $("compare-picture");
    if (img.src) URL.revokeObjectURL(img.src);
    img.src = URL.createObjectURL(await api(`${path}&format=png`, "blob"));
  } catch (e) { out.textContent = `compare: ${e.message}`; }
}

// --- live updates ------------------------------------------------------------------------
function live(text, cls) { const b = $("live"); b.textContent = text; b.className = `badge ${cls}`; }

function openEvents() {
  if (state.stream) state.stream.close();
  state.lastEventId = null;
  const url = `${sitePath()}/events`;
  state.stream = state.token ? fetchStream(url) : eventSource(url);
}

// EventSource resumes by itself with Last-Event-ID; it cannot send a token
function eventSource(url) {
  const es = new EventSource(url);
  es.onopen = () => live("live", "on");
  es.onerror = () => live("reconnecting", "wait");
  for (const kind of EVENT_KINDS) {
    es.addEventListener(kind, (e) => onEvent(kind, JSON.parse(e.data), e.lastEventId));
  }
  return es;
}

// the same stream read with fetch, so the Authorization header can go along
function fetchStream(url) {
  const control = new AbortController();
  (async () => {
    while (!control.signal.aborted) {
      try {
        const after = state.lastEventId ? `?after=${state.lastEventId}` : "";
        const res = await fetch(url + after, { headers: headers(), signal: control.signal });
        if (!res.ok) throw new Error(`${res.status}`);
        live("live", "on");
        await readBlocks(res.body.getReader());
      } catch (e) { if (control.signal.aborted) return; }
      live("reconnecting", "wait");
      await new Promise((ok) => setTimeout(ok, 2000));
    }
  })();
  return { close: () => control.abort() };
}

async function readBlocks(reader) {
  const decoder = new TextDecoder();
  let buffer = "";
  for (;;) {
    const { value, done } = await reader.read();
    if (done) return;
    buffer += decoder.decode(value, { stream: true }).replace(/\r\n?/g, "\n");
    let cut;
    while ((cut = buffer.indexOf("\n\n")) >= 0) {
      const block = buffer.slice(0, cut); buffer = buffer.slice(cut + 2);
      const fields = { event: "message", data: [], id: null };
      for (const line of block.split("\n")) {
        if (!line || line.startsWith(":")) continue;
        const at = line.indexOf(":");
        const key = at < 0 ? line : line.slice(0, at);
        const val = at < 0 ? "" : line.slice(at + 1).replace(/^ /, "");
        if (key === "data") fields.data.push(val); else fields[key] = val;
      }
      if (fields.data.length) onEvent(fields.event, JSON.parse(fields.data.join("\n")), fields.id);
    }
  }
}

// one event in words: the service sends each event's line with it (data.sentence, made in
// service/storage/event_sentences.py); an event without one reads as its kind and fields
function eventLine(kind, data) {
  if (data && typeof data.sentence === "string") return data.sentence;
  const short = Object.entries(data || {}).filter(([, v]) => v === null || typeof v !== "object").map(([k, v]) => `${k} ${v}`).join(", ");
  return `${kind.replace(/_/g, " ")}${short ? `: ${short}` : ""}`.slice(0, 160);
}

async function onEvent(kind, data, id) {
  if (id) state.lastEventId = id;
  const item = document.createElement("li"), line = document.createElement("span");
  item.dataset.kind = kind; line.className = "line"; line.textContent = eventLine(kind, data);
  item.append(`${new Date().toLocaleTimeString()} `, line);
  $("events").prepend(item);
  while ($("events").children.length > 50) $("events").lastChild.remove();
  try {
    if (kind === "survey") { await loadSites(); await loadCurrent(); }
    if (kind === "revision") {
      await loadDesigns();
      if (!state.design) await selectDesign(data.design_id);
      else if (data.design_id === state.design) { await loadSites(); await loadCurrent(); await refreshDesign(); }
    }
    if (kind === "progress" && data.design_id === state.design) await loadProgress();
    if (kind === "checks" && data.design_id === state.design) await onChecks(data);
    if (kind === "pose") onPose(data);
    if (["survey", "revision", "spec", "checks"].includes(kind)) await loadSiteTimeline();
    if (kind === "job_failed") say(`a revision job failed: ${data.error || JSON.stringify(data)}`);
  } catch (e) { say(e.message); }
}

// --- start -------------------------------------------------------------------------------
function zoom(k) {
  const v = state.shared.view;
  if (v) state.shared.setView({ ...v, mPerPx: v.mPerPx * k });
}

async function start() {
  state.shared = {
    view: { cx: 0, cy: 0, mPerPx: 1 }, frame: null, fitted: false,
    setView(v) { this.view = v; redraw(); },
    resetView() { fitViews(); redraw(); },
    hover: onHover, pick: onPick, trackGapS: TRACK_GAP_S,
  };
  $("track-gap-s").textContent = TRACK_GAP_S;
  for (const id of MAP_IDS) state.views[id] = new Maps.MapView($(`${id}-map`), state.shared);
  // a map whose box changes size without a window resize (a scrollbar coming or going) is
  // drawn again at its new size, never shown scaled
  const resized = new ResizeObserver((entries) => { for (const e of entries) state.views[e.target.id.replace("-map", "")].draw(); });
  for (const id of MAP_IDS) resized.observe($(`${id}-map`));
  const query = new URLSearchParams(location.search);
  if (query.get("token")) { sessionStorage.setItem("embank-token", query.get("token")); }
  state.token = sessionStorage.getItem("embank-token") || "";
  $("token-input").value = state.token;
  $("token-form").onsubmit = (e) => {
    e.preventDefault();
    state.token = $("token-input").value.trim();
    sessionStorage.setItem("embank-token", state.token);
    boot(state.site);
  };
  $("site-select").onchange = (e) => selectSite(e.target.value);
  $("design-select").onchange = (e) => selectDesign(e.target.value);
  $("exaggeration").onchange = () => drawSection(sectionLine());
  $("upload-form").onsubmit = uploadSurvey;
  $("design-form").onsubmit = createDesign;
  $("archive-button").onclick = archiveDesign;
  $("tune-save").onclick = saveTune;
  $("tune-reset").onclick = resetTune;
  $("compare-form").onsubmit = compareRevisions;
  $("site-timeline-source").onchange = loadSiteTimeline;
  $("site-timeline-design").onchange = loadSiteTimeline;
  setUpFolds();
  setUpSectionReadout();
  setUpChartReadout();
  $("zoom-in").onclick = () => zoom(1 / 1.5);
  $("zoom-out").onclick = () => zoom(1.5);
  $("zoom-reset").onclick = () => state.shared.resetView();
  let resizeTimer = null;
  headerHeight();
  window.addEventListener("resize", () => { clearTimeout(resizeTimer); resizeTimer = setTimeout(() => { headerHeight(); fitViews(); drawAll(); drawTimeline(); }, 150); });
  // close the stream when the page goes (also into the back-forward cache), reopen on return
  window.addEventListener("pagehide", () => { if (state.stream) state.stream.close(); state.stream = null; });
  window.addEventListener("pageshow", (e) => { if (e.persisted && state.site) openEvents(); });
  await boot(query.get("site"));
}

async function boot(site) {
  say("");
  try {
    await loadRole();
    await loadPartColours();
    await loadParameters();
    await loadSites();
    if (site || state.sites.length) await selectSite(site || state.sites[0].name);
    else say("no site yet: create one through the API (POST /v1/sites)");
  } catch (e) {
    say(e.status === 401 ? "this service needs a token: enter it above (or open the page with ?token=...)" : e.message);
  }
  document.body.dataset.ready = "yes";
}

start();
