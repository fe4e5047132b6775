// The model slice (hand-drawn on a canvas). Two parameters chosen by two selects span a grid;
// every other parameter is held at the unscented incumbent. The grid's mixture mean, std and
// UEI come from POST /v1/studies/{id}/predict (batched to the request's point bound) and are
// fetched again only when the number of trials changes or the selection does. Over the heat
// map: the trials projected onto the plane, both incumbents, and the input noise around the
// unscented incumbent (its +-1 sd ellipse and the sigma points that fall in the plane).
// A one-parameter study gets a line chart instead: mean +- std band and UEI.

import * as api from "./api.js";
import { COLORS, legendItem } from "./convergence.js";
import { el, num, svg, ticks, tickText } from "./format.js";

const GRID = 32; // cells per axis of a 2-D slice (1024 points: two predict requests)
const NEAR = 0.1; // trials farther off the plane than this (unit cube) are faded
const LINE = 120; // points of a 1-D slice
const HINT = "Point at the plot to read the model there.";

const VIRIDIS = ["#440154", "#472d7b", "#3b528b", "#2c728e", "#21918c", "#28ae80", "#5ec962", "#addc30", "#fde725"];
const INFERNO = ["#000004", "#1b0c41", "#4a0c6b", "#781c6d", "#a52c60", "#cf4446", "#ed6925", "#fb9b06", "#f7d13d", "#fcffa4"];
const QUANTITIES = {
  mean: { label: "mixture mean", map: VIRIDIS },
  std: { label: "mixture std", map: VIRIDIS },
  uei: { label: "UEI", map: INFERNO },
};

/** [r, g, b] of `t` in [0, 1] along a list of hex stops. */
function colorAt(stops, t) {
  const x = Math.min(Math.max(Number.isFinite(t) ? t : 0, 0), 1) * (stops.length - 1);
  const i = Math.min(Math.floor(x), stops.length - 2);
  const f = x - i;
  const rgb = (h) => [1, 3, 5].map((k) => parseInt(h.slice(k, k + 2), 16));
  const a = rgb(stops[i]);
  const b = rgb(stops[i + 1]);
  return a.map((v, k) => Math.round(v + (b[k] - v) * f));
}

const css = (rgb) => `rgb(${rgb[0]},${rgb[1]},${rgb[2]})`;

/** The legend keys of the slice's markers (small SVGs). */
function sliceKey(kind) {
  const s = svg("svg", { width: 26, height: 14, viewBox: "0 0 26 14", "aria-hidden": "true" });
  const add = (tag, attrs) => s.append(svg(tag, attrs));
  if (kind === "quality") add("circle", { cx: 13, cy: 7, r: 4, fill: "#fff", stroke: "#111", "stroke-width": 1.5 });
  if (kind === "collision") add("path", { d: "M9,3L17,11M9,11L17,3", stroke: COLORS.collision, "stroke-width": 2.5 });
  if (kind === "faded") add("circle", { cx: 13, cy: 7, r: 4, fill: "#fff", stroke: "#111", "stroke-width": 1.5, opacity: 0.3 });
  if (kind === "pending") add("circle", { cx: 13, cy: 7, r: 4, fill: "none", stroke: "#111", "stroke-dasharray": "2 1.5" });
  if (kind === "observed") add("rect", { x: 8, y: 2, width: 10, height: 10, fill: "none", stroke: COLORS.observed, "stroke-width": 2.5 });
  if (kind === "unscented") add("circle", { cx: 13, cy: 7, r: 5, fill: COLORS.unscented, stroke: "#fff", "stroke-width": 1.5 });
  if (kind === "noise") add("ellipse", { cx: 13, cy: 7, rx: 11, ry: 5, fill: "none", stroke: COLORS.unscented, "stroke-width": 1.5, "stroke-dasharray": "3 2" });
  if (kind === "sigma") add("circle", { cx: 13, cy: 7, r: 2.5, fill: "#fff", stroke: COLORS.unscented, "stroke-width": 1.5 });
  if (kind === "band") add("rect", { x: 1, y: 3, width: 24, height: 8, fill: "#9ecae9" });
  if (kind === "mean") add("path", { d: "M1,7H25", stroke: "#1f4e79", "stroke-width": 2 });
  if (kind === "uei") add("path", { d: "M1,7H25", stroke: "#cf4446", "stroke-width": 2, "stroke-dasharray": "5 3" });
  return s;
}

export function createSlice(studyId, onError) {
  const $ = (x) => document.getElementById(x);
  const canvas = $("slice-canvas");
  const figure = $("slice");
  const selX = $("slice-x");
  const selY = $("slice-y");
  const selQ = $("slice-quantity");
  const note = $("slice-note");
  const legend = $("slice-legend");
  const readout = $("slice-readout");
  readout.textContent = HINT;
  canvas.addEventListener("mouseleave", () => (readout.textContent = HINT));

  let data = null; // the latest { study, trials, best }
  let grid = null; // the latest predictions: { xi, yi, preds, fixed }
  let modelKey = null; // the trial count the grid was predicted for
  let paramsKey = "";
  let loading = false;
  let again = false;
  let layout = null; // where the last drawing put the plot, for the mouse readout

  function fillSelects(study) {
    const names = study.parameters.map((p) => p.name);
    const key = names.join("\u0000");
    if (key === paramsKey) return;
    paramsKey = key;
    const options = () => names.map((n, i) => el("option", { value: i }, n));
    selX.replaceChildren(...options());
    selY.replaceChildren(...options());
    selX.value = "0";
    selY.value = names.length > 1 ? "1" : "0";
    const twoD = names.length > 1;
    $("slice-y-label").hidden = !twoD;
    selQ.parentElement.hidden = !twoD;
  }

  /**
   * The point every parameter off the slice is held at, in the user's units. Built from entries
   * (own properties, as JSON.parse makes them), so that a parameter named `__proto__` is a
   * coordinate, not the object's prototype.
   */
  function anchor() {
    const { study, best } = data;
    const inc = (best && (best.unscented || best.observed)) || null;
    return Object.fromEntries(
      study.parameters.map((p) => [p.name, inc ? inc.parameters[p.name] : (p.low + p.high) / 2]),
    );
  }

  async function load() {
    if (loading) {
      again = true;
      return;
    }
    loading = true;
    figure.dataset.state = "loading";
    try {
      do {
        again = false;
        const { study } = data;
        const ps = study.parameters;
        const xi = Number(selX.value);
        const yi = ps.length > 1 ? Number(selY.value) : -1;
        const fixed = anchor();
        const at = (p, k, n) => p.low + ((k + 0.5) / n) * (p.high - p.low);
        const points = [];
        if (yi < 0) {
          for (let i = 0; i < LINE; i++) points.push({ ...fixed, [ps[xi].name]: at(ps[xi], i, LINE) });
        } else {
          // Row-major from the bottom row (low y) up; cell centres stay inside the bounds.
          for (let j = 0; j < GRID; j++) {
            for (let i = 0; i < GRID; i++) {
              points.push({ ...fixed, [ps[xi].name]: at(ps[xi], i, GRID), [ps[yi].name]: at(ps[yi], j, GRID) });
            }
          }
        }
        const preds = await api.predict(studyId, points);
        grid = { xi, yi, preds, fixed };
      } while (again);
      draw();
    } catch (e) {
      figure.dataset.state = "error";
      onError(e);
    } finally {
      loading = false;
    }
  }

  function draw() {
    if (!grid || !data) return;
    const dpr = window.devicePixelRatio || 1;
    const W = 760;
    const H = 560;
    if (canvas.width !== W * dpr) {
      canvas.width = W * dpr;
      canvas.height = H * dpr;
    }
    const ctx = canvas.getContext("2d");
    ctx.setTransform(dpr, 0, 0, dpr, 0, 0);
    ctx.clearRect(0, 0, W, H);
    ctx.font = "12px sans-serif";
    if (grid.yi < 0) drawLine(ctx, W, H);
    else drawMap(ctx);
    figure.dataset.state = "ready";
    figure.dataset.points = String(grid.preds.length);
  }

  /** Trials with a point on the plot: modelled ones and pending ones. */
  function shownTrials() {
    return data.trials.filter((t) => t.state === "completed" || t.state === "pending");
  }

  function marker(ctx, t, X, Y) {
    ctx.lineWidth = 1.5;
    if (t.state === "pending") {
      ctx.setLineDash([2, 1.5]);
      ctx.strokeStyle = "#111";
      ctx.beginPath();
      ctx.arc(X, Y, 4.5, 0, 2 * Math.PI);
      ctx.stroke();
      ctx.setLineDash([]);
    } else if (t.outcome && t.outcome.kind === "collision") {
      for (const [w, c] of [[4.5, "#fff"], [2.5, COLORS.collision]]) {
        ctx.lineWidth = w;
        ctx.strokeStyle = c;
        ctx.beginPath();
        ctx.moveTo(X - 5, Y - 5);
        ctx.lineTo(X + 5, Y + 5);
        ctx.moveTo(X - 5, Y + 5);
        ctx.lineTo(X + 5, Y - 5);
        ctx.stroke();
      }
    } else {
      ctx.fillStyle = "#fff";
      ctx.strokeStyle = "#111";
      ctx.beginPath();
      ctx.arc(X, Y, 4, 0, 2 * Math.PI);
      ctx.fill();
      ctx.stroke();
    }
  }

  function incumbentMarks(ctx, best, pos) {
    if (best && best.observed) {
      const [X, Y] = pos(best.observed);
      // A hollow square, so that the unscented mark shows through when both are one trial.
      ctx.strokeStyle = "#111";
      ctx.lineWidth = 4;
      ctx.strokeRect(X - 7, Y - 7, 14, 14);
      ctx.strokeStyle = COLORS.observed;
      ctx.lineWidth = 2.5;
      ctx.strokeRect(X - 7, Y - 7, 14, 14);
    }
    if (best && best.unscented) {
      const [X, Y] = pos(best.unscented);
      ctx.fillStyle = COLORS.unscented;
      ctx.strokeStyle = "#fff";
      ctx.lineWidth = 2;
      ctx.beginPath();
      ctx.arc(X, Y, 6.5, 0, 2 * Math.PI);
      ctx.fill();
      ctx.stroke();
    }
  }

  function sigmaDot(ctx, X, Y) {
    ctx.fillStyle = "#fff";
    ctx.strokeStyle = COLORS.unscented;
    ctx.lineWidth = 2;
    ctx.beginPath();
    ctx.arc(X, Y, 3, 0, 2 * Math.PI);
    ctx.fill();
    ctx.stroke();
  }

  /** The sigma-point offset along parameter i, in unit-cube units: sqrt(d + k) sd_i. */
  function sigmaOffset(i) {
    const s = data.study.settings;
    return Math.sqrt(data.study.parameters.length + s.sigma_point_k) * s.input_noise[i];
  }

  const place = (u) => (data.study.settings.sigma_points === "clipped" ? Math.min(Math.max(u, 0), 1) : u);

  function drawMap(ctx) {
    const { study, best } = data;
    const ps = study.parameters;
    const { xi, yi, preds } = grid;
    const q = selQ.value;
    const stops = QUANTITIES[q].map;
    const L = 84;
    const T = 20;
    const S = 480;
    layout = { L, T, S, twoD: true };
    const values = preds.map((p) => p[q]);
    const lo = Math.min(...values);
    const hi = Math.max(...values);
    const norm = (v) => (hi > lo ? (v - lo) / (hi - lo) : 0.5);

    // Heat map cells (the grid's bottom row is the lowest y), then the frame.
    const cell = S / GRID;
    preds.forEach((p, k) => {
      const i = k % GRID;
      const j = Math.floor(k / GRID);
      ctx.fillStyle = css(colorAt(stops, norm(p[q])));
      ctx.fillRect(L + i * cell, T + S - (j + 1) * cell, cell + 0.5, cell + 0.5);
    });
    ctx.strokeStyle = "#444";
    ctx.lineWidth = 1;
    ctx.strokeRect(L, T, S, S);

    // Unit-cube coordinates to canvas pixels. Markers are not clipped to the box: unclipped
    // sigma points may leave it, and showing that is the point.
    const X = (u) => L + u * S;
    const Y = (u) => T + S - u * S;

    // Trials, projected onto the plane; those far from it (other parameters more than NEAR
    // away from the held values, in the unit cube) faded, and drawn first.
    const held = ps.map((p) => (grid.fixed[p.name] - p.low) / (p.high - p.low));
    const others = ps.map((_, i) => i).filter((i) => i !== xi && i !== yi);
    const far = (t) => Math.hypot(...others.map((i) => t.unit[i] - held[i])) > NEAR;
    const trials = shownTrials();
    ctx.globalAlpha = 0.3;
    for (const t of trials.filter(far)) marker(ctx, t, X(t.unit[xi]), Y(t.unit[yi]));
    ctx.globalAlpha = 1;
    for (const t of trials.filter((t) => !far(t))) marker(ctx, t, X(t.unit[xi]), Y(t.unit[yi]));

    // Both incumbents, then the input noise around the unscented one: its +-1 sd ellipse and
    // the sigma points in this plane (the centre and +-sqrt(d + k) sd along each axis; the
    // other 2(d - 2) sigma points project onto the centre).
    incumbentMarks(ctx, best, (inc) => [X(inc.unit[xi]), Y(inc.unit[yi])]);
    if (best && best.unscented) {
      const ux = best.unscented.unit[xi];
      const uy = best.unscented.unit[yi];
      const sx = study.settings.input_noise[xi];
      const sy = study.settings.input_noise[yi];
      ctx.strokeStyle = "#fff";
      ctx.lineWidth = 3.5;
      ctx.beginPath();
      ctx.ellipse(X(ux), Y(uy), sx * S, sy * S, 0, 0, 2 * Math.PI);
      ctx.stroke();
      ctx.strokeStyle = COLORS.unscented;
      ctx.lineWidth = 2;
      ctx.setLineDash([5, 3]);
      ctx.stroke();
      ctx.setLineDash([]);
      const ox = sigmaOffset(xi);
      const oy = sigmaOffset(yi);
      for (const [dx, dy] of [[ox, 0], [-ox, 0], [0, oy], [0, -oy]]) {
        sigmaDot(ctx, X(place(ux + dx)), Y(place(uy + dy)));
      }
    }

    // Axes in the user's units.
    ctx.fillStyle = "#222";
    const axis = (p, horizontal) => {
      const ts = ticks(p.low, p.high, 6);
      const step = ts.length > 1 ? ts[1] - ts[0] : p.high - p.low;
      for (const v of ts) {
        const u = (v - p.low) / (p.high - p.low);
        if (horizontal) {
          ctx.textAlign = "center";
          ctx.fillText(tickText(v, step), X(u), T + S + 30);
          ctx.fillRect(X(u), T + S + 14, 1, 5);
        } else {
          ctx.textAlign = "right";
          ctx.fillText(tickText(v, step), L - 22, Y(u) + 4);
          ctx.fillRect(L - 19, Y(u), 5, 1);
        }
      }
    };
    axis(ps[xi], true);
    axis(ps[yi], false);
    ctx.textAlign = "center";
    ctx.font = "13px sans-serif";
    ctx.fillText(ps[xi].name, L + S / 2, T + S + 50);
    ctx.save();
    ctx.translate(18, T + S / 2);
    ctx.rotate(-Math.PI / 2);
    ctx.fillText(ps[yi].name, 0, 0);
    ctx.restore();

    // The colour scale.
    const BX = L + S + 36;
    const BW = 18;
    for (let k = 0; k < S; k++) {
      ctx.fillStyle = css(colorAt(stops, 1 - k / (S - 1)));
      ctx.fillRect(BX, T + k, BW, 1.5);
    }
    ctx.strokeStyle = "#444";
    ctx.strokeRect(BX, T, BW, S);
    ctx.fillStyle = "#222";
    ctx.font = "12px sans-serif";
    ctx.textAlign = "left";
    const bt = ticks(lo, hi, 6);
    const bstep = bt.length > 1 ? bt[1] - bt[0] : hi - lo;
    for (const v of hi > lo ? bt : [lo]) {
      const yy = T + S - norm(v) * S;
      ctx.fillRect(BX + BW, yy, 5, 1);
      ctx.fillText(hi > lo ? tickText(v, bstep) : num(v), BX + BW + 8, yy + 4);
    }
    ctx.save();
    ctx.translate(BX + BW + 70, T + S / 2);
    ctx.rotate(-Math.PI / 2);
    ctx.textAlign = "center";
    ctx.font = "13px sans-serif";
    ctx.fillText(QUANTITIES[q].label, 0, 0);
    ctx.restore();

    canvas.setAttribute(
      "aria-label",
      `${QUANTITIES[q].label} over ${ps[xi].name} and ${ps[yi].name}: from ${num(lo)} to ${num(hi)}`,
    );
    setLegend(true, others.length > 0);
  }

  function drawLine(ctx, W, H) {
    const { study, best } = data;
    const p = study.parameters[grid.xi];
    const preds = grid.preds;
    const L = 72;
    const T = 14;
    const PW = W - L - 90;
    const PH = H - T - 60;
    layout = { L, T, S: PW, twoD: false };
    const ys = preds.flatMap((r) => [r.mean - r.std, r.mean + r.std]);
    for (const t of data.trials) if (t.state === "completed") ys.push(t.target);
    let lo = Math.min(...ys);
    let hi = Math.max(...ys);
    const pad = 0.05 * (hi - lo || 1);
    lo -= pad;
    hi += pad;
    const ueis = preds.map((r) => r.uei);
    const uhi = Math.max(...ueis) || 1;
    const X = (u) => L + u * PW;
    const Y = (v) => T + PH - ((v - lo) / (hi - lo)) * PH;
    const YU = (v) => T + PH - (v / uhi) * PH;
    const U = (i) => (i + 0.5) / preds.length;

    // The mean +- std band, the mean, and UEI on its own (right) axis.
    ctx.fillStyle = "#9ecae9";
    ctx.beginPath();
    preds.forEach((r, i) => ctx.lineTo(X(U(i)), Y(r.mean + r.std)));
    for (let i = preds.length - 1; i >= 0; i--) ctx.lineTo(X(U(i)), Y(preds[i].mean - preds[i].std));
    ctx.closePath();
    ctx.fill();
    const line = (f, color, dash) => {
      ctx.strokeStyle = color;
      ctx.lineWidth = 2;
      ctx.setLineDash(dash);
      ctx.beginPath();
      preds.forEach((r, i) => ctx.lineTo(X(U(i)), f(r)));
      ctx.stroke();
      ctx.setLineDash([]);
    };
    line((r) => Y(r.mean), "#1f4e79", []);
    line((r) => YU(r.uei), "#cf4446", [5, 3]);

    for (const t of shownTrials()) {
      if (t.state === "completed") marker(ctx, t, X(t.unit[0]), Y(t.target));
    }
    if (best && best.unscented) {
      // The input noise: +-1 sd around the unscented incumbent, and its three sigma points.
      const u = best.unscented.unit[0];
      const sd = study.settings.input_noise[0];
      const yv = Y(best.unscented.value);
      ctx.strokeStyle = COLORS.unscented;
      ctx.lineWidth = 2;
      ctx.setLineDash([5, 3]);
      ctx.beginPath();
      ctx.moveTo(X(u - sd), yv);
      ctx.lineTo(X(u + sd), yv);
      ctx.stroke();
      ctx.setLineDash([]);
    }
    incumbentMarks(ctx, best, (inc) => [X(inc.unit[0]), Y(inc.value)]);
    if (best && best.unscented) {
      const u = best.unscented.unit[0];
      const o = sigmaOffset(0);
      for (const d of [-o, o]) sigmaDot(ctx, X(place(u + d)), Y(best.unscented.value));
    }

    ctx.strokeStyle = "#444";
    ctx.lineWidth = 1;
    ctx.strokeRect(L, T, PW, PH);
    ctx.fillStyle = "#222";
    const xt = ticks(p.low, p.high, 8);
    const xs = xt.length > 1 ? xt[1] - xt[0] : 1;
    ctx.textAlign = "center";
    for (const v of xt) {
      const u = (v - p.low) / (p.high - p.low);
      ctx.fillText(tickText(v, xs), X(u), T + PH + 16);
      ctx.fillRect(X(u), T + PH, 1, 5);
    }
    ctx.fillText(p.name, L + PW / 2, T + PH + 38);
    const yt = ticks(lo, hi, 6);
    const ystep = yt.length > 1 ? yt[1] - yt[0] : 1;
    ctx.textAlign = "right";
    for (const v of yt) {
      ctx.fillText(tickText(v, ystep), L - 8, Y(v) + 4);
      ctx.fillRect(L - 5, Y(v), 5, 1);
    }
    ctx.textAlign = "left";
    ctx.fillStyle = "#cf4446";
    const ut = ticks(0, uhi, 4);
    const ustep = ut.length > 1 ? ut[1] - ut[0] : uhi;
    for (const v of ut) ctx.fillText(tickText(v, ustep), L + PW + 8, YU(v) + 4);
    ctx.save();
    ctx.translate(18, T + PH / 2);
    ctx.rotate(-Math.PI / 2);
    ctx.textAlign = "center";
    ctx.fillStyle = "#222";
    ctx.fillText("mean ± std (target)", 0, 0);
    ctx.restore();
    ctx.save();
    ctx.translate(W - 14, T + PH / 2);
    ctx.rotate(-Math.PI / 2);
    ctx.textAlign = "center";
    ctx.fillStyle = "#cf4446";
    ctx.fillText("UEI", 0, 0);
    ctx.restore();
    canvas.setAttribute("aria-label", `mixture mean, std and UEI over ${p.name}`);
    setLegend(false);
  }

  function setLegend(twoD, faded = false) {
    const items = twoD
      ? [
          ["quality", "trial (quality)"],
          ["collision", "collision"],
          ["pending", "pending"],
          ...(faded ? [["faded", `faded: more than ${NEAR} (unit cube) off this plane`]] : []),
          ["observed", "observed incumbent"],
          ["unscented", "unscented incumbent"],
          ["noise", "input noise ±1 sd"],
          ["sigma", "sigma points in this plane"],
        ]
      : [
          ["band", "mean ± std"],
          ["mean", "mixture mean"],
          ["uei", "UEI (right axis)"],
          ["quality", "trial target"],
          ["collision", "collision"],
          ["observed", "observed incumbent"],
          ["unscented", "unscented incumbent at u(x)"],
          ["noise", "input noise ±1 sd"],
          ["sigma", "sigma points"],
        ];
    legend.replaceChildren(...items.map(([k, t]) => legendItem(k, t, sliceKey)));
  }

  function describe() {
    const { study } = data;
    const ps = study.parameters;
    const others = ps.filter((_, i) => i !== grid.xi && i !== grid.yi);
    const held = others.map((p) => `${p.name} = ${num(grid.fixed[p.name])}`).join(", ");
    const n = grid.preds.length;
    note.textContent =
      (others.length
        ? `Other parameters held at the unscented incumbent (${held}); trials are projected onto this plane. `
        : "") + `${n} predictions for ${data.trials.filter((t) => t.state === "completed").length} completed trials.`;
  }

  // The mouse readout: the grid cell (or line point) under the pointer.
  canvas.addEventListener("mousemove", (event) => {
    if (!grid || !layout) return;
    const r = canvas.getBoundingClientRect();
    const scale = 760 / r.width;
    const px = (event.clientX - r.left) * scale;
    const py = (event.clientY - r.top) * ((560 / r.height) || 1);
    const u = (px - layout.L) / layout.S;
    const v = layout.twoD ? 1 - (py - layout.T) / layout.S : 0.5;
    if (u < 0 || u >= 1 || v < 0 || v >= 1) {
      readout.textContent = HINT;
      return;
    }
    const n = layout.twoD ? GRID : grid.preds.length;
    const k = layout.twoD ? Math.floor(v * GRID) * GRID + Math.floor(u * GRID) : Math.floor(u * n);
    const p = grid.preds[k];
    if (!p) return;
    const at = Object.entries(p.parameters)
      .map(([name, value]) => `${name} ${num(value)}`)
      .join(", ");
    readout.textContent = `at ${at}\nmean ${num(p.mean)} · std ${num(p.std)}\nEI ${num(p.ei)} · UEI ${num(p.uei)}`;
  });

  selX.addEventListener("change", () => {
    if (selX.value === selY.value) selY.value = String((Number(selX.value) + 1) % data.study.parameters.length);
    load().then(() => grid && describe());
  });
  selY.addEventListener("change", () => {
    if (selX.value === selY.value) selX.value = String((Number(selY.value) + 1) % data.study.parameters.length);
    load().then(() => grid && describe());
  });
  selQ.addEventListener("change", draw);

  return {
    /** New data: redraw the markers; predict again only when the trial count changed. */
    update(study, trials, best) {
      data = { study, trials, best };
      fillSelects(study);
      const completed = trials.filter((t) => t.state === "completed").length;
      if (completed === 0) {
        note.textContent = "The model needs a completed trial: the slice appears after the first tell.";
        figure.dataset.state = "empty";
        return;
      }
      const key = `${trials.length}:${completed}`;
      if (key !== modelKey) {
        modelKey = key;
        load().then(() => grid && describe());
      } else {
        draw();
      }
    },
  };
}
