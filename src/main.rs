//! The `pitwall` command line: parses arguments, sets up logging, calls the library, prints.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::{bail, Context, Result};
use clap::{Parser, Subcommand};

use pitwall::drive::TelemetryRow;
use pitwall::embedded;
use pitwall::runner::{run_scenario, DriveReport};
use pitwall::scenario::{load_scenario, parse_scenario, Scenario};
use pitwall::stats::Summary;

/// `println!` that does not panic when stdout is closed early (`pitwall drive | head`).
macro_rules! say {
    ($($arg:tt)*) => {{
        let _ = writeln!(std::io::stdout(), $($arg)*);
    }};
}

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

/// A scenario from disk, or the built-in one of that name when no path is given.
fn load(path: Option<&Path>) -> Result<Scenario> {
    match path {
        Some(p) => Ok(load_scenario(p)?),
        None => {
            let p = Path::new(embedded::DEFAULT_SCENARIO);
            Ok(parse_scenario(p, &embedded::read(p)?, embedded::read)?)
        }
    }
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
    say!(
        "{:<14} {:<14} {:>4} {:>16} {:>8} {:>8} {:>9} {:>9} {:>9} {:>9} {:>9}",
        "car", "profile", "laps", "lap times (s)", "limits", "excess", "contacts", "clear(m)", "mean(ms)", "p99(ms)", "max(ms)"
    );
    for c in &r.cars {
        let laps: Vec<String> = c.run.lap_times_s.iter().map(|t| format!("{t:.2}")).collect();
        say!(
            "{:<14} {:<14} {:>4} {:>16} {:>8} {:>8.3} {:>9} {:>9} {:>9.3} {:>9.3} {:>9.3}",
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
            let mut inner = 0.0;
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
                    inner = steps.iter().map(|r| r.inner_iterations as f64).sum::<f64>() / steps.len() as f64;
                }
                for (b, r) in best.iter_mut().zip(steps) {
                    *b = b.min(r.solve_ms);
                }
            }
            let summary = Summary::of(&best);
            out.push(BenchRow {
                scenario: s.name.clone(),
                car: car.id.clone(),
                preset: car.profile.controller.preset().map_or("-", |p| p.name()).to_owned(),
                steps: best.len(),
                repeats: repeat,
                solve_ms: summary,
                mean_inner_iterations: inner,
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
        "{:<26} {:<8} {:<7} {:>6} {:>8} {:>8} {:>8} {:>8} {:>7} {:>9}",
        "scenario", "car", "preset", "steps", "mean", "p50", "p99", "max", "inner", "p99/Ts"
    );
    for r in &out {
        say!(
            "{:<26} {:<8} {:<7} {:>6} {:>8.4} {:>8.4} {:>8.4} {:>8.4} {:>7.1} {:>9.4}",
            r.scenario, r.car, r.preset, r.steps, r.solve_ms.mean, r.solve_ms.p50, r.solve_ms.p99,
            r.solve_ms.max, r.mean_inner_iterations, r.p99_over_ts
        );
    }
    for preset in ["paper", "strict"] {
        let rows: Vec<&BenchRow> = out.iter().filter(|r| r.preset == preset).collect();
        if !rows.is_empty() {
            let mean = rows.iter().map(|r| r.solve_ms.mean).sum::<f64>() / rows.len() as f64;
            say!("{preset}: mean over scenarios {mean:.4} ms ({:.2}% of Ts)", 100.0 * mean / (scenarios[0].ts * 1e3));
        }
    }
    Ok(())
}
