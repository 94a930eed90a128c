//! `pitwall sysid record` and `pitwall sysid fit`: flags in, the library's experiment and fit,
//! a summary out.

use std::path::PathBuf;

use anyhow::{Context, Result};
use clap::Subcommand;

use pitwall::scenario::embedded;
use pitwall::scenario::load_scenario;
use pitwall::sysid::fit::FitOptions;
use pitwall::sysid::pipeline::{run_fit, FitJob};
use pitwall::sysid::record::{dataset_from_run, experiment_car};
use pitwall::sysid::{data, ZETA_LABELS};

use super::common::DbArgs;
use super::race::{Layout, Race};
use super::view::RaceViewArgs;

/// The flags of `pitwall sysid`.
#[derive(clap::Args)]
pub struct SysidArgs {
    #[command(subcommand)]
    command: SysidCommand,
}

#[derive(Subcommand)]
enum SysidCommand {
    /// Run the experiment: the scenario's excitation car plays its programme in a race (a
    /// server and an agent process, as `race` runs them), and its measured states and inputs
    /// are written as CSV, one row per sample time Ts.
    Record(RecordArgs),
    /// Fit zeta = [Bf, Br, Cf, Cr, Df, Dr, Cm1..Cm4] to a dataset by bounded least squares of
    /// eq. (5); write an agent profile that believes it, and a report with a Fig. 2.
    Fit(FitArgs),
}

/// The flags of `pitwall sysid record`.
#[derive(clap::Args)]
struct RecordArgs {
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
}

/// The flags of `pitwall sysid fit`.
#[derive(clap::Args)]
struct FitArgs {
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
}

/// `pitwall sysid ...`.
pub fn run(args: SysidArgs) -> Result<()> {
    match args.command {
        SysidCommand::Record(args) => record(args),
        SysidCommand::Fit(args) => fit(FitJob::try_from(args)?),
    }
}

/// The experiment's race: as `pitwall race` runs it, recorded in the default database.
impl From<&RecordArgs> for Race {
    fn from(args: &RecordArgs) -> Race {
        Race {
            path: args.scenario.clone(),
            out: args.run_dir.clone(),
            layout: if args.in_process { Layout::InProcess(1) } else { Layout::Networked(None) },
            race_id: args.race_id.clone(),
            db: DbArgs::default(),
            watch: RaceViewArgs::default(),
        }
    }
}

fn record(args: RecordArgs) -> Result<()> {
    let scenario = super::load_or(args.scenario.as_deref(), embedded::SYSID_SCENARIO)?;
    let (index, programme) = experiment_car(&scenario, args.car.as_deref())?;
    eprintln!(
        "sysid record: car {} plays {} segments ({:.1} s) on {}, sampled every {} s, sensors {}",
        scenario.cars[index].id,
        programme.segment.len(),
        programme.duration_s(),
        scenario.track.name(),
        scenario.ts,
        if scenario.sensors.is_off() {
            "noise-free".to_owned()
        } else {
            format!("{:?}", scenario.sensors)
        },
    );
    let dir = Race::from(&args).run(&scenario)?;
    let dataset = dataset_from_run(&scenario, index, programme, &dir)?;
    let out = &args.out;
    if let Some(parent) = out.parent().filter(|p| !p.as_os_str().is_empty()) {
        std::fs::create_dir_all(parent)
            .with_context(|| format!("creating {}", parent.display()))?;
    }
    std::fs::write(out, data::write_csv(&dataset))
        .with_context(|| format!("writing {}", out.display()))?;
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

/// The flags checked, the base profile read, the truth loaded.
impl TryFrom<FitArgs> for FitJob {
    type Error = anyhow::Error;

    fn try_from(args: FitArgs) -> Result<FitJob> {
        let prior = args.prior;
        if !(prior.is_finite() && prior >= 0.0) {
            anyhow::bail!("--prior must be a percentage >= 0 (got {prior})");
        }
        let prior_sigma_log = (prior > 0.0).then_some(prior / 100.0);
        let base = match args.base {
            Some(p) => {
                let text = std::fs::read_to_string(&p)
                    .with_context(|| format!("reading {}", p.display()))?;
                (p, text)
            }
            None => {
                let p = PathBuf::from("agents/nmpc-strict.toml");
                let text = embedded::read(&p)?;
                (p, text)
            }
        };
        let truth = args.truth.map(|p| load_scenario(&p).map(|s| s.plant.vehicle)).transpose()?;
        let data_path = args.data;
        let report_dir = args.report_dir.unwrap_or_else(|| {
            let stem = data_path
                .file_stem()
                .map_or_else(|| "sysid".into(), |s| s.to_string_lossy().into_owned());
            data_path.with_file_name(format!("{stem}-report"))
        });
        let options = FitOptions {
            starts: args.starts.max(1),
            seed: args.seed,
            prior_sigma_log,
            ..FitOptions::default()
        };
        Ok(FitJob {
            data_path,
            bounds_path: args.bounds,
            base,
            out_profile: args.out,
            report_dir,
            truth,
            options,
        })
    }
}

fn fit(job: FitJob) -> Result<()> {
    let o = run_fit(&job)?;
    let f = &o.fit;
    say!(
        "fitted {} one-step pairs, {} starts (best cost {:.6e})",
        f.pairs,
        f.starts.len(),
        f.starts[0].cost
    );
    for (i, label) in ZETA_LABELS.iter().enumerate() {
        let rel = 100.0 * f.std_err[i] / f.zeta[i].abs();
        let vs = job.truth.map(|t| {
            let (truth, off) = (t.zeta()[i], 100.0 * (f.zeta[i] / t.zeta()[i] - 1.0));
            format!("  (true {truth:.6e}, {off:+.2} %)")
        });
        say!("  {label:>4} = {:.6e} ± {rel:.2} %{}", f.zeta[i], vs.unwrap_or_default());
    }
    for line in f.identifiability.summary() {
        say!("  {line}");
    }
    for (h, b) in o.validation.iter().zip(&o.baseline) {
        say!(
            "  held out, {} s ahead ({} windows): vx {:.3e} m/s, vy {:.3e} m/s, omega {:.3e} \
             rad/s, position {:.3e} m (base profile: {:.3e}, {:.3e}, {:.3e}, {:.3e})",
            h.horizon_s,
            h.windows,
            h.rms[0],
            h.rms[1],
            h.rms[2],
            h.position_rms_m,
            b.rms[0],
            b.rms[1],
            b.rms[2],
            b.position_rms_m
        );
    }
    say!(
        "wrote {} (profile {}), {}, {}",
        job.out_profile.display(),
        o.profile.name,
        o.report_path.display(),
        o.figure_path.display()
    );
    Ok(())
}
