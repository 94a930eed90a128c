//! `pitwall drive`: each car of a scenario driven alone, in process, plant in the loop; the
//! summary as a table or JSON, the per-step telemetry as CSV.

use std::io::Write;
use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};

use pitwall::race::drive::TelemetryRow;
use pitwall::race::drive::{run_scenario, DriveReport};

/// The flags of `pitwall drive`.
#[derive(clap::Args)]
pub struct DriveArgs {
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
}

/// `pitwall drive`.
pub fn run(args: DriveArgs) -> Result<()> {
    let scenario = super::load(args.scenario.as_deref())?;
    for id in &args.cars {
        if !scenario.cars.iter().any(|c| &c.id == id) {
            bail!("scenario {} has no car {id:?}", scenario.path.display());
        }
    }
    let mut rows = args.telemetry.as_ref().map(|_| Vec::new());
    let report = run_scenario(&scenario, &args.cars, rows.as_mut());
    if let (Some(path), Some(rows)) = (args.telemetry, rows) {
        write_telemetry(&path, &rows)
            .with_context(|| format!("writing telemetry to {}", path.display()))?;
    }
    if args.json {
        say!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        print_drive(&report);
    }
    Ok(())
}

fn print_drive(r: &DriveReport) {
    say!(
        "{} on {} ({} laps, {} obstacles, Ts = {} s)",
        r.scenario,
        r.track,
        r.laps,
        r.obstacles,
        r.ts
    );
    // Columns as wide as the longest id and profile name, at least 14.
    let wc = r.cars.iter().map(|c| c.id.len()).max().unwrap_or(0).max(14);
    let wp = r.cars.iter().map(|c| c.profile.len()).max().unwrap_or(0).max(14);
    say!(
        "{:<wc$} {:<wp$} {:>4} {:>16} {:>8} {:>8} {:>9} {:>9} {:>9} {:>9} {:>9}",
        "car",
        "profile",
        "laps",
        "lap times (s)",
        "limits",
        "excess",
        "contacts",
        "clear(m)",
        "mean(ms)",
        "p99(ms)",
        "max(ms)"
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
        let statuses: Vec<String> =
            c.run.solver_status.iter().map(|(k, v)| format!("{k} {v}")).collect();
        say!(
            "  {}: {:?} after {:.2} s; solver: {}",
            c.id,
            c.run.outcome,
            c.run.time_s,
            statuses.join(", ")
        );
    }
}

fn write_telemetry(path: &Path, cars: &[(String, Vec<TelemetryRow>)]) -> Result<()> {
    let mut w = std::io::BufWriter::new(std::fs::File::create(path)?);
    writeln!(
        w,
        "car,t,px,py,phi,vx,vy,omega,d,delta,solve_ms,status,inner_iterations,outer_iterations,\
         max_violation,progress_m,lateral_m"
    )?;
    for (car, rows) in cars {
        for r in rows {
            writeln!(
                w,
                "{car},{:.3},{},{},{},{},{},{},{},{},{:.4},{},{},{},{},{},{}",
                r.t,
                r.px,
                r.py,
                r.phi,
                r.vx,
                r.vy,
                r.omega,
                r.d,
                r.delta,
                r.solve_ms,
                r.status,
                r.inner_iterations,
                r.outer_iterations,
                r.max_violation,
                r.progress_m,
                r.lateral_m
            )?;
        }
    }
    w.flush()?;
    Ok(())
}
