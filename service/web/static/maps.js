// Elevation maps in the browser: decode the service's map JSON, draw heights, legends, sections.
// Grid convention (terrain/frame.py): z[row, col], row 0 at the south edge, so row r is drawn
// at canvas line rows - 1 - r; NaN (unknown) cells stay transparent.
"use strict";

const Maps = (() => {
  // viridis at five stops (matplotlib's default map), linearly blended
  const RAMP = [[68, 1, 84], [59, 82, 139], [33, 145, 140], [94, 201, 98], [253, 231, 37]];

  function decode(doc) {
    const f = doc.frame;
    const bin = atob(doc.z_b64);
    const bytes = new Uint8Array(bin.length);
    for (let i = 0; i < bin.length; i++) bytes[i] = bin.charCodeAt(i);
    const view = new DataView(bytes.buffer);
    const z = new Float32Array(f.rows * f.cols);
    for (let i = 0; i < z.length; i++) z[i] = view.getFloat32(4 * i, true); // little-endian
    return { frame: f, z };
  }

  function range(...maps) {
    let lo = Infinity, hi = -Infinity;
    for (const m of maps) {
      if (!m) continue;
      for (const v of m.z) if (!Number.isNaN(v)) { if (v < lo) lo = v; if (v > hi) hi = v; }
    }
    if (!Number.isFinite(lo)) return null;
    return hi > lo ? [lo, hi] : [lo - 0.5, hi + 0.5];
  }

  function colour(t) {
    const x = Math.min(1, Math.max(0, t)) * (RAMP.length - 1);
    const i = Math.min(RAMP.length - 2, Math.floor(x)), u = x - i;
    return RAMP[i].map((a, k) => Math.round(a + (RAMP[i + 1][k] - a) * u));
  }

  function draw(canvas, map, lohi, sectionRow) {
    const { rows, cols } = map.frame;
    canvas.width = cols; canvas.height = rows;
    const ctx = canvas.getContext("2d");
    const img = ctx.createImageData(cols, rows);
    const [lo, hi] = lohi;
    for (let r = 0; r < rows; r++) {
      const line = rows - 1 - r;
      for (let c = 0; c < cols; c++) {
        const v = map.z[r * cols + c];
        const o = 4 * (line * cols + c);
        if (Number.isNaN(v)) { img.data[o + 3] = 0; continue; }
        const [R, G, B] = colour((v - lo) / (hi - lo));
        img.data[o] = R; img.data[o + 1] = G; img.data[o + 2] = B; img.data[o + 3] = 255;
      }
    }
    ctx.putImageData(img, 0, 0);
    if (sectionRow !== null && sectionRow !== undefined) {
      ctx.fillStyle = "rgba(255,255,255,0.9)";
      ctx.fillRect(0, rows - 1 - sectionRow, cols, Math.max(1, Math.round(rows / 150)));
    }
  }

  function legend(el, lohi, unit) {
    const stops = RAMP.map((c, i) => `rgb(${c}) ${(100 * i) / (RAMP.length - 1)}%`).join(", ");
    el.innerHTML = "";
    const lo = document.createElement("span"), hi = document.createElement("span");
    const ramp = document.createElement("span");
    ramp.className = "ramp";
    ramp.style.background = `linear-gradient(to right, ${stops})`;
    lo.textContent = `${lohi[0].toFixed(2)} ${unit}`;
    hi.textContent = `${lohi[1].toFixed(2)} ${unit}`;
    el.append(lo, ramp, hi);
  }

  // the row of the cell under a click, from the canvas' displayed size
  function rowAt(canvas, event, rows) {
    const box = canvas.getBoundingClientRect();
    const line = Math.floor(((event.clientY - box.top) / box.height) * rows);
    return Math.min(rows - 1, Math.max(0, rows - 1 - line));
  }

  function rowValues(map, row) {
    const { cols } = map.frame;
    return Array.from(map.z.subarray(row * cols, (row + 1) * cols));
  }

  function path(xs, ys, sx, sy) {
    let d = "", pen = false;
    xs.forEach((x, i) => {
      const y = ys[i];
      if (Number.isNaN(y)) { pen = false; return; }
      d += `${pen ? "L" : "M"}${sx(x).toFixed(1)},${sy(y).toFixed(1)}`;
      pen = true;
    });
    return d;
  }

  // add(tag, attrs, text) appends an SVG element to svg
  function adder(svg) {
    const ns = "http://www.w3.org/2000/svg";
    return (tag, attrs, text) => {
      const e = document.createElementNS(ns, tag);
      for (const [k, v] of Object.entries(attrs)) e.setAttribute(k, v);
      if (text !== undefined) e.textContent = text;
      svg.appendChild(e);
    };
  }

  // heights of current and desired along x at one row, as SVG polylines with axes
  function section(svg, current, desired, row) {
    const W = 800, H = 260, L = 50, B = 24, T = 10, R = 10;
    const f = current.frame;
    const xs = Array.from({ length: f.cols }, (_, c) => f.origin_x_m + (c + 0.5) * f.resolution_m);
    const series = [["current", rowValues(current, row)]];
    if (desired) series.push(["desired", rowValues(desired, row)]);
    const all = series.flatMap(([, v]) => v).filter((v) => !Number.isNaN(v));
    svg.innerHTML = "";
    if (!all.length) return;
    let lo = Math.min(...all), hi = Math.max(...all);
    if (hi - lo < 0.5) { const m = (hi + lo) / 2; lo = m - 0.25; hi = m + 0.25; }
    const sx = (x) => L + ((x - xs[0]) / (xs[xs.length - 1] - xs[0] || 1)) * (W - L - R);
    const sy = (z) => T + (1 - (z - lo) / (hi - lo)) * (H - T - B);
    const add = adder(svg);
    add("line", { class: "axis", x1: L, y1: H - B, x2: W - R, y2: H - B });
    add("line", { class: "axis", x1: L, y1: T, x2: L, y2: H - B });
    add("text", { x: 2, y: T + 10 }, `${hi.toFixed(2)} m`);
    add("text", { x: 2, y: H - B }, `${lo.toFixed(2)} m`);
    add("text", { x: L, y: H - 6 }, `x = ${xs[0].toFixed(1)} m`);
    add("text", { x: W - R - 90, y: H - 6 }, `x = ${xs[xs.length - 1].toFixed(1)} m`);
    for (const [name, values] of series) add("path", { class: name, d: path(xs, values, sx, sy) });
  }

  // cut and fill [m3] of each revision (x = revision number), as two SVG polylines
  function timeline(svg, revisions) {
    const W = 800, H = 140, L = 50, B = 22, T = 10, R = 10;
    svg.innerHTML = "";
    if (!revisions.length) return;
    const add = adder(svg);
    const nums = revisions.map((r) => r.number);
    const series = [["cut", revisions.map((r) => r.volumes.cut_m3)], ["fill", revisions.map((r) => r.volumes.fill_m3)]];
    const all = series.flatMap(([, v]) => v).filter((v) => typeof v === "number");
    if (!all.length) return;
    const lo = Math.min(0, ...all), hi = Math.max(...all) * 1.05 || 1;
    const n0 = nums[0], n1 = nums[nums.length - 1];
    const sx = (n) => L + (n1 > n0 ? (n - n0) / (n1 - n0) : 0.5) * (W - L - R);
    const sy = (v) => T + (1 - (v - lo) / (hi - lo)) * (H - T - B);
    add("line", { class: "axis", x1: L, y1: H - B, x2: W - R, y2: H - B });
    add("text", { x: 2, y: T + 10 }, `${hi.toFixed(1)} m\u00b3`);
    add("text", { x: 2, y: H - B }, `${lo.toFixed(1)} m\u00b3`);
    add("text", { x: L, y: H - 5 }, `revision ${n0}`);
    add("text", { x: W - R - 80, y: H - 5 }, `revision ${n1}`);
    for (const [name, values] of series) {
      add("path", { class: name, d: path(nums, values.map((v) => (typeof v === "number" ? v : NaN)), sx, sy) });
      values.forEach((v, i) => typeof v === "number" && add("circle", { class: name, cx: sx(nums[i]), cy: sy(v), r: 3 }));
    }
  }

  return { decode, range, draw, legend, rowAt, section, timeline };
})();
