// The convergence chart (hand-written SVG): every completed trial's target over trial number
// (qualities as dots, collisions as red crosses at their penalised target), failed, abandoned
// and expired trials as grey ticks on the axis, the observed incumbent as a step line (the
// running maximum of the targets, computed here), and the unscented incumbent's current u(x)
// as a dashed reference line: the API gives only the current one, so no history is drawn.

import { num, svg, ticks, tickText } from "./format.js";

export const COLORS = {
  quality: "#4c78a8",
  collision: "#d62728",
  observed: "#ff7f0e",
  unscented: "#e7298a",
  other: "#9a9a9a",
};

const W = 900;
const H = 280;
const M = { left: 70, right: 16, top: 14, bottom: 44 };

/** A red cross of half-size r at (x, y). */
export function cross(x, y, r, color, width = 2) {
  return svg("path", {
    d: `M${x - r},${y - r}L${x + r},${y + r}M${x - r},${y + r}L${x + r},${y - r}`,
    stroke: color,
    "stroke-width": width,
    fill: "none",
  });
}

/** A small SVG legend key. */
function key(kind) {
  const s = svg("svg", { width: 26, height: 14, viewBox: "0 0 26 14", "aria-hidden": "true" });
  if (kind === "quality") s.append(svg("circle", { cx: 13, cy: 7, r: 4, fill: COLORS.quality }));
  if (kind === "collision") s.append(cross(13, 7, 4, COLORS.collision));
  if (kind === "other") s.append(svg("path", { d: "M13,2V12", stroke: COLORS.other, "stroke-width": 2 }));
  if (kind === "observed") {
    s.append(svg("path", { d: "M1,11H10V4H25", stroke: COLORS.observed, "stroke-width": 2.5, fill: "none" }));
  }
  if (kind === "unscented") {
    s.append(
      svg("path", { d: "M1,7H25", stroke: COLORS.unscented, "stroke-width": 2.5, "stroke-dasharray": "5 3" }),
    );
  }
  return s;
}

export function legendItem(kind, text, makeKey = key) {
  const item = document.createElement("span");
  item.className = "item";
  item.append(makeKey(kind), " ", text);
  return item;
}

export function renderConvergence(root, legend, trials, best) {
  const points = trials.map((t, i) => ({ n: i + 1, t }));
  const modelled = points.filter((p) => p.t.state === "completed" && Number.isFinite(p.t.target));
  const skipped = points.filter((p) => ["failed", "abandoned", "expired"].includes(p.t.state));
  const uValue = best && best.unscented ? best.unscented.value : null;

  // The observed incumbent after each completed trial: the running maximum of the targets.
  const steps = [];
  let running = -Infinity;
  for (const p of modelled) {
    if (p.t.target > running) {
      running = p.t.target;
      steps.push({ n: p.n, v: running });
    }
  }

  const ys = modelled.map((p) => p.t.target);
  if (uValue !== null) ys.push(uValue);
  let lo = ys.length ? Math.min(...ys) : 0;
  let hi = ys.length ? Math.max(...ys) : 1;
  if (hi - lo < 1e-12) {
    lo -= 0.5 * (Math.abs(lo) || 1);
    hi += 0.5 * (Math.abs(hi) || 1);
  }
  const pad = 0.06 * (hi - lo);
  lo -= pad;
  hi += pad;
  const nMax = Math.max(points.length, 2);
  const x = (n) => M.left + ((n - 0.5) / nMax) * (W - M.left - M.right);
  const y = (v) => H - M.bottom - ((v - lo) / (hi - lo)) * (H - M.top - M.bottom);

  const parts = [];
  // Axes, grid and ticks.
  const yt = ticks(lo, hi, 6);
  const ystep = yt.length > 1 ? yt[1] - yt[0] : hi - lo;
  for (const v of yt) {
    parts.push(svg("line", { x1: M.left, x2: W - M.right, y1: y(v), y2: y(v), stroke: "#e6e6e6" }));
    parts.push(svg("text", { x: M.left - 8, y: y(v) + 4, "text-anchor": "end", class: "tick" }, tickText(v, ystep)));
  }
  for (const n of ticks(1, nMax, 10).filter((n) => Number.isInteger(n))) {
    parts.push(svg("line", { x1: x(n), x2: x(n), y1: H - M.bottom, y2: H - M.bottom + 5, stroke: "#666" }));
    parts.push(svg("text", { x: x(n), y: H - M.bottom + 18, "text-anchor": "middle", class: "tick" }, n));
  }
  parts.push(
    svg("path", {
      d: `M${M.left},${M.top}V${H - M.bottom}H${W - M.right}`,
      stroke: "#666",
      fill: "none",
    }),
    svg("text", { x: (M.left + W - M.right) / 2, y: H - 6, "text-anchor": "middle", class: "axis" }, "trial number"),
    svg(
      "text",
      { x: 14, y: (M.top + H - M.bottom) / 2, "text-anchor": "middle", class: "axis", transform: `rotate(-90 14 ${(M.top + H - M.bottom) / 2})` },
      "target",
    ),
  );

  // The unscented incumbent now: a reference line across the whole chart.
  if (uValue !== null) {
    parts.push(
      svg(
        "line",
        {
          x1: M.left,
          x2: W - M.right,
          y1: y(uValue),
          y2: y(uValue),
          stroke: COLORS.unscented,
          "stroke-width": 2,
          "stroke-dasharray": "7 4",
          class: "unscented-line",
        },
        svg("title", {}, `unscented incumbent now: u(x) = ${num(uValue)}`),
      ),
    );
  }

  // The observed incumbent as a step line up to the last trial.
  if (steps.length) {
    let d = `M${x(steps[0].n)},${y(steps[0].v)}`;
    for (const s of steps.slice(1)) d += `H${x(s.n)}V${y(s.v)}`;
    d += `H${x(nMax)}`;
    parts.push(
      svg("path", { d, stroke: COLORS.observed, "stroke-width": 2.5, fill: "none", class: "observed-line" }),
    );
  }

  // The trials themselves.
  for (const p of modelled) {
    const title = svg("title", {}, `trial #${p.n} (id ${p.t.id}): target ${num(p.t.target)}`);
    const cx = x(p.n);
    const cy = y(p.t.target);
    const mark =
      p.t.outcome && p.t.outcome.kind === "collision"
        ? cross(cx, cy, 5, COLORS.collision)
        : svg("circle", { cx, cy, r: 4, fill: COLORS.quality });
    mark.setAttribute("class", `trial ${p.t.outcome ? p.t.outcome.kind : ""}`);
    mark.append(title);
    parts.push(mark);
  }
  for (const p of skipped) {
    parts.push(
      svg(
        "path",
        {
          d: `M${x(p.n)},${H - M.bottom - 10}V${H - M.bottom}`,
          stroke: COLORS.other,
          "stroke-width": 2,
          class: "trial skipped",
        },
        svg("title", {}, `trial #${p.n} (id ${p.t.id}): ${p.t.state}, not modelled`),
      ),
    );
  }
  if (!modelled.length) {
    const text = trials.length ? "no completed trial yet" : "no trials yet";
    parts.push(svg("text", { x: (M.left + W) / 2, y: H / 2, "text-anchor": "middle", class: "empty" }, text));
  }
  root.replaceChildren(...parts);

  legend.replaceChildren(
    legendItem("quality", "quality"),
    legendItem("collision", "collision (penalised target)"),
    legendItem("other", "failed / abandoned / expired (not modelled)"),
    legendItem("observed", "observed incumbent (running best target)"),
    legendItem("unscented", "unscented incumbent u(x), current value only (the API keeps no history)"),
  );
}
