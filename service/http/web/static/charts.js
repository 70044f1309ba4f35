// SVG charts drawn in CSS pixels (the viewBox is the element's own size, so a font size is
// the size on screen): the section across the design and the revision timeline.
"use strict";

const Charts = (() => {
  const NS = "http://www.w3.org/2000/svg";
  const PART_NAMES = ["outside", "swale", "front face", "crest", "back face"];
  // by label (0 outside ... 4 back face); the page fills it from GET /v1/spec/part-colours
  const PART_COLOURS = [];
  const EXAGGERATIONS = [1, 2, 5, 10, 20, 50];

  function adder(svg) {
    return (tag, attrs, text, parent) => {
      const e = document.createElementNS(NS, tag);
      for (const [k, v] of Object.entries(attrs)) e.setAttribute(k, v);
      if (text !== undefined) e.textContent = text;
      (parent || svg).appendChild(e);
      return e;
    };
  }

  function sized(svg, height) {
    const w = Math.max(280, svg.clientWidth || svg.parentElement.clientWidth);
    svg.setAttribute("viewBox", `0 0 ${w} ${height}`);
    svg.setAttribute("height", height);
    svg.innerHTML = "";
    return w;
  }

  function pathOf(xs, ys, sx, sy) {
    let d = "", pen = false;
    xs.forEach((x, i) => {
      const y = ys[i];
      if (y === null || y === undefined || Number.isNaN(y)) { pen = false; return; }
      d += `${pen ? "L" : "M"}${sx(x).toFixed(1)},${sy(y).toFixed(1)}`;
      pen = true;
    });
    return d;
  }

  // values of a map along world points (nearest cell; NaN off the map)
  function sample(map, points) {
    if (!map) return points.map(() => NaN);
    return points.map(([x, y]) => {
      const cell = Maps.cellAt(map.frame, x, y);
      return cell ? map.z[cell.row * map.frame.cols + cell.col] : NaN;
    });
  }

  // the section: heights along a line with a stated vertical exaggeration ("auto" picks the
  // smallest of EXAGGERATIONS that fits the heights); returns the exaggeration used
  function section(svg, { distances, series, parts, exaggeration, marker }) {
    const H = 300, L = 70, R = 12, T = 14, B = 64, band = 12;
    const W = sized(svg, H);
    const add = adder(svg);
    const all = series.flatMap((s) => s.values).filter((v) => !Number.isNaN(v));
    if (!all.length || distances.length < 2) { add("text", { x: L, y: 40 }, "no heights along this section"); return null; }
    const d0 = distances[0], d1 = distances[distances.length - 1];
    const pxPerM = (W - L - R) / (d1 - d0), ph = H - T - B;
    const lo = Math.min(...all), hi = Math.max(...all);
    let ve = exaggeration;
    // automatic: the strongest exaggeration at which every height still fits, stated below
    if (ve === "auto") ve = [...EXAGGERATIONS].reverse().find((e) => (hi - lo) * e * pxPerM <= ph * 0.85) || 1;
    const span = ph / (ve * pxPerM), mid = (hi + lo) / 2, zlo = mid - span / 2, zhi = mid + span / 2;
    const sx = (d) => L + (d - d0) * pxPerM, sy = (z) => T + (1 - (z - zlo) / (zhi - zlo)) * ph;
    const clipped = lo < zlo - 1e-6 || hi > zhi + 1e-6;
    add("clipPath", { id: "section-clip" });
    add("rect", { x: L, y: T, width: W - L - R, height: ph }, undefined, svg.lastChild);
    // grid and axes
    const tz = Maps.ticks(zlo, zhi, Math.max(2, Math.floor(ph / 40)));
    for (const z of tz.values) {
      add("line", { class: "grid", x1: L, x2: W - R, y1: sy(z), y2: sy(z) });
      add("text", { x: L - 6, y: sy(z) + 4, "text-anchor": "end" }, Maps.label(z, tz.step));
    }
    // at least 4 steps: a phone-wide section still gets three or more distance labels
    const td = Maps.ticks(d0, d1, Math.max(4, Math.floor((W - L - R) / 70)));
    for (const d of td.values) {
      add("line", { class: "grid", x1: sx(d), x2: sx(d), y1: T, y2: T + ph });
      add("text", { x: sx(d), y: T + ph + band + 16, "text-anchor": "middle" }, Maps.label(d, td.step));
    }
    add("text", { x: W - R, y: H - 8, "text-anchor": "end" }, "distance along the section A \u2192 B [m]");
    add("text", { x: 14, y: T + ph / 2, transform: `rotate(-90 14 ${T + ph / 2})`, "text-anchor": "middle" }, "height [m]");
    add("rect", { class: "frame", x: L, y: T, width: W - L - R, height: ph });
    // parts as a coloured band under the plot, one rectangle per run of samples of one part
    if (parts) {
      const step = distances[1] - distances[0];
      for (let i = 0, j; i < parts.length; i = j) {
        for (j = i + 1; j < parts.length && (parts[j] === parts[i] || (Number.isNaN(parts[j]) && Number.isNaN(parts[i]))); j++);
        const p = parts[i];
        if (Number.isNaN(p)) continue;
        const x0 = Math.max(L, sx(distances[i] - step / 2)), x1 = Math.min(W - R, sx(distances[j - 1] + step / 2) + 0.5);
        add("rect", { class: `part part-${p}`, x: x0, y: T + ph + 2, width: Math.max(0, x1 - x0), height: band, fill: PART_COLOURS[p] || "#999" });
      }
    }
    const g = add("g", { "clip-path": "url(#section-clip)" });
    for (const s of series) add("path", { class: s.name, d: pathOf(distances, s.values, sx, sy) }, undefined, g);
    if (marker !== null && marker !== undefined && marker >= d0 && marker <= d1) {
      add("line", { class: "marker", x1: sx(marker), x2: sx(marker), y1: T, y2: T + ph }, undefined, g);
      add("text", { x: sx(marker) + 4, y: T + 14 }, "design line");
    }
    // the highest desired point, labelled with its height
    const desired = series.find((s) => s.name === "desired");
    if (desired) {
      let k = -1;
      // on the design's footprint when the parts are known, not on the terrain beside it
      const onDesign = (i) => !parts || parts[i] > 0;
      desired.values.forEach((v, i) => { if (!Number.isNaN(v) && onDesign(i) && (k < 0 || v > desired.values[k])) k = i; });
      if (k >= 0) {
        add("circle", { class: "desired-top", cx: sx(distances[k]), cy: sy(desired.values[k]), r: 3 }, undefined, g);
        const right = sx(distances[k]) > W - R - 90;
        add("text", { class: "value", x: sx(distances[k]) + (right ? -6 : 6), y: sy(desired.values[k]) - 6, "text-anchor": right ? "end" : "start" }, `${parts ? "design top" : "desired top"} ${desired.values[k].toFixed(2)} m`);
      }
    }
    svg.dataset.exaggeration = ve;
    svg.dataset.clipped = clipped;
    // the plot's x extent [px] and the distances it spans, for a readout under a pointer
    return { exaggeration: ve, clipped, x0: L, x1: W - R, d0, d1, top: T, bottom: T + ph };
  }

  // one small chart of values per revision; y from the values' own range (not from 0)
  function series(svg, { numbers, lines, unit, height = 170 }) {
    const L = 70, R = 12, T = 12, B = 30;
    const W = sized(svg, height), add = adder(svg);
    const all = lines.flatMap((l) => l.values).filter((v) => typeof v === "number" && !Number.isNaN(v));
    if (!all.length || !numbers.length) { add("text", { x: L, y: 30 }, "no values yet"); return; }
    let lo = Math.min(...all), hi = Math.max(...all);
    const pad = hi > lo ? (hi - lo) * 0.12 : Math.max(Math.abs(hi) * 0.02, 1e-3);
    lo -= pad; hi += pad;
    const n0 = numbers[0], n1 = numbers[numbers.length - 1];
    const sx = (n) => L + (n1 > n0 ? (n - n0) / (n1 - n0) : 0.5) * (W - L - R - 10) + 5;
    const sy = (v) => T + (1 - (v - lo) / (hi - lo)) * (height - T - B);
    const ty = Maps.ticks(lo, hi, 4);
    for (const v of ty.values) {
      add("line", { class: "grid", x1: L, x2: W - R, y1: sy(v), y2: sy(v) });
      add("text", { x: L - 6, y: sy(v) + 4, "text-anchor": "end" }, Maps.label(v, ty.step));
    }
    const tn = Maps.ticks(n0, Math.max(n1, n0 + 1), Math.min(10, Math.max(1, n1 - n0)));
    for (const n of tn.values) {
      if (n > n1 || Math.round(n) !== n) continue;
      add("text", { x: sx(n), y: height - B + 16, "text-anchor": "middle" }, String(n));
    }
    add("text", { x: W - R, y: height - 4, "text-anchor": "end" }, "revision");
    add("text", { x: 14, y: T + (height - T - B) / 2, transform: `rotate(-90 14 ${T + (height - T - B) / 2})`, "text-anchor": "middle" }, unit);
    add("rect", { class: "frame", x: L, y: T, width: W - L - R, height: height - T - B });
    for (const l of lines) {
      const vals = l.values.map((v) => (typeof v === "number" ? v : NaN));
      add("path", { class: `line ${l.name}`, d: pathOf(numbers, vals, sx, sy), stroke: l.colour });
      vals.forEach((v, i) => {
        if (Number.isNaN(v)) return;
        const c = add("circle", { class: l.name, cx: sx(numbers[i]), cy: sy(v), r: 3.5, fill: l.colour });
        add("title", {}, `revision ${numbers[i]}: ${l.label} ${v.toFixed(3)} ${unit}`, c);
      });
    }
  }

  return { section, series, sample, PART_NAMES, PART_COLOURS, EXAGGERATIONS };
})();
