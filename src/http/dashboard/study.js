// One study (GET /studies/{id}): the header, counts by state, both incumbents, and the
// convergence chart, trial table and model slice. Each poll reads the study (its progress
// included); the trials and /best are read again only when the progress changed.

import * as api from "./api.js";
import { clock, el, num } from "./format.js";
import { renderConvergence } from "./convergence.js";
import { createSlice } from "./slice.js";
import { createTrialTable } from "./table.js";

const COUNTS = [
  ["completed", "completed"],
  ["pending", "pending"],
  ["failed", "failed"],
  ["abandoned", "abandoned"],
  ["expired", "expired"],
  ["total", "total"],
  ["asked", "asked"],
  ["budget_left", "budget left"],
];

export function createStudyView(id) {
  const $ = (x) => document.getElementById(x);
  const table = createTrialTable($("trials"), $("trial-filter"), $("trial-count"));
  const slice = createSlice(id, (e) => view.onError && view.onError(e));
  let lastKey = null;

  function renderHeader(study) {
    document.title = `${study.name} · ubo`;
    $("study-name").textContent = study.name;
    const s = study.settings;
    const meta = Object.entries(study.metadata || {})
      .map(([k, v]) => `${k}: ${typeof v === "string" ? v : JSON.stringify(v)}`)
      .join(", ");
    const noise = s.input_noise.map(String).join(", ");
    $("study-summary").textContent = [
      `study ${study.id}`,
      `strategy ${s.strategy.toUpperCase()}`,
      `parameters ${study.parameters.map((p) => `${p.name} [${p.low}, ${p.high}]`).join(", ")}`,
      `input noise σx ${noise} (unit cube)`,
      `initial design ${s.initial_design}`,
      `collision penalty ${s.collision_penalty.enabled ? `λ ${s.collision_penalty.lambda}` : "off"}`,
      `hyperparameters ${s.hyperparameters.mode}`,
      `created ${clock(study.created_at)}`,
      meta,
    ]
      .filter(Boolean)
      .join(" · ");
  }

  function renderProgress(progress) {
    const list = $("progress");
    list.replaceChildren(
      ...COUNTS.flatMap(([key, label]) => {
        const v = progress[key];
        const text = v === null || v === undefined ? "∞" : String(v);
        return [
          el("div", { class: `chip ${key}`, dataset: { count: key } }, el("dt", {}, label), el("dd", {}, text)),
        ];
      }),
    );
  }

  /** One incumbent card: its value, trial and parameters. */
  function renderIncumbent(card, inc, numberOf, study, recommended) {
    card.classList.toggle("recommended", recommended);
    card.querySelector(".value").textContent = inc ? num(inc.value) : "–";
    card.querySelector(".value").dataset.value = inc ? String(inc.value) : "";
    const n = inc ? numberOf.get(inc.trial_id) : undefined;
    card.querySelector(".trial").textContent = inc
      ? `trial #${n ?? "?"} (id ${inc.trial_id}) · target ${num(inc.target)}` +
        (recommended ? " · this study's answer" : "")
      : "nothing observed yet";
    card.querySelector(".params tbody").replaceChildren(
      ...(inc
        ? study.parameters.map((p) =>
            el("tr", {}, el("th", { scope: "row" }, p.name), el("td", { class: "num" }, num(inc.parameters[p.name]))),
          )
        : []),
    );
  }

  const view = {
    onError: null,
    async refresh() {
      const study = await api.get(`/v1/studies/${id}`);
      renderHeader(study);
      renderProgress(study.progress);
      const key = JSON.stringify(study.progress);
      if (key === lastKey) return;
      const [trials, best] = await Promise.all([
        api.all(`/v1/studies/${id}/trials`),
        api.get(`/v1/studies/${id}/best`),
      ]);
      const numberOf = new Map(trials.map((t, i) => [t.id, i + 1]));
      const strategy = study.settings.strategy;
      renderIncumbent($("inc-observed"), best.observed, numberOf, study, strategy === "bo");
      renderIncumbent($("inc-unscented"), best.unscented, numberOf, study, strategy === "ubo");
      renderConvergence($("convergence-svg"), $("convergence-legend"), trials, best);
      table.update(study, trials, best);
      slice.update(study, trials, best);
      lastKey = key;
    },
    reset() {
      lastKey = null;
    },
  };
  return view;
}
