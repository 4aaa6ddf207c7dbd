// Results: the measured results of docs/results.md and the speed-against-accuracy reports of
// docs/results/ (tables and charts), bundled at build time from the repository's own docs.
import { marked, type Tokens } from "marked";
import { h } from "../dom";

const DOCS = import.meta.glob("../../../docs/results/*.md", { query: "?raw", import: "default", eager: true }) as Record<string, string>;
const CHARTS = import.meta.glob("../../../docs/results/*.png", { query: "?url", import: "default", eager: true }) as Record<string, string>;
const MAIN = import.meta.glob("../../../docs/results.md", { query: "?raw", import: "default", eager: true }) as Record<string, string>;

const base = (p: string) => p.slice(p.lastIndexOf("/") + 1);
const pages = new Map(Object.entries(DOCS).map(([p, text]) => [base(p).replace(/\.md$/, ""), text]));
const charts = new Map(Object.entries(CHARTS).map(([p, url]) => [base(p), url]));

marked.use({
  renderer: {
    image({ href, text }: Tokens.Image) {
      const url = charts.get(base(href));
      return url ? `<img src="${url}" alt="${text.replace(/"/g, "&quot;")}">` : `<span>[${text}]</span>`;
    },
    link({ href, tokens }: Tokens.Link) {
      const inner = this.parser.parseInline(tokens);
      const m = /^(?:results\/)?(accuracy[\w-]*)\.md$/.exec(href);
      if (m && pages.has(m[1])) return `<a href="#/results/${m[1]}">${inner}</a>`;
      if (/^https?:/.test(href)) return `<a href="${href}">${inner}</a>`;
      return inner;  // a link into the repository: its text only
    },
  },
});

export function resultsPage(main: HTMLElement, name: string): void {
  const text = name ? pages.get(name) : Object.values(MAIN)[0];
  document.title = `Results${name ? ` ${name}` : ""} · bakefarm`;
  const body = h("div", { class: "doc scroll" });
  if (!text) {
    main.append(h("h1", {}, "Results"), h("p", {}, `No report ${name}.`));
    return;
  }
  body.innerHTML = marked.parse(text, { async: false }) as string;  // the repository's own docs, at build time
  // a long command line scrolls sideways in its block: keyboard users must reach it too
  for (const pre of body.querySelectorAll("pre")) pre.tabIndex = 0;
  const nav = h("nav", { "aria-label": "Result reports" }, h("ul", { class: "cards" },
    h("li", {}, h("a", { href: "#/results" }, "Measured results")),
    ...[...pages.keys()].sort().map((k) => h("li", {}, h("a", { href: `#/results/${k}` }, k)))));
  main.append(nav, body);
}
