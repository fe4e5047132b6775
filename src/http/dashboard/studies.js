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
    let best;
    try {
      best = await api.get(`/v1/studies/${study.id}/best`);
    } catch (problem) {
      // One study whose model cannot answer (its fit ran past the engine's time limit, say)
      // leaves its own row without incumbents, not the whole list blank; asked again next time.
      if (!(problem instanceof api.ApiProblem)) throw problem;
      return { problem };
    }
    bestCache.set(study.id, { key, best });
    return best;
  }

  function row(study, best) {
    const p = study.progress;
    const cell = (col, text, cls = "num", title = undefined) =>
      el("td", { class: cls, dataset: { col }, title }, text);
    const unit = best && best.unscented;
    const observed = best && best.observed;
    const unavailable = best && best.problem && `no incumbent: ${best.problem.detail}`;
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
      cell("best_observed", observed ? num(observed.value) : "–", "num", unavailable),
      cell("best_unscented", unit ? num(unit.value) : "–", "num", unavailable),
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
