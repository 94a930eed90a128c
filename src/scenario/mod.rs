//! Scenarios and agent profiles: the TOML schema, and its validation into values the rest of
//! the code can trust.
//!
//! Two stages, as everywhere in pitwall's configuration: [`raw`] is what serde read (unknown
//! keys refused, defaults on the fields); [`parse_scenario`] and [`parse_profile`] check it and
//! build a [`Scenario`] (track loaded, profiles resolved, ids checked) or a [`Profile`]. Every
//! refusal is a [`ConfigError`] naming file, line, column and field ([`locate`] finds them).
//!
//! Relative paths in a scenario (`track`, `cars[].profile`) are relative to the scenario file,
//! so that a scenario folder can be moved or run from any working directory. Reading the files
//! a scenario names is this module's only I/O, and it stays in the `load_*` functions: the
//! `parse_*` functions take the reader as an argument so that tests run on strings.
//!
//! The race keys (`clock`, `[rules]`, `cars[].credential`; all optional) are checked in
//! `rules`, which also maps them onto the world's [`crate::sim::RaceRules`].

pub mod embedded;
mod error;
pub mod locate;
mod profile;
pub mod raw;
mod rules;
pub mod sweep;
mod validate;

use std::io;
use std::path::{Path, PathBuf};
use std::sync::Arc;

pub use crate::control::profile::{ControllerConfig, Profile};
pub use error::{ConfigError, Location};
pub use profile::{file_stem, load_profile, parse_profile};
pub use raw::Clock;
pub use rules::{Credential, RulesConfig, DEFAULT_CONTACT_THRESHOLD_M};

use crate::model::{ActuatorLags, Plant, VehicleParams};
use crate::sim::Sensors;
use crate::track::{Obstacle, Track};

/// A validated race definition. Its `Debug` leaves out the source text, which may hold the
/// cars' credentials.
#[derive(Clone)]
pub struct Scenario {
    pub name: String,
    pub description: String,
    /// The scenario file, as given to [`load_scenario`].
    pub path: PathBuf,
    /// The TOML text as read, for the run folder ("the scenario as run").
    pub source: String,
    /// The track file, resolved against the scenario's folder.
    pub track_path: PathBuf,
    pub track: Arc<Track>,
    pub laps: u32,
    /// Control period Ts (s).
    pub ts: f64,
    /// Simulated time (s) at which the race ends.
    pub time_limit_s: f64,
    pub seed: u64,
    /// Static obstacles; anywhere, on the track or not (a parked car beside it is legitimate).
    pub obstacles: Vec<Obstacle>,
    /// In the order written: the starting order.
    pub cars: Vec<CarEntry>,
    pub plant: PlantConfig,
    /// Measurement noise on the states the agents see (`[sensors]`; none by default).
    pub sensors: Sensors,
    pub clock: Clock,
    /// The `[rules]` table; [`Scenario::race_rules`] gives the world's [`crate::sim::RaceRules`].
    pub rules: RulesConfig,
}

impl std::fmt::Debug for Scenario {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Scenario")
            .field("name", &self.name)
            .field("description", &self.description)
            .field("path", &self.path)
            .field("source", &format_args!("<{} bytes>", self.source.len()))
            .field("track_path", &self.track_path)
            .field("track", &self.track.name())
            .field("laps", &self.laps)
            .field("ts", &self.ts)
            .field("time_limit_s", &self.time_limit_s)
            .field("seed", &self.seed)
            .field("obstacles", &self.obstacles)
            .field("cars", &self.cars)
            .field("plant", &self.plant)
            .field("sensors", &self.sensors)
            .field("clock", &self.clock)
            .field("rules", &self.rules)
            .finish()
    }
}

/// One car of a scenario and the profile its agent runs.
#[derive(Debug, Clone, PartialEq)]
pub struct CarEntry {
    /// Unique in the scenario; `[A-Za-z0-9_-]+`, as it becomes part of Zenoh key expressions.
    pub id: String,
    /// The profile file, resolved against the scenario's folder.
    pub profile_path: PathBuf,
    pub profile: Profile,
    /// What the car's agent must present to join; none: any agent may drive it.
    pub credential: Option<Credential>,
    /// The lidar it carries, scanned by the race every `every` ticks (`[sensors.lidar]`).
    pub lidar: Option<crate::sim::lidar::LidarSpec>,
}

/// How the server simulates the cars.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlantConfig {
    /// Largest RK4 substep (s), at most `ts`.
    pub substep_s: f64,
    /// The true car, which the agents' profiles may or may not believe.
    pub vehicle: VehicleParams,
    /// The steering's dead time and lag and the motor's lag (`steering_dead_time_s`,
    /// `steering_tau_s`, `motor_tau_s`; none by default).
    pub lags: ActuatorLags,
}

impl PlantConfig {
    /// The plant the world simulates the cars with.
    pub fn plant(&self) -> Plant {
        let mut plant = Plant::new(self.vehicle);
        plant.substep = self.substep_s;
        plant.lags = self.lags;
        plant
    }
}

/// Reads a scenario file and every file it names (the track, the profiles), and validates it.
pub fn load_scenario(path: &Path) -> Result<Scenario, ConfigError> {
    let text = std::fs::read_to_string(path)
        .map_err(|error| ConfigError::Read { path: path.to_owned(), error })?;
    parse_scenario(path, &text, |p: &Path| std::fs::read_to_string(p))
}

/// Validates a scenario text. `path` is used in messages and to resolve the relative paths
/// inside; `read` reads the files they name (the file system in [`load_scenario`], a map in
/// tests).
pub fn parse_scenario(
    path: &Path,
    text: &str,
    read: impl Fn(&Path) -> io::Result<String>,
) -> Result<Scenario, ConfigError> {
    validate::scenario(path, text, &read)
}
#[cfg(test)]
mod tests;
