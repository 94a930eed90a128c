//! One car's rows of a run folder's `telemetry.csv`, as columns: what [`super::read`] reads and
//! `recover` rebuilds results from.

use std::collections::BTreeMap;

use crate::model::{Input, State};
use crate::sim::RaceStatus;

/// One car's rows of `telemetry.csv`, as columns.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct CarTrace {
    pub car: String,
    pub tick: Vec<u64>,
    /// Race time of the row (s).
    pub t: Vec<f64>,
    /// True state `[px, py, phi, vx, vy, omega]` at `t`.
    pub x: Vec<State>,
    /// Input applied over `[t, t + Ts]`.
    pub u: Vec<Input>,
    /// The agent's solve time (ms); NaN where the row has none.
    pub solve_ms: Vec<f64>,
    pub car_status: Vec<RaceStatus>,
    /// Centre-line progress since the car's first row (m), wrap-aware.
    pub progress_m: Vec<f64>,
    /// Rows per solver status (`converged`, ...); rows without one are not counted.
    pub solver_status: BTreeMap<String, usize>,
    pub missed: u32,
    pub late: u32,
}

impl CarTrace {
    pub fn len(&self) -> usize {
        self.t.len()
    }

    pub fn is_empty(&self) -> bool {
        self.t.is_empty()
    }

    /// The solve times (ms) reported while the car was running: finite, non-negative ones.
    pub fn solve_times(&self) -> Vec<f64> {
        self.running().map(|k| self.solve_ms[k]).filter(|v| v.is_finite() && *v >= 0.0).collect()
    }

    /// Rows while the car was running (a finished or retired car's rows are frozen).
    pub fn running(&self) -> impl Iterator<Item = usize> + '_ {
        (0..self.len()).filter(|&i| self.car_status[i] == RaceStatus::Running)
    }
}
