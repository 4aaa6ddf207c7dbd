// Farm: workers (state, current job, heartbeat age, jobs done, failures, blocklist), queue depth
// and throughput over the last hour (the scheduler's history: GET /api/v1/farm/history), the
// database and store in use.
import { api, type Worker, why } from "../api/client";
import { onFarmEvent } from "../api/events";
import { type Chart, timeChart } from "../chart";
import { ago, debounce, errorBox, h, short, table } from "../dom";

const RECENT_BAKES = 10;
const FAILURES = new Set(["failed", "bad_input", "rejected", "expired"]);

function blocklist(x: Worker): HTMLElement | string {
  const bakes = x.blocklisted_bakes ?? [], jobs = x.excluded_jobs ?? [];
  if (!bakes.length && !jobs.length) return "none";
  return h("span", { "data-blocklist": x.worker_id },
    ...bakes.map((b, i) => h("span", {}, i ? ", " : "", "bake ", h("a", { href: `#/bakes/${b}`, title: b }, short(b)))),
    jobs.length ? h("span", { title: jobs.join(", ") }, `${bakes.length ? "; " : ""}${jobs.length} job${jobs.length > 1 ? "s" : ""}: ${jobs.slice(0, 3).join(", ")}${jobs.length > 3 ? ", ..." : ""}`) : "");
}

export function farmPage(main: HTMLElement): () => void {
  document.title = "Farm · bakefarm";
  const status = h("div", { "aria-live": "polite" });
  const health = h("div");
  const cards = h("div");
  const depthChart: Chart = timeChart("chart-depth", "Queue depth over the last hour: jobs queued, jobs leased, workers online (one sample every 10 s)", "jobs");
  const rateChart: Chart = timeChart("chart-rate", "Throughput over the last hour: jobs done and failed attempts per minute", "per minute");
  const workers = h("div", { class: "scroll" });
  main.append(h("h1", {}, "Farm"), status, health, h("h2", {}, "Queue"), cards,
    h("div", { class: "charts" }, depthChart.el, rateChart.el), h("h2", {}, "Workers"), workers);
  let stopped = false;

  async function history() {
    const r = await api.GET("/api/v1/farm/history");
    if (stopped) return;
    if (!r.data) {
      cards.replaceChildren(errorBox(`history: ${why(r.error, r.response.status)}${r.response.status === 401 ? " (enter a token)" : ""}`));
      return;
    }
    const d = r.data, perMin = 60 / d.interval_s, n = d.t.length;
    const last = <T,>(a: T[]) => (n ? a[n - 1] : null);
    const sum = d.done.reduce((a, b) => a + b, 0), failed = d.failed.reduce<number>((a, b) => a + (b ?? 0), 0);
    const maxQ = Math.max(0, ...d.queued.map((v) => v ?? 0));
    cards.replaceChildren(h("ul", { class: "cards" },
      h("li", {}, "queue depth", h("span", { class: "v", "data-metric": "queue-depth" }, last(d.queued) ?? "-")),
      h("li", {}, "leased now", h("span", { class: "v" }, last(d.leased) ?? "-")),
      h("li", {}, "workers online", h("span", { class: "v" }, last(d.workers_online) ?? "-")),
      h("li", {}, "jobs done, last hour", h("span", { class: "v", "data-metric": "done-hour" }, sum))));
    depthChart.update(d.t, [
      { label: "queued", values: d.queued, colour: "#0b57a4" },
      { label: "leased", values: d.leased, colour: "#1e6b34", dash: [6, 3] },
      { label: "workers online", values: d.workers_online, colour: "#6b4e16", dash: [2, 3] }],
    `${n} samples; queued now ${last(d.queued) ?? "unknown"}, at most ${maxQ} in the hour` +
      (d.started_at > (d.t[0] ?? 0) ? `; the scheduler started ${ago(new Date(d.started_at * 1000).toISOString())} (depth before it unknown)` : ""));
    rateChart.update(d.t, [
      { label: "jobs done / min", values: d.done.map((v) => v * perMin), colour: "#1e6b34" },
      { label: "failed attempts / min", values: d.failed.map((v) => (v === null ? null : v * perMin)), colour: "#a4161a", dash: [6, 3] }],
    `${sum} jobs done and ${failed} failed attempts in the last hour`);
  }

  async function refresh() {
    const [w, hl, b] = await Promise.all([api.GET("/api/v1/workers"), api.GET("/api/v1/health"),
      api.GET("/api/v1/bakes", { params: { query: { limit: RECENT_BAKES } } })]);
    if (stopped) return;
    if (hl.data) {
      health.replaceChildren(table("Scheduler", ["version", "database", "store", "schema"],
        [[hl.data.version, hl.data.database, hl.data.store, hl.data.schema_revision]]));
    } else health.replaceChildren(errorBox(`health: ${why(hl.error, hl.response.status)}`));
    // jobs done and failures per worker: the attempts of the most recent bakes
    const counts = new Map<string, { done: number; failed: number }>();
    const details = await Promise.all((b.data ?? []).map((x) =>
      api.GET("/api/v1/bakes/{bake_id}", { params: { path: { bake_id: x.bake_id } } })));
    for (const d of details) for (const a of d.data?.attempts ?? []) {
      const c = counts.get(a.worker_id) ?? { done: 0, failed: 0 };
      if (a.outcome === "done") c.done++;
      else if (a.outcome && FAILURES.has(a.outcome)) c.failed++;
      counts.set(a.worker_id, c);
    }
    if (stopped) return;
    if (!w.data) {
      workers.replaceChildren(errorBox(`workers: ${why(w.error, w.response.status)}`));
      return;
    }
    const rows = w.data.map((x: Worker) => [
      h("span", { title: x.worker_id }, x.name), x.hostname,
      h("span", { class: `state-${x.state}`, "data-worker-state": x.state }, x.state),
      x.job_id ?? "", ago(x.last_seen), counts.get(x.worker_id)?.done ?? 0, counts.get(x.worker_id)?.failed ?? 0,
      blocklist(x), x.threads, short(x.worker_id)]);
    workers.replaceChildren(table(`${w.data.length} workers (jobs done and failures: the ${RECENT_BAKES} most recent bakes; blocklist: the bakes a worker is kept off and the jobs it may not take again)`,
      ["name", "host", "state", "current job", "last heartbeat", "jobs done", "failures", "blocklist", "threads", "id"], rows));
    status.replaceChildren();
  }

  const fail = (e: unknown) => status.replaceChildren(errorBox(String(e)));
  const later = debounce(() => void refresh().catch(fail), 250);
  const off = onFarmEvent(() => later());
  const timer = window.setInterval(later, 2000);  // heartbeat ages and lost workers need no event
  const histTimer = window.setInterval(() => void history().catch(fail), 10000);  // one sample every 10 s
  later();
  void history().catch(fail);
  return () => {
    stopped = true;
    off();
    window.clearInterval(timer);
    window.clearInterval(histTimer);
    depthChart.destroy();
    rateChart.destroy();
  };
}
