//! `pitwall sysid fit` end to end (edge: files): the dataset read and checked, the fit, the
//! validation, the agent profile written, the report and its figure written.
//!
//! The profile is the base profile (by default `nmpc-strict`) with its name, description and
//! `[vehicle]` table replaced: mass, geometry and inertia from the base (they are weighed and
//! measured, not identified), ζ from the fit, each with its standard error in a comment. It is
//! parsed back before it is written, so a profile `sysid fit` writes always loads.

use std::path::{Path, PathBuf};

use toml_edit::{value, DocumentMut, Item, Table};

use super::data::{self, DataError};
use super::fit::{fit, Bounds, BoundsError, Fit, FitError, FitOptions};
use super::report::{self, ReportInput};
use super::validate::{multi_step, HorizonError};
use super::{Dataset, NZ, ZETA_NAMES};
use crate::model::VehicleParams;
use crate::scenario::{file_stem, parse_profile, ConfigError, Profile};

/// The validation horizons (s): the 1 s and 2 s.
pub const HORIZONS_S: [f64; 2] = [1.0, 2.0];

/// Fewest one-step pairs a fit accepts: five per parameter.
pub const MIN_PAIRS: usize = 5 * NZ;

/// What to fit and where to write it.
#[derive(Debug, Clone)]
pub struct FitJob {
    pub data_path: PathBuf,
    pub bounds_path: Option<PathBuf>,
    /// The base profile: its path (for messages and the default name) and text.
    pub base: (PathBuf, String),
    /// The agent profile to write.
    pub out_profile: PathBuf,
    /// Where `report.md` and `fig2.svg` go.
    pub report_dir: PathBuf,
    /// The true parameters, when known (a simulated experiment): compared in the report.
    pub truth: Option<VehicleParams>,
    pub options: FitOptions,
}

/// What a fit produced.
#[derive(Debug, Clone)]
pub struct FitOutcome {
    pub data: Dataset,
    pub fit: Fit,
    /// Multi-step errors of the fitted model on the held-out segments.
    pub validation: Vec<HorizonError>,
    /// The same with the base profile's parameters (what the controller believed before).
    pub baseline: Vec<HorizonError>,
    pub profile: Profile,
    pub report_path: PathBuf,
    pub figure_path: PathBuf,
}

#[derive(Debug, thiserror::Error)]
pub enum PipelineError {
    #[error(transparent)]
    Data(#[from] DataError),
    #[error(transparent)]
    Bounds(#[from] BoundsError),
    #[error("{path}: {error}")]
    Fit { path: PathBuf, error: FitError },
    #[error(transparent)]
    Profile(#[from] ConfigError),
    #[error("{path}: {error}")]
    Io { path: PathBuf, error: std::io::Error },
    #[error("the base profile {path} does not parse as TOML: {error}")]
    BaseToml { path: PathBuf, error: toml_edit::TomlError },
}

fn io(path: &Path) -> impl FnOnce(std::io::Error) -> PipelineError + '_ {
    move |error| PipelineError::Io { path: path.to_owned(), error }
}

/// Runs a [`FitJob`].
pub fn run_fit(job: &FitJob) -> Result<FitOutcome, PipelineError> {
    let data = data::load_csv(&job.data_path)?;
    data::check_for_fit(&job.data_path, &data, MIN_PAIRS)?;
    let bounds = match &job.bounds_path {
        Some(p) => Bounds::from_toml(p, &std::fs::read_to_string(p).map_err(io(p))?)?,
        None => Bounds::default(),
    };
    let (base_path, base_text) = &job.base;
    let base = parse_profile(base_path, base_text)?;
    let options = FitOptions { base: base.vehicle, ..job.options.clone() };
    let fitted = fit(&data, &bounds, &options)
        .map_err(|error| PipelineError::Fit { path: job.data_path.clone(), error })?;
    let validation = multi_step(&data, &fitted.params, &HORIZONS_S, options.substep_s);
    let baseline = multi_step(&data, &base.vehicle, &HORIZONS_S, options.substep_s);

    let name = file_stem(&job.out_profile);
    let text = identified_profile(base_path, base_text, &name, &job.data_path, &fitted)?;
    let profile = parse_profile(&job.out_profile, &text)?;
    if let Some(dir) = job.out_profile.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).map_err(io(dir))?;
    }
    std::fs::write(&job.out_profile, &text).map_err(io(&job.out_profile))?;

    std::fs::create_dir_all(&job.report_dir).map_err(io(&job.report_dir))?;
    let figure_path = job.report_dir.join("fig2.svg");
    let svg = report::figure_svg(&data, &fitted.params, options.substep_s);
    std::fs::write(&figure_path, svg).map_err(io(&figure_path))?;
    let report_path = job.report_dir.join("report.md");
    let data_path = job.data_path.display().to_string();
    let baseline_label = format!("{} (before identification)", base.name);
    let md = report::markdown(&ReportInput {
        data_path: &data_path,
        data: &data,
        fit: &fitted,
        bounds: &bounds,
        truth: job.truth.as_ref(),
        validation: &validation,
        baseline_validation: Some((&baseline_label, &baseline)),
        figure_file: "fig2.svg",
    });
    std::fs::write(&report_path, md).map_err(io(&report_path))?;
    Ok(FitOutcome { data, fit: fitted, validation, baseline, profile, report_path, figure_path })
}

/// The base profile's text with `name`, `description` and `[vehicle]` set from the fit.
pub fn identified_profile(
    base_path: &Path,
    base_text: &str,
    name: &str,
    data_path: &Path,
    fit: &Fit,
) -> Result<String, PipelineError> {
    let mut doc: DocumentMut = base_text
        .parse()
        .map_err(|error| PipelineError::BaseToml { path: base_path.to_owned(), error })?;
    let base_name =
        doc.get("name").and_then(Item::as_str).map_or_else(|| file_stem(base_path), str::to_owned);
    doc["name"] = value(name);
    doc["description"] = value(format!(
        "{base_name} believing the tyre and drivetrain parameters identified from {} (pitwall sysid fit)",
        data_path.display()
    ));
    let p = &fit.params;
    let mut vehicle = Table::new();
    let mut prefix = String::from(
        "\n# The vehicle model the controller believes: mass, geometry and inertia of the base\n\
         # profile; zeta = [bf, br, cf, cr, df, dr, cm1..cm4] identified (± one standard error of\n\
         # the linearised fit). What the data determine:\n",
    );
    for line in fit.identifiability.summary() {
        prefix.push_str(&format!("# - {line}\n"));
    }
    vehicle.decor_mut().set_prefix(prefix);
    for (k, v) in [("m", p.m), ("lf", p.lf), ("lr", p.lr), ("iz", p.iz)] {
        vehicle[k] = value(v);
    }
    for (i, k) in ZETA_NAMES.iter().enumerate() {
        vehicle[*k] = value(fit.zeta[i]);
        if let Some(v) = vehicle.get_mut(k).and_then(Item::as_value_mut) {
            v.decor_mut().set_suffix(format!("  # ± {:.3e}", fit.std_err[i]));
        }
    }
    doc["vehicle"] = Item::Table(vehicle);
    Ok(doc.to_string())
}
