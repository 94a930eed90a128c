//! `race.json` and `track.csv`: what a race is, written into its run folder at the start, so
//! that its report and its row in the results database can be built from the run folder alone
//! — also for a race that was killed before it wrote `results.json`.
//!
//! Decisions:
//! - `track.csv` is the track file's text as the scenario names it (the text the server sends
//!   the agents in `info`), so that the report rebuilds the very track that was raced. When
//!   that file cannot be read (a scenario parsed from memory, a file removed since), it is the
//!   track's resampled centre line in the same format, marked so in a comment: the same track
//!   to the millimetre, which is all a figure needs. The race never fails over it.
//! - Each car's input bounds are those its controller works within: an NMPC's box `u_min`,
//!   `u_max`; for pure pursuit and the excitation programme `d ∈ [0, 1]` and the rules'
//!   steering stop. The rules clamp δ to `±max_steer_rad` in every case (written too).
//! - `tuning` is the car's whole resolved profile (controller, tuning, vehicle model) as JSON:
//!   what the results database stores as the entry's tuning.
//! - `pid` and `started_unix_ms` say who wrote the logs and when: a reader tells a race still
//!   running (its process alive) from one that was killed.

use std::path::Path;

use serde::{Deserialize, Serialize};

use super::results::CarInfo;
use crate::scenario::{Clock, ControllerConfig, Scenario};
use crate::track::{Obstacle, Track};

/// The version of `race.json`'s layout.
pub const SETUP_FORMAT: u32 = 1;

/// `race.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RaceSetup {
    pub format: u32,
    pub race_id: String,
    /// The scenario's name and description.
    pub scenario: String,
    #[serde(default)]
    pub description: String,
    /// The track's name; its centre line is `track.csv`.
    pub track: String,
    /// Control period Ts (s).
    pub ts: f64,
    pub laps: u32,
    pub time_limit_s: f64,
    pub seed: u64,
    pub clock: Clock,
    /// The steering stop of the rules (rad): every command's δ is clamped to it.
    pub max_steer_rad: f64,
    pub obstacles: Vec<Obstacle>,
    /// In starting order.
    pub cars: Vec<EntrySetup>,
    /// Wall-clock start (ms since the Unix epoch).
    pub started_unix_ms: u64,
    /// The process that writes the logs (the server, or the in-process race).
    pub pid: u32,
}

/// One car of `race.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EntrySetup {
    #[serde(flatten)]
    pub info: CarInfo,
    /// The inputs `[d, δ]` its controller keeps within (see the module's decisions).
    pub u_min: [f64; 2],
    pub u_max: [f64; 2],
    /// The clearance an NMPC keeps beyond an obstacle's radius (Γ_j = R_j + margin, m).
    pub gamma_margin_m: Option<f64>,
    /// The resolved profile: name, description, controller with its tuning, vehicle model.
    pub tuning: serde_json::Value,
}

impl RaceSetup {
    /// The setup of `scenario` raced as `race_id`, started now by this process.
    pub fn of(scenario: &Scenario, race_id: &str) -> RaceSetup {
        let rules = scenario.race_rules();
        let steer = rules.max_steer_rad;
        let cars = scenario
            .cars
            .iter()
            .zip(CarInfo::of(scenario))
            .map(|(c, info)| {
                let (u_min, u_max, gamma) = match &c.profile.controller {
                    ControllerConfig::Nmpc(t) => (t.u_min, t.u_max, Some(t.gamma_margin)),
                    ControllerConfig::PurePursuit(_)
                    | ControllerConfig::FollowTheGap(_)
                    | ControllerConfig::Excitation(_) => ([0.0, -steer], [1.0, steer], None),
                };
                let profile = serde_json::to_value(&c.profile).unwrap_or(serde_json::Value::Null);
                EntrySetup { info, u_min, u_max, gamma_margin_m: gamma, tuning: profile }
            })
            .collect();
        let started_unix_ms = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0, |d| d.as_millis() as u64);
        RaceSetup {
            format: SETUP_FORMAT,
            race_id: race_id.to_owned(),
            scenario: scenario.name.clone(),
            description: scenario.description.clone(),
            track: scenario.track.name().to_owned(),
            ts: scenario.ts,
            laps: scenario.laps,
            time_limit_s: scenario.time_limit_s,
            seed: scenario.seed,
            clock: scenario.clock,
            max_steer_rad: steer,
            obstacles: scenario.obstacles.clone(),
            cars,
            started_unix_ms,
            pid: std::process::id(),
        }
    }
}

/// The text of `track.csv` (see the module's decisions).
pub fn track_csv(scenario: &Scenario) -> String {
    // The same lookup as the server's `info` (disk, then the embedded copy); `race` does not
    // depend on `server`, so it is repeated here.
    let path = &scenario.track_path;
    let text =
        std::fs::read_to_string(path).or_else(|_| crate::scenario::embedded::read(Path::new(path)));
    match text {
        Ok(t)
            if Track::from_csv_str(scenario.track.name(), &t, scenario.track.spacing())
                .is_ok_and(|r| r.len() == scenario.track.len()) =>
        {
            t
        }
        _ => resampled_csv(&scenario.track),
    }
}

/// The track's samples as an F1TENTH centre line.
fn resampled_csv(track: &Track) -> String {
    use std::fmt::Write as _;
    let mut out = String::from(
        "# x_m,y_m,w_tr_right_m,w_tr_left_m\n# the raced track's resampled centre line \
         (its file could not be read when the race started)\n",
    );
    for i in 0..track.len() {
        let p = track.point(i);
        let _ = writeln!(out, "{},{},{},{}", p[0], p[1], track.width_right(i), track.width_left(i));
    }
    out
}
