//! The geometric baseline: pure pursuit of the centre line, with a speed target from the
//! curvature ahead. It knows the track but not the obstacles, and no model beyond the
//! wheelbase and the drivetrain's steady state — what the NMPC is measured against.
//!
//! - Steering: the arc from the **rear axle**, tangent to the car's heading, through the
//!   centre-line point a lookahead `ℓ` ahead (along the line from the rear axle's projection).
//!   For the kinematic bicycle that arc has curvature `2 sin α / l` (`α` the target's bearing,
//!   `l` its distance, `ℓ` on the line), so `δ = atan(2 (lf + lr) sin α / l)`. The rear axle,
//!   not the CoG, is where the kinematic bicycle's path curvature is `tan δ / (lf + lr)`.
//! - Speed: `v_ref = min(v_max, sqrt(a_lat_max / max |κ|))` over the preview window ahead, so
//!   the car is slow before a bend, not in it.
//! - Throttle: the duty that holds `v_ref` in steady state — eq. (3) at both axles, as eq. (4)
//!   applies it, `2 ((Cm1 − Cm2 v) d − Cm3 − Cm4 v²) = 0` — plus a proportional correction.

use std::f64::consts::FRAC_PI_2;
use std::f64::consts::FRAC_PI_6;
use std::sync::Arc;

use serde::{Deserialize, Serialize};

use crate::model::{Input, State, VehicleParams, PHI, PX, PY, VX};
use crate::track::Track;

/// Pure-pursuit tuning. Every field has a default; unknown keys are an error.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PurePursuitTuning {
    /// Lookahead at standstill (m).
    pub lookahead_min_m: f64,
    /// Growth of the lookahead with speed (s): `ℓ = clamp(min + gain · vx, min, max)`. Longer
    /// is smoother but cuts bends more: on the paper's tracks 0.3 s put the car 1.24 m off the
    /// line, 0.15 s 0.65 m, with no weaving down to 0.
    pub lookahead_gain_s: f64,
    /// Longest lookahead (m).
    pub lookahead_max_m: f64,
    /// Top speed target (m/s); the car's own top speed is about 4.9 m/s.
    pub v_max: f64,
    /// Lateral acceleration allowed in bends (m/s²). The tyres give about 7 m/s² before the
    /// front axle saturates; 3.5 keeps a margin for the entry transients of pure pursuit.
    pub a_lat_max: f64,
    /// How far ahead the curvature is scanned for the speed target (m): at least the distance
    /// needed to brake from v_max to a bend's speed (about 1.5 m from 4.5 to 3 m/s at d = 0).
    pub preview_m: f64,
    /// Duty per m/s of speed error.
    pub speed_gain: f64,
    /// Steering limit (rad).
    pub delta_max: f64,
}

impl Default for PurePursuitTuning {
    fn default() -> Self {
        Self {
            lookahead_min_m: 1.0,
            lookahead_gain_s: 0.15,
            lookahead_max_m: 2.5,
            v_max: 4.5,
            a_lat_max: 3.5,
            preview_m: 4.0,
            speed_gain: 0.5,
            delta_max: FRAC_PI_6,
        }
    }
}

impl PurePursuitTuning {
    /// Checks every field; on failure names the field (as the TOML key) and what is wrong.
    pub fn validate(&self) -> Result<(), (&'static str, String)> {
        let fields = [
            ("lookahead_min_m", self.lookahead_min_m),
            ("lookahead_gain_s", self.lookahead_gain_s),
            ("lookahead_max_m", self.lookahead_max_m),
            ("v_max", self.v_max),
            ("a_lat_max", self.a_lat_max),
            ("preview_m", self.preview_m),
            ("speed_gain", self.speed_gain),
            ("delta_max", self.delta_max),
        ];
        for (name, v) in fields {
            if !v.is_finite() {
                return Err((name, format!("must be a finite number (got {v})")));
            }
        }
        let positive = [
            ("lookahead_min_m", self.lookahead_min_m),
            ("v_max", self.v_max),
            ("a_lat_max", self.a_lat_max),
        ];
        for (name, v) in positive {
            if v <= 0.0 {
                return Err((name, format!("must be > 0 (got {v})")));
            }
        }
        let non_negative = [
            ("lookahead_gain_s", self.lookahead_gain_s),
            ("preview_m", self.preview_m),
            ("speed_gain", self.speed_gain),
        ];
        for (name, v) in non_negative {
            if v < 0.0 {
                return Err((name, format!("must be >= 0 (got {v})")));
            }
        }
        if self.lookahead_max_m < self.lookahead_min_m {
            return Err((
                "lookahead_max_m",
                format!(
                    "must be >= lookahead_min_m = {} (got {})",
                    self.lookahead_min_m, self.lookahead_max_m
                ),
            ));
        }
        if self.delta_max <= 0.0 || self.delta_max >= FRAC_PI_2 {
            return Err((
                "delta_max",
                format!("must be in (0, pi/2) rad (got {})", self.delta_max),
            ));
        }
        Ok(())
    }
}

/// Pure pursuit of a track's centre line.
#[derive(Debug, Clone)]
pub struct PurePursuit {
    tuning: PurePursuitTuning,
    vehicle: VehicleParams,
    track: Arc<Track>,
    /// The rear axle's last nearest sample, the hint of the windowed search.
    hint: Option<usize>,
}

impl PurePursuit {
    pub fn new(tuning: PurePursuitTuning, vehicle: VehicleParams, track: Arc<Track>) -> Self {
        Self { tuning, vehicle, track, hint: None }
    }

    pub fn tuning(&self) -> &PurePursuitTuning {
        &self.tuning
    }

    /// Forgets where the car was: the next step searches the whole track.
    pub fn reset(&mut self) {
        self.hint = None;
    }

    /// The command `[d, delta]` for state `x`. A non-finite state gets `[0, 0]` (coast, wheels
    /// straight): there is nothing to pursue from nowhere.
    pub fn step(&mut self, x: &State) -> Input {
        if x.iter().any(|v| !v.is_finite()) {
            return [0.0, 0.0];
        }
        let t = &self.tuning;
        let vp = &self.vehicle;
        let track = &self.track;
        let (sphi, cphi) = x[PHI].sin_cos();
        let rear = [x[PX] - vp.lr * cphi, x[PY] - vp.lr * sphi];
        let proj = track.project(rear, self.hint);
        self.hint = Some(proj.index);

        let vx = x[VX].max(0.0);
        let lookahead = (t.lookahead_min_m + t.lookahead_gain_s * vx)
            .clamp(t.lookahead_min_m, t.lookahead_max_m);
        let target = track.point_at(proj.s + lookahead);
        let delta = steer_to(vp, t.delta_max, x[PHI], rear, target);

        let v_ref = self.speed_target(proj.s);
        let d = (self.steady_duty(v_ref) + t.speed_gain * (v_ref - vx)).clamp(0.0, 1.0);
        [d, delta]
    }

    /// `min(v_max, sqrt(a_lat_max / max |κ|))` over the preview window from arc length `s`.
    pub fn speed_target(&self, s: f64) -> f64 {
        let track = &self.track;
        let i0 = track.index_at(s);
        let n = (self.tuning.preview_m / track.spacing()).ceil() as usize + 1;
        let kappa = (i0..i0 + n).map(|i| track.curvature(i).abs()).fold(0.0_f64, f64::max);
        if kappa > 0.0 {
            self.tuning.v_max.min((self.tuning.a_lat_max / kappa).sqrt())
        } else {
            self.tuning.v_max
        }
    }

    /// The duty holding speed `v` on a straight: eq. (3) applied at both axles balances
    /// rolling resistance and drag, `(Cm1 − Cm2 v) d = Cm3 + Cm4 v²`.
    pub fn steady_duty(&self, v: f64) -> f64 {
        steady_duty(&self.vehicle, v)
    }
}

/// Pure pursuit's steering from the rear axle at `rear`, heading `phi`, to `target`, within
/// ±`delta_max`: `atan(2 (lf + lr) sin α / l)`, the arc through the target, for a target
/// ahead of the axle. A target beside or behind it is turned to at full lock, toward its side
/// (left when dead astern): the arc's formula would steer straight away from a target
/// astern, and a car at rest facing the wrong way would drive the wrong way round. Racing
/// from the grid, the target is always ahead.
pub(super) fn steer_to(
    vp: &VehicleParams,
    delta_max: f64,
    phi: f64,
    rear: [f64; 2],
    target: [f64; 2],
) -> f64 {
    let (sphi, cphi) = phi.sin_cos();
    let (dx, dy) = (target[0] - rear[0], target[1] - rear[1]);
    // The target in the body frame: bearing alpha, distance l.
    let (fwd, left) = (dx * cphi + dy * sphi, -dx * sphi + dy * cphi);
    if fwd <= 0.0 {
        return delta_max.copysign(left);
    }
    let l = fwd.hypot(left).max(1e-6);
    (2.0 * (vp.lf + vp.lr) * (left / l) / l).atan().clamp(-delta_max, delta_max)
}

/// The duty holding speed `v` on a straight for a car of parameters `p`: `(Cm1 − Cm2 v) d =
/// Cm3 + Cm4 v²`, within [0, 1] (1 where the drive cannot reach `v`).
pub fn steady_duty(p: &VehicleParams, v: f64) -> f64 {
    let drive = p.cm1 - p.cm2 * v;
    if drive <= 0.0 {
        return 1.0;
    }
    ((p.cm3 + p.cm4 * v * v) / drive).clamp(0.0, 1.0)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::{Plant, NX};
    use std::f64::consts::PI;

    const TS: f64 = 0.033;

    const T1: &str = include_str!("../../tracks/paper-track1.csv");
    const T2: &str = include_str!("../../tracks/paper-track2.csv");
    const T3: &str = include_str!("../../tracks/paper-track3.csv");

    fn track(name: &str, text: &str) -> Arc<Track> {
        Arc::new(
            Track::from_csv_str(name, text, Track::DEFAULT_SPACING).expect("paper track loads"),
        )
    }

    #[test]
    fn defaults_are_valid_and_each_bad_field_is_named() {
        let ok = PurePursuitTuning::default();
        assert_eq!(ok.validate(), Ok(()));
        type Spoil = fn(&mut PurePursuitTuning);
        let cases: [(&str, Spoil); 10] = [
            ("lookahead_min_m", |t| t.lookahead_min_m = 0.0),
            ("lookahead_gain_s", |t| t.lookahead_gain_s = -0.1),
            ("lookahead_max_m", |t| t.lookahead_max_m = 0.5),
            ("v_max", |t| t.v_max = f64::NAN),
            ("a_lat_max", |t| t.a_lat_max = -1.0),
            ("preview_m", |t| t.preview_m = f64::INFINITY),
            ("speed_gain", |t| t.speed_gain = -1.0),
            ("delta_max", |t| t.delta_max = 0.0),
            ("delta_max", |t| t.delta_max = 2.0),
            ("v_max", |t| t.v_max = 0.0),
        ];
        for (field, spoil) in cases {
            let mut t = ok.clone();
            spoil(&mut t);
            let (name, msg) = t.validate().expect_err(field);
            assert_eq!(name, field, "{msg}");
        }
    }

    #[test]
    fn tuning_reads_partial_toml_and_rejects_unknown_keys() {
        let t: PurePursuitTuning = toml::from_str("v_max = 3.0").unwrap();
        assert_eq!(t, PurePursuitTuning { v_max: 3.0, ..Default::default() });
        assert!(toml::from_str::<PurePursuitTuning>("lookahead = 2.0").is_err());
    }

    #[test]
    fn steady_duty_holds_the_speed() {
        let pp = PurePursuit::new(
            Default::default(),
            VehicleParams::default(),
            track("paper-track2", T2),
        );
        let plant = Plant::new(VehicleParams::default());
        for v in [1.0, 2.5, 4.0] {
            let d = pp.steady_duty(v);
            let x = plant.advance(&[0.0, 0.0, 0.0, v, 0.0, 0.0], &[d, 0.0], 1.0);
            assert!((x[VX] - v).abs() < 1e-6, "v={v}: d={d} drifts to {}", x[VX]);
        }
    }

    #[test]
    fn non_finite_state_coasts_straight() {
        let mut pp = PurePursuit::new(
            Default::default(),
            VehicleParams::default(),
            track("paper-track1", T1),
        );
        assert_eq!(pp.step(&[f64::NAN, 0.0, 0.0, 1.0, 0.0, 0.0]), [0.0, 0.0]);
    }

    /// Two laps from standstill at the start, closed loop with the plant at Ts.
    fn two_laps(name: &str, text: &str) -> (f64, f64) {
        let track = track(name, text);
        let vehicle = VehicleParams::default();
        let mut pp = PurePursuit::new(PurePursuitTuning::default(), vehicle, track.clone());
        let plant = Plant::new(vehicle);
        // At the start line (0, 0), heading +x, standing still.
        let mut x: State = [0.0; NX];
        let mut proj = track.project([x[PX], x[PY]], None);
        let (mut progress, mut lap1, mut max_off, mut min_v) = (0.0, None, 0.0_f64, f64::INFINITY);
        let l = track.length();
        for k in 1..=(120.0 / TS) as usize {
            let u = pp.step(&x);
            assert!(u.iter().all(|v| v.is_finite()) && (0.0..=1.0).contains(&u[0]));
            x = plant.advance(&x, &u, TS);
            let next = track.project([x[PX], x[PY]], Some(proj.index));
            progress += track.progress_delta(proj.s, next.s);
            proj = next;
            let t = k as f64 * TS;
            max_off = max_off.max(proj.lateral.abs());
            if t > 2.0 {
                min_v = min_v.min(x[VX]);
            }
            if progress >= l && lap1.is_none() {
                lap1 = Some(t);
            }
            if progress >= 2.0 * l {
                let lap1 = lap1.unwrap_or(t);
                eprintln!(
                    "{}: laps {lap1:.2} s, {:.2} s; max offset {max_off:.2} m; min speed {min_v:.2} m/s",
                    track.name(),
                    t - lap1
                );
                assert!(max_off < 1.5, "CoG {max_off} m from the centre line");
                assert!(min_v > 1.0, "slowed to {min_v} m/s");
                return (lap1, t - lap1);
            }
        }
        panic!("two laps not done in 120 s: progress {progress} of {}", 2.0 * l);
    }

    #[test]
    fn two_laps_of_paper_track1() {
        let (a, b) = two_laps("paper-track1", T1);
        assert!(a < 45.0 && b < a, "{a} {b}");
    }

    #[test]
    fn two_laps_of_paper_track2() {
        let (a, b) = two_laps("paper-track2", T2);
        assert!(a < 45.0 && b < a, "{a} {b}");
    }

    #[test]
    fn two_laps_of_paper_track3() {
        let (a, b) = two_laps("paper-track3", T3);
        assert!(a < 45.0 && b < a, "{a} {b}");
    }

    /// At rest facing back along the line (dead astern, and 17° either side of it), at points
    /// all round track 1: the target ahead on the line is behind the car, and pure pursuit
    /// turns round at full lock and drives the right way. (The arc's formula alone steers
    /// straight away from a target astern: these cars drove the wrong way round.)
    #[test]
    fn from_rest_facing_backwards_it_turns_round() {
        let track = track("paper-track1", T1);
        let vehicle = VehicleParams::default();
        let plant = Plant::new(vehicle);
        let samples = track.len();
        for k in 0..8 {
            for off in [PI, PI - 0.3, 0.3 - PI] {
                let i = k * samples / 8;
                let p = track.point(i);
                let mut x: State = [p[0], p[1], track.heading(i) + off, 0.0, 0.0, 0.0];
                let mut pp = PurePursuit::new(PurePursuitTuning::default(), vehicle, track.clone());
                let mut proj = track.project(p, Some(i));
                let mut progress = 0.0;
                for _ in 0..(10.0 / TS) as usize {
                    x = plant.advance(&x, &pp.step(&x), TS);
                    let next = track.project([x[PX], x[PY]], Some(proj.index));
                    progress += track.progress_delta(proj.s, next.s);
                    proj = next;
                }
                assert!(progress > 10.0, "sample {i}, {off:.2} rad off: progress {progress:.1} m");
            }
        }
    }

    #[test]
    fn a_target_behind_the_axle_is_turned_to_at_full_lock() {
        let vp = VehicleParams::default();
        let dm = 0.35;
        assert_eq!(steer_to(&vp, dm, 0.0, [0.0, 0.0], [-1.0, 0.0]), dm, "dead astern: left");
        assert_eq!(steer_to(&vp, dm, 0.0, [0.0, 0.0], [-1.0, -0.1]), -dm);
        assert_eq!(steer_to(&vp, dm, 0.0, [0.0, 0.0], [0.0, 1.0]), dm, "abeam");
        let ahead = steer_to(&vp, dm, 0.0, [0.0, 0.0], [2.0, 0.2]);
        assert!(ahead > 0.0 && ahead < dm, "{ahead}");
    }
}
