//! What serde reads from a scenario or profile file, before any check: the schema, with its
//! defaults written on the fields. Unknown keys are refused everywhere (`deny_unknown_fields`)
//! because a misspelt key that is silently ignored runs a different race than the one written.

use serde::{Deserialize, Serialize};

use crate::control::excitation::Programme;
use crate::control::follow_gap::FollowTheGapTuning;
use crate::control::nmpc::tuning::TuningOverrides;
pub use crate::control::profile::ControllerKind;
use crate::control::pure_pursuit::PurePursuitTuning;
use crate::model::VehicleParams;
use crate::sim::{RaceRules, Sensors};
use crate::track::Obstacle;

/// How the server's clock runs.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Clock {
    /// Tick k waits until every running car's command for tick k is in, or until
    /// `rules.tick_timeout_ms` of wall-clock time have passed: then the car's last command is
    /// held for the tick and a missed tick is counted. Nothing that decides the race depends
    /// on the wall clock unless a timeout fires, so the same scenario gives the same race.
    #[default]
    Lockstep,
    /// A tick every Ts of wall-clock time, whoever is ready. A tick for which no new command
    /// has arrived holds the car's last command and counts a missed tick; a command computed
    /// for an earlier tick that arrives later is applied at the next tick and counted late
    /// (the race does not go back in time for it). A solve that takes 1.5 Ts therefore costs
    /// one missed tick and one late one. Measures whether a controller keeps up, as the
    /// paper's 30 Hz loop had to; not reproducible.
    Realtime,
}

impl Clock {
    pub fn name(self) -> &'static str {
        match self {
            Clock::Lockstep => "lockstep",
            Clock::Realtime => "realtime",
        }
    }
}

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
    /// Measurement noise on what the agents are told; none by default.
    #[serde(default)]
    pub sensors: Sensors,
    /// `"lockstep"` (the default: reproducible) or `"realtime"`.
    #[serde(default)]
    pub clock: Clock,
    #[serde(default)]
    pub rules: RawRules,
}

/// One `[[cars]]` entry.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawCar {
    pub id: String,
    /// Agent profile, relative to the scenario file.
    pub profile: String,
    /// What an agent must present to drive this car; none: any agent may.
    #[serde(default)]
    pub credential: Option<String>,
    /// Whether the car carries the scenario's `[sensors.lidar]`; absent: it does, if there is
    /// one.
    #[serde(default)]
    pub lidar: Option<bool>,
}

/// What contact costs, as written in `[rules]`.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ContactMode {
    /// Contacts are recorded, never penalised: for comparing controllers.
    #[default]
    Ghost,
    /// Penetration beyond `contact_threshold_m` retires the car (both cars, car on car).
    Retire,
    /// Rigid-body impulses with `restitution` and `friction`; `walls` makes the edges barriers.
    Physical,
}

/// The `[rules]` table; the defaults are the world's ([`RaceRules::default`]).
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawRules {
    #[serde(default)]
    pub contact: ContactMode,
    /// Only with `contact = "retire"`; default [`super::rules::DEFAULT_CONTACT_THRESHOLD_M`].
    #[serde(default)]
    pub contact_threshold_m: Option<f64>,
    /// Only with `contact = "physical"`; default [`crate::sim::rules::DEFAULT_RESTITUTION`].
    #[serde(default)]
    pub restitution: Option<f64>,
    /// Only with `contact = "physical"`; default [`crate::sim::rules::DEFAULT_FRICTION`].
    #[serde(default)]
    pub friction: Option<f64>,
    /// Only with `contact = "physical"`; default false.
    #[serde(default)]
    pub walls: Option<bool>,
    #[serde(default = "default_grace_s")]
    pub grace_s: f64,
    #[serde(default = "default_max_missed_ticks")]
    pub max_missed_ticks: u32,
    #[serde(default = "default_stuck_after_s")]
    pub stuck_after_s: f64,
    /// Lockstep: wall-clock wait for a command before the last one is held (ms).
    #[serde(default = "default_tick_timeout_ms")]
    pub tick_timeout_ms: u64,
    /// Seconds added to the race time of the car behind in a rear-end contact (0: none).
    #[serde(default)]
    pub rear_end_penalty_s: f64,
    /// Seconds added to the race time of the car ahead that blocked into a contact (0: none).
    #[serde(default)]
    pub blocking_penalty_s: f64,
}

impl Default for RawRules {
    fn default() -> Self {
        Self {
            contact: ContactMode::default(),
            contact_threshold_m: None,
            restitution: None,
            friction: None,
            walls: None,
            grace_s: default_grace_s(),
            max_missed_ticks: default_max_missed_ticks(),
            stuck_after_s: default_stuck_after_s(),
            tick_timeout_ms: default_tick_timeout_ms(),
            rear_end_penalty_s: 0.0,
            blocking_penalty_s: 0.0,
        }
    }
}

fn default_grace_s() -> f64 {
    RaceRules::default().grace_s
}

fn default_max_missed_ticks() -> u32 {
    RaceRules::default().max_missed_ticks
}

fn default_stuck_after_s() -> f64 {
    RaceRules::default().stuck_after_s
}

/// Two seconds: far above any solve the paper's controllers need (a few ms), short enough
/// that a hung agent does not stall a race for long before it is counted missing.
fn default_tick_timeout_ms() -> u64 {
    2000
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
    /// Time from a steering command to the servo's response (s); 0: none.
    #[serde(default)]
    pub steering_dead_time_s: f64,
    /// Time constant of the steering's first-order lag (s); 0: none.
    #[serde(default)]
    pub steering_tau_s: f64,
    /// Time constant of the duty's first-order lag (s); 0: none.
    #[serde(default)]
    pub motor_tau_s: f64,
}

impl Default for RawPlant {
    fn default() -> Self {
        Self {
            substep_s: default_substep_s(),
            vehicle: VehicleParams::default(),
            steering_dead_time_s: 0.0,
            steering_tau_s: 0.0,
            motor_tau_s: 0.0,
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
    /// Only with `controller = "follow-the-gap"`; absent means its defaults.
    #[serde(default)]
    pub follow_the_gap: Option<FollowTheGapTuning>,
    /// Only with `controller = "excitation"`, and then required: the programme.
    #[serde(default)]
    pub excitation: Option<Programme>,
    /// The model the controller believes; defaults to the true (paper's) parameters.
    #[serde(default)]
    pub vehicle: VehicleParams,
    /// In a realtime race over Zenoh, predict the car's state forward over the link's delay
    /// before each step (`src/agent/latency.rs`); `false` steps from the measured state.
    #[serde(default = "yes")]
    pub compensate_link_delay: bool,
}

fn yes() -> bool {
    true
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
