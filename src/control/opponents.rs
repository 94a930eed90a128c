//! The other cars, as an NMPC sees them: which of them matter for this solve, and where each
//! will be over the horizon.
//!
//! - **Which**: the cars within [`BEHIND_M`] behind and the horizon's reach ahead along the
//!   track (arc length of the projections onto the centre line, so a car across the infield
//!   on the other side of a hairpin does not count), nearest first, at most `max_opponents`.
//! - **Where**: a constant-velocity, constant-turn-rate (CTRV) prediction from the car's
//!   measured state: speed and yaw rate held, heading turning at the yaw rate, one point per
//!   stage `t_{j+1} = (j + 1)·Ts`; or, where the car published its own plan and the plan is
//!   fresh and agrees with where the car is now, that plan ([`predict_from_plan`]). The CTRV
//!   is what every car can do with the tick alone, and what a stale or lying plan falls back to.
//! - **Clearance**: the two bodies' circles of radius R_c and a margin:
//!   Γ = 2·R_c + `opponent_margin`.
//!
//! Pure and allocation-free after the first calls (the buffers are kept by the caller).

use crate::model::{State, OMEGA, PHI, PX, PY, VX, VY};
use crate::track::Track;

/// A car this far behind (m along the track) still counts: one being overtaken alongside.
pub const BEHIND_M: f64 = 1.0;

/// Plans older than this many ticks are not used: the CTRV from the fresh state is better.
pub const MAX_PLAN_AGE: u64 = 3;
/// A plan whose prediction for now is further than this (m) from where the car is measured
/// is not believed: the car did something else, or its agent lies.
pub const PLAN_TOLERANCE_M: f64 = 0.3;
/// Most positions a plan may carry (a horizon of 5 s at the paper's 30 Hz).
pub const MAX_PLAN_LEN: usize = 150;

/// Another car's published plan as an observer holds it: made at a tick `age` ticks before
/// now (≥ 1), `positions[j]` its centre predicted for `(j + 1)` periods after that tick.
#[derive(Debug, Clone, Copy)]
pub struct PlanView<'a> {
    pub age: u64,
    pub positions: &'a [[f64; 2]],
}

/// Predicted centres over `n` stages from a car's plan, into `out`: `out[j]` is its centre at
/// `(j + 1)` periods from now, i.e. `positions[j + age]`, continued past the plan's end at the
/// velocity of its last two points. Returns false (and leaves `out` empty) when the plan is
/// not to be used: too old, too long, not finite, or its position for now is more than
/// [`PLAN_TOLERANCE_M`] from `x`'s.
pub fn predict_from_plan(x: &State, plan: &PlanView, n: usize, out: &mut Vec<[f64; 2]>) -> bool {
    out.clear();
    let p = plan.positions;
    let age = plan.age as usize;
    if plan.age == 0 || plan.age > MAX_PLAN_AGE || p.len() <= age || p.len() > MAX_PLAN_LEN {
        return false;
    }
    if !p.iter().all(|q| q[0].is_finite() && q[1].is_finite()) {
        return false;
    }
    let now = p[age - 1];
    if (now[0] - x[PX]).hypot(now[1] - x[PY]) > PLAN_TOLERANCE_M {
        return false;
    }
    let last = p[p.len() - 1];
    let before = if p.len() >= 2 { p[p.len() - 2] } else { now };
    let step = [last[0] - before[0], last[1] - before[1]];
    for j in 0..n {
        match p.get(j + age) {
            Some(q) => out.push(*q),
            None => {
                let k = (j + age + 1 - p.len()) as f64;
                out.push([last[0] + k * step[0], last[1] + k * step[1]]);
            }
        }
    }
    true
}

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
pub fn select(
    track: &Track,
    ego: &State,
    others: &[State],
    k: usize,
    reach_m: f64,
    out: &mut Vec<usize>,
) {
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
        predict_ctrv(
            &[0.0, 0.0, 0.0, 1.0, 0.0, 1.0],
            std::f64::consts::FRAC_PI_2 / steps as f64,
            steps,
            &mut p,
        );
        let end = p[steps - 1];
        assert!((end[0] - 1.0).abs() < 1e-6 && (end[1] - 1.0).abs() < 1e-6, "{end:?}");
    }

    #[test]
    fn a_fresh_plan_is_shifted_by_its_age_and_continued_past_its_end() {
        // Made one tick ago, 4 points 0.1 m apart along +x; the car is now at the first.
        let plan = [[1.0, 0.0], [1.1, 0.0], [1.2, 0.0], [1.3, 0.0]];
        let x = [1.0, 0.05, 0.0, 3.0, 0.0, 0.0];
        let mut out = Vec::new();
        assert!(predict_from_plan(&x, &PlanView { age: 1, positions: &plan }, 5, &mut out));
        let xs: Vec<f64> = out.iter().map(|p| (p[0] * 100.0).round() / 100.0).collect();
        assert_eq!(xs, vec![1.1, 1.2, 1.3, 1.4, 1.5]);
        // Two ticks old: the car should be at the second point.
        let x2 = [1.1, 0.0, 0.0, 3.0, 0.0, 0.0];
        assert!(predict_from_plan(&x2, &PlanView { age: 2, positions: &plan }, 2, &mut out));
        assert!((out[0][0] - 1.2).abs() < 1e-12 && (out[1][0] - 1.3).abs() < 1e-12);
    }

    #[test]
    fn stale_lying_or_broken_plans_are_not_used() {
        let plan = [[1.0, 0.0], [1.1, 0.0], [1.2, 0.0], [1.3, 0.0]];
        let at = |x: f64, y: f64| [x, y, 0.0, 3.0, 0.0, 0.0];
        let mut out = vec![[9.0, 9.0]];
        let view = |age, positions| PlanView { age, positions };
        // Where the car really is disagrees with the plan by more than the tolerance.
        assert!(!predict_from_plan(&at(1.0, 0.5), &view(1, &plan), 3, &mut out));
        assert!(out.is_empty());
        assert!(!predict_from_plan(&at(1.0, 0.0), &view(0, &plan), 3, &mut out));
        assert!(!predict_from_plan(&at(1.0, 0.0), &view(MAX_PLAN_AGE + 1, &plan), 3, &mut out));
        assert!(!predict_from_plan(&at(1.0, 0.0), &view(4, &plan), 3, &mut out));
        let nan = [[1.0, 0.0], [f64::NAN, 0.0]];
        assert!(!predict_from_plan(&at(1.0, 0.0), &view(1, &nan), 3, &mut out));
        let long = vec![[1.0, 0.0]; MAX_PLAN_LEN + 1];
        assert!(!predict_from_plan(&at(1.0, 0.0), &view(1, &long), 3, &mut out));
    }

    #[test]
    fn selection_is_by_distance_along_the_track() {
        let text = include_str!("../../tracks/sysid-pad.csv");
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
