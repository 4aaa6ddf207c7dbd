// Zone viewer: the light of a done bake at any height (a scrubber: the same trilinear lookup
// the engine does, between the slices), and a probe that reads the value at a world position.
import { api, why } from "../api/client";
import { errorBox, h, short } from "../dom";
import { decodeLevel, lodOf, sample, sampleUVL, type Texture } from "../sampler";

const PX = 256;  // the picture's texels a side

function fmt(v: number): string {
  return Number.isFinite(v) ? v.toPrecision(7) : String(v);
}

export function viewerPage(main: HTMLElement, bakeId: string): () => void {
  document.title = `Viewer ${short(bakeId)} · bakefarm`;
  const status = h("div", { "aria-live": "polite" }, h("p", { class: "muted" }, "loading the texture"));
  main.append(h("h1", {}, `Zone viewer: bake ${short(bakeId)}`), status);
  let stopped = false;

  void (async () => {
    const { data, error, response } = await api.GET("/api/v1/bakes/{bake_id}/texture", { params: { path: { bake_id: bakeId } } });
    if (stopped) return;
    if (!data) return status.replaceChildren(errorBox(`${why(error, response.status)}${response.status === 401 ? " (enter a token)" : ""}`));
    const t: Texture = { channels: data.channels, bounds: data.bounds, heights: data.heights,
      levels: data.levels.map((l) => ({ size: l.size, texels: decodeLevel(l.data) })) };
    const { x0, z0, x1, z1 } = t.bounds;
    const hs = t.heights, yMin = hs[0], yMax = hs[hs.length - 1];
    const colour = t.channels.slice(0, 3).every((c, i) => c === "RGB"[i]) ? [0, 1, 2] : [0, 0, 0];
    // the exposure: the brightest texel of level 0, so every height shares one scale
    let top = 0;
    const l0 = t.levels[0], nc = t.channels.length;
    for (let i = 0; i < l0.size * l0.size; i++) for (const c of colour) top = Math.max(top, l0.texels[i * nc + c]);
    top = top || 1;

    const canvas = h("canvas", { width: PX, height: PX, class: "map tex", role: "img",
      "aria-label": `the ${data.product} of ${data.zone} at the chosen height, north up; click to probe` });
    const y = h("input", { id: "height", type: "range", min: yMin, max: yMax, step: "any", value: yMin });
    const yNum = h("input", { id: "height-number", type: "number", min: yMin, max: yMax, step: "any", value: yMin });
    const lodOut = h("output", { id: "lod", for: "height" });
    const px = h("input", { id: "probe-x", type: "number", step: "any", value: (x0 + x1) / 2 });
    const py = h("input", { id: "probe-y", type: "number", step: "any", value: yMin });
    const pz = h("input", { id: "probe-z", type: "number", step: "any", value: (z0 + z1) / 2 });
    const probeOut = h("output", { id: "probe-value", for: "probe-x probe-y probe-z" });
    const ctx = canvas.getContext("2d")!;
    const img = ctx.createImageData(PX, PX);

    function draw() {
      const yy = Number(y.value);
      const lod = lodOf(t, yy);
      lodOut.textContent = `lod ${lod.toFixed(3)} (levels ${hs.map((v) => v.toString()).join(", ")} m)`;
      for (let j = 0; j < PX; j++) for (let i = 0; i < PX; i++) {
        const v = sampleUVL(t, (i + 0.5) / PX, (j + 0.5) / PX, lod);
        const o = (j * PX + i) * 4;
        for (let c = 0; c < 3; c++) img.data[o + c] = Math.round(255 * Math.pow(Math.min(1, Math.max(0, v[colour[c]] / top)), 1 / 2.2));
        img.data[o + 3] = 255;
      }
      ctx.putImageData(img, 0, 0);
    }
    function probe() {
      const r = sample(t, Number(px.value), Number(py.value), Number(pz.value));
      probeOut.textContent = t.channels.map((c, i) => `${c}=${fmt(r.value[i])}`).join(" ") + ` lod=${fmt(r.lod)}`;
      probeOut.dataset.values = JSON.stringify(r.value);
    }
    y.addEventListener("input", () => { yNum.value = y.value; py.value = y.value; draw(); probe(); });
    yNum.addEventListener("change", () => { y.value = yNum.value; py.value = yNum.value; draw(); probe(); });
    for (const el of [px, py, pz]) el.addEventListener("input", probe);
    canvas.addEventListener("click", (e) => {
      const r = canvas.getBoundingClientRect();
      px.value = String(x0 + ((e.clientX - r.left) / r.width) * (x1 - x0));
      pz.value = String(z0 + ((e.clientY - r.top) / r.height) * (z1 - z0));
      probe();
    });
    const form = h("form", { class: "probe", onsubmit: (e: Event) => { e.preventDefault(); probe(); } },
      h("fieldset", {}, h("legend", {}, "Probe at a world position (m)"),
        h("label", { for: "probe-x" }, "x "), px, " ", h("label", { for: "probe-y" }, "y "), py, " ",
        h("label", { for: "probe-z" }, "z "), pz, " ", h("button", { type: "submit", id: "probe" }, "Probe")),
      h("p", {}, "value: ", probeOut));
    status.replaceChildren(
      h("p", {}, `${data.zone} ${data.product}${data.tod ? ` (${data.tod})` : ""}: x ${x0}..${x1} m, z ${z0}..${z1} m, `,
        `${t.levels.length} levels, channels ${t.channels.join(", ")}. `, h("a", { href: `#/bakes/${bakeId}` }, "The bake")),
      h("p", {}, h("label", { for: "height" }, "Height y (m) "), y, " ", h("label", { for: "height-number", class: "muted" }, "or type it "), yNum, " ", lodOut),
      h("figure", {}, canvas, h("figcaption", {}, "x east to the right, z south down (north up)")), form);
    draw();
    probe();
  })();
  return () => { stopped = true; };
}
