//! The wire: key expressions and messages between the race server and car agents.
//!
//! Pure: no Zenoh, no tokio; [`crate::net`] carries these bytes. One module owns the names
//! ([`keys`]) and the message types, named by direction ([`server_to_agent`],
//! [`agent_to_server`]), and one encode/decode pair ([`codec`]) every byte from the network
//! goes through, and their JSON Schemas ([`schema`]). Every message carries `"v": PROTOCOL_VERSION` and refuses unknown fields, so
//! mismatched builds fail at the first message with an error that names both versions.
//!
//! A race, seen from an agent:
//! 1. `get info` → [`RaceInfo`] (track CSV included: a remote agent needs no files);
//! 2. `get join/<car>` with a [`JoinRequest`] → [`JoinReply`] (a session key, or a reason);
//! 3. declare the liveliness token `agents/<car>`;
//! 4. each [`Tick`] on `tick` → one [`Command`] on `car/<car>/cmd`, its proof an HMAC under
//!    the session key ([`proof`]) (and maybe a [`Plan`]);
//! 5. [`Event`]s and [`Standings`] along the way; for a car with a lidar, its [`scan::Scan`]
//!    on `car/<car>/scan` (binary) before each tick it scans at.

pub mod agent_to_server;
pub mod codec;
pub mod keys;
pub mod proof;
pub mod scan;
pub mod schema;
pub mod server_to_agent;

pub use agent_to_server::{Command, InvalidCommand, JoinRequest, Plan, SolveStats, SolveStatus};
pub use codec::{decode, encode, DecodeError, Message, Version, PROTOCOL_VERSION};
pub use keys::{CarId, KeyError, RaceId};
pub use scan::{LidarInfo, Scan, ScanError};
pub use server_to_agent::{
    CarSlot, CarStatus, CarTick, ClockMode, Event, JoinOutcome, JoinReply, RaceInfo, Standings,
    StandingsData, Tick, TrackInfo, REFUSED_RATE_LIMITED, REFUSED_TAKEN,
};

#[cfg(test)]
mod tests;
