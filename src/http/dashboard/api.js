// The /v1 API as the dashboard uses it: JSON in and out, the tab's token as a bearer token,
// and RFC 9457 problem bodies turned into `ApiProblem`s that the page shows.

const TOKEN_KEY = "ubo.token";

/** The most points one predict request may carry (PredictRequest.points maxItems). */
export const MAX_PREDICT_POINTS = 1000;

/** The largest page the list endpoints give (the `limit` maximum). */
const PAGE_LIMIT = 1000;

/** A failed call: the problem body's fields, or a stand-in for a network failure. */
export class ApiProblem extends Error {
  constructor(status, title, detail, type) {
    super(`${title}: ${detail}`);
    this.status = status;
    this.title = title;
    this.detail = detail;
    this.type = type;
  }
}

export function token() {
  return sessionStorage.getItem(TOKEN_KEY) || "";
}

export function setToken(value) {
  if (value) sessionStorage.setItem(TOKEN_KEY, value);
  else sessionStorage.removeItem(TOKEN_KEY);
}

/** One call; resolves to the parsed JSON body (null for 204), rejects with an ApiProblem. */
export async function call(method, path, body) {
  const headers = { Accept: "application/json" };
  const secret = token();
  if (secret) headers.Authorization = `Bearer ${secret}`;
  if (body !== undefined) headers["Content-Type"] = "application/json";
  let response;
  try {
    response = await fetch(path, {
      method,
      headers,
      body: body === undefined ? undefined : JSON.stringify(body),
      cache: "no-store",
    });
  } catch (e) {
    throw new ApiProblem(0, "Server unreachable", `${method} ${path} failed: ${e.message}`, "");
  }
  if (response.status === 204) return null;
  const text = await response.text();
  let json = null;
  try {
    json = text ? JSON.parse(text) : null;
  } catch {
    json = null;
  }
  if (!response.ok) {
    const p = json && typeof json === "object" ? json : {};
    throw new ApiProblem(
      response.status,
      p.title || response.statusText || "Request failed",
      p.detail || text.slice(0, 300) || `${method} ${path} answered ${response.status}`,
      p.type || "",
    );
  }
  return json;
}

export const get = (path) => call("GET", path);
export const post = (path, body) => call("POST", path, body);

/** Every item of a paged list endpoint (`path` may already carry a query). */
export async function all(path) {
  const sep = path.includes("?") ? "&" : "?";
  const items = [];
  for (;;) {
    const page = await get(`${path}${sep}limit=${PAGE_LIMIT}&offset=${items.length}`);
    items.push(...page.items);
    if (page.items.length === 0 || items.length >= page.total) return items;
  }
}

/** The largest request body the server takes (its BODY_LIMIT), in bytes. */
const BODY_LIMIT = 1 << 20;

/**
 * Predictions at `points`, in order, in as many requests as the point bound and the body
 * limit need (a point of 16 parameters with long names takes over a kilobyte, so 1000 of
 * them can exceed the limit).
 */
export async function predict(studyId, points) {
  const out = [];
  const encoder = new TextEncoder();
  const longest = Math.max(1, ...points.map((p) => encoder.encode(JSON.stringify(p)).length));
  // The longest point times the count stays within half the limit: room for the envelope.
  const perRequest = Math.max(1, Math.min(MAX_PREDICT_POINTS, Math.floor(BODY_LIMIT / 2 / (longest + 1))));
  for (let i = 0; i < points.length; i += perRequest) {
    const chunk = points.slice(i, i + perRequest);
    const answer = await post(`/v1/studies/${studyId}/predict`, { points: chunk });
    out.push(...answer.predictions);
  }
  return out;
}
