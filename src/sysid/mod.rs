//! System identification, the paper's section II-B: the ten tyre and drivetrain parameters
//! ζ = [Bf, Br, Cf, Cr, Df, Dr, Cm1, Cm2, Cm3, Cm4] by bounded least squares of eq. (5) on
//! one-step predictions of `vx`, `vy`, `ω` against measurements.
//!
//! The pipeline, each stage a module:
//! - [`programme`]: the excitation programme (a TOML list of segments) and the driver that
//!   plays it on a car of the race server;
//! - `record` (edge: runs a race): the experiment, from a scenario to a [`Dataset`];
//! - [`data`]: the dataset as CSV, read back with errors that name file, line and column;
//! - [`fit`]: the bounded least squares, several starts, standard errors;
//! - [`identify`]: which parameters or combinations the data cannot separate, and which
//!   segments inform them;
//! - [`validate`]: multi-step prediction errors on held-out segments;
//! - [`report`]: the Fig. 2-like SVG and the Markdown report with a Table I;
//! - [`pipeline`] (edge: files): `pitwall sysid fit` from a CSV to a profile and a report.
//!
//! The one-step model of eq. (5) is the plant's own integrator ([`one_step`]): RK4 in substeps
//! holding the input over the sample time. The paper's forward Euler at 50 ms is too coarse
//! for the lateral dynamics of this car (its fastest eigenvalue is about 100/s at 1 m/s) and
//! would bias the fit by more than the 1 % the recovery test asks.

pub mod data;
pub mod fit;
pub mod identify;
pub mod pipeline;
pub mod record;
pub mod report;
pub mod validate;

use serde::Serialize;

pub use crate::control::excitation::Role;
use crate::model::{Input, Plant, State, VehicleParams};

/// Number of identified parameters.
pub const NZ: usize = 10;

/// ζ in the paper's order, as `VehicleParams` field names (and TOML keys).
pub const ZETA_NAMES: [&str; NZ] = ["bf", "br", "cf", "cr", "df", "dr", "cm1", "cm2", "cm3", "cm4"];

/// ζ as the paper typesets it, for tables and figures.
pub const ZETA_LABELS: [&str; NZ] =
    ["Bf", "Br", "Cf", "Cr", "Df", "Dr", "Cm1", "Cm2", "Cm3", "Cm4"];

/// `base` with its ζ replaced by `zeta` (mass, geometry and inertia are kept: they are
/// measured with a scale and a ruler, not identified).
pub fn with_zeta(base: &VehicleParams, zeta: &[f64; NZ]) -> VehicleParams {
    let [bf, br, cf, cr, df, dr, cm1, cm2, cm3, cm4] = *zeta;
    VehicleParams { bf, br, cf, cr, df, dr, cm1, cm2, cm3, cm4, ..*base }
}

/// The discretised model of eq. (5): the state one sample time `ts` after `x`, holding `u`,
/// integrated as the plant integrates (RK4 in substeps no longer than `substep_s`, the
/// plant's low-speed treatment).
pub fn one_step(params: &VehicleParams, x: &State, u: &Input, ts: f64, substep_s: f64) -> State {
    let mut plant = Plant::new(*params);
    plant.substep = substep_s;
    plant.advance(x, u, ts)
}

/// One segment of an experiment, as the dataset knows it.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Segment {
    pub name: String,
    pub role: Role,
}

/// One sample: the measured state at `t` and the input held over `[t, t + ts]`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Sample {
    pub t: f64,
    /// Index into [`Dataset::segments`].
    pub segment: usize,
    pub x: State,
    pub u: Input,
}

/// An experiment: samples at a fixed sample time, in time order, each in a segment.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Dataset {
    /// Sample time (s).
    pub ts: f64,
    pub segments: Vec<Segment>,
    pub samples: Vec<Sample>,
}

impl Dataset {
    /// The indices `k` for which `(samples[k], samples[k + 1])` is a one-step pair of eq. (5):
    /// both in the same segment, that segment in `role`, one sample time apart.
    pub fn pairs(&self, role: Role) -> impl Iterator<Item = usize> + '_ {
        self.samples.windows(2).enumerate().filter_map(move |(k, w)| {
            let same = w[0].segment == w[1].segment;
            let adjacent = ((w[1].t - w[0].t) - self.ts).abs() <= 1e-6 * self.ts.max(1.0);
            let role_ok = self.segments.get(w[0].segment).is_some_and(|s| s.role == role);
            (same && adjacent && role_ok).then_some(k)
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn zeta_round_trips_through_params() {
        let p = VehicleParams::default();
        assert_eq!(with_zeta(&p, &p.zeta()), p);
        let z: [f64; NZ] = std::array::from_fn(|i| i as f64 + 1.0);
        let q = with_zeta(&p, &z);
        assert_eq!(q.zeta(), z);
        assert_eq!((q.m, q.lf, q.lr, q.iz), (p.m, p.lf, p.lr, p.iz));
    }

    #[test]
    fn pairs_stay_inside_a_segment_and_a_role() {
        let s = |t: f64, segment| Sample { t, segment, x: [0.0; 6], u: [0.0; 2] };
        let data = Dataset {
            ts: 0.05,
            segments: vec![
                Segment { name: "a".into(), role: Role::Fit },
                Segment { name: "b".into(), role: Role::Validate },
            ],
            samples: vec![s(0.0, 0), s(0.05, 0), s(0.10, 0), s(0.15, 1), s(0.20, 1), s(0.30, 1)],
        };
        assert_eq!(data.pairs(Role::Fit).collect::<Vec<_>>(), vec![0, 1]);
        // 0.20 -> 0.30 skips a sample: not a pair.
        assert_eq!(data.pairs(Role::Validate).collect::<Vec<_>>(), vec![3]);
    }
}
