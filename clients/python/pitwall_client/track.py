"""The track of a race as numpy arrays, built from ``RaceInfo.track.csv`` (protocol.md §7.1).

"Both sides build the same track from it" (§7.1): this module builds it the way the server
does, so that arc lengths agree with the server's to rounding:

1. parse the F1TENTH rows ``x_m,y_m,w_tr_right_m,w_tr_left_m``, ``#`` comments skipped;
2. close the start/finish seam: trailing rows within 0.5 m of the first that lie ahead of it
   along the start direction are dropped, and the remaining sideways mismatch is blended out
   over the lap's last 5 m with a smoothstep ramp;
3. resample the closed polyline at ``K = round(L / 0.1)`` evenly spaced arc lengths
   (spacing ``L / K``), positions and widths interpolated linearly;
4. headings by central differences.

:meth:`Track.project` gives the arc length from the normals interpolated between samples
(continuous, and a sample offset along its normal projects back onto that sample) and the
signed offset as the distance to the polyline, positive to the left.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

DEFAULT_SPACING = 0.1
"""Resampling spacing (m), as the server's."""
OVERLAP_M = 0.5
BLEND_M = 5.0
_DUPLICATE_TOL = 1e-6


class TrackError(ValueError):
    """The CSV does not make a track; the text names the line."""


@dataclass(frozen=True)
class Projection:
    """Where a point is relative to the centre line.

    ``s``: arc length in [0, length); ``offset``: signed distance to the centre line, > 0 left
    of the racing direction; ``index``: the nearest sample; ``point`` and ``heading``: the
    centre line's point and heading (rad) at ``s``.
    """

    s: float
    offset: float
    index: int
    point: tuple[float, float]
    heading: float


def _parse(text: str) -> np.ndarray:
    rows: list[tuple[float, float, float, float]] = []
    lines: list[int] = []
    for n, raw in enumerate(text.splitlines(), start=1):
        t = raw.strip()
        if not t or t.startswith("#"):
            continue
        fields = [f.strip() for f in t.split(",")]
        if len(fields) != 4:
            raise TrackError(
                f"line {n}: expected 4 comma-separated fields x_m,y_m,w_tr_right_m,w_tr_left_m, "
                f"found {len(fields)}: `{t}`")
        try:
            v = [float(f) for f in fields]
        except ValueError:
            raise TrackError(f"line {n}: a field is not a number: `{t}`") from None
        if not all(math.isfinite(x) for x in v):
            raise TrackError(f"line {n}: a field is not a finite number: `{t}`")
        if v[2] <= 0 or v[3] <= 0:
            raise TrackError(f"line {n}: the track width must be > 0 m: `{t}`")
        if rows and math.hypot(v[0] - rows[-1][0], v[1] - rows[-1][1]) < _DUPLICATE_TOL:
            raise TrackError(f"line {n}: the point repeats the point of line {lines[-1]}")
        rows.append((v[0], v[1], v[2], v[3]))
        lines.append(n)
    if len(rows) < 4:
        raise TrackError(f"a track needs at least 4 distinct points, found {len(rows)}")
    a = np.array(rows, dtype=np.float64)
    if math.hypot(*(a[0, :2] - a[-1, :2])) < _DUPLICATE_TOL:
        raise TrackError(f"line {lines[-1]}: the last point repeats the first; the loop closes implicitly")
    return a


def _close_seam(rows: np.ndarray) -> np.ndarray:
    """Closes the start/finish seam, as the server's loader does (see the module text)."""
    rows = rows.copy()
    p0 = rows[0, :2].copy()

    def unit(a: np.ndarray, b: np.ndarray) -> np.ndarray:
        d = math.hypot(b[0] - a[0], b[1] - a[1])
        return np.array([(b[0] - a[0]) / d, (b[1] - a[1]) / d])

    def dist(a: np.ndarray, b: np.ndarray) -> float:
        return math.hypot(a[0] - b[0], a[1] - b[1])

    t0 = unit(p0, rows[1, :2])
    n = len(rows)
    while n > 4:
        last = rows[n - 1, :2]
        ahead = (last[0] - p0[0]) * t0[0] + (last[1] - p0[1]) * t0[1]
        if ahead > 0.0 and dist(last, p0) <= OVERLAP_M:
            n -= 1
        else:
            break
    rows = rows[:n]
    last = rows[n - 1, :2].copy()
    if dist(last, p0) > OVERLAP_M:
        return rows
    u_last = unit(rows[n - 2, :2], last)
    bis = u_last + t0
    nb = math.hypot(bis[0], bis[1])
    if nb < 1.0:
        return rows
    tm = bis / nb
    gap = p0 - last
    along = gap[0] * tm[0] + gap[1] * tm[1]
    side = gap - along * tm
    if math.hypot(side[0], side[1]) < 1e-9:
        return rows
    back = 0.0
    for j in range(n - 1, 0, -1):
        if back >= BLEND_M:
            break
        u = 1.0 - back / BLEND_M
        w = u * u * (3.0 - 2.0 * u)
        back += dist(rows[j, :2], rows[j - 1, :2])
        rows[j, 0] = rows[j, 0] + w * side[0]
        rows[j, 1] = rows[j, 1] + w * side[1]
    return rows


class Track:
    """A closed centre line resampled every ``spacing`` m of arc length.

    Arrays (length N): ``centre`` (N, 2), ``width_right``, ``width_left``, ``s`` (arc length of
    each sample, ``i * spacing``), ``heading`` (rad). ``length`` is the loop's length (m).
    """

    def __init__(self, name: str, csv_text: str, spacing: float = DEFAULT_SPACING) -> None:
        if not math.isfinite(spacing) or spacing <= 0:
            raise TrackError(f"the resampling spacing must be a finite number > 0 m (got {spacing})")
        rows = _close_seam(_parse(csv_text))
        n = len(rows)
        p = rows[:, :2]
        nxt = np.roll(p, -1, axis=0)
        seg = np.hypot(nxt[:, 0] - p[:, 0], nxt[:, 1] - p[:, 1])
        cum = np.zeros(n + 1)
        # Summed one by one, as the server does, so that L agrees to the last bit.
        acc = 0.0
        for j in range(n):
            acc += float(seg[j])
            cum[j + 1] = acc
        length = acc
        k = round(length / spacing)
        if k < 4:
            raise TrackError(f"the resampling spacing {spacing} m is too coarse for a {length:.3f} m loop")
        ds = length / k
        centre = np.empty((k, 2))
        wl = np.empty(k)
        wr = np.empty(k)
        sg = 0
        for i in range(k):
            s = i * ds
            while sg + 1 < n and cum[sg + 1] <= s:
                sg += 1
            a, b = rows[sg], rows[(sg + 1) % n]
            t = min(max((s - cum[sg]) / (cum[sg + 1] - cum[sg]), 0.0), 1.0)
            centre[i, 0] = a[0] + t * (b[0] - a[0])
            centre[i, 1] = a[1] + t * (b[1] - a[1])
            wr[i] = a[2] + t * (b[2] - a[2])
            wl[i] = a[3] + t * (b[3] - a[3])
        prev = np.roll(centre, 1, axis=0)
        after = np.roll(centre, -1, axis=0)
        heading = np.arctan2(after[:, 1] - prev[:, 1], after[:, 0] - prev[:, 0])
        self.name = name
        self.centre: np.ndarray = centre
        self.width_right: np.ndarray = wr
        self.width_left: np.ndarray = wl
        self.spacing: float = ds
        self.length: float = length
        self.s: np.ndarray = np.arange(k, dtype=np.float64) * ds
        self.heading: np.ndarray = heading
        self._normal = np.stack([-np.sin(heading), np.cos(heading)], axis=1)
        for arr in (self.centre, self.width_right, self.width_left, self.s, self.heading):
            arr.setflags(write=False)

    def __len__(self) -> int:
        return len(self.centre)

    def __repr__(self) -> str:
        return f"Track({self.name!r}, {len(self)} samples, {self.length:.2f} m)"

    def curvature(self, half_base_m: float = 0.5) -> np.ndarray:
        """Signed curvature (1/m, > 0 turning left): the heading change over ±``half_base_m``."""
        k = len(self)
        m = min(max(round(half_base_m / self.spacing), 1), (k - 1) // 2)
        dh = np.roll(self.heading, -m) - np.roll(self.heading, m)
        dh = (dh + math.pi) % (2 * math.pi) - math.pi
        return dh / (2 * m) / self.spacing

    def nearest_index(self, x: float, y: float) -> int:
        """The nearest sample to (x, y), by a search of the whole line."""
        d2 = (self.centre[:, 0] - x) ** 2 + (self.centre[:, 1] - y) ** 2
        return int(np.argmin(d2))

    def point_at(self, s: float) -> np.ndarray:
        """The centre line's point at arc length ``s`` (wrapped)."""
        u = (s % self.length) / self.spacing
        i = int(math.floor(u)) % len(self)
        t = min(max(u - math.floor(u), 0.0), 1.0)
        a, b = self.centre[i], self.centre[(i + 1) % len(self)]
        return a + t * (b - a)

    def project(self, x: float, y: float) -> Projection:
        """Projects (x, y) onto the centre line (see the module text)."""
        k = len(self)
        p = np.array([float(x), float(y)])
        nearest = self.nearest_index(x, y)
        segs = [(nearest + k + o) % k for o in (-2, -1, 0, 1)]
        # Closest point of the polyline: the signed offset.
        best = (math.inf, nearest, 0.0, self.centre[nearest])
        for sg in segs:
            a, b = self.centre[sg], self.centre[(sg + 1) % k]
            u = b - a
            l2 = float(u @ u)
            t = min(max(float((p - a) @ u) / l2, 0.0), 1.0) if l2 > 0 else 0.0
            q = a + t * u
            d2 = float((q - p) @ (q - p))
            if d2 < best[0]:
                best = (d2, sg, t, q)
        d2, fseg, ft, q = best
        a, b = self.centre[fseg], self.centre[(fseg + 1) % k]
        cross = (b[0] - a[0]) * (p[1] - q[1]) - (b[1] - a[1]) * (p[0] - q[0])
        offset = math.sqrt(d2) if cross >= 0 else -math.sqrt(d2)
        # Arc length: the interpolated normal through p.
        found: tuple[float, int, float] | None = None
        for sg in segs:
            a, b = self.centre[sg], self.centre[(sg + 1) % k]
            na, nb = self._normal[sg], self._normal[(sg + 1) % k]
            e, dn, r = b - a, nb - na, p - a
            cr = lambda u, v: u[0] * v[1] - u[1] * v[0]  # noqa: E731
            qa, qb, qc = -cr(e, dn), cr(r, dn) - cr(e, na), cr(r, na)
            for t in _roots(qa, qb, qc):
                if not (-1e-9 <= t <= 1.0 + 1e-9):
                    continue
                t = min(max(t, 0.0), 1.0)
                pt = a + t * e
                dd = float((p - pt) @ (p - pt))
                if found is None or dd < found[0]:
                    found = (dd, sg, t)
        seg, t = (found[1], found[2]) if found is not None else (fseg, ft)
        s = (seg + t) * self.spacing
        if s >= self.length:
            s -= self.length
        a, b = self.centre[seg], self.centre[(seg + 1) % k]
        h0 = float(self.heading[seg])
        dh = _wrap(float(self.heading[(seg + 1) % k]) - h0)
        point = a + t * (b - a)
        return Projection(s=s, offset=offset, index=nearest,
                          point=(float(point[0]), float(point[1])), heading=_wrap(h0 + t * dh))

    def progress(self, s_from: float, s_to: float) -> float:
        """Wrap-aware progress from ``s_from`` to ``s_to`` along the loop, in (-L/2, L/2]."""
        d = (s_to - s_from) % self.length
        return d - self.length if d > 0.5 * self.length else d


def _wrap(a: float) -> float:
    w = (a + math.pi) % (2 * math.pi) - math.pi
    return w + 2 * math.pi if w <= -math.pi else w


def _roots(a: float, b: float, c: float) -> list[float]:
    disc = b * b - 4 * a * c
    if disc < 0:
        return []
    q = -0.5 * (b + math.copysign(1.0, b) * math.sqrt(disc))
    out = []
    if q != 0:
        out.append(c / q)
    if a != 0:
        out.append(q / a)
    return out
