//! A run folder read back: [`read_run`] gives a [`RunRecord`], what the report and the results
//! database are built from.
//!
//! Tolerant of a race that was killed (SIGKILL, a power cut, a crashed server):
//! - a log's last line that has no newline, or any line that does not parse, is dropped and
//!   listed in [`RunRecord::dropped`] (file, line, why) instead of failing the read: the logs
//!   are written whole-line by whole-line, so only the line being written when the process
//!   died can be torn;
//! - without `results.json` (or with one that does not parse, written when the process died)
//!   the results are rebuilt from `events.jsonl` and `telemetry.csv` (see `recover`), marked
//!   aborted unless the log says the race was over, and [`RunRecord::recovered`] is set.
//!
//! What it will not guess: `race.json`, `track.csv`, `events.jsonl` and `telemetry.csv` are
//! written before the first tick, so a folder without them is not a run folder (or one written
//! by a pitwall from before reports), and the error names the file.

use std::path::{Path, PathBuf};

use super::results::RaceResults;
use super::setup::RaceSetup;
use super::trace::CarTrace;
use super::TELEMETRY_HEADER;
use crate::model::{Input, State, VehicleParams, PX, PY};
use crate::sim::lidar::LidarSpec;
use crate::sim::{RaceEvent, RaceStatus};
use crate::track::Track;

/// A run folder, read.
#[derive(Debug, Clone)]
pub struct RunRecord {
    pub dir: PathBuf,
    pub setup: RaceSetup,
    /// Rebuilt from `track.csv`, at the default spacing.
    pub track: Track,
    /// `results.json`, or rebuilt from the logs when `recovered`.
    pub results: RaceResults,
    /// `results.json` was missing or unreadable: `results` come from the logs.
    pub recovered: bool,
    /// `events.jsonl`, in order.
    pub events: Vec<RaceEvent>,
    /// `telemetry.csv` per car, in starting order: one trace for every car of `setup`.
    pub cars: Vec<CarTrace>,
    /// Each car's lidar, in starting order, from `scenario.toml` (all none in a race without
    /// `[sensors.lidar]`): what [`super::scans`] recomputes the scans with.
    pub lidars: Vec<Option<LidarSpec>>,
    /// The true car, `[plant.vehicle]` of `scenario.toml` (the paper's parameters when it
    /// names none or cannot be read): what the report's limit lap is of.
    pub plant: VehicleParams,
    /// Lines and files left out, and why.
    pub dropped: Vec<Dropped>,
}

/// Something [`read_run`] left out.
#[derive(Debug, Clone, PartialEq)]
pub struct Dropped {
    /// The file's name in the run folder.
    pub file: &'static str,
    /// 1-based line, none for the whole file.
    pub line: Option<usize>,
    pub why: String,
}

impl std::fmt::Display for Dropped {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self.line {
            Some(n) => write!(f, "{} line {n}: {}", self.file, self.why),
            None => write!(f, "{}: {}", self.file, self.why),
        }
    }
}

/// Why a folder could not be read as a run folder. One line, naming the file.
#[derive(Debug, thiserror::Error)]
pub enum ReadError {
    #[error("{}: cannot read: {error}", path.display())]
    Io { path: PathBuf, error: std::io::Error },
    #[error(
        "{}: missing, so {} is not a run folder (or was written by a pitwall from before \
         race reports): {why}",
        path.display(), dir.display()
    )]
    Missing { path: PathBuf, dir: PathBuf, why: &'static str },
    #[error("{}: {why}", path.display())]
    Broken { path: PathBuf, why: String },
}

/// Reads the run folder `dir` (see the module for what it tolerates).
pub fn read_run(dir: &Path) -> Result<RunRecord, ReadError> {
    if !dir.is_dir() {
        let error = std::io::Error::new(std::io::ErrorKind::NotFound, "no such folder");
        return Err(ReadError::Io { path: dir.to_owned(), error });
    }
    let mut dropped = Vec::new();
    let setup: RaceSetup = {
        let (path, text) = required(dir, "race.json", "it is written when the race starts")?;
        serde_json::from_str(&text)
            .map_err(|e| ReadError::Broken { path, why: format!("not a race setup: {e}") })?
    };
    let (path, csv) = required(dir, "track.csv", "the track the race was run on")?;
    let track = Track::from_csv_str(&setup.track, &csv, Track::DEFAULT_SPACING)
        .map_err(|e| ReadError::Broken { path, why: e.to_string() })?;
    let (_, text) = required(dir, "events.jsonl", "the race's event log")?;
    let events = lines(&text, "events.jsonl", &mut dropped, |l| {
        serde_json::from_str::<RaceEvent>(l).map_err(|e| e.to_string())
    });
    let (path, text) = required(dir, "telemetry.csv", "the race's per-tick telemetry")?;
    let cars = telemetry(&path, &text, &setup, &track, &mut dropped)?;
    let lidars = lidars(dir, &setup, &mut dropped);
    let plant = plant_vehicle(dir);

    let path = dir.join("results.json");
    let written = match std::fs::read_to_string(&path) {
        Ok(text) => match serde_json::from_str::<RaceResults>(&text) {
            Ok(r) => Some(r),
            Err(e) => {
                let why = format!("does not parse ({e}); the results are rebuilt from the logs");
                dropped.push(Dropped { file: "results.json", line: None, why });
                None
            }
        },
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => None,
        Err(error) => return Err(ReadError::Io { path, error }),
    };
    let recovered = written.is_none();
    let results =
        written.unwrap_or_else(|| super::recover::rebuild(&setup, &track, &events, &cars));
    Ok(RunRecord {
        dir: dir.to_owned(),
        setup,
        track,
        results,
        recovered,
        events,
        cars,
        lidars,
        plant,
        dropped,
    })
}

/// `[plant.vehicle]` of `scenario.toml`, alone (as [`lidars`] reads its tables); the paper's
/// parameters without it. An unreadable file is already among the dropped ones.
fn plant_vehicle(dir: &Path) -> VehicleParams {
    #[derive(serde::Deserialize, Default)]
    struct Doc {
        #[serde(default)]
        plant: Plant,
    }
    #[derive(serde::Deserialize, Default)]
    struct Plant {
        #[serde(default)]
        vehicle: VehicleParams,
    }
    let text = std::fs::read_to_string(dir.join("scenario.toml")).unwrap_or_default();
    toml::from_str::<Doc>(&text).map(|d| d.plant.vehicle).unwrap_or_default()
}

/// The cars' lidars, from `scenario.toml` (the scenario as run): only `[sensors.lidar]` and
/// `cars[].lidar` are read, so that a scenario naming files that have moved since, or keys
/// of another version, still reads. Without a readable one, no car has a lidar (and the
/// report says why).
fn lidars(dir: &Path, setup: &RaceSetup, dropped: &mut Vec<Dropped>) -> Vec<Option<LidarSpec>> {
    #[derive(serde::Deserialize)]
    struct Doc {
        #[serde(default)]
        sensors: Sensors,
        #[serde(default)]
        cars: Vec<Car>,
    }
    #[derive(serde::Deserialize, Default)]
    struct Sensors {
        lidar: Option<LidarSpec>,
    }
    #[derive(serde::Deserialize)]
    struct Car {
        #[serde(default)]
        lidar: Option<bool>,
    }
    let none = vec![None; setup.cars.len()];
    let mut drop = |why: String| {
        dropped.push(Dropped { file: "scenario.toml", line: None, why });
        none.clone()
    };
    let text = match std::fs::read_to_string(dir.join("scenario.toml")) {
        Ok(text) => text,
        Err(e) => return drop(format!("cannot be read ({e}): no lidar scans are shown")),
    };
    let doc: Doc = match toml::from_str(&text) {
        Ok(doc) => doc,
        Err(e) => {
            let e = e.message().to_owned();
            return drop(format!("does not parse ({e}): no lidar scans are shown"));
        }
    };
    let Some(spec) = doc.sensors.lidar else { return none };
    if doc.cars.len() != setup.cars.len() {
        let (n, m) = (doc.cars.len(), setup.cars.len());
        return drop(format!("{n} cars, race.json {m}: no lidar scans are shown"));
    }
    // As the scenario decides it: every car carries the lidar unless it says `lidar = false`.
    doc.cars.iter().map(|c| (c.lidar != Some(false)).then_some(spec)).collect()
}

fn required(dir: &Path, name: &str, why: &'static str) -> Result<(PathBuf, String), ReadError> {
    let path = dir.join(name);
    match std::fs::read(&path) {
        Ok(bytes) => Ok((path, String::from_utf8_lossy(&bytes).into_owned())),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
            Err(ReadError::Missing { path, dir: dir.to_owned(), why })
        }
        Err(error) => Err(ReadError::Io { path, error }),
    }
}

/// The whole lines of `text` that `parse` accepts, 1-based line numbers kept for the others.
/// The last line without a newline is torn: dropped unread.
fn lines<'a, T>(
    text: &'a str,
    file: &'static str,
    dropped: &mut Vec<Dropped>,
    mut parse: impl FnMut(&'a str) -> Result<T, String>,
) -> Vec<T> {
    let mut out = Vec::new();
    let whole = text.rfind('\n').map_or("", |end| &text[..=end]);
    let torn = &text[whole.len()..];
    for (i, line) in whole.lines().enumerate() {
        if line.trim().is_empty() {
            continue;
        }
        match parse(line) {
            Ok(v) => out.push(v),
            Err(why) => dropped.push(Dropped { file, line: Some(i + 1), why }),
        }
    }
    if !torn.is_empty() {
        let line = Some(whole.lines().count() + 1);
        let why = format!("torn last line ({} bytes, no newline): the writer stopped", torn.len());
        dropped.push(Dropped { file, line, why });
    }
    out
}

/// `telemetry.csv` into one [`CarTrace`] per car of `setup`.
fn telemetry(
    path: &Path,
    text: &str,
    setup: &RaceSetup,
    track: &Track,
    dropped: &mut Vec<Dropped>,
) -> Result<Vec<CarTrace>, ReadError> {
    let header = text.lines().next().unwrap_or("");
    if header.trim_end() != TELEMETRY_HEADER {
        let why = format!("the header is {header:?}, expected {TELEMETRY_HEADER:?}");
        return Err(ReadError::Broken { path: path.to_owned(), why });
    }
    let body = text[header.len()..].strip_prefix('\n').unwrap_or("");
    let mut cars: Vec<CarTrace> = setup
        .cars
        .iter()
        .map(|c| CarTrace { car: c.info.car.clone(), ..CarTrace::default() })
        .collect();
    let mut hints = vec![None::<(usize, f64)>; cars.len()];
    let parsed = lines(body, "telemetry.csv", dropped, |line| {
        let row = Row::parse(line)?;
        let i = cars
            .iter()
            .position(|c| c.car == row.car)
            .ok_or_else(|| format!("car {:?} is not in race.json", row.car))?;
        Ok((i, row))
    });
    for (i, row) in parsed {
        let c = &mut cars[i];
        let p = track.project([row.x[PX], row.x[PY]], hints[i].map(|(k, _)| k));
        let progress = match hints[i] {
            Some((_, s)) => {
                c.progress_m.last().copied().unwrap_or(0.0) + track.progress_delta(s, p.s)
            }
            None => 0.0,
        };
        hints[i] = Some((p.index, p.s));
        c.tick.push(row.tick);
        c.t.push(row.t);
        c.x.push(row.x);
        c.u.push(row.u);
        c.solve_ms.push(row.solve_ms.unwrap_or(f64::NAN));
        c.car_status.push(row.car_status);
        c.progress_m.push(progress);
        if !row.status.is_empty() {
            *c.solver_status.entry(row.status.to_owned()).or_default() += 1;
        }
        c.missed += u32::from(row.missed);
        c.late += u32::from(row.late);
    }
    // Line numbers in `dropped` count from the body: the header is line 1 of the file.
    for d in dropped.iter_mut().filter(|d| d.file == "telemetry.csv") {
        d.line = d.line.map(|n| n + 1);
    }
    Ok(cars)
}

/// One line of `telemetry.csv` (see `log`).
struct Row<'a> {
    tick: u64,
    t: f64,
    car: &'a str,
    x: State,
    u: Input,
    solve_ms: Option<f64>,
    status: &'a str,
    missed: bool,
    late: bool,
    car_status: RaceStatus,
}

impl<'a> Row<'a> {
    fn parse(line: &'a str) -> Result<Row<'a>, String> {
        let f: Vec<&str> = line.split(',').collect();
        if f.len() != 16 {
            return Err(format!("{} fields, expected 16", f.len()));
        }
        let num = |i: usize| -> Result<f64, String> {
            f[i].parse::<f64>().map_err(|_| format!("field {} is not a number: {:?}", i + 1, f[i]))
        };
        let flag = |i: usize| match f[i] {
            "0" => Ok(false),
            "1" => Ok(true),
            other => Err(format!("field {} is not 0 or 1: {other:?}", i + 1)),
        };
        let mut x = [0.0; 6];
        for (k, v) in x.iter_mut().enumerate() {
            *v = num(3 + k)?;
        }
        let car_status = match f[15] {
            "running" => RaceStatus::Running,
            "finished" => RaceStatus::Finished,
            "retired" => RaceStatus::Retired,
            other => return Err(format!("unknown car status {other:?}")),
        };
        Ok(Row {
            tick: f[0].parse().map_err(|_| format!("tick is not a count: {:?}", f[0]))?,
            t: num(1)?,
            car: f[2],
            x,
            u: [num(9)?, num(10)?],
            solve_ms: if f[11].is_empty() { None } else { Some(num(11)?) },
            status: f[12],
            missed: flag(13)?,
            late: flag(14)?,
            car_status,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse_all(text: &str) -> (Vec<u32>, Vec<Dropped>) {
        let mut dropped = Vec::new();
        let v = lines(text, "events.jsonl", &mut dropped, |l| {
            l.parse::<u32>().map_err(|e| e.to_string())
        });
        (v, dropped)
    }

    #[test]
    fn whole_lines_are_read_and_a_torn_last_line_is_dropped() {
        let (v, d) = parse_all("1\n2\n3");
        assert_eq!(v, [1, 2]);
        assert_eq!(d.len(), 1);
        assert_eq!((d[0].file, d[0].line), ("events.jsonl", Some(3)));
        assert!(d[0].why.contains("torn"), "{}", d[0]);
    }

    #[test]
    fn a_last_line_that_ends_but_does_not_parse_is_dropped_too() {
        let (v, d) = parse_all("1\n2\n3x\n");
        assert_eq!(v, [1, 2]);
        assert_eq!(d.len(), 1);
        assert_eq!(d[0].line, Some(3));
    }

    #[test]
    fn a_clean_file_drops_nothing_and_an_empty_one_reads_as_nothing() {
        assert_eq!(parse_all("1\n2\n"), (vec![1, 2], vec![]));
        assert_eq!(parse_all(""), (vec![], vec![]));
        let (v, d) = parse_all("12");
        assert!(v.is_empty());
        assert_eq!(d[0].line, Some(1));
    }

    #[test]
    fn a_torn_event_line_is_dropped_and_the_rest_parse() {
        let whole = r#"{"t_s":1.5,"event":"retired","car":"a","reason":"stuck"}"#;
        let text = format!("{whole}\n{}", &whole[..20]);
        let mut dropped = Vec::new();
        let events = lines(&text, "events.jsonl", &mut dropped, |l| {
            serde_json::from_str::<RaceEvent>(l).map_err(|e| e.to_string())
        });
        assert_eq!(events.len(), 1);
        assert_eq!(dropped.len(), 1);
        // A whole line cut short by a crash that still ends in a newline is caught by parsing.
        let text = format!("{whole}\n{}\n", &whole[..20]);
        let mut dropped = Vec::new();
        let events = lines(&text, "events.jsonl", &mut dropped, |l| {
            serde_json::from_str::<RaceEvent>(l).map_err(|e| e.to_string())
        });
        assert_eq!((events.len(), dropped.len()), (1, 1));
        assert!(!dropped[0].why.contains("torn"), "{}", dropped[0]);
    }

    #[test]
    fn a_telemetry_row_reads_back_as_written() {
        let line = "12,0.396,paper,1,2,0.5,3,0.1,0.2,0.9,-0.1,1.2500,converged,0,1,running";
        let r = Row::parse(line).unwrap();
        assert_eq!((r.tick, r.t, r.car), (12, 0.396, "paper"));
        assert_eq!(r.x, [1.0, 2.0, 0.5, 3.0, 0.1, 0.2]);
        assert_eq!((r.u, r.solve_ms, r.status), ([0.9, -0.1], Some(1.25), "converged"));
        assert!(!r.missed && r.late && r.car_status == RaceStatus::Running);
        let none = Row::parse("0,0,a,0,0,0,0,0,0,0,0,,,0,0,retired").unwrap();
        assert_eq!((none.solve_ms, none.status), (None, ""));
        assert!(Row::parse("0,0,a,0,0,0,0,0,0,0,0,,,0,0").is_err());
        assert!(Row::parse("0,0,a,0,0,x,0,0,0,0,0,,,0,0,running").is_err());
    }
}
