//! What serde reads from a scenario or profile file, before any check: the schema, with its
//! defaults written on the fields. Unknown keys are refused everywhere (`deny_unknown_fields`)
//! because a misspelt key that is silently ignored runs a different race than the one written.

use serde::Deserialize;

use crate::model::VehicleParams;
use crate::nmpc::tuning::TuningOverrides;
use crate::pure_pursuit::PurePursuitTuning;
use crate::track::Obstacle;

/// A scenario file as read.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawScenario {
    /// Defaults to the file name without `.toml`.
    #[serde(default)]
    pub name: Option<String>,
    #[serde(default)]
    pub description: String,
    /// Track CSV, relative to the scenario file.
    pub track: String,
    #[serde(default = "default_laps")]
    pub laps: u32,
    /// Control period Ts (s); the paper's 30 Hz loop.
    #[serde(default = "default_ts")]
    pub ts: f64,
    /// Simulated time (s) at which the race ends whoever has finished.
    #[serde(default = "default_time_limit_s")]
    pub time_limit_s: f64,
    #[serde(default)]
    pub seed: u64,
    #[serde(default)]
    pub obstacles: Vec<Obstacle>,
    /// Required in practice; defaulted so that "no cars" gets a message saying what to add.
    #[serde(default)]
    pub cars: Vec<RawCar>,
    #[serde(default)]
    pub plant: RawPlant,
}

/// One `[[cars]]` entry.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawCar {
    pub id: String,
    /// Agent profile, relative to the scenario file.
    pub profile: String,
}

/// The `[plant]` table: how the server simulates the cars.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawPlant {
    /// Largest RK4 substep (s).
    #[serde(default = "default_substep_s")]
    pub substep_s: f64,
    /// The true car; defaults to the paper's identified parameters.
    #[serde(default)]
    pub vehicle: VehicleParams,
}

impl Default for RawPlant {
    fn default() -> Self {
        Self { substep_s: default_substep_s(), vehicle: VehicleParams::default() }
    }
}

/// Which controller a profile runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ControllerKind {
    Nmpc,
    PurePursuit,
}

impl ControllerKind {
    pub fn name(self) -> &'static str {
        match self {
            ControllerKind::Nmpc => "nmpc",
            ControllerKind::PurePursuit => "pure-pursuit",
        }
    }

    /// The table that holds this controller's tuning.
    pub fn table(self) -> &'static str {
        match self {
            ControllerKind::Nmpc => "nmpc",
            ControllerKind::PurePursuit => "pure_pursuit",
        }
    }
}

/// An agent profile file as read.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawProfile {
    /// Defaults to the file name without `.toml`.
    #[serde(default)]
    pub name: Option<String>,
    #[serde(default)]
    pub description: String,
    pub controller: ControllerKind,
    /// Only with `controller = "nmpc"`; absent means the `paper` preset unchanged.
    #[serde(default)]
    pub nmpc: Option<TuningOverrides>,
    /// Only with `controller = "pure-pursuit"`; absent means its defaults.
    #[serde(default)]
    pub pure_pursuit: Option<PurePursuitTuning>,
    /// The model the controller believes; defaults to the true (paper's) parameters.
    #[serde(default)]
    pub vehicle: VehicleParams,
}

fn default_laps() -> u32 {
    1
}

fn default_ts() -> f64 {
    0.033
}

fn default_time_limit_s() -> f64 {
    600.0
}

fn default_substep_s() -> f64 {
    0.001
}
