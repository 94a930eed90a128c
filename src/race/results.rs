//! What a race leaves in `results.json`, and its two Markdown reports. Pure: values in,
//! strings out; [`super::Session::finish`] writes them.

use std::fmt::Write as _;

use serde::{Deserialize, Serialize};

use crate::scenario::{Clock, Scenario};
use crate::sim::{collisions_md, leaderboard_md, IncidentKind, Results};

/// Which controller a car ran, so that every result says which preset produced it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CarInfo {
    pub car: String,
    /// The agent profile's name.
    pub profile: String,
    /// `nmpc` or `pure-pursuit`.
    pub controller: String,
    /// The NMPC preset the profile starts from (`paper`, `strict`); none for pure pursuit.
    pub preset: Option<String>,
}

impl CarInfo {
    pub fn of(scenario: &Scenario) -> Vec<CarInfo> {
        let name = |p: crate::control::nmpc::tuning::Preset| p.name().to_owned();
        scenario
            .cars
            .iter()
            .map(|c| CarInfo {
                car: c.id.clone(),
                profile: c.profile.name.clone(),
                controller: c.profile.controller.variant_name().to_owned(),
                preset: c.profile.controller.preset().map(name),
            })
            .collect()
    }
}

/// `results.json`: the race's identity, then the world's [`Results`] flattened in (`track`,
/// `ts`, `laps`, `time_s`, `ticks`, `over`, `leaderboard`, `incidents`, `digest`).
///
/// `digest` covers every car's state at every tick and every event: in lockstep the same
/// scenario and seed give the same digest, whatever the machine's speed. Solve times are not
/// in it (they are wall-clock measurements).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RaceResults {
    pub race_id: String,
    /// The scenario's name.
    pub scenario: String,
    pub clock: Clock,
    pub seed: u64,
    /// The race was stopped before it was over (or finished while still on): the standings
    /// are those of that moment.
    pub aborted: bool,
    /// In starting order.
    pub cars: Vec<CarInfo>,
    #[serde(flatten)]
    pub results: Results,
}

/// `leaderboard.md`: what ran, then the leaderboard table.
pub fn leaderboard_page(r: &RaceResults) -> String {
    let mut out = format!("# Race {}\n\n", r.race_id);
    let _ = writeln!(
        out,
        "Scenario `{}`, clock {}, seed {}, Ts {} s, {} ticks; digest `{}`{}.\n",
        r.scenario,
        r.clock.name(),
        r.seed,
        r.results.ts,
        r.results.ticks,
        r.results.digest,
        if r.aborted { "; **aborted**" } else { "" },
    );
    out.push_str(&leaderboard_md(&r.results));
    out.push_str("\n| Car | Profile | Controller | Preset |\n|---|---|---|---|\n");
    for c in &r.cars {
        let preset = c.preset.as_deref().unwrap_or("—");
        let _ = writeln!(out, "| {} | {} | {} | {preset} |", c.car, c.profile, c.controller);
    }
    out
}

/// `collisions.md`: incidents per car (every car, clean ones too), then every incident.
pub fn collisions_page(r: &RaceResults) -> String {
    let mut out = format!("# Race {}: collisions and track limits\n\n", r.race_id);
    out.push_str(
        "| Car | Car–car | Car–obstacle | Track limits | Deepest (m) | Closest (m) |\n\
         |---|---:|---:|---:|---:|---:|\n",
    );
    for c in &r.cars {
        let mine = r.results.incidents.iter().filter(|i| i.cars.contains(&c.car));
        let (mut counts, mut deepest) = ([0usize; 3], None::<f64>);
        for i in mine {
            let k = match i.kind {
                IncidentKind::CarCar => 0,
                IncidentKind::CarObstacle => 1,
                IncidentKind::TrackLimits => 2,
            };
            counts[k] += 1;
            deepest = Some(deepest.map_or(i.max_penetration_m, |d| d.max(i.max_penetration_m)));
        }
        let standing = r.results.leaderboard.iter().find(|s| s.car == c.car);
        let closest = standing.and_then(|s| s.min_clearance_m);
        let m = |v: Option<f64>| v.map_or_else(|| "—".to_owned(), |v| format!("{v:.3}"));
        let _ = writeln!(
            out,
            "| {} | {} | {} | {} | {} | {} |",
            c.car,
            counts[0],
            counts[1],
            counts[2],
            m(deepest),
            m(closest)
        );
    }
    out.push('\n');
    out.push_str(&collisions_md(&r.results));
    out
}
