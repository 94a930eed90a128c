//! The subcommands of `pitwall`: the top-level [`Cli`], one module per subcommand (its clap
//! flags and its `run`), what several of them share, and the dispatch.
//!
//! Shared here: scenario loading with the built-in defaults, duration flags, the async runtime
//! and the stop signal, the progress line of a race, and `say!`. Shared in `common`: the run
//! folder's report and record in the results database, and the leaderboard table.

use std::path::Path;
use std::process::ExitCode;
use std::time::Duration;

use anyhow::{Context, Result};
use clap::{Parser, Subcommand};

use pitwall::race::Progress;
use pitwall::scenario::embedded;
use pitwall::scenario::{load_scenario, parse_scenario, Scenario};

/// `println!` that does not panic when stdout is closed early (`pitwall drive | head`).
macro_rules! say {
    ($($arg:tt)*) => {{
        use std::io::Write as _;
        let _ = writeln!(std::io::stdout(), $($arg)*);
    }};
}

mod agent;
mod bench;
mod common;
mod drive;
mod race;
mod report;
mod router;
mod schema;
mod secure;
mod server;
mod sweep;
mod sysid;
mod validate;
mod view;

#[derive(Parser)]
#[command(name = "pitwall", version, about = "Race orchestrator for 1:10 autonomous racing cars")]
pub struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Drive each car of a scenario alone, in process, plant in the loop, and summarise.
    Drive(drive::DriveArgs),
    /// Closed-loop NMPC solve times: each scenario's NMPC cars driven `--repeat` times (a
    /// deterministic loop), the per-step minimum taken to see through the machine's noise.
    Bench(bench::BenchArgs),
    /// Load and check scenarios (and the tracks and profiles they name).
    Validate(validate::ValidateArgs),
    /// Race the scenario's cars against each other on one track and write the run folder
    /// (scenario.toml, track.csv, race.json, events.jsonl, telemetry.csv, results.json,
    /// leaderboard.md, collisions.md, report.html); record the race in the results database.
    Race(race::RaceArgs),
    /// Write a run folder's report.html (figures, tables, replay; it opens offline) and record
    /// the race in the results database. A race killed mid-way is reported (and recorded) as
    /// aborted, from what its logs hold. With --scan CAR --at T: that car's lidar scan at
    /// race time T instead, as an SVG and a CSV in the run folder.
    Report(report::ReportArgs),
    /// Rank the variants (profile and tuning) across the recorded races.
    Leaderboard(report::LeaderboardArgs),
    /// Race every variant of a sweep (a base scenario, one car, a grid or list of [nmpc]
    /// overrides), each alone on the track, in parallel; record them; print the ranking.
    Sweep(sweep::SweepArgs),
    /// List the recorded races, newest first.
    Runs(report::RunsArgs),
    /// Host one race: own the world and the clock, take the agents' commands over Zenoh,
    /// write the run folder, print the leaderboard.
    Server(server::ServerArgs),
    /// Watch a running race in the browser: serves a live view (cars on the track, plans,
    /// leaderboard, incidents) on 127.0.0.1 until the race is over, then a few seconds more.
    View(view::ViewArgs),
    /// Transport security for a race over Zenoh: TLS, accounts (passwords or client
    /// certificates), access control.
    Secure(secure::SecureArgs),
    /// System identification, the paper's section II-B: record an experiment on the race
    /// server, fit the tyre and drivetrain parameters to it.
    Sysid(sysid::SysidArgs),
    /// Drive one or more cars of a race: state in, command out (pairs of --car and --profile).
    /// Exit status: 0 when the race is over or the cars are out, 3 when the server went away
    /// before the end of the race (and did not come back within --wait-for-server-s), 1 on
    /// any error.
    Agent(agent::AgentArgs),
    /// A Zenoh router alone, for a host whose agents reach the race through a router of their
    /// own: they connect to it, it connects to the server (router to router).
    Router(router::RouterArgs),
    /// Write the JSON Schemas (draft 2020-12) of the wire messages, one file per message, as
    /// checked in under docs/schema/.
    Schema(schema::SchemaArgs),
}

/// Runs the subcommand; its exit status when it did not fail.
pub fn run(cli: Cli) -> Result<ExitCode> {
    let done = |()| ExitCode::SUCCESS;
    match cli.command {
        Command::Drive(args) => drive::run(args).map(done),
        Command::Bench(args) => bench::run(args).map(done),
        Command::Validate(args) => validate::run(args).map(done),
        Command::Race(args) => race::run(args).map(done),
        Command::Report(args) => report::report(args).map(done),
        Command::Leaderboard(args) => report::leaderboard(args).map(done),
        Command::Sweep(args) => sweep::run(args).map(done),
        Command::Runs(args) => report::runs(args).map(done),
        Command::Server(args) => server::run(args).map(done),
        Command::View(args) => view::run(args).map(done),
        Command::Secure(args) => secure::run(args).map(done),
        Command::Sysid(args) => sysid::run(args).map(done),
        Command::Agent(args) => agent::run(args),
        Command::Router(args) => router::run(args).map(done),
        Command::Schema(args) => schema::run(args).map(done),
    }
}

/// A scenario from disk, or the built-in paper scenario when no path is given.
fn load(path: Option<&Path>) -> Result<Scenario> {
    load_or(path, embedded::DEFAULT_SCENARIO)
}

/// A scenario from disk, or the built-in `builtin` when no path is given.
fn load_or(path: Option<&Path>, builtin: &str) -> Result<Scenario> {
    match path {
        Some(p) => Ok(load_scenario(p)?),
        None => {
            let p = Path::new(builtin);
            Ok(parse_scenario(p, &embedded::read(p)?, embedded::read)?)
        }
    }
}

/// A duration flag, refused when negative or not finite.
fn seconds(flag: &str, s: f64) -> Result<Duration> {
    Duration::try_from_secs_f64(s)
        .map_err(|_| anyhow::anyhow!("{flag} must be a finite number >= 0 (got {s})"))
}

/// The line a race prints every few seconds of race time and at the end (on stderr).
fn progress_line(p: &Progress) -> String {
    let state = if p.over { "over" } else { "racing" };
    format!(
        "[{:>7.1} s] leader {} lap {}/{}; {} running, {} finished, {} retired ({state})",
        p.t_s, p.leader, p.leader_laps, p.laps, p.running, p.finished, p.retired
    )
}

/// The multi-thread runtime Zenoh needs.
fn runtime() -> Result<tokio::runtime::Runtime> {
    tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()
        .context("starting the async runtime")
}

/// Resolves on ctrl-c or SIGTERM: the server then aborts the race and still writes its run
/// folder. If a handler cannot be installed, that signal simply never arrives.
async fn stop_signal() {
    let ctrl_c = async {
        if tokio::signal::ctrl_c().await.is_err() {
            std::future::pending::<()>().await;
        }
    };
    #[cfg(unix)]
    let term = async {
        use tokio::signal::unix::{signal, SignalKind};
        match signal(SignalKind::terminate()) {
            Ok(mut s) => {
                s.recv().await;
            }
            Err(_) => std::future::pending::<()>().await,
        }
    };
    #[cfg(not(unix))]
    let term = std::future::pending::<()>();
    tokio::select! {
        _ = ctrl_c => {}
        _ = term => {}
    }
}
