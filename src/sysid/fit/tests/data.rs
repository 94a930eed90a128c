//! Synthetic experiments for the fit's tests: open-loop excitation played on a [`Plant`]
//! (1 ms RK4 substeps, while the fit integrates with 5 ms) and sampled every 50 ms, with
//! optional Gaussian measurement noise from `hash_normal`.
//!
//! The speed of the steering manoeuvres is held by a proportional duty around the true
//! feed-forward `d = (Cm3 + Cm4 v²) / Cm1`; the fit sees only the inputs that were applied,
//! so how they were chosen does not matter.

use crate::model::{Input, Plant, State, VehicleParams, VX};
use crate::stats::hash_normal;
use crate::sysid::{Dataset, Role, Sample, Segment};

/// Sample time (s).
pub const TS: f64 = 0.05;
/// Noise standard deviations on `[px, py, phi, vx, vy, ω]`: the scenario defaults.
pub const DEFAULT_NOISE: [f64; 6] = [0.002, 0.002, 0.003, 0.01, 0.005, 0.01];
pub const NO_NOISE: [f64; 6] = [0.0; 6];

/// What to drive during a segment.
#[derive(Debug, Clone, Copy)]
pub enum Drive {
    /// Constant duty, straight.
    Duty(f64),
    /// Duty 0, constant steering.
    Coast(f64),
    /// Hold `v`, steering `a sin(2π f t)` with `f` sweeping linearly from `f0` to `f1`.
    Chirp { v: f64, a: f64, f0: f64, f1: f64 },
    /// Hold `v`, steering alternating `±a` every `period` s.
    Steps { v: f64, a: f64, period: f64 },
    /// Duty `d0 + d1 sin(2π f t)`, steering `a sin(2π 0.7 f t)`.
    DutySine { d0: f64, d1: f64, f: f64, a: f64 },
}

/// One segment of an experiment.
#[derive(Debug, Clone, Copy)]
pub struct Manoeuvre {
    pub name: &'static str,
    pub role: Role,
    pub duration: f64,
    pub drive: Drive,
}

const fn fit(name: &'static str, duration: f64, drive: Drive) -> Manoeuvre {
    Manoeuvre { name, role: Role::Fit, duration, drive }
}

const fn held_out(name: &'static str, duration: f64, drive: Drive) -> Manoeuvre {
    Manoeuvre { name, role: Role::Validate, duration, drive }
}

/// The full programme: duty steps, coast-downs, chirps and steps at several speeds, slaloms
/// to large slip (0.3 rad at 3 m/s), quick steering reversals at 3.5 and 4 m/s (which inform
/// the rear tyre), then two held-out segments. About 2000 fit pairs.
pub fn full_programme() -> Vec<Manoeuvre> {
    use Drive::*;
    vec![
        fit("duty-0.3", 4.0, Duty(0.3)),
        fit("duty-0.6", 4.0, Duty(0.6)),
        fit("duty-1.0", 4.0, Duty(1.0)),
        fit("coast-straight", 2.5, Coast(0.0)),
        fit("duty-0.45", 4.0, Duty(0.45)),
        fit("coast-turning", 2.5, Coast(0.12)),
        fit("chirp-1.5", 8.0, Chirp { v: 1.5, a: 0.15, f0: 0.2, f1: 2.0 }),
        fit("chirp-2.5", 8.0, Chirp { v: 2.5, a: 0.12, f0: 0.2, f1: 2.0 }),
        fit("steps-2.0", 6.0, Steps { v: 2.0, a: 0.2, period: 1.0 }),
        fit("steps-3.0", 6.0, Steps { v: 3.0, a: 0.25, period: 0.8 }),
        fit("slalom-3.0", 10.0, Chirp { v: 3.0, a: 0.3, f0: 1.0, f1: 1.0 }),
        fit("slalom-3.5", 10.0, Chirp { v: 3.5, a: 0.3, f0: 1.3, f1: 1.3 }),
        fit("slalom-2.0", 6.0, Chirp { v: 2.0, a: 0.3, f0: 0.7, f1: 0.7 }),
        fit("steps-3.5", 10.0, Steps { v: 3.5, a: 0.3, period: 0.5 }),
        fit("steps-4.0", 10.0, Steps { v: 4.0, a: 0.3, period: 0.4 }),
        fit("duty-sine", 8.0, DutySine { d0: 0.5, d1: 0.4, f: 0.4, a: 0.1 }),
        held_out("val-chirp-2.0", 8.0, Chirp { v: 2.0, a: 0.2, f0: 0.3, f1: 1.5 }),
        held_out("val-slalom-2.5", 8.0, Chirp { v: 2.5, a: 0.25, f0: 0.8, f1: 0.8 }),
    ]
}

/// Mild driving only: the same duty steps and coast-downs, steering chirps of 0.02 rad.
pub fn mild_programme() -> Vec<Manoeuvre> {
    use Drive::*;
    vec![
        fit("duty-0.3", 5.0, Duty(0.3)),
        fit("duty-0.6", 5.0, Duty(0.6)),
        fit("duty-1.0", 5.0, Duty(1.0)),
        fit("coast-straight", 2.5, Coast(0.0)),
        fit("duty-0.45", 5.0, Duty(0.45)),
        fit("coast-turning", 2.5, Coast(0.02)),
        fit("mild-chirp-1.5", 15.0, Chirp { v: 1.5, a: 0.02, f0: 0.2, f1: 2.0 }),
        fit("mild-chirp-2.5", 15.0, Chirp { v: 2.5, a: 0.02, f0: 0.2, f1: 2.0 }),
        fit("mild-chirp-3.5", 15.0, Chirp { v: 3.5, a: 0.02, f0: 0.2, f1: 2.0 }),
        fit("mild-steps-2.0", 10.0, Steps { v: 2.0, a: 0.02, period: 1.0 }),
        fit("duty-sine", 8.0, DutySine { d0: 0.5, d1: 0.4, f: 0.4, a: 0.02 }),
    ]
}

/// Plays `programme` on `params` from standstill, sampling every [`TS`]; measured states get
/// `noise` (standard deviations per state) from seed `seed`.
pub fn experiment(
    params: &VehicleParams,
    programme: &[Manoeuvre],
    noise: &[f64; 6],
    seed: u64,
) -> Dataset {
    let plant = Plant::new(*params);
    let mut x: State = [0.0; 6];
    let mut samples = Vec::new();
    let mut t = 0.0;
    for (segment, m) in programme.iter().enumerate() {
        let n = (m.duration / TS).round() as usize;
        for i in 0..n {
            let u = input(params, &m.drive, i as f64 * TS, &x);
            let k = samples.len() as u64;
            let measured: State =
                std::array::from_fn(|c| x[c] + noise[c] * hash_normal(seed, k, c as u64));
            samples.push(Sample { t, segment, x: measured, u });
            x = plant.advance(&x, &u, TS);
            t += TS;
        }
    }
    let segments =
        programme.iter().map(|m| Segment { name: m.name.to_owned(), role: m.role }).collect();
    Dataset { ts: TS, segments, samples }
}

fn input(p: &VehicleParams, drive: &Drive, t: f64, x: &State) -> Input {
    let hold = |v: f64| ((p.cm3 + p.cm4 * v * v) / p.cm1 + 0.5 * (v - x[VX])).clamp(0.0, 1.0);
    let tau = std::f64::consts::TAU;
    match *drive {
        Drive::Duty(d) => [d, 0.0],
        Drive::Coast(delta) => [0.0, delta],
        Drive::Chirp { v, a, f0, f1 } => {
            // Phase of a linear sweep over 10 s (constant frequency when f0 == f1).
            let phase = tau * (f0 * t + 0.5 * (f1 - f0) / 10.0 * t * t);
            [hold(v), a * phase.sin()]
        }
        Drive::Steps { v, a, period } => {
            let sign = if ((t / period) as usize) % 2 == 0 { 1.0 } else { -1.0 };
            [hold(v), sign * a]
        }
        Drive::DutySine { d0, d1, f, a } => {
            [d0 + d1 * (tau * f * t).sin(), a * (tau * 0.7 * f * t).sin()]
        }
    }
}
