// Loads the corridor dashboard in headless Chromium, waits until live tracks
// are drawn and occupancy is shown, saves a screenshot, and prints what it
// saw as JSON (tests/users.rs asserts on it).
//
//   node tests/browser/dashboard.mjs http://127.0.0.1:8080/ out.png
import { chromium } from "playwright-core";

const [url, screenshot] = process.argv.slice(2);
if (!url || !screenshot) {
  console.error("usage: node dashboard.mjs URL SCREENSHOT.png");
  process.exit(2);
}
const executablePath = process.env.CORRIDOR_CHROMIUM || "/usr/bin/chromium";
const browser = await chromium.launch({
  executablePath,
  headless: true,
  args: [
    "--no-sandbox", "--headless", "--disable-gpu", "--disable-quic", "--no-first-run",
    "--disable-background-networking", "--disable-component-update", "--disable-sync",
  ],
});
const errors = [];
try {
  const page = await browser.newPage({ viewport: { width: 1440, height: 860 } });
  page.on("pageerror", (e) => errors.push(String(e)));
  page.on("console", (m) => { if (m.type() === "error") errors.push(m.text()); });
  await page.goto(url, { waitUntil: "load" });
  // Live tracks arrive over server-sent events.
  await page.waitForSelector("#layer-tracks g.track", { timeout: 20000 });
  // Occupancy: the table has rows and the chart has at least one series.
  await page.waitForSelector("#occupancy-now tbody tr[data-zone]", { timeout: 10000 });
  await page.waitForSelector("#occupancy-chart path.series", { state: "attached", timeout: 20000 });
  await page.waitForFunction(() => document.querySelector("#link")?.dataset.state === "live", null, { timeout: 10000 });
  // Two snapshots apart, the same tracks should have moved along.
  const first = await page.$$eval("#layer-tracks g.track", (gs) => gs.map((g) => g.dataset.id));
  const cycle0 = Number(await page.textContent("#cycle"));
  await page.waitForFunction((c) => Number(document.querySelector("#cycle").textContent) > c + 2, cycle0, { timeout: 5000 });
  const seen = await page.evaluate(() => ({
    tracks: document.querySelectorAll("#layer-tracks g.track").length,
    track_classes: [...new Set([...document.querySelectorAll("#layer-tracks g.track")].map((g) => g.dataset.class))],
    trails: document.querySelectorAll("#layer-tracks polyline.trail").length,
    walls: document.querySelectorAll("#layer-walls line.wall").length,
    zones: document.querySelectorAll("#layer-zones polygon.zone").length,
    nodes_drawn: document.querySelectorAll("#layer-nodes g.node").length,
    coverage: document.querySelectorAll("#layer-coverage circle.coverage").length,
    node_rows: [...document.querySelectorAll("#nodes tbody tr")].map((tr) => [...tr.children].map((td) => td.textContent)),
    occupancy_rows: [...document.querySelectorAll("#occupancy-now tbody tr")].map((tr) => [...tr.children].map((td) => td.textContent)),
    chart_series: [...document.querySelectorAll("#occupancy-chart path.series")].map((p) => Number(p.dataset.points)),
    header_objects: Number(document.querySelector("#count").textContent),
    link: document.querySelector("#link").dataset.state,
    cycle: Number(document.querySelector("#cycle").textContent),
  }));
  const later = await page.$$eval("#layer-tracks g.track", (gs) => gs.map((g) => g.dataset.id));
  seen.ids_kept = first.filter((id) => later.includes(id)).length;
  seen.cycle_advanced = seen.cycle - cycle0;
  await page.screenshot({ path: screenshot, fullPage: false });
  seen.errors = errors;
  console.log(JSON.stringify(seen));
} finally {
  await browser.close();
}
