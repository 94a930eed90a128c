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
/// How long (s) recovery backs up when the car it drives forward has stood still for
/// [`STALL_S`] (its nose against a wall, an obstacle or a car), and the speed it backs at
/// (m/s, within the plant's reverse gear).
pub const BACK_S: f64 = 1.5;
pub const BACK_MPS: f64 = 0.7;
/// A car that stays within this distance (m) of where it was for [`STALL_S`] is blocked,
/// whatever its speed reads: one pushing against a wall jitters at a few centimetres a second
/// as the contacts push it back. Blocked, it is recovered; blocked while recovery drives it
/// forward, it backs up.
pub const BLOCKED_M: f64 = 0.05;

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
    /// Time left backing up (s); 0 while recovery drives forward.
    backing_s: f64,
    /// While recovery drives forward: where the car was when it last moved [`BLOCKED_M`],
    /// and how long ago (s).
    anchor: Option<[f64; 2]>,
    blocked_s: f64,
    hint: Option<usize>,
}

impl Recovery {
    pub fn new(vehicle: VehicleParams, track: Arc<Track>, ts: f64, delta_max: f64) -> Self {
        let pursuit = PurePursuitTuning { delta_max, ..PurePursuitTuning::default() };
        let (still_s, backing_s, anchor, blocked_s) = (0.0, 0.0, None, 0.0);
        let active = false;
        Self {
            vehicle,
            track,
            pursuit,
            ts,
            still_s,
            active,
            backing_s,
            anchor,
            blocked_s,
            hint: None,
        }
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
        let here = [x[PX], x[PY]];
        let anchor = *self.anchor.get_or_insert(here);
        if (here[0] - anchor[0]).hypot(here[1] - anchor[1]) > BLOCKED_M {
            (self.anchor, self.blocked_s) = (Some(here), 0.0);
        } else {
            self.blocked_s += self.ts;
        }
        let stalled = self.still_s >= STALL_S - 1e-9 || self.blocked_s >= STALL_S - 1e-9;
        if self.active {
            self.active = !(vx > EXIT_MPS && off < EXIT_OFF_RAD);
            if self.backing_s > 0.0 {
                self.backing_s -= self.ts;
                if self.backing_s <= 1e-9 {
                    (self.anchor, self.blocked_s) = (Some(here), 0.0);
                }
            } else if self.blocked_s >= STALL_S - 1e-9 {
                // Driven forward and not getting anywhere: something is in the way. Back
                // up, turning the nose toward the line, then try forward again.
                self.backing_s = BACK_S;
            }
        } else if (vx < SLOW_MPS && off > ENTER_OFF_RAD) || stalled {
            (self.active, self.backing_s) = (true, 0.0);
            (self.anchor, self.blocked_s) = (Some(here), 0.0);
        }
        if !self.active {
            self.backing_s = 0.0;
            return None;
        }
        let [d, delta] = self.drive(x, proj.s);
        Some(if self.backing_s > 0.0 { self.back(x, delta) } else { [d, delta] })
    }

    /// Backing up at [`BACK_MPS`] with the steering opposite to `forward`'s, so that the nose
    /// swings the way driving forward would have turned it. The duty is negative: the plant's
    /// reverse gear ([`crate::model::Plant::REVERSE_MPS`]).
    fn back(&self, x: &State, forward: f64) -> Input {
        let (t, vp) = (&self.pursuit, &self.vehicle);
        let backwards = (-x[VX]).max(0.0);
        let d = (steady_duty(vp, BACK_MPS) + t.speed_gain * (BACK_MPS - backwards)).clamp(0.0, 1.0);
        [-d, -forward]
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
        // Moving resets the stall clock: a step at speed that also moves the car on by three
        // samples (over BLOCKED_M) of the line.
        let (mut r, _) = recovery();
        let mut i = 200;
        for k in 0..3 * steps {
            let moving = k % steps == steps - 2;
            i += if moving { 3 } else { 0 };
            let vx = if moving { 0.2 } else { 0.0 };
            assert_eq!(r.step(&at(&track, i, 0.0, vx)), None, "step {k}");
        }
    }

    /// A car whose speed jitters (a car pushing against a wall, pushed back by the contacts)
    /// but that stays where it is is recovered after the stall time; driven forward and still
    /// not moving, it backs up with the steering reversed for BACK_S, then drives forward again.
    #[test]
    fn a_blocked_car_is_recovered_and_backs_up_when_driving_forward_gets_nowhere() {
        let (mut r, track) = recovery();
        let steps = (STALL_S / TS).ceil() as usize;
        let jitter = |k: usize| if k % 2 == 0 { 0.06 } else { -0.06 };
        let mut k = 0;
        while r.step(&at(&track, 300, 0.5, jitter(k))).is_none() {
            k += 1;
            assert!(k <= steps, "not recovered in the stall time");
        }
        let forward = r.step(&at(&track, 300, 0.5, jitter(k))).expect("recovering");
        assert!(forward[0] > 0.0, "{forward:?}");
        let mut backing = None;
        for _ in 0..steps + 1 {
            let u = r.step(&at(&track, 300, 0.5, jitter(k))).expect("recovering");
            if u[0] < 0.0 {
                backing = Some(u);
                break;
            }
        }
        let back = backing.expect("backs up once driving forward got nowhere for the stall time");
        assert!(back[0] >= -1.0 && back[1] == -forward[1], "{back:?} after {forward:?}");
        let backs = (0..steps * 2)
            .map(|_| r.step(&at(&track, 300, 0.5, -0.3)).expect("recovering"))
            .take_while(|u| u[0] < 0.0)
            .count();
        assert_eq!(backs + 1, (BACK_S / TS).ceil() as usize, "backs for BACK_S");
    }
}
