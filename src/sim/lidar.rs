//! A 2D lidar, as the F1TENTH cars carry: a fan of beams from a point at the front of the car,
//! each the exact distance to the first thing it meets (the track's walls, the obstacles, the
//! other cars' bodies), with seeded range noise. Pure: the caller passes the scene of the tick.
//!
//! The walls are the track's two edges ([`crate::track::Track::boundaries`]), every segment
//! of both closed loops, built once ([`Walls::new`]) and grouped into buckets by the cell of a
//! 1.5 m grid that holds their midpoint. A scan sweeps them: each segment within range is met
//! by the beams between the bearings of its two ends, each at its exact ray–segment distance
//! in f64 ([`Lidar::scan`]); segments overlap by a micrometre at the joints, so that no beam
//! passes between two of them. The buckets are swept nearest first, and one is passed over
//! when every beam that could meet the box around its segments already reads nearer than
//! that box, by a millimetre: none of its segments could have shortened a beam. So the ranges
//! are the sweep over every segment's, bit for bit (each segment swept is met by the same
//! beams, with the same arithmetic), for a fraction of the segments: on a paper track, some
//! 20 of the 50 buckets within 10 m, 270 of the 2200 segments. (Bit for bit unless a computed
//! ray–segment distance is a millimetre off the true one: a beam along a wall's line, within
//! about 1e-10 m of it at the lidar and 1e-7 rad of its direction, where the sweep's own
//! reading is rounding.) Obstacles (balls) and the other cars (boxes) are parry2d ray
//! casts (f32), for the beams within the bearing of their bounding circle. A beam that meets
//! nothing reads the range, as a real lidar's "no return" is reported at its maximum.
//! parry2d's own ray cast against a polyline, through its BVH, was the first way: it let
//! beams aimed exactly at a vertex through, and costs several times as much (the baseline of
//! `cargo bench --bench lidar_scan`).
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
use crate::model::{fused, has_fma};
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
/// cell of a [`CELL_M`] grid that holds their midpoint, so that a scan can pass over the
/// groups it cannot see.
pub struct Walls {
    /// `[ax, ay, bx, by]`, stretched by [`JOINT_OVERLAP_M`] past both ends; bucket by bucket,
    /// each bucket's in the order of their edge.
    segments: Vec<[f64; 4]>,
    /// The longest segment (m), for the range test on its first end.
    longest: f64,
    buckets: Vec<Bucket>,
}

/// The side of a grid cell (m): small enough that a far cell is seen by few beams, large
/// enough that a scan has few cells to order and test (measured with `cargo bench --bench
/// lidar_scan`).
const CELL_M: f64 = 1.5;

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
        // Each segment in the cell of its midpoint; sorted by cell (stably), a bucket is a
        // run of segments.
        let mid = |w: &[f64; 4]| [0.5 * (w[0] + w[2]), 0.5 * (w[1] + w[3])];
        let lo =
            segments.iter().map(mid).fold([f64::MAX; 2], |l, m| [l[0].min(m[0]), l[1].min(m[1])]);
        let cell = |w: &[f64; 4]| {
            let m = mid(w);
            [((m[0] - lo[0]) / CELL_M) as u64, ((m[1] - lo[1]) / CELL_M) as u64]
        };
        segments.sort_by_key(cell);
        let mut buckets: Vec<Bucket> = Vec::new();
        for (k, w) in segments.iter().enumerate() {
            let [x0, y0] = [w[0].min(w[2]), w[1].min(w[3])];
            let [x1, y1] = [w[0].max(w[2]), w[1].max(w[3])];
            match buckets.last_mut() {
                Some(b) if cell(&segments[b.start]) == cell(w) => {
                    let r = &mut b.bounds;
                    *r = [r[0].min(x0), r[1].min(y0), r[2].max(x1), r[3].max(y1)];
                    b.end = k + 1;
                }
                _ => buckets.push(Bucket { bounds: [x0, y0, x1, y1], start: k, end: k + 1 }),
            }
        }
        Self { segments, longest, buckets }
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
    /// Whether this CPU has fused multiply-adds, for [`bearing`].
    fma: bool,
}

impl Lidar {
    pub fn new(spec: LidarSpec) -> Self {
        let beams =
            (0..spec.beams).map(|i| spec.beam_angle(i)).map(|a| (a.cos(), a.sin())).collect();
        Self { spec, beams, fma: has_fma() }
    }

    /// One scan from the car at `me`: `spec.beams` ranges (m) into `out` (cleared first).
    ///
    /// The walls by an angular sweep, bucket by bucket from the nearest: each segment within
    /// range is met by the beams between its two ends' bearings, and each of those gets the
    /// exact ray–segment distance (f64); a bucket none of whose segments could shorten a beam
    /// is passed over (`Bucket::may_shorten`). Obstacles and cars by parry2d ray casts
    /// (f32), for the beams within the bearing of their bounding circle.
    pub fn scan(&self, scene: &Scene, me: &Place, key: NoiseKey, out: &mut Vec<f32>) {
        let spec = &self.spec;
        let (s, c) = me.phi.sin_cos();
        let o = [me.x + spec.mount_m * c, me.y + spec.mount_m * s];
        let range = spec.range_m;
        let mut best = vec![range; spec.beams];
        // World directions of the beams.
        let dirs: Vec<[f64; 2]> =
            self.beams.iter().map(|&(bc, bs)| [c * bc - s * bs, s * bc + c * bs]).collect();
        let step = spec.fov_rad / (spec.beams - 1) as f64;
        let past = (spec.beams - 1) as f64 * step * (1.0 + 1e-9);
        let fan = Fan { first: me.phi - 0.5 * spec.fov_rad, step, n: spec.beams, past };
        // With FMA instructions where the CPU has them: `bearing`'s multiply-adds are then
        // single instructions, and the same numbers as the library's.
        fused(self.fma, || sweep_walls(scene.walls, o, range, &fan, &dirs, &mut best));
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
            for i in fan.runs(from, span).into_iter().flatten() {
                let ray = Ray::new(origin, Vector::new(dirs[i][0] as f32, dirs[i][1] as f32));
                if let Some(t) = cast(&ray, best[i] as f32) {
                    best[i] = best[i].min(f64::from(t));
                }
            }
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
        match spec.sigma_m {
            0.0 => out.extend(best.iter().map(|&r| r as f32)),
            sigma => out.extend(best.iter().enumerate().map(|(i, &r)| {
                let beam = (key.car as u64) << 32 | i as u64;
                (r + sigma * hash_normal(key.seed, key.tick, beam)).clamp(0.0, range) as f32
            })),
        }
    }
}

/// The walls' part of a scan from `o` into `best` (the ranges so far, none above `range`):
/// the buckets within range, nearest first, each passed over or swept.
#[inline(always)]
fn sweep_walls(
    walls: &Walls,
    o: [f64; 2],
    range: f64,
    fan: &Fan,
    dirs: &[[f64; 2]],
    best: &mut [f64],
) {
    let reach = range + walls.longest;
    // Nearest first, so that the near walls have shortened the beams by the time the far
    // ones are tested; by the distance in f32 and the bucket's index in one key (the order
    // only decides how many buckets are passed over, not the ranges).
    let mut order: Vec<u64> = walls
        .buckets
        .iter()
        .enumerate()
        .filter_map(|(k, b)| {
            let near = b.distance(o);
            (near - CULL_MARGIN_M < range)
                .then(|| u64::from((near as f32).to_bits()) << 32 | k as u64)
        })
        .collect();
    order.sort_unstable();
    for key in order {
        let bucket = &walls.buckets[key as u32 as usize];
        if !bucket.may_shorten(o, fan, best) {
            continue;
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
            // p × e, the numerator of every beam's distance.
            let pe = p[0] * e[1] - p[1] * e[0];
            for run in fan.runs(from, span) {
                for (d, best) in dirs[run.clone()].iter().zip(&mut best[run]) {
                    let den = d[0] * e[1] - d[1] * e[0];
                    if den == 0.0 {
                        continue;
                    }
                    let t = pe / den;
                    if t >= 0.0 && t < *best {
                        let u = (p[0] * d[1] - p[1] * d[0]) / den;
                        if (0.0..=1.0).contains(&u) {
                            *best = t;
                        }
                    }
                }
            }
        }
    }
}

/// `atan2(y, x)` within [`BEARING_ERROR`] (a minimax polynomial for the arctangent on an
/// octant): only which beams to test comes from it, and [`Fan::runs`] widens by more than
/// its error, so the ranges stay exact. Cheaper than `f64::atan2`, of which a scan needs two
/// per wall segment it sweeps.
#[inline(always)]
fn bearing(y: f64, x: f64) -> f64 {
    use std::f64::consts::{FRAC_PI_2, PI};
    // The octant's reductions as selections rather than branches: the same numbers, and no
    // branch to mispredict from one segment to the next.
    let (ax, ay) = (x.abs(), y.abs());
    let steep = ay > ax;
    let (num, den) = if steep { (ax, ay) } else { (ay, ax) };
    let z = num / den;
    let z2 = z * z;
    let poly = (-0.01172120f64).mul_add(z2, 0.05265332);
    let poly = poly.mul_add(z2, -0.11643287).mul_add(z2, 0.19354346);
    let a = z * poly.mul_add(z2, -0.33262347).mul_add(z2, 0.99997726);
    let a = if steep { FRAC_PI_2 - a } else { a };
    let a = if x < 0.0 { PI - a } else { a };
    let a = if y < 0.0 { -a } else { a };
    if den == 0.0 {
        0.0
    } else {
        a
    }
}

/// The most [`bearing`] is off by (rad), with margin (its tests measure it).
const BEARING_ERROR: f64 = 2e-5;

/// Wraps an angle into [−π, π): `(a + π).rem_euclid(2π) − π`, to the bit.
#[inline(always)]
fn wrap_pi(a: f64) -> f64 {
    use std::f64::consts::PI;
    rem_tau(a + PI) - PI
}

/// `x.rem_euclid(2π)` to the bit, without the library's remainder (a loop over the bits)
/// within four turns of 0: there the remainder is `|x| − k·2π` for the `k` whole turns in
/// `|x|`, found exactly by comparing with `k·2π` (a float for `k` up to 4: 3·2π happens to
/// be one) and subtracted exactly (the remainder is a float).
#[inline(always)]
fn rem_tau(x: f64) -> f64 {
    use std::f64::consts::TAU;
    let ax = x.abs();
    // Four turns or more, or not a number.
    if ax >= 4.0 * TAU || ax.is_nan() {
        return x.rem_euclid(TAU);
    }
    let turns = if ax < TAU {
        0.0
    } else if ax < 2.0 * TAU {
        TAU
    } else if ax < 3.0 * TAU {
        2.0 * TAU
    } else {
        3.0 * TAU
    };
    // The sign of `x`, as the library's `%`; a negative remainder is taken a turn up.
    let r = (ax - turns).copysign(x);
    if r < 0.0 {
        r + TAU
    } else {
        r
    }
}

/// The beams of one scan as bearings in the world: beam `i` at `first + i · step`.
struct Fan {
    /// Beam 0's bearing: the heading less half the field of view, as it comes (not wrapped).
    first: f64,
    step: f64,
    n: usize,
    /// Beyond the last beam's bearing from the first, by more than a quotient's rounding.
    past: f64,
}

impl Fan {
    /// The beams whose bearing is within `[from, from + span]` (span ≥ 0), widened by more
    /// than [`bearing`]'s error so that a beam on an end is never lost (the exact test
    /// decides): up to three runs of beam indices, some empty.
    #[inline(always)]
    fn runs(&self, from: f64, span: f64) -> [std::ops::Range<usize>; 3] {
        let tau = std::f64::consts::TAU;
        let hair = 5.0 * BEARING_ERROR;
        let lo = rem_tau(from - self.first) - hair;
        let hi = lo + span + 2.0 * hair;
        // The interval, and its copies a turn either way: bearings are in [0, fov], fov ≤ 2π.
        // A copy that ends below 0, or starts past the last beam by more than the rounding of
        // a quotient, holds no beam: passed over without dividing.
        let mut runs = [0..0, 0..0, 0..0];
        for (run, shift) in runs.iter_mut().zip([-tau, 0.0, tau]) {
            if hi + shift < 0.0 || lo + shift > self.past {
                continue;
            }
            let (a, b) = (((lo + shift) / self.step).ceil(), ((hi + shift) / self.step).floor());
            let (a, b) = (a.max(0.0), b.min((self.n - 1) as f64));
            if a <= b {
                *run = a as i64 as usize..b as i64 as usize + 1;
            }
        }
        runs
    }
}

impl Bucket {
    /// The distance from `o` to the bucket's box (0 inside it).
    #[inline(always)]
    fn distance(&self, o: [f64; 2]) -> f64 {
        let gx = (self.bounds[0] - o[0]).max(o[0] - self.bounds[2]).max(0.0);
        let gy = (self.bounds[1] - o[1]).max(o[1] - self.bounds[3]).max(0.0);
        (gx * gx + gy * gy).sqrt()
    }

    /// Whether a segment of this bucket could shorten a beam of `best` (the ranges so far of
    /// the beams of `fan`) from `o`: not when every beam that could meet the bucket's box
    /// already reads less than the box's distance, by [`CULL_MARGIN_M`]. The box's bearings
    /// are widened by twice [`BEARING_ERROR`] more than a segment's, so that its beams
    /// include those of every segment in it; a bucket passed over holds only segments whose
    /// every exact test would have failed on `t < best`.
    #[inline(always)]
    fn may_shorten(&self, o: [f64; 2], fan: &Fan, best: &[f64]) -> bool {
        let below = self.distance(o) - CULL_MARGIN_M;
        let [x0, y0] = [self.bounds[0] - o[0], self.bounds[1] - o[1]];
        let [x1, y1] = [self.bounds[2] - o[0], self.bounds[3] - o[1]];
        // Where the box is from `o`, on each axis: ahead of it, behind it, or across it.
        let side = |lo: f64, hi: f64| {
            if lo > 0.0 {
                Ordering::Greater
            } else if hi < 0.0 {
                Ordering::Less
            } else {
                Ordering::Equal
            }
        };
        // The corners that bound the box's bearings from `o`, clockwise-most then
        // counter-clockwise-most (a box around `o` is seen by every beam).
        use Ordering::{Equal as Across, Greater as Ahead, Less as Behind};
        let (cw, ccw) = match (side(x0, x1), side(y0, y1)) {
            (Across, Across) => return true,
            (Ahead, Across) => ([x0, y0], [x0, y1]),
            (Behind, Across) => ([x1, y1], [x1, y0]),
            (Across, Ahead) => ([x1, y0], [x0, y0]),
            (Across, Behind) => ([x0, y1], [x1, y1]),
            (Ahead, Ahead) => ([x1, y0], [x0, y1]),
            (Behind, Ahead) => ([x1, y1], [x0, y0]),
            (Behind, Behind) => ([x0, y1], [x1, y0]),
            (Ahead, Behind) => ([x0, y0], [x1, y1]),
        };
        let from = bearing(cw[1], cw[0]);
        // Less than a half turn; across the ±π cut, a turn less; below 0 only by the
        // bearings' error.
        let span = bearing(ccw[1], ccw[0]) - from;
        let span = if span < -1.0 { span + std::f64::consts::TAU } else { span.max(0.0) };
        let wider = 2.0 * BEARING_ERROR;
        let runs = fan.runs(from - wider, span + 2.0 * wider);
        runs.into_iter().any(|run| best[run].iter().any(|&r| r > below))
    }
}

/// One scan with a lidar of `spec` (see [`Lidar::scan`]); build a [`Lidar`] once to scan
/// many times.
pub fn scan(spec: &LidarSpec, scene: &Scene, me: &Place, key: NoiseKey, out: &mut Vec<f32>) {
    Lidar::new(*spec).scan(scene, me, key, out)
}

#[cfg(test)]
mod tests;
