//! Race ids and run folders.
//!
//! A race id names the race on the wire (`pitwall/<race>/...`) and in its results, so it obeys
//! the key grammar: `[A-Za-z0-9_-]+`, at most 64 bytes. By default it is
//! `<scenario name>-<seed>`, the scenario's name with every other character turned into `-`;
//! the run folder is `runs/<race id>/`, relative to the working directory. When that folder
//! exists already (the same scenario run again), the default id takes the first free suffix
//! `-2`, `-3`, ...: a rerun never overwrites a record, and the id still says what ran.

use std::path::{Path, PathBuf};

use super::RaceError;
use crate::scenario::Scenario;

/// Where run folders go when `--out` is not given.
pub const RUNS_DIR: &str = "runs";

/// Longest race id (bytes), as the wire allows.
pub const MAX_RACE_ID_LEN: usize = 64;

/// Gives up looking for a free suffix after this many: by then something is wrong.
const MAX_SUFFIX: u32 = 10_000;

/// Refuses an id the wire would refuse.
pub fn check_race_id(id: &str) -> Result<(), RaceError> {
    let bad = |why: String| Err(RaceError::BadRaceId { id: id.chars().take(80).collect(), why });
    if id.is_empty() {
        return bad("is empty: use letters, digits, '_' and '-'".into());
    }
    if id.len() > MAX_RACE_ID_LEN {
        return bad(format!("is {} bytes long: at most {MAX_RACE_ID_LEN} are allowed", id.len()));
    }
    if let Some(c) = id.chars().find(|&c| !(c.is_ascii_alphanumeric() || c == '_' || c == '-')) {
        return bad(format!(
            "contains {c:?}: only letters, digits, '_' and '-' are allowed \
             (it becomes part of Zenoh key expressions and of the run folder's name)"
        ));
    }
    Ok(())
}

/// `<scenario name>-<seed>`, made a valid id (room is left for a suffix).
pub fn default_race_id(scenario: &Scenario) -> String {
    let seed = format!("-{}", scenario.seed);
    let keep = MAX_RACE_ID_LEN - seed.len() - 6;
    let mut name: String = scenario
        .name
        .chars()
        .map(|c| if c.is_ascii_alphanumeric() || c == '_' || c == '-' { c } else { '-' })
        .take(keep)
        .collect();
    if name.is_empty() {
        name.push_str("race");
    }
    name + &seed
}

/// The race id and run folder for a race: `race_id` (checked) or the default; `out` as given,
/// or `runs/<race id>`, with a free suffix for a default id whose folder exists.
pub fn run_folder(
    scenario: &Scenario,
    race_id: Option<&str>,
    out: Option<&Path>,
) -> Result<(String, PathBuf), RaceError> {
    run_folder_in(Path::new(RUNS_DIR), scenario, race_id, out)
}

/// [`run_folder`] with the folder of run folders given.
pub(super) fn run_folder_in(
    root: &Path,
    scenario: &Scenario,
    race_id: Option<&str>,
    out: Option<&Path>,
) -> Result<(String, PathBuf), RaceError> {
    let explicit = race_id.is_some();
    let id = race_id.map_or_else(|| default_race_id(scenario), str::to_owned);
    check_race_id(&id)?;
    if let Some(out) = out {
        return Ok((id, out.to_owned()));
    }
    if explicit || !root.join(&id).exists() {
        let dir = root.join(&id);
        return Ok((id, dir));
    }
    for n in 2..MAX_SUFFIX {
        let candidate = format!("{id}-{n}");
        if !root.join(&candidate).exists() {
            let dir = root.join(&candidate);
            return Ok((candidate, dir));
        }
    }
    Err(RaceError::RunDirInUse { path: root.join(id) })
}
