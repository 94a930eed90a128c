//! The experiment: a race of one car playing its excitation programme, and the dataset it
//! leaves.
//!
//! `pitwall sysid record` runs the scenario as `pitwall race` does (a race server and an agent
//! process, or in process with `--in-process`: the same world either way), so the car is the
//! race's car: same plant, same sensors, same clock. What the dataset holds is what the car's
//! agent was told and did: row `k` of the run folder's `telemetry.csv` is the true state at
//! `t = k·Ts` and the input applied over `[t, t + Ts]`; the measurement is that state through
//! the scenario's sensors ([`crate::sim::Sensors::measure`], a pure function of the seed,
//! the tick and the car, so it is exactly what the agent received). Each row is assigned to the
//! programme's segment playing at its time; rows after the programme, or of a car no longer
//! running, are left out.

use std::path::{Path, PathBuf};

use super::{Dataset, Sample, Segment};
use crate::control::excitation::Programme;
use crate::race::{read_run, ReadError};
use crate::scenario::{ControllerConfig, Scenario};

/// Why an experiment cannot be run or read back.
#[derive(Debug, thiserror::Error)]
pub enum RecordError {
    #[error("{path}: no car runs an excitation programme (a profile with controller = \"excitation\"); add one, or record with a scenario that has one, e.g. scenarios/sysid-pad.toml")]
    NoExcitationCar { path: PathBuf },
    #[error("{path}: car `{car}` is not in the scenario")]
    UnknownCar { path: PathBuf, car: String },
    #[error("{path}: car `{car}` runs profile `{profile}`, which is not an excitation programme")]
    NotExcitation { path: PathBuf, car: String, profile: String },
    #[error("{path}: time_limit_s = {limit} s ends the race before the programme of car `{car}` does ({duration} s); raise time_limit_s")]
    TooShort { path: PathBuf, car: String, limit: f64, duration: f64 },
    #[error("{path}: {error}")]
    Run { path: PathBuf, error: ReadError },
    #[error("{path}: no telemetry rows of car `{car}` while its programme played")]
    Empty { path: PathBuf, car: String },
}

/// The car of `scenario` that records (`car`, or the first with an excitation profile), its
/// index in the starting order and its programme; checks that the race lasts long enough.
pub fn experiment_car<'a>(
    scenario: &'a Scenario,
    car: Option<&str>,
) -> Result<(usize, &'a Programme), RecordError> {
    let path = scenario.path.clone();
    let is_excitation = |c: &crate::scenario::CarEntry| {
        matches!(c.profile.controller, ControllerConfig::Excitation(_))
    };
    let index =
        match car {
            Some(id) => scenario.cars.iter().position(|c| c.id == id).ok_or_else(|| {
                RecordError::UnknownCar { path: path.clone(), car: id.to_owned() }
            })?,
            None => scenario
                .cars
                .iter()
                .position(is_excitation)
                .ok_or_else(|| RecordError::NoExcitationCar { path: path.clone() })?,
        };
    let entry = &scenario.cars[index];
    let ControllerConfig::Excitation(programme) = &entry.profile.controller else {
        return Err(RecordError::NotExcitation {
            path,
            car: entry.id.clone(),
            profile: entry.profile.name.clone(),
        });
    };
    let duration = programme.duration_s();
    if scenario.time_limit_s + 1e-9 < duration {
        return Err(RecordError::TooShort {
            path,
            car: entry.id.clone(),
            limit: scenario.time_limit_s,
            duration,
        });
    }
    Ok((index, programme))
}

/// The dataset of car number `car` of `scenario` from the run folder `run_dir` of its race
/// (read back with [`read_run`], as the report reads it).
pub fn dataset_from_run(
    scenario: &Scenario,
    car: usize,
    programme: &Programme,
    run_dir: &Path,
) -> Result<Dataset, RecordError> {
    let id = &scenario.cars[car].id;
    let run =
        read_run(run_dir).map_err(|error| RecordError::Run { path: run_dir.to_owned(), error })?;
    let trace = run
        .cars
        .iter()
        .find(|c| &c.car == id)
        .ok_or_else(|| RecordError::Empty { path: run_dir.to_owned(), car: id.clone() })?;
    let segments =
        programme.segment.iter().map(|s| Segment { name: s.name.clone(), role: s.role }).collect();
    let mut samples = Vec::new();
    for k in trace.running() {
        let tick = trace.tick[k];
        let t = tick as f64 * scenario.ts;
        let Some((segment, _)) = programme.at(t) else { continue };
        let x = scenario.sensors.measure(scenario.seed, tick, car, &trace.x[k]);
        samples.push(Sample { t, segment, x, u: trace.u[k] });
    }
    if samples.is_empty() {
        return Err(RecordError::Empty { path: run_dir.to_owned(), car: id.clone() });
    }
    Ok(Dataset { ts: scenario.ts, segments, samples })
}
