//! From [`RawScenario`] to [`Scenario`]: every check, in the order a user would fix them
//! (numbers in the file first, then the files it names).

use std::collections::HashMap;
use std::io;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use super::error::{ConfigError, Doc};
use super::locate::{field_name, keys, PathSeg};
use super::profile::{file_stem, parse_profile_for, validate_vehicle};
use super::raw::{RawCar, RawScenario};
use super::rules;
use super::{CarEntry, ControllerConfig, PlantConfig, Scenario};
use crate::model::ActuatorLags;
use crate::track::{Obstacle, Track};

type Read<'a> = &'a dyn Fn(&Path) -> io::Result<String>;

/// Longest steering dead time, in RK4 substeps (0.5 s at the usual 1 ms is 500).
const MAX_DELAY_SUBSTEPS: f64 = 50_000.0;

pub(super) fn scenario(path: &Path, text: &str, read: Read<'_>) -> Result<Scenario, ConfigError> {
    let doc = Doc { path, text };
    let raw: RawScenario = toml::from_str(text).map_err(|e| doc.de_error(&e))?;
    let name = match raw.name {
        Some(n) if n.trim().is_empty() => {
            return Err(doc.invalid(&keys!["name"], "must not be empty (or leave it out)"))
        }
        Some(n) => n,
        None => file_stem(path),
    };
    let ts = raw.ts;
    if !(ts.is_finite() && ts > 0.0) {
        let msg = format!(
            "the control period must be a finite number of seconds > 0 (got {ts}); \
             the paper's is 0.033"
        );
        return Err(doc.invalid(&keys!["ts"], msg));
    }
    if raw.laps == 0 {
        return Err(doc.invalid(&keys!["laps"], "must be at least 1 (got 0)"));
    }
    let limit = raw.time_limit_s;
    if !(limit.is_finite() && limit > 0.0) {
        let msg = format!("must be a finite number of seconds > 0 (got {limit})");
        return Err(doc.invalid(&keys!["time_limit_s"], msg));
    }
    let substep = raw.plant.substep_s;
    if !(substep.is_finite() && substep > 0.0 && substep <= ts) {
        let msg =
            format!("the RK4 substep must be in (0, ts = {ts}] s (got {substep}); 0.001 is usual");
        return Err(doc.invalid(&keys!["plant", "substep_s"], msg));
    }
    validate_vehicle(&doc, &raw.plant.vehicle, &keys!["plant", "vehicle"])?;
    let lags = ActuatorLags {
        steering_dead_time_s: raw.plant.steering_dead_time_s,
        steering_tau_s: raw.plant.steering_tau_s,
        motor_tau_s: raw.plant.motor_tau_s,
    };
    lags.validate().map_err(|(field, msg)| doc.invalid(&keys!["plant", field], msg))?;
    // The dead time is a delay line of substeps: bounded, so that a tiny substep cannot ask
    // for gigabytes of it.
    if lags.steering_dead_time_s > MAX_DELAY_SUBSTEPS * substep {
        let msg = format!(
            "spans more than {MAX_DELAY_SUBSTEPS} RK4 substeps of {substep} s: lengthen substep_s"
        );
        return Err(doc.invalid(&keys!["plant", "steering_dead_time_s"], msg));
    }
    raw.sensors.validate().map_err(|(fields, msg)| {
        let key: Vec<PathSeg> =
            std::iter::once("sensors").chain(fields).map(PathSeg::from).collect();
        doc.invalid(&key, msg)
    })?;
    for (i, o) in raw.obstacles.iter().enumerate() {
        check_obstacle(&doc, i, o)?;
    }
    check_car_ids(&doc, &raw.cars)?;
    let race_rules = rules::rules(&doc, &raw.rules)?;
    let credentials = raw
        .cars
        .iter()
        .enumerate()
        .map(|(i, car)| rules::credential(&doc, i, car.credential.as_deref()))
        .collect::<Result<Vec<_>, _>>()?;

    let base = path.parent().unwrap_or(Path::new(""));
    let (track_path, track) = load_track(&doc, base, &raw.track, read)?;
    let cars = raw
        .cars
        .iter()
        .enumerate()
        .zip(credentials)
        .map(|((i, car), credential)| load_car(&doc, base, i, car, ts, read, credential))
        .collect::<Result<Vec<_>, _>>()?;
    let cars = cars
        .into_iter()
        .enumerate()
        .map(|(i, car)| {
            let lidar = carried_lidar(&doc, i, &raw.cars[i], &raw.sensors)?;
            let blind = matches!(car.profile.controller, ControllerConfig::FollowTheGap(_));
            if blind && lidar.is_none() {
                let msg = format!(
                    "profile {:?} drives on a lidar scan, and this car has no lidar: add a \
                     [sensors.lidar] table (or remove `lidar = false`)",
                    car.profile.name
                );
                return Err(doc.invalid(&keys!["cars", i, "profile"], msg));
            }
            Ok(CarEntry { lidar, ..car })
        })
        .collect::<Result<_, _>>()?;
    let scenario = Scenario {
        name,
        description: raw.description,
        path: path.to_owned(),
        source: text.to_owned(),
        track_path,
        track,
        laps: raw.laps,
        ts,
        time_limit_s: limit,
        seed: raw.seed,
        obstacles: raw.obstacles,
        cars,
        plant: PlantConfig { substep_s: substep, vehicle: raw.plant.vehicle, lags },
        sensors: raw.sensors,
        clock: raw.clock,
        rules: race_rules,
    };
    // The checks above are meant to catch everything; the world's own check is the backstop,
    // so that a scenario that loads always builds a world.
    scenario.race_rules().validate().map_err(|(field, msg)| {
        let key: Vec<PathSeg> = match field {
            "ts" | "laps" | "time_limit_s" => keys![field].to_vec(),
            "contact.threshold_m" => keys!["rules", "contact_threshold_m"].to_vec(),
            "contact.restitution" => keys!["rules", "restitution"].to_vec(),
            "contact.friction" => keys!["rules", "friction"].to_vec(),
            other => keys!["rules", other].to_vec(),
        };
        doc.invalid(&key, msg)
    })?;
    Ok(scenario)
}

/// Obstacles may stand anywhere (beside the track is legitimate), but not at NaN.
fn check_obstacle(doc: &Doc<'_>, i: usize, o: &Obstacle) -> Result<(), ConfigError> {
    for (key, v) in [("x", o.x), ("y", o.y)] {
        if !v.is_finite() {
            return Err(doc.invalid(
                &keys!["obstacles", i, key],
                format!("must be a finite number of metres (got {v})"),
            ));
        }
    }
    if !(o.radius.is_finite() && o.radius > 0.0) {
        let msg = format!(
            "the physical radius R_j must be a finite number of metres > 0 (got {}); \
             the paper's is 1.0",
            o.radius
        );
        return Err(doc.invalid(&keys!["obstacles", i, "radius"], msg));
    }
    Ok(())
}

/// Car ids name the car in Zenoh key expressions (`car/<id>/cmd`) and in the results, so they
/// must be unique and made of characters that are safe in both.
fn check_car_ids(doc: &Doc<'_>, cars: &[RawCar]) -> Result<(), ConfigError> {
    if cars.is_empty() {
        let msg = "the scenario has no cars: add a [[cars]] table with `id` and `profile`";
        return Err(doc.invalid(&keys!["cars"], msg));
    }
    let mut seen: HashMap<&str, usize> = HashMap::new();
    for (i, car) in cars.iter().enumerate() {
        let valid = |c: char| c.is_ascii_alphanumeric() || c == '_' || c == '-';
        if car.id.is_empty() || !car.id.chars().all(valid) {
            let msg =
                format!("car id {:?} must be made of letters, digits, '_' and '-' only", car.id);
            return Err(doc.invalid(&keys!["cars", i, "id"], msg));
        }
        if let Some(&first) = seen.get(car.id.as_str()) {
            let at = doc.at(&keys!["cars", first, "id"]);
            let msg = format!(
                "duplicate car id {:?} (already used by cars[{first}] at line {}): \
                 ids must be unique",
                car.id, at.line
            );
            return Err(doc.invalid(&keys!["cars", i, "id"], msg));
        }
        seen.insert(&car.id, i);
    }
    Ok(())
}

/// Reads a file a scenario names, relative to the scenario's folder; a missing file is
/// reported at the key that names it, with both the path as written and as resolved.
fn read_named(
    doc: &Doc<'_>,
    key: &[PathSeg],
    base: &Path,
    written: &str,
    read: Read<'_>,
) -> Result<(PathBuf, String), ConfigError> {
    let resolved = base.join(written);
    let shown = resolved.display();
    match read(&resolved) {
        Ok(text) => Ok((resolved, text)),
        Err(e) if e.kind() == io::ErrorKind::NotFound => Err(doc.invalid(
            key,
            format!(
                "no such file {written:?} (resolved to {shown}; \
                 paths are relative to the scenario file)"
            ),
        )),
        Err(e) => {
            Err(doc.invalid(key, format!("cannot read {written:?} (resolved to {shown}): {e}")))
        }
    }
}

fn load_track(
    doc: &Doc<'_>,
    base: &Path,
    written: &str,
    read: Read<'_>,
) -> Result<(PathBuf, Arc<Track>), ConfigError> {
    let key = keys!["track"];
    let (resolved, text) = read_named(doc, &key, base, written, read)?;
    match Track::from_csv_str(&file_stem(&resolved), &text, Track::DEFAULT_SPACING) {
        Ok(track) => Ok((resolved, Arc::new(track))),
        Err(e) => {
            let msg = e.to_string();
            let place = match line_in(&msg) {
                Some((line, rest)) => format!("{}:{line}: {rest}", resolved.display()),
                None => format!("{}: {msg}", resolved.display()),
            };
            Err(doc.invalid(&key, format!("track {written:?} does not load: {place}")))
        }
    }
}

/// Track errors start with the CSV line they blame (`line 7, field x_m: ...`); split it off
/// to print `file.csv:7: field x_m: ...`, which terminals and editors turn into a link.
fn line_in(msg: &str) -> Option<(usize, &str)> {
    let rest = msg.strip_prefix("line ")?;
    let end = rest.find(|c: char| !c.is_ascii_digit())?;
    let line = rest[..end].parse().ok()?;
    let rest = rest[end..].trim_start_matches([',', ':']).trim_start();
    Some((line, rest))
}

fn load_car(
    doc: &Doc<'_>,
    base: &Path,
    i: usize,
    car: &RawCar,
    ts: f64,
    read: Read<'_>,
    credential: Option<rules::Credential>,
) -> Result<CarEntry, ConfigError> {
    let key = keys!["cars", i, "profile"];
    let (profile_path, text) = read_named(doc, &key, base, &car.profile, read)?;
    let profile = parse_profile_for(&profile_path, &text, Some(ts)).map_err(|error| {
        ConfigError::Profile {
            at: doc.at(&key),
            field: field_name(&key),
            written: car.profile.clone(),
            error: Box::new(error),
        }
    })?;
    Ok(CarEntry { id: car.id.clone(), profile_path, profile, credential, lidar: None })
}

/// The lidar car `i` carries: the scenario's `[sensors.lidar]` unless the car says
/// `lidar = false`. A car that asks for one (`lidar = true`) where the scenario has none is
/// refused, rather than raced blind.
fn carried_lidar(
    doc: &Doc<'_>,
    i: usize,
    car: &RawCar,
    sensors: &crate::sim::Sensors,
) -> Result<Option<crate::sim::lidar::LidarSpec>, ConfigError> {
    match (car.lidar, sensors.lidar) {
        (Some(true), None) => {
            let msg = "the car asks for a lidar but the scenario has none: add a \
                       [sensors.lidar] table (its keys default to a 1080-beam scanner)";
            Err(doc.invalid(&keys!["cars", i, "lidar"], msg))
        }
        (Some(false), _) => Ok(None),
        (_, spec) => Ok(spec),
    }
}
