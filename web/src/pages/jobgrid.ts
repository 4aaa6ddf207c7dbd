// The bake page's job grids, one per level.  Up to COMPACT_ABOVE jobs: one list item a job (its
// state, attempts, worker and duration in words).  Above: one canvas a level, one 12 px square a
// job coloured by state, drawn in one pass (a 10,000-job bake is 10,000 fillRects, not 10,000
// nodes to lay out), its details on hover and in the title, the counts in words beside it; one
// listener a canvas.  Live updates repaint only the changed square.
import { h } from "../dom";

export interface Cell {
  job_id: string; state: string; leases: number; worker: string; seconds: number | null;
  /** its details in words (a function: the canvas grid builds them only when pointed at) */
  title: string | (() => string);
}
const titleText = (c: Cell) => (typeof c.title === "function" ? c.title() : c.title);

const ESC: Record<string, string> = { "&": "&amp;", "<": "&lt;", ">": "&gt;", '"': "&quot;", "'": "&#39;" };
export const esc = (t: string) => t.replace(/[&<>"']/g, (c) => ESC[c]);
export const COMPACT_ABOVE = 1500;
const PX = 12;  // a square's side, CSS pixels
const COLOUR: Record<string, string> = { queued: "#d4d4d4", leased: "#0b57a4", done: "#1e6b34", failed: "#a4161a",
  cancelled: "#6b4e16" };
const STATES = ["queued", "leased", "done", "failed", "cancelled"];

export function cellHTML(c: Cell): string {
  return `<b>${esc(c.state)}</b>${c.leases} att.<br>${c.worker ? esc(c.worker.slice(0, 6)) : "-"}` +
    (c.seconds !== null ? ` ${c.seconds.toFixed(1)} s` : "");
}

export interface LevelGrid {
  el: HTMLElement;
  /** a job's new state (and details); false when the job is not in this grid */
  set(c: Cell): boolean;
  counts(): Record<string, number>;
}

/** A list grid: one escaped innerHTML for the level, cells updated in place. */
export function listGrid(level: number, cells: Cell[], key: (c: Cell) => string): LevelGrid {
  const cols = Math.max(1, Math.round(Math.sqrt(cells.length)));
  const ol = h("ol", { class: "grid", "aria-label": `level ${level}: ${cells.length} jobs` });
  ol.style.gridTemplateColumns = `repeat(${cols}, minmax(5.5em, 1fr))`;
  ol.innerHTML = cells.map((c) => `<li data-job="${esc(c.job_id)}" data-state="${esc(c.state)}" ` +
    `data-key="${esc(key(c))}" title="${esc(titleText(c))}">${cellHTML(c)}</li>`).join("");
  const byId = new Map<string, HTMLElement>();
  const state = new Map<string, string>();
  for (const li of ol.children) byId.set((li as HTMLElement).dataset.job!, li as HTMLElement);
  for (const c of cells) state.set(c.job_id, c.state);
  return {
    el: ol,
    set(c) {
      const li = byId.get(c.job_id);
      if (!li) return false;
      state.set(c.job_id, c.state);
      const k = key(c);
      if (li.dataset.key === k) return true;  // unchanged: no DOM work
      li.dataset.key = k;
      li.dataset.state = c.state;
      li.title = titleText(c);
      li.innerHTML = cellHTML(c);
      return true;
    },
    counts() {
      const n: Record<string, number> = {};
      for (const s of state.values()) n[s] = (n[s] ?? 0) + 1;
      return n;
    },
  };
}

/** A canvas grid: one square a job, painted in one pass; details on hover. */
export function canvasGrid(level: number, cells: Cell[]): LevelGrid {
  const cols = Math.max(1, Math.round(Math.sqrt(cells.length)));
  const rows = Math.ceil(cells.length / cols);
  const ratio = Math.min(2, window.devicePixelRatio || 1);
  const canvas = h("canvas", { class: "jobgrid", width: cols * PX * ratio, height: rows * PX * ratio, role: "img",
    "data-level": level });
  canvas.style.width = `${cols * PX}px`;
  const words = h("p", { class: "muted grid-counts", "aria-live": "off" });
  const hover = h("p", { class: "grid-hover", "aria-live": "polite" }, "Point at a square for its job.");
  const index = new Map<string, number>();
  cells.forEach((c, i) => index.set(c.job_id, i));
  const ctx = canvas.getContext("2d");
  const paint = (i: number) => {
    if (!ctx) return;
    const x = (i % cols) * PX * ratio, y = Math.floor(i / cols) * PX * ratio;
    ctx.fillStyle = COLOUR[cells[i].state] ?? "#999999";
    ctx.fillRect(x + ratio, y + ratio, (PX - 2) * ratio, (PX - 2) * ratio);
  };
  const counts = () => {
    const n: Record<string, number> = {};
    for (const c of cells) n[c.state] = (n[c.state] ?? 0) + 1;
    return n;
  };
  const say = () => {
    const n = counts();
    const text = STATES.filter((s) => n[s]).map((s) => `${n[s]} ${s}`).join(", ");
    canvas.setAttribute("aria-label", `level ${level}: ${cells.length} jobs, ${text} (one square a job: grey queued, blue leased, green done, red failed, brown cancelled)`);
    canvas.dataset.done = String(n.done ?? 0);
    canvas.dataset.jobs = String(cells.length);
    words.textContent = text;
  };
  if (ctx) {
    ctx.fillStyle = "#ffffff";
    ctx.fillRect(0, 0, canvas.width, canvas.height);
    // one fillStyle change a state, not a job
    for (const s of STATES) {
      ctx.fillStyle = COLOUR[s];
      for (let i = 0; i < cells.length; i++) {
        if (cells[i].state !== s) continue;
        ctx.fillRect((i % cols) * PX * ratio + ratio, Math.floor(i / cols) * PX * ratio + ratio, (PX - 2) * ratio, (PX - 2) * ratio);
      }
    }
  }
  say();
  let sayLater = 0;
  canvas.addEventListener("mousemove", (e) => {
    const r = canvas.getBoundingClientRect();
    const i = Math.floor((e.clientY - r.top) / PX) * cols + Math.floor((e.clientX - r.left) / PX);
    const c = cells[i];
    if (c) {
      const text = titleText(c);
      hover.textContent = text;
      canvas.title = text;
    }
  });
  return {
    el: h("div", { class: "scroll" }, canvas, words, hover),
    set(c) {
      const i = index.get(c.job_id);
      if (i === undefined) return false;
      const was = cells[i].state;
      cells[i] = c;
      if (was !== c.state) {
        paint(i);
        if (!sayLater) sayLater = window.setTimeout(() => { sayLater = 0; say(); }, 200);
      }
      return true;
    },
    counts,
  };
}
