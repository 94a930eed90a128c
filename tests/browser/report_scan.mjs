// Opens the report.html of a race with lidar in headless Chromium and checks the replay's
// scan layer as a person would use it:
//   node report_scan.mjs REPORT.html OUTDIR
// - no console error, no page error, no request leaves file://;
// - the "scan" select is there, off at first, and nothing is drawn;
// - choosing a car draws its scan (the dots of #replay-scan-points, counted in data-points)
//   at the replayed time; scrubbing to another time draws another scan (data-tick);
// - choosing "off" again clears it; a screenshot of the replay with a scan into OUTDIR.
// Chromium is Debian's (/usr/bin/chromium, or $PITWALL_CHROMIUM), driven by playwright-core.
// Prints one JSON summary line; exits 1 on the first failure.
import { chromium } from "playwright-core";
import { mkdirSync, mkdtempSync, rmSync } from "node:fs";
import { tmpdir } from "node:os";
import { join, resolve } from "node:path";
import { pathToFileURL } from "node:url";

const [report, outdir] = process.argv.slice(2);
if (!report || !outdir) {
  console.error("usage: node report_scan.mjs REPORT.html OUTDIR");
  process.exit(2);
}
const TIMEOUT_MS = 15000;

function fail(msg) {
  throw new Error(msg);
}

mkdirSync(outdir, { recursive: true });
const profile = mkdtempSync(join(tmpdir(), "pitwall-chromium-"));
const browser = await chromium.launchPersistentContext(profile, {
  executablePath: process.env.PITWALL_CHROMIUM || "/usr/bin/chromium",
  headless: true,
  args: [
    "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
    "--disable-background-networking", "--disable-component-update", "--disable-sync",
  ],
  viewport: { width: 1400, height: 1000 },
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
    if (!u.startsWith("file:") && !u.startsWith("data:") && !u.startsWith("about:")) summary.external.push(u);
  });
  await page.goto(pathToFileURL(resolve(report)).href, { waitUntil: "load" });

  const select = page.locator("#replay-scan");
  if ((await select.count()) !== 1) fail("no scan select on the page of a race with lidar");
  summary.options = await select.locator("option").allTextContents();
  const points = page.locator("#replay-scan-points");
  const drawn = async () => ({
    points: Number(await points.getAttribute("data-points")),
    tick: await points.getAttribute("data-tick"),
    d: ((await points.getAttribute("d")) || "").length,
  });
  summary.off = await drawn();
  if (summary.off.points !== 0 || summary.off.d !== 0) fail(`a scan is drawn while off: ${JSON.stringify(summary.off)}`);

  const scrub = (f) => page.locator("#replay-scrub").evaluate((el, f) => {
    el.value = String(parseFloat(el.max) * f);
    el.dispatchEvent(new Event("input", { bubbles: true }));
  }, f);
  await scrub(0.25);
  await select.selectOption({ index: 1 });
  summary.on = await drawn();
  if (!(summary.on.points > 0)) fail(`no scan points drawn with the scan on: ${JSON.stringify(summary.on)}`);
  await scrub(0.5);
  summary.later = await drawn();
  if (!(summary.later.points > 0)) fail(`no scan points later: ${JSON.stringify(summary.later)}`);
  if (summary.later.tick === summary.on.tick) fail(`the scan did not follow the time: tick ${summary.on.tick}`);
  const file = join(outdir, "replay-scan.png");
  await page.locator('figure[data-kind="replay"]').screenshot({ path: file });
  summary.screenshots.push(file);

  await select.selectOption({ index: 0 });
  summary.offAgain = await drawn();
  if (summary.offAgain.points !== 0) fail(`the scan stays after "off": ${JSON.stringify(summary.offAgain)}`);

  if (summary.errors.length) fail(`console errors: ${summary.errors.join(" | ")}`);
  if (summary.external.length) fail(`requests outside the file: ${summary.external.join(" ")}`);
  console.log(JSON.stringify(summary));
} catch (e) {
  console.log(JSON.stringify(summary));
  console.error(`report scan browser test failed: ${e.message}`);
  process.exitCode = 1;
} finally {
  await browser.close();
  rmSync(profile, { recursive: true, force: true });
}
