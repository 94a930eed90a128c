//! A 2D lidar, as the F1TENTH cars carry: a fan of beams from a point at the front of the car,
//! each the exact distance to the first thing it meets (the track's walls, the obstacles, the
//! other cars' bodies), with seeded range noise. Pure: the caller passes the scene of the tick.
//!
//! The walls are the track's two edges ([`crate::track::Track::boundaries`]), every segment
//! of both closed loops, built once ([`Walls::new`]) and grouped by the cell of a 1 m grid
//! that holds their midpoint. A scan sweeps them: each segment within range is met by the
//! beams between the bearings of its two ends, each at its exact ray–segment distance in f64
//! ([`Lidar::scan`]); segments overlap by a micrometre at the joints, so that no beam passes
//! between two of them. The cells are swept ring by ring outwards from the lidar, and a cell
//! is passed over when every beam that could meet the box around its segments already reads
//! nearer than that box, by a millimetre (far above the rounding of a distance): none of its
//! segments could shorten a beam, so the ranges are those of the sweep over every segment,
//! bit for bit, for a fraction of the segments (on a paper track, about 30 of the 110 cells
//! within 10 m, some 250 of the 2200 segments). Obstacles (balls) and the other cars
//! (boxes) are parry2d ray casts (f32), for the beams within the bearing of their bounding
//! circle. A beam that meets nothing reads the range, as a real lidar's "no return" is
//! reported at its maximum. parry2d's own ray cast against a polyline, through its BVH, was
//! the first way: it let beams aimed exactly at a vertex through, and costs several times
//! as much (the baseline of `cargo bench --bench lidar_scan`).
//!
//! Beam `i` of `n` points at `fov · (i / (n − 1) − ½)` from the car's heading, counter-clockwise
//! positive: beam 0 is the rightmost, the middle one straight ahead. Noise is Gaussian with the
//! spec's σ, a pure function of the race seed, the tick, the car and the beam (as the state
//! noise of [`super::sensors`]), and the noisy range is clamped to `[0, range]`.

use parry2d::math::{Pose, Vector};
use parry2d::query::{Ray, RayCast};
use parry2d::shape::{Ball, Cuboid};
use serde::{Deserialize, Serialize};
use std::cmp::Ordering;

use super::collide::Place;
use crate::stats::hash_normal;
use crate::track::{Obstacle, Track};

/// What a lidar is: beams, field of view, range, noise, where it sits and how often it scans.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LidarSpec {
    /// Beams per scan.
    pub beams: usize,
    /// Angle from the first beam to the last (rad).
    pub fov_rad: f64,
    /// Farthest return (m); also what a beam that meets nothing reads.
    pub range_m: f64,
    /// Standard deviation of the range noise (m).
    pub sigma_m: f64,
    /// How far ahead of the centre of gravity the lidar sits, on the car's axis (m).
    pub mount_m: f64,
    /// One scan every this many ticks (1: every tick).
    pub every: u32,
}

impl Default for LidarSpec {
    /// The F1TENTH car's Hokuyo UST-10LX as its simulator models it: 1080 beams over 4.7 rad,
    /// 10 m, no noise, at the front of the 0.40 m body, every tick.
    fn default() -> Self {
        Self { beams: 1080, fov_rad: 4.7, range_m: 10.0, sigma_m: 0.0, mount_m: 0.2, every: 1 }
    }
}

impl LidarSpec {
    /// Every field in its range; names the first that is not.
    pub fn validate(&self) -> Result<(), (&'static str, String)> {
        if !(2..=10_000).contains(&self.beams) {
            return Err(("beams", format!("must be 2 to 10000 (got {})", self.beams)));
        }
        let tau = std::f64::consts::TAU;
        if !(self.fov_rad.is_finite() && self.fov_rad > 0.0 && self.fov_rad <= tau) {
            return Err(("fov_rad", format!("must be in (0, 2π] (got {})", self.fov_rad)));
        }
        if !(self.range_m.is_finite() && self.range_m > 0.0 && self.range_m <= 100.0) {
            return Err(("range_m", format!("must be in (0, 100] m (got {})", self.range_m)));
        }
        if !(self.sigma_m.is_finite() && self.sigma_m >= 0.0) {
            return Err((
                "sigma_m",
                format!("must be a finite standard deviation >= 0 (got {})", self.sigma_m),
            ));
        }
        if !(self.mount_m.is_finite() && self.mount_m.abs() <= 1.0) {
            return Err((
                "mount_m",
                format!("must be within 1 m of the centre (got {})", self.mount_m),
            ));
        }
        if self.every == 0 {
            return Err(("every", "must be at least 1 (a scan every tick)".into()));
        }
        Ok(())
    }

    /// The angle of beam `i` from the car's heading (rad).
    pub fn beam_angle(&self, i: usize) -> f64 {
        self.fov_rad * (i as f64 / (self.beams - 1) as f64 - 0.5)
    }

    /// The bearing of beam 0 from the heading (rad): `−fov / 2`.
    pub fn angle_min(&self) -> f64 {
        -0.5 * self.fov_rad
    }

    /// The angle between neighbouring beams (rad).
    pub fn angle_step(&self) -> f64 {
        self.fov_rad / (self.beams - 1) as f64
    }

    /// Whether a car with this lidar scans at `tick`.
    pub fn scans_at(&self, tick: u64) -> bool {
        tick % u64::from(self.every) == 0
    }
}

/// How far each wall segment reaches past its ends (m), so that a beam aimed exactly at a
/// joint meets one of its two segments whatever the rounding: far below anything a range is
/// good for.
pub const JOINT_OVERLAP_M: f64 = 1e-6;

/// The track's walls, built once per race: every segment of both closed edges, grouped by the
/// grid cell of their midpoint so that a scan can pass over the groups it cannot see.
pub struct Walls {
    /// `[ax, ay, bx, by]`, stretched by [`JOINT_OVERLAP_M`] past both ends; the segments of
    /// one bucket are contiguous.
    segments: Vec<[f64; 4]>,
    /// The longest segment (m), for the range test on its first end.
    longest: f64,
    /// The non-empty cells' groups of segments.
    buckets: Vec<Bucket>,
    grid: Grid,
}

/// The side of a grid cell (m). Small enough that a far cell is seen by few beams, large
/// enough that the cells a scan walks over, empty or not, cost little (measured with
/// `cargo bench --bench lidar_scan`).
const CELL_M: f64 = 1.0;

/// A scan passes over a bucket only when every beam that could meet it already reads at
/// least this much (m) less than the bucket's distance: far above the rounding of a
/// ray–segment distance, so that no segment passed over would have shortened a beam.
const CULL_MARGIN_M: f64 = 1e-3;

/// The segments whose midpoints fall in one grid cell.
struct Bucket {
    /// The box `[x_min, y_min, x_max, y_max]` around its segments (stretched ends included).
    bounds: [f64; 4],
    /// Its segments, `segments[start..end]`.
    start: usize,
    end: usize,
}

/// A uniform grid of [`CELL_M`] cells over the segments' midpoints.
struct Grid {
    /// The corner of cell (0, 0).
    origin: [f64; 2],
    nx: usize,
    ny: usize,
    /// Per cell, row by row: its bucket, or [`Grid::EMPTY`].
    cells: Vec<u32>,
}

impl Grid {
    const EMPTY: u32 = u32::MAX;

    /// The cell `(x, y)` holding `p`, of a grid with its corner at `origin`, unbounded (the
    /// cast saturates, and the clamp keeps the rings' arithmetic from overflowing however far
    /// `p` is).
    fn cell_of(origin: [f64; 2], p: [f64; 2]) -> (i64, i64) {
        let c = |v: f64, o: f64| (((v - o) / CELL_M).floor() as i64).clamp(-1 << 40, 1 << 40);
        (c(p[0], origin[0]), c(p[1], origin[1]))
    }

    /// Calls `f` with the bucket of every non-empty cell within `reach` (m) of `o`'s cell,
    /// ring by ring outwards from it, so that near walls are swept before far ones.
    fn rings(&self, o: [f64; 2], reach: f64, mut f: impl FnMut(usize)) {
        if self.cells.is_empty() {
            return;
        }
        let (cx, cy) = Self::cell_of(self.origin, o);
        let (nx, ny) = (self.nx as i64, self.ny as i64);
        let mut visit = |x: i64, y: i64| {
            if (0..nx).contains(&x) {
                let b = self.cells[(y * nx + x) as usize];
                if b != Self::EMPTY {
                    f(b as usize);
                }
            }
        };
        for k in 0..=(reach / CELL_M).ceil() as i64 + 1 {
            for y in (cy - k).max(0)..=(cy + k).min(ny - 1) {
                if y == cy - k || y == cy + k {
                    ((cx - k).max(0)..=(cx + k).min(nx - 1)).for_each(|x| visit(x, y));
                } else {
                    visit(cx - k, y);
                    visit(cx + k, y);
                }
            }
        }
    }
}

impl Walls {
    /// Both edges of `track`, each closed on itself.
    pub fn new(track: &Track) -> Self {
        let b = track.boundaries_ref();
        Self::of(&[&b.left, &b.right])
    }

    /// Closed loops of points as walls (an edge of fewer than 2 points has no wall).
    pub fn of(loops: &[&[[f64; 2]]]) -> Self {
        let (mut segments, mut longest) = (Vec::new(), 0.0f64);
        for edge in loops.iter().filter(|e| e.len() >= 2) {
            for (k, a) in edge.iter().enumerate() {
                let b = edge[(k + 1) % edge.len()];
                let length = (b[0] - a[0]).hypot(b[1] - a[1]);
                if length == 0.0 {
                    continue;
                }
                let e = JOINT_OVERLAP_M / length;
                let (dx, dy) = (e * (b[0] - a[0]), e * (b[1] - a[1]));
                segments.push([a[0] - dx, a[1] - dy, b[0] + dx, b[1] + dy]);
                longest = longest.max(length);
            }
        }
        let mid = |w: &[f64; 4]| [0.5 * (w[0] + w[2]), 0.5 * (w[1] + w[3])];
        let (lo, hi) =
            segments.iter().map(mid).fold(([f64::MAX; 2], [f64::MIN; 2]), |(l, h), m| {
                ([l[0].min(m[0]), l[1].min(m[1])], [h[0].max(m[0]), h[1].max(m[1])])
            });
        let (nx, ny) = if segments.is_empty() {
            (0, 0)
        } else {
            let n = |k: usize| ((hi[k] - lo[k]) / CELL_M).floor() as usize + 1;
            (n(0), n(1))
        };
        // Each segment in the cell of its midpoint (clamped: the top and right rows hold the
        // midpoints on the far edges); sorted by cell, a bucket is a run of segments.
        let cell = |w: &[f64; 4]| {
            let (x, y) = Grid::cell_of(lo, mid(w));
            (y as usize).min(ny - 1) * nx + (x as usize).min(nx - 1)
        };
        segments.sort_by_cached_key(cell);
        let mut grid = Grid { origin: lo, nx, ny, cells: vec![Grid::EMPTY; nx * ny] };
        let mut buckets: Vec<Bucket> = Vec::new();
        for (k, w) in segments.iter().enumerate() {
            let c = cell(w);
            let [x0, y0] = [w[0].min(w[2]), w[1].min(w[3])];
            let [x1, y1] = [w[0].max(w[2]), w[1].max(w[3])];
            if grid.cells[c] == Grid::EMPTY {
                grid.cells[c] = buckets.len() as u32;
                buckets.push(Bucket { bounds: [x0, y0, x1, y1], start: k, end: k });
            }
            let b = buckets.last_mut().expect("the bucket of this cell");
            let r = &mut b.bounds;
            *r = [r[0].min(x0), r[1].min(y0), r[2].max(x1), r[3].max(y1)];
            b.end = k + 1;
        }
        Self { segments, longest, buckets, grid }
    }
}

/// Everything a scan can meet at one tick besides the walls.
pub struct Scene<'a> {
    pub walls: &'a Walls,
    pub obstacles: &'a [Obstacle],
    /// The car body (half-extents), for the other cars.
    pub body: &'a Cuboid,
    /// Half-diagonal of the body (m).
    pub body_radius: f64,
    /// The other cars' poses (the scanning car is not among them).
    pub others: &'a [Place],
}

/// Who is scanning, for the noise: the race seed, the tick and the car's index.
#[derive(Debug, Clone, Copy)]
pub struct NoiseKey {
    pub seed: u64,
    pub tick: u64,
    pub car: usize,
}

/// A lidar of one spec, with its beams' directions in the car's frame worked out once.
pub struct Lidar {
    pub spec: LidarSpec,
    /// `(cos, sin)` of each beam's angle from the heading.
    beams: Vec<(f64, f64)>,
}

impl Lidar {
    pub fn new(spec: LidarSpec) -> Self {
        let beams =
            (0..spec.beams).map(|i| spec.beam_angle(i)).map(|a| (a.cos(), a.sin())).collect();
        Self { spec, beams }
    }

    /// One scan from the car at `me`: `spec.beams` ranges (m) into `out` (cleared first).
    ///
    /// The walls by an angular sweep, cell by cell outwards: each segment within range is met
    /// by the beams between its two ends' bearings, and each of those gets the exact
    /// ray–segment distance (f64); a cell none of whose segments could shorten a beam is
    /// passed over (`Bucket::may_shorten`). Obstacles and cars by parry2d ray casts (f32),
    /// for the beams within the bearing of their bounding circle.
    pub fn scan(&self, scene: &Scene, me: &Place, key: NoiseKey, out: &mut Vec<f32>) {
        let spec = &self.spec;
        let (s, c) = me.phi.sin_cos();
        let o = [me.x + spec.mount_m * c, me.y + spec.mount_m * s];
        let range = spec.range_m;
        let mut best = vec![range; spec.beams];
        // World directions of the beams.
        let dirs: Vec<[f64; 2]> =
            self.beams.iter().map(|&(bc, bs)| [c * bc - s * bs, s * bc + c * bs]).collect();
        let first = me.phi - 0.5 * spec.fov_rad;
        let step = spec.fov_rad / (spec.beams - 1) as f64;
        let walls = scene.walls;
        let reach = range + walls.longest;
        walls.grid.rings(o, reach, |b| {
            let bucket = &walls.buckets[b];
            if !bucket.may_shorten(o, (first, step), range, &best) {
                return;
            }
            for w in &walls.segments[bucket.start..bucket.end] {
                let (p, q) = ([w[0] - o[0], w[1] - o[1]], [w[2] - o[0], w[3] - o[1]]);
                if p[0].abs() > reach || p[1].abs() > reach {
                    continue;
                }
                let e = [q[0] - p[0], q[1] - p[1]];
                let (bp, bq) = (bearing(p[1], p[0]), bearing(q[1], q[0]));
                let mut span = wrap_pi(bq - bp);
                let mut from = bp;
                if span < 0.0 {
                    (from, span) = (bq, -span);
                }
                for_beams(first, step, spec.beams, from, span, |i| {
                    let d = dirs[i];
                    let den = d[0] * e[1] - d[1] * e[0];
                    if den == 0.0 {
                        return;
                    }
                    let t = (p[0] * e[1] - p[1] * e[0]) / den;
                    let u = (p[0] * d[1] - p[1] * d[0]) / den;
                    if t >= 0.0 && (0.0..=1.0).contains(&u) && t < best[i] {
                        best[i] = t;
                    }
                });
            }
        });
        let mut shapes = |x: f64, y: f64, r: f64, cast: &dyn Fn(&Ray, f32) -> Option<f32>| {
            let (dx, dy) = (x - o[0], y - o[1]);
            let dist = dx.hypot(dy);
            if dist - r > range {
                return;
            }
            let (from, span) = if dist <= r {
                (0.0, std::f64::consts::TAU)
            } else {
                let half = (r / dist).asin();
                (dy.atan2(dx) - half, 2.0 * half)
            };
            let origin = Vector::new(o[0] as f32, o[1] as f32);
            for_beams(first, step, spec.beams, from, span, |i| {
                let ray = Ray::new(origin, Vector::new(dirs[i][0] as f32, dirs[i][1] as f32));
                if let Some(t) = cast(&ray, best[i] as f32) {
                    best[i] = best[i].min(f64::from(t));
                }
            });
        };
        for b in scene.obstacles {
            let (pose, ball) =
                (Pose::translation(b.x as f32, b.y as f32), Ball::new(b.radius as f32));
            shapes(b.x, b.y, b.radius, &|ray, max| ball.cast_ray(&pose, ray, max, true));
        }
        for p in scene.others {
            let pose = Pose::new(Vector::new(p.x as f32, p.y as f32), p.phi as f32);
            let body = scene.body;
            shapes(p.x, p.y, scene.body_radius, &|ray, max| body.cast_ray(&pose, ray, max, true));
        }
        out.clear();
        out.extend(best.iter().enumerate().map(|(i, &r)| match spec.sigma_m {
            0.0 => r as f32,
            sigma => {
                let beam = (key.car as u64) << 32 | i as u64;
                (r + sigma * hash_normal(key.seed, key.tick, beam)).clamp(0.0, range) as f32
            }
        }));
    }
}

/// `atan2(y, x)` within [`BEARING_ERROR`] (a minimax polynomial for the arctangent on an
/// octant): only which beams to test comes from it, and [`for_beams`] widens by more than
/// its error, so the ranges stay exact. Cheaper than `f64::atan2`, of which a scan needs two
/// per wall segment in range.
fn bearing(y: f64, x: f64) -> f64 {
    use std::f64::consts::{FRAC_PI_2, PI};
    let (ax, ay) = (x.abs(), y.abs());
    let (num, den) = if ay > ax { (ax, ay) } else { (ay, ax) };
    if den == 0.0 {
        return 0.0;
    }
    let z = num / den;
    let z2 = z * z;
    let poly = (-0.01172120f64).mul_add(z2, 0.05265332);
    let poly = poly.mul_add(z2, -0.11643287).mul_add(z2, 0.19354346);
    let mut a = z * poly.mul_add(z2, -0.33262347).mul_add(z2, 0.99997726);
    if ay > ax {
        a = FRAC_PI_2 - a;
    }
    if x < 0.0 {
        a = PI - a;
    }
    if y < 0.0 {
        -a
    } else {
        a
    }
}

/// The most [`bearing`] is off by (rad), with margin (its tests measure it).
const BEARING_ERROR: f64 = 2e-5;

/// Wraps an angle into [−π, π).
fn wrap_pi(a: f64) -> f64 {
    let tau = std::f64::consts::TAU;
    (a + std::f64::consts::PI).rem_euclid(tau) - std::f64::consts::PI
}

/// The beams (of `n`, the first at bearing `first`, `step` apart) whose bearing is within
/// `[from, from + span]` (span ≥ 0), widened by more than [`bearing`]'s error so that a beam on
/// an end is never lost (the exact test decides): up to three runs of beam indices.
fn beam_runs(
    first: f64,
    step: f64,
    n: usize,
    from: f64,
    span: f64,
) -> impl Iterator<Item = std::ops::RangeInclusive<usize>> {
    let tau = std::f64::consts::TAU;
    let hair = 5.0 * BEARING_ERROR;
    let lo = (from - first).rem_euclid(tau) - hair;
    let hi = lo + span + 2.0 * hair;
    // The interval, and its copies a turn either way: bearings are in [0, fov], fov ≤ 2π.
    [-tau, 0.0, tau].into_iter().filter_map(move |shift| {
        let (a, b) = (((lo + shift) / step).ceil(), ((hi + shift) / step).floor());
        let (a, b) = (a.max(0.0), b.min((n - 1) as f64));
        (a <= b).then_some(a as usize..=b as usize)
    })
}

/// Calls `f` with every beam of [`beam_runs`].
fn for_beams(first: f64, step: f64, n: usize, from: f64, span: f64, mut f: impl FnMut(usize)) {
    beam_runs(first, step, n, from, span).flatten().for_each(&mut f);
}

impl Bucket {
    /// Whether a segment of this bucket could shorten a beam of `best` (the ranges so far, none
    /// above `range`; the fan's first beam at bearing `first`, the others `step` apart) from
    /// `o`: not when every beam that can meet the bucket's box already reads less than the
    /// box's distance, by [`CULL_MARGIN_M`] (every beam, when the box is beyond the range). A bucket passed over holds only segments whose every exact test
    /// would have failed on `t < best`: the ranges are the sweep over all segments', bit for
    /// bit.
    fn may_shorten(
        &self,
        o: [f64; 2],
        (first, step): (f64, f64),
        range: f64,
        best: &[f64],
    ) -> bool {
        let [x0, y0] = [self.bounds[0] - o[0], self.bounds[1] - o[1]];
        let [x1, y1] = [self.bounds[2] - o[0], self.bounds[3] - o[1]];
        // Where the box is from `o`, on each axis: ahead of it (+), behind it (−) or across.
        let side = |lo: f64, hi: f64| {
            if lo > 0.0 {
                Ordering::Greater
            } else if hi < 0.0 {
                Ordering::Less
            } else {
                Ordering::Equal
            }
        };
        let (sx, sy) = (side(x0, x1), side(y0, y1));
        let gap = |s, lo: f64, hi: f64| match s {
            Ordering::Greater => lo,
            Ordering::Less => -hi,
            Ordering::Equal => 0.0,
        };
        let near = gap(sx, x0, x1).hypot(gap(sy, y0, y1));
        let below = near - CULL_MARGIN_M;
        if below >= range {
            return false;
        }
        // The corners that bound the box's bearings from `o`, clockwise-most then
        // counter-clockwise-most (a box around `o` is seen by every beam).
        use Ordering::{Equal as Across, Greater as Pos, Less as Neg};
        let (cw, ccw) = match (sx, sy) {
            (Across, Across) => return true,
            (Pos, Across) => ([x0, y0], [x0, y1]),
            (Neg, Across) => ([x1, y1], [x1, y0]),
            (Across, Pos) => ([x1, y0], [x0, y0]),
            (Across, Neg) => ([x0, y1], [x1, y1]),
            (Pos, Pos) => ([x1, y0], [x0, y1]),
            (Neg, Pos) => ([x1, y1], [x0, y0]),
            (Neg, Neg) => ([x0, y1], [x1, y0]),
            (Pos, Neg) => ([x0, y0], [x1, y1]),
        };
        let from = bearing(cw[1], cw[0]);
        // Less than a half turn; across the ±π cut, a turn less; slightly below 0 only by
        // the bearings' error.
        let span = bearing(ccw[1], ccw[0]) - from;
        let span = if span < -1.0 { span + std::f64::consts::TAU } else { span.max(0.0) };
        let mut runs = beam_runs(first, step, best.len(), from, span);
        !runs.all(|run| best[run].iter().all(|&r| r <= below))
    }
}

/// One scan with a lidar of `spec` (see [`Lidar::scan`]); build a [`Lidar`] once to scan
/// many times.
pub fn scan(spec: &LidarSpec, scene: &Scene, me: &Place, key: NoiseKey, out: &mut Vec<f32>) {
    Lidar::new(*spec).scan(scene, me, key, out)
}

#[cfg(test)]
mod tests;
