//! What a step reports, for the event log and the `events` publication. Each event carries the
//! race time it happened at (interpolated within the tick where that is known), and serialises
//! flat: `{"t_s": 12.3, "event": "lap_completed", "car": "a", ...}`.

use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

use super::results::{IncidentKind, OverReason};
use super::rules::RetireReason;

/// One thing that happened, at race time `t_s`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RaceEvent {
    pub t_s: f64,
    #[serde(flatten)]
    pub kind: EventKind,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(tag = "event", rename_all = "snake_case")]
pub enum EventKind {
    LapCompleted {
        car: String,
        /// 1-based.
        lap: u32,
        lap_time_s: f64,
        sectors_s: [f64; 3],
    },
    IncidentStarted {
        /// Index into [`super::Results::incidents`].
        incident: usize,
        kind: IncidentKind,
        cars: Vec<String>,
        x: f64,
        y: f64,
        /// For a car–car contact: the judgement (see `fault`).
        #[serde(default, skip_serializing_if = "Option::is_none")]
        fault: Option<super::fault::Fault>,
    },
    IncidentEnded {
        incident: usize,
        kind: IncidentKind,
        cars: Vec<String>,
        duration_s: f64,
        max_penetration_m: f64,
    },
    Retired {
        car: String,
        reason: RetireReason,
    },
    Finished {
        car: String,
        /// Finishing order, 1-based: the final position among finishers.
        position: u32,
        total_time_s: f64,
    },
    RaceOver {
        reason: OverReason,
    },
    /// `car` was at fault in `incident` and gets `seconds` added to its race time.
    Penalty {
        car: String,
        incident: usize,
        kind: super::fault::FaultKind,
        seconds: f64,
    },
    /// `car` took `passed`'s place in the race order (see `overtakes`), on its lap `lap`.
    Overtake {
        car: String,
        passed: String,
        lap: u32,
    },
}
