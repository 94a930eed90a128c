//! The race world: several cars on one track, the plant per car, collisions, laps, the rules,
//! the results. Pure — no clock, no thread, no I/O — so that the race server (which owns the
//! wall clock and the network) and the in-process runner drive the same world, tick by tick:
//!
//! ```text
//! let mut world = World::new(track, obstacles, plant, rules, cars)?;
//! while !world.is_over() {
//!     let x = world.observation(car);          // publish states, collect commands
//!     world.report_solve(car, solve_ms);       // per car, as reported
//!     world.report_missed(car);                // for a car whose command did not come
//!     let events = world.step(&inputs);        // one Ts; log and publish the events
//! }
//! let results = world.results();               // leaderboard, incidents, digest
//! ```
//!
//! - [`world`]: [`World`], [`CarSpec`], the step and the caller's reports.
//! - `body`: [`Body`], the box a car is measured by.
//! - [`collide`]: parry2d shapes and the continuous check over a tick.
//! - `contacts`: the contact phase of a step, edge-triggered incidents.
//! - [`impulse`]: the rigid-body impulse of a contact (restitution, Coulomb friction);
//!   `physical`: the response phase of a step under physical contact (time of impact,
//!   impulses, walls).
//! - [`fault`]: who was at fault in a car–car contact (rear end, blocking), and penalties.
//! - [`laps`]: start/finish crossings, progress, lap and sector times.
//! - [`rules`]: [`RaceRules`], [`ContactPolicy`], [`RetireReason`], the grid.
//! - [`sensors`]: [`Sensors`], what the agents are told of the cars' states; [`odometry`]:
//!   that told state kept from tick to tick (a rate, dead reckoning).
//! - [`lidar`]: a 2D lidar's scan; [`scan`]: a car's scan in the world ([`World::scan`]).
//! - [`events`]: [`RaceEvent`]s of a step.
//! - [`results`]: [`Results`] as written to `results.json`, the ranking.
//! - `standings`: results from the world's state; [`render`]: Markdown tables.
//!
//! Depends on `model`, `track` and `stats` only (its tests drive cars with `control`'s pure
//! pursuit).

mod body;
pub mod collide;
mod contacts;
pub mod events;
pub mod fault;
pub mod impulse;
pub mod laps;
pub mod lidar;
pub mod odometry;
mod overtakes;
mod physical;
mod record;
pub mod render;
pub mod results;
pub mod rules;
pub mod scan;
pub mod sensors;
mod standings;
mod touches;
pub mod world;

pub use body::Body;
pub use events::{EventKind, RaceEvent};
pub use fault::{Fault, FaultKind};
pub use render::{collisions_md, leaderboard_md};
pub use results::{
    rank, Incident, IncidentKind, OverReason, RaceStatus, Results, SolveMs, Standing,
    SPIN_WINDOW_S, SPIN_YAW_RATE_RADPS,
};
pub use rules::{grid, ContactPolicy, RaceRules, RetireReason};
pub use sensors::Sensors;
pub use world::{CarSpec, SimError, World};

#[cfg(test)]
mod tests;
