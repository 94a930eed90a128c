//! The two logs a race appends to while it runs.
//!
//! `events.jsonl`: one [`RaceEvent`] per line, as JSON (`{"t_s": 12.3, "event": "lap_completed",
//! ...}`), each line written with a single `write` on an unbuffered file the moment the event
//! happens, so that a crashed or killed race still leaves every event it produced, each line
//! whole, for anyone tailing the file.
//!
//! `telemetry.csv`: one row per car per tick, in starting order, with the header
//!
//! ```text
//! tick,t,car,px,py,phi,vx,vy,omega,d,delta,solve_ms,status,missed,late,car_status
//! ```
//!
//! Row `k` is the car at tick `k`: its true state at `t = k·Ts` (before the step; what its
//! controller saw is this through the scenario's sensors, `Sensors::measure`), the input applied over `[t, t + Ts]` (the held one if none came), the
//! solve time the agent reported (ms, empty if none), its solver status (`converged`, ...;
//! empty if none), `missed` and `late` as `0`/`1`, and the car's race status at that moment
//! (`running`, `finished`, `retired`). A car that is no longer running keeps a row every tick,
//! frozen where it stopped, so that every tick has one row per car. Rows are buffered in
//! memory and written in whole lines every [`FLUSH_EVERY_TICKS`] ticks and at the end: 16
//! floats per car per tick is too much for a syscall each, and a reader still never sees a
//! half row.

use std::fmt::Write as _;
use std::fs::File;
use std::io::Write as _;
use std::path::{Path, PathBuf};

use super::RaceError;
use crate::model::{Input, State};
use crate::sim::{RaceEvent, RaceStatus};

/// Telemetry reaches the disk at least this often (ticks): about a second at 30 Hz.
pub const FLUSH_EVERY_TICKS: u64 = 30;

/// The CSV header of `telemetry.csv`.
pub const TELEMETRY_HEADER: &str =
    "tick,t,car,px,py,phi,vx,vy,omega,d,delta,solve_ms,status,missed,late,car_status";

/// Longest solver status written (an agent's string, which may be anything).
const MAX_STATUS_LEN: usize = 32;

/// A new file; refuses to overwrite one, since a race's logs are never mixed.
fn create(path: &Path) -> Result<File, RaceError> {
    File::options().write(true).create_new(true).open(path).map_err(RaceError::io(path, "create"))
}

pub(super) struct EventLog {
    path: PathBuf,
    file: File,
    line: String,
}

impl EventLog {
    pub fn create(path: PathBuf) -> Result<Self, RaceError> {
        Ok(Self { file: create(&path)?, path, line: String::new() })
    }

    pub fn write(&mut self, event: &RaceEvent) -> Result<(), RaceError> {
        self.line.clear();
        // A `RaceEvent` is plain data: serialising it cannot fail, and a NaN becomes `null`.
        self.line.push_str(&serde_json::to_string(event).unwrap_or_else(|_| "{}".into()));
        self.line.push('\n');
        self.file.write_all(self.line.as_bytes()).map_err(RaceError::io(&self.path, "write to"))
    }
}

/// One car's row, as [`TelemetryLog::row`] takes it.
pub(super) struct Row<'a> {
    pub tick: u64,
    pub t: f64,
    pub car: &'a str,
    pub x: &'a State,
    pub u: &'a Input,
    pub solve_ms: Option<f64>,
    pub status: Option<&'a str>,
    pub missed: bool,
    pub late: bool,
    pub car_status: RaceStatus,
}

pub(super) struct TelemetryLog {
    path: PathBuf,
    file: File,
    buf: String,
    ticks: u64,
}

impl TelemetryLog {
    pub fn create(path: PathBuf) -> Result<Self, RaceError> {
        let mut log = Self { file: create(&path)?, path, buf: String::new(), ticks: 0 };
        log.buf.push_str(TELEMETRY_HEADER);
        log.buf.push('\n');
        log.flush()?;
        Ok(log)
    }

    pub fn row(&mut self, r: &Row<'_>) {
        let b = &mut self.buf;
        // Ticks × Ts printed to the microsecond: 0.99, not 0.9900000000000001.
        let t = (r.t * 1e6).round() / 1e6;
        let _ = write!(b, "{},{t},{},", r.tick, r.car);
        for v in r.x.iter().chain(r.u) {
            let _ = write!(b, "{v},");
        }
        if let Some(ms) = r.solve_ms {
            let _ = write!(b, "{ms:.4}");
        }
        b.push(',');
        if let Some(s) = r.status {
            // The agent's text: keep it one harmless CSV field.
            let safe = s.chars().take(MAX_STATUS_LEN).map(|c| {
                if c.is_ascii_alphanumeric() || c == '_' || c == '-' || c == '.' {
                    c
                } else {
                    '_'
                }
            });
            b.extend(safe);
        }
        let status = match r.car_status {
            RaceStatus::Running => "running",
            RaceStatus::Finished => "finished",
            RaceStatus::Retired => "retired",
        };
        let _ = writeln!(b, ",{},{},{status}", u8::from(r.missed), u8::from(r.late));
    }

    /// Ends a tick's rows; writes them out every [`FLUSH_EVERY_TICKS`].
    pub fn end_tick(&mut self) -> Result<(), RaceError> {
        self.ticks += 1;
        if self.ticks % FLUSH_EVERY_TICKS == 0 {
            self.flush()?;
        }
        Ok(())
    }

    pub fn flush(&mut self) -> Result<(), RaceError> {
        if !self.buf.is_empty() {
            self.file
                .write_all(self.buf.as_bytes())
                .map_err(RaceError::io(&self.path, "write to"))?;
            self.buf.clear();
        }
        Ok(())
    }
}
