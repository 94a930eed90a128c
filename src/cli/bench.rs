//! `pitwall bench`: the closed-loop NMPC solve times of `pitwall::race::bench`, as a table or JSON.

use std::num::NonZeroUsize;
use std::path::PathBuf;

use anyhow::{Context, Result};

use pitwall::race::bench::{self, Figures};
use pitwall::scenario::embedded;
use pitwall::scenario::{load_scenario, Scenario};

/// The flags of `pitwall bench`.
#[derive(clap::Args)]
pub struct BenchArgs {
    /// Scenarios (default: the paper's six, built in).
    scenarios: Vec<PathBuf>,
    #[arg(long, default_value_t = 5)]
    repeat: usize,
    /// Print the figures as JSON.
    #[arg(long)]
    json: bool,
}

/// `pitwall bench`.
pub fn run(args: BenchArgs) -> Result<()> {
    let repeat = NonZeroUsize::new(args.repeat).context("--repeat must be at least 1")?;
    let scenarios: Vec<Scenario> = if args.scenarios.is_empty() {
        embedded::PAPER_SCENARIOS.iter().map(|p| super::load_or(None, p)).collect::<Result<_>>()?
    } else {
        args.scenarios.iter().map(|p| Ok(load_scenario(p)?)).collect::<Result<_>>()?
    };
    let figures = bench::measure(&scenarios, repeat)?;
    if args.json {
        say!("{}", serde_json::to_string_pretty(&figures.rows)?);
    } else {
        print_bench(&figures);
    }
    Ok(())
}

fn print_bench(f: &Figures) {
    say!(
        "NMPC step time, per-step minimum over {} runs of each deterministic closed loop (ms)",
        f.repeat
    );
    say!(
        "{:<26} {:<8} {:<7} {:>6} {:>8} {:>8} {:>8} {:>8} {:>7} {:>9} {:>9}",
        "scenario",
        "car",
        "preset",
        "steps",
        "mean",
        "p50",
        "p99",
        "max",
        "inner",
        "rollouts",
        "p99/Ts"
    );
    for r in &f.rows {
        say!(
            "{:<26} {:<8} {:<7} {:>6} {:>8.4} {:>8.4} {:>8.4} {:>8.4} {:>7.1} {:>9.1} {:>9.4}",
            r.scenario,
            r.car,
            r.preset,
            r.steps,
            r.solve_ms.mean,
            r.solve_ms.p50,
            r.solve_ms.p99,
            r.solve_ms.max,
            r.mean_inner_iterations,
            r.mean_rollouts,
            r.p99_over_ts
        );
    }
    for p in &f.presets {
        say!(
            "{}: mean over scenarios {:.4} ms ({:.2}% of Ts), {:.1} rollouts a step",
            p.preset,
            p.mean_ms,
            p.percent_of_ts,
            p.mean_rollouts
        );
    }
}
