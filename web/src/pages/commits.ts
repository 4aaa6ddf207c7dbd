// Commits: the watched branch's timeline (GET /api/v1/vcs/status): commit -> affected products
// -> their bakes and state -> the check-in commit; superseded (stale) products shown as such;
// failures with their message.
import { api, why } from "../api/client";
import { onFarmEvent } from "../api/events";
import { debounce, errorBox, h, short, table } from "../dom";

type Rec = Record<string, unknown>;
const str = (v: unknown) => (v === null || v === undefined ? "" : typeof v === "string" ? v : JSON.stringify(v));
const at = (v: unknown) => (typeof v === "number" ? new Date(v * 1000).toISOString().replace("T", " ").slice(0, 19) + "Z" : str(v));
const bakeLink = (id: unknown) => (typeof id === "string" && /^[0-9a-f]{32}$/.test(id)
  ? h("a", { href: `#/bakes/${id}` }, short(id)) : str(id));

type CommitInfo = Awaited<ReturnType<typeof fetchCommit>>;
const commitCache = new Map<string, Promise<CommitInfo>>();  // commits never change
async function fetchCommit(sha: string) {
  const { data } = await api.GET("/api/v1/vcs/commits/{sha}", { params: { path: { sha } } });
  return data ?? null;
}
function commitInfo(sha: string): Promise<CommitInfo> {
  let p = commitCache.get(sha);
  if (!p) {
    commitCache.set(sha, (p = fetchCommit(sha)));
    void p.then((c) => { if (!c) commitCache.delete(sha); });  // try again later (a token, a fetch)
  }
  return p;
}

/** The check-in commit's summary, author and trailers, filled in when they arrive. */
function trailers(sha: string): HTMLElement {
  const box = h("div", { class: "trailers", "data-commit": sha }, h("span", { class: "muted" }, "trailers: loading"));
  void commitInfo(sha).then((c) => {
    if (!c) return box.replaceChildren(h("span", { class: "muted" }, "trailers: not readable (a token?)"));
    box.replaceChildren(h("p", {}, `${short(c.commit, 12)} "${c.summary}" by ${c.author}`),
      c.trailers.length ? table(`trailers of ${short(c.commit, 12)}`, ["trailer", "value"],
        c.trailers.map((t) => [t.key, t.value])) : h("p", { class: "muted" }, "no trailers"));
  });
  return box;
}

export function commitsPage(main: HTMLElement): () => void {
  document.title = "Commits · bakefarm";
  const body = h("div", { class: "scroll" }, h("p", { class: "muted" }, "loading"));
  main.append(h("h1", {}, "Commits"), body);
  let stopped = false;

  async function refresh() {
    const { data, error, response } = await api.GET("/api/v1/vcs/status");
    if (stopped) return;
    if (!data) {
      body.replaceChildren(response.status === 404 ? h("p", {}, "This scheduler watches no repository (bakefarm watch, or serve with a repository).")
        : errorBox(why(error, response.status)));
      return;
    }
    const parts: (HTMLElement | string)[] = [
      table("Watched branch", ["repository", "branch", "last commit", "fetches"],
        [[data.repo, data.branch, short(data.last_commit, 12), data.fetches]])];
    const inflight = Object.entries(data.products as Record<string, Rec>);
    parts.push(h("h2", {}, "Baking now"), inflight.length
      ? table(`${inflight.length} products in flight`, ["product", "commit", "state", "bake"],
        inflight.map(([k, e]) => [k, short(str(e.commit ?? e.source_commit), 12), str(e.state), bakeLink(e.handle)]))
      : h("p", {}, "Nothing in flight."));
    const checkins = [...(data.checkins as Rec[])].reverse();
    parts.push(h("h2", {}, "Timeline"), checkins.length ? h("ol", { class: "timeline", "aria-label": "check-ins, newest first" },
      ...checkins.map((c) => {
        const bakes = (c.bakes ?? {}) as Record<string, Rec>;
        const products = (c.products as string[]) ?? [];
        const rows = [
          ...products.map((p) => [p, h("span", { class: "state-done" }, "checked in"), bakeLink(bakes[p]?.handle), bakes[p]?.cached ? "cached" : ""]),
          ...((c.stale as string[]) ?? []).map((p) => [p, "superseded (a newer bake replaces it)", bakeLink(bakes[p]?.handle), ""]),
          ...((c.unchanged as string[]) ?? []).map((p) => [p, "unchanged", bakeLink(bakes[p]?.handle), ""])];
        return h("li", {}, h("p", {}, h("b", {}, `commit ${short(str(c.source_commit), 12)}`), " -> ",
          c.commit ? `check-in ${short(str(c.commit), 12)}` : "no check-in", ` at ${at(c.at)}`,
          c.rejections ? ` (${str(c.rejections)} push rejections)` : ""),
        rows.length ? table(`products of ${short(str(c.source_commit), 12)}`, ["product", "state", "bake", "cache"], rows) : "",
        typeof c.commit === "string" && /^[0-9a-f]{40}$/.test(c.commit) ? trailers(c.commit) : "");
      })) : h("p", {}, "No check-ins yet."));
    const failures = data.failures as Rec[];
    parts.push(h("h2", {}, "Failures"), failures.length ? table(`${failures.length} failures`, ["product", "commit", "message"],
      failures.map((f) => [str(f.key), short(str(f.commit), 12), h("span", { class: "state-failed" }, str(f.message))]))
      : h("p", {}, "None."));
    const events = [...(data.events as Rec[])].reverse().slice(0, 30);
    parts.push(h("h2", {}, "Watcher log"), h("ol", { class: "log", "aria-label": "watcher log, newest first" },
      ...events.map((e) => h("li", {}, `${at(e.at)} ${str(e.level)} ${str(e.msg)}`))));
    body.replaceChildren(...parts);
  }

  const later = debounce(() => void refresh(), 300);
  const off = onFarmEvent((e) => { if (e.kind.startsWith("bake_")) later(); });
  const timer = window.setInterval(later, 5000);  // the watcher's own steps are not on the stream
  void refresh();
  return () => { stopped = true; off(); window.clearInterval(timer); };
}
