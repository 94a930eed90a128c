//! A race: one [`crate::sim::World`] driven tick by tick by whoever holds the cars' agents,
//! and the run folder it leaves behind. The edge around the pure world: this module owns the
//! files, `sim` stays free of I/O.
//!
//! ```text
//! let mut session = Session::new(&scenario, race_id, &run_dir)?;
//! while !session.is_over() {
//!     let snapshot = session.observations();   // publish; collect one CarCommand per car
//!     session.step(&commands)?;                 // events logged, telemetry buffered
//! }
//! let results = session.finish(false)?;        // results.json, leaderboard.md, collisions.md
//! ```
//!
//! - [`session`]: [`Session`], [`CarCommand`], [`Snapshot`]: the API the race server and the
//!   in-process runner share, so that both run one world under one set of rules.
//! - [`inprocess`]: [`run_in_process`], every car's controller in this process, lockstep.
//! - [`results`]: [`RaceResults`] as written to `results.json`, and the Markdown reports.
//! - `log`: the append-only `events.jsonl` and the buffered `telemetry.csv`.
//! - [`run_dir`]: race ids and where a race's folder goes.
//! - [`setup`]: [`RaceSetup`] (`race.json`) and `track.csv`, written at the start.
//! - [`read`]: [`read_run`], a run folder back as a [`RunRecord`]; `recover`: the results of
//!   a race that never wrote them.
//! - [`from_rest`]: starts at rest anywhere on the track, facing any way, and whether a
//!   controller drives a lap from them (recovery, `cargo bench --bench recovery`).
//! - [`scans`]: [`RunScans`], any car's lidar scan at any tick recomputed from a run folder,
//!   bit for bit.
//!
//! # The run folder
//!
//! | file | written | format |
//! | --- | --- | --- |
//! | `scenario.toml` | at the start | the scenario text as run, credentials redacted |
//! | `track.csv` | at the start | the track's centre line (see [`setup`]) |
//! | `race.json` | at the start | [`RaceSetup`]: cars, input bounds, tunings, obstacles, Ts |
//! | `events.jsonl` | as events happen | one [`crate::sim::RaceEvent`] per line, each line whole |
//! | `telemetry.csv` | every 30 ticks and at the end | one row per car per tick (see `log`) |
//! | `results.json` | at the finish | [`RaceResults`] |
//! | `leaderboard.md`, `collisions.md` | at the finish | Markdown tables |
//! | `report.html` | after the race, or by `pitwall report` | [`crate::report`] |
//!
//! [`read`] reads a run folder back, tolerating a race that was killed: a torn last line of a
//! log is dropped (and said so), and a race without `results.json` gets its results rebuilt
//! from `events.jsonl` and `telemetry.csv`, marked aborted.
//!
//! Depends on `scenario`, `sim` and `control`; knows no network.

pub mod bench;
pub mod drive;
pub mod from_rest;
pub mod inprocess;
mod log;
pub mod read;
mod recover;
pub mod results;
pub mod run_dir;
pub mod scans;
pub mod session;
pub mod setup;
mod trace;

use std::path::PathBuf;

pub use inprocess::{run_in_process, run_in_process_on, Progress};
pub use log::TELEMETRY_HEADER;
pub use read::{read_run, Dropped, ReadError, RunRecord};
pub use results::{CarInfo, RaceResults};
pub use run_dir::{default_race_id, run_folder};
pub use scans::RunScans;
pub use session::{CarCommand, CarScan, CarView, Session, Snapshot};
pub use setup::{EntrySetup, RaceSetup};
pub use trace::CarTrace;

/// Why a race could not start, go on or be written down. The `Display` text is complete on one
/// line, as the CLI prints it.
#[derive(Debug, thiserror::Error)]
pub enum RaceError {
    #[error("{}: cannot {what}: {error}", path.display())]
    Io { path: PathBuf, what: &'static str, error: std::io::Error },
    #[error("the scenario does not make a race world: {0}")]
    World(#[from] crate::sim::SimError),
    #[error("race id {id:?} {why}")]
    BadRaceId { id: String, why: String },
    #[error(
        "{}: the run folder already holds files (a race's logs are never mixed): choose \
         another --out or --race-id, or remove the folder",
        path.display()
    )]
    RunDirInUse { path: PathBuf },
    #[error("{got} commands for {cars} cars: give one per car, in starting order")]
    CommandCount { got: usize, cars: usize },
    #[error("no car {0:?} in this race")]
    UnknownCar(String),
    #[error(
        "in-process races run in lockstep, and this scenario asks for clock = \"realtime\": \
         set clock = \"lockstep\" or run the race networked"
    )]
    RealtimeInProcess,
    #[error("could not start the threads that step the cars: {0}")]
    Threads(String),
}

impl RaceError {
    fn io(path: impl Into<PathBuf>, what: &'static str) -> impl FnOnce(std::io::Error) -> Self {
        let path = path.into();
        move |error| RaceError::Io { path, what, error }
    }
}

#[cfg(test)]
mod tests;
