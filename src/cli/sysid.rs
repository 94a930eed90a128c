//! `pitwall sysid record` and `pitwall sysid fit`: flags in, the library's experiment and fit,
//! a summary out.

use std::io::Write;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use clap::Subcommand;

use pitwall::scenario::embedded;
use pitwall::scenario::load_scenario;
use pitwall::sysid::fit::FitOptions;
use pitwall::sysid::pipeline::{run_fit, FitJob};
use pitwall::sysid::record::{dataset_from_run, experiment_car};
use pitwall::sysid::{data, ZETA_LABELS};

#[derive(Subcommand)]
pub enum SysidCommand {
    /// Run the experiment: the scenario's excitation car plays its programme in a race (a
    /// server and an agent process, as `race` runs them), and its measured states and inputs
    /// are written as CSV, one row per sample time Ts.
    Record {
        /// Scenario TOML (default: the built-in scenarios/sysid-pad.toml).
        #[arg(long)]
        scenario: Option<PathBuf>,
        /// The dataset to write (CSV).
        #[arg(long, default_value = "sysid.csv")]
        out: PathBuf,
        /// The car that plays the programme (default: the first with an excitation profile).
        #[arg(long)]
        car: Option<String>,
        /// Run the race in this process, without a network (same world, same sensors).
        #[arg(long)]
        in_process: bool,
        /// The race's run folder (default: runs/<race id>/).
        #[arg(long)]
        run_dir: Option<PathBuf>,
        /// The race id (default: <scenario name>-<seed>).
        #[arg(long)]
        race_id: Option<String>,
    },
    /// Fit zeta = [Bf, Br, Cf, Cr, Df, Dr, Cm1..Cm4] to a dataset by bounded least squares of
    /// eq. (5); write an agent profile that believes it, and a report with a Fig. 2.
    Fit {
        /// The dataset (CSV, as `sysid record` writes it).
        data: PathBuf,
        /// Bounds on zeta (TOML, e.g. `bf = [2.0, 30.0]`; default: wide physical bounds).
        #[arg(long)]
        bounds: Option<PathBuf>,
        /// The agent profile to write.
        #[arg(long, default_value = "agents/identified.toml")]
        out: PathBuf,
        /// The profile to start from: controller, tuning, mass and geometry (default: the
        /// built-in nmpc-strict).
        #[arg(long)]
        base: Option<PathBuf>,
        /// Where report.md and fig2.svg go (default: <data file without .csv>-report/).
        #[arg(long)]
        report_dir: Option<PathBuf>,
        /// A scenario whose plant is the truth, to compare against (a simulated experiment).
        #[arg(long)]
        truth: Option<PathBuf>,
        /// Starts of the least squares (the base's zeta, then seeded points in the bounds).
        #[arg(long, default_value_t = 4)]
        starts: usize,
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// Width (%) of the weak prior toward the base's zeta that fixes what the data cannot
        /// separate (the C-D split of a tyre); 0 fits eq. (5) alone.
        #[arg(long, value_name = "PERCENT", default_value_t = 30.0)]
        prior: f64,
    },
}

pub fn run(command: SysidCommand) -> Result<()> {
    match command {
        SysidCommand::Record { scenario, out, car, in_process, run_dir, race_id } => {
            record(scenario.as_deref(), &out, car.as_deref(), in_process, run_dir.as_deref(), race_id.as_deref())
        }
        SysidCommand::Fit { data, bounds, out, base, report_dir, truth, starts, seed, prior } => {
            if !(prior.is_finite() && prior >= 0.0) {
                anyhow::bail!("--prior must be a percentage >= 0 (got {prior})");
            }
            let prior = (prior > 0.0).then_some(prior / 100.0);
            fit(data, bounds, out, base, report_dir, truth, (starts, seed, prior))
        }
    }
}

fn record(
    path: Option<&Path>,
    out: &Path,
    car: Option<&str>,
    in_process: bool,
    run_dir: Option<&Path>,
    race_id: Option<&str>,
) -> Result<()> {
    let scenario = crate::load_or(path, embedded::SYSID_SCENARIO)?;
    let (index, programme) = experiment_car(&scenario, car)?;
    eprintln!(
        "sysid record: car {} plays {} segments ({:.1} s) on {}, sampled every {} s, sensors {}",
        scenario.cars[index].id,
        programme.segment.len(),
        programme.duration_s(),
        scenario.track.name(),
        scenario.ts,
        if scenario.sensors.is_off() { "noise-free".to_owned() } else { format!("{:?}", scenario.sensors) },
    );
    let dir = crate::race_of(&scenario, path, run_dir, in_process, race_id)?;
    let dataset = dataset_from_run(&scenario, index, programme, &dir)?;
    if let Some(parent) = out.parent().filter(|p| !p.as_os_str().is_empty()) {
        std::fs::create_dir_all(parent).with_context(|| format!("creating {}", parent.display()))?;
    }
    std::fs::write(out, data::write_csv(&dataset)).with_context(|| format!("writing {}", out.display()))?;
    say!(
        "wrote {}: {} samples in {} segments at {} s (run folder {})",
        out.display(),
        dataset.samples.len(),
        dataset.segments.len(),
        dataset.ts,
        dir.display()
    );
    Ok(())
}

#[allow(clippy::too_many_arguments)]
fn fit(
    data_path: PathBuf,
    bounds: Option<PathBuf>,
    out: PathBuf,
    base: Option<PathBuf>,
    report_dir: Option<PathBuf>,
    truth: Option<PathBuf>,
    (starts, seed, prior_sigma_log): (usize, u64, Option<f64>),
) -> Result<()> {
    let base = match base {
        Some(p) => {
            let text = std::fs::read_to_string(&p).with_context(|| format!("reading {}", p.display()))?;
            (p, text)
        }
        None => {
            let p = PathBuf::from("agents/nmpc-strict.toml");
            let text = embedded::read(&p)?;
            (p, text)
        }
    };
    let truth = truth.map(|p| load_scenario(&p).map(|s| s.plant.vehicle)).transpose()?;
    let report_dir = report_dir.unwrap_or_else(|| {
        let stem = data_path.file_stem().map_or_else(|| "sysid".into(), |s| s.to_string_lossy().into_owned());
        data_path.with_file_name(format!("{stem}-report"))
    });
    let options = FitOptions { starts: starts.max(1), seed, prior_sigma_log, ..FitOptions::default() };
    let job = FitJob { data_path, bounds_path: bounds, base, out_profile: out, report_dir, truth, options };
    let o = run_fit(&job)?;
    let f = &o.fit;
    say!("fitted {} one-step pairs, {} starts (best cost {:.6e})", f.pairs, f.starts.len(), f.starts[0].cost);
    for (i, label) in ZETA_LABELS.iter().enumerate() {
        let rel = 100.0 * f.std_err[i] / f.zeta[i].abs();
        let vs = truth.map(|t| format!("  (true {:.6e}, {:+.2} %)", t.zeta()[i], 100.0 * (f.zeta[i] / t.zeta()[i] - 1.0)));
        say!("  {label:>4} = {:.6e} ± {rel:.2} %{}", f.zeta[i], vs.unwrap_or_default());
    }
    for line in f.identifiability.summary() {
        say!("  {line}");
    }
    for (h, b) in o.validation.iter().zip(&o.baseline) {
        say!(
            "  held out, {} s ahead ({} windows): vx {:.3e} m/s, vy {:.3e} m/s, omega {:.3e} rad/s, position {:.3e} m (base profile: {:.3e}, {:.3e}, {:.3e}, {:.3e})",
            h.horizon_s, h.windows, h.rms[0], h.rms[1], h.rms[2], h.position_rms_m, b.rms[0], b.rms[1], b.rms[2], b.position_rms_m
        );
    }
    say!("wrote {} (profile {}), {}, {}", job.out_profile.display(), o.profile.name, o.report_path.display(), o.figure_path.display());
    Ok(())
}
