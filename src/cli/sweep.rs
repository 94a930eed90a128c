//! `pitwall sweep SWEEP.toml`: every variant raced (in process, lockstep, in parallel up to
//! the number of cores; see [`threads_per_race`]), reported and recorded in the results database under the sweep's
//! name, then the ranked table — the same query as `pitwall leaderboard --sweep NAME`.
//!
//! Run folders: `runs/sweeps/<sweep>-<n>/<variant>/` (`--out DIR` for another root), the
//! `-<n>` the first free suffix, so a sweep run again never mixes with the last one; its
//! races are recorded under the label `<sweep>-<n>` too.

use std::path::PathBuf;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::mpsc;

use anyhow::{bail, Context, Result};

use pitwall::db::{Db, Filter, RankBy};
use pitwall::race::run_in_process_on;
use pitwall::scenario::sweep::{load_sweep, scenario_of};

use super::common::{print_leaderboard, write_report, DbArgs};

/// The flags of `pitwall sweep`.
#[derive(clap::Args)]
pub struct SweepArgs {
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
    by: RankBy,
    #[command(flatten)]
    db: DbArgs,
}

/// The threads each of `jobs` races at a time steps its `cars` on, with `cores` cores.
///
/// Variants in parallel first, cars in parallel with what is left: a race's cars share a
/// tick (each tick waits for its slowest solve, then for the world's serial step), variants
/// share nothing. A sweep races each variant alone, one car, which has nothing to split: its
/// races get one thread, and the cores go to variants (the measurement: docs/scale.md).
pub fn threads_per_race(cores: usize, jobs: usize, cars: usize) -> usize {
    if cars <= 1 {
        1
    } else {
        (cores / jobs.max(1)).clamp(1, cars)
    }
}

/// `pitwall sweep`.
pub fn run(args: SweepArgs) -> Result<()> {
    let SweepArgs { sweep: path, out, jobs, by, db } = args;
    let sweep = load_sweep(&path)?;
    let root = out.unwrap_or_else(|| PathBuf::from("runs/sweeps"));
    let (label, dir) = (1..10_000)
        .map(|n| {
            let label = if n == 1 { sweep.name.clone() } else { format!("{}-{n}", sweep.name) };
            (label.clone(), root.join(label))
        })
        .find(|(_, d)| !d.exists())
        .context("no free sweep folder")?;
    let cores = super::race::cores();
    let cars_per_race = sweep.variants.first().map_or(1, |v| scenario_of(&sweep, v).cars.len());
    let total = sweep.variants.len();
    let jobs = jobs.unwrap_or(cores).clamp(1, total.max(1));
    let threads = threads_per_race(cores, jobs, cars_per_race);
    eprintln!(
        "sweep {label}: {total} variants of car {} on {} ({}), {jobs} at a time on {threads} thread{} each, into {}",
        sweep.variants[0].car.profile_path.display(),
        sweep.base.name,
        sweep.base.track.name(),
        if threads == 1 { "" } else { "s" },
        dir.display()
    );
    for v in &sweep.variants {
        let o: Vec<String> = v.overrides.iter().map(|(k, v)| format!("{k} = {v}")).collect();
        eprintln!("  {}: {}", v.label, o.join(", "));
    }
    let next = AtomicUsize::new(0);
    let (tx, rx) = mpsc::channel::<(usize, Result<PathBuf>)>();
    let mut done: Vec<Option<Result<PathBuf>>> = (0..total).map(|_| None).collect();
    std::thread::scope(|s| {
        for _ in 0..jobs.min(total) {
            let (tx, next, sweep, dir, label) = (tx.clone(), &next, &sweep, &dir, &label);
            s.spawn(move || loop {
                let i = next.fetch_add(1, Ordering::SeqCst);
                let Some(v) = sweep.variants.get(i) else { break };
                let run = dir.join(&v.label);
                let race_id = format!("{label}-{}", v.label);
                let scenario = scenario_of(sweep, v);
                let result = run_in_process_on(&scenario, &race_id, &run, threads, |_| {})
                    .map(|_| run)
                    .with_context(|| format!("variant {}", v.label));
                if tx.send((i, result)).is_err() {
                    break;
                }
            });
        }
        drop(tx);
        for (count, (i, result)) in rx.iter().enumerate() {
            let filled = 30 * (count + 1) / total;
            let bar = "#".repeat(filled) + &".".repeat(30 - filled);
            eprintln!("[{bar}] {}/{total} {}", count + 1, sweep.variants[i].label);
            done[i] = Some(result);
        }
    });
    let mut store = (!db.no_db).then(|| Db::open(&db.db)).transpose()?;
    for (v, result) in sweep.variants.iter().zip(done) {
        let run =
            result.unwrap_or_else(|| Err(anyhow::anyhow!("variant {} did not run", v.label)))?;
        let record = write_report(&run)?;
        if let Some(store) = store.as_mut() {
            store.record(&record, Some(&label))?;
        }
    }
    if db.no_db {
        bail!(
            "--no-db: the {total} races are in {}, but without the database there is no ranking",
            dir.display()
        );
    }
    say!("sweep {label}, ranked (pitwall leaderboard --sweep {label}):");
    print_leaderboard(&db.db, &Filter { sweep: Some(label), ..Filter::default() }, by, false)
}
