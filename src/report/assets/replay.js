// The race replay of report.html: plain JS over the JSON in #replay-data (see
// src/report/replay.rs for its fields). Builds the track in #replay-svg, moves one marker per
// car, interpolating between frames; play/pause, scrub and speed; with #replay-scan set, the
// chosen lidar car's scan (replay_scan.js). No library, no network.
(function () {
  "use strict";
  var NS = "http://www.w3.org/2000/svg";
  var MARKER_SCALE = 1.6;         // markers drawn 1.6x the 0.40 x 0.25 m body
  var TRAIL_S = 2.0;              // seconds of trail behind each car
  var data = JSON.parse(document.getElementById("replay-data").textContent);
  var svg = document.getElementById("replay-svg");
  var play = document.getElementById("replay-play");
  var scrub = document.getElementById("replay-scrub");
  var clock = document.getElementById("replay-time");
  var speedSel = document.getElementById("replay-speed");
  var legend = document.getElementById("replay-cars");
  if (!data || !svg || data.frames < 1) { return; }

  function el(name, attrs, parent) {
    var e = document.createElementNS(NS, name);
    for (var k in attrs) { e.setAttribute(k, attrs[k]); }
    (parent || svg).appendChild(e);
    return e;
  }
  function ring(points) {
    return "M" + points.map(function (p) { return p[0] + "," + p[1]; }).join("L") + "Z";
  }

  // The world in metres, y up: the view box flips it.
  var pad = 1.5, b = data.bounds;
  var w = b[2] - b[0] + 2 * pad, h = b[3] - b[1] + 2 * pad;
  svg.setAttribute("viewBox", (b[0] - pad) + " " + (-b[3] - pad) + " " + w + " " + h);
  svg.setAttribute("height", Math.round(900 * h / w));
  var world = el("g", { transform: "scale(1,-1)" });
  el("path", { d: ring(data.left) + ring(data.right), fill: "#dedede", "fill-rule": "evenodd",
               stroke: "#5a5a5a", "stroke-width": 0.05 }, world);
  var sl = data.start_line;
  el("line", { x1: sl[0][0], y1: sl[0][1], x2: sl[1][0], y2: sl[1][1], stroke: "#000",
               "stroke-width": 0.15 }, world);
  data.obstacles.forEach(function (o) {
    el("circle", { cx: o[0], cy: o[1], r: o[2], fill: "#965f2d", "fill-opacity": 0.85 }, world);
  });

  // The chosen lidar car's scan (replay_scan.js, on the page of a race with lidar only).
  var scanLayer = typeof pitwallScanLayer === "function" ? pitwallScanLayer(data, world, el) : null;

  var trailFrames = Math.max(1, Math.round(TRAIL_S / data.dt));
  var cars = data.cars.map(function (c) {
    var trail = el("polyline", { fill: "none", stroke: c.colour, "stroke-width": 0.12,
                                 "stroke-opacity": 0.6 }, world);
    var g = el("g", { "class": "car-marker", "data-car": c.id }, world);
    var L = 0.40 * MARKER_SCALE, W = 0.25 * MARKER_SCALE;
    el("rect", { x: -L / 2, y: -W / 2, width: L, height: W, rx: W / 5, fill: c.colour,
                 stroke: "#000", "stroke-width": 0.04 }, g);
    el("path", { d: "M" + (L / 2) + ",0L" + (L / 6) + "," + (W / 2.6) + "L" + (L / 6) + "," +
                 (-W / 2.6) + "Z", fill: "#fff" }, g);
    var item = document.createElement("span");
    var sw = document.createElement("span");
    sw.className = "swatch";
    sw.style.background = c.colour;
    var name = document.createElement("b");
    name.textContent = c.id;
    var text = document.createElement("span");
    item.appendChild(sw);
    item.appendChild(name);
    item.appendChild(text);
    legend.appendChild(item);
    return { c: c, trail: trail, g: g, item: text };
  });

  var duration = (data.frames - 1) * data.dt;
  var t = 0, playing = false, last = null;

  function lerpAngle(a, b, f) {
    var d = b - a;
    while (d > Math.PI) { d -= 2 * Math.PI; }
    while (d < -Math.PI) { d += 2 * Math.PI; }
    return a + d * f;
  }
  function laps(c, time) {
    var n = 0;
    while (n < c.laps.length && c.laps[n] <= time) { n++; }
    return n;
  }
  var STATUS = { r: "running", f: "finished", x: "retired" };  // status letters, per frame

  function draw() {
    var pos = Math.min(Math.max(t / data.dt, 0), data.frames - 1);
    var k = Math.floor(pos), f = pos - k, k1 = Math.min(k + 1, data.frames - 1);
    cars.forEach(function (m) {
      var c = m.c;
      var x = c.x[k] + (c.x[k1] - c.x[k]) * f;
      var y = c.y[k] + (c.y[k1] - c.y[k]) * f;
      var phi = lerpAngle(c.phi[k], c.phi[k1], f);
      var v = c.v[k] + (c.v[k1] - c.v[k]) * f;
      m.g.setAttribute("transform", "translate(" + x.toFixed(3) + "," + y.toFixed(3) +
                       ") rotate(" + (phi * 180 / Math.PI).toFixed(2) + ")");
      m.g.setAttribute("data-x", x.toFixed(3));
      m.g.setAttribute("data-y", y.toFixed(3));
      var from = Math.max(0, k - trailFrames), pts = [];
      for (var j = from; j <= k; j++) { pts.push(c.x[j] + "," + c.y[j]); }
      pts.push(x.toFixed(2) + "," + y.toFixed(2));
      m.trail.setAttribute("points", pts.join(" "));
      var done = laps(c, t), st = c.status[k];
      m.item.textContent = (st === "r"
        ? " lap " + Math.min(done + 1, data.laps) + "/" + data.laps + ", " + v.toFixed(2) + " m/s"
        : " " + STATUS[st] + ", " + done + (done === 1 ? " lap" : " laps"));
    });
    if (scanLayer) { scanLayer.draw(t); }
    clock.textContent = t.toFixed(1) + " s";
    scrub.value = t;
  }

  function tick(now) {
    if (!playing) { last = null; return; }
    if (last !== null) { t += (now - last) / 1000 * parseFloat(speedSel.value); }
    last = now;
    if (t >= duration) { t = duration; setPlaying(false); }
    draw();
    if (playing) { requestAnimationFrame(tick); }
  }
  function setPlaying(on) {
    playing = on;
    play.textContent = on ? "Pause" : "Play";
    if (on) {
      if (t >= duration) { t = 0; }
      last = null;
      requestAnimationFrame(tick);
    }
  }
  play.addEventListener("click", function () { setPlaying(!playing); });
  scrub.addEventListener("input", function () { t = parseFloat(scrub.value) || 0; draw(); });
  if (scanLayer) { scanLayer.select.addEventListener("change", draw); }
  draw();
})();
