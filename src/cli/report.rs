//! `pitwall report`, `pitwall leaderboard` and `pitwall runs`: the commands that read a run
//! folder or the results database (they share the filters of `leaderboard` and `runs`; the
//! report and the record of a run folder are in `common`, as `race` and `sweep` make them too).

use std::path::{Path, PathBuf};

use anyhow::{Context, Result};

use pitwall::db::{self, Db, Filter, RankBy, DEFAULT_DB};
use pitwall::{race, report};

use super::common::{opt, print_leaderboard, record, write_report, DbArgs};

/// The flags of `pitwall report`.
#[derive(clap::Args)]
pub struct ReportArgs {
    /// The run folder (runs/<race id>/).
    run_dir: PathBuf,
    /// Instead of the report: this car's lidar scan at --at, recomputed from the run folder,
    /// into scan-<car>-<tick>.svg (drawn on the track) and scan-<car>-<tick>.csv (its beams).
    #[arg(long, value_name = "CAR", requires = "at")]
    scan: Option<String>,
    /// With --scan: the race time (s); the scan is the car's newest at or before it.
    #[arg(long, value_name = "T", requires = "scan", allow_negative_numbers = true)]
    at: Option<f64>,
    #[command(flatten)]
    db: DbArgs,
}

/// The flags of `pitwall leaderboard`.
#[derive(clap::Args)]
pub struct LeaderboardArgs {
    #[command(flatten)]
    filter: FilterArgs,
    /// The ranking key (the others break ties).
    #[arg(long, value_enum, default_value = "best-lap")]
    by: RankBy,
}

/// The flags of `pitwall runs`.
#[derive(clap::Args)]
pub struct RunsArgs {
    #[command(flatten)]
    filter: FilterArgs,
    /// At most this many.
    #[arg(long, default_value_t = 20)]
    limit: usize,
}

/// The filters of `leaderboard` and `runs`.
#[derive(clap::Args, Debug, Clone)]
pub struct FilterArgs {
    /// Only races of this scenario (its name).
    #[arg(long)]
    scenario: Option<String>,
    /// Only races on this track (its name).
    #[arg(long)]
    track: Option<String>,
    /// Only entries (leaderboard) or races with an entry (runs) of this profile.
    #[arg(long)]
    profile: Option<String>,
    /// Only races of this sweep.
    #[arg(long)]
    sweep: Option<String>,
    /// The results database.
    #[arg(long, value_name = "PATH", default_value = DEFAULT_DB)]
    db: PathBuf,
    /// Print JSON.
    #[arg(long)]
    json: bool,
}

impl From<&FilterArgs> for Filter {
    fn from(args: &FilterArgs) -> Filter {
        Filter {
            scenario: args.scenario.clone(),
            track: args.track.clone(),
            profile: args.profile.clone(),
            sweep: args.sweep.clone(),
        }
    }
}

/// `pitwall report RUN_DIR`, or with `--scan CAR --at T` one car's scan.
pub fn report(args: ReportArgs) -> Result<()> {
    let (dir, db) = (&args.run_dir, &args.db);
    if let (Some(car), Some(at)) = (&args.scan, args.at) {
        return scan(dir, car, at);
    }
    let run = write_report(dir)?;
    if db.no_db {
        return Ok(());
    }
    if db::is_running(dir) {
        eprintln!(
            "the race of {} is still running: not recorded (its end records it)",
            dir.display()
        );
        return Ok(());
    }
    record(&mut Db::open(&db.db)?, &run)
}

/// `pitwall report RUN_DIR --scan CAR --at T`: the two files written, their paths printed.
fn scan(dir: &Path, car: &str, at: f64) -> Result<()> {
    let run = race::read_run(dir).context("reading the run folder for the scan")?;
    let scan = report::scan_at(&run, car, at).with_context(|| format!("{}", dir.display()))?;
    let name = format!("scan-{}-{}", scan.car, scan.tick);
    for (ext, text) in [("svg", &scan.svg), ("csv", &scan.csv)] {
        let path = dir.join(format!("{name}.{ext}"));
        std::fs::write(&path, text).with_context(|| format!("writing {}", path.display()))?;
        say!("{}", path.display());
    }
    eprintln!(
        "scan of {} at tick {} (t = {:.3} s): {} of {} beams return",
        scan.car, scan.tick, scan.t_s, scan.returns, scan.beams
    );
    Ok(())
}

/// `pitwall leaderboard`.
pub fn leaderboard(args: LeaderboardArgs) -> Result<()> {
    let f = &args.filter;
    print_leaderboard(&f.db, &f.into(), args.by, f.json)
}

/// `pitwall runs`.
pub fn runs(args: RunsArgs) -> Result<()> {
    let f = &args.filter;
    let db = Db::open(&f.db)?;
    let rows = db.runs(&f.into(), args.limit)?;
    if f.json {
        say!("{}", serde_json::to_string_pretty(&rows)?);
        return Ok(());
    }
    if rows.is_empty() {
        say!("no races recorded in {} match", f.db.display());
        return Ok(());
    }
    let wi = rows.iter().map(|r| r.race_id.len()).max().unwrap_or(0).max(7);
    let ws = rows.iter().map(|r| r.scenario.len()).max().unwrap_or(0).max(8);
    say!(
        "{:<wi$} {:<ws$} {:<14} {:<9} {:>9} {:>4} {:<14} {:>9} {:>9}  run folder",
        "race id",
        "scenario",
        "track",
        "status",
        "time (s)",
        "cars",
        "first",
        "best (s)",
        "incidents"
    );
    for r in &rows {
        let status = if r.recovered { format!("{}*", r.status) } else { r.status.clone() };
        say!(
            "{:<wi$} {:<ws$} {:<14} {:<9} {:>9.2} {:>4} {:<14} {:>9} {:>9}  {}",
            r.race_id,
            r.scenario,
            r.track,
            status,
            r.time_s,
            r.cars,
            r.winner.as_deref().unwrap_or("-"),
            opt(r.best_lap_s, 3),
            r.incidents,
            r.run_dir
        );
    }
    if rows.iter().any(|r| r.recovered) {
        say!("* rebuilt from the logs: the race left no results.json (killed)");
    }
    Ok(())
}
