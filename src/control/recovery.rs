//! Getting going again: a car at rest facing the wrong way, or stalled, is driven back onto
//! the centre line by pure pursuit at a walking pace, and handed back to its controller once
//! it is moving along the line.
//!
//! The NMPC of the paper solves for a reference point ahead along the centre line. From rest
//! with the line behind the car, or with that point across the infield of a hairpin, its
//! optimum is to stay put: no input moves the car toward the point without leaving the
//! corridor first, so the solver holds it still and the car is retired `stuck`. Recovery
//! takes over when the car is slow and either
//! - faces more than [`ENTER_OFF_RAD`] away from the centre line's direction, or
//! - has stood still (below [`STILL_MPS`]) for [`STALL_S`],
//!
//! and gives the car back when it is faster than [`EXIT_MPS`] and within [`EXIT_OFF_RAD`]
//! of the line's direction. While it drives, the racing controller's warm start is dropped
//! (see [`super::NmpcController`]), so that the first solve after starts afresh.
//!
//! A car racing from the grid never meets either condition: it starts facing along the line
//! and moves at its first step, so the races of the paper are not touched.

use std::sync::Arc;

use crate::model::{Input, State, VehicleParams, PHI, PX, PY, VX};
use crate::track::Track;

use super::pure_pursuit::{steady_duty, steer_to, PurePursuitTuning};

/// Slower than this (m/s), a car facing away from the line is recovered.
pub const SLOW_MPS: f64 = 0.5;
/// Heading off the line's direction (rad) that starts a recovery of a slow car: 60°.
pub const ENTER_OFF_RAD: f64 = std::f64::consts::FRAC_PI_3;
/// Below this speed (m/s) a car is standing still.
pub const STILL_MPS: f64 = 0.05;
/// Standing still this long (s) starts a recovery, whatever the heading.
pub const STALL_S: f64 = 1.0;
/// Speed (m/s) and heading off the line (rad, 20°) at which the car is handed back.
pub const EXIT_MPS: f64 = 1.0;
pub const EXIT_OFF_RAD: f64 = 0.35;
/// The speed recovery drives at (m/s).
pub const RECOVERY_MPS: f64 = 1.5;

/// Whether a car needs recovering, and the driving while it does.
pub struct Recovery {
    vehicle: VehicleParams,
    track: Arc<Track>,
    /// Lookahead and steering limit of the pure pursuit that drives.
    pursuit: PurePursuitTuning,
    ts: f64,
    /// How long the car has stood still (s).
    still_s: f64,
    active: bool,
    hint: Option<usize>,
}

impl Recovery {
    pub fn new(vehicle: VehicleParams, track: Arc<Track>, ts: f64, delta_max: f64) -> Self {
        let pursuit = PurePursuitTuning { delta_max, ..PurePursuitTuning::default() };
        Self { vehicle, track, pursuit, ts, still_s: 0.0, active: false, hint: None }
    }

    /// Whether recovery drives the car now.
    pub fn active(&self) -> bool {
        self.active
    }

    /// The command while the car is being recovered, none while its controller drives.
    pub fn step(&mut self, x: &State) -> Option<Input> {
        if x.iter().any(|v| !v.is_finite()) {
            return None;
        }
        let proj = self.track.project([x[PX], x[PY]], self.hint);
        self.hint = Some(proj.index);
        // How far the heading is off the line's direction, in [0, π].
        let e = x[PHI] - proj.heading;
        let off = e.sin().atan2(e.cos()).abs();
        let vx = x[VX];
        self.still_s = if vx.abs() < STILL_MPS { self.still_s + self.ts } else { 0.0 };
        if self.active {
            self.active = !(vx > EXIT_MPS && off < EXIT_OFF_RAD);
        } else {
            self.active = (vx < SLOW_MPS && off > ENTER_OFF_RAD) || self.still_s >= STALL_S - 1e-9;
        }
        self.active.then(|| self.drive(x, proj.s))
    }

    /// Pure pursuit of the centre line at [`RECOVERY_MPS`], from the car's nearest point on
    /// the line; a target behind the car is turned to at full lock ([`steer_to`]).
    fn drive(&self, x: &State, s: f64) -> Input {
        let (t, vp) = (&self.pursuit, &self.vehicle);
        let rear = [x[PX] - vp.lr * x[PHI].cos(), x[PY] - vp.lr * x[PHI].sin()];
        let target = self.track.point_at(s + t.lookahead_min_m);
        let delta = steer_to(vp, t.delta_max, x[PHI], rear, target);
        let vx = x[VX].max(0.0);
        let d =
            (steady_duty(vp, RECOVERY_MPS) + t.speed_gain * (RECOVERY_MPS - vx)).clamp(0.0, 1.0);
        [d, delta]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const TS: f64 = 0.033;

    fn recovery() -> (Recovery, Arc<Track>) {
        let text = include_str!("../../tracks/paper-track1.csv");
        let track = Arc::new(Track::from_csv_str("t1", text, Track::DEFAULT_SPACING).unwrap());
        (Recovery::new(VehicleParams::default(), track.clone(), TS, 0.35), track)
    }

    /// At rest on the centre line's sample `i`, heading `off` from the line's direction.
    fn at(track: &Track, i: usize, off: f64, vx: f64) -> State {
        let p = track.point(i);
        [p[0], p[1], track.heading(i) + off, vx, 0.0, 0.0]
    }

    #[test]
    fn the_standing_start_is_left_to_the_controller() {
        let (mut r, track) = recovery();
        // On the line, facing along it, at rest: the grid. Moving off within the stall time.
        for k in 0..(STALL_S / TS) as usize - 1 {
            assert_eq!(r.step(&at(&track, 0, 0.0, 0.0)), None, "step {k}");
        }
        assert_eq!(r.step(&at(&track, 0, 0.3, 0.2)), None);
        assert!(!r.active());
    }

    #[test]
    fn a_slow_car_facing_away_is_recovered_until_it_goes_along_the_line() {
        let (mut r, track) = recovery();
        let u = r.step(&at(&track, 100, 2.5, 0.0)).expect("facing 143° away at rest");
        // Throttle, and full lock: the line's point ahead is behind the car.
        assert!(u[0] > 0.0 && u[1].abs() == 0.35, "{u:?}");
        // Still recovering while slow, or fast but still turned away.
        assert!(r.step(&at(&track, 100, 0.2, 0.5)).is_some());
        assert!(r.step(&at(&track, 100, 0.5, 1.5)).is_some());
        // Handed back: fast enough and along the line.
        assert_eq!(r.step(&at(&track, 100, 0.2, 1.5)), None);
        // A fast car turned away (a slide) is the controller's.
        assert_eq!(r.step(&at(&track, 100, 1.5, 3.0)), None);
    }

    #[test]
    fn a_car_standing_still_for_the_stall_time_is_recovered_whatever_its_heading() {
        let (mut r, track) = recovery();
        let steps = (STALL_S / TS).ceil() as usize;
        for _ in 0..steps - 1 {
            assert_eq!(r.step(&at(&track, 200, 0.0, 0.01)), None);
        }
        let u = r.step(&at(&track, 200, 0.0, 0.01)).expect("stalled a second");
        assert!(u[0] > 0.0, "{u:?}");
        // Moving resets the stall clock.
        let (mut r, _) = recovery();
        for k in 0..3 * steps {
            let vx = if k % steps == steps - 2 { 0.2 } else { 0.0 };
            assert_eq!(r.step(&at(&track, 200, 0.0, vx)), None, "step {k}");
        }
    }
}
