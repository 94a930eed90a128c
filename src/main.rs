//! The `pitwall` command line: parses arguments, sets up logging, calls the library, prints.

use std::io::Write;
use std::num::NonZeroUsize;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::{bail, Context, Result};
use clap::{Parser, Subcommand};

use pitwall::agent::{self, AgentCar, AgentOptions, Ending};
use pitwall::race::drive::TelemetryRow;
use pitwall::scenario::embedded;
use pitwall::net::NetArgs;
use pitwall::proto::{CarId, CarStatus, RaceId};
use pitwall::race;
use pitwall::server::{self, launch, ServerOptions};
use pitwall::race::drive::{run_scenario, DriveReport};
use pitwall::scenario::{load_scenario, parse_scenario, Scenario};
use pitwall::stats::Summary;

/// `println!` that does not panic when stdout is closed early (`pitwall drive | head`).
macro_rules! say {
    ($($arg:tt)*) => {{
        let _ = writeln!(std::io::stdout(), $($arg)*);
    }};
}

#[path = "cli/report.rs"]
mod report_cli;
#[path = "cli/secure.rs"]
mod secure_cli;
#[path = "cli/sweep.rs"]
mod sweep_cli;
#[path = "cli/sysid.rs"]
mod sysid_cli;
#[path = "cli/view.rs"]
mod view_cli;

#[derive(Parser)]
#[command(name = "pitwall", version, about = "Race orchestrator for 1:10 autonomous racing cars")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Drive each car of a scenario alone, in process, plant in the loop, and summarise.
    Drive {
        /// Scenario TOML (default: the paper's track 1 with obstacles, built in).
        scenario: Option<PathBuf>,
        /// Only these cars (repeatable).
        #[arg(long = "car")]
        cars: Vec<String>,
        /// Print the summary as JSON.
        #[arg(long)]
        json: bool,
        /// Write per-step telemetry (CSV, one row per car and step) to this file.
        #[arg(long)]
        telemetry: Option<PathBuf>,
    },
    /// Closed-loop NMPC solve times: each scenario's NMPC cars driven `--repeat` times (a
    /// deterministic loop), the per-step minimum taken to see through the machine's noise.
    Bench {
        /// Scenarios (default: the paper's six, built in).
        scenarios: Vec<PathBuf>,
        #[arg(long, default_value_t = 5)]
        repeat: usize,
        /// Print the figures as JSON.
        #[arg(long)]
        json: bool,
    },
    /// Load and check scenarios (and the tracks and profiles they name).
    Validate { scenarios: Vec<PathBuf> },
    /// Race the scenario's cars against each other on one track and write the run folder
    /// (scenario.toml, track.csv, race.json, events.jsonl, telemetry.csv, results.json,
    /// leaderboard.md, collisions.md, report.html); record the race in the results database.
    Race {
        /// Scenario TOML (default: the paper's track 1 with obstacles, built in).
        scenario: Option<PathBuf>,
        /// The run folder, which must not exist or be empty (default: runs/<race id>/, with
        /// a suffix -2, -3, ... on the default id when that folder exists).
        #[arg(long)]
        out: Option<PathBuf>,
        /// Run every car's controller in this process, lockstep, without a network.
        #[arg(long)]
        in_process: bool,
        /// Split the cars over K agent processes (default: one per car). A process steps its
        /// cars on one thread per core: for a field bigger than the machine's cores, K = the
        /// number of cores races fastest.
        #[arg(long, value_name = "K")]
        agent_processes: Option<NonZeroUsize>,
        /// The race id, `[A-Za-z0-9_-]+` (default: <scenario name>-<seed>).
        #[arg(long)]
        race_id: Option<String>,
        #[command(flatten)]
        db: report_cli::DbArgs,
        #[command(flatten)]
        watch: view_cli::RaceViewArgs,
    },
    /// Write a run folder's report.html (figures, tables, replay; it opens offline) and record
    /// the race in the results database. A race killed mid-way is reported (and recorded) as
    /// aborted, from what its logs hold.
    Report {
        /// The run folder (runs/<race id>/).
        run_dir: PathBuf,
        #[command(flatten)]
        db: report_cli::DbArgs,
    },
    /// Rank the variants (profile and tuning) across the recorded races.
    Leaderboard {
        #[command(flatten)]
        filter: report_cli::FilterArgs,
        /// The ranking key (the others break ties).
        #[arg(long, value_enum, default_value = "best-lap")]
        by: pitwall::db::RankBy,
    },
    /// Race every variant of a sweep (a base scenario, one car, a grid or list of [nmpc]
    /// overrides), each alone on the track, in parallel; record them; print the ranking.
    Sweep {
        /// The sweep file (TOML).
        sweep: PathBuf,
        /// Root of the sweep's run folders (default: runs/sweeps).
        #[arg(long)]
        out: Option<PathBuf>,
        /// Races at a time (default: the number of cores).
        #[arg(long)]
        jobs: Option<usize>,
        /// The ranking key (the others break ties).
        #[arg(long, value_enum, default_value = "best-lap")]
        by: pitwall::db::RankBy,
        #[command(flatten)]
        db: report_cli::DbArgs,
    },
    /// List the recorded races, newest first.
    Runs {
        #[command(flatten)]
        filter: report_cli::FilterArgs,
        /// At most this many.
        #[arg(long, default_value_t = 20)]
        limit: usize,
    },
    /// Host one race: own the world and the clock, take the agents' commands over Zenoh,
    /// write the run folder, print the leaderboard.
    Server {
        /// Scenario TOML (default: the paper's track 1 with obstacles, built in).
        scenario: Option<PathBuf>,
        /// The run folder, which must not exist or be empty (default: runs/<race id>/).
        #[arg(long)]
        out: Option<PathBuf>,
        /// The race id agents join with `--race` (default: <scenario name>-<seed>).
        #[arg(long)]
        race_id: Option<String>,
        /// Start without the cars that have no agent after this long (s); they are retired.
        #[arg(long, value_name = "S", default_value_t = 60.0)]
        join_timeout_s: f64,
        /// Hold a car whose agent is lost this long (s) after the agent was last heard from, then
        /// retire it (agent_lost). Keep it at least the lease (--lease-ms, default 1000 ms).
        #[arg(long, value_name = "S", default_value_t = 2.0)]
        lost_grace_s: f64,
        #[command(flatten)]
        pace: view_cli::PaceArgs,
        #[command(flatten)]
        net: NetArgs,
    },
    /// Watch a running race in the browser: serves a live view (cars on the track, plans,
    /// leaderboard, incidents) on 127.0.0.1 until the race is over, then a few seconds more.
    View(view_cli::ViewArgs),
    /// Transport security for a race over Zenoh: TLS, user/password accounts, access control.
    Secure {
        #[command(subcommand)]
        command: secure_cli::SecureCommand,
    },
    /// System identification, the paper's section II-B: record an experiment on the race
    /// server, fit the tyre and drivetrain parameters to it.
    Sysid {
        #[command(subcommand)]
        command: sysid_cli::SysidCommand,
    },
    /// Drive one or more cars of a race: state in, command out (pairs of --car and --profile).
    /// Exit status: 0 when the race is over or the cars are out, 3 when the server went away
    /// before the end of the race (and did not come back within --wait-for-server-s), 1 on
    /// any error.
    Agent {
        /// The race id the server runs.
        #[arg(long)]
        race: String,
        /// A car to drive (repeatable; the n-th --car runs the n-th --profile).
        #[arg(long = "car", value_name = "CAR", required = true)]
        cars: Vec<String>,
        /// The agent profile of the car given at the same position.
        #[arg(long = "profile", value_name = "FILE", required = true)]
        profiles: Vec<PathBuf>,
        /// A car's credential, if its scenario sets one (repeatable). Also read from the
        /// environment variable PITWALL_CREDENTIALS, one CAR=SECRET per line, which other
        /// users cannot read the way they can read a command line.
        #[arg(long = "credential", value_name = "CAR=SECRET")]
        credentials: Vec<String>,
        /// Give up if the server and its race cannot be reached within this long (s).
        #[arg(long, value_name = "S", default_value_t = 30.0)]
        connect_timeout_s: f64,
        /// Test knob: busy-wait this long (ms) in every controller step, to make the agent
        /// deterministically slower (e.g. slower than Ts in a realtime race).
        #[arg(long, value_name = "MS", default_value_t = 0.0)]
        extra_compute_ms: f64,
        /// If the server goes away before the end of the race, wait this long (s) for it to
        /// come back, then join its race again [default: stop at once].
        #[arg(long, value_name = "S")]
        wait_for_server_s: Option<f64>,
        #[command(flatten)]
        net: NetArgs,
    },
}

fn main() -> ExitCode {
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env().unwrap_or_else(|_| "warn".into()),
        )
        .with_writer(std::io::stderr)
        .init();
    match run(Cli::parse()) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}

fn run(cli: Cli) -> Result<()> {
    match cli.command {
        Command::Drive { scenario, cars, json, telemetry } => drive(scenario, &cars, json, telemetry),
        Command::Bench { scenarios, repeat, json } => bench(&scenarios, repeat, json),
        Command::Race { scenario, out, in_process, agent_processes, race_id, db, watch } => {
            watch.check(in_process)?;
            let layout = Layout::of(in_process, agent_processes)?;
            let path = scenario.as_deref();
            race_with(&load(path)?, path, out.as_deref(), layout, race_id.as_deref(), &db, &watch).map(|_| ())
        }
        Command::View(args) => view_cli::view(args),
        Command::Report { run_dir, db } => report_cli::report(&run_dir, &db),
        Command::Leaderboard { filter, by } => report_cli::leaderboard(&filter, by),
        Command::Runs { filter, limit } => report_cli::runs(&filter, limit),
        Command::Sweep { sweep, out, jobs, by, db } => sweep_cli::sweep(&sweep, out.as_deref(), jobs, by, &db),
        Command::Sysid { command } => sysid_cli::run(command),
        Command::Secure { command } => secure_cli::run(command),
        Command::Server { scenario, out, race_id, join_timeout_s, lost_grace_s, pace, net } => {
            let timeouts = (seconds("--join-timeout-s", join_timeout_s)?, seconds("--lost-grace-s", lost_grace_s)?);
            serve(scenario.as_deref(), out.as_deref(), race_id.as_deref(), timeouts, pace.pace, net)
        }
        Command::Agent { race, cars, profiles, credentials, connect_timeout_s, extra_compute_ms, wait_for_server_s, net } => {
            let connect = seconds("--connect-timeout-s", connect_timeout_s)?;
            let extra = seconds("--extra-compute-ms", extra_compute_ms / 1e3)?;
            let wait = wait_for_server_s.map(|s| seconds("--wait-for-server-s", s)).transpose()?;
            drive_agent(&race, &cars, profiles, &credentials, connect, (extra, wait), net)
        }
        Command::Validate { scenarios } => {
            if scenarios.is_empty() {
                bail!("name at least one scenario file");
            }
            for path in scenarios {
                let s = load_scenario(&path)?;
                say!(
                    "{}: ok ({} on {}, {} laps, {} obstacles, cars: {})",
                    path.display(),
                    s.name,
                    s.track.name(),
                    s.laps,
                    s.obstacles.len(),
                    s.cars.iter().map(|c| c.id.as_str()).collect::<Vec<_>>().join(", ")
                );
            }
            Ok(())
        }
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

/// Runs the race of `scenario` (read from `path`, or built in) and returns its run folder;
/// reports and records it in the default results database.
fn race_of(
    scenario: &Scenario,
    path: Option<&Path>,
    out: Option<&Path>,
    in_process: bool,
    race_id: Option<&str>,
) -> Result<PathBuf> {
    race_with(scenario, path, out, Layout::of(in_process, None)?, race_id, &report_cli::DbArgs::default(), &Default::default())
}

/// Where a race's controllers run.
#[derive(Debug, Clone, Copy)]
enum Layout {
    /// In this process, lockstep, without a network (`--in-process`).
    InProcess,
    /// In agent processes over Zenoh: one per car, or the cars split over K
    /// (`--agent-processes K`).
    Networked(Option<NonZeroUsize>),
}

impl Layout {
    /// From `--in-process` and `--agent-processes`, which exclude each other.
    fn of(in_process: bool, agent_processes: Option<NonZeroUsize>) -> Result<Layout> {
        match (in_process, agent_processes) {
            (true, Some(_)) => bail!("--agent-processes splits the networked race's cars: leave out --in-process"),
            (true, None) => Ok(Layout::InProcess),
            (false, k) => Ok(Layout::Networked(k)),
        }
    }
}

/// [`race_of`] with the results database given. The report and the record follow every race
/// that got as far as its run folder, also an aborted or failed one (from what the folder
/// holds); a folder that held another race before is left alone.
fn race_with(
    scenario: &Scenario,
    path: Option<&Path>,
    out: Option<&Path>,
    layout: Layout,
    race_id: Option<&str>,
    db: &report_cli::DbArgs,
    watch: &view_cli::RaceViewArgs,
) -> Result<PathBuf> {
    let (race_id, dir) = race::run_folder(scenario, race_id, out)?;
    let taken = dir.join("race.json").exists();
    let outcome = match layout {
        Layout::InProcess => race_in_process(scenario, &race_id, &dir),
        Layout::Networked(k) => race_networked(scenario, path, &race_id, &dir, k, watch),
    };
    if !taken && dir.join("race.json").exists() {
        report_cli::after_race(&dir, db);
    }
    outcome.map(|()| dir)
}

/// `pitwall race --in-process`: every controller in this process.
fn race_in_process(scenario: &Scenario, race_id: &str, dir: &Path) -> Result<()> {
    eprintln!(
        "race {race_id}: {} on {}, {} laps, {} cars, lockstep, in process",
        scenario.name,
        scenario.track.name(),
        scenario.laps,
        scenario.cars.len()
    );
    let results = race::run_in_process(scenario, race_id, dir, |p| {
        let state = if p.over { "over" } else { "racing" };
        eprintln!(
            "[{:>7.1} s] leader {} lap {}/{}; {} running, {} finished, {} retired ({state})",
            p.t_s, p.leader, p.leader_laps, p.laps, p.running, p.finished, p.retired
        );
    })?;
    say!("{}", race::results::leaderboard_page(&results));
    say!("run folder: {}", dir.display());
    Ok(())
}

/// A duration flag, refused when negative or not finite.
fn seconds(flag: &str, s: f64) -> Result<std::time::Duration> {
    std::time::Duration::try_from_secs_f64(s).map_err(|_| anyhow::anyhow!("{flag} must be a finite number >= 0 (got {s})"))
}

/// The multi-thread runtime Zenoh needs.
fn runtime() -> Result<tokio::runtime::Runtime> {
    tokio::runtime::Builder::new_multi_thread().enable_all().build().context("starting the async runtime")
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

/// `pitwall race` without `--in-process`: a server and the agents (one per car, or
/// `agent_processes`) as child processes.
fn race_networked(
    scenario: &Scenario,
    path: Option<&Path>,
    race_id: &str,
    dir: &Path,
    agent_processes: Option<NonZeroUsize>,
    watch: &view_cli::RaceViewArgs,
) -> Result<()> {
    let exe = std::env::current_exe().context("finding the pitwall binary to start the server and agents")?;
    eprintln!(
        "race {race_id}: {} on {}, {} laps, {} cars, {}, networked",
        scenario.name,
        scenario.track.name(),
        scenario.laps,
        scenario.cars.len(),
        scenario.clock.name()
    );
    // A built-in scenario is written out for the children, and removed afterwards.
    let scratch = std::env::temp_dir().join(format!("pitwall-race-{}", std::process::id()));
    let (scenario_path, materialized) = match path {
        Some(p) => (p.to_owned(), None),
        None => {
            let p = launch::materialize_builtin(scenario, &scratch)?;
            // Loaded again from there, so that the agents get the profiles' paths on disk.
            (p.clone(), Some(load_scenario(&p)?))
        }
    };
    let scenario = materialized.as_ref().unwrap_or(scenario);
    let mut l = launch::Launch {
        exe,
        scenario_path,
        race_id: race_id.to_owned(),
        out_dir: dir.to_owned(),
        server_args: Vec::new(),
        agent_processes,
    };
    let outcome: Result<()> = if watch.view {
        runtime()?.block_on(view_cli::launch_watched(scenario, l, watch))
    } else {
        if let Some(pace) = watch.pace() {
            l.server_args.extend(["--pace".to_owned(), pace.to_string()]);
        }
        runtime()?.block_on(launch::launch(scenario, &l, stop_signal())).map_err(Into::into)
    };
    if path.is_none() {
        let _ = std::fs::remove_dir_all(&scratch);
    }
    // An interrupted race still has its (aborted) leaderboard.
    if let Ok(board) = std::fs::read_to_string(dir.join("leaderboard.md")) {
        say!("{board}");
        say!("run folder: {}", dir.display());
    }
    outcome
}

fn serve(
    path: Option<&Path>,
    out: Option<&Path>,
    race_id: Option<&str>,
    (join_timeout, lost_grace): (std::time::Duration, std::time::Duration),
    pace: Option<f64>,
    net: NetArgs,
) -> Result<()> {
    let scenario = load(path)?;
    let (id, dir) = race::run_folder(&scenario, race_id, out)?;
    let listen = net.router_listen()?;
    let mut opts = ServerOptions::new(RaceId::new(id.clone())?, dir.clone(), net);
    (opts.join_timeout, opts.lost_grace, opts.pace) = (join_timeout, lost_grace, pace);
    let ready = launch::ready_line(&id, &listen);
    opts.on_ready = Some(Box::new(move || eprintln!("{ready}")));
    let (start_id, cars) = (id.clone(), scenario.cars.len());
    opts.on_start = Some(Box::new(move |n| eprintln!("race {start_id}: started with {n} of {cars} cars")));
    opts.progress = Some(Box::new(|p: &race::Progress| {
        let state = if p.over { "over" } else { "racing" };
        eprintln!(
            "[{:>7.1} s] leader {} lap {}/{}; {} running, {} finished, {} retired ({state})",
            p.t_s, p.leader, p.leader_laps, p.laps, p.running, p.finished, p.retired
        );
    }));
    eprintln!(
        "race {id}: {} on {}, {} laps, {} cars ({}), {}; opening {}",
        scenario.name,
        scenario.track.name(),
        scenario.laps,
        scenario.cars.len(),
        scenario.cars.iter().map(|c| c.id.as_str()).collect::<Vec<_>>().join(", "),
        scenario.clock.name(),
        listen.join(", ")
    );
    let results = runtime()?.block_on(server::run(&scenario, opts, stop_signal()))?;
    say!("{}", race::results::leaderboard_page(&results));
    eprintln!("run folder: {}", dir.display());
    if results.aborted {
        bail!("race {id} was stopped before its end; the run folder has the standings of that moment");
    }
    Ok(())
}

/// `CAR=SECRET` pairs from the flags, then from PITWALL_CREDENTIALS (flags win).
fn credentials(flags: &[String]) -> Result<Vec<(String, String)>> {
    let mut out = Vec::new();
    for f in flags {
        let (car, secret) = f.split_once('=').with_context(|| format!("--credential {f:?}: write it as CAR=SECRET"))?;
        out.push((car.to_owned(), secret.to_owned()));
    }
    if let Ok(env) = std::env::var(launch::CREDENTIALS_ENV) {
        for line in env.lines().filter(|l| !l.trim().is_empty()) {
            let (car, secret) = line
                .split_once('=')
                .with_context(|| format!("{}: a line is not CAR=SECRET", launch::CREDENTIALS_ENV))?;
            if !out.iter().any(|(c, _)| c == car) {
                out.push((car.to_owned(), secret.to_owned()));
            }
        }
    }
    Ok(out)
}

fn drive_agent(
    race: &str,
    cars: &[String],
    profiles: Vec<PathBuf>,
    credential_flags: &[String],
    connect_within: std::time::Duration,
    (extra_compute, wait_for_server): (std::time::Duration, Option<std::time::Duration>),
    net: NetArgs,
) -> Result<()> {
    if cars.len() != profiles.len() {
        bail!("give one --profile per --car, in the same order (got {} cars and {} profiles)", cars.len(), profiles.len());
    }
    let race = RaceId::new(race).context("--race")?;
    let creds = credentials(credential_flags)?;
    for f in credential_flags {
        let car = f.split_once('=').map_or(f.as_str(), |(c, _)| c);
        if !cars.iter().any(|c| c == car) {
            bail!("--credential names car {car:?}, which this agent does not drive");
        }
    }
    let cars = cars
        .iter()
        .zip(profiles)
        .map(|(c, profile)| {
            let credential = creds.iter().find(|(car, _)| car == c).map(|(_, s)| s.clone());
            Ok(AgentCar { car: CarId::new(c.as_str()).with_context(|| format!("--car {c:?}"))?, profile, credential })
        })
        .collect::<Result<Vec<_>>>()?;
    let race_id = race.clone();
    let opts = AgentOptions { race, cars, net, connect_within, extra_compute, wait_for_server };
    let report = runtime()?.block_on(agent::run(opts, stop_signal()))?;
    for ((car, status, sent), (planned, ctrv)) in report.cars.iter().zip(&report.predictions) {
        let status = match status {
            Some(CarStatus::Running) | None => "still running".to_owned(),
            Some(CarStatus::Finished) => "finished".to_owned(),
            Some(CarStatus::Retired { reason }) => format!("retired ({reason})"),
        };
        let seen = if planned + ctrv > 0 {
            format!("; other cars predicted {planned} times from their plans, {ctrv} times by CTRV")
        } else {
            String::new()
        };
        eprintln!("car {car}: {status}; {sent} commands sent{seen}");
    }
    eprintln!(
        "{}",
        match report.ending {
            Ending::RaceOver => "the race is over",
            Ending::CarsOut => "all my cars are out of the race",
            Ending::Shutdown => "stopped",
            Ending::ServerGone => "the server is gone before the end of the race; stopping",
        }
    );
    if report.ending == Ending::ServerGone {
        // Not an error of this agent, but not a finished race either: its own exit status.
        eprintln!("race {race_id}: no result for my cars (exit status 3)");
        std::process::exit(3);
    }
    Ok(())
}

fn drive(path: Option<PathBuf>, cars: &[String], json: bool, telemetry: Option<PathBuf>) -> Result<()> {
    let scenario = load(path.as_deref())?;
    for id in cars {
        if !scenario.cars.iter().any(|c| &c.id == id) {
            bail!("scenario {} has no car {id:?}", scenario.path.display());
        }
    }
    let mut rows = telemetry.as_ref().map(|_| Vec::new());
    let report = run_scenario(&scenario, cars, rows.as_mut());
    if let (Some(path), Some(rows)) = (telemetry, rows) {
        write_telemetry(&path, &rows).with_context(|| format!("writing telemetry to {}", path.display()))?;
    }
    if json {
        say!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        print_drive(&report);
    }
    Ok(())
}

fn print_drive(r: &DriveReport) {
    say!("{} on {} ({} laps, {} obstacles, Ts = {} s)", r.scenario, r.track, r.laps, r.obstacles, r.ts);
    // Columns as wide as the longest id and profile name, at least 14.
    let wc = r.cars.iter().map(|c| c.id.len()).max().unwrap_or(0).max(14);
    let wp = r.cars.iter().map(|c| c.profile.len()).max().unwrap_or(0).max(14);
    say!(
        "{:<wc$} {:<wp$} {:>4} {:>16} {:>8} {:>8} {:>9} {:>9} {:>9} {:>9} {:>9}",
        "car", "profile", "laps", "lap times (s)", "limits", "excess", "contacts", "clear(m)", "mean(ms)", "p99(ms)", "max(ms)"
    );
    for c in &r.cars {
        let laps: Vec<String> = c.run.lap_times_s.iter().map(|t| format!("{t:.2}")).collect();
        say!(
            "{:<wc$} {:<wp$} {:>4} {:>16} {:>8} {:>8.3} {:>9} {:>9} {:>9.3} {:>9.3} {:>9.3}",
            c.id,
            c.profile,
            c.run.laps_completed,
            laps.join(" "),
            c.run.track_limit_violations,
            c.run.max_track_excess_m,
            c.run.obstacle_contacts,
            c.run.min_obstacle_clearance_m.map_or("-".into(), |v| format!("{v:.3}")),
            c.run.solve_ms.mean,
            c.run.solve_ms.p99,
            c.run.solve_ms.max,
        );
    }
    for c in &r.cars {
        let statuses: Vec<String> = c.run.solver_status.iter().map(|(k, v)| format!("{k} {v}")).collect();
        say!("  {}: {:?} after {:.2} s; solver: {}", c.id, c.run.outcome, c.run.time_s, statuses.join(", "));
    }
}

fn write_telemetry(path: &Path, cars: &[(String, Vec<TelemetryRow>)]) -> Result<()> {
    let mut w = std::io::BufWriter::new(std::fs::File::create(path)?);
    writeln!(
        w,
        "car,t,px,py,phi,vx,vy,omega,d,delta,solve_ms,status,inner_iterations,outer_iterations,max_violation,progress_m,lateral_m"
    )?;
    for (car, rows) in cars {
        for r in rows {
            writeln!(
                w,
                "{car},{:.3},{},{},{},{},{},{},{},{},{:.4},{},{},{},{},{},{}",
                r.t, r.px, r.py, r.phi, r.vx, r.vy, r.omega, r.d, r.delta, r.solve_ms, r.status,
                r.inner_iterations, r.outer_iterations, r.max_violation, r.progress_m, r.lateral_m
            )?;
        }
    }
    w.flush()?;
    Ok(())
}

#[derive(serde::Serialize)]
struct BenchRow {
    scenario: String,
    car: String,
    preset: String,
    steps: usize,
    repeats: usize,
    /// Of the per-step minimum over the repeats, in ms.
    solve_ms: Summary,
    mean_inner_iterations: f64,
    /// Forward rollouts of the model per step (deterministic: the work, without the noise).
    mean_rollouts: f64,
    p99_over_ts: f64,
}

fn bench(paths: &[PathBuf], repeat: usize, json: bool) -> Result<()> {
    if repeat == 0 {
        bail!("--repeat must be at least 1");
    }
    let scenarios: Vec<Scenario> = if paths.is_empty() {
        embedded::PAPER_SCENARIOS
            .iter()
            .map(|p| Ok(parse_scenario(Path::new(p), &embedded::read(Path::new(p))?, embedded::read)?))
            .collect::<Result<_>>()?
    } else {
        paths.iter().map(|p| Ok(load_scenario(p)?)).collect::<Result<_>>()?
    };
    let mut out = Vec::new();
    for s in &scenarios {
        for car in s.cars.iter().filter(|c| c.profile.controller.preset().is_some()) {
            let only = [car.id.clone()];
            let mut best: Vec<f64> = Vec::new();
            let (mut inner, mut rollouts) = (0.0, 0.0);
            let mut digest = None;
            for _ in 0..repeat {
                let mut rows = Vec::new();
                let report = run_scenario(s, &only, Some(&mut rows));
                let run = &report.cars[0].run;
                if digest.get_or_insert_with(|| run.digest.clone()) != &run.digest {
                    bail!("{} / {}: the closed loop is not deterministic", s.name, car.id);
                }
                let steps = &rows[0].1;
                if best.is_empty() {
                    best = vec![f64::INFINITY; steps.len()];
                    let mean = |f: &dyn Fn(&pitwall::race::drive::TelemetryRow) -> f64| steps.iter().map(f).sum::<f64>() / steps.len() as f64;
                    inner = mean(&|r| r.inner_iterations as f64);
                    rollouts = mean(&|r| r.rollouts as f64);
                }
                for (b, r) in best.iter_mut().zip(steps) {
                    *b = b.min(r.solve_ms);
                }
            }
            let summary = Summary::of(&best);
            out.push(BenchRow {
                scenario: s.name.clone(),
                car: car.id.clone(),
                preset: match &car.profile.controller {
                    // The progress cost runs on a preset's solver but is its own variant here.
                    pitwall::scenario::ControllerConfig::Nmpc(t) if t.progress.is_some() => "progress",
                    c => c.preset().map_or("-", |p| p.name()),
                }
                .to_owned(),
                steps: best.len(),
                repeats: repeat,
                solve_ms: summary,
                mean_inner_iterations: inner,
                mean_rollouts: rollouts,
                p99_over_ts: summary.p99 / (s.ts * 1e3),
            });
        }
    }
    if json {
        say!("{}", serde_json::to_string_pretty(&out)?);
        return Ok(());
    }
    say!("NMPC step time, per-step minimum over {repeat} runs of each deterministic closed loop (ms)");
    say!(
        "{:<26} {:<8} {:<7} {:>6} {:>8} {:>8} {:>8} {:>8} {:>7} {:>9} {:>9}",
        "scenario", "car", "preset", "steps", "mean", "p50", "p99", "max", "inner", "rollouts", "p99/Ts"
    );
    for r in &out {
        say!(
            "{:<26} {:<8} {:<7} {:>6} {:>8.4} {:>8.4} {:>8.4} {:>8.4} {:>7.1} {:>9.1} {:>9.4}",
            r.scenario, r.car, r.preset, r.steps, r.solve_ms.mean, r.solve_ms.p50, r.solve_ms.p99,
            r.solve_ms.max, r.mean_inner_iterations, r.mean_rollouts, r.p99_over_ts
        );
    }
    for preset in ["paper", "strict", "progress"] {
        let rows: Vec<&BenchRow> = out.iter().filter(|r| r.preset == preset).collect();
        if !rows.is_empty() {
            let mean = rows.iter().map(|r| r.solve_ms.mean).sum::<f64>() / rows.len() as f64;
            let rollouts = rows.iter().map(|r| r.mean_rollouts).sum::<f64>() / rows.len() as f64;
            say!(
                "{preset}: mean over scenarios {mean:.4} ms ({:.2}% of Ts), {rollouts:.1} rollouts a step",
                100.0 * mean / (scenarios[0].ts * 1e3)
            );
        }
    }
    Ok(())
}
