//! Messages an agent sends: the join request (a query payload), commands and plans
//! (publications).

use std::f64::consts::FRAC_PI_2;

use schemars::{json_schema, JsonSchema, Schema, SchemaGenerator};
use serde::{Deserialize, Serialize};

use super::codec::{Message, Version, SMALL_LIMIT};
use super::keys::CarId;
use crate::model::Input;

/// Payload of the query on `join/<car>`: an agent claims a car.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct JoinRequest {
    pub v: Version,
    /// Must equal the `<car>` of the key the query was sent on.
    pub car: CarId,
    /// What the scenario (or the race operator) gave this agent to prove it may drive `car`.
    pub credential: String,
    /// Free text naming the agent program, for the logs and the report (e.g. `pitwall 0.1.0`).
    pub agent: String,
}

impl Message for JoinRequest {
    const KIND: &'static str = "join request";
    const MAX_BYTES: usize = SMALL_LIMIT;
}

/// How the solve that produced a command ended. The wire's own copy of
/// [`crate::control::nmpc::SolveStatus`], so that the solver can change without a protocol change.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum SolveStatus {
    Converged,
    MaxIterations,
    OutOfTime,
    Failed,
}

impl SolveStatus {
    /// The wire string (`"max_iterations"`, ...): what the JSON carries and the proof signs.
    pub fn as_str(self) -> &'static str {
        match self {
            SolveStatus::Converged => "converged",
            SolveStatus::MaxIterations => "max_iterations",
            SolveStatus::OutOfTime => "out_of_time",
            SolveStatus::Failed => "failed",
        }
    }
}

impl From<crate::control::nmpc::SolveStatus> for SolveStatus {
    fn from(s: crate::control::nmpc::SolveStatus) -> Self {
        use crate::control::nmpc::SolveStatus as S;
        match s {
            S::Converged => SolveStatus::Converged,
            S::MaxIterations => SolveStatus::MaxIterations,
            S::OutOfTime => SolveStatus::OutOfTime,
            S::Failed => SolveStatus::Failed,
        }
    }
}

/// What the controller did to produce a command, for the telemetry and the solve-time figures.
/// Controllers without a solver (pure pursuit) report `converged` and zero iterations.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct SolveStats {
    pub status: SolveStatus,
    /// Wall-clock time of the controller step (ms): what has to fit in `Ts`. Reported, never
    /// used to decide anything. Outside [0, 60000] the command still decodes, but the server
    /// refuses it as `out_of_range`.
    #[schemars(range(min = 0.0, max = Command::MAX_SOLVE_MS))]
    pub solve_ms: f64,
    pub inner_iterations: u64,
    pub outer_iterations: u64,
}

impl SolveStats {
    /// From a controller's answer: the whole step's time, the solver's iterations if any.
    pub fn from_control(c: &crate::control::Answer) -> Self {
        let (inner, outer) =
            c.solve.map_or((0, 0), |r| (r.inner_iterations as u64, r.outer_iterations as u64));
        Self {
            status: c.status().into(),
            solve_ms: c.compute_s * 1e3,
            inner_iterations: inner,
            outer_iterations: outer,
        }
    }
}

/// An agent's command for tick k, published on `car/<car>/cmd`.
///
/// Its schema states the ranges the server enforces (`input`, `stats.solve_ms`): a command
/// outside them decodes, but the server refuses it as `out_of_range` (see [`Command::validate`]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Command {
    pub v: Version,
    /// Must equal the `<car>` of the key it was published on.
    pub car: CarId,
    /// The tick this command answers: the `tick` of the Tick it was computed from.
    pub tick: u64,
    /// `[d, delta]`: duty in [-1, 1] (negative: reverse), steering angle in [-π/2, π/2] rad.
    /// Outside these ranges
    /// the command still decodes, but the server refuses it as `out_of_range`.
    #[schemars(schema_with = "input_schema")]
    pub input: Input,
    pub stats: SolveStats,
    /// Binds the command to the join and to itself: HMAC-SHA256 under the `session_key` of the
    /// accepted [`JoinReply`](super::JoinReply) over this command's race, car, tick, input and
    /// stats, as 64 lowercase hex digits (`docs/protocol.md` §3.4). Lifted off the wire, it
    /// proves nothing for any other command.
    #[schemars(regex(pattern = r"^[0-9a-f]{64}$"))]
    pub proof: String,
}

/// `[d, delta]` with the ranges of [`Command::D_RANGE`] and [`Command::DELTA_RANGE`]: the
/// derive would only say "two numbers" (the field's doc comment is its description).
fn input_schema(_: &mut SchemaGenerator) -> Schema {
    let ((d_lo, d_hi), (delta_lo, delta_hi)) = (Command::D_RANGE, Command::DELTA_RANGE);
    json_schema!({
        "type": "array",
        "prefixItems": [
            { "description": "d: duty", "type": "number", "minimum": d_lo, "maximum": d_hi },
            {
                "description": "delta: steering angle (rad)",
                "type": "number",
                "minimum": delta_lo,
                "maximum": delta_hi,
            },
        ],
        "items": false,
        "minItems": 2,
    })
}

impl Message for Command {
    const KIND: &'static str = "command";
    const MAX_BYTES: usize = SMALL_LIMIT;
}

/// Why a decoded command cannot be applied.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum InvalidCommand {
    #[error("command of car {car} for tick {tick}: {name} is not finite ({value})")]
    NotFinite { car: CarId, tick: u64, name: &'static str, value: f64 },
    #[error("command of car {car} for tick {tick}: {name} = {value} is outside [{lo}, {hi}]")]
    OutOfRange { car: CarId, tick: u64, name: &'static str, value: f64, lo: f64, hi: f64 },
    #[error(
        "command of car {car} for tick {tick}: solve_ms = {value} is not a number in [0, {}]",
        Command::MAX_SOLVE_MS
    )]
    BadSolveTime { car: CarId, tick: u64, value: f64 },
}

impl Command {
    /// Duty cycle range: [0, 1] is eq. (3)'s; a negative duty is the plant's reverse gear
    /// (walking pace, for getting out of a wall: [`crate::model::Plant::REVERSE_MPS`]).
    pub const D_RANGE: (f64, f64) = (-1.0, 1.0);
    /// Steering range the protocol admits (rad). A car's own steering limit is tighter and is
    /// the plant's business.
    pub const DELTA_RANGE: (f64, f64) = (-FRAC_PI_2, FRAC_PI_2);
    /// Longest solve time a command may report (ms): a minute. No step of a control loop at
    /// tens of hertz takes that, and a bound keeps one car's sums of solve times finite.
    pub const MAX_SOLVE_MS: f64 = 60_000.0;

    /// Checks that the command can be applied as sent. Out-of-range inputs are **rejected, not
    /// clamped**: every controller here projects onto its input box, so an input outside the
    /// protocol's box is a bug or an attack, and the server should treat it like a missing
    /// command (hold the last valid one, count a miss) rather than silently drive with a value
    /// the agent never meant. Solve times that are not finite, negative or above
    /// [`Self::MAX_SOLVE_MS`] are rejected too: they would poison the solve-time statistics.
    pub fn validate(&self) -> Result<(), InvalidCommand> {
        let (car, tick) = (self.car.clone(), self.tick);
        let inputs =
            [("d", self.input[0], Self::D_RANGE), ("delta", self.input[1], Self::DELTA_RANGE)];
        for (name, value, (lo, hi)) in inputs {
            if !value.is_finite() {
                return Err(InvalidCommand::NotFinite { car, tick, name, value });
            }
            if !(lo..=hi).contains(&value) {
                return Err(InvalidCommand::OutOfRange { car, tick, name, value, lo, hi });
            }
        }
        let ms = self.stats.solve_ms;
        if !(0.0..=Self::MAX_SOLVE_MS).contains(&ms) {
            return Err(InvalidCommand::BadSolveTime { car, tick, value: ms });
        }
        Ok(())
    }
}

/// The agent's predicted trajectory from tick k, published on `car/<car>/plan` (optional):
/// for viewers, and for opponents that want to avoid it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Plan {
    pub v: Version,
    pub car: CarId,
    pub tick: u64,
    /// Predicted positions `[px, py]`, one per step of the horizon.
    pub positions: Vec<[f64; 2]>,
}

impl Message for Plan {
    const KIND: &'static str = "plan";
    const MAX_BYTES: usize = SMALL_LIMIT;
}
