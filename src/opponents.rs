//! The other cars, as an NMPC sees them: which of them matter for this solve, and where each
//! will be over the horizon.
//!
//! - **Which**: the cars within [`BEHIND_M`] behind and the horizon's reach ahead along the
//!   track (arc length of the projections onto the centre line, so a car across the infield
//!   on the other side of a hairpin does not count), nearest first, at most `max_opponents`.
//! - **Where**: a constant-velocity, constant-turn-rate (CTRV) prediction from the car's
//!   measured state: speed and yaw rate held, heading turning at the yaw rate, one point per
//!   stage `t_{j+1} = (j + 1)·Ts`. A car that publishes its own plan could replace it; the
//!   CTRV is what every car can do with the tick alone.
//! - **Clearance**: the two bodies' circles of radius R_c and a margin:
//!   Γ = 2·R_c + `opponent_margin`.
//!
//! Pure and allocation-free after the first calls (the buffers are kept by the caller).

use crate::model::{State, OMEGA, PHI, PX, PY, VX, VY};
use crate::track::Track;

/// A car this far behind (m along the track) still counts: one being overtaken alongside.
pub const BEHIND_M: f64 = 1.0;

/// Predicted centres of a car with state `x`, one per stage of `n` at period `ts`, into `out`.
pub fn predict_ctrv(x: &State, ts: f64, n: usize, out: &mut Vec<[f64; 2]>) {
    out.clear();
    let speed = x[VX].hypot(x[VY]);
    let mut course = x[PHI] + x[VY].atan2(x[VX].max(1e-6));
    let (mut px, mut py) = (x[PX], x[PY]);
    for _ in 0..n {
        // Midpoint heading over the step: exact for a constant turn rate to second order.
        let mid = course + 0.5 * ts * x[OMEGA];
        px += ts * speed * mid.cos();
        py += ts * speed * mid.sin();
        course += ts * x[OMEGA];
        out.push([px, py]);
    }
}

/// The indices into `others` of the cars that matter to a car at `ego` (see the module), the
/// nearest along the track first, at most `k`, into `out`. `reach_m` is how far ahead counts.
pub fn select(track: &Track, ego: &State, others: &[State], k: usize, reach_m: f64, out: &mut Vec<usize>) {
    out.clear();
    if k == 0 || others.is_empty() {
        return;
    }
    let s_ego = track.project([ego[PX], ego[PY]], None).s;
    let mut near: [(f64, usize); 16] = [(f64::INFINITY, usize::MAX); 16];
    let mut count = 0;
    for (i, o) in others.iter().enumerate() {
        if !o.iter().all(|v| v.is_finite()) {
            continue;
        }
        let ds = track.progress_delta(s_ego, track.project([o[PX], o[PY]], None).s);
        if (-BEHIND_M..=reach_m).contains(&ds) && count < near.len() {
            near[count] = (ds.abs(), i);
            count += 1;
        }
    }
    let near = &mut near[..count];
    near.sort_by(|a, b| a.0.total_cmp(&b.0));
    out.extend(near.iter().take(k).map(|&(_, i)| i));
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ctrv_goes_straight_and_turns() {
        let mut p = Vec::new();
        predict_ctrv(&[1.0, 2.0, 0.0, 2.0, 0.0, 0.0], 0.1, 10, &mut p);
        assert_eq!(p.len(), 10);
        assert!((p[9][0] - 3.0).abs() < 1e-12 && (p[9][1] - 2.0).abs() < 1e-12);
        // A quarter circle of radius 1 at 1 m/s and 1 rad/s, from heading +x: ends near (1, 1).
        let steps = 1000;
        predict_ctrv(&[0.0, 0.0, 0.0, 1.0, 0.0, 1.0], std::f64::consts::FRAC_PI_2 / steps as f64, steps, &mut p);
        let end = p[steps - 1];
        assert!((end[0] - 1.0).abs() < 1e-6 && (end[1] - 1.0).abs() < 1e-6, "{end:?}");
    }

    #[test]
    fn selection_is_by_distance_along_the_track() {
        let text = include_str!("../tracks/sysid-pad.csv");
        let track = Track::from_csv_str("pad", text, Track::DEFAULT_SPACING).expect("pad");
        let at = |x: f64, y: f64| [x, y, 0.0, 2.0, 0.0, 0.0];
        let ego = at(5.0, 0.0);
        // 3 m ahead, 0.5 m behind, 20 m ahead (out of reach), 2 m behind (out), and a car on
        // the far straight 16 m away across the infield, 50 m along the track.
        let others = [at(8.0, 0.0), at(4.5, 0.0), at(25.0, 0.0), at(3.0, 0.0), at(5.0, 16.0)];
        let mut out = Vec::new();
        select(&track, &ego, &others, 3, 10.0, &mut out);
        assert_eq!(out, vec![1, 0]);
        select(&track, &ego, &others, 1, 10.0, &mut out);
        assert_eq!(out, vec![1]);
        select(&track, &ego, &others, 0, 10.0, &mut out);
        assert!(out.is_empty());
    }
}
