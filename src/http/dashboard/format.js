// Formatting and small DOM helpers shared by the views. Everything the page shows goes
// through textContent (never innerHTML), so names and reasons from the API are inert.

/**
 * A number with 4 significant digits, the same way every time (the tests format the API's
 * values the same way and compare text): fixed notation for exponents -3..3, else
 * exponential ("8.123e-4", "1.235e+5"); "0" for zero, "–" for no value.
 */
export function num(v) {
  if (v === null || v === undefined || !Number.isFinite(v)) return "–";
  if (v === 0) return "0";
  const e = Number(v.toExponential(3).split("e")[1]);
  return e >= -3 && e <= 3 ? v.toFixed(3 - e) : v.toExponential(3);
}

/** A short, human form of a trial's outcome. */
export function outcomeText(outcome) {
  if (!outcome) return "";
  switch (outcome.kind) {
    case "quality":
      return `quality ${num(outcome.value)}`;
    case "collision":
      return `collision (${outcome.contacts} contact${outcome.contacts === 1 ? "" : "s"})`;
    case "failed":
      return `failed: ${outcome.reason}`;
    default:
      return outcome.kind;
  }
}

/** A time of day from an RFC 3339 stamp, in the viewer's zone. */
export function clock(stamp) {
  const d = stamp ? new Date(stamp) : new Date();
  return Number.isNaN(d.getTime()) ? "" : d.toLocaleTimeString([], { hour12: false });
}

/**
 * An element: `el("td", { class: "num", dataset: { col: "x" } }, "text", child)`.
 * Attributes are set one by one (no markup parsing); children may be strings or nodes.
 */
export function el(tag, attrs = {}, ...children) {
  const node = document.createElement(tag);
  for (const [k, v] of Object.entries(attrs)) {
    if (v === undefined || v === null || v === false) continue;
    if (k === "dataset") Object.assign(node.dataset, v);
    else node.setAttribute(k, v === true ? "" : String(v));
  }
  for (const c of children) {
    if (c === undefined || c === null) continue;
    node.append(c instanceof Node ? c : String(c));
  }
  return node;
}

/** An SVG element with attributes. */
export function svg(tag, attrs = {}, ...children) {
  const node = document.createElementNS("http://www.w3.org/2000/svg", tag);
  for (const [k, v] of Object.entries(attrs)) node.setAttribute(k, String(v));
  for (const c of children) node.append(c instanceof Node ? c : String(c));
  return node;
}

/** "Nice" tick values covering [lo, hi], about `count` of them. */
export function ticks(lo, hi, count = 5) {
  if (!(hi > lo)) return [lo];
  const raw = (hi - lo) / count;
  const mag = 10 ** Math.floor(Math.log10(raw));
  const step = [1, 2, 2.5, 5, 10].map((m) => m * mag).find((s) => s >= raw) || raw;
  const out = [];
  for (let t = Math.ceil(lo / step) * step; t <= hi + step * 1e-9; t += step) {
    out.push(Math.abs(t) < step * 1e-9 ? 0 : t);
  }
  return out;
}

/** A tick label: as many decimals as the tick spacing needs. */
export function tickText(v, step) {
  if (v === 0) return "0";
  if (Math.abs(v) >= 1e5 || Math.abs(v) < 1e-4) return v.toExponential(1);
  let digits = 0;
  while (digits < 6 && Math.abs(step * 10 ** digits - Math.round(step * 10 ** digits)) > 1e-6) digits++;
  return v.toFixed(digits);
}
