// Opens the live view of a running race (`pitwall race --view`) in headless Chromium and
// watches it as a person would:
//   node live.mjs URL OUTDIR [SCAN_CAR]
// - no console error, no page error, no request leaves the view's own origin;
// - the track is drawn (its surface, both edges), a car's drawn position moves, the
//   leaderboard fills with every car, the race time runs;
// - in a race with lidar, choosing a car in "lidar scan" (SCAN_CAR, or the first) draws its
//   scan, and a newer one: a car that has finished scans no more, so SCAN_CAR should be one
//   still racing by the time the page is up;
// - at the end the page says the race is over and keeps the final leaderboard;
// - screenshots of the page during the race and after it into OUTDIR.
// Chromium is Debian's (/usr/bin/chromium, or $PITWALL_CHROMIUM), driven by playwright-core.
// Prints one JSON summary line; exits 1 on the first failure.
import { chromium } from "playwright-core";
import { mkdirSync, mkdtempSync, rmSync } from "node:fs";
import { tmpdir } from "node:os";
import { join } from "node:path";

const [url, outdir, scanCar] = process.argv.slice(2);
if (!url || !outdir) {
  console.error("usage: node live.mjs URL OUTDIR [SCAN_CAR]");
  process.exit(2);
}
const TIMEOUT_MS = 30000;
// The whole race: a paced lap, on a machine shared with other work.
const RACE_MS = 150000;

function fail(msg) {
  throw new Error(msg);
}

mkdirSync(outdir, { recursive: true });
const origin = new URL(url).origin;
const profile = mkdtempSync(join(tmpdir(), "pitwall-chromium-"));
const browser = await chromium.launchPersistentContext(profile, {
  executablePath: process.env.PITWALL_CHROMIUM || "/usr/bin/chromium",
  headless: true,
  args: [
    "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
    "--disable-background-networking", "--disable-component-update", "--disable-sync",
  ],
  viewport: { width: 1400, height: 860 },
  timeout: 60000,
});
const summary = { errors: [], external: [], screenshots: [] };
try {
  const page = browser.pages()[0] || (await browser.newPage());
  page.setDefaultTimeout(TIMEOUT_MS);
  page.on("console", (m) => { if (m.type() === "error") summary.errors.push(m.text()); });
  page.on("pageerror", (e) => summary.errors.push(String(e)));
  page.on("request", (r) => {
    const u = r.url();
    if (!u.startsWith(origin) && !u.startsWith("data:") && !u.startsWith("about:")) summary.external.push(u);
  });
  await page.goto(url, { waitUntil: "load" });

  // The track, then the cars.
  await page.waitForSelector("#map path.surface");
  summary.edges = await page.locator("#map polygon.edge").count();
  if (summary.edges !== 2) fail(`${summary.edges} track edges drawn`);
  summary.obstacles = await page.locator("#map circle.obstacle").count();
  const car = page.locator("#map g.car").first();
  await car.waitFor();
  const before = await car.getAttribute("transform");
  await page.waitForFunction(
    (b) => document.querySelector("#map g.car").getAttribute("transform") !== b,
    before, { timeout: TIMEOUT_MS });
  const moved = await car.getAttribute("transform");
  summary.car = { id: await car.getAttribute("data-car"), before, moved };

  // The leaderboard: a row per car.
  const cars = await page.locator("#map g.car").count();
  await page.waitForFunction(
    (n) => document.querySelectorAll("#leaderboard tbody tr[data-car]").length >= n,
    cars, { timeout: TIMEOUT_MS });
  summary.cars = cars;

  // A race with lidar: choosing a car draws its scans (#scan-points counts the dots).
  if (await page.locator("#scan-pick").isVisible()) {
    const pick = page.locator("#scan-car");
    summary.scan = { options: await pick.locator("option").allTextContents() };
    summary.scan.off = Number(await page.locator("#scan-points").getAttribute("data-points"));
    if (summary.scan.off !== 0) fail(`scan points drawn while off: ${summary.scan.off}`);
    await pick.selectOption(scanCar ? { value: scanCar } : { index: 1 });
    summary.scan.car = await pick.inputValue();
    await page.waitForFunction(
      () => Number(document.querySelector("#scan-points").dataset.points) > 0,
      null, { timeout: TIMEOUT_MS });
    const first = await page.locator("#scan-points").getAttribute("data-tick");
    await page.waitForFunction(
      (t) => document.querySelector("#scan-points").dataset.tick !== t,
      first, { timeout: TIMEOUT_MS });
    summary.scan.points = Number(await page.locator("#scan-points").getAttribute("data-points"));
    summary.scan.ticks = [first, await page.locator("#scan-points").getAttribute("data-tick")];
    const shot = join(outdir, "live-scan.png");
    await page.screenshot({ path: shot });
    summary.screenshots.push(shot);
  }
  summary.time_racing = await page.locator("#race-time").textContent();
  const racing = join(outdir, "live-racing.png");
  await page.screenshot({ path: racing });
  summary.screenshots.push(racing);

  // The end.
  await page.waitForSelector('body[data-state="over"]', { timeout: RACE_MS });
  // The final standings follow the end by a moment.
  await page.waitForSelector("#leaderboard[data-final]", { timeout: TIMEOUT_MS });
  summary.banner = await page.locator("#banner").textContent();
  summary.rows = await page.locator("#leaderboard tbody tr[data-car]").count();
  summary.log = await page.locator("#incidents li").count();
  summary.time_over = await page.locator("#race-time").textContent();
  const over = join(outdir, "live-over.png");
  await page.screenshot({ path: over });
  summary.screenshots.push(over);

  if (!/over/i.test(summary.banner)) fail(`the banner says ${JSON.stringify(summary.banner)}`);
  if (summary.rows !== cars) fail(`${summary.rows} leaderboard rows for ${cars} cars`);
  if (summary.errors.length) fail(`console errors: ${summary.errors.join(" | ")}`);
  if (summary.external.length) fail(`requests outside the view: ${summary.external.join(" ")}`);
  console.log(JSON.stringify(summary));
} catch (e) {
  console.log(JSON.stringify(summary));
  console.error(`live browser test failed: ${e.message}`);
  process.exitCode = 1;
} finally {
  await browser.close();
  rmSync(profile, { recursive: true, force: true });
}
