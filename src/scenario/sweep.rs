//! Sweeps of tunings: a base scenario, one of its cars, and a grid or a list of overrides of
//! that car's `[nmpc]` table. Every variant is the car raced alone on the scenario's track
//! (its obstacles, rules and plant), so that variants compare on their own laps, not on each
//! other's traffic.
//!
//! ```toml
//! name = "strict-n-q1"                          # the sweep's label (default: file name)
//! scenario = "paper-track1-obstacles.toml"      # relative to this file
//! car = "strict"                                # whose tuning varies
//! [grid]                                        # every combination, in key order
//! n = [30, 40, 50]
//! q1 = [[5.0, 5.0], [10.0, 10.0], [20.0, 20.0]]
//! # or instead of [grid]: one table per variant
//! # [[variant]]
//! # n = 30
//! ```
//!
//! Each variant's profile is the car's profile file with the overrides written into its
//! `[nmpc]` table and its name suffixed with them (`nmpc-strict n=30 q1=[5.0, 5.0]`), then
//! validated as any profile: a bad key or value is an error naming the sweep file and the key.

use std::path::{Path, PathBuf};

use toml_edit::{DocumentMut, Item, Table, Value};

use crate::scenario::{
    file_stem, load_scenario, parse_profile, CarEntry, ConfigError, ControllerConfig, Scenario,
};

/// A variant: its label (also its car id) and the car as it races.
#[derive(Debug, Clone)]
pub struct Variant {
    pub label: String,
    pub overrides: Vec<(String, String)>,
    pub car: CarEntry,
}

/// A sweep ready to run.
#[derive(Debug, Clone)]
pub struct Sweep {
    pub name: String,
    pub path: PathBuf,
    pub base: Scenario,
    pub variants: Vec<Variant>,
}

#[derive(Debug, thiserror::Error)]
pub enum SweepError {
    #[error("{path}: {error}")]
    Read { path: PathBuf, error: std::io::Error },
    #[error("{path}: {message}")]
    Invalid { path: PathBuf, message: String },
    #[error(transparent)]
    Config(#[from] ConfigError),
}

/// At most this many variants: a grid that multiplies out beyond it is surely a mistake.
pub const MAX_VARIANTS: usize = 1000;

/// Reads a sweep file, its scenario, and builds every variant.
pub fn load_sweep(path: &Path) -> Result<Sweep, SweepError> {
    let text = std::fs::read_to_string(path)
        .map_err(|error| SweepError::Read { path: path.to_owned(), error })?;
    let bad = |message: String| SweepError::Invalid { path: path.to_owned(), message };
    let doc: DocumentMut = text.parse().map_err(|e: toml_edit::TomlError| bad(e.to_string()))?;
    for (key, _) in doc.iter() {
        if !["name", "scenario", "car", "grid", "variant"].contains(&key) {
            return Err(bad(format!(
                "unknown key `{key}` (expected name, scenario, car, grid or variant)"
            )));
        }
    }
    let string = |key: &str| doc.get(key).and_then(Item::as_str).map(str::to_owned);
    let name = string("name").unwrap_or_else(|| file_stem(path));
    if name.is_empty() || !name.chars().all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_') {
        return Err(bad(format!("name {name:?}: use letters, digits, `-` and `_`")));
    }
    let scenario_rel =
        string("scenario").ok_or_else(|| bad("`scenario` (a scenario file) is required".into()))?;
    let base = load_scenario(&path.parent().unwrap_or(Path::new("")).join(scenario_rel))?;
    let car_id = string("car")
        .ok_or_else(|| bad("`car` (the car whose tuning varies) is required".into()))?;
    let car = base
        .cars
        .iter()
        .find(|c| c.id == car_id)
        .ok_or_else(|| bad(format!("car `{car_id}` is not in scenario {}", base.path.display())))?
        .clone();
    if !matches!(car.profile.controller, ControllerConfig::Nmpc(_)) {
        return Err(bad(format!("car `{car_id}` does not run an NMPC: nothing to tune")));
    }
    let sets = match (doc.get("grid").and_then(Item::as_table), doc.get("variant")) {
        (Some(grid), None) => grid_sets(grid).map_err(bad)?,
        (None, Some(list)) => list_sets(list).map_err(bad)?,
        _ => return Err(bad("give exactly one of [grid] and [[variant]]".into())),
    };
    if sets.is_empty() || sets.len() > MAX_VARIANTS {
        return Err(bad(format!(
            "{} variants: between 1 and {MAX_VARIANTS} are allowed",
            sets.len()
        )));
    }
    let profile_text = read_profile(&car)?;
    let variants = sets
        .into_iter()
        .enumerate()
        .map(|(i, set)| variant(path, &base, &car, &profile_text, i, set))
        .collect::<Result<_, _>>()?;
    Ok(Sweep { name, path: path.to_owned(), base, variants })
}

/// A scenario with the variant's car alone.
pub fn scenario_of(sweep: &Sweep, v: &Variant) -> Scenario {
    Scenario { cars: vec![v.car.clone()], ..sweep.base.clone() }
}

type Set = Vec<(String, Value)>;

fn grid_sets(grid: &Table) -> Result<Vec<Set>, String> {
    let mut sets: Vec<Set> = vec![Vec::new()];
    for (key, item) in grid.iter() {
        let values =
            item.as_array().ok_or_else(|| format!("grid.{key}: expected an array of values"))?;
        if values.is_empty() {
            return Err(format!("grid.{key}: the array is empty"));
        }
        let mut next = Vec::new();
        for set in &sets {
            for v in values.iter() {
                let mut s = set.clone();
                s.push((key.to_owned(), v.clone()));
                next.push(s);
            }
            if next.len() > MAX_VARIANTS {
                return Err(format!("the grid has more than {MAX_VARIANTS} variants"));
            }
        }
        sets = next;
    }
    Ok(sets)
}

fn list_sets(list: &Item) -> Result<Vec<Set>, String> {
    let tables =
        list.as_array_of_tables().ok_or("`variant` must be an array of tables: [[variant]]")?;
    Ok(tables
        .iter()
        .map(|t| {
            t.iter().filter_map(|(k, v)| Some((k.to_owned(), v.as_value()?.clone()))).collect()
        })
        .collect())
}

fn read_profile(car: &CarEntry) -> Result<String, SweepError> {
    std::fs::read_to_string(&car.profile_path)
        .or_else(|_| crate::scenario::embedded::read(&car.profile_path))
        .map_err(|error| SweepError::Read { path: car.profile_path.clone(), error })
}

fn variant(
    path: &Path,
    base: &Scenario,
    car: &CarEntry,
    text: &str,
    i: usize,
    set: Set,
) -> Result<Variant, SweepError> {
    let bad = |message: String| SweepError::Invalid { path: path.to_owned(), message };
    let mut doc: DocumentMut =
        text.parse().map_err(|e: toml_edit::TomlError| bad(e.to_string()))?;
    if !doc.contains_table("nmpc") {
        doc["nmpc"] = Item::Table(Table::new());
    }
    let shown: Vec<(String, String)> =
        set.iter().map(|(k, v)| (k.clone(), v.clone().decorated("", "").to_string())).collect();
    for (k, v) in &set {
        doc["nmpc"][k.as_str()] = Item::Value(v.clone());
    }
    let suffix: Vec<String> = shown.iter().map(|(k, v)| format!("{k}={v}")).collect();
    doc["name"] = toml_edit::value(format!("{} {}", car.profile.name, suffix.join(" ")));
    let where_ =
        format!("{} (variant {} of {})", car.profile_path.display(), i + 1, path.display());
    let profile = parse_profile(Path::new(&where_), &doc.to_string())?;
    if let ControllerConfig::Nmpc(t) = &profile.controller {
        t.validate(base.ts).map_err(|(f, m)| bad(format!("variant {}: nmpc.{f}: {m}", i + 1)))?;
    }
    let label = format!("v{:02}", i + 1);
    Ok(Variant {
        label: label.clone(),
        overrides: shown,
        car: CarEntry { id: label, profile, ..car.clone() },
    })
}
