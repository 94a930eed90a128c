//! pitwall: a race orchestrator for 1:10 autonomous racing cars.
//!
//! The pure core (no network, no async):
//! - [`model`]: the paper's dynamic bicycle with Pacejka tyres and drivetrain, eqs. (1)–(4):
//!   the plant (RK4 substeps, low-speed safe) and the prediction model (forward Euler at `Ts`,
//!   analytic Jacobians).
//! - [`track`]: F1TENTH centre lines, resampling, boundaries, projection, progress.
//! - [`planner`]: the reference generator of eq. (6): `p_d` and the corridor centres `p'_k`.
//! - [`nmpc`]: problem (7), solved by PANOC inside OpEn's ALM/penalty method.
//! - [`pure_pursuit`]: the geometric baseline.
//! - [`control`]: the controller variants behind one interface.
//! - [`sim`]: the race world: cars, plants, parry2d collisions, incidents, laps, rules, results.
//! - [`race`] (edge: files): a race session over one `sim` world and its run folder, and the
//!   in-process runner; shared by the race server and `pitwall race --in-process`.
//! - [`report`] (pure): a run folder's `report.html`: the paper's figures, tables, replay.
//! - [`db`] (edge: files): the SQLite results database of every race, and the leaderboard
//!   across races.
//! - [`proto`] (edge, still pure): the wire's key expressions and versioned JSON messages.
//! - [`net`] (edge: Zenoh and tokio): shared flags, session config, open with retry, readiness.
//! - [`secure`] (edge: files): `pitwall secure init` (TLS certificates, Zenoh accounts, access
//!   control, the Zenoh configuration files) and the reading of `--zenoh-config` files.
//! - [`server`] (edge): the race server: one task owns the race session and the clock
//!   (lockstep or realtime), Zenoh queryables and subscribers feed it events.
//! - [`agent`] (edge): a car agent: joins a race, turns each tick into a controller step and
//!   a command.
//! - [`live`] (edge: Zenoh and HTTP): the live view of a race in the browser.
//! - [`bench`] (pure): closed-loop NMPC solve times, the figures of `pitwall bench`.
//!
//! Dependencies point one way: `model` ← `track` ← `planner` ← `nmpc`, `pure_pursuit` ←
//! `control`; `sim` ← `race` ← `report`, `db` (both read a run folder through
//! [`race::read_run`]). The binary (`src/main.rs` and `src/cli/`) parses the command line and
//! prints.

pub mod agent;
pub mod bench;
pub mod control;
pub mod db;
pub mod drive;
pub mod embedded;
pub mod live;
pub mod model;
pub mod net;
pub mod nmpc;
pub mod opponents;
pub mod planner;
pub mod proto;
pub mod pure_pursuit;
pub mod race;
pub mod report;
pub mod runner;
pub mod scenario;
pub mod secure;
pub mod server;
pub mod sim;
pub mod sweep;
pub mod stats;
pub mod sysid;
pub mod track;
