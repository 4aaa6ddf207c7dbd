// The dashboard: hash routes (shareable URLs), one page at a time in <main>.
import "./style.css";
import { token } from "./api/client";
import { onLiveStatus, startLive } from "./api/events";
import { artistsPage } from "./pages/artists";
import { bakePage, bakesPage } from "./pages/bake";
import { commitsPage } from "./pages/commits";
import { farmPage } from "./pages/farm";
import { resultsPage } from "./pages/results";
import { viewerPage } from "./pages/viewer";

type Page = (main: HTMLElement, arg: string) => (() => void) | void;
const ROUTES: [RegExp, Page, string][] = [
  [/^#\/farm$/, farmPage, "Farm"],
  [/^#\/bakes$/, bakesPage, "Bakes"],
  [/^#\/bakes\/([0-9a-f]{32})$/, bakePage, "Bakes"],
  [/^#\/commits$/, commitsPage, "Commits"],
  [/^#\/artists$/, artistsPage, "Artists"],
  [/^#\/viewer\/([0-9a-f]{32})$/, viewerPage, "Bakes"],
  [/^#\/results$/, resultsPage, "Results"],
  [/^#\/results\/([\w-]+)$/, resultsPage, "Results"],
];

const main = document.getElementById("main") as HTMLElement;
let cleanup: (() => void) | void;

function route() {
  const hash = window.location.hash || "#/farm";
  if (cleanup) cleanup();
  cleanup = undefined;
  main.replaceChildren();
  for (const [re, page, nav] of ROUTES) {
    const m = re.exec(hash);
    if (!m) continue;
    for (const a of document.querySelectorAll<HTMLAnchorElement>("nav a")) {
      if (a.textContent === nav) a.setAttribute("aria-current", "page");
      else a.removeAttribute("aria-current");
    }
    cleanup = page(main, m[1] ?? "");
    return;
  }
  const h1 = document.createElement("h1");
  h1.textContent = "Not found";
  const p = document.createElement("p");
  p.textContent = `No page at ${hash}. `;
  const a = document.createElement("a");
  a.href = "#/farm";
  a.textContent = "The farm";
  p.append(a);
  main.replaceChildren(h1, p);
  document.title = "Not found · bakefarm";
}

const form = document.getElementById("token-form") as HTMLFormElement;
const input = document.getElementById("token") as HTMLInputElement;
form.addEventListener("submit", (e) => {
  e.preventDefault();
  token.set(input.value.trim());
  input.value = "";
  input.placeholder = token.get() ? "token set" : "";
  startLive();
  route();
});
document.getElementById("token-forget")?.addEventListener("click", () => {
  token.set("");
  input.placeholder = "";
  startLive();
});
input.placeholder = token.get() ? "token set" : "";
const live = document.getElementById("live") as HTMLElement;
onLiveStatus((s) => {
  live.textContent = s;
  live.dataset.state = s.startsWith("live: on") ? "on" : "off";
});

window.addEventListener("hashchange", route);
if (!window.location.hash) history.replaceState(null, "", "#/farm");
route();
startLive();
