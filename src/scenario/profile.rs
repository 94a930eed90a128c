//! Agent profiles: which controller a car runs, its tuning, and the vehicle model it believes.

use std::path::Path;

use super::error::{ConfigError, Doc};
use super::locate::{keys, PathSeg};
use super::raw::{ControllerKind, RawProfile};
use crate::control::profile::{ControllerConfig, Profile};
use crate::model::VehicleParams;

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
    // A tuning table for another controller is surely a mistake: its numbers would be
    // silently ignored.
    let kind = raw.controller;
    let tables = [
        (raw.nmpc.is_some(), ControllerKind::Nmpc),
        (raw.pure_pursuit.is_some(), ControllerKind::PurePursuit),
        (raw.follow_the_gap.is_some(), ControllerKind::FollowTheGap),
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
        ControllerKind::FollowTheGap => {
            let tuning = raw.follow_the_gap.unwrap_or_default();
            tuning
                .validate()
                .map_err(|(field, msg)| doc.invalid(&keys!["follow_the_gap", field], msg))?;
            ControllerConfig::FollowTheGap(tuning)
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
    Ok(Profile {
        name,
        description: raw.description,
        controller,
        vehicle: raw.vehicle,
        compensate_link_delay: raw.compensate_link_delay,
    })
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
