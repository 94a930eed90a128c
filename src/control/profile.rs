//! Agent profiles as the controllers take them: which controller a car runs, its tuning, and
//! the vehicle model it believes. Reading and validating a profile file is
//! [`crate::scenario`]'s job; these are the values it builds.

use serde::{Deserialize, Serialize};

use crate::control::excitation::Programme;
use crate::control::follow_gap::FollowTheGapTuning;
use crate::control::nmpc::tuning::{NmpcTuning, Preset};
use crate::control::pure_pursuit::PurePursuitTuning;
use crate::model::VehicleParams;

/// A validated agent profile.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Profile {
    pub name: String,
    pub description: String,
    pub controller: ControllerConfig,
    /// The prediction model's parameters, which may differ from the plant's on purpose.
    pub vehicle: VehicleParams,
    /// An agent in a realtime race predicts the car's state over its link's delay before each
    /// step (`agent::latency`). Written out only when off, so that the records of races
    /// before it existed stay as they were.
    #[serde(skip_serializing_if = "is_true")]
    pub compensate_link_delay: bool,
}

fn is_true(b: &bool) -> bool {
    *b
}

/// The closed set of controller variants, each with its resolved tuning.
// A race holds a handful of these, built once: not worth a Box in every match.
#[allow(clippy::large_enum_variant)]
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum ControllerConfig {
    Nmpc(NmpcTuning),
    PurePursuit(PurePursuitTuning),
    FollowTheGap(FollowTheGapTuning),
    Excitation(Programme),
}

impl ControllerConfig {
    /// `"nmpc"`, `"pure-pursuit"`, `"follow-the-gap"` or `"excitation"`, as written in a
    /// profile's `controller` key.
    pub fn variant_name(&self) -> &'static str {
        match self {
            ControllerConfig::Nmpc(_) => ControllerKind::Nmpc.name(),
            ControllerConfig::PurePursuit(_) => ControllerKind::PurePursuit.name(),
            ControllerConfig::FollowTheGap(_) => ControllerKind::FollowTheGap.name(),
            ControllerConfig::Excitation(_) => ControllerKind::Excitation.name(),
        }
    }

    /// Whether this controller predicts the other cars from their plans: an NMPC that keeps
    /// clear of opponents (`max_opponents > 0`). A race whose cars all answer no has nobody
    /// to publish plans to.
    pub fn reads_plans(&self) -> bool {
        matches!(self, ControllerConfig::Nmpc(t) if t.max_opponents > 0)
    }

    /// The NMPC preset the tuning started from, so that every result can say which one ran.
    pub fn preset(&self) -> Option<Preset> {
        match self {
            ControllerConfig::Nmpc(t) => Some(t.preset),
            ControllerConfig::PurePursuit(_)
            | ControllerConfig::FollowTheGap(_)
            | ControllerConfig::Excitation(_) => None,
        }
    }
}

/// Which controller a profile runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ControllerKind {
    Nmpc,
    PurePursuit,
    /// Follow the gap on the lidar scan: needs a car with a lidar.
    FollowTheGap,
    /// The system-identification driver: plays an excitation programme.
    Excitation,
}

impl ControllerKind {
    pub fn name(self) -> &'static str {
        match self {
            ControllerKind::Nmpc => "nmpc",
            ControllerKind::PurePursuit => "pure-pursuit",
            ControllerKind::FollowTheGap => "follow-the-gap",
            ControllerKind::Excitation => "excitation",
        }
    }

    /// The table that holds this controller's tuning.
    pub fn table(self) -> &'static str {
        match self {
            ControllerKind::Nmpc => "nmpc",
            ControllerKind::PurePursuit => "pure_pursuit",
            ControllerKind::FollowTheGap => "follow_the_gap",
            ControllerKind::Excitation => "excitation",
        }
    }
}
