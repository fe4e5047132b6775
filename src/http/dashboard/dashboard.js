// The dashboard's entry point: picks the view from the path, polls it every POLL_MS while the
// tab is visible, and owns the page furniture (the error banner, the token prompt, the live
// status line).

import { ApiProblem, setToken, token } from "./api.js";
import { clock, el } from "./format.js";
import { createListView } from "./studies.js";
import { createStudyView } from "./study.js";

const POLL_MS = 2000;

const $ = (id) => document.getElementById(id);

/** The view for this path: the studies list, or one study. */
function route() {
  const m = location.pathname.match(/^\/studies\/(\d+)\/?$/);
  const crumbs = $("crumbs");
  crumbs.replaceChildren(el("li", {}, el("a", { href: "/" }, "studies")));
  if (m) {
    crumbs.append(el("li", { "aria-current": "page" }, `study ${m[1]}`));
    $("study-view").hidden = false;
    return createStudyView(Number(m[1]));
  }
  $("list-view").hidden = false;
  return createListView();
}

// ---- error banner -------------------------------------------------------------------------

function showProblem(e) {
  const problem =
    e instanceof ApiProblem ? e : new ApiProblem(0, "Dashboard error", String(e && e.message), "");
  $("banner-title").textContent = problem.status
    ? `${problem.title} (${problem.status})`
    : problem.title;
  $("banner-detail").textContent = problem.detail;
  $("banner").hidden = false;
}

function clearProblem() {
  $("banner").hidden = true;
}

// ---- token prompt -------------------------------------------------------------------------

function showTokenState() {
  $("token-toggle").textContent = token() ? "API token: set" : "API token: none";
}

function openPrompt(open, why) {
  $("token-prompt").hidden = !open;
  $("token-toggle").setAttribute("aria-expanded", String(open));
  if (why) $("token-why").textContent = why;
  if (open) $("token-input").focus();
}

// ---- polling ------------------------------------------------------------------------------

const view = route();
let timer = null;
let running = false;
let blocked = false; // set by a 401: no polling until a token is given

function setLive(text) {
  $("live").textContent = text;
}

function schedule(delay = POLL_MS) {
  clearTimeout(timer);
  timer = null;
  if (blocked || document.hidden) return;
  timer = setTimeout(tick, delay);
}

async function tick() {
  timer = null;
  if (running || blocked || document.hidden) return;
  running = true;
  try {
    await view.refresh();
    clearProblem();
    setLive(`live · updated ${clock()}`);
  } catch (e) {
    onError(e);
  } finally {
    running = false;
    schedule();
  }
}

/** A failed refresh: a 401 asks for a token and stops polling; anything else is shown. */
function onError(e) {
  if (e instanceof ApiProblem && e.status === 401) {
    blocked = true;
    clearProblem();
    setLive("waiting for an API token");
    const lead = token()
      ? "The server refused this tab's API token."
      : "This server needs an API token to show its studies.";
    openPrompt(
      true,
      `${lead} Enter a token with the read scope (write or admin work too). ` +
        `The server said: “${e.detail}”`,
    );
    return;
  }
  if (e instanceof ApiProblem && e.status === 403) {
    setLive("token refused");
  } else {
    setLive(`error at ${clock()}; retrying`);
  }
  showProblem(e);
}

// The slice loads in the background; its failures use the same banner.
view.onError = onError;

document.addEventListener("visibilitychange", () => {
  if (document.hidden) {
    clearTimeout(timer);
    timer = null;
    if (!blocked) setLive("paused while the tab is hidden");
  } else {
    schedule(0);
  }
});

$("banner-close").addEventListener("click", clearProblem);

$("token-toggle").addEventListener("click", () => openPrompt($("token-prompt").hidden));

$("token-form").addEventListener("submit", (event) => {
  event.preventDefault();
  setToken($("token-input").value.trim());
  $("token-input").value = "";
  showTokenState();
  openPrompt(false);
  blocked = false;
  view.reset?.();
  schedule(0);
});

$("token-forget").addEventListener("click", () => {
  setToken("");
  showTokenState();
  blocked = false;
  schedule(0);
});

showTokenState();
schedule(0);
