// The studies list (GET /): one row per study with its counts by state, budget left and both
// incumbents' values. A study's /best is fetched again only when its progress changed.

import * as api from "./api.js";
import { el, num } from "./format.js";

const STATES = ["completed", "pending", "failed", "abandoned", "expired", "total"];

export function createListView() {
  const body = document.querySelector("#studies tbody");
  const empty = document.getElementById("list-empty");
  /** study id -> { key: progress as JSON, best } */
  const bestCache = new Map();

  async function bestOf(study) {
    const key = JSON.stringify(study.progress);
    const cached = bestCache.get(study.id);
    if (cached && cached.key === key) return cached.best;
    const best = await api.get(`/v1/studies/${study.id}/best`);
    bestCache.set(study.id, { key, best });
    return best;
  }

  function row(study, best) {
    const p = study.progress;
    const cell = (col, text, cls = "num") => el("td", { class: cls, dataset: { col } }, text);
    const unit = best && best.unscented;
    const observed = best && best.observed;
    return el(
      "tr",
      { dataset: { study: study.id } },
      cell("id", study.id),
      el(
        "td",
        { dataset: { col: "name" } },
        el("a", { href: `/studies/${study.id}` }, study.name),
      ),
      cell("strategy", study.settings.strategy.toUpperCase(), ""),
      cell("parameters", study.parameters.map((q) => q.name).join(", "), ""),
      ...STATES.map((s) => cell(s, p[s])),
      cell("budget_left", p.budget_left === null || p.budget_left === undefined ? "∞" : p.budget_left),
      cell("best_observed", observed ? num(observed.value) : "–"),
      cell("best_unscented", unit ? num(unit.value) : "–"),
    );
  }

  return {
    async refresh() {
      const studies = await api.all("/v1/studies");
      const bests = await Promise.all(studies.map(bestOf));
      const live = new Set(studies.map((s) => s.id));
      for (const id of bestCache.keys()) if (!live.has(id)) bestCache.delete(id);
      body.replaceChildren(...studies.map((s, i) => row(s, bests[i])));
      empty.hidden = studies.length > 0;
    },
    reset() {
      bestCache.clear();
    },
  };
}
