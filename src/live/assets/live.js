// pitwall live view: reads the server-sent events of /stream (one JSON message each, tagged by
// "type": info, tick, standings, event, over) and draws the race, and a lidar car's scans
// when one is chosen. Plain JS, no libraries.
"use strict";

const NS = "http://www.w3.org/2000/svg";
const COLOURS = ["#e6194b", "#3cb44b", "#4363d8", "#f58231", "#911eb4", "#42d4f4", "#f032e6",
  "#bfef45", "#469990", "#9a6324", "#800000", "#808000", "#000075", "#fabed4"];
const $ = (id) => document.getElementById(id);
// A 0.40 m car is a few pixels on a 30 m track: drawn larger, as the page says.
const CAR_SCALE = 2.5;

const view = { info: null, colour: {}, cars: {}, plans: {}, scans: {}, over: null, laps: 0,
  lastT: 0, lastTick: 0 };
// A scan older than this (s of race time) is not drawn: its car stopped scanning.
const SCAN_STALE_S = 1.0;
let stream = null;

function svg(name, attrs, parent) {
  const e = document.createElementNS(NS, name);
  for (const [k, v] of Object.entries(attrs || {})) e.setAttribute(k, v);
  if (parent) parent.appendChild(e);
  return e;
}

// Race coordinates have y up; the screen's y goes down.
function pts(points) {
  return points.map((p) => `${p[0]},${-p[1]}`).join(" ");
}

function ring(points) {
  return "M" + points.map((p) => `${p[0]},${-p[1]}`).join("L") + "Z";
}

function clock(t) {
  if (!(t >= 0)) return "0:00.0";
  const m = Math.floor(t / 60);
  const s = t - 60 * m;
  return `${m}:${s < 10 ? "0" : ""}${s.toFixed(1)}`;
}

function setState(state, text) {
  document.body.dataset.state = state;
  $("status").textContent = text || state;
}

function onInfo(m) {
  view.info = m;
  view.cars = {};
  view.plans = {};
  view.scans = {};
  view.colour = {};
  m.cars.forEach((c, i) => { view.colour[c.id] = COLOURS[i % COLOURS.length]; });
  $("race-name").textContent =
    `${m.race} · ${m.track.name} · ${m.laps} laps · ${m.cars.length} cars · ${m.clock}`;
  $("lap").textContent = `lap 0/${m.laps}`;
  const map = $("map");
  map.replaceChildren();
  const [x0, y0, x1, y1] = m.track.bounds;
  const pad = 1.0;
  map.setAttribute("viewBox", `${x0 - pad} ${-y1 - pad} ${x1 - x0 + 2 * pad} ${y1 - y0 + 2 * pad}`);
  const t = m.track;
  svg("path", { class: "surface", d: ring(t.left) + ring(t.right) }, map);
  svg("polygon", { class: "edge", points: pts(t.left) }, map);
  svg("polygon", { class: "edge", points: pts(t.right) }, map);
  svg("polygon", { class: "centre", points: pts(t.centre) }, map);
  svg("polyline", { class: "start", points: pts(t.start) }, map);
  for (const o of m.obstacles) {
    svg("circle", { class: "obstacle-clearance", cx: o.x, cy: -o.y, r: o.radius + 0.5 }, map);
    svg("circle", { class: "obstacle", cx: o.x, cy: -o.y, r: o.radius }, map);
  }
  svg("g", { id: "incident-marks" }, map);
  svg("g", { id: "plans" }, map);
  const scan = svg("g", { id: "scan" }, map);
  svg("path", { class: "scan-rays", id: "scan-rays" }, scan);
  svg("path", { class: "scan-points", id: "scan-points", "data-points": 0 }, scan);
  const pick = $("scan-car");
  pick.replaceChildren(new Option("off", ""));
  for (const c of m.cars.filter((c) => c.lidar)) pick.add(new Option(c.id, c.id));
  $("scan-pick").hidden = pick.options.length < 2;
  svg("g", { id: "cars" }, map);
  svg("g", { id: "labels" }, map);
  $("incidents").replaceChildren(emptyItem());
  setState("racing", "live");
}

function emptyItem() {
  const li = document.createElement("li");
  li.className = "empty";
  li.textContent = "nothing yet";
  return li;
}

function carShape(id) {
  const [len, wid] = view.info.body.map((v) => v * CAR_SCALE);
  const colour = view.colour[id] || "#888";
  const g = svg("g", { class: "car", "data-car": id }, $("cars"));
  svg("rect", { x: -len / 2, y: -wid / 2, width: len, height: wid, rx: 0.03, fill: colour }, g);
  svg("rect", { class: "nose", x: len / 2 - 0.2, y: -wid / 4, width: 0.12, height: wid / 2 }, g);
  const label = svg("text", { class: "label", fill: colour }, $("labels"));
  label.textContent = id;
  const plan = svg("polyline", { class: "plan", stroke: colour }, $("plans"));
  return (view.cars[id] = { g, label, plan });
}

// The chosen car's newest scan, where it was taken: a dot where a beam met something (ranges
// in cm; `max` or more met nothing) and a faint ray to it. #scan-points counts its dots.
function drawScan() {
  const points = $("scan-points");
  if (!points) return;
  const s = view.scans[$("scan-car").value];
  const fresh = s && s.pose && (view.lastTick - s.tick) * view.info.ts <= SCAN_STALE_S;
  const dots = [], rays = [];
  if (fresh) {
    const [x, y, phi] = s.pose;
    const ox = x + s.mount * Math.cos(phi), oy = y + s.mount * Math.sin(phi);
    const o = `${ox.toFixed(2)},${(-oy).toFixed(2)}`;
    s.r.forEach((cm, b) => {
      if (cm >= s.max) return;
      const a = phi + s.a0 + b * s.da, d = cm / 100;
      const p = `${(ox + d * Math.cos(a)).toFixed(2)},${(-(oy + d * Math.sin(a))).toFixed(2)}`;
      dots.push(`M${p}h0`);
      rays.push(`M${o}L${p}`);
    });
  }
  points.setAttribute("d", dots.join(""));
  $("scan-rays").setAttribute("d", rays.join(""));
  points.dataset.points = dots.length;
  points.dataset.tick = fresh ? s.tick : "";
}

function onTick(m) {
  if (!view.info) return;
  view.lastT = m.t;
  view.lastTick = m.tick;
  Object.assign(view.scans, m.scans || {});
  drawScan();
  $("race-time").textContent = clock(m.t);
  let lead = 0;
  for (const c of m.cars) {
    const car = view.cars[c.id] || carShape(c.id);
    const deg = (-c.phi * 180) / Math.PI;
    car.g.setAttribute("transform", `translate(${c.x},${-c.y}) rotate(${deg.toFixed(1)})`);
    car.g.classList.toggle("out", c.status !== "running");
    car.label.setAttribute("x", c.x + 0.6);
    car.label.setAttribute("y", -c.y - 0.6);
    const plan = m.plans[c.id];
    car.plan.setAttribute("points", plan ? pts(plan) : "");
    lead = Math.max(lead, c.laps);
  }
  $("lap").textContent = `lap ${Math.min(lead + 1, view.info.laps)}/${view.info.laps}`;
}

function cell(tr, text, cls) {
  const td = document.createElement("td");
  if (cls) td.className = cls;
  td.textContent = text;
  tr.appendChild(td);
  return td;
}

function gap(s, leader) {
  if (s.position === 1) return s.status === "finished" ? `${s.total_time_s.toFixed(2)} s` : "—";
  if (s.gap_s != null) return `+${s.gap_s.toFixed(2)} s`;
  if (s.laps_down) return `+${s.laps_down} lap${s.laps_down > 1 ? "s" : ""}`;
  if (leader && s.status === "running") return `−${(leader.progress_m - s.progress_m).toFixed(1)} m`;
  return "";
}

function onStandings(m) {
  const rows = (m.data && m.data.leaderboard) || [];
  const table = $("leaderboard");
  table.toggleAttribute("data-final", Boolean(m.data && m.data.over));
  const body = table.tBodies[0];
  body.replaceChildren();
  const leader = rows.find((s) => s.position === 1);
  for (const s of rows) {
    const tr = document.createElement("tr");
    tr.dataset.car = s.car;
    if (s.status === "retired") tr.className = "retired";
    cell(tr, s.position, "num");
    const who = cell(tr, "");
    const sw = document.createElement("span");
    sw.className = "swatch";
    sw.style.background = view.colour[s.car] || "#888";
    const prof = document.createElement("span");
    prof.className = "profile";
    prof.textContent = s.profile;
    who.append(sw, s.car, prof);
    cell(tr, s.status === "retired" && s.reason ? `retired (${s.reason})` : s.status);
    cell(tr, s.laps, "num");
    cell(tr, s.best_lap_s != null ? s.best_lap_s.toFixed(2) : "—", "num");
    cell(tr, gap(s, leader), "num");
    cell(tr, s.incidents, "num");
    body.appendChild(tr);
  }
}

const WORDS = {
  lap_completed: (d) => [`${d.car} lap ${d.lap}: ${d.lap_time_s.toFixed(2)} s`, "lap"],
  incident_started: (d) => [`${d.kind.replace("_", "–")}: ${d.cars.join(", ")}`, "incident"],
  incident_ended: null,
  retired: (d) => [`${d.car} retired (${d.reason})`, "incident"],
  finished: (d) => [`${d.car} finished P${d.position} in ${d.total_time_s.toFixed(2)} s`, "finish"],
  overtake: (d) => [`${d.car} passes ${d.passed} on lap ${d.lap}`, "lap"],
  race_over: (d) => [`race over (${(d.reason || "").replaceAll("_", " ")})`, "over"],
};

function onEvent(m) {
  const words = WORDS[m.kind];
  if (words === null) return;
  const [text, cls] = words ? words(m.data) : [m.kind, "lap"];
  const list = $("incidents");
  const empty = list.querySelector(".empty");
  if (empty) empty.remove();
  const li = document.createElement("li");
  li.className = cls;
  li.dataset.kind = m.kind;
  const t = document.createElement("span");
  t.className = "t";
  t.textContent = clock(m.t);
  const what = document.createElement("span");
  what.className = "what";
  what.textContent = text;
  li.append(t, what);
  list.prepend(li);
  while (list.children.length > 300) list.lastChild.remove();
  if (m.kind === "incident_started" && view.info) {
    svg("circle", { class: "incident", cx: m.data.x, cy: -m.data.y, r: 0.35 }, $("incident-marks"));
  }
}

const REASONS = {
  no_car_running: "every car finished or retired",
  grace_expired: "the finish grace ran out",
  time_limit: "the time limit was reached",
  aborted: "the race was stopped",
  server_gone: "the server went away",
};

function onOver(m) {
  view.over = m;
  setState("over", "over");
  const why = REASONS[m.reason] || m.reason;
  $("banner").textContent = `Race over at ${clock(m.t ?? view.lastT)}: ${why}. Final leaderboard.`;
}

const HANDLERS = { info: onInfo, tick: onTick, standings: onStandings, event: onEvent, over: onOver };

function connect() {
  stream = new EventSource("stream");
  stream.onmessage = (e) => {
    const m = JSON.parse(e.data);
    const h = HANDLERS[m.type];
    if (h) h(m);
  };
  stream.onerror = () => {
    // After the end the view stops (the final standings come just after the end): no
    // reconnecting to it then.
    if (view.over) stream.close();
    else setState(view.info ? "racing" : "waiting", "reconnecting");
  };
}

$("scan-car").addEventListener("change", drawScan);
connect();
