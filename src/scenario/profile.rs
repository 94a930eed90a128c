//! Agent profiles: which controller a car runs, its tuning, and the vehicle model it believes.

use std::path::Path;

use serde::Serialize;

use super::error::{ConfigError, Doc};
use super::locate::{keys, PathSeg};
use super::raw::{ControllerKind, RawProfile};
use crate::model::VehicleParams;
use crate::nmpc::tuning::{NmpcTuning, Preset};
use crate::pure_pursuit::PurePursuitTuning;
use crate::sysid::programme::Programme;

/// A validated agent profile.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Profile {
    pub name: String,
    pub description: String,
    pub controller: ControllerConfig,
    /// The prediction model's parameters, which may differ from the plant's on purpose.
    pub vehicle: VehicleParams,
}

/// The closed set of controller variants, each with its resolved tuning.
// A race holds a handful of these, built once: not worth a Box in every match.
#[allow(clippy::large_enum_variant)]
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum ControllerConfig {
    Nmpc(NmpcTuning),
    PurePursuit(PurePursuitTuning),
    Excitation(Programme),
}

impl ControllerConfig {
    /// `"nmpc"` or `"pure-pursuit"`, as written in a profile's `controller` key.
    pub fn variant_name(&self) -> &'static str {
        match self {
            ControllerConfig::Nmpc(_) => ControllerKind::Nmpc.name(),
            ControllerConfig::PurePursuit(_) => ControllerKind::PurePursuit.name(),
            ControllerConfig::Excitation(_) => ControllerKind::Excitation.name(),
        }
    }

    /// Whether this controller predicts the other cars from their plans: an NMPC that keeps
    /// clear of opponents (`max_opponents > 0`). A race whose cars all answer no has nobody
    /// to publish plans to.
    pub fn reads_plans(&self) -> bool {
        matches!(self, ControllerConfig::Nmpc(t) if t.max_opponents > 0)
    }

    /// The NMPC preset the tuning started from, so that every result can say which one ran.
    pub fn preset(&self) -> Option<Preset> {
        match self {
            ControllerConfig::Nmpc(t) => Some(t.preset),
            ControllerConfig::PurePursuit(_) | ControllerConfig::Excitation(_) => None,
        }
    }
}

/// Reads and validates a profile file.
///
/// Alone, a profile does not know the control period, so the one check that needs it (an
/// NMPC `time_budget_s` below `Ts`) is left to the caller: [`super::load_scenario`] runs it
/// with the scenario's `ts`; an agent should run `NmpcTuning::validate(ts)` with the server's.
pub fn load_profile(path: &Path) -> Result<Profile, ConfigError> {
    let text = std::fs::read_to_string(path)
        .map_err(|error| ConfigError::Read { path: path.to_owned(), error })?;
    parse_profile(path, &text)
}

/// Validates a profile text; `path` is only used in messages.
pub fn parse_profile(path: &Path, text: &str) -> Result<Profile, ConfigError> {
    parse_profile_for(path, text, None)
}

/// Validates a profile text, also against the control period `ts` when it is known.
pub(crate) fn parse_profile_for(
    path: &Path,
    text: &str,
    ts: Option<f64>,
) -> Result<Profile, ConfigError> {
    let doc = Doc { path, text };
    let raw: RawProfile = toml::from_str(text).map_err(|e| doc.de_error(&e))?;
    let name = match raw.name {
        Some(n) if n.trim().is_empty() => {
            return Err(doc.invalid(&keys!["name"], "must not be empty (or leave it out)"))
        }
        Some(n) => n,
        None => file_stem(path),
    };
    // A tuning table for the other controller is surely a mistake: its numbers would be
    // silently ignored.
    let kind = raw.controller;
    let tables = [
        (raw.nmpc.is_some(), ControllerKind::Nmpc),
        (raw.pure_pursuit.is_some(), ControllerKind::PurePursuit),
        (raw.excitation.is_some(), ControllerKind::Excitation),
    ];
    if let Some(&(_, o)) = tables.iter().find(|(present, k)| *present && *k != kind) {
        return Err(doc.invalid(
            &keys![o.table()],
            format!(
                "a [{}] table is only read with controller = \"{}\", and this profile says \
                 controller = \"{}\": remove the table or change the controller",
                o.table(),
                o.name(),
                kind.name()
            ),
        ));
    }
    let controller = match kind {
        ControllerKind::Nmpc => {
            let overrides = raw.nmpc.unwrap_or_default();
            overrides.check().map_err(|(field, msg)| doc.invalid(&keys!["nmpc", field], msg))?;
            let tuning = overrides.resolve();
            tuning
                .validate(ts.unwrap_or(f64::INFINITY))
                .map_err(|(field, msg)| doc.invalid(&keys!["nmpc", field], msg))?;
            ControllerConfig::Nmpc(tuning)
        }
        ControllerKind::PurePursuit => {
            let tuning = raw.pure_pursuit.unwrap_or_default();
            tuning
                .validate()
                .map_err(|(field, msg)| doc.invalid(&keys!["pure_pursuit", field], msg))?;
            ControllerConfig::PurePursuit(tuning)
        }
        ControllerKind::Excitation => {
            let Some(programme) = raw.excitation else {
                let msg = "controller = \"excitation\" needs its programme: an [excitation] \
                           table with [[excitation.segment]] entries";
                return Err(doc.invalid(&keys!["controller"], msg));
            };
            programme.validate().map_err(|(i, field, msg)| match i {
                Some(i) => doc.invalid(&keys!["excitation", "segment", i, field], msg),
                None => doc.invalid(&keys!["excitation", field], msg),
            })?;
            ControllerConfig::Excitation(programme)
        }
    };
    validate_vehicle(&doc, &raw.vehicle, &keys!["vehicle"])?;
    Ok(Profile { name, description: raw.description, controller, vehicle: raw.vehicle })
}

/// Runs [`VehicleParams::validate`] and points at the parameter it names
/// (its message reads `vehicle.<field> must be ...`).
pub(crate) fn validate_vehicle(
    doc: &Doc<'_>,
    params: &VehicleParams,
    table: &[PathSeg],
) -> Result<(), ConfigError> {
    let Err(msg) = params.validate() else {
        return Ok(());
    };
    let mut at = table.to_vec();
    let parsed =
        msg.split_once(' ').and_then(|(f, rest)| Some((f.strip_prefix("vehicle.")?, rest)));
    let message = match parsed {
        Some((field, rest)) => {
            at.push(PathSeg::from(field));
            rest.to_owned()
        }
        None => msg,
    };
    Err(doc.invalid(&at, message))
}

/// The default name of a scenario or profile: its file name without the extension.
pub fn file_stem(path: &Path) -> String {
    path.file_stem().map_or_else(String::new, |s| s.to_string_lossy().into_owned())
}
