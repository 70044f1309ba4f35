// Elevation maps in the browser: decode the service's map JSON, colour scales, and a map view
// on canvas (hillshade, axes in site metres, scale bar, north arrow, overlays, hover, zoom, pan).
// Grid convention (terrain/frame.py): z[row, col], row 0 at the south edge, col 0 at the west
// edge, cell centre at origin + (index + 0.5) * resolution; NaN (unknown) cells stay empty.
"use strict";

const Maps = (() => {
  const FONT_PX = 12;

  // --- decoding ------------------------------------------------------------------------
  const LITTLE_ENDIAN = new Uint8Array(new Uint16Array([1]).buffer)[0] === 1;
  function bytesOf(b64) {
    if (Uint8Array.fromBase64) return Uint8Array.fromBase64(b64);
    const bin = atob(b64), bytes = new Uint8Array(bin.length);
    for (let i = 0; i < bin.length; i++) bytes[i] = bin.charCodeAt(i);
    return bytes;
  }
  function decode(doc) {
    const f = doc.frame, n = f.rows * f.cols, bytes = bytesOf(doc.z_b64);
    if (bytes.length !== 4 * n) throw new Error(`a map of ${f.rows} x ${f.cols} cells needs ${4 * n} bytes, got ${bytes.length}`);
    // the wire's float32 are little-endian: on such a machine (all we meet) a copy, else byte by byte
    if (LITTLE_ENDIAN) return { frame: f, z: new Float32Array(bytes.buffer.slice(bytes.byteOffset, bytes.byteOffset + 4 * n)) };
    const view = new DataView(bytes.buffer, bytes.byteOffset), z = new Float32Array(n);
    for (let i = 0; i < n; i++) z[i] = view.getFloat32(4 * i, true);
    return { frame: f, z };
  }

  // two maps on one grid (their cells the same cells)
  function sameGrid(a, b) {
    const f = a.frame, g = b.frame;
    return f.rows === g.rows && f.cols === g.cols && f.resolution_m === g.resolution_m && f.origin_x_m === g.origin_x_m && f.origin_y_m === g.origin_y_m;
  }

  // the same values cell by cell (NaN equal to NaN)
  function sameValues(a, b) {
    if (a.length !== b.length) return false;
    for (let i = 0; i < a.length; i++) if (a[i] !== b[i] && (a[i] === a[i] || b[i] === b[i])) return false;
    return true;
  }

  function difference(a, b) { // a - b, cell by cell (same frame)
    const z = new Float32Array(a.z.length);
    for (let i = 0; i < z.length; i++) z[i] = a.z[i] - b.z[i];
    return { frame: a.frame, z };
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

  // [lo, hi] widened to whole steps of about (hi - lo) / count
  function roundedOut([lo, hi], count) {
    const step = niceStep(hi - lo, count), d = digits(step);
    return [Number((Math.floor(lo / step + 1e-9) * step).toFixed(d)), Number((Math.ceil(hi / step - 1e-9) * step).toFixed(d))];
  }

  function absMax(map) {
    let m = 0;
    if (map) for (const v of map.z) if (!Number.isNaN(v) && Math.abs(v) > m) m = Math.abs(v);
    return m;
  }

  // --- colour scales: one object per quantity, used by every map, legend and section -----
  function hex(h) { return [1, 3, 5].map((i) => parseInt(h.slice(i, i + 2), 16)); }
  function ramp(stops) { // stops: [[t, "#rrggbb"], ...] with t in [0, 1]
    const s = stops.map(([t, c]) => [t, hex(c)]);
    return (t) => {
      t = Math.min(1, Math.max(0, t));
      let i = 0;
      while (i < s.length - 2 && t > s[i + 1][0]) i++;
      const [t0, c0] = s[i], [t1, c1] = s[i + 1];
      const u = t1 > t0 ? (t - t0) / (t1 - t0) : 0;
      return c0.map((a, k) => Math.round(a + (c1[k] - a) * u));
    };
  }
  const VIRIDIS = [[0, "#440154"], [0.25, "#3b528b"], [0.5, "#21918c"], [0.75, "#5ec962"], [1, "#fde725"]];
  // the paper's cut (red) and fill (blue), Fig. 7
  const CUTFILL = [[0, "#b2182b"], [0.3, "#ef8a62"], [0.5, "#f7f7f7"], [0.7, "#67a9cf"], [1, "#2166ac"]];
  // the paper's error colours (fabrication/pictures.py ERROR_COLOURS): missing soil yellow,
  // zero light blue, excess dark blue
  const ERROR = [[0, "#f2c200"], [0.35, "#fbe98a"], [0.5, "#bfe3f5"], [0.65, "#6fa8dc"], [1, "#0b2a6f"]];
  const ERROR_LIMIT_M = 0.15; // as the service's error picture

  function scale(name, lo, hi, stops, unit, note) {
    const colour = ramp(stops);
    return {
      name, lo, hi, unit, note, stops,
      rgb: (v) => colour((v - lo) / (hi - lo)),
      css: stops.map(([t, c]) => `${c} ${(100 * t).toFixed(0)}%`).join(", "),
    };
  }
  const heightScale = (lohi) => scale("height", lohi[0], lohi[1], VIRIDIS, "m", "height");
  function cutFillScale(limit) {
    const l = niceCeil(Math.max(limit, 0.05));
    return scale("cutfill", -l, l, CUTFILL, "m", "desired \u2212 current: cut < 0 < fill");
  }
  const errorScale = () => scale("error", -ERROR_LIMIT_M, ERROR_LIMIT_M, ERROR, "m",
    "survey \u2212 desired along the normal: missing < 0 < excess");

  // --- numbers ---------------------------------------------------------------------------
  function niceStep(span, count) {
    const raw = span / Math.max(1, count), p = 10 ** Math.floor(Math.log10(raw));
    for (const m of [1, 2, 2.5, 5, 10]) if (m * p >= raw) return m * p;
    return 10 * p;
  }
  function niceCeil(v) { const p = 10 ** Math.floor(Math.log10(v)); for (const m of [1, 2, 2.5, 5, 10]) if (m * p >= v) return m * p; return 10 * p; }
  function ticks(lo, hi, count) {
    const step = niceStep(hi - lo, count), out = [];
    for (let v = Math.ceil(lo / step - 1e-9) * step; v <= hi + step * 1e-9; v += step) out.push(Math.abs(v) < step * 1e-9 ? 0 : v);
    return { step, values: out };
  }
  // the fewest decimals that write every multiple of step exactly (2.5 needs one)
  function digits(step) {
    for (let d = 0; d < 5; d++) { const v = step * 10 ** d; if (Math.abs(v - Math.round(v)) < 1e-6 * Math.max(1, v)) return d; }
    return 5;
  }
  function label(v, step) { return v.toFixed(digits(step)); }
  // "2 683 000": whole metres in groups of three
  function grouped(v) { return String(Math.round(v)).replace(/\B(?=(\d{3})+(?!\d))/g, " "); }
  // an axis's ticks as drawn: the labels are value - offset, offset a round 1000 m below the
  // smallest tick once values reach 100 000 m (a CRS's 6- and 7-digit coordinates)
  function axisLabels(name, t) {
    const big = t.values.some((v) => Math.abs(v) >= 1e5);
    const offset = big ? Math.floor(Math.min(...t.values) / 1000) * 1000 : 0;
    const title = offset ? `${name} \u2212 ${grouped(offset)} [m]` : `${name} [m]`;
    return { offset, title, ticks: t.values.map((value) => ({ value, text: label(value - offset, t.step) })) };
  }
  // the axes' names: E and N in a CRS, x and y on a site-local frame
  function axisNames(frame) { return frame && frame.crs ? ["E", "N"] : ["x", "y"]; }
  // a site position as the page writes it: "E 2683118.30 m, N 1247215.10 m" in a CRS
  function positionText(frame, x, y) {
    const [e, n] = axisNames(frame);
    return `${e} ${x.toFixed(2)} m, ${n} ${y.toFixed(2)} m`;
  }

  // --- legend: a ramp with ticks and units ----------------------------------------------
  function legend(el, s) {
    el.innerHTML = "";
    el.dataset.scale = s.name; el.dataset.lo = s.lo; el.dataset.hi = s.hi;
    const bar = document.createElement("div"); bar.className = "ramp";
    bar.style.background = `linear-gradient(to right, ${s.css})`;
    const row = document.createElement("div"); row.className = "ticks";
    const t = ticks(s.lo, s.hi, 6);
    for (const v of t.values) {
      const tick = document.createElement("span");
      tick.style.left = `${(100 * (v - s.lo)) / (s.hi - s.lo)}%`;
      tick.textContent = label(v, t.step);
      row.appendChild(tick);
    }
    const caption = document.createElement("div"); caption.className = "caption";
    caption.textContent = `${s.note} [${s.unit}]`;
    el.append(bar, row, caption);
  }

  // --- hillshade: light from the north-west, 45 deg up; shade in [0, 1] per cell ----------
  const AZ = (315 * Math.PI) / 180, ALT = Math.PI / 4;
  const LX = Math.sin(AZ) * Math.cos(ALT), LY = Math.cos(AZ) * Math.cos(ALT), LZ = Math.sin(ALT);
  // the shade of cell (r, c) from central differences (one-sided at the edges, 0 across NaN)
  function shadeAt(z, rows, cols, res, r, c) {
    const i = r * cols + c;
    const e = c + 1 < cols ? i + 1 : i, w = c > 0 ? i - 1 : i, n = r + 1 < rows ? i + cols : i, s = r > 0 ? i - cols : i;
    let zx = (z[e] - z[w]) / (2 * res), zy = (z[n] - z[s]) / (2 * res);
    if (zx !== zx) zx = 0; // NaN
    if (zy !== zy) zy = 0;
    return Math.max(0, (-zx * LX - zy * LY + LZ) / Math.sqrt(zx * zx + zy * zy + 1)); // row grows north = +y
  }

  function hillshade(map) {
    const { rows, cols, resolution_m: res } = map.frame, z = map.z, out = new Float32Array(rows * cols);
    for (let r = 0; r < rows; r++) for (let c = 0; c < cols; c++) out[r * cols + c] = shadeAt(z, rows, cols, res, r, c);
    return out;
  }

  // the cells whose height differs between two maps of one frame (NaN equal to NaN)
  function changedCells(a, b) {
    const out = [];
    for (let i = 0; i < a.length; i++) if (a[i] !== b[i] && (a[i] === a[i] || b[i] === b[i])) out.push(i);
    return out;
  }

  // the hillshade of map from the one of base (same frame): only the cells map changed and
  // their neighbours shaded again, the same numbers as hillshade(map)
  function hillshadeChanged(map, base, baseShade) {
    const { rows, cols, resolution_m: res } = map.frame, out = Float32Array.from(baseShade);
    const dirty = new Uint8Array(rows * cols);
    for (const i of changedCells(map.z, base.z)) {
      const r = (i / cols) | 0, c = i - r * cols;
      for (let rr = Math.max(0, r - 1); rr <= Math.min(rows - 1, r + 1); rr++) {
        for (let cc = Math.max(0, c - 1); cc <= Math.min(cols - 1, c + 1); cc++) dirty[rr * cols + cc] = 1;
      }
    }
    for (let i = 0; i < dirty.length; i++) if (dirty[i]) out[i] = shadeAt(map.z, rows, cols, res, (i / cols) | 0, i % cols);
    return out;
  }

  // one cols x rows picture of a map in a scale, shaded; row 0 (south) at the bottom
  // the scale's colours at LUT_STEPS even steps of [lo, hi] (a map redraws per slider move:
  // a table look-up per cell, not a ramp evaluation); the nearest step's colour, off by at
  // most (hi - lo) / (2 LUT_STEPS)
  const LUT_STEPS = 1024;
  function lut(s) {
    if (!s.lut) {
      s.lut = new Uint8Array(3 * (LUT_STEPS + 1));
      for (let j = 0; j <= LUT_STEPS; j++) s.lut.set(s.rgb(s.lo + ((s.hi - s.lo) * j) / LUT_STEPS), 3 * j);
    }
    return s.lut;
  }

  // the colour of cell i into the picture's pixels (row 0 at the bottom), or clear for NaN
  function paint(data, map, i, s, shade, table, per) {
    const { rows, cols } = map.frame, r = (i / cols) | 0, o = 4 * ((rows - 1 - r) * cols + (i - r * cols)), v = map.z[i];
    if (v !== v) { data[o] = data[o + 1] = data[o + 2] = data[o + 3] = 0; return; }
    const k = shade ? 0.55 + 0.6 * shade[i] : 1;
    const j = 3 * Math.min(LUT_STEPS, Math.max(0, Math.round((v - s.lo) * per)));
    data[o] = table[j] * k; data[o + 1] = table[j + 1] * k; data[o + 2] = table[j + 2] * k; // clamped to 255
    data[o + 3] = 255;
  }

  // a canvas of the pixels, which it keeps (.pixels) for a picture made from it, and the
  // number of cells painted to make it (.painted)
  function canvasOf(img, painted) {
    const canvas = document.createElement("canvas");
    canvas.width = img.width; canvas.height = img.height;
    canvas.getContext("2d").putImageData(img, 0, 0);
    Object.assign(canvas, { pixels: img, painted });
    return canvas;
  }

  function picture(map, s, shade) {
    const { rows, cols } = map.frame, img = new ImageData(cols, rows), table = lut(s), per = LUT_STEPS / (s.hi - s.lo);
    for (let i = 0; i < rows * cols; i++) paint(img.data, map, i, s, shade, table, per);
    return canvasOf(img, rows * cols);
  }

  // picture(map, s, shade) made from base's picture in the same scale (baseCanvas, with
  // baseShade): only the cells whose height or shade differ painted again
  function pictureChanged(map, s, shade, base, baseShade, baseCanvas) {
    const img = new ImageData(new Uint8ClampedArray(baseCanvas.pixels.data), map.frame.cols, map.frame.rows);
    const table = lut(s), per = LUT_STEPS / (s.hi - s.lo), z = map.z, b = base.z;
    let painted = 0;
    for (let i = 0; i < z.length; i++) {
      if ((z[i] !== b[i] && (z[i] === z[i] || b[i] === b[i])) || shade[i] !== baseShade[i]) {
        paint(img.data, map, i, s, shade, table, per);
        painted++;
      }
    }
    return canvasOf(img, painted);
  }

  // cell edges as one Path2D in site metres, made once per edge list (drawn with the view's
  // transform, so a redraw strokes it without a loop over the segments)
  const edgePaths = new WeakMap();
  function edgePath(segs) {
    if (!edgePaths.has(segs)) {
      const p = new Path2D();
      for (const [x0, y0, x1, y1] of segs) { p.moveTo(x0, y0); p.lineTo(x1, y1); }
      edgePaths.set(segs, p);
    }
    return edgePaths.get(segs);
  }

  // cell edges where the part label changes, as world segments [[x0, y0, x1, y1], ...]
  function partEdges(parts) {
    const { rows, cols, origin_x_m: ox, origin_y_m: oy, resolution_m: res } = parts.frame, p = parts.z;
    const segs = [];
    for (let r = 0; r < rows; r++) {
      for (let c = 0; c < cols; c++) {
        const v = p[r * cols + c];
        if (c + 1 < cols && p[r * cols + c + 1] !== v) { const x = ox + (c + 1) * res; segs.push([x, oy + r * res, x, oy + (r + 1) * res]); }
        if (r + 1 < rows && p[(r + 1) * cols + c] !== v) { const y = oy + (r + 1) * res; segs.push([ox + c * res, y, ox + (c + 1) * res, y]); }
      }
    }
    return segs;
  }

  // --- the view shared by every map: what part of the site is shown ----------------------
  // view = {cx, cy, mPerPx}: the world point at the plot's centre and metres per CSS pixel
  const MARGIN = { left: 66, right: 10, top: 8, bottom: 34 };
  const MACHINE_SIZE_M = { length: 4.0, width: 2.5 }; // a HEAP-like chassis (Menzi Muck M545)

  function cellAt(frame, x, y) {
    const col = Math.floor((x - frame.origin_x_m) / frame.resolution_m);
    const row = Math.floor((y - frame.origin_y_m) / frame.resolution_m);
    if (row < 0 || col < 0 || row >= frame.rows || col >= frame.cols) return null;
    return { row, col };
  }

  class MapView {
    // canvas: the element to draw on; shared: {view, frame, onChange, onPick, onHover}
    constructor(canvas, shared) {
      this.canvas = canvas; this.shared = shared; this.layer = null; this.overlays = {};
      let drag = null;
      canvas.addEventListener("wheel", (e) => {
        e.preventDefault();
        const [x, y] = this.world(e.offsetX, e.offsetY), v = shared.view, k = e.deltaY < 0 ? 1 / 1.25 : 1.25;
        shared.setView({ cx: x + (v.cx - x) * k, cy: y + (v.cy - y) * k, mPerPx: v.mPerPx * k });
      }, { passive: false });
      canvas.addEventListener("pointerdown", (e) => { drag = { x: e.clientX, y: e.clientY, moved: false, view: { ...shared.view } }; canvas.setPointerCapture(e.pointerId); });
      canvas.addEventListener("pointermove", (e) => {
        // a finger moving more up or down than sideways scrolls the page (touch-action: pan-y)
        if (drag && !drag.moved && e.pointerType !== "mouse" && Math.abs(e.clientY - drag.y) > Math.abs(e.clientX - drag.x)) return;
        if (drag && (Math.abs(e.clientX - drag.x) + Math.abs(e.clientY - drag.y) > 3 || drag.moved)) {
          drag.moved = true;
          const m = drag.view.mPerPx;
          shared.setView({ ...drag.view, cx: drag.view.cx - (e.clientX - drag.x) * m, cy: drag.view.cy + (e.clientY - drag.y) * m });
          return;
        }
        shared.hover(this.world(e.offsetX, e.offsetY));
      });
      canvas.addEventListener("pointerup", (e) => {
        if (drag && !drag.moved) shared.pick(this.world(e.offsetX, e.offsetY));
        drag = null;
      });
      // a finger that scrolls the page (touch-action: pan-y) is the browser's: no drag, no pick
      canvas.addEventListener("pointercancel", () => { drag = null; });
      // a finger lifted also leaves the canvas: the readout of a tap stays (only a mouse hovers)
      canvas.addEventListener("pointerleave", (e) => { if (e.pointerType === "mouse") shared.hover(null); });
      canvas.addEventListener("dblclick", () => shared.resetView());
    }

    size() { return { w: this.canvas.clientWidth, h: this.canvas.clientHeight }; }
    plot() { const { w, h } = this.size(); return { x0: MARGIN.left, y0: MARGIN.top, x1: w - MARGIN.right, y1: h - MARGIN.bottom }; }
    world(px, py) {
      const p = this.plot(), v = this.shared.view;
      return [v.cx + (px - (p.x0 + p.x1) / 2) * v.mPerPx, v.cy - (py - (p.y0 + p.y1) / 2) * v.mPerPx];
    }
    screen(x, y) {
      const p = this.plot(), v = this.shared.view;
      return [(p.x0 + p.x1) / 2 + (x - v.cx) / v.mPerPx, (p.y0 + p.y1) / 2 - (y - v.cy) / v.mPerPx];
    }

    draw() {
      const { w, h } = this.size(), dpr = window.devicePixelRatio || 1;
      if (!w || !h) return;
      if (this.canvas.width !== Math.round(w * dpr)) this.canvas.width = Math.round(w * dpr);
      if (this.canvas.height !== Math.round(h * dpr)) this.canvas.height = Math.round(h * dpr);
      const ctx = this.canvas.getContext("2d");
      ctx.setTransform(dpr, 0, 0, dpr, 0, 0);
      ctx.clearRect(0, 0, w, h);
      const p = this.plot(), f = this.shared.frame;
      ctx.save();
      ctx.beginPath(); ctx.rect(p.x0, p.y0, p.x1 - p.x0, p.y1 - p.y0); ctx.clip();
      ctx.fillStyle = "#eceff2"; ctx.fillRect(p.x0, p.y0, p.x1 - p.x0, p.y1 - p.y0);
      if (this.layer && f) {
        const [sx0, sy0] = this.screen(f.origin_x_m, f.origin_y_m + f.rows * f.resolution_m);
        const [sx1, sy1] = this.screen(f.origin_x_m + f.cols * f.resolution_m, f.origin_y_m);
        ctx.imageSmoothingEnabled = false;
        ctx.drawImage(this.layer, sx0, sy0, sx1 - sx0, sy1 - sy0);
      }
      this.drawOverlays(ctx);
      ctx.restore();
      this.drawAxes(ctx, p);
      this.drawScaleBar(ctx, p);
      this.drawNorth(ctx, p);
      if (!this.layer) {
        ctx.fillStyle = "#4a5560"; ctx.font = `${FONT_PX + 1}px system-ui, sans-serif`;
        ctx.fillText(this.emptyText || "no map", p.x0 + 12, p.y0 + 24);
      }
    }

    drawOverlays(ctx) {
      const o = this.overlays;
      if (o.changed) {
        ctx.fillStyle = "rgba(214, 40, 160, 0.55)";
        const f = this.shared.frame, res = f.resolution_m;
        for (const [r, c] of o.changed) {
          const [x, y] = this.screen(f.origin_x_m + c * res, f.origin_y_m + (r + 1) * res);
          ctx.fillRect(x, y, Math.max(1, res / this.shared.view.mPerPx), Math.max(1, res / this.shared.view.mPerPx));
        }
      }
      if (o.partEdges) {
        ctx.strokeStyle = "rgba(255,255,255,0.9)"; ctx.lineWidth = 1.2; ctx.beginPath();
        const m = this.shared.view.mPerPx, [ox, oy] = this.screen(0, 0), path = edgePath(o.partEdges);
        ctx.save();
        ctx.transform(1 / m, 0, 0, -1 / m, ox, oy); // site metres -> CSS px, y up
        ctx.lineWidth = 1.2 * m; ctx.stroke(path);
        ctx.strokeStyle = "rgba(0,0,0,0.55)"; ctx.lineWidth = 0.6 * m; ctx.stroke(path);
        ctx.restore();
      }
      if (o.line && o.line.length > 1) {
        ctx.beginPath();
        o.line.forEach(([x, y], i) => { const [a, b] = this.screen(x, y); if (i) ctx.lineTo(a, b); else ctx.moveTo(a, b); });
        ctx.strokeStyle = "#fff"; ctx.lineWidth = 4; ctx.setLineDash([]); ctx.stroke();
        ctx.strokeStyle = "#111"; ctx.lineWidth = 2; ctx.setLineDash([2, 4]); ctx.stroke();
        ctx.setLineDash([]);
      }
      if (o.path && o.path.length > 1) {
        ctx.beginPath();
        o.path.forEach(([x, y], i) => { const [a, b] = this.screen(x, y); if (i) ctx.lineTo(a, b); else ctx.moveTo(a, b); });
        ctx.strokeStyle = "#fff"; ctx.lineWidth = 5; ctx.stroke();
        ctx.strokeStyle = "#e0710c"; ctx.lineWidth = 3; ctx.setLineDash([8, 5]); ctx.stroke();
        ctx.setLineDash([]);
      }
      for (const m of o.machines || []) this.drawMachine(ctx, m);
      if (o.section) {
        const [a, b] = o.section, [ax, ay] = this.screen(...a), [bx, by] = this.screen(...b);
        ctx.beginPath(); ctx.moveTo(ax, ay); ctx.lineTo(bx, by);
        ctx.strokeStyle = "#fff"; ctx.lineWidth = 4; ctx.stroke();
        ctx.strokeStyle = "#d62828"; ctx.lineWidth = 2; ctx.stroke();
        ctx.fillStyle = "#d62828"; ctx.font = `bold ${FONT_PX}px system-ui, sans-serif`;
        ctx.fillText("A", ax + 4, ay - 4); ctx.fillText("B", bx + 4, by - 4);
      }
      if (o.cursor) {
        const [x, y] = this.screen(...o.cursor);
        ctx.strokeStyle = "#000"; ctx.lineWidth = 1;
        ctx.strokeRect(x - 5, y - 5, 10, 10);
      }
    }

    // where a machine has been (its poses in time order, one polyline per run without a gap:
    // trackRuns) and where it stands: a chassis of MACHINE_SIZE_M drawn to scale (at least
    // 14 px long) pointing along its heading
    drawMachine(ctx, m) {
      if (!m.poses.length) return;
      ctx.beginPath();
      for (const run of trackRuns(m.poses, this.shared.trackGapS)) {
        run.forEach(([x, y], i) => { const [a, b] = this.screen(x, y); if (i) ctx.lineTo(a, b); else ctx.moveTo(a, b); });
        if (run.length === 1) { const [a, b] = this.screen(run[0][0], run[0][1]); ctx.moveTo(a + 2, b); ctx.arc(a, b, 2, 0, 2 * Math.PI); }
      }
      ctx.strokeStyle = "#0f766e"; ctx.lineWidth = 2; ctx.stroke();
      const [x, y, heading] = m.poses[m.poses.length - 1], [sx, sy] = this.screen(x, y);
      const k = Math.max(1 / this.shared.view.mPerPx, 14 / MACHINE_SIZE_M.length);
      const l = MACHINE_SIZE_M.length * k, w = MACHINE_SIZE_M.width * k;
      ctx.save();
      ctx.translate(sx, sy); ctx.rotate(-heading); // screen y grows south
      ctx.beginPath(); ctx.rect(-l / 2, -w / 2, l, w);
      ctx.fillStyle = "rgba(17, 17, 17, 0.85)"; ctx.fill();
      ctx.strokeStyle = "#fff"; ctx.lineWidth = 1.5; ctx.stroke();
      ctx.beginPath(); ctx.moveTo(l / 2 + 0.45 * w, 0); ctx.lineTo(l / 2, -w / 2); ctx.lineTo(l / 2, w / 2); ctx.closePath();
      ctx.fillStyle = "#facc15"; ctx.fill(); ctx.stroke();
      ctx.restore();
      ctx.fillStyle = "#111"; ctx.font = `bold ${FONT_PX}px system-ui, sans-serif`;
      ctx.textAlign = "left"; ctx.textBaseline = "alphabetic";
      ctx.fillText(m.name, sx + l / 2 + 6, sy - w / 2 - 4);
    }

    // ticks in site coordinates; labels of 7-digit CRS coordinates less a stated offset
    // ("N \u2212 1 247 000 [m]"), so no digit is clipped; the y title left of the widest label.
    // What is drawn goes to canvas.dataset.axes (JSON), for tests and screen readers.
    drawAxes(ctx, p) {
      ctx.fillStyle = "#1d2329"; ctx.strokeStyle = "#66707a"; ctx.lineWidth = 1;
      ctx.font = `${FONT_PX}px system-ui, sans-serif`;
      ctx.strokeRect(p.x0 + 0.5, p.y0 + 0.5, p.x1 - p.x0, p.y1 - p.y0);
      const names = axisNames(this.shared.frame), drawn = {};
      const [xa] = this.world(p.x0, 0), [xb] = this.world(p.x1, 0);
      const x = axisLabels(names[0], ticks(xa, xb, Math.max(2, Math.floor((p.x1 - p.x0) / 80))));
      ctx.textAlign = "center"; ctx.textBaseline = "top";
      drawn.x = { title: x.title, offset_m: x.offset, ticks: [] };
      for (const t of x.ticks) {
        const [sx] = this.screen(t.value, 0), half = ctx.measureText(t.text).width / 2;
        ctx.beginPath(); ctx.moveTo(sx, p.y1); ctx.lineTo(sx, p.y1 + 4); ctx.stroke();
        ctx.fillText(t.text, sx, p.y1 + 5);
        drawn.x.ticks.push({ ...t, at_px: sx, left_px: sx - half, right_px: sx + half });
      }
      ctx.textAlign = "right"; ctx.fillText(x.title, p.x1, p.y1 + 19);
      drawn.x.title_box_px = [p.x1 - ctx.measureText(x.title).width, p.x1];
      const [, ya] = this.world(0, p.y1), [, yb] = this.world(0, p.y0);
      const y = axisLabels(names[1], ticks(ya, yb, Math.max(2, Math.floor((p.y1 - p.y0) / 60))));
      ctx.textBaseline = "middle";
      drawn.y = { title: y.title, offset_m: y.offset, ticks: [] };
      let leftmost = p.x0 - 6;
      for (const t of y.ticks) {
        const [, sy] = this.screen(0, t.value), width = ctx.measureText(t.text).width;
        ctx.beginPath(); ctx.moveTo(p.x0 - 4, sy); ctx.lineTo(p.x0, sy); ctx.stroke();
        ctx.fillText(t.text, p.x0 - 6, sy);
        leftmost = Math.min(leftmost, p.x0 - 6 - width);
        drawn.y.ticks.push({ ...t, at_px: sy, left_px: p.x0 - 6 - width, right_px: p.x0 - 6 });
      }
      // the rotated title's height is one line: its centre a line's half left of the labels
      const tx = Math.max(FONT_PX / 2 + 1, leftmost - 4 - FONT_PX / 2);
      ctx.save(); ctx.translate(tx, (p.y0 + p.y1) / 2); ctx.rotate(-Math.PI / 2);
      ctx.textAlign = "center"; ctx.fillText(y.title, 0, 0); ctx.restore();
      drawn.y.title_box_px = [tx - FONT_PX / 2, tx + FONT_PX / 2];
      this.canvas.dataset.axes = JSON.stringify(drawn);
    }

    drawScaleBar(ctx, p) {
      const m = this.shared.view.mPerPx, len = niceStep((p.x1 - p.x0) * m * 0.25, 1), px = len / m;
      const x = p.x0 + 10, y = p.y1 - 12;
      ctx.fillStyle = "rgba(255,255,255,0.85)"; ctx.fillRect(x - 4, y - 20, px + 8, 28);
      ctx.fillStyle = "#111"; ctx.fillRect(x, y, px / 2, 4);
      ctx.strokeStyle = "#111"; ctx.strokeRect(x + 0.5, y + 0.5, px, 4);
      ctx.textAlign = "left"; ctx.textBaseline = "bottom"; ctx.font = `${FONT_PX}px system-ui, sans-serif`;
      ctx.fillText(`${len} m`, x, y - 2);
      this.canvas.dataset.scaleBarM = len;
    }

    drawNorth(ctx, p) {
      const x = p.x1 - 18, y = p.y0 + 10;
      ctx.fillStyle = "rgba(255,255,255,0.85)"; ctx.fillRect(x - 12, y - 2, 24, 42);
      ctx.fillStyle = "#111"; ctx.beginPath(); ctx.moveTo(x, y + 2); ctx.lineTo(x + 7, y + 22); ctx.lineTo(x, y + 17); ctx.lineTo(x - 7, y + 22); ctx.closePath(); ctx.fill();
      ctx.font = `bold ${FONT_PX}px system-ui, sans-serif`; ctx.textAlign = "center"; ctx.textBaseline = "top";
      ctx.fillText("N", x, y + 24);
    }
  }

  // a track's runs: poses ([x, y, heading, t_ms], in time order) split where more than gapS
  // seconds passed from one to the next (or a time is unknown), so a gap is drawn as a gap,
  // not as a straight line across it; without gapS one run
  function trackRuns(poses, gapS) {
    const runs = [];
    poses.forEach((p, i) => {
      const dt = i ? (p[3] - poses[i - 1][3]) / 1000 : 0;
      if (!i || (gapS !== undefined && !(dt <= gapS))) runs.push([p]); else runs[runs.length - 1].push(p);
    });
    return runs;
  }

  // the view that shows the whole frame in a canvas of w x h CSS pixels
  function fitView(frame, w, h) {
    const pw = w - MARGIN.left - MARGIN.right, ph = h - MARGIN.top - MARGIN.bottom;
    const W = frame.cols * frame.resolution_m, H = frame.rows * frame.resolution_m;
    return { cx: frame.origin_x_m + W / 2, cy: frame.origin_y_m + H / 2, mPerPx: Math.max(W / pw, H / ph) * 1.02 };
  }

  return {
    decode, sameGrid, sameValues, difference, range, roundedOut, absMax, heightScale, cutFillScale, errorScale,
    legend, hillshade, hillshadeChanged, picture, pictureChanged, partEdges, cellAt, MapView, fitView, trackRuns,
    ticks, label, niceStep, FONT_PX, axisLabels, axisNames, positionText, grouped,
  };
})();
