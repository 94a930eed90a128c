// Opens a pitwall report.html in headless Chromium and checks it as a person would:
//   node report.mjs REPORT.html OUTDIR
// - no console error, no page error, no request leaves file:// (the page is self-contained);
// - every figure kind is on the page and every <svg> in it rendered with a non-zero size;
// - a screenshot of each figure kind (and of the leaderboard and Table III) into OUTDIR;
// - the replay: Play moves a car marker, Pause stops it, the scrubber sets the time;
// - every number the leaderboard, the lap table, the incidents and Table III show is the one
//   in the run folder's results.json (beside REPORT), to the printed precision.
// Chromium is Debian's (/usr/bin/chromium, or $PITWALL_CHROMIUM), driven by playwright-core,
// which downloads no browser. Prints one JSON summary line; exits 1 on the first failure.
import { chromium } from "playwright-core";
import { mkdirSync, mkdtempSync, readFileSync, rmSync } from "node:fs";
import { tmpdir } from "node:os";
import { dirname, join, resolve } from "node:path";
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

// `shown`, printed to `decimals`, is `want`.
function near(shown, want, decimals, what) {
  const v = parseFloat(shown);
  if (!(Math.abs(v - want) <= 0.5 * 10 ** -decimals + 1e-9)) fail(`${what}: the page shows ${shown}, results.json ${want}`);
}

function same(shown, want, what) {
  if (String(shown) !== String(want)) fail(`${what}: the page shows ${JSON.stringify(shown)}, results.json ${JSON.stringify(want)}`);
}

// The tables as the browser renders them: header texts, and per body row each cell's text,
// whether it has a bold part, and its title.
function readTables(ids) {
  const out = {};
  for (const id of ids) {
    const t = document.getElementById(id);
    if (!t) continue;
    const head = [...t.querySelectorAll("thead th")].map((th) => th.textContent.trim());
    const rows = [...t.querySelectorAll("tbody tr")].map((tr) => {
      const row = {};
      [...tr.children].forEach((td, i) => {
        row[head[i]] = {
          text: td.innerText.replace(/\s+/g, " ").trim(),
          bold: !!td.querySelector("b"),
          title: td.getAttribute("title") || "",
        };
      });
      return row;
    });
    out[id] = rows;
  }
  return out;
}

// Every number of the four tables against results.json; returns how many were compared.
function checkNumbers(tables, res) {
  let compared = 0;
  const cell = (rows, r, name) => {
    const c = rows[r] && rows[r][name];
    if (!c) fail(`no cell ${name} in row ${r + 1}`);
    compared++;
    return c;
  };
  const board = res.leaderboard, incidents = res.incidents;
  const lb = tables["leaderboard-table"] || fail("no leaderboard table");
  same(lb.length, board.length, "leaderboard rows");
  board.forEach((s, r) => {
    same(cell(lb, r, "Pos").text, s.position, `row ${r + 1} position`);
    same(s.position, r + 1, "positions in order");
    same(cell(lb, r, "Car").text, s.car, `position ${s.position}`);
    same(cell(lb, r, "Laps").text, s.laps, `${s.car} laps`);
    const [t, pen] = cell(lb, r, "Time (s)").text.split(" + ");
    near(t, s.total_time_s, 3, `${s.car} time`);
    same(pen === undefined ? 0 : parseFloat(pen), s.penalty_s, `${s.car} penalty`);
    const best = cell(lb, r, "Best lap (s)").text;
    if (s.best_lap_s === null) same(best, "—", `${s.car} best lap`);
    else near(best, s.best_lap_s, 3, `${s.car} best lap`);
    const gap = cell(lb, r, "Gap").text;
    if (r === 0) same(gap, "—", "the leader's gap");
    else if (s.gap_s !== null) near(gap.replace(/[+ s]/g, ""), s.gap_s, 3, `${s.car} gap`);
    else if (s.laps_down !== null) same(gap, s.laps_down === 0 ? "same lap" : `+${s.laps_down} lap${s.laps_down === 1 ? "" : "s"}`, `${s.car} gap`);
    same(cell(lb, r, "Incidents").text, s.incidents, `${s.car} incidents`);
    const solve = cell(lb, r, "Solve mean / p99 / max (ms)").text.split(" / ");
    ["mean", "p99", "max"].forEach((k, i) => near(solve[i], s.solve_ms[k], 3, `${s.car} solve ${k}`));
  });

  const starting = res.cars.map((c) => c.car);
  const standing = (car) => board.find((s) => s.car === car);
  const laps = tables["laps-table"] || fail("no laps table");
  same(laps.length, starting.length, "lap table rows");
  starting.forEach((car, r) => {
    same(cell(laps, r, "Car").text, car, `lap table row ${r + 1}`);
    const s = standing(car);
    s.lap_times_s.forEach((t, k) => {
      const c = cell(laps, r, `Lap ${k + 1} (s)`);
      near(c.text, t, 3, `${car} lap ${k + 1}`);
      same(c.bold, t === s.best_lap_s, `${car} lap ${k + 1} in bold`);
      const sectors = c.title.match(/-?[0-9.]+/g) || [];
      same(sectors.length, 3, `${car} lap ${k + 1} sectors`);
      sectors.forEach((q, j) => near(q, s.sector_times_s[k][j], 3, `${car} lap ${k + 1} sector ${j + 1}`));
    });
  });

  const inc = tables["incidents-table"] || fail("no incidents table");
  same(inc.length, incidents.length, "incident rows");
  incidents.forEach((i, r) => {
    same(cell(inc, r, "#").text, r + 1, "incident numbers");
    const kind = cell(inc, r, "Kind").text;
    if (!kind.startsWith(i.kind.replace("_", "–"))) fail(`incident ${r + 1}: ${kind} is not ${i.kind}`);
    const f = i.fault;
    const p = f ? f.penalty_s : 0;
    if (kind.includes(`(+${p} s)`) !== p > 0) fail(`incident ${r + 1}: ${kind}, penalty ${p}`);
    if (f && f.at_fault && !kind.includes(`at fault ${f.at_fault}`)) fail(`incident ${r + 1}: ${kind}, at fault ${f.at_fault}`);
    const cars = i.cars.concat(i.obstacle === null ? [] : [`obstacle ${i.obstacle}`]);
    same(cell(inc, r, "Cars").text, cars.join(" × "), `incident ${r + 1} cars`);
    near(cell(inc, r, "Start (s)").text, i.t_start_s, 3, `incident ${r + 1} start`);
    const where = cell(inc, r, "Where").text.match(/-?[0-9.]+/g);
    near(where[0], i.x, 2, `incident ${r + 1} x`);
    near(where[1], i.y, 2, `incident ${r + 1} y`);
    near(where[2], i.s_m, 1, `incident ${r + 1} s`);
    near(cell(inc, r, "Depth (m)").text, i.max_penetration_m, 3, `incident ${r + 1} depth`);
  });

  // Table III: mean and max are every solve time the race took; one step a tick while running.
  const solve = tables["solve-table"] || fail("no Table III");
  starting.forEach((car, r) => {
    const s = standing(car);
    same(cell(solve, r, "Car").text, car, `Table III row ${r + 1}`);
    near(cell(solve, r, "Average (ms)").text, s.solve_ms.mean, 3, `${car} average solve`);
    near(cell(solve, r, "Max (ms)").text, s.solve_ms.max, 3, `${car} max solve`);
    const steps = parseInt(cell(solve, r, "Steps").text, 10);
    if (!(Math.abs(steps - s.total_time_s / res.ts) <= 1)) fail(`${car}: ${steps} steps in ${s.total_time_s} s`);
  });
  return compared;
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

  const results = JSON.parse(readFileSync(join(dirname(resolve(report)), "results.json"), "utf8"));
  const tables = await page.evaluate(readTables, ["leaderboard-table", "laps-table", "incidents-table", "solve-table"]);
  summary.compared = checkNumbers(tables, results);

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
