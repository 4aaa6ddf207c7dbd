// Farm: workers (state, current job, heartbeat age, jobs done, failures), queue depth and
// throughput as this page saw them, the database and store in use.
import { api, type Worker, why } from "../api/client";
import { onFarmEvent } from "../api/events";
import { ago, debounce, errorBox, h, s, short, table } from "../dom";

const RECENT_BAKES = 10;
const FAILURES = new Set(["failed", "bad_input", "rejected", "expired"]);

function metric(text: string, name: string): number {
  const m = new RegExp(`^${name} ([0-9.eE+-]+)$`, "m").exec(text);
  return m ? Number(m[1]) : 0;
}

function spark(label: string, values: number[]): SVGElement {
  const w = 240, hgt = 40, max = Math.max(1, ...values);
  const pts = values.map((v, i) => `${(i / Math.max(1, values.length - 1)) * w},${hgt - (v / max) * (hgt - 4) - 2}`).join(" ");
  return s("svg", { class: "spark", width: w, height: hgt, viewBox: `0 0 ${w} ${hgt}`, role: "img", "aria-label": label },
    s("title", {}, label), s("polyline", { points: pts || `0,${hgt} ${w},${hgt}`, fill: "none", stroke: "#0b57a4", "stroke-width": 2 }));
}

/** Jobs done per minute over the last hour, from the attempts of the recent bakes. */
function hourChart(ends: number[]): SVGElement {
  const now = Date.now(), bins = new Array<number>(60).fill(0);
  for (const t of ends) {
    const m = Math.floor((now - t) / 60000);
    if (m >= 0 && m < 60) bins[59 - m]++;
  }
  const w = 480, hgt = 120, pad = 24, max = Math.max(1, ...bins), bw = (w - pad) / 60;
  const total = bins.reduce((a, b) => a + b, 0);
  const label = `jobs done per minute over the last hour: ${total} in all, at most ${Math.max(...bins)} in a minute`;
  const svg = s("svg", { class: "spark", width: w, height: hgt + 16, viewBox: `0 0 ${w} ${hgt + 16}`, role: "img", "aria-label": label },
    s("title", {}, label),
    s("text", { x: 0, y: 10, "font-size": 10, fill: "#1b1b1b" }, String(max)),
    s("text", { x: pad, y: hgt + 14, "font-size": 10, fill: "#1b1b1b" }, "-60 min"),
    s("text", { x: w - 28, y: hgt + 14, "font-size": 10, fill: "#1b1b1b" }, "now"),
    s("line", { x1: pad, y1: hgt, x2: w, y2: hgt, stroke: "#4a4a4a" }));
  bins.forEach((v, i) => {
    if (v) svg.append(s("rect", { x: pad + i * bw, y: hgt - (v / max) * (hgt - 12), width: Math.max(1, bw - 1),
      height: (v / max) * (hgt - 12), fill: "#0b57a4" }));
  });
  return svg;
}

export function farmPage(main: HTMLElement): () => void {
  document.title = "Farm · bakefarm";
  const status = h("div", { "aria-live": "polite" });
  const health = h("div");
  const charts = h("div");
  const hour = h("div");
  const workers = h("div", { class: "scroll" });
  main.append(h("h1", {}, "Farm"), status, health, h("h2", {}, "Queue"), charts, hour, h("h2", {}, "Workers"), workers);
  const depth: number[] = [], rate: number[] = [];
  let doneSinceTick = 0, lastTick = Date.now();
  let stopped = false;

  async function refresh() {
    const [w, m, hl, b] = await Promise.all([api.GET("/api/v1/workers"), api.GET("/metrics", { parseAs: "text" }),
      api.GET("/api/v1/health"), api.GET("/api/v1/bakes", { params: { query: { limit: RECENT_BAKES } } })]);
    if (stopped) return;
    if (hl.data) {
      health.replaceChildren(table("Scheduler", ["version", "database", "store", "schema"],
        [[hl.data.version, hl.data.database, hl.data.store, hl.data.schema_revision]]));
    } else health.replaceChildren(errorBox(`health: ${why(hl.error, hl.response.status)}`));
    const text = typeof m.data === "string" ? m.data : "";
    const q = metric(text, "bakefarm_queue_depth"), leased = metric(text, "bakefarm_leases_active");
    const now = Date.now();
    depth.push(q);
    rate.push((doneSinceTick * 60000) / Math.max(1, now - lastTick));
    doneSinceTick = 0;
    lastTick = now;
    for (const a of [depth, rate]) if (a.length > 1800) a.shift();  // an hour at one sample per 2 s
    charts.replaceChildren(h("ul", { class: "cards" },
      h("li", {}, "queue depth", h("span", { class: "v", "data-metric": "queue-depth" }, q), spark("queue depth since this page opened", depth)),
      h("li", {}, "leased now", h("span", { class: "v" }, leased)),
      h("li", {}, "jobs done per minute", h("span", { class: "v" }, rate[rate.length - 1].toFixed(1)),
        spark("jobs done per minute since this page opened", rate))));
    // jobs done and failures per worker: the attempts of the most recent bakes
    const counts = new Map<string, { done: number; failed: number }>();
    const ends: number[] = [];
    const details = await Promise.all((b.data ?? []).map((x) =>
      api.GET("/api/v1/bakes/{bake_id}", { params: { path: { bake_id: x.bake_id } } })));
    for (const d of details) for (const a of d.data?.attempts ?? []) {
      const c = counts.get(a.worker_id) ?? { done: 0, failed: 0 };
      if (a.outcome === "done") {
        c.done++;
        if (a.ended_at) ends.push(Date.parse(a.ended_at));
      }
      else if (a.outcome && FAILURES.has(a.outcome)) c.failed++;
      counts.set(a.worker_id, c);
    }
    if (stopped) return;
    hour.replaceChildren(h("figure", {}, hourChart(ends),
      h("figcaption", {}, `jobs done per minute, last hour (the ${RECENT_BAKES} most recent bakes)`)));
    if (!w.data) {
      workers.replaceChildren(errorBox(`workers: ${why(w.error, w.response.status)}`));
      return;
    }
    const rows = w.data.map((x: Worker) => [
      h("span", { title: x.worker_id }, x.name), x.hostname,
      h("span", { class: `state-${x.state}`, "data-worker-state": x.state }, x.state),
      x.job_id ?? "", ago(x.last_seen), counts.get(x.worker_id)?.done ?? 0, counts.get(x.worker_id)?.failed ?? 0,
      x.threads, short(x.worker_id)]);
    workers.replaceChildren(table(`${w.data.length} workers (jobs done and failures: the ${RECENT_BAKES} most recent bakes)`,
      ["name", "host", "state", "current job", "last heartbeat", "jobs done", "failures", "threads", "id"], rows));
    status.replaceChildren();
  }

  const later = debounce(() => void refresh().catch((e) => status.replaceChildren(errorBox(String(e)))), 250);
  const off = onFarmEvent((e) => {
    if (e.kind === "done") doneSinceTick++;
    later();
  });
  const timer = window.setInterval(later, 2000);  // heartbeat ages and lost workers need no event
  later();
  return () => {
    stopped = true;
    off();
    window.clearInterval(timer);
  };
}
