// Time-series charts with uPlot (a small, maintained canvas chart library): one figure with a
// caption and a text summary (the canvas is an image to a screen reader, the summary says it).
import uPlot from "uplot";
import "uplot/dist/uPlot.min.css";
import { h } from "./dom";

export interface Series { label: string; values: (number | null)[]; colour: string; dash?: number[] }

export interface Chart { el: HTMLElement; update(t: number[], series: Series[], summary: string): void; destroy(): void }

/** A line chart of ``series`` over the times ``t`` (Unix seconds), as wide as its box. */
export function timeChart(id: string, caption: string, yLabel: string): Chart {
  const box = h("div", { class: "chart", id, role: "img", "aria-label": caption });
  const summary = h("p", { class: "muted", "data-summary": id });
  const el = h("figure", { class: "chart-figure" }, box, h("figcaption", {}, caption), summary);
  let plot: uPlot | null = null;
  let names = "";
  const width = () => Math.max(260, Math.min(720, (el.parentElement?.clientWidth ?? 720) - 8));
  const onResize = () => plot?.setSize({ width: width(), height: 200 });
  window.addEventListener("resize", onResize);
  return {
    el,
    update(t, series, text) {
      summary.textContent = text;
      const data = [t, ...series.map((s) => s.values)] as uPlot.AlignedData;
      const key = series.map((s) => s.label).join("|");
      if (plot && key === names) {
        plot.setData(data);
        return;
      }
      plot?.destroy();
      names = key;
      plot = new uPlot({
        width: width(), height: 200,
        scales: { x: { time: true }, y: { range: (_u, _min, max) => [0, Math.max(1, max * 1.1)] } },
        axes: [{ stroke: "#1b1b1b", grid: { stroke: "#e3e3e3" } },
          { label: yLabel, stroke: "#1b1b1b", grid: { stroke: "#e3e3e3" }, size: 50 }],
        series: [{ label: "time" }, ...series.map((s) => ({ label: s.label, stroke: s.colour, width: 2, dash: s.dash,
          spanGaps: false, points: { show: false } }))],
        legend: { live: false },
        cursor: { show: false },
      }, data, box);
      box.dataset.ready = String(t.length);
    },
    destroy() {
      window.removeEventListener("resize", onResize);
      plot?.destroy();
      plot = null;
    },
  };
}
