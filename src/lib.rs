//! pitwall: a race orchestrator for 1:10 autonomous racing cars.
//!
//! The modules are layers: each uses only the ones declared before it here, never one after
//! it, so no two use each other. `tests/offline/layers.rs` reads every `crate::` path and fails
//! on one that runs back up, and on an import circle between the files of one folder.
//!
//! The pure core (no network, no async, no files):
//! - [`stats`]: digests, log histograms, summaries and seeded noise, shared by every layer.
//! - [`model`]: the paper's dynamic bicycle with Pacejka tyres and drivetrain, eqs. (1)–(4):
//!   the plant (RK4 substeps, low-speed safe; optionally a steering dead time and lags between
//!   command and tyres) and the prediction model (forward Euler at `Ts`, analytic Jacobians).
//! - [`track`]: F1TENTH centre lines, resampling, boundaries, projection, progress.
//! - [`control`]: what drives a car: the controller interface, the reference generator of
//!   eq. (6), the NMPC of problem (7), pure pursuit, the opponents' predictions, the
//!   identification's excitation programme, and the profile values that configure them.
//! - [`limit`]: the limit lap: the quasi-steady-state speed profile of a car on a track's
//!   minimum-curvature line, under its grip, steering lock and drivetrain.
//! - [`sim`]: the race world: car bodies, plants, parry2d collisions, incidents, laps, rules,
//!   results.
//!
//! Configuration (files in, validated values out):
//! - [`scenario`]: scenario, profile and sweep TOML, errors with file, line and field; the
//!   paper's files built into the binary.
//!
//! Runs (files):
//! - [`race`]: a race session over one world and its run folder, the in-process race, and
//!   `pitwall drive` (each car alone); shared by the race server and the in-process runner.
//! - [`sysid`]: section II-B: the identification experiment's dataset, the fit, its report.
//! - [`report`]: a run folder's `report.html`: the paper's figures, tables, replay.
//! - [`db`]: the SQLite results database of every race, and the leaderboard across races.
//!
//! The wire and the processes on it (Zenoh, tokio, HTTP):
//! - [`proto`]: the wire's key expressions and versioned JSON messages (pure).
//! - [`net`]: Zenoh flags, session configuration (and `--zenoh-config` files), open with
//!   retry, readiness.
//! - [`secure`]: `pitwall secure init`: TLS certificates, Zenoh accounts (passwords or client
//!   certificates), access control.
//! - [`server`]: the race server: one task owns the race session and the clock (lockstep or
//!   realtime); Zenoh queryables and subscribers feed it.
//! - [`agent`]: a car agent: joins a race, turns each tick into a controller step and a
//!   command.
//! - [`live`]: the live view of a race in the browser.
//!
//! The binary (`src/main.rs`, `src/cli/`) parses the command line, calls these and prints.

pub mod stats;

pub mod model;
pub mod track;

pub mod control;
pub mod limit;
pub mod sim;

pub mod scenario;

pub mod race;
pub mod sysid;

pub mod db;
pub mod report;

pub mod proto;

pub mod net;
pub mod secure;

pub mod agent;
pub mod live;
pub mod server;
