//! Messages the server sends: race info and join replies (query answers), ticks, events and
//! standings (publications).

use schemars::{json_schema, JsonSchema, Schema, SchemaGenerator};
use serde::{Deserialize, Serialize};

use super::codec::{Message, Version, LARGE_LIMIT, MEDIUM_LIMIT, SMALL_LIMIT};
use super::keys::{CarId, RaceId};
use crate::model::State;
use crate::sim::{OverReason, Standing};
use crate::track::Obstacle;

/// How the server's clock runs (see [`crate::scenario::Clock`]). The agent needs it to know whether a
/// slow solve stalls the race (lockstep) or makes its command late (realtime).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum ClockMode {
    /// Tick k waits for every live car's command for tick k (or a wall-clock timeout).
    Lockstep,
    /// Ticks on the wall clock every `Ts`; a command that misses its tick is late.
    Realtime,
}

/// The track, shipped whole so that an agent on another machine needs no files.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct TrackInfo {
    /// The track's name (its file stem, e.g. `track_a`).
    pub name: String,
    /// The F1TENTH centre-line CSV text, `x_m,y_m,w_tr_right_m,w_tr_left_m`, exactly as the
    /// server read it, so that both sides build the same track.
    pub csv: String,
}

/// One car of the race and whether an agent holds it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct CarSlot {
    pub id: CarId,
    /// The agent profile the scenario names for this car (e.g. `nmpc-paper`).
    pub profile: String,
    /// An agent has joined for this car (a second join is refused).
    pub taken: bool,
    /// The car's lidar, if it carries one: its scans come on `car/<car>/scan`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub lidar: Option<super::LidarInfo>,
}

/// Answer of the `info` queryable: everything an agent needs before it joins.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct RaceInfo {
    /// Protocol version; the hello of the protocol.
    pub v: Version,
    pub race: RaceId,
    pub track: TrackInfo,
    pub obstacles: Vec<Obstacle>,
    /// Laps to finish.
    pub laps: u32,
    /// Control period Ts (s).
    pub ts: f64,
    /// Race time (s) at which the race ends whatever the laps.
    pub time_limit_s: f64,
    pub clock: ClockMode,
    /// In starting order.
    pub cars: Vec<CarSlot>,
    /// Whether some car's profile in the scenario predicts its opponents from their plans:
    /// only then do agents publish theirs (`car/<car>/plan`), one message per car per tick
    /// that nobody would read otherwise.
    #[serde(default)]
    pub plans: bool,
}

impl Message for RaceInfo {
    const KIND: &'static str = "race info";
    const MAX_BYTES: usize = LARGE_LIMIT;
}

/// Whether a join was accepted.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
#[serde(tag = "result", rename_all = "snake_case", deny_unknown_fields)]
pub enum JoinOutcome {
    /// The car is the agent's. Every [`Command`](super::Command) it sends carries
    /// `session_key` as its proof, which binds the commands to this join.
    Accepted { session_key: String },
    /// Why not: unknown car, taken, bad credential, race over.
    Refused { reason: String },
}

/// What every refusal of a car that already has an agent says. A restarting agent asks again
/// for a while on this one: the car's previous agent may be hung (its token goes only when its
/// lease expires) or just killed (its token's end not yet seen by the server).
pub const REFUSED_TAKEN: &str = "is taken";

/// What every refusal of a join beyond the car's budget of wrong credentials says (the
/// credential was not read). Agents ask again after the time it names.
pub const REFUSED_RATE_LIMITED: &str = "too many wrong credentials";

/// Answer of the `join/<car>` queryable.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct JoinReply {
    pub v: Version,
    pub car: CarId,
    pub outcome: JoinOutcome,
}

impl Message for JoinReply {
    const KIND: &'static str = "join reply";
    const MAX_BYTES: usize = SMALL_LIMIT;
}

/// Where a car is in its race: `{"kind": "running"}`, `{"kind": "finished"}` or
/// `{"kind": "retired", "reason": "..."}`.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", try_from = "RawCarStatus")]
pub enum CarStatus {
    Running,
    Finished,
    /// Out of the race for good, with the rule or fault that retired it.
    Retired {
        reason: String,
    },
}

/// What [`CarStatus`] is read through: serde ignores extra fields next to the tag of a unit
/// variant even under `deny_unknown_fields`, so the wire form is checked here instead.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawCarStatus {
    kind: RawCarStatusKind,
    reason: Option<String>,
}

#[derive(Deserialize)]
#[serde(rename_all = "snake_case")]
enum RawCarStatusKind {
    Running,
    Finished,
    Retired,
}

impl TryFrom<RawCarStatus> for CarStatus {
    type Error = &'static str;
    fn try_from(raw: RawCarStatus) -> Result<Self, Self::Error> {
        match (raw.kind, raw.reason) {
            (RawCarStatusKind::Running, None) => Ok(CarStatus::Running),
            (RawCarStatusKind::Finished, None) => Ok(CarStatus::Finished),
            (RawCarStatusKind::Retired, Some(reason)) => Ok(CarStatus::Retired { reason }),
            (RawCarStatusKind::Retired, None) => Err("a retired car's status needs a \"reason\""),
            (_, Some(_)) => Err("only a retired car's status has a \"reason\""),
        }
    }
}

/// Written by hand: serde reads the status through [`RawCarStatus`], which the derive would
/// describe as one object with an optional `reason`, whatever the kind.
impl JsonSchema for CarStatus {
    fn schema_name() -> std::borrow::Cow<'static, str> {
        "CarStatus".into()
    }

    fn json_schema(_: &mut SchemaGenerator) -> Schema {
        let plain = |kind: &str, what: &str| {
            json_schema!({
                "description": what,
                "type": "object",
                "properties": { "kind": { "type": "string", "const": kind } },
                "required": ["kind"],
                "additionalProperties": false,
            })
        };
        json_schema!({
            "description": "Where a car is in its race, tagged by `kind`; `reason` comes with \
                `retired` only, and is required there",
            "oneOf": [
                plain("running", "Racing"),
                plain("finished", "Completed the race's laps"),
                {
                    "description": "Out of the race for good, with the rule or fault that \
                        retired it",
                    "type": "object",
                    "properties": {
                        "kind": { "type": "string", "const": "retired" },
                        "reason": { "type": "string" },
                    },
                    "required": ["kind", "reason"],
                    "additionalProperties": false,
                },
            ],
        })
    }
}

/// One car at a tick.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct CarTick {
    pub id: CarId,
    /// `[px, py, phi, vx, vy, omega]`, the plant's state (see [`crate::model`]).
    pub state: State,
    pub status: CarStatus,
    /// Laps completed.
    pub laps: u32,
}

/// The world at tick k, published on `tick` before the server waits for commands for k.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Tick {
    pub v: Version,
    /// k: commands answer with this number.
    pub tick: u64,
    /// Race time at tick k (s): `k * Ts`, in either clock.
    pub t: f64,
    /// The server's clock when it published this tick (ns since the Unix epoch; a tick
    /// published again carries the time of that publication). Not part of the race: an agent
    /// compares it with its own clock to estimate its delay and the clocks' offset.
    pub sent_ns: u64,
    /// Every car of the race, running or not: opponents are part of what an agent sees.
    pub cars: Vec<CarTick>,
}

impl Message for Tick {
    const KIND: &'static str = "tick";
    const MAX_BYTES: usize = MEDIUM_LIMIT;
}

/// A race event (lap, collision started/ended, track limits, penalty, retirement, finish).
/// The payload is the race world's own JSON, not read by the decoder, so that the world can
/// grow event kinds and fields without a protocol change. A client ignores kinds and fields it
/// does not know.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Event {
    pub v: Version,
    /// E.g. `lap_completed`, `incident_started`, `retired`; from the race world.
    pub kind: String,
    /// Race time of the event (s).
    pub t: f64,
    /// The event's fields: the race world's event without its tag and time.
    pub data: serde_json::Value,
}

impl Message for Event {
    const KIND: &'static str = "event";
    const MAX_BYTES: usize = SMALL_LIMIT;
}

/// What the server puts in [`Standings::data`]: the world's leaderboard as it stands. Not read
/// by the decoder (the wire keeps `data` free-form); its schema is the `data` of the
/// standings' schema.
#[derive(Debug, Clone, PartialEq, Serialize, JsonSchema)]
pub struct StandingsData {
    /// Ticks stepped.
    pub ticks: u64,
    /// Why the race ended; `null` while it is on.
    pub over: Option<OverReason>,
    /// One row per car, ranked.
    pub leaderboard: Vec<Standing>,
}

/// The live leaderboard, opaque JSON from the race world.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Standings {
    pub v: Version,
    /// Race time the standings are for (s).
    pub t: f64,
    /// The race world's leaderboard as it stands.
    pub data: serde_json::Value,
}

impl Message for Standings {
    const KIND: &'static str = "standings";
    const MAX_BYTES: usize = MEDIUM_LIMIT;
}
