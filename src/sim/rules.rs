//! The rules of a race: its length, what contact costs, when a car is out, and the grid.

use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

use crate::model::State;
use crate::sim::Body;
use crate::track::Track;

/// What happens when cars touch each other or an obstacle. Track limits are recorded under
/// every policy and never retire a car.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "mode", rename_all = "snake_case", deny_unknown_fields)]
pub enum ContactPolicy {
    /// Record only: cars pass through each other and through obstacles. For comparing
    /// controllers without one car's mistake ending another's race.
    Ghost,
    /// A car whose penetration into another car or an obstacle exceeds `threshold_m` is
    /// retired (reason `contact`); in a car–car contact both cars are, since the world does
    /// not judge fault.
    Retire { threshold_m: f64 },
    /// Rigid bodies: a contact is an impulse that changes both cars' speeds and yaw rates
    /// (obstacles, and with `walls` the track's edges, are fixed); see `impulse`.
    Physical {
        /// Coefficient of restitution in [0, 1]: the share of the normal closing speed
        /// that comes back as separating speed (0: no rebound, 1: elastic).
        restitution: f64,
        /// Coulomb friction coefficient at the contact (≥ 0): the tangential impulse is at
        /// most `friction` times the normal one.
        friction: f64,
        /// Whether the track's edges are barriers (the same contact model, fixed bodies).
        walls: bool,
    },
}

/// Restitution of `contact = "physical"` when the scenario does not say: plastic bumpers
/// and a light shell give a little back.
pub const DEFAULT_RESTITUTION: f64 = 0.3;
/// Contact friction of `contact = "physical"` when the scenario does not say: plastic on
/// plastic or on a foam barrier.
pub const DEFAULT_FRICTION: f64 = 0.5;

/// Why a car stopped racing.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum RetireReason {
    /// Its agent went away (liveliness lost, connection closed): reported by the caller.
    AgentLost,
    /// More than [`RaceRules::max_missed_ticks`] missed ticks in a row.
    MissedTicks,
    /// Less than [`RaceRules::stuck_progress_m`] of progress in [`RaceRules::stuck_after_s`].
    Stuck,
    /// Penetration beyond the threshold under [`ContactPolicy::Retire`].
    Contact,
    /// The plant's state stopped being finite (it should not; a guard, not a rule).
    InvalidState,
    /// Taken out by the caller for any other reason (an operator, a protocol violation).
    Withdrawn,
}

impl RetireReason {
    pub fn name(&self) -> &'static str {
        match self {
            Self::AgentLost => "agent_lost",
            Self::MissedTicks => "missed_ticks",
            Self::Stuck => "stuck",
            Self::Contact => "contact",
            Self::InvalidState => "invalid_state",
            Self::Withdrawn => "withdrawn",
        }
    }

    /// Whether the caller retires a car for this reason between two steps ([`World::retire`],
    /// [`World::report_missed`]), rather than the world in a step. Such a car was still on the
    /// track when the scans of its retirement's tick were taken: they come after the step
    /// before it.
    ///
    /// [`World::retire`]: super::World::retire
    /// [`World::report_missed`]: super::World::report_missed
    pub fn between_steps(&self) -> bool {
        match self {
            Self::AgentLost | Self::MissedTicks | Self::Withdrawn => true,
            Self::Stuck | Self::Contact | Self::InvalidState => false,
        }
    }
}

/// A race's rules. Every field has a default; [`RaceRules::validate`] names a bad one.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RaceRules {
    /// Control period Ts (s): one [`super::World::step`].
    pub ts: f64,
    /// Laps to finish; None for a race against the clock only.
    pub laps: Option<u32>,
    /// Race time (s) at which the race ends whatever happens.
    pub time_limit_s: f64,
    /// After the leader finishes, the others have this long to finish (s).
    pub grace_s: f64,
    pub contact: ContactPolicy,
    /// A car with more missed ticks than this in a row is retired.
    pub max_missed_ticks: u32,
    /// A car that gains less than `stuck_progress_m` in this long (s) is retired as stuck.
    pub stuck_after_s: f64,
    pub stuck_progress_m: f64,
    /// The steering stop (rad): commands beyond it are clamped, as the servo would.
    pub max_steer_rad: f64,
    /// Gaps to other cars and obstacles under this (m) count as near misses.
    pub near_miss_m: f64,
    /// Seconds added to the race time of a car at fault in a rear-end contact (0: none).
    pub rear_end_penalty_s: f64,
    /// Seconds added to the race time of a car at fault for blocking (0: none).
    pub blocking_penalty_s: f64,
}

impl Default for RaceRules {
    fn default() -> Self {
        Self {
            ts: 0.033,
            laps: Some(3),
            time_limit_s: 300.0,
            grace_s: 10.0,
            contact: ContactPolicy::Ghost,
            // One second at the paper's 30 Hz.
            max_missed_ticks: 30,
            stuck_after_s: 10.0,
            stuck_progress_m: 0.5,
            max_steer_rad: std::f64::consts::FRAC_PI_6,
            near_miss_m: 0.1,
            rear_end_penalty_s: 0.0,
            blocking_penalty_s: 0.0,
        }
    }
}

impl RaceRules {
    /// Checks every field; on failure names it (as the TOML key) and says what is wrong.
    pub fn validate(&self) -> Result<(), (&'static str, String)> {
        let positive = [
            ("ts", self.ts),
            ("time_limit_s", self.time_limit_s),
            ("stuck_after_s", self.stuck_after_s),
            ("max_steer_rad", self.max_steer_rad),
        ];
        for (name, v) in positive {
            if !v.is_finite() || v <= 0.0 {
                return Err((name, format!("must be a finite number > 0 (got {v})")));
            }
        }
        let non_negative = [
            ("grace_s", self.grace_s),
            ("stuck_progress_m", self.stuck_progress_m),
            ("near_miss_m", self.near_miss_m),
            ("rear_end_penalty_s", self.rear_end_penalty_s),
            ("blocking_penalty_s", self.blocking_penalty_s),
        ];
        for (name, v) in non_negative {
            if !v.is_finite() || v < 0.0 {
                return Err((name, format!("must be a finite number >= 0 (got {v})")));
            }
        }
        if self.laps == Some(0) {
            return Err(("laps", "must be at least 1 (leave it out for a timed race)".into()));
        }
        if let ContactPolicy::Retire { threshold_m } = self.contact {
            if !threshold_m.is_finite() || threshold_m < 0.0 {
                return Err((
                    "contact.threshold_m",
                    format!("must be a finite number >= 0 (got {threshold_m})"),
                ));
            }
        }
        if let ContactPolicy::Physical { restitution, friction, .. } = self.contact {
            if !(0.0..=1.0).contains(&restitution) {
                return Err((
                    "contact.restitution",
                    format!("must be a number in [0, 1] (got {restitution})"),
                ));
            }
            if !friction.is_finite() || friction < 0.0 {
                return Err((
                    "contact.friction",
                    format!("must be a finite number >= 0 (got {friction})"),
                ));
            }
        }
        Ok(())
    }
}

/// Distance between grid slots along the centre line (m).
pub const GRID_SPACING_M: f64 = 0.6;
/// Lateral offset of alternate grid slots (m).
pub const GRID_OFFSET_M: f64 = 0.5;
/// Room a staggered slot leaves between the body and the edge at least (m).
const GRID_MARGIN_M: f64 = 0.25;

/// The standing start: car `i` on the centre line `0.6 (i + 1)` m behind the start line, at
/// rest, facing along the line; alternately 0.5 m left and right of it (car 0 left) where the
/// track leaves at least 0.25 m between the body and the edge on both sides, else on the line.
pub fn grid(track: &Track, body: &Body, n: usize) -> Vec<State> {
    let l = track.length();
    let room = GRID_OFFSET_M + 0.5 * body.width + GRID_MARGIN_M;
    (0..n)
        .map(|i| {
            let s = (l - GRID_SPACING_M * (i + 1) as f64).rem_euclid(l);
            let centre = track.point_at(s);
            let proj = track.project(centre, None);
            let k = track.index_at(s);
            let wide = track.width_left(k).min(track.width_right(k)) >= room;
            let side = if i % 2 == 0 { 1.0 } else { -1.0 };
            let off = if wide { side * GRID_OFFSET_M } else { 0.0 };
            let (sn, cs) = proj.heading.sin_cos();
            [centre[0] - off * sn, centre[1] + off * cs, proj.heading, 0.0, 0.0, 0.0]
        })
        .collect()
}
