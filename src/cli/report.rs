//! `pitwall report`, `pitwall leaderboard` and `pitwall runs`: the commands that read a run
//! folder or the results database (they share the filters of `leaderboard` and `runs`; the
//! report and the record of a run folder are in `common`, as `race` and `sweep` make them too).

use std::path::PathBuf;

use anyhow::Result;

use pitwall::db::{self, Db, Filter, RankBy, DEFAULT_DB};

use super::common::{opt, print_leaderboard, record, write_report, DbArgs};

/// The flags of `pitwall report`.
#[derive(clap::Args)]
pub struct ReportArgs {
    /// The run folder (runs/<race id>/).
    run_dir: PathBuf,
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

/// `pitwall report RUN_DIR`.
pub fn report(args: ReportArgs) -> Result<()> {
    let (dir, db) = (&args.run_dir, &args.db);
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
