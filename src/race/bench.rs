//! Closed-loop NMPC solve times, the figures of `pitwall bench`.
//!
//! Each NMPC car of a scenario (a car whose profile starts from an NMPC preset) is driven
//! alone around the track, plant in the loop, `repeat` times with [`run_scenario`]. The loop
//! is deterministic (checked: every repeat has the first one's digest), so the k-th step
//! solves the same problem every time, and its fastest solve over the repeats is the step's
//! cost without the machine's noise. Per car: the summary of those per-step minima (ms), the
//! mean inner (PANOC) iterations and model rollouts per step (deterministic: the work itself),
//! and the p99 against the sample time `Ts`. Per preset (paper, strict, and the progress cost,
//! which runs on a preset's solver but counts as its own variant): the mean over its cars.
//!
//! No I/O: the caller loads the scenarios and prints the figures.

use std::num::NonZeroUsize;

use serde::Serialize;

use super::drive::{run_scenario, TelemetryRow};
use crate::scenario::{CarEntry, ControllerConfig, Scenario};
use crate::stats::Summary;

/// The presets the per-preset means are given for, in this order.
pub const PRESETS: [&str; 3] = ["paper", "strict", "progress"];

/// One NMPC car of one scenario.
#[derive(Debug, Clone, Serialize)]
pub struct BenchRow {
    pub scenario: String,
    pub car: String,
    /// The profile's NMPC preset, or `progress` for the progress cost.
    pub preset: &'static str,
    pub steps: usize,
    pub repeats: usize,
    /// Of the per-step minimum over the repeats, in ms.
    pub solve_ms: Summary,
    pub mean_inner_iterations: f64,
    /// Forward rollouts of the model per step (deterministic: the work, without the noise).
    pub mean_rollouts: f64,
    pub p99_over_ts: f64,
}

/// One preset's cars, over the scenarios.
#[derive(Debug, Clone, PartialEq)]
pub struct PresetMean {
    pub preset: &'static str,
    /// The mean of the cars' mean step times (ms).
    pub mean_ms: f64,
    /// `mean_ms` in % of the first scenario's `Ts`.
    pub percent_of_ts: f64,
    /// The mean of the cars' rollouts per step.
    pub mean_rollouts: f64,
}

/// Everything `pitwall bench` reports.
#[derive(Debug, Clone)]
pub struct Figures {
    pub repeat: usize,
    /// Per NMPC car, scenario by scenario, in the scenario's order.
    pub rows: Vec<BenchRow>,
    /// Per preset of [`PRESETS`] that has a car.
    pub presets: Vec<PresetMean>,
}

#[derive(Debug, thiserror::Error)]
pub enum BenchError {
    #[error("{scenario} / {car}: the closed loop is not deterministic")]
    NotDeterministic { scenario: String, car: String },
}

/// The figures of every NMPC car of `scenarios`, each driven `repeat` times.
pub fn measure(scenarios: &[Scenario], repeat: NonZeroUsize) -> Result<Figures, BenchError> {
    let mut rows = Vec::new();
    for s in scenarios {
        for car in s.cars.iter().filter(|c| c.profile.controller.preset().is_some()) {
            rows.push(measure_car(s, car, repeat)?);
        }
    }
    let mut presets = Vec::new();
    for preset in PRESETS {
        let of: Vec<&BenchRow> = rows.iter().filter(|r| r.preset == preset).collect();
        if !of.is_empty() {
            let mean_ms = of.iter().map(|r| r.solve_ms.mean).sum::<f64>() / of.len() as f64;
            let mean_rollouts = of.iter().map(|r| r.mean_rollouts).sum::<f64>() / of.len() as f64;
            let percent_of_ts = 100.0 * mean_ms / (scenarios[0].ts * 1e3);
            presets.push(PresetMean { preset, mean_ms, percent_of_ts, mean_rollouts });
        }
    }
    Ok(Figures { repeat: repeat.get(), rows, presets })
}

/// The figures of car `car` of scenario `s`, driven alone `repeat` times.
pub fn measure_car(
    s: &Scenario,
    car: &CarEntry,
    repeat: NonZeroUsize,
) -> Result<BenchRow, BenchError> {
    let only = [car.id.clone()];
    let mut best: Vec<f64> = Vec::new();
    let (mut inner, mut rollouts) = (0.0, 0.0);
    let mut digest = None;
    for _ in 0..repeat.get() {
        let mut rows = Vec::new();
        let report = run_scenario(s, &only, Some(&mut rows));
        let run = &report.cars[0].run;
        if digest.get_or_insert_with(|| run.digest.clone()) != &run.digest {
            let (scenario, car) = (s.name.clone(), car.id.clone());
            return Err(BenchError::NotDeterministic { scenario, car });
        }
        let steps = &rows[0].1;
        if best.is_empty() {
            best = vec![f64::INFINITY; steps.len()];
            let mean = |f: &dyn Fn(&TelemetryRow) -> f64| {
                steps.iter().map(f).sum::<f64>() / steps.len() as f64
            };
            inner = mean(&|r| r.inner_iterations as f64);
            rollouts = mean(&|r| r.rollouts as f64);
        }
        for (b, r) in best.iter_mut().zip(steps) {
            *b = b.min(r.solve_ms);
        }
    }
    let summary = Summary::of(&best);
    Ok(BenchRow {
        scenario: s.name.clone(),
        car: car.id.clone(),
        preset: match &car.profile.controller {
            // The progress cost runs on a preset's solver but is its own variant here.
            ControllerConfig::Nmpc(t) if t.progress.is_some() => "progress",
            c => c.preset().map_or("-", |p| p.name()),
        },
        steps: best.len(),
        repeats: repeat.get(),
        solve_ms: summary,
        mean_inner_iterations: inner,
        mean_rollouts: rollouts,
        p99_over_ts: summary.p99 / (s.ts * 1e3),
    })
}

#[cfg(test)]
mod tests {
    use std::path::Path;

    use super::*;
    use crate::scenario::embedded;
    use crate::scenario::parse_scenario;

    #[test]
    fn figures_of_the_paper_track() {
        let path = Path::new(embedded::PAPER_SCENARIOS[0]);
        let s = parse_scenario(path, &embedded::read(path).unwrap(), embedded::read).unwrap();
        let f = measure(std::slice::from_ref(&s), NonZeroUsize::new(2).unwrap()).unwrap();
        let mut telemetry = Vec::new();
        run_scenario(&s, &[], Some(&mut telemetry));
        assert_eq!(f.repeat, 2);
        assert_eq!(f.rows.iter().map(|r| r.preset).collect::<Vec<_>>(), ["paper", "strict"]);
        for r in &f.rows {
            let (_, steps) = telemetry.iter().find(|(car, _)| *car == r.car).unwrap();
            assert_eq!((r.repeats, r.steps), (2, steps.len()), "{}", r.car);
            assert!(r.mean_inner_iterations >= 1.0 && r.mean_rollouts >= 1.0, "{r:?}");
            assert!(r.solve_ms.mean > 0.0 && r.solve_ms.p50 <= r.solve_ms.max, "{r:?}");
        }
        assert_eq!(f.presets.iter().map(|p| p.preset).collect::<Vec<_>>(), ["paper", "strict"]);
        let paper = &f.presets[0];
        assert_eq!(paper.mean_ms, f.rows[0].solve_ms.mean);
        assert_eq!(paper.percent_of_ts, 100.0 * paper.mean_ms / (s.ts * 1e3));
    }
}
