// Bakes: the list, and one bake: the grid of its slice jobs per level (state, attempts, worker,
// duration), live from the event stream (no reload, no polling), its log, cancel.
import { api, type Bake, type BakeDetail, type Job, why } from "../api/client";
import { type FarmEvent, onFarmEvent } from "../api/events";
import { debounce, errorBox, h, short, table, when } from "../dom";
import { type Cell, COMPACT_ABOVE, canvasGrid, esc, type LevelGrid, listGrid } from "./jobgrid";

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
const SHOWN_ATTEMPTS = 200;
const PREVIEW_EVERY_MS = 1000;  // a level's picture is fetched again at most once a second

// Script time of the renders (read by web/bench/bench_dashboard.py).
interface Perf { first: number | null; refetch: number[]; event: number[] }
function perf(): Perf {
  const w = window as unknown as { __bakefarmPerf?: Perf };
  return (w.__bakefarmPerf ??= { first: null, refetch: [], event: [] });
}
/** "canvas" or "list" forces the grid kind (the benchmark's baseline, the browser test) */
const forced = () => (window as unknown as { __bakefarmGrid?: string }).__bakefarmGrid;

/** A level's picture as far as its jobs have landed (GET .../levels/{level}/preview), drawn on a canvas. */
function levelPreview(bakeId: string, level: number) {
  const canvas = h("canvas", { class: "level-preview", width: 1, height: 1, role: "img", "data-level-preview": level,
    "aria-label": `level ${level} as far as its jobs have landed (not landed: transparent)` });
  let shown = -1, want = 0, busy = false, timer = 0, last = 0;
  async function kick(): Promise<void> {
    if (want === shown || want === 0 || busy || timer) return;
    const wait = last + PREVIEW_EVERY_MS - Date.now();
    if (wait > 0) {
      timer = window.setTimeout(() => { timer = 0; void kick(); }, wait);
      return;
    }
    busy = true;
    last = Date.now();
    const done = want;
    try {
      const r = await api.GET("/api/v1/bakes/{bake_id}/levels/{level}/preview",
        { params: { path: { bake_id: bakeId, level } }, parseAs: "blob" });
      if (r.data) {
        const bmp = await createImageBitmap(r.data as Blob);
        canvas.width = bmp.width;
        canvas.height = bmp.height;
        canvas.getContext("2d")?.drawImage(bmp, 0, 0);
        shown = done;
        canvas.dataset.landed = r.response.headers.get("X-Bakefarm-Jobs-Landed") ?? "";
      }
    } finally {
      busy = false;
    }
    void kick();
  }
  const load = (done: number) => { want = done; void kick(); };
  return { el: canvas, load };
}

export function bakePage(main: HTMLElement, bakeId: string): () => void {
  document.title = `Bake ${short(bakeId)} · bakefarm`;
  const head = h("div"), msg = h("div", { "aria-live": "polite" }), grids = h("div"), attempts = h("div", { class: "scroll" });
  const log = h("ol", { class: "log", "aria-label": "live log of this bake, newest first" });
  const cancel = h("button", { type: "button", id: "cancel" }, "Cancel this bake");
  main.append(h("h1", {}, `Bake ${short(bakeId)}`), head, msg, h("h2", {}, "Jobs by level"), grids,
    h("h2", {}, "Live log"), log, h("h2", {}, "Attempts"), attempts);
  const names = new Map<string, string>();  // worker id -> name
  let stopped = false;
  let bake: BakeDetail | null = null;
  let levels: { level: number; grid: LevelGrid; preview: ReturnType<typeof levelPreview>; counter: HTMLElement }[] = [];
  const cellState = new Map<string, Cell>();  // the last known cell of every job (the events patch it)

  const workerName = (id: string | null | undefined) => (id ? names.get(id) ?? id : "");
  const titleOf = (j: Job) => `${j.job_id}: ${j.state}, ${j.leases} attempts, ${j.failures} failures` +
    (j.worker_id ? `, worker ${workerName(j.worker_id)}` : "") + (j.message ? `: ${j.message}` : "");
  let lazyTitles = false;  // the canvas grid: a job's words only when pointed at
  const cellOf = (j: Job): Cell => ({ job_id: j.job_id, state: j.state, leases: j.leases, worker: workerName(j.worker_id),
    seconds: j.seconds, title: lazyTitles ? () => titleOf(j) : titleOf(j) });
  const keyOf = (c: Cell) => `${c.state}|${c.leases}|${c.worker}|${c.seconds}|${typeof c.title === "string" ? c.title : ""}`;

  function set(c: Cell) {
    cellState.set(c.job_id, c);
    for (const l of levels) if (l.grid.set(c)) return;
  }

  function counters() {
    for (const l of levels) {
      const n = l.grid.counts(), total = Object.values(n).reduce((a, b) => a + b, 0);
      l.counter.textContent = `(${n.done ?? 0}/${total} done)`;
      l.preview.load(n.done ?? 0);
    }
  }

  function drawGrids(d: BakeDetail) {
    const kind = forced() ?? (d.jobs_detail.length > COMPACT_ABOVE ? "canvas" : "list");
    lazyTitles = kind === "canvas";
    const byLevel = new Map<number, Cell[]>();
    for (const j of d.jobs_detail) {
      const c = cellOf(j);
      cellState.set(j.job_id, c);
      (byLevel.get(j.level) ?? byLevel.set(j.level, []).get(j.level)!).push(c);
    }
    const parts: HTMLElement[] = [];
    levels = [];
    for (const [level, cells] of [...byLevel.entries()].sort((a, b) => a[0] - b[0])) {
      const grid = kind === "canvas" ? canvasGrid(level, cells) : listGrid(level, cells, keyOf);
      const preview = levelPreview(bakeId, level);
      const counter = h("span", { class: "muted", "data-level-done": level });
      levels.push({ level, grid, preview, counter });
      parts.push(h("section", { "aria-label": `level ${level}`, class: "level" }, h("h3", {}, `Level ${level} `, counter),
        h("div", { class: "level-row" }, grid.el,
          h("figure", { class: "level-figure" }, preview.el, h("figcaption", {}, `level ${level} as its jobs land`)))));
    }
    grids.replaceChildren(...parts);
    counters();
  }

  async function refresh() {
    const [{ data, error, response }, w] = await Promise.all([
      api.GET("/api/v1/bakes/{bake_id}", { params: { path: { bake_id: bakeId } } }), api.GET("/api/v1/workers")]);
    if (stopped) return;
    for (const x of w.data ?? []) names.set(x.worker_id, x.name);
    if (!data) return msg.replaceChildren(errorBox(why(error, response.status)));
    const t0 = performance.now();
    const first = bake === null || bake.jobs_detail.length !== data.jobs_detail.length;
    render(data, first);
    const ms = performance.now() - t0;
    if (first) {
      perf().first = ms;
      // the refetch after events: every 0.3 s at most, every 1.3 s for 10,000 jobs (an event
      // updates its own cell at once)
      later = debounce(() => void refresh(), Math.min(5000, 300 + data.jobs_detail.length / 10));
    } else perf().refetch.push(ms);
  }

  /** The page from one answer: the first time (or a new job count) the grids from scratch. */
  function render(data: BakeDetail, first: boolean) {
    bake = data;
    head.replaceChildren(h("div", { class: "scroll" }, table("Bake", BAKE_HEAD, [bakeRow(data)])),
      data.message ? h("p", {}, data.message) : "",
      data.region ? h("p", {}, `region x0 z0 x1 z1: ${data.region.join(", ")} m`) : "",
      data.result_dir ? h("p", {}, `result: ${data.result_dir} `, h("a", { href: `#/viewer/${bakeId}`, id: "view" }, "View the light")) : "",
      ["queued", "running"].includes(data.state) ? cancel : "");
    if (first) drawGrids(data);
    else {
      for (const j of data.jobs_detail) set(cellOf(j));
      counters();
    }
    const shown = data.attempts.slice(-SHOWN_ATTEMPTS).reverse();
    // one innerHTML for the attempts too (200 rows)
    const tbl = h("table");
    tbl.innerHTML = `<caption>${esc(shown.length < data.attempts.length
      ? `the ${shown.length} most recent of ${data.attempts.length} attempts` : `${data.attempts.length} attempts, newest first`)}</caption>` +
      "<thead><tr>" + ["job", "worker", "started", "ended", "outcome", "message"].map((c) => `<th scope="col">${c}</th>`).join("") +
      "</tr></thead><tbody>" + shown.map((a) => "<tr>" + [a.job_id, names.get(a.worker_id) ?? short(a.worker_id), when(a.started_at),
      when(a.ended_at), a.outcome ?? "running", a.message].map((c) => `<td>${esc(String(c))}</td>`).join("") + "</tr>").join("") +
      "</tbody>";
    attempts.replaceChildren(tbl);
  }
  // the benchmark renders the page again from the same answer, as the first time, and times it
  // (the minimum of several is its script time with the machine's load filtered out)
  (window as unknown as { __bakefarmRenderAgain?: () => number | null }).__bakefarmRenderAgain = () => {
    if (!bake) return null;
    const t0 = performance.now();
    render(bake, true);
    return performance.now() - t0;
  };

  cancel.addEventListener("click", async () => {
    const { data, error, response } = await api.POST("/api/v1/bakes/{bake_id}/cancel", { params: { path: { bake_id: bakeId } } });
    msg.replaceChildren(data ? h("p", { role: "status" }, `cancelled: ${data.state}`)
      : errorBox(`cancel refused (${response.status}): ${why(error, response.status)}`));
    void refresh();
  });

  let later = debounce(() => void refresh(), 300);
  let countLater = 0;
  const latencies: number[] = ((window as unknown as { __bakefarmLatencies: number[] }).__bakefarmLatencies ??= []);
  const off = onFarmEvent((e: FarmEvent) => {
    if (e.bake_id !== bakeId) return;
    const t0 = performance.now();
    const was = e.job_id ? cellState.get(e.job_id) : undefined;
    const st = EVENT_STATE[e.kind];
    if (was && st) {  // at once, from the event; the refetch fills in attempts and duration
      const worker = workerName(e.worker_id);
      set({ job_id: was.job_id, state: st, leases: was.leases + (e.kind === "leased" ? 1 : 0), worker,
        seconds: typeof e.seconds === "number" ? e.seconds : null,
        title: `${was.job_id}: ${st}${worker ? `, worker ${worker}` : ""}` });
      if (e.kind === "done") latencies.push(Date.now() - Date.parse(e.ts));
      if (!countLater) countLater = window.setTimeout(() => { countLater = 0; counters(); }, 250);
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
