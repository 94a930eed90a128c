//! Follow the gap, disparity-extender flavour: the F1TENTH reactive baseline. It drives on its
//! lidar scan and its own speed alone — no track, no map, no position, no list of obstacles —
//! what a car without localisation can do.
//!
//! Each step, on the scan's ranges (the "disparity extender" of the F1TENTH races, a flavour
//! of follow the gap where the gap is whatever the car's whole width fits through):
//! 1. **Clean**: a range that is not a number reads 0 (unknown is near); ranges are clamped to
//!    `[0, range]`.
//! 2. **Extend the disparities**: where two neighbouring beams differ by more than
//!    `disparity_m`, the edge of something nearer is there. Its range is written over the
//!    beams on the farther side that pass within the car's half-width plus `margin_m` of the
//!    edge, `asin((w/2 + margin) / r)` of bearing: any direction left reading far is one the
//!    whole car, not only its centre line, passes the edge in.
//! 3. **Target**: within `±window_rad` of the heading, the farthest extended range; of the
//!    beams within `tie_m` of it, the middle of the widest run (the open end of a straight
//!    reads the lidar's range over many beams).
//! 4. **Steer**: `δ = steer_gain · θ` for the target's bearing `θ`, within `±delta_max`; and not
//!    towards a side where something is within `side_m` of the car's flank (the disparity
//!    extender's side check: a wall alongside makes no disparity, it is continuous, but the
//!    car can still clip it by turning into it).
//! 5. **Speed**: `f`, how far straight ahead the car's band (half-width plus margin) is clear;
//!    `v_ref = min(v_max, √(2 a_brake (f − stop_m)), √(a_lat_max (lf + lr) / tan|δ|))`, at least
//!    `v_min`: slow where the way ahead is short or the wheels are turned hard. The duty is
//!    the one holding `v_ref` in steady state plus a proportional correction on `vx`, as pure
//!    pursuit's.

use std::f64::consts::{FRAC_PI_2, FRAC_PI_6, PI};

use serde::{Deserialize, Serialize};

use super::pure_pursuit::steady_duty;
use super::scan::ScanView;
use crate::model::{Input, VehicleParams};

/// Follow-the-gap tuning. Every field has a default; unknown keys are an error.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FollowTheGapTuning {
    /// Half of the field the target is chosen in, either side of the heading (rad): π/2, the
    /// half plane ahead, so that the car never picks a way back.
    pub window_rad: f64,
    /// Half of the car's width (m): 0.125 for the 0.25 m body.
    pub half_width_m: f64,
    /// Half of the car's length (m), for the side check's flank: 0.20 for the 0.40 m body.
    pub half_length_m: f64,
    /// Clearance kept beyond the half-width, at every disparity and in the band ahead (m).
    /// On the paper's tracks with their obstacles 0.25 left the body at least 0.24 m from the
    /// edges and 0.15 m from the obstacles; 0.1 laps faster but passes within 0.06 m.
    pub margin_m: f64,
    /// Jump between neighbouring ranges that marks an edge (m).
    pub disparity_m: f64,
    /// Ranges within this of the farthest are as far (m): the target is the middle of the
    /// widest run of them.
    pub tie_m: f64,
    /// Steering per radian of the target's bearing. Below 1 the car lags the farthest point,
    /// which in a bend lies along the inside wall: at 1 it hugs that wall (0.09 m from it on
    /// the paper's tracks, held off by the side check), at 0.4 it keeps 0.24 m.
    pub steer_gain: f64,
    /// Steering limit (rad): the rules' stop, π/6 by default.
    pub delta_max: f64,
    /// No steering towards a side that has something closer than this to the flank (m); 0
    /// turns the side check off.
    pub side_m: f64,
    /// Top speed target (m/s); the car's own top speed is about 4.9 m/s. Pure pursuit's 4.5.
    pub v_max: f64,
    /// Lowest speed target (m/s), so that a car facing a wall still creeps round it.
    pub v_min: f64,
    /// Deceleration the speed target counts on to stop short of what is ahead (m/s²). The
    /// car only coasts (`d ≥ 0`): drag and rolling resistance give about 2 m/s² at 1.5 m/s.
    pub a_brake: f64,
    /// Room left in front when stopped (m).
    pub stop_m: f64,
    /// Lateral acceleration allowed for the steering angle commanded (m/s²), on the kinematic
    /// bicycle's curvature `tan δ / (lf + lr)`.
    pub a_lat_max: f64,
    /// Duty per m/s of speed error.
    pub speed_gain: f64,
}

impl Default for FollowTheGapTuning {
    fn default() -> Self {
        Self {
            window_rad: FRAC_PI_2,
            half_width_m: 0.125,
            half_length_m: 0.2,
            margin_m: 0.25,
            disparity_m: 0.3,
            tie_m: 0.1,
            steer_gain: 0.4,
            delta_max: FRAC_PI_6,
            side_m: 0.1,
            v_max: 4.5,
            v_min: 1.0,
            a_brake: 2.0,
            stop_m: 0.5,
            a_lat_max: 4.0,
            speed_gain: 0.5,
        }
    }
}

impl FollowTheGapTuning {
    /// Checks every field; on failure names the field (as the TOML key) and what is wrong.
    pub fn validate(&self) -> Result<(), (&'static str, String)> {
        let positive = [
            ("window_rad", self.window_rad),
            ("half_width_m", self.half_width_m),
            ("disparity_m", self.disparity_m),
            ("steer_gain", self.steer_gain),
            ("delta_max", self.delta_max),
            ("v_max", self.v_max),
            ("a_brake", self.a_brake),
            ("a_lat_max", self.a_lat_max),
        ];
        let non_negative = [
            ("half_length_m", self.half_length_m),
            ("margin_m", self.margin_m),
            ("tie_m", self.tie_m),
            ("side_m", self.side_m),
            ("v_min", self.v_min),
            ("stop_m", self.stop_m),
            ("speed_gain", self.speed_gain),
        ];
        for (name, v) in positive.iter().chain(&non_negative) {
            if !v.is_finite() {
                return Err((name, format!("must be a finite number (got {v})")));
            }
        }
        for (name, v) in positive {
            if v <= 0.0 {
                return Err((name, format!("must be > 0 (got {v})")));
            }
        }
        for (name, v) in non_negative {
            if v < 0.0 {
                return Err((name, format!("must be >= 0 (got {v})")));
            }
        }
        if self.window_rad > PI {
            return Err(("window_rad", format!("must be at most pi (got {})", self.window_rad)));
        }
        if self.delta_max >= FRAC_PI_2 {
            return Err(("delta_max", format!("must be below pi/2 rad (got {})", self.delta_max)));
        }
        if self.v_min > self.v_max {
            return Err((
                "v_min",
                format!("must be <= v_max = {} (got {})", self.v_max, self.v_min),
            ));
        }
        Ok(())
    }
}

/// What the last step chose, for tests and figures.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Choice {
    /// The target beam.
    pub beam: usize,
    /// Its bearing from the heading (rad) and its extended range (m).
    pub bearing_rad: f64,
    pub range_m: f64,
    /// How far ahead the car's band is clear (m).
    pub free_m: f64,
    /// The speed target (m/s).
    pub v_ref: f64,
}

/// The follow-the-gap controller: its tuning, the model's drivetrain for the duty, and the
/// scratch of one step.
#[derive(Debug, Clone)]
pub struct FollowTheGap {
    tuning: FollowTheGapTuning,
    vehicle: VehicleParams,
    /// The cleaned ranges, and the same after the disparities' extension (reused).
    clean: Vec<f32>,
    extended: Vec<f32>,
    last: Option<Choice>,
}

impl FollowTheGap {
    pub fn new(tuning: FollowTheGapTuning, vehicle: VehicleParams) -> Self {
        Self { tuning, vehicle, clean: Vec::new(), extended: Vec::new(), last: None }
    }

    pub fn tuning(&self) -> &FollowTheGapTuning {
        &self.tuning
    }

    /// What the last step with a scan chose (none before, or after a step without one).
    pub fn choice(&self) -> Option<Choice> {
        self.last
    }

    /// The last scan's ranges after the disparities' extension.
    pub fn extended(&self) -> &[f32] {
        &self.extended
    }

    /// The command `[d, delta]` from a scan and the car's own speed `vx`. Without a scan (or
    /// with one of fewer than two beams, or a non-finite layout) it coasts, wheels straight.
    pub fn step(&mut self, scan: Option<&ScanView>, vx: f64) -> Input {
        self.last = None;
        let Some(scan) = scan.filter(|s| usable(s)) else { return [0.0, 0.0] };
        let t = &self.tuning;
        let reach = t.half_width_m + t.margin_m;
        let range = scan.range_m as f32;
        self.clean.clear();
        self.clean.extend(scan.ranges.iter().map(|&r| {
            if r.is_nan() {
                0.0
            } else {
                r.clamp(0.0, range)
            }
        }));
        extend_disparities(scan, &self.clean, reach, t.disparity_m, &mut self.extended);

        let Some(beam) = target(scan, &self.extended, t.window_rad, t.tie_m) else {
            return [0.0, 0.0];
        };
        let bearing = scan.angle(beam);
        let mut delta = (t.steer_gain * bearing).clamp(-t.delta_max, t.delta_max);
        if t.side_m > 0.0 && delta != 0.0 {
            let side = delta.signum();
            if flank_gap(scan, &self.clean, side, t.half_length_m) < t.half_width_m + t.side_m {
                delta = 0.0;
            }
        }

        let free = free_ahead(scan, &self.clean, reach);
        let vp = &self.vehicle;
        let v_stop = (2.0 * t.a_brake * (free - t.stop_m).max(0.0)).sqrt();
        let kappa = delta.abs().tan() / (vp.lf + vp.lr);
        let v_turn = if kappa > 0.0 { (t.a_lat_max / kappa).sqrt() } else { f64::INFINITY };
        let v_ref = t.v_max.min(v_stop).min(v_turn).max(t.v_min);
        let vx = if vx.is_finite() { vx.max(0.0) } else { 0.0 };
        let d = (steady_duty(vp, v_ref) + t.speed_gain * (v_ref - vx)).clamp(0.0, 1.0);
        let range_m = f64::from(self.extended[beam]);
        self.last = Some(Choice { beam, bearing_rad: bearing, range_m, free_m: free, v_ref });
        [d, delta]
    }
}

/// A scan a step can read: two beams or more, a finite layout, a positive step and range.
fn usable(s: &ScanView) -> bool {
    s.ranges.len() >= 2
        && s.angle_min_rad.is_finite()
        && s.angle_step_rad.is_finite()
        && s.angle_step_rad > 0.0
        && s.range_m.is_finite()
        && s.range_m > 0.0
        && s.mount_m.is_finite()
}

/// Writes `clean` into `out` with every disparity extended: at each jump of more than
/// `disparity` between neighbours, the nearer range over the beams of the farther side within
/// `asin(reach / near)` of the edge. The jumps are read from `clean`, never from what an
/// extension already wrote, so that one extension does not start another.
fn extend_disparities(
    scan: &ScanView,
    clean: &[f32],
    reach: f64,
    disparity: f64,
    out: &mut Vec<f32>,
) {
    out.clear();
    out.extend_from_slice(clean);
    let n = clean.len();
    for i in 0..n - 1 {
        let (a, b) = (clean[i], clean[i + 1]);
        if f64::from((a - b).abs()) <= disparity {
            continue;
        }
        let near = a.min(b);
        let half =
            if f64::from(near) <= reach { FRAC_PI_2 } else { (reach / f64::from(near)).asin() };
        let k = (half / scan.angle_step_rad).ceil() as usize;
        if k == 0 {
            continue;
        }
        let span = if b > a { i + 1..=(i + k).min(n - 1) } else { i.saturating_sub(k - 1)..=i };
        for r in &mut out[span] {
            *r = r.min(near);
        }
    }
}

/// The target beam within `±window` of the heading: the middle of the widest run of beams
/// within `tie` of the farthest extended range. None when no beam is in the window.
fn target(scan: &ScanView, ranges: &[f32], window: f64, tie: f64) -> Option<usize> {
    let last = ranges.len() - 1;
    let lo = ((-window - scan.angle_min_rad) / scan.angle_step_rad).ceil().max(0.0);
    let hi = ((window - scan.angle_min_rad) / scan.angle_step_rad).floor().min(last as f64);
    if lo > hi {
        return None;
    }
    let (lo, hi) = (lo as usize, hi as usize);
    let far = ranges[lo..=hi].iter().copied().fold(f32::NEG_INFINITY, f32::max);
    let level = f64::from(far) - tie;
    // The widest run of beams at or above `level` (the first of equals): (first, length).
    let (mut best, mut start) = ((lo, 0), None);
    for (i, &r) in ranges.iter().enumerate().take(hi + 1).skip(lo) {
        if f64::from(r) >= level {
            let first = *start.get_or_insert(i);
            if i + 1 - first > best.1 {
                best = (first, i + 1 - first);
            }
        } else {
            start = None;
        }
    }
    Some(best.0 + best.1.saturating_sub(1) / 2)
}

/// How far ahead the band `±reach` either side of the car's axis is clear, from the lidar (m).
fn free_ahead(scan: &ScanView, ranges: &[f32], reach: f64) -> f64 {
    let mut free = scan.range_m;
    for (i, &r) in ranges.iter().enumerate() {
        let (s, c) = scan.angle(i).sin_cos();
        let (x, y) = (f64::from(r) * c, f64::from(r) * s);
        if x > 0.0 && y.abs() <= reach {
            free = free.min(x);
        }
    }
    free
}

/// The nearest lateral distance from the car's axis to a return beside its body on side `side`
/// (+1 left, −1 right): a point within `half_length` of the centre of gravity along the axis.
fn flank_gap(scan: &ScanView, ranges: &[f32], side: f64, half_length: f64) -> f64 {
    let mut gap = f64::INFINITY;
    for (i, &r) in ranges.iter().enumerate() {
        let (s, c) = scan.angle(i).sin_cos();
        let (x, y) = (scan.mount_m + f64::from(r) * c, f64::from(r) * s);
        if x.abs() <= half_length && y * side > 0.0 {
            gap = gap.min(y.abs());
        }
    }
    gap
}

#[cfg(test)]
mod tests;
