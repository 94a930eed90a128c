//! Recovery from a standstill anywhere on the track: can a controller get going from a pose
//! the grid never gives it, at rest, facing any way, and drive a lap?
//!
//! [`legal_starts`] draws poses (seeded): a point anywhere on the track (uniform in arc length
//! and across the width), a heading uniform in [−π, π), at rest, kept only if the whole body
//! is on the track and clear of every obstacle. [`attempt`] drives one car alone from such a
//! pose with [`super::drive::drive_car`] (the race server's world: plant, stuck rule) and
//! answers when, if ever, its forward progress along the centre line first reached one lap.
//! A car that makes no progress for [`super::drive::STUCK_AFTER_S`] is retired `stuck`, as in
//! a race. Progress is the centre line's arc length gained, so a car that drives the wrong
//! way round gains none.
//!
//! `cargo bench --bench recovery` prints, per paper track and built-in controller, the
//! fraction of starts lapped within the time allowed.

use std::sync::Arc;

use crate::control::Controller;
use crate::model::{State, PHI, PX, PY};
use crate::sim::Body;
use crate::stats::hash_uniform;
use crate::track::{Obstacle, Track};

use super::drive::{drive_car, DriveConfig};

/// Draws beyond this many per start asked for mean the track has no room for the body.
const MAX_DRAWS_PER_START: usize = 1000;

/// `n` legal poses at rest on `track` (see the module), the same for the same `seed`.
///
/// # Panics
/// If the track has no room for the body (no legal pose in many draws).
pub fn legal_starts(
    track: &Track,
    obstacles: &[Obstacle],
    body: &Body,
    seed: u64,
    n: usize,
) -> Vec<State> {
    let mut starts = Vec::with_capacity(n);
    let tau = std::f64::consts::TAU;
    for draw in 0..(n * MAX_DRAWS_PER_START) as u64 {
        if starts.len() == n {
            break;
        }
        let u = |k: u64| hash_uniform(seed, draw, k);
        let s = u(0) * track.length();
        let i = track.index_at(s);
        let (left, right) = (track.width_left(i), track.width_right(i));
        let lateral = -right + u(1) * (left + right);
        let [cx, cy] = track.point(i);
        let heading = track.heading(i);
        // Left of the centre line is the positive normal.
        let (x, y) = (cx - lateral * heading.sin(), cy + lateral * heading.cos());
        let phi = tau * u(2) - std::f64::consts::PI;
        let on_track = body.corners(x, y, phi).iter().all(|c| track.excess(*c, Some(i)) <= 0.0);
        let clear = obstacles.iter().all(|o| body.clearance(x, y, phi, o) > 0.0);
        if on_track && clear {
            starts.push([x, y, phi, 0.0, 0.0, 0.0]);
        }
    }
    assert_eq!(starts.len(), n, "no room for the body on track {}", track.name());
    starts
}

/// How one start went.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Attempt {
    /// When the car's forward progress first reached one lap (s), if it did in time.
    pub lapped_at_s: Option<f64>,
    /// Its progress along the centre line at the end (m).
    pub progress_m: f64,
}

/// Drives `controller` alone from `x0` for at most `within_s` of race time (see the module).
pub fn attempt(
    track: &Arc<Track>,
    obstacles: &[Obstacle],
    cfg: &DriveConfig,
    controller: &mut Controller,
    x0: State,
    within_s: f64,
) -> Attempt {
    // Laps out of reach: the line is crossed wherever the start happens to be, so a lap is
    // counted here as a lap's progress, not a line crossing.
    let cfg = DriveConfig { laps: u32::MAX, time_limit_s: within_s, ..*cfg };
    let mut rows = Vec::new();
    drive_car(track, obstacles, &cfg, controller, x0, Some(&mut rows));
    let length = track.length();
    Attempt {
        lapped_at_s: rows.iter().find(|r| r.progress_m >= length).map(|r| r.t),
        progress_m: rows.last().map_or(0.0, |r| r.progress_m),
    }
}

/// The start's position and heading, for a table of failures.
pub fn describe(x0: &State, track: &Track) -> String {
    let p = track.project([x0[PX], x0[PY]], None);
    let off = crate::sim::collide::wrap(x0[PHI] - track.heading(p.index));
    format!(
        "s = {:.2} m, lateral {:+.2} m, heading {:+.0}° off the line",
        p.s,
        p.lateral,
        off.to_degrees()
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scenario::embedded;

    fn track(name: &str) -> Track {
        let text = embedded::read(std::path::Path::new(&format!("tracks/{name}.csv"))).unwrap();
        Track::from_csv_str(name, &text, Track::DEFAULT_SPACING).unwrap()
    }

    #[test]
    fn starts_are_legal_spread_and_seeded() {
        let (t, body) = (track("paper-track1"), Body::default());
        let obstacles = [Obstacle { x: 5.0, y: 0.5, radius: 0.5 }];
        let starts = legal_starts(&t, &obstacles, &body, 7, 200);
        assert_eq!(starts, legal_starts(&t, &obstacles, &body, 7, 200));
        assert_ne!(starts, legal_starts(&t, &obstacles, &body, 8, 200));
        let (mut left, mut right, mut back) = (0, 0, 0);
        for x in &starts {
            for c in body.corners(x[PX], x[PY], x[PHI]) {
                assert!(t.excess(c, None) <= 0.0, "a corner off the track: {x:?}");
            }
            assert!(body.clearance(x[PX], x[PY], x[PHI], &obstacles[0]) > 0.0);
            assert_eq!(&x[3..], &[0.0; 3], "at rest");
            let p = t.project([x[PX], x[PY]], None);
            if p.lateral > 0.0 {
                left += 1;
            } else {
                right += 1;
            }
            let off = crate::sim::collide::wrap(x[PHI] - t.heading(p.index));
            if off.abs() > std::f64::consts::FRAC_PI_2 {
                back += 1;
            }
        }
        // Uniform: about half each side of the line, about half facing backwards.
        for (what, k) in [("left", left), ("right", right), ("backwards", back)] {
            assert!((60..=140).contains(&k), "{k} of 200 starts {what}");
        }
        // Anywhere along the lap.
        let s: Vec<f64> = starts.iter().map(|x| t.project([x[PX], x[PY]], None).s).collect();
        let quarter = t.length() / 4.0;
        for q in 0..4 {
            let n = s.iter().filter(|s| (**s / quarter).floor() as usize == q).count();
            assert!(n >= 25, "{n} of 200 starts in quarter {q}");
        }
    }
}
