// Zone viewer: the light of a done bake at any height (a scrubber: the same trilinear lookup the
// engine does, between the slices), a vertical section along a line drawn on the map, a probe
// that reads the value at a world position, the zone's other products as layers, and a
// before/after compare with another bake of the same zone and product.
import { api, type Bake, why } from "../api/client";
import { errorBox, h, short, when } from "../dom";
import { decodeLevel, lodOf, sample, sampleUVL, type Texture } from "../sampler";

const PX = 256;  // the map's texels a side
const SW = 256, SH = 128;  // the section's

function fmt(v: number): string {
  return Number.isFinite(v) ? v.toPrecision(7) : String(v);
}

async function loadTexture(bakeId: string) {
  const r = await api.GET("/api/v1/bakes/{bake_id}/texture", { params: { path: { bake_id: bakeId } } });
  if (!r.data) return { error: `${why(r.error, r.response.status)}${r.response.status === 401 ? " (enter a token)" : ""}` };
  const d = r.data;
  const t: Texture = { channels: d.channels, bounds: d.bounds, heights: d.heights,
    levels: d.levels.map((l) => ({ size: l.size, texels: decodeLevel(l.data) })) };
  return { data: d, t };
}

export function viewerPage(main: HTMLElement, bakeId: string): () => void {
  document.title = `Viewer ${short(bakeId)} · bakefarm`;
  const status = h("div", { "aria-live": "polite" }, h("p", { class: "muted" }, "loading the texture"));
  main.append(h("h1", {}, `Zone viewer: bake ${short(bakeId)}`), status);
  let stopped = false;
  let disposeView = () => {};

  void (async () => {
    const [loaded, list] = await Promise.all([loadTexture(bakeId), api.GET("/api/v1/bakes", { params: { query: { limit: 1000 } } })]);
    if (stopped) return;
    if (!loaded.t) return status.replaceChildren(errorBox(loaded.error ?? "no texture"));
    const { data, t } = loaded;
    const { x0, z0, x1, z1 } = t.bounds;
    const hs = t.heights, yMin = hs[0], yMax = hs[hs.length - 1];
    const colour = t.channels.slice(0, 3).every((c, i) => c === "RGB"[i]) ? [0, 1, 2] : [0, 0, 0];
    // the exposure: the brightest texel of level 0, so every height and both bakes share one scale
    let top = 0;
    const l0 = t.levels[0], nc = t.channels.length;
    for (let i = 0; i < l0.size * l0.size; i++) for (const c of colour) top = Math.max(top, l0.texels[i * nc + c]);
    top = top || 1;
    const tone = (v: number) => Math.round(255 * Math.pow(Math.min(1, Math.max(0, v / top)), 1 / 2.2));
    let other: Texture | null = null;  // the compare bake

    const sameZone = (list.data ?? []).filter((b: Bake) => b.zone === data.zone && b.state === "done");
    const byKey = new Map<string, Bake>();  // the newest done bake of each product and time of day
    for (const b of sameZone) {
      const k = `${b.product}|${b.tod}`;
      if (!byKey.has(k) || b.bake_id === bakeId) byKey.set(k, b);
    }
    const layers = h("nav", { "aria-label": "Layers of this zone" }, h("ul", { class: "cards" },
      ...[...byKey.values()].map((b) => h("li", {}, b.bake_id === bakeId
        ? h("span", { "aria-current": "page" }, h("b", {}, `${b.product}${b.tod ? ` ${b.tod}` : ""}`))
        : h("a", { href: `#/viewer/${b.bake_id}` }, `${b.product}${b.tod ? ` ${b.tod}` : ""}`)))));
    // the zone's other products as overlays over the map, each with its opacity
    const overlays = [...byKey.values()].filter((b) => b.bake_id !== bakeId).map((b) => {
      const name = `${b.product}${b.tod ? ` ${b.tod}` : ""}`, id = `${b.product}${b.tod ? `-${b.tod}` : ""}`;
      const c = h("canvas", { width: PX, height: PX, class: "overlay", "data-overlay": id, "aria-hidden": "true" });
      const on = h("input", { type: "checkbox", id: `overlay-${id}` });
      const alpha = h("input", { type: "range", id: `overlay-${id}-opacity`, min: 0, max: 1, step: 0.05, value: 0.5 });
      return { b, name, id, canvas: c, on, alpha, tex: null as Texture | null, tone: null as ((v: number[]) => number[] | null) | null };
    });
    const overlayBox = h("fieldset", { class: "overlays" }, h("legend", {}, "Overlays over the map (and the 3D view's plane)"),
      ...(overlays.length ? overlays.map((o) => h("p", {}, o.on, " ", h("label", { for: o.on.id }, o.name), " ",
        h("label", { for: o.alpha.id }, "opacity "), o.alpha)) : [h("p", { class: "muted" }, "no other product of this zone is baked")]));
    const compareWith = sameZone.filter((b) => b.product === data.product && b.tod === data.tod && b.bake_id !== bakeId);
    const compare = h("select", { id: "compare" }, h("option", { value: "" }, "nothing"),
      ...compareWith.map((b) => h("option", { value: b.bake_id }, `${short(b.bake_id)} ${b.source} ${b.submitted_by ?? short(b.source_ref, 10)} ${when(b.finished_at)}`)));

    const canvas = h("canvas", { width: PX, height: PX, class: "map tex", role: "img",
      "aria-label": `the ${data.product} of ${data.zone} at the chosen height, north up; click to probe, drag to draw a section line` });
    const otherCanvas = h("canvas", { width: PX, height: PX, class: "map tex", role: "img", "aria-label": "the compared bake at the same height" });
    const diffCanvas = h("canvas", { width: PX, height: PX, class: "map tex", role: "img", "aria-label": "the difference, red where this bake is brighter, blue where darker" });
    const section = h("canvas", { width: SW, height: SH, class: "map tex", role: "img",
      "aria-label": "vertical section along the line: distance along it to the right, height up" });
    const y = h("input", { id: "height", type: "range", min: yMin, max: yMax, step: "any", value: yMin });
    const yNum = h("input", { id: "height-number", type: "number", min: yMin, max: yMax, step: "any", value: yMin });
    const lodOut = h("output", { id: "lod", for: "height" });
    const num = (id: string, v: number) => h("input", { id, type: "number", step: "any", value: v });
    const px = num("probe-x", (x0 + x1) / 2), py = num("probe-y", yMin), pz = num("probe-z", (z0 + z1) / 2);
    const probeOut = h("output", { id: "probe-value", for: "probe-x probe-y probe-z" });
    const otherOut = h("output", { id: "probe-other" });
    const la = [num("line-ax", x0), num("line-az", z0), num("line-bx", x1), num("line-bz", z1)];

    function picture(c: HTMLCanvasElement, value: (u: number, v: number) => number[] | null) {
      const ctx = c.getContext("2d");
      if (!ctx) return;
      const img = ctx.createImageData(c.width, c.height);
      for (let j = 0; j < c.height; j++) for (let i = 0; i < c.width; i++) {
        const v = value((i + 0.5) / c.width, (j + 0.5) / c.height);
        const o = (j * c.width + i) * 4;
        if (v) for (let k = 0; k < 3; k++) img.data[o + k] = v[k];
        img.data[o + 3] = v && v.length > 3 ? v[3] : 255;
      }
      ctx.putImageData(img, 0, 0);
    }
    const rgb = (v: number[]) => colour.map((c) => tone(v[c]));

    /** How an overlay product is drawn: irradiance by its brightest texel, AO grey, height
     *  from its lowest to its highest hit (no hit: transparent). */
    function toneOf(o: Texture, product: string): (v: number[]) => number[] | null {
      const l = o.levels[0], n = o.channels.length;
      if (product === "height") {
        let lo = Infinity, hi = -Infinity;
        for (let i = 0; i < l.size * l.size; i++) {
          const v = l.texels[i * n];
          if (v > -5000) { lo = Math.min(lo, v); hi = Math.max(hi, v); }
        }
        return (v) => {
          if (!(v[0] > -5000)) return [0, 0, 0, 0];
          const g = Math.round(255 * (hi > lo ? 0.1 + 0.9 * (v[0] - lo) / (hi - lo) : 1));
          return [g, g, g, 255];
        };
      }
      if (product === "ao") return (v) => { const g = Math.round(255 * Math.min(1, Math.max(0, v[0]))); return [g, g, g, 255]; };
      let mx = 0;
      for (let i = 0; i < l.size * l.size; i++) for (let c = 0; c < Math.min(3, n); c++) mx = Math.max(mx, l.texels[i * n + c]);
      mx = mx || 1;
      return (v) => [0, 1, 2].map((c) => Math.round(255 * Math.pow(Math.min(1, Math.max(0, (v[Math.min(c, n - 1)]) / mx)), 1 / 2.2)));
    }
    function drawOverlays() {
      for (const o of overlays) {
        o.canvas.style.opacity = o.alpha.value;
        o.canvas.hidden = !o.on.checked || !o.tex;
        if (!o.on.checked || !o.tex || !o.tone) continue;
        const ot = o.tex, tone = o.tone, lo = lodOf(ot, Number(y.value));
        picture(o.canvas, (u, v) => tone(sampleUVL(ot, u, v, lo)));
        o.canvas.dataset.drawn = y.value;
      }
      if (view3d) {  // the plane: the map and its overlays as they are drawn
        const c = document.createElement("canvas");
        c.width = PX;
        c.height = PX;
        const ctx = c.getContext("2d");
        if (ctx) {
          ctx.drawImage(canvas, 0, 0);
          for (const o of overlays) if (o.on.checked && o.tex) {
            ctx.globalAlpha = Number(o.alpha.value);
            ctx.drawImage(o.canvas, 0, 0);
          }
        }
        view3d.setPlane(c, Number(y.value), Number(planeAlpha.value));
      }
    }
    for (const o of overlays) {
      o.on.addEventListener("change", async () => {
        if (o.on.checked && !o.tex) {
          const r = await loadTexture(o.b.bake_id);
          if (!r.t) {
            o.on.checked = false;
            overlayBox.append(errorBox(`${o.name}: ${r.error}`));
            return;
          }
          o.tex = r.t;
          o.tone = toneOf(r.t, o.b.product);
        }
        drawOverlays();
      });
      o.alpha.addEventListener("input", drawOverlays);
    }
    const planeAlpha = h("input", { type: "range", id: "plane-opacity", min: 0, max: 1, step: 0.05, value: 0.6 });

    function draw() {
      const lod = lodOf(t, Number(y.value));
      lodOut.textContent = `lod ${lod.toFixed(3)} (levels ${hs.map((v) => v.toString()).join(", ")} m)`;
      picture(canvas, (u, v) => rgb(sampleUVL(t, u, v, lod)));
      const ctx = canvas.getContext("2d");
      if (ctx) {  // the section line
        const [ax, az, bx, bz] = la.map((e) => Number(e.value));
        ctx.strokeStyle = "#d00000";
        ctx.lineWidth = 2;
        ctx.beginPath();
        ctx.moveTo(((ax - x0) / (x1 - x0)) * PX, ((az - z0) / (z1 - z0)) * PX);
        ctx.lineTo(((bx - x0) / (x1 - x0)) * PX, ((bz - z0) / (z1 - z0)) * PX);
        ctx.stroke();
      }
      if (other) {
        const o = other, lo = lodOf(o, Number(y.value));
        picture(otherCanvas, (u, v) => rgb(sampleUVL(o, u, v, lo)));
        picture(diffCanvas, (u, v) => {
          const a = sampleUVL(t, u, v, lod), b = sampleUVL(o, u, v, lo);
          const d = colour.reduce((s, c) => s + a[c] - b[c], 0) / colour.length / top;
          const m = Math.min(255, Math.round(255 * Math.min(1, Math.abs(d) * 8)));
          return d >= 0 ? [255, 255 - m, 255 - m] : [255 - m, 255 - m, 255];
        });
      }
      drawSection();
      drawOverlays();
    }
    function drawSection() {
      const [ax, az, bx, bz] = la.map((e) => Number(e.value));
      picture(section, (s, r) => {
        const yy = yMax - r * (yMax - yMin);
        return rgb(sample(t, ax + s * (bx - ax), yy, az + s * (bz - az)).value);
      });
    }
    let view3d: import("./view3d").View3D | null = null;
    function probe() {
      const p = [Number(px.value), Number(py.value), Number(pz.value)] as const;
      view3d?.setProbe(...p);
      const r = sample(t, ...p);
      probeOut.textContent = t.channels.map((c, i) => `${c}=${fmt(r.value[i])}`).join(" ") + ` lod=${fmt(r.lod)}`;
      probeOut.dataset.values = JSON.stringify(r.value);
      if (other) {
        const o = sample(other, ...p);
        otherOut.textContent = `compared bake: ${other.channels.map((c, i) => `${c}=${fmt(o.value[i])}`).join(" ")}`;
      } else otherOut.textContent = "";
    }
    const world = (e: MouseEvent) => {
      const r = canvas.getBoundingClientRect();
      return [x0 + ((e.clientX - r.left) / r.width) * (x1 - x0), z0 + ((e.clientY - r.top) / r.height) * (z1 - z0)];
    };
    let dragFrom: number[] | null = null;
    canvas.addEventListener("mousedown", (e) => { dragFrom = world(e); });
    canvas.addEventListener("mouseup", (e) => {
      const to = world(e);
      if (dragFrom && Math.hypot(to[0] - dragFrom[0], to[1] - dragFrom[1]) > (x1 - x0) / 50) {
        [la[0].value, la[1].value, la[2].value, la[3].value] = [dragFrom[0], dragFrom[1], to[0], to[1]].map((v) => v.toFixed(2));
        draw();
      } else {
        px.value = to[0].toFixed(3);
        pz.value = to[1].toFixed(3);
        probe();
      }
      dragFrom = null;
    });
    y.addEventListener("input", () => { yNum.value = y.value; py.value = y.value; draw(); probe(); });
    yNum.addEventListener("change", () => { y.value = yNum.value; py.value = yNum.value; draw(); probe(); });
    for (const el of [px, py, pz]) el.addEventListener("input", probe);
    for (const el of la) el.addEventListener("change", draw);
    const compareBox = h("div", { class: "compare" });
    compare.addEventListener("change", async () => {
      other = null;
      compareBox.replaceChildren();
      if (compare.value) {
        const o = await loadTexture(compare.value);
        if (!o.t) return compareBox.replaceChildren(errorBox(o.error ?? "no texture"));
        other = o.t;
        compareBox.replaceChildren(h("figure", {}, otherCanvas, h("figcaption", {}, `bake ${short(compare.value)}`)),
          h("figure", {}, diffCanvas, h("figcaption", {}, "difference (red: this bake brighter; blue: darker; full at 1/8 of the brightest)")));
      }
      draw();
      probe();
    });

    const box3d = h("div", { id: "view3d" });
    const show3d = h("button", { type: "button", id: "show3d" }, "Show the 3D view");
    show3d.addEventListener("click", async () => {
      show3d.disabled = true;
      box3d.replaceChildren(h("p", { class: "muted" }, "loading three.js and the zone's meshes"));
      const [{ mount3d, loadMeshes }, g] = await Promise.all([import("./view3d"),
        api.GET("/api/v1/bakes/{bake_id}/geometry", { params: { path: { bake_id: bakeId } } })]);
      if (stopped) return;
      try {
        if (!g.data) throw new Error(`the geometry: ${why(g.error, g.response.status)}`);
        const meshes = await loadMeshes(g.data.meshes, g.data.files);
        view3d = mount3d(box3d, t, meshes, (x, yy, z) => rgb(sample(t, x, yy, z).value), (x, z) => {
          px.value = x.toFixed(3);
          pz.value = z.toFixed(3);
          probe();
        });
      } catch (e) {
        box3d.replaceChildren(errorBox(`no 3D view here: ${String(e)}`));
        return;
      }
      const v = view3d;
      disposeView = () => v.dispose();
      show3d.remove();
      box3d.append(h("p", {}, h("label", { for: "plane-opacity" }, "the map's plane at the chosen height, opacity "), planeAlpha),
        h("p", { class: "muted" }, `${g.data.meshes.map((m) => m.path).join(", ")}: ${box3d.dataset.vertices} vertices`));
      drawOverlays();
      probe();
    });
    planeAlpha.addEventListener("input", drawOverlays);
    const label = (id: string, text: string) => h("label", { for: id }, text);
    status.replaceChildren(
      h("p", {}, `${data.zone} ${data.product}${data.tod ? ` (${data.tod})` : ""}: x ${x0}..${x1} m, z ${z0}..${z1} m, `,
        `${t.levels.length} levels, channels ${t.channels.join(", ")}. `, h("a", { href: `#/bakes/${bakeId}` }, "The bake")),
      h("h2", {}, "Layers"), layers,
      h("h2", {}, "The light at a height"),
      h("p", {}, label("height", "Height y (m) "), y, " ", label("height-number", "or type it "), yNum, " ", lodOut),
      overlayBox,
      h("div", { class: "figures" },
        h("figure", {}, h("div", { class: "stack" }, canvas, ...overlays.map((o) => o.canvas)),
          h("figcaption", {}, "x east to the right, z south down (north up); click: probe, drag: section line")),
        compareBox),
      h("p", {}, label("compare", "Compare with another bake of this zone and product "), compare),
      h("form", { class: "probe", onsubmit: (e: Event) => { e.preventDefault(); probe(); } },
        h("fieldset", {}, h("legend", {}, "Probe at a world position (m)"),
          label("probe-x", "x "), px, " ", label("probe-y", "y "), py, " ", label("probe-z", "z "), pz, " ",
          h("button", { type: "submit", id: "probe" }, "Probe")),
        h("p", {}, "value: ", probeOut), h("p", {}, otherOut)),
      h("h2", {}, "3D view"), show3d, box3d,
      h("h2", {}, "Vertical section"),
      h("form", { class: "probe", onsubmit: (e: Event) => { e.preventDefault(); draw(); } },
        h("fieldset", {}, h("legend", {}, "Along the line from (x, z) to (x, z), m"),
          label("line-ax", "from x "), la[0], " ", label("line-az", "z "), la[1], " ",
          label("line-bx", "to x "), la[2], " ", label("line-bz", "z "), la[3], " ",
          h("button", { type: "submit" }, "Draw"))),
      h("figure", {}, section, h("figcaption", {}, `distance along the line to the right, height ${yMin} m (bottom) to ${yMax} m (top)`)));
    draw();
    probe();
  })();
  return () => { stopped = true; disposeView(); };
}
