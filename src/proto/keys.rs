//! Every Zenoh key expression of a race, in one place, and the ids that go into them.
//!
//! Everything lives under `pitwall/<race>/`. Race and car ids are validated newtypes
//! ([`RaceId`], [`CarId`]): `[A-Za-z0-9_-]+`, at most [`MAX_ID_LEN`] bytes. That is what makes
//! the functions here infallible and safe: an id can never carry `/`, `*`, `$`, `?`, `#` or
//! whitespace, so a hostile car id cannot address another car's topic, widen a subscription
//! into a wildcard or break out of the race's prefix.
//!
//! | key | who | what |
//! | --- | --- | --- |
//! | `pitwall/<race>/info` | server queryable | [`RaceInfo`](super::RaceInfo) |
//! | `pitwall/<race>/join/<car>` | server queryable | [`JoinRequest`] → [`JoinReply`] |
//! | `pitwall/<race>/tick` | server publishes | [`Tick`](super::Tick) |
//! | `pitwall/<race>/car/<car>/cmd` | agent publishes | [`Command`](super::Command) |
//! | `pitwall/<race>/car/<car>/plan` | agent publishes | [`Plan`](super::Plan) |
//! | `pitwall/<race>/events` | server publishes | [`Event`](super::Event) |
//! | `pitwall/<race>/standings` | server publishes, queryable | [`Standings`](super::Standings) |
//! | `pitwall/<race>/agents/<car>` | agent liveliness token | presence |
//!
//! [`JoinRequest`]: super::JoinRequest
//! [`JoinReply`]: super::JoinReply

use std::fmt;
use std::str::FromStr;

use schemars::{json_schema, JsonSchema, Schema, SchemaGenerator};
use serde::{Deserialize, Serialize};

/// The first chunk of every key: one namespace for the whole system, so that a Zenoh network
/// shared with other applications never sees pitwall traffic on its keys.
pub const ROOT: &str = "pitwall";

/// Longest race or car id, in bytes. Ids end up in key expressions, file names and report
/// tables; 64 is plenty for a name and bounds what a hostile peer can make us store.
pub const MAX_ID_LEN: usize = 64;

/// Why a string is not an id, or a key is not one of ours.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum KeyError {
    #[error("{what} id is empty: use letters, digits, '_' or '-'")]
    EmptyId { what: &'static str },
    #[error("{what} id is {len} bytes long: at most {MAX_ID_LEN} are allowed")]
    IdTooLong { what: &'static str, len: usize },
    #[error(
        "{what} id {id:?} contains {bad:?}: only letters, digits, '_' and '-' are allowed \
         (it becomes part of a Zenoh key expression)"
    )]
    BadIdChar { what: &'static str, id: String, bad: char },
    #[error("key expression {key:?} is not a pitwall key: {why}")]
    NotOurs { key: String, why: &'static str },
}

/// The id grammar of [`check_id`] as a JSON Schema `pattern` (anchored: JSON Schema patterns
/// match anywhere in the string otherwise).
pub const ID_PATTERN: &str = "^[A-Za-z0-9_-]{1,64}$";

/// The schema of an id: a string of the grammar. `maxLength` counts characters and
/// [`MAX_ID_LEN`] bytes, which is the same for the ASCII the pattern allows.
fn id_schema(what: &str) -> Schema {
    json_schema!({
        "description": format!(
            "A {what} id: ASCII letters, digits, '_' and '-', 1 to {MAX_ID_LEN} bytes"
        ),
        "type": "string",
        "pattern": ID_PATTERN,
        "minLength": 1,
        "maxLength": MAX_ID_LEN,
    })
}

/// Checks the id grammar shared by races and cars.
fn check_id(what: &'static str, id: &str) -> Result<(), KeyError> {
    if id.is_empty() {
        return Err(KeyError::EmptyId { what });
    }
    if id.len() > MAX_ID_LEN {
        return Err(KeyError::IdTooLong { what, len: id.len() });
    }
    if let Some(bad) = id.chars().find(|&c| !(c.is_ascii_alphanumeric() || c == '_' || c == '-')) {
        // Truncate what we echo back: the id may be hostile and huge.
        let shown: String = id.chars().take(MAX_ID_LEN).collect();
        return Err(KeyError::BadIdChar { what, id: shown, bad });
    }
    Ok(())
}

macro_rules! id_type {
    ($(#[$doc:meta])* $name:ident, $what:literal) => {
        $(#[$doc])*
        ///
        /// Serialized as a plain JSON string; deserializing validates, so a message carrying a
        /// malformed id fails to decode instead of reaching the race logic.
        #[derive(Debug, Clone, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
        #[serde(try_from = "String", into = "String")]
        pub struct $name(String);

        impl $name {
            /// Validates `id`: `[A-Za-z0-9_-]+`, at most [`MAX_ID_LEN`] bytes.
            pub fn new(id: impl Into<String>) -> Result<Self, KeyError> {
                let id = id.into();
                check_id($what, &id)?;
                Ok(Self(id))
            }

            pub fn as_str(&self) -> &str {
                &self.0
            }
        }

        /// Written by hand: serde reads the id through `String` and [`check_id`], which the
        /// derive cannot see.
        impl JsonSchema for $name {
            fn schema_name() -> std::borrow::Cow<'static, str> {
                stringify!($name).into()
            }

            fn json_schema(_: &mut SchemaGenerator) -> Schema {
                id_schema($what)
            }
        }

        impl fmt::Display for $name {
            fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
                f.write_str(&self.0)
            }
        }

        impl AsRef<str> for $name {
            fn as_ref(&self) -> &str {
                &self.0
            }
        }

        impl FromStr for $name {
            type Err = KeyError;
            fn from_str(s: &str) -> Result<Self, KeyError> {
                Self::new(s)
            }
        }

        impl TryFrom<String> for $name {
            type Error = KeyError;
            fn try_from(s: String) -> Result<Self, KeyError> {
                Self::new(s)
            }
        }

        impl TryFrom<&str> for $name {
            type Error = KeyError;
            fn try_from(s: &str) -> Result<Self, KeyError> {
                Self::new(s)
            }
        }

        impl From<$name> for String {
            fn from(id: $name) -> String {
                id.0
            }
        }
    };
}

id_type!(
    /// A race id: the `<race>` chunk of every key.
    RaceId,
    "race"
);
id_type!(
    /// A car id: the `<car>` chunk of per-car keys (the scenario's `cars[].id`).
    CarId,
    "car"
);

fn prefix(race: &RaceId) -> String {
    format!("{ROOT}/{race}")
}

/// `pitwall/<race>/info`: the server's queryable answering [`RaceInfo`](super::RaceInfo).
pub fn info(race: &RaceId) -> String {
    format!("{}/info", prefix(race))
}

/// `pitwall/<race>/join/<car>`: the query an agent sends to claim `car`.
pub fn join(race: &RaceId, car: &CarId) -> String {
    format!("{}/join/{car}", prefix(race))
}

/// `pitwall/<race>/join/*`: the server's one queryable for every car's join.
pub fn join_all(race: &RaceId) -> String {
    format!("{}/join/*", prefix(race))
}

/// `pitwall/<race>/tick`: the world at tick k, published by the server.
pub fn tick(race: &RaceId) -> String {
    format!("{}/tick", prefix(race))
}

/// `pitwall/<race>/car/<car>/cmd`: the agent's command for a tick.
pub fn cmd(race: &RaceId, car: &CarId) -> String {
    format!("{}/car/{car}/cmd", prefix(race))
}

/// `pitwall/<race>/car/*/cmd`: the server's one subscriber for every car's commands; the car
/// is recovered from each sample's key with [`parse`] (and must match the payload's `car`).
pub fn cmd_all(race: &RaceId) -> String {
    format!("{}/car/*/cmd", prefix(race))
}

/// `pitwall/<race>/car/<car>/plan`: the agent's predicted trajectory (optional).
pub fn plan(race: &RaceId, car: &CarId) -> String {
    format!("{}/car/{car}/plan", prefix(race))
}

/// `pitwall/<race>/car/*/plan`: every car's plan, for viewers and opponents.
pub fn plan_all(race: &RaceId) -> String {
    format!("{}/car/*/plan", prefix(race))
}

/// `pitwall/<race>/car/<car>/scan`: the car's lidar scans (binary, [`super::scan`]), for a
/// car that carries a lidar.
pub fn scan(race: &RaceId, car: &CarId) -> String {
    format!("{}/car/{car}/scan", prefix(race))
}

/// `pitwall/<race>/car/*/scan`: every car's scans, for viewers.
pub fn scan_all(race: &RaceId) -> String {
    format!("{}/car/*/scan", prefix(race))
}

/// `pitwall/<race>/events`: laps, collisions, penalties, retirements, the finish.
pub fn events(race: &RaceId) -> String {
    format!("{}/events", prefix(race))
}

/// `pitwall/<race>/standings`: the live leaderboard (published and queryable).
pub fn standings(race: &RaceId) -> String {
    format!("{}/standings", prefix(race))
}

/// `pitwall/<race>/agents/<car>`: the liveliness token an agent holds while it drives `car`.
pub fn agent_token(race: &RaceId, car: &CarId) -> String {
    format!("{}/agents/{car}", prefix(race))
}

/// `pitwall/<race>/agents/*`: the server's liveliness subscriber, seeing joins and losses.
pub fn agents_all(race: &RaceId) -> String {
    format!("{}/agents/*", prefix(race))
}

/// `pitwall/<race>/**`: everything of one race, for a recorder or a viewer.
pub fn race_all(race: &RaceId) -> String {
    format!("{}/**", prefix(race))
}

/// What a concrete key addresses.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Topic {
    Info,
    Join(CarId),
    Tick,
    Cmd(CarId),
    Plan(CarId),
    Scan(CarId),
    Events,
    Standings,
    Agent(CarId),
}

impl Topic {
    /// The car a per-car topic is about.
    pub fn car(&self) -> Option<&CarId> {
        match self {
            Topic::Join(c) | Topic::Cmd(c) | Topic::Plan(c) | Topic::Scan(c) | Topic::Agent(c) => {
                Some(c)
            }
            Topic::Info | Topic::Tick | Topic::Events | Topic::Standings => None,
        }
    }
}

/// A concrete key, taken apart.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ParsedKey {
    pub race: RaceId,
    pub topic: Topic,
}

/// Takes a concrete key (a sample's or a query's) apart. Wildcards, unknown topics and invalid
/// ids are errors: the server only acts on keys it could have built itself.
pub fn parse(key: &str) -> Result<ParsedKey, KeyError> {
    let not_ours = |why| KeyError::NotOurs { key: key.chars().take(256).collect(), why };
    let mut chunks = key.split('/');
    if chunks.next() != Some(ROOT) {
        return Err(not_ours("it does not start with \"pitwall/\""));
    }
    let race = chunks.next().ok_or_else(|| not_ours("it has no race chunk"))?;
    let race = RaceId::new(race)?;
    let rest: Vec<&str> = chunks.collect();
    let topic = match rest.as_slice() {
        ["info"] => Topic::Info,
        ["tick"] => Topic::Tick,
        ["events"] => Topic::Events,
        ["standings"] => Topic::Standings,
        ["join", car] => Topic::Join(CarId::new(*car)?),
        ["agents", car] => Topic::Agent(CarId::new(*car)?),
        ["car", car, "cmd"] => Topic::Cmd(CarId::new(*car)?),
        ["car", car, "plan"] => Topic::Plan(CarId::new(*car)?),
        ["car", car, "scan"] => Topic::Scan(CarId::new(*car)?),
        _ => return Err(not_ours("unknown topic after \"pitwall/<race>/\"")),
    };
    Ok(ParsedKey { race, topic })
}

/// The car of a per-car key of `race` (`join/<car>`, `car/<car>/cmd`, `car/<car>/plan`,
/// `agents/<car>`); `None` for any other key, another race's key or an invalid one. The
/// server's wildcard subscribers use this to learn who sent a sample.
pub fn car_of(race: &RaceId, key: &str) -> Option<CarId> {
    let parsed = parse(key).ok()?;
    if &parsed.race != race {
        return None;
    }
    match parsed.topic {
        Topic::Join(c) | Topic::Cmd(c) | Topic::Plan(c) | Topic::Scan(c) | Topic::Agent(c) => {
            Some(c)
        }
        Topic::Info | Topic::Tick | Topic::Events | Topic::Standings => None,
    }
}
