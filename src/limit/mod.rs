//! The limit lap: a quasi-steady-state (QSS) lap-time simulation of this car on a track, as
//! racing engineers use it to know what a lap could be.
//!
//! - The line: the fastest of the lines between the minimum-curvature line (the progress
//!   NMPC's) and the shortest path ([`RacingLine::compromise`], Heilmeier et al. 2019), over
//!   the grid [`LINE_LAMBDAS`] of the length term's weight, the car's centre kept
//!   [`LimitCar::margin_m`] inside the edges; its curvature at each sample from the circle
//!   through that sample and its two neighbours. This car is limited by its drivetrain more
//!   than by its grip, so a shorter path can pay more than a larger radius.
//! - The speed limit at each sample: the fastest steady state of eq. (4) on a circle of that
//!   curvature within the tyres' grip, the steering lock and the drivetrain ([`Envelope`]).
//! - Forward pass at full duty, backward pass coasting (the paper's duty is in [0, 1]; the
//!   plant's negative duty is a walking-pace reverse gear, not a brake), each integrated over
//!   every segment in `v²` by one RK4 step with the segment's larger curvature, and capped by
//!   the speed limit at every sample; the profile is the smaller of the two.
//! - Closed: both passes start at the sample with the lowest speed limit, where the car is at
//!   that limit (accelerating and coasting never take it below its start), so the profile is
//!   periodic without iterating.
//!
//! What QSS leaves out: the transients. The car is assumed in the steady state of each point
//! at once, so the yaw and sideslip dynamics between corners, the actuators' lags and the
//! steering's rate limits are not in it, and neither is the time a controller would need to
//! reach the line. A real car on eq. (4) may beat it a little where a transient lets the
//! tyres give more than their steady state (a car turning in), and is slower wherever it is
//! not at the limit.

mod envelope;

pub use envelope::{Binding, Corner, Envelope};

use crate::control::nmpc::progress_line::RacingLine;
use crate::model::VehicleParams;
use crate::track::Track;

/// The car the limit lap is of.
#[derive(Debug, Clone, Copy)]
pub struct LimitCar {
    pub vehicle: VehicleParams,
    /// The steering lock (rad): the rules' stop.
    pub max_steer_rad: f64,
    /// How far inside the track's edges the line keeps the car's centre (m).
    pub margin_m: f64,
}

impl LimitCar {
    /// The radius of the circle that holds the 0.40 × 0.25 m body at any heading (the NMPC's
    /// R_c): a centre this far inside keeps every corner of the body on the track.
    pub const MARGIN_M: f64 = 0.24;

    /// The car of `vehicle` with the steering lock `max_steer_rad` and the default margin.
    pub fn new(vehicle: VehicleParams, max_steer_rad: f64) -> Self {
        Self { vehicle, max_steer_rad, margin_m: Self::MARGIN_M }
    }
}

/// Centre-line samples per sample of the minimum-curvature line (the progress NMPC's).
pub const LINE_EVERY: usize = 5;

/// The length term's weights tried for the limit lap's line, as λ (1/m²) in w = λ·ds²: a metre
/// of line weighs as much as a metre bent at κ = √λ. 0 is the minimum-curvature line; at 100
/// a bend of 0.1 m radius costs no more than its length, so the line is all but the shortest
/// path within the bounds. On the paper's tracks λ = 0.3 wins (README).
pub const LINE_LAMBDAS: [f64; 10] = [0.0, 0.01, 0.03, 0.1, 0.3, 1.0, 3.0, 10.0, 30.0, 100.0];

/// Why there is no limit lap.
#[derive(Debug, Clone, PartialEq)]
pub enum LimitError {
    /// Fewer than three samples.
    TooShort(usize),
    /// A sample's curvature is beyond the steering lock even at walking pace.
    TooTight { sample: usize, s_m: f64, kappa: f64, kappa_lock: f64 },
}

impl std::fmt::Display for LimitError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            LimitError::TooShort(n) => write!(f, "a line needs at least 3 samples (got {n})"),
            LimitError::TooTight { sample, s_m, kappa, kappa_lock } => write!(
                f,
                "the line's curvature {kappa:.3} 1/m at sample {sample} (s = {s_m:.2} m) is \
                 beyond the steering lock's {kappa_lock:.3} 1/m: the car cannot follow it"
            ),
        }
    }
}

impl std::error::Error for LimitError {}

/// A speed profile along a line.
#[derive(Debug, Clone)]
pub struct LimitLap {
    pub points: Vec<[f64; 2]>,
    /// Arc length at each sample (m), from sample 0.
    pub s: Vec<f64>,
    /// Signed curvature at each sample (1/m, positive to the left).
    pub kappa: Vec<f64>,
    /// The speed limit at each sample and what sets it.
    pub v_limit: Vec<f64>,
    pub binding: Vec<Binding>,
    /// The profile (m/s).
    pub v: Vec<f64>,
    /// Length of the line (m): closed, back to sample 0; open, to the last sample.
    pub length_m: f64,
    /// The length term's λ (1/m², [`LINE_LAMBDAS`]) of the track's line this lap is on; none
    /// for a line given as points.
    pub line_lambda: Option<f64>,
    /// Time along the line (s).
    pub time_s: f64,
}

impl LimitLap {
    /// The limit lap of `car` on `track`: the fastest lap over the lines of [`LINE_LAMBDAS`]
    /// (the first of equal ones). An error only if no line has a lap (the first line's error).
    pub fn of_track(track: &Track, car: &LimitCar) -> Result<LimitLap, LimitError> {
        let mut best: Option<LimitLap> = None;
        let mut first_err = None;
        for lambda in LINE_LAMBDAS {
            match Self::of_line(track, car, lambda) {
                Ok(lap) if best.as_ref().is_none_or(|b| lap.time_s < b.time_s) => best = Some(lap),
                Ok(_) => {}
                Err(e) => {
                    first_err.get_or_insert(e);
                }
            }
        }
        best.ok_or_else(|| first_err.unwrap_or(LimitError::TooShort(0)))
    }

    /// The limit lap of `car` on `track`'s minimum-curvature line (λ = 0, the progress
    /// NMPC's line).
    pub fn of_min_curvature_line(track: &Track, car: &LimitCar) -> Result<LimitLap, LimitError> {
        Self::of_line(track, car, 0.0)
    }

    /// The limit lap of `car` on `track`'s line with the length term's weight λ (1/m²).
    pub fn of_line(track: &Track, car: &LimitCar, lambda: f64) -> Result<LimitLap, LimitError> {
        let m = (track.len() / LINE_EVERY).max(3);
        let ds = track.length() / m as f64;
        let line = RacingLine::compromise(track, car.margin_m, LINE_EVERY, lambda * ds * ds);
        let points: Vec<[f64; 2]> = (0..line.len()).map(|j| line.sample(j).0).collect();
        let mut lap = Self::closed(&points, car)?;
        lap.line_lambda = Some(lambda);
        Ok(lap)
    }

    /// The limit lap of `car` on the track's centre line (for comparison: no line chosen).
    pub fn of_centre_line(track: &Track, car: &LimitCar) -> Result<LimitLap, LimitError> {
        let points: Vec<[f64; 2]> = (0..track.len()).map(|i| track.point(i)).collect();
        Self::closed(&points, car)
    }

    /// The periodic profile of `car` round the closed line through `points`.
    pub fn closed(points: &[[f64; 2]], car: &LimitCar) -> Result<LimitLap, LimitError> {
        let mut lap = Self::limits(points, car, true)?;
        let env = Envelope::new(car.vehicle, car.max_steer_rad);
        let n = points.len();
        let start = (0..n).min_by(|&a, &b| lap.v_limit[a].total_cmp(&lap.v_limit[b])).unwrap_or(0);
        let ds = |i: usize| segment(points, i, (i + 1) % n);
        let kseg = |i: usize, j: usize| lap.kappa[i].abs().max(lap.kappa[j].abs());
        let mut fwd = lap.v_limit.clone();
        for step in 0..n {
            let (i, j) = ((start + step) % n, (start + step + 1) % n);
            let next = rk4_v2(fwd[i], ds(i), |v| env.accel(v, kseg(i, j)));
            fwd[j] = if j == start { fwd[j] } else { next.min(lap.v_limit[j]) };
        }
        let mut bwd = lap.v_limit.clone();
        for step in 0..n {
            let (j, i) = ((start + n - step) % n, (start + n - step - 1) % n);
            let prev = rk4_v2(bwd[j], ds(i), |v| env.brake(v, kseg(i, j)));
            bwd[i] = if i == start { bwd[i] } else { prev.min(lap.v_limit[i]) };
        }
        lap.v = fwd.iter().zip(&bwd).map(|(a, b)| a.min(*b)).collect();
        lap.time_s = (0..n).map(|i| 2.0 * ds(i) / (lap.v[i] + lap.v[(i + 1) % n])).sum();
        Ok(lap)
    }

    /// The profile of `car` along the open line through `points` from rest at the first
    /// sample, free at the last.
    pub fn standing_start(points: &[[f64; 2]], car: &LimitCar) -> Result<LimitLap, LimitError> {
        let mut lap = Self::limits(points, car, false)?;
        let env = Envelope::new(car.vehicle, car.max_steer_rad);
        let n = points.len();
        let kseg = |i: usize| lap.kappa[i].abs().max(lap.kappa[i + 1].abs());
        let mut fwd = lap.v_limit.clone();
        fwd[0] = 0.0;
        for i in 0..n - 1 {
            let next = rk4_v2(fwd[i], segment(points, i, i + 1), |v| env.accel(v, kseg(i)));
            fwd[i + 1] = next.min(lap.v_limit[i + 1]);
        }
        let mut bwd = lap.v_limit.clone();
        for i in (0..n - 1).rev() {
            let prev = rk4_v2(bwd[i + 1], segment(points, i, i + 1), |v| env.brake(v, kseg(i)));
            bwd[i] = prev.min(lap.v_limit[i]);
        }
        lap.v = fwd.iter().zip(&bwd).map(|(a, b)| a.min(*b)).collect();
        lap.time_s =
            (0..n - 1).map(|i| 2.0 * segment(points, i, i + 1) / (lap.v[i] + lap.v[i + 1])).sum();
        Ok(lap)
    }

    /// Samples, arc lengths, curvatures and speed limits; the profile left to the passes.
    fn limits(points: &[[f64; 2]], car: &LimitCar, closed: bool) -> Result<LimitLap, LimitError> {
        let n = points.len();
        if n < 3 {
            return Err(LimitError::TooShort(n));
        }
        let env = Envelope::new(car.vehicle, car.max_steer_rad);
        let mut s = vec![0.0; n];
        for i in 1..n {
            s[i] = s[i - 1] + segment(points, i - 1, i);
        }
        let length_m = if closed { s[n - 1] + segment(points, n - 1, 0) } else { s[n - 1] };
        let kappa: Vec<f64> = (0..n)
            .map(|i| match (closed, i) {
                (false, 0) => menger(points[0], points[1], points[2]),
                (false, i) if i == n - 1 => menger(points[n - 3], points[n - 2], points[n - 1]),
                _ => menger(points[(i + n - 1) % n], points[i], points[(i + 1) % n]),
            })
            .collect();
        let (mut v_limit, mut binding) = (Vec::with_capacity(n), Vec::with_capacity(n));
        for (i, &k) in kappa.iter().enumerate() {
            let (v, b) = env.v_max(k);
            if v <= 0.0 {
                let kappa_lock = env.kappa_lock();
                return Err(LimitError::TooTight { sample: i, s_m: s[i], kappa: k, kappa_lock });
            }
            v_limit.push(v);
            binding.push(b);
        }
        Ok(LimitLap {
            points: points.to_vec(),
            s,
            kappa,
            v_limit,
            binding,
            v: Vec::new(),
            length_m,
            line_lambda: None,
            time_s: 0.0,
        })
    }

    /// The share of the line's length where the profile is at each sample's limit (within
    /// 0.1 %), by what sets it: `[grip, lock, drivetrain]`.
    pub fn at_limit_share(&self) -> [f64; 3] {
        let n = self.points.len();
        let mut out = [0.0; 3];
        for i in 0..n {
            if self.v[i] >= 0.999 * self.v_limit[i] {
                let len =
                    if i + 1 < n { self.s[i + 1] - self.s[i] } else { self.length_m - self.s[i] };
                out[self.binding[i] as usize] += len / self.length_m;
            }
        }
        out
    }

    /// Lowest and highest speed of the profile (m/s).
    pub fn speed_range(&self) -> (f64, f64) {
        let lo = self.v.iter().copied().fold(f64::INFINITY, f64::min);
        let hi = self.v.iter().copied().fold(0.0, f64::max);
        (lo, hi)
    }
}

fn segment(points: &[[f64; 2]], i: usize, j: usize) -> f64 {
    (points[j][0] - points[i][0]).hypot(points[j][1] - points[i][1])
}

/// The signed curvature of the circle through `a`, `b`, `c` (positive turning left).
fn menger(a: [f64; 2], b: [f64; 2], c: [f64; 2]) -> f64 {
    let cross = (b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0]);
    let (ab, bc, ca) = (
        (b[0] - a[0]).hypot(b[1] - a[1]),
        (c[0] - b[0]).hypot(c[1] - b[1]),
        (a[0] - c[0]).hypot(a[1] - c[1]),
    );
    2.0 * cross / (ab * bc * ca)
}

/// The speed after `ds` (m) from `v` under the acceleration `a(v)`: one RK4 step of
/// `d(v²)/ds = 2 a(v)`.
fn rk4_v2(v: f64, ds: f64, a: impl Fn(f64) -> f64) -> f64 {
    let f = |u: f64| 2.0 * a(u.max(0.0).sqrt());
    let u = v * v;
    let k1 = f(u);
    let k2 = f(u + 0.5 * ds * k1);
    let k3 = f(u + 0.5 * ds * k2);
    let k4 = f(u + ds * k3);
    (u + ds / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)).max(0.0).sqrt()
}

#[cfg(test)]
mod tests;
