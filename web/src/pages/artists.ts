// Artists: local-change bakes by artist (submitted_by), their regions on a map, their results.
import { api, type Bake, why } from "../api/client";
import { onFarmEvent } from "../api/events";
import { debounce, errorBox, h, s, table } from "../dom";
import { BAKE_HEAD, bakeRow } from "./bake";

const COLOURS = ["#0b57a4", "#a4161a", "#1e6b34", "#6b4e16", "#5b2a86", "#8a4b00"];

function regionMap(zone: string, bakes: Bake[]): SVGElement {
  const rs = bakes.filter((b) => b.region).map((b) => b.region as number[]);
  const x0 = Math.min(...rs.map((r) => r[0])), z0 = Math.min(...rs.map((r) => r[1]));
  const x1 = Math.max(...rs.map((r) => r[2])), z1 = Math.max(...rs.map((r) => r[3]));
  const pad = Math.max(1, (x1 - x0) * 0.1, (z1 - z0) * 0.1);
  const vb = [x0 - pad, z0 - pad, x1 - x0 + 2 * pad, z1 - z0 + 2 * pad];
  const label = `${zone}: ${rs.length} regions between x ${x0}..${x1} m and z ${z0}..${z1} m (north up)`;
  const svg = s("svg", { class: "map", width: 320, height: Math.round((320 * vb[3]) / vb[2]), viewBox: vb.join(" "),
    role: "img", "aria-label": label }, s("title", {}, label));
  bakes.filter((b) => b.region).forEach((b, i) => {
    const [rx0, rz0, rx1, rz1] = b.region as number[];
    svg.append(s("rect", { x: rx0, y: rz0, width: rx1 - rx0, height: rz1 - rz0, fill: COLOURS[i % COLOURS.length],
      "fill-opacity": 0.25, stroke: COLOURS[i % COLOURS.length], "stroke-width": vb[2] / 160 },
      s("title", {}, `${b.submitted_by}: ${b.product} ${b.state} x ${rx0}..${rx1} z ${rz0}..${rz1}`)));
  });
  return svg;
}

export function artistsPage(main: HTMLElement): () => void {
  document.title = "Artists · bakefarm";
  const body = h("div", { class: "scroll" }, h("p", { class: "muted" }, "loading"));
  main.append(h("h1", {}, "Artists"), body);
  let stopped = false;
  async function refresh() {
    const { data, error, response } = await api.GET("/api/v1/bakes", { params: { query: { limit: 1000 } } });
    if (stopped) return;
    if (!data) return body.replaceChildren(errorBox(why(error, response.status)));
    const by = new Map<string, Bake[]>();
    for (const b of data) if (b.source === "artist") {
      const k = b.submitted_by ?? "(the shared submit token)";
      (by.get(k) ?? by.set(k, []).get(k)!).push(b);
    }
    if (!by.size) return body.replaceChildren(h("p", {}, "No artist bakes yet (bakefarm preview)."));
    const parts: HTMLElement[] = [];
    for (const [artist, bakes] of [...by.entries()].sort()) {
      const zones = [...new Set(bakes.filter((b) => b.region).map((b) => b.zone))];
      parts.push(h("section", { "aria-label": `artist ${artist}` }, h("h2", {}, artist),
        ...zones.map((z) => h("figure", {}, regionMap(z, bakes.filter((b) => b.zone === z)), h("figcaption", {}, `regions in ${z}`))),
        table(`${bakes.length} bakes by ${artist}`, [...BAKE_HEAD, "region (x0 z0 x1 z1, m)", "result"],
          bakes.map((b) => [...bakeRow(b), b.region ? b.region.join(" ") : "whole zone", b.result_dir ?? ""]))));
    }
    body.replaceChildren(...parts);
  }
  const later = debounce(() => void refresh(), 300);
  const off = onFarmEvent((e) => { if (e.kind.startsWith("bake_")) later(); });
  void refresh();
  return () => { stopped = true; off(); };
}
