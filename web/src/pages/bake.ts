// Bakes: the list, and one bake: the grid of its slice jobs per level (state, attempts, worker,
// duration), live from the event stream (no reload, no polling), its log, cancel.
import { api, type Bake, type BakeDetail, type Job, why } from "../api/client";
import { type FarmEvent, onFarmEvent } from "../api/events";
import { debounce, errorBox, h, short, table, when } from "../dom";

export function bakeRow(b: Bake) {
  return [h("a", { href: `#/bakes/${b.bake_id}` }, short(b.bake_id)), b.zone, b.tod ?? "", b.product, b.quality,
    h("span", { class: `state-${b.state}` }, b.state), `${Math.round(b.progress.fraction * 100)} %`, b.jobs,
    b.submitted_by ?? (b.source === "commit" ? `commit ${short(b.source_ref, 10)}` : "submit token"), when(b.created_at)];
}
export const BAKE_HEAD = ["bake", "zone", "time of day", "product", "quality", "state", "progress", "jobs", "by", "created"];

export function bakesPage(main: HTMLElement): () => void {
  document.title = "Bakes · bakefarm";
  const body = h("div", { class: "scroll" }, h("p", { class: "muted" }, "loading"));
  main.append(h("h1", {}, "Bakes"), body);
  let stopped = false;
  async function refresh() {
    const { data, error, response } = await api.GET("/api/v1/bakes", { params: { query: { limit: 200 } } });
    if (stopped) return;
    if (!data) return body.replaceChildren(errorBox(why(error, response.status)));
    body.replaceChildren(data.length ? table(`${data.length} most recent bakes`, BAKE_HEAD, data.map(bakeRow))
      : h("p", {}, "No bakes yet."));
  }
  const later = debounce(() => void refresh(), 300);
  const off = onFarmEvent((e) => { if (e.kind.startsWith("bake_") || e.kind === "done") later(); });
  void refresh();
  return () => { stopped = true; off(); };
}

const EVENT_STATE: Record<string, string> = { leased: "leased", done: "done", result_identical: "done",
  requeued: "queued", released: "queued", failed: "failed" };
const ESC: Record<string, string> = { "&": "&amp;", "<": "&lt;", ">": "&gt;", '"': "&quot;", "'": "&#39;" };
const esc = (t: string) => t.replace(/[&<>"']/g, (c) => ESC[c]);
const SHOWN_ATTEMPTS = 200;

interface Cell { state: string; leases: number; worker: string; seconds: number | null }
const LETTER: Record<string, string> = { queued: "q", leased: "L", done: "D", failed: "F", cancelled: "c" };
// above this many jobs a cell is one letter (its details in its title): 10,000 cells lay out fast
const COMPACT_ABOVE = 1500;
let compact = false;
// a cell's inner HTML, escaped: a 10,000-job grid is one innerHTML per level
function cellHTML(j: Cell): string {
  if (compact) return LETTER[j.state] ?? "?";
  return `<b>${esc(j.state)}</b>${j.leases} att.<br>${j.worker ? esc(j.worker.slice(0, 6)) : "-"}` +
    (j.seconds !== null ? ` ${j.seconds.toFixed(1)} s` : "");
}

// Script time of the renders (read by web/bench/bench_dashboard.py).
interface Perf { first: number | null; refetch: number[]; event: number[] }
function perf(): Perf {
  const w = window as unknown as { __bakefarmPerf?: Perf };
  return (w.__bakefarmPerf ??= { first: null, refetch: [], event: [] });
}

export function bakePage(main: HTMLElement, bakeId: string): () => void {
  document.title = `Bake ${short(bakeId)} · bakefarm`;
  const head = h("div"), msg = h("div", { "aria-live": "polite" }), grids = h("div"), attempts = h("div", { class: "scroll" });
  const log = h("ol", { class: "log", "aria-label": "live log of this bake, newest first" });
  const cancel = h("button", { type: "button", id: "cancel" }, "Cancel this bake");
  main.append(h("h1", {}, `Bake ${short(bakeId)}`), head, msg, h("h2", {}, "Jobs by level"), grids,
    h("h2", {}, "Live log"), log, h("h2", {}, "Attempts"), attempts);
  const cells = new Map<string, HTMLElement>();
  const names = new Map<string, string>();  // worker id -> name
  let stopped = false;
  let bake: BakeDetail | null = null;

  const workerName = (id: string | null | undefined) => (id ? names.get(id) ?? id : "");
  const cellOf = (j: Job): Cell => ({ state: j.state, leases: j.leases, worker: workerName(j.worker_id), seconds: j.seconds });
  const keyOf = (j: Job) => `${j.state}|${j.leases}|${j.failures}|${j.worker_id}|${j.seconds}|${j.message}`;
  const titleOf = (j: Job) => `${j.job_id}: ${j.state}, ${j.leases} attempts, ${j.failures} failures` +
    (j.worker_id ? `, worker ${workerName(j.worker_id)}` : "") + (j.message ? `: ${j.message}` : "");

  function job(j: Job) {
    const li = cells.get(j.job_id);
    if (!li) return;
    const key = keyOf(j);
    if (li.dataset.key === key) return;  // unchanged: no DOM work
    li.dataset.key = key;
    li.dataset.state = j.state;
    li.title = titleOf(j);
    li.innerHTML = cellHTML(cellOf(j));
  }

  function drawGrids(d: BakeDetail) {
    const levels = new Map<number, Job[]>();
    for (const j of d.jobs_detail) (levels.get(j.level) ?? levels.set(j.level, []).get(j.level)!).push(j);
    const parts: HTMLElement[] = [];
    cells.clear();
    compact = d.jobs_detail.length > COMPACT_ABOVE;
    for (const [level, jobs] of [...levels.entries()].sort((a, b) => a[0] - b[0])) {
      const cols = Math.max(1, Math.round(Math.sqrt(jobs.length)));
      const ol = h("ol", { class: compact ? "grid compact" : "grid", "aria-label": `level ${level}: ${jobs.length} jobs` });
      ol.style.gridTemplateColumns = compact ? `repeat(${cols}, 12px)` : `repeat(${cols}, minmax(5.5em, 1fr))`;
      ol.innerHTML = jobs.map((j) => `<li data-job="${esc(j.job_id)}" data-state="${esc(j.state)}" ` +
        `data-key="${esc(keyOf(j))}" title="${esc(titleOf(j))}">${cellHTML(cellOf(j))}</li>`).join("");
      for (const li of ol.children) cells.set((li as HTMLElement).dataset.job!, li as HTMLElement);
      const doneN = jobs.filter((j) => j.state === "done").length;
      parts.push(h("section", { "aria-label": `level ${level}` }, h("h3", {}, `Level ${level} `,
        h("span", { class: "muted", "data-level-done": level }, `(${doneN}/${jobs.length} done)`)), ol));
    }
    grids.replaceChildren(...parts);
  }

  async function refresh() {
    const [{ data, error, response }, w] = await Promise.all([
      api.GET("/api/v1/bakes/{bake_id}", { params: { path: { bake_id: bakeId } } }), api.GET("/api/v1/workers")]);
    if (stopped) return;
    for (const x of w.data ?? []) names.set(x.worker_id, x.name);
    if (!data) return msg.replaceChildren(errorBox(why(error, response.status)));
    const t0 = performance.now();
    const first = bake === null || bake.jobs_detail.length !== data.jobs_detail.length;
    bake = data;
    head.replaceChildren(h("div", { class: "scroll" }, table("Bake", BAKE_HEAD, [bakeRow(data)])),
      data.message ? h("p", {}, data.message) : "",
      data.region ? h("p", {}, `region x0 z0 x1 z1: ${data.region.join(", ")} m`) : "",
      data.result_dir ? h("p", {}, `result: ${data.result_dir} `, h("a", { href: `#/viewer/${bakeId}`, id: "view" }, "View the light")) : "",
      ["queued", "running"].includes(data.state) ? cancel : "");
    if (first) drawGrids(data);
    else {
      for (const j of data.jobs_detail) job(j);
      const byLevel = new Map<number, [number, number]>();
      for (const j of data.jobs_detail) {
        const c = byLevel.get(j.level) ?? byLevel.set(j.level, [0, 0]).get(j.level)!;
        c[1]++;
        if (j.state === "done") c[0]++;
      }
      for (const el of grids.querySelectorAll<HTMLElement>("[data-level-done]")) {
        const [d, n] = byLevel.get(Number(el.dataset.levelDone)) ?? [0, 0];
        el.textContent = `(${d}/${n} done)`;
      }
    }
    const shown = data.attempts.slice(-SHOWN_ATTEMPTS).reverse();
    attempts.replaceChildren(table(shown.length < data.attempts.length
      ? `the ${shown.length} most recent of ${data.attempts.length} attempts` : `${data.attempts.length} attempts, newest first`,
    ["job", "worker", "started", "ended", "outcome", "message"],
    shown.map((a) => [a.job_id, names.get(a.worker_id) ?? short(a.worker_id), when(a.started_at), when(a.ended_at),
      a.outcome ?? "running", a.message])));
    const ms = performance.now() - t0;
    if (first) {
      perf().first = ms;
      // the refetch after events: every 0.3 s at most, every 1.3 s for 10,000 jobs (an event
      // updates its own cell at once)
      later = debounce(() => void refresh(), Math.min(5000, 300 + data.jobs_detail.length / 10));
    } else perf().refetch.push(ms);
  }

  cancel.addEventListener("click", async () => {
    const { data, error, response } = await api.POST("/api/v1/bakes/{bake_id}/cancel", { params: { path: { bake_id: bakeId } } });
    msg.replaceChildren(data ? h("p", { role: "status" }, `cancelled: ${data.state}`)
      : errorBox(`cancel refused (${response.status}): ${why(error, response.status)}`));
    void refresh();
  });

  let later = debounce(() => void refresh(), 300);
  const latencies: number[] = ((window as unknown as { __bakefarmLatencies: number[] }).__bakefarmLatencies ??= []);
  const off = onFarmEvent((e: FarmEvent) => {
    if (e.bake_id !== bakeId) return;
    const t0 = performance.now();
    const li = e.job_id ? cells.get(e.job_id) : undefined;
    const st = EVENT_STATE[e.kind];
    if (li && st) {  // at once, from the event; the refetch fills in attempts and duration
      const leases = Number(/(\d+) att\./.exec(li.textContent ?? "")?.[1] ?? 0) + (e.kind === "leased" ? 1 : 0);
      if (compact) li.title = `${e.job_id}: ${st}${e.worker_id ? `, worker ${workerName(e.worker_id)}` : ""}`;
      li.dataset.state = st;
      li.dataset.key = "";
      li.innerHTML = cellHTML({ state: st, leases, worker: workerName(e.worker_id),
        seconds: typeof e.seconds === "number" ? e.seconds : null });
      if (e.kind === "done") latencies.push(Date.now() - Date.parse(e.ts));
    }
    log.prepend(h("li", {}, `${e.ts.slice(11, 23)} ${e.kind}${e.job_id ? ` ${e.job_id}` : ""}` +
      (e.worker_id ? ` by ${names.get(e.worker_id) ?? short(e.worker_id)}` : "") + (e.message ? `: ${e.message}` : "")));
    if (log.childElementCount > 500) log.lastElementChild?.remove();
    perf().event.push(performance.now() - t0);
    later();
  });
  void refresh();
  return () => { stopped = true; off(); };
}
