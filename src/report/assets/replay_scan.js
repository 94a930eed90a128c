// The replay's lidar layer, on the page of a race with lidar only (see
// src/report/replay_scans.rs for data.scans): the scan of the car chosen in #replay-scan at
// the replayed time, drawn where it was taken, a red dot where a beam met something and a
// faint ray to it. #replay-scan-points counts its dots in data-points (and the scan's tick in
// data-tick), for the browser test and anyone scripting the page.
function pitwallScanLayer(data, world, el) {
  "use strict";
  var scans = data.scans || [];
  var select = document.getElementById("replay-scan");
  if (!scans.length || !select) { return null; }
  var ts = data.dt / data.step;
  var rays = el("path", { id: "replay-scan-rays", fill: "none", stroke: "#d62728",
                          "stroke-width": 0.015, "stroke-opacity": 0.3 }, world);
  var dots = el("path", { id: "replay-scan-points", fill: "none", stroke: "#d62728",
                          "stroke-width": 0.12, "stroke-linecap": "round",
                          "data-points": 0 }, world);
  var decoded = { key: null, r: null };

  // Scan j of s: its ranges (cm), from little-endian u16 in base64; the last one kept.
  function ranges(s, j) {
    var key = s.car + ":" + j;
    if (decoded.key !== key) {
      var bin = atob(s.r[j]), r = new Array(bin.length >> 1);
      for (var b = 0; b < r.length; b++) {
        r[b] = bin.charCodeAt(2 * b) | (bin.charCodeAt(2 * b + 1) << 8);
      }
      decoded = { key: key, r: r };
    }
    return decoded.r;
  }

  function draw(t) {
    var s = select.value === "" ? null : scans[+select.value];
    // The newest scan kept at or before the tick of time t.
    var j = s ? Math.floor(Math.floor(t / ts + 1e-6) / s.step) : -1;
    var d = [], l = [];
    if (s && j >= 0 && j < s.r.length && s.r[j]) {
      var r = ranges(s, j), phi = s.phi[j];
      var ox = s.x[j] + s.mount * Math.cos(phi), oy = s.y[j] + s.mount * Math.sin(phi);
      var o = ox.toFixed(2) + "," + oy.toFixed(2);
      for (var b = 0; b < r.length; b++) {
        if (r[b] >= s.max_cm) { continue; }   // met nothing within the range
        var a = phi + s.a0 + b * s.da, m = r[b] / 100;
        var p = (ox + m * Math.cos(a)).toFixed(2) + "," + (oy + m * Math.sin(a)).toFixed(2);
        d.push("M" + p + "h0");
        l.push("M" + o + "L" + p);
      }
    }
    dots.setAttribute("d", d.join(""));
    rays.setAttribute("d", l.join(""));
    dots.setAttribute("data-points", d.length);
    dots.setAttribute("data-tick", d.length ? j * s.step : "");
  }

  return { select: select, draw: draw };
}
