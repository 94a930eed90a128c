//! The outcome of a race, as written to `results.json`: the leaderboard, the incidents and a
//! digest of everything that happened.
//!
//! Ranking ([`rank`]): finished cars by total time; then every other car (still running when
//! the race ended, or retired) by laps, then by progress; ties keep the starting order. The
//! gap to the leader is in seconds between finished cars, in laps otherwise.

use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

use super::rules::RetireReason;
use crate::stats::Summary;

/// What an incident was.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum IncidentKind {
    CarCar,
    CarObstacle,
    /// Part of the body outside the track.
    TrackLimits,
}

impl IncidentKind {
    pub fn name(&self) -> &'static str {
        match self {
            Self::CarCar => "car_car",
            Self::CarObstacle => "car_obstacle",
            Self::TrackLimits => "track_limits",
        }
    }
}

/// One contact, from the moment it began to the moment it ended.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Incident {
    pub kind: IncidentKind,
    /// Car ids involved: two for `car_car`, one otherwise.
    pub cars: Vec<String>,
    /// Index of the obstacle (in the scenario's order) for `car_obstacle`.
    pub obstacle: Option<usize>,
    pub t_start_s: f64,
    /// None while the contact goes on (or went on until the race ended).
    pub t_end_s: Option<f64>,
    /// Where the contact began: the contact point (m).
    pub x: f64,
    pub y: f64,
    /// Arc length of that point along the centre line (m).
    pub s_m: f64,
    /// Deepest penetration (m); for track limits, how far the body reached outside.
    pub max_penetration_m: f64,
    /// At the start: |v₁ − v₂| between two cars, the car's speed otherwise (m/s).
    pub relative_speed_mps: f64,
    /// For `car_car`: who was behind, who was at fault, and the penalty (see `fault`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub fault: Option<super::fault::Fault>,
    /// Under `contact = "physical"`: the sum of the impulses' magnitudes the contact took
    /// (N·s), and the largest normal closing speed at the contact point when one was applied
    /// (m/s). Absent under ghost and retire, and for a contact that never closed.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub impulse_ns: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub closing_speed_mps: Option<f64>,
    /// Under `contact = "physical"`, once the contact took an impulse: the largest |yaw rate|
    /// (rad/s) of its cars from that first impulse to [`SPIN_WINDOW_S`] after it. Above
    /// [`SPIN_YAW_RATE_RADPS`] the contact spun a car ([`Incident::spun`]).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub peak_yaw_rate_radps: Option<f64>,
}

/// How long after a contact's first impulse its cars' yaw rate is watched (s).
pub const SPIN_WINDOW_S: f64 = 1.0;
/// A yaw rate (rad/s) above which a car is spinning: about twice the paper cars' cornering
/// peak on the paper tracks (some 2.9 rad/s in the hairpins), and a full turn a second.
pub const SPIN_YAW_RATE_RADPS: f64 = 6.0;

impl Incident {
    /// The kind as tables print it, with the judgement of a car–car contact.
    pub fn kind_text(&self) -> String {
        match &self.fault {
            Some(f) => format!("{} ({})", self.kind.name(), f.describe()),
            None => self.kind.name().to_owned(),
        }
    }

    /// Whether the contact spun a car: a yaw rate above [`SPIN_YAW_RATE_RADPS`] within
    /// [`SPIN_WINDOW_S`] of its first impulse.
    pub fn spun(&self) -> bool {
        self.peak_yaw_rate_radps.is_some_and(|r| r > SPIN_YAW_RATE_RADPS)
    }

    pub fn duration_s(&self) -> Option<f64> {
        self.t_end_s.map(|t| t - self.t_start_s)
    }
}

/// Why the race ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum OverReason {
    /// Every car has finished or retired.
    NoCarRunning,
    /// The grace period after the leader's finish ran out.
    GraceExpired,
    /// The race's time limit was reached.
    TimeLimit,
}

/// Where a car's race stands.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum RaceStatus {
    Finished,
    Running,
    Retired,
}

/// [`Summary`] of solve times (ms), in a form that reads back from JSON.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct SolveMs {
    pub mean: f64,
    pub p50: f64,
    pub p99: f64,
    pub max: f64,
}

impl From<Summary> for SolveMs {
    fn from(s: Summary) -> Self {
        Self { mean: s.mean, p50: s.p50, p99: s.p99, max: s.max }
    }
}

/// One row of the leaderboard.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct Standing {
    /// 1-based, after [`rank`].
    pub position: u32,
    pub car: String,
    pub profile: String,
    pub status: RaceStatus,
    /// Why it retired, for a retired car.
    pub reason: Option<RetireReason>,
    pub laps: u32,
    /// Progress since the start (m): the tie-break between cars on the same lap.
    pub progress_m: f64,
    /// Race time at which the car finished, retired, or the race ended (s).
    pub total_time_s: f64,
    /// Time penalties for incidents it was at fault in (s): finished cars are ranked, and
    /// their gaps taken, by `total_time_s + penalty_s`.
    #[serde(default)]
    pub penalty_s: f64,
    pub best_lap_s: Option<f64>,
    pub lap_times_s: Vec<f64>,
    pub sector_times_s: Vec<[f64; 3]>,
    /// Behind the leader (s), between finished cars.
    pub gap_s: Option<f64>,
    /// Laps behind the leader, for a car that did not finish (or when the leader did not).
    pub laps_down: Option<u32>,
    /// Incidents the car was involved in, of every kind.
    pub incidents: usize,
    /// Overtakes it made (changes of race order in its favour, see `overtakes`).
    #[serde(default)]
    pub overtakes: u32,
    pub solve_ms: SolveMs,
    pub missed_ticks: u32,
    pub late_ticks: u32,
    /// The closest the car came to another car or an obstacle (m, negative: penetration), when
    /// that was within the near-miss margin.
    pub min_clearance_m: Option<f64>,
}

impl Standing {
    /// The race time as tables print it, with penalties: `41.250` or `41.250 + 5 pen.`.
    pub fn time_text(&self) -> String {
        if self.penalty_s > 0.0 {
            format!("{:.3} + {} pen.", self.total_time_s, self.penalty_s)
        } else {
            format!("{:.3}", self.total_time_s)
        }
    }

    /// The time a finished car is ranked by: its race time plus its penalties.
    pub fn ranked_time_s(&self) -> f64 {
        self.total_time_s + self.penalty_s
    }
}

/// Everything a race produced.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Results {
    pub track: String,
    pub ts: f64,
    pub laps: Option<u32>,
    /// Race time when the results were taken (s).
    pub time_s: f64,
    pub ticks: u64,
    /// None while the race is still on.
    pub over: Option<OverReason>,
    pub leaderboard: Vec<Standing>,
    pub incidents: Vec<Incident>,
    /// FNV-1a of every car's state at every tick and of every event: same inputs, same digest.
    pub digest: String,
}

/// Sorts the standings into race order and fills in position, gap and laps down.
pub fn rank(standings: &mut [Standing]) {
    standings.sort_by(|a, b| {
        let (fa, fb) = (a.status == RaceStatus::Finished, b.status == RaceStatus::Finished);
        match (fa, fb) {
            (true, true) => a.ranked_time_s().total_cmp(&b.ranked_time_s()),
            (true, false) => std::cmp::Ordering::Less,
            (false, true) => std::cmp::Ordering::Greater,
            (false, false) => b.laps.cmp(&a.laps).then(b.progress_m.total_cmp(&a.progress_m)),
        }
    });
    let Some(leader) = standings.first() else { return };
    let (finished, time, laps) =
        (leader.status == RaceStatus::Finished, leader.ranked_time_s(), leader.laps);
    for (i, s) in standings.iter_mut().enumerate() {
        s.position = i as u32 + 1;
        if finished && s.status == RaceStatus::Finished {
            (s.gap_s, s.laps_down) = (Some(s.ranked_time_s() - time), None);
        } else {
            (s.gap_s, s.laps_down) = (None, Some(laps.saturating_sub(s.laps)));
        }
    }
}
