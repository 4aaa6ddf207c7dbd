// Artists: local-change bakes by artist (submitted_by), their regions on a map, their results.
import { api, type Bake, why } from "../api/client";
import { onFarmEvent } from "../api/events";
import { debounce, errorBox, h, s, table } from "../dom";
import { decodeLevel } from "../sampler";
import { BAKE_HEAD, bakeRow } from "./bake";

const COLOURS = ["#0b57a4", "#a4161a", "#1e6b34", "#6b4e16", "#5b2a86", "#8a4b00"];

interface ZoneFrame { bounds: { x0: number; z0: number; x1: number; z1: number }; picture: string | null }

/** The zone's bounds and a picture of level 0 (grey) from its most recent done bake, if any. */
async function zoneFrame(bakeId: string | undefined): Promise<ZoneFrame | null> {
  if (!bakeId) return null;
  const { data } = await api.GET("/api/v1/bakes/{bake_id}/texture", { params: { path: { bake_id: bakeId } } });
  if (!data) return null;
  const l0 = data.levels[0], texels = decodeLevel(l0.data), nc = data.channels.length;
  const canvas = document.createElement("canvas");
  canvas.width = canvas.height = l0.size;
  const ctx = canvas.getContext("2d");
  if (!ctx) return { bounds: data.bounds, picture: null };
  const img = ctx.createImageData(l0.size, l0.size);
  let top = 0;
  for (let i = 0; i < l0.size * l0.size; i++) top = Math.max(top, texels[i * nc]);
  for (let i = 0; i < l0.size * l0.size; i++) {
    const g = Math.round(255 * Math.pow(Math.max(0, texels[i * nc] / (top || 1)), 1 / 2.2));
    img.data.set([g, g, g, 255], i * 4);
  }
  ctx.putImageData(img, 0, 0);
  return { bounds: data.bounds, picture: canvas.toDataURL("image/png") };
}

function regionMap(zone: string, bakes: Bake[], frame: ZoneFrame | null): SVGElement {
  const rs = bakes.filter((b) => b.region).map((b) => b.region as number[]);
  const b0 = frame?.bounds ?? { x0: Math.min(...rs.map((r) => r[0])), z0: Math.min(...rs.map((r) => r[1])),
    x1: Math.max(...rs.map((r) => r[2])), z1: Math.max(...rs.map((r) => r[3])) };
  const { x0, z0, x1, z1 } = b0;
  const vb = [x0, z0, x1 - x0, z1 - z0];
  const label = `${zone} (x ${x0}..${x1} m, z ${z0}..${z1} m, north up): ${rs.length} regions`;
  const svg = s("svg", { class: "map", width: 320, height: Math.round((320 * vb[3]) / vb[2]), viewBox: vb.join(" "),
    role: "img", "aria-label": label }, s("title", {}, label));
  if (frame?.picture) svg.append(s("image", { href: frame.picture, x: x0, y: z0, width: x1 - x0, height: z1 - z0,
    preserveAspectRatio: "none", style: "image-rendering: pixelated" }));
  bakes.filter((b) => b.region).forEach((b, i) => {
    const [rx0, rz0, rx1, rz1] = b.region as number[];
    svg.append(s("rect", { x: rx0, y: rz0, width: rx1 - rx0, height: rz1 - rz0, fill: COLOURS[i % COLOURS.length],
      "fill-opacity": 0.3, stroke: COLOURS[i % COLOURS.length], "stroke-width": vb[2] / 100 },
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
    const zoneNames = [...new Set(data.filter((b) => b.region).map((b) => b.zone))];
    const frames = new Map<string, ZoneFrame | null>();
    await Promise.all(zoneNames.map(async (z) => {  // the newest done bake of the zone draws its map
      frames.set(z, await zoneFrame(data.find((b) => b.zone === z && b.state === "done" && b.product !== "height")?.bake_id));
    }));
    if (stopped) return;
    for (const [artist, bakes] of [...by.entries()].sort()) {
      const zones = [...new Set(bakes.filter((b) => b.region).map((b) => b.zone))];
      parts.push(h("section", { "aria-label": `artist ${artist}` }, h("h2", {}, artist),
        ...zones.map((z) => h("figure", {}, regionMap(z, bakes.filter((b) => b.zone === z), frames.get(z) ?? null),
          h("figcaption", {}, `regions in ${z} over its baked light (level 0)`))),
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
