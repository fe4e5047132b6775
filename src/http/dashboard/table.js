// The trial table: one row per trial, parameters in the user's units, sortable by clicking a
// column head (again to reverse), filtered by state. The incumbents' rows are marked.

import { el, num, outcomeText } from "./format.js";

export function createTrialTable(table, filter, count) {
  const head = table.querySelector("thead tr");
  const body = table.querySelector("tbody");
  let columns = [];
  let columnsKey = "";
  let rows = [];
  let sort = { key: "n", dir: 1 };

  /** The columns for a study: key, heading, the sort value of a row, and its cell text. */
  function columnsFor(study) {
    const params = study.parameters.map((p) => ({
      key: `p:${p.name}`,
      label: p.name,
      numeric: true,
      value: (r) => r.t.parameters[p.name],
      text: (r) => num(r.t.parameters[p.name]),
    }));
    return [
      { key: "n", label: "#", numeric: true, value: (r) => r.n, text: (r) => r.n },
      { key: "id", label: "id", numeric: true, value: (r) => r.t.id, text: (r) => r.t.id },
      { key: "state", label: "state", value: (r) => r.t.state, text: (r) => r.t.state },
      { key: "origin", label: "origin", value: (r) => r.t.origin, text: (r) => r.t.origin.replace("_", " ") },
      ...params,
      { key: "outcome", label: "outcome", value: (r) => outcomeText(r.t.outcome), text: (r) => outcomeText(r.t.outcome) },
      {
        key: "target",
        label: "target",
        numeric: true,
        value: (r) => (r.t.target ?? -Infinity),
        text: (r) => num(r.t.target),
      },
      { key: "incumbent", label: "incumbent", value: (r) => r.best, text: (r) => r.best },
    ];
  }

  function renderHead() {
    head.replaceChildren(
      ...columns.map((c) => {
        const sorted = sort.key === c.key;
        const th = el(
          "th",
          {
            scope: "col",
            class: c.numeric ? "num" : "",
            "aria-sort": sorted ? (sort.dir > 0 ? "ascending" : "descending") : "none",
            dataset: { key: c.key },
          },
          el("button", { type: "button" }, c.label, el("span", { class: "arrow", "aria-hidden": "true" }, sorted ? (sort.dir > 0 ? " ▲" : " ▼") : "")),
        );
        th.querySelector("button").addEventListener("click", () => {
          sort = { key: c.key, dir: sort.key === c.key ? -sort.dir : 1 };
          renderHead();
          renderBody();
        });
        return th;
      }),
    );
  }

  function renderBody() {
    const col = columns.find((c) => c.key === sort.key) || columns[0];
    const shown = rows.filter((r) => !filter.value || r.t.state === filter.value);
    shown.sort((a, b) => {
      const va = col.value(a);
      const vb = col.value(b);
      const c = col.numeric ? va - vb : String(va).localeCompare(String(vb));
      return (c || a.n - b.n) * sort.dir;
    });
    body.replaceChildren(
      ...shown.map((r) =>
        el(
          "tr",
          { class: `${r.t.state} ${r.best ? "incumbent" : ""}`.trim(), dataset: { trial: r.t.id } },
          ...columns.map((c) => el("td", { class: c.numeric ? "num" : "", dataset: { col: c.key } }, c.text(r))),
        ),
      ),
    );
    count.textContent =
      shown.length === rows.length
        ? `${rows.length} trials`
        : `${shown.length} of ${rows.length} trials shown`;
  }

  filter.addEventListener("change", renderBody);

  return {
    update(study, trials, best) {
      const key = study.parameters.map((p) => p.name).join("\u0000");
      if (key !== columnsKey) {
        columns = columnsFor(study);
        columnsKey = key;
        renderHead();
      }
      const obs = best && best.observed ? best.observed.trial_id : null;
      const uns = best && best.unscented ? best.unscented.trial_id : null;
      rows = trials.map((t, i) => ({
        n: i + 1,
        t,
        best: [t.id === obs ? "observed" : "", t.id === uns ? "unscented" : ""].filter(Boolean).join(", "),
      }));
      renderBody();
    },
  };
}
