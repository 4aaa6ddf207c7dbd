// A line-oriented driver of Debian's Chromium through playwright-core, for the Python tests
// (tests/web/): one JSON command per stdin line, one JSON answer per stdout line.  Never
// downloads a browser: CHROMIUM (default /usr/bin/chromium) is launched as is.
import { readFileSync } from "node:fs";
import { createRequire } from "node:module";
import { createInterface } from "node:readline";
import { chromium } from "playwright-core";

const require = createRequire(import.meta.url);
const AXE = readFileSync(require.resolve("axe-core/axe.min.js"), "utf8");
const browser = await chromium.launch({
  executablePath: process.env.CHROMIUM || "/usr/bin/chromium",
  args: ["--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking", "--no-first-run",
    "--disable-dev-shm-usage", "--enable-unsafe-swiftshader"],  // WebGL (the 3D view) on the CPU
  timeout: 120000,
});
const context = await browser.newContext({ viewport: { width: 1280, height: 800 } });
const page = await context.newPage();
page.setDefaultTimeout(120000);
const consoleLines = [];
page.on("console", (m) => consoleLines.push(`${m.type()}: ${m.text()}`));
page.on("pageerror", (e) => consoleLines.push(`pageerror: ${e.message}`));
const requests = [];
page.on("request", (r) => requests.push(r.url()));

let cdp = null;
const commands = {
  async goto({ url }) { await page.goto(url, { waitUntil: "load" }); return page.url(); },
  async viewport({ width, height }) { await page.setViewportSize({ width, height }); return true; },
  async fill({ selector, value }) { await page.fill(selector, value); return true; },
  async click({ selector }) { await page.click(selector); return true; },
  async press({ selector, key }) { await page.press(selector, key); return true; },
  async waitFor({ selector, timeout }) { await page.waitForSelector(selector, { timeout: timeout ?? 120000 }); return true; },
  async waitForFunction({ expr, timeout }) { await page.waitForFunction(new Function(`return (${expr});`), null, { timeout: timeout ?? 120000, polling: 100 }); return true; },
  async evaluate({ expr }) { return await page.evaluate(expr); },
  async screenshot({ path, fullPage }) { await page.screenshot({ path, fullPage: fullPage ?? true }); return path; },
  async axe() {
    await page.evaluate(AXE);  // CDP evaluation: the page's CSP (no inline scripts) stays in force for the app
    return await page.evaluate(async () => {
      const r = await window.axe.run(document, { resultTypes: ["violations"] });
      return r.violations.map((v) => ({ id: v.id, impact: v.impact, help: v.help, nodes: v.nodes.slice(0, 5).map((n) => n.target.join(" ")) }));
    });
  },
  async cdpMetrics() {  // the renderer's own counters (ScriptDuration, TaskDuration: seconds)
    if (!cdp) {
      cdp = await context.newCDPSession(page);
      await cdp.send("Performance.enable");
    }
    const { metrics } = await cdp.send("Performance.getMetrics");
    return Object.fromEntries(metrics.map((m) => [m.name, m.value]));
  },
  async console() { return consoleLines.splice(0); },
  async requests() { return requests.splice(0); },
  async close() { await browser.close(); return true; },
};

const rl = createInterface({ input: process.stdin });
for await (const line of rl) {
  if (!line.trim()) continue;
  const cmd = JSON.parse(line);
  let out;
  try {
    out = { ok: true, value: await commands[cmd.op](cmd) };
  } catch (e) {
    out = { ok: false, error: String(e && e.stack || e) };
  }
  process.stdout.write(JSON.stringify(out) + "\n");
  if (cmd.op === "close") break;
}
process.exit(0);
