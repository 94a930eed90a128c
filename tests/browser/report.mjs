// Opens a pitwall report.html in headless Chromium and checks it as a person would:
//   node report.mjs REPORT.html OUTDIR
// - no console error, no page error, no request leaves file:// (the page is self-contained);
// - every figure kind is on the page and every <svg> in it rendered with a non-zero size;
// - a screenshot of each figure kind (and of the leaderboard and Table III) into OUTDIR;
// - the replay: Play moves a car marker, Pause stops it, the scrubber sets the time.
// Chromium is Debian's (/usr/bin/chromium, or $PITWALL_CHROMIUM), driven by playwright-core,
// which downloads no browser. Prints one JSON summary line; exits 1 on the first failure.
import { chromium } from "playwright-core";
import { mkdirSync, mkdtempSync, rmSync } from "node:fs";
import { tmpdir } from "node:os";
import { join, resolve } from "node:path";
import { pathToFileURL } from "node:url";

const [report, outdir] = process.argv.slice(2);
if (!report || !outdir) {
  console.error("usage: node report.mjs REPORT.html OUTDIR");
  process.exit(2);
}
const KINDS = ["replay", "trajectory", "inputs", "solve-histogram", "laps", "gaps", "incident-map"];
const TIMEOUT_MS = 15000;

function fail(msg) {
  throw new Error(msg);
}

mkdirSync(outdir, { recursive: true });
const profile = mkdtempSync(join(tmpdir(), "pitwall-chromium-"));
// A fresh profile (--user-data-dir) for every run, as playwright-core takes it.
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
const summary = { figures: {}, screenshots: [], errors: [], external: [] };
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

  for (const kind of KINDS) {
    const figs = page.locator(`figure[data-kind="${kind}"]`);
    const n = await figs.count();
    if (n === 0) fail(`no figure of kind ${kind}`);
    summary.figures[kind] = n;
    const sizes = await figs.evaluateAll((els) => els.map((f) => {
      const svg = f.querySelector("svg");
      if (!svg) return null;
      const r = svg.getBoundingClientRect();
      return { w: r.width, h: r.height, children: svg.querySelectorAll("*").length };
    }));
    sizes.forEach((s, i) => {
      if (!s) fail(`${kind} #${i}: no <svg>`);
      if (!(s.w > 0 && s.h > 0)) fail(`${kind} #${i}: <svg> of size ${s.w}x${s.h}`);
      if (s.children < 2) fail(`${kind} #${i}: <svg> with ${s.children} elements drawn`);
    });
    // Every car's figure of the per-car kinds, the first of the others.
    const shots = ["trajectory", "inputs", "solve-histogram"].includes(kind) ? n : Math.min(n, 3);
    for (let i = 0; i < shots; i++) {
      const fig = figs.nth(i);
      const car = await fig.getAttribute("data-car");
      const file = join(outdir, `${kind}${car ? "-" + car : n > 1 ? "-" + (i + 1) : ""}.png`);
      await fig.scrollIntoViewIfNeeded();
      await fig.screenshot({ path: file });
      summary.screenshots.push(file);
    }
  }
  for (const id of ["leaderboard-table", "solve-table"]) {
    const file = join(outdir, `${id}.png`);
    await page.locator(`#${id}`).screenshot({ path: file });
    summary.screenshots.push(file);
  }

  // The replay: markers move on Play, stop on Pause, follow the scrubber.
  const marker = page.locator("#replay-svg g.car-marker").first();
  const pose = () => marker.getAttribute("transform");
  const before = await pose();
  if (!before) fail("the replay's car marker has no position");
  await page.locator("#replay-speed").selectOption("4");
  await page.locator("#replay-play").click();
  await page.waitForFunction(
    (b) => document.querySelector("#replay-svg g.car-marker").getAttribute("transform") !== b,
    before, { timeout: TIMEOUT_MS });
  const moved = await pose();
  if ((await page.locator("#replay-play").textContent()) !== "Pause") fail("Play did not become Pause");
  await page.locator("#replay-play").click();
  const frames = () => page.evaluate(() => new Promise((r) => {
    let n = 0;
    const f = () => (++n >= 5 ? r() : requestAnimationFrame(f));
    requestAnimationFrame(f);
  }));
  await frames();
  const paused = await pose();
  await frames();
  if ((await pose()) !== paused) fail("the replay went on after Pause");
  await page.locator("#replay-scrub").evaluate((el) => {
    el.value = String(parseFloat(el.max) / 2);
    el.dispatchEvent(new Event("input", { bubbles: true }));
  });
  const scrubbed = await pose();
  if (scrubbed === paused) fail("the scrubber did not move the car");
  const file = join(outdir, "replay-scrubbed.png");
  await page.locator('figure[data-kind="replay"]').screenshot({ path: file });
  summary.screenshots.push(file);
  summary.replay = { before, moved, paused, scrubbed, time: await page.locator("#replay-time").textContent() };

  if (summary.errors.length) fail(`console errors: ${summary.errors.join(" | ")}`);
  if (summary.external.length) fail(`requests outside the file: ${summary.external.join(" ")}`);
  console.log(JSON.stringify(summary));
} catch (e) {
  console.log(JSON.stringify(summary));
  console.error(`report browser test failed: ${e.message}`);
  process.exitCode = 1;
} finally {
  await browser.close();
  rmSync(profile, { recursive: true, force: true });
}
