//! What several subcommands share about a race's results: the run folder's `report.html` and
//! its record in the results database (`race`, `report`, `sweep`), and the leaderboard table
//! (`leaderboard`, `sweep`).
//!
//! When a race is recorded (see `pitwall::db` for the database's decisions):
//! - `pitwall race`, at the end of every race, finished or aborted, in process or networked
//!   (read back from the run folder the server wrote), then any unrecorded run folder beside
//!   it whose race is not running (a race killed before it could record itself);
//! - `pitwall report DIR`, every time (the folder's rows are replaced), unless the race is
//!   still running: then the report is written but nothing is recorded.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, Result};

use pitwall::db::{Db, Filter, RankBy, DEFAULT_DB};
use pitwall::race::{self, RunRecord};

/// Where the results go.
#[derive(clap::Args, Debug, Clone)]
pub struct DbArgs {
    /// The results database (SQLite; created if missing).
    #[arg(long, value_name = "PATH", default_value = DEFAULT_DB)]
    pub db: PathBuf,
    /// Record nothing in the results database.
    #[arg(long)]
    pub no_db: bool,
}

impl Default for DbArgs {
    fn default() -> Self {
        DbArgs { db: PathBuf::from(DEFAULT_DB), no_db: false }
    }
}

/// Writes `dir/report.html` from the run folder; returns what was read.
pub fn write_report(dir: &Path) -> Result<RunRecord> {
    let started = Instant::now();
    let run = race::read_run(dir).context("reading the run folder for its report")?;
    let html = pitwall::report::html(&run);
    let path = dir.join("report.html");
    // Written aside and renamed: a reader never sees half a page.
    let tmp = dir.join(".report.html.tmp");
    std::fs::write(&tmp, &html).with_context(|| format!("writing {}", tmp.display()))?;
    std::fs::rename(&tmp, &path).with_context(|| format!("writing {}", path.display()))?;
    for d in &run.dropped {
        eprintln!("warning: {}: left out {d}", dir.display());
    }
    if run.recovered {
        eprintln!(
            "warning: {}: no results.json; the results were rebuilt from the logs (aborted race)",
            dir.display()
        );
    }
    eprintln!(
        "report: {} ({:.0} kB, {:.0} ms)",
        path.display(),
        html.len() as f64 / 1e3,
        started.elapsed().as_secs_f64() * 1e3
    );
    Ok(run)
}

/// Records `run` in the database `db`.
pub fn record(db: &mut Db, run: &RunRecord) -> Result<()> {
    let r = db.record(run, None)?;
    eprintln!(
        "recorded in {} as {}{}",
        db.path().display(),
        r.status,
        if r.replaced { " (replacing its earlier record)" } else { "" }
    );
    Ok(())
}

/// After `pitwall race`: the report and the record of `dir`, then of the unrecorded run folders
/// beside it. Failures are warnings: the race itself is what the command reports on.
pub fn after_race(dir: &Path, args: &DbArgs) {
    let run = match write_report(dir) {
        Ok(run) => run,
        Err(e) => {
            eprintln!("warning: no report: {e:#}");
            return;
        }
    };
    if args.no_db {
        return;
    }
    let recorded = Db::open(&args.db).map_err(anyhow::Error::from).and_then(|mut db| {
        record(&mut db, &run)?;
        let beside = dir.parent().filter(|p| !p.as_os_str().is_empty()).unwrap_or(Path::new("."));
        for other in db.unrecorded(beside)? {
            match race::read_run(&other) {
                Ok(run) => {
                    eprintln!("found the unrecorded race {}", other.display());
                    record(&mut db, &run)?;
                }
                Err(e) => eprintln!("warning: {} is not recorded: {e}", other.display()),
            }
        }
        Ok(())
    });
    if let Err(e) = recorded {
        eprintln!("warning: the race is not in the results database: {e:#}");
    }
}

/// A figure with `decimals` decimals, or `-`.
pub fn opt(v: Option<f64>, decimals: usize) -> String {
    v.map_or_else(|| "-".into(), |v| format!("{v:.decimals$}"))
}

/// The leaderboard of the races `filter` keeps in the database at `path`, as a table or JSON.
pub fn print_leaderboard(path: &Path, filter: &Filter, by: RankBy, json: bool) -> Result<()> {
    let db = Db::open(path)?;
    let rows = db.leaderboard(filter, by)?;
    if json {
        say!("{}", serde_json::to_string_pretty(&rows)?);
        return Ok(());
    }
    if rows.is_empty() {
        say!("no races recorded in {} match", path.display());
        return Ok(());
    }
    let wp = rows.iter().map(|r| r.profile.len()).max().unwrap_or(0).max(8);
    say!(
        "{:>4} {:<wp$} {:<8} {:<20} {:>5} {:>8} {:>5} {:>10} {:>10} {:>9} {:>10} {:>9}",
        "rank",
        "profile",
        "tuning",
        "controller",
        "races",
        "finishes",
        "laps",
        "best (s)",
        "mean (s)",
        "inc/lap",
        "solve (ms)",
        "p99 (ms)"
    );
    for r in &rows {
        let controller = match &r.preset {
            Some(p) => format!("{} ({p})", r.controller),
            None => r.controller.clone(),
        };
        say!(
            "{:>4} {:<wp$} {:<8} {:<20} {:>5} {:>8} {:>5} {:>10} {:>10} {:>9} {:>10} {:>9}",
            r.rank,
            r.profile,
            r.tuning_hash,
            controller,
            r.races,
            format!("{}/{}", r.finishes, r.entries),
            r.laps,
            opt(r.best_lap_s, 3),
            opt(r.mean_lap_s, 3),
            opt(r.incidents_per_lap, 2),
            opt(r.mean_solve_ms, 3),
            opt(r.worst_p99_solve_ms, 3)
        );
    }
    Ok(())
}
