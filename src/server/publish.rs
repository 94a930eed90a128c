//! The race as the wire shows it: the session's snapshot, the world's events and standings,
//! and the race info, turned into [`crate::proto`] messages. Pure.

use std::path::Path;

use crate::proto::{
    self, CarId, CarSlot, CarStatus, CarTick, ClockMode, RaceId, RaceInfo, Standings,
    StandingsData, Tick, TrackInfo, Version,
};
use crate::race::{CarScan, Snapshot};
use crate::scenario::{Clock, Scenario};
use crate::sim::lidar::LidarSpec;
use crate::sim::{self, RaceEvent};

use super::roster::Roster;

/// The track's CSV text, as the agents must rebuild it: the file the scenario names, or, for a
/// built-in scenario, the embedded copy of that file.
pub fn track_csv(scenario: &Scenario) -> std::io::Result<String> {
    match std::fs::read_to_string(&scenario.track_path) {
        Ok(text) => Ok(text),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
            crate::scenario::embedded::read(Path::new(&scenario.track_path))
        }
        Err(e) => Err(e),
    }
}

pub fn clock_mode(clock: Clock) -> ClockMode {
    match clock {
        Clock::Lockstep => ClockMode::Lockstep,
        Clock::Realtime => ClockMode::Realtime,
    }
}

/// The answer of `info`, with each car's `taken` flag as the roster has it now.
pub fn race_info(race: &RaceId, scenario: &Scenario, csv: &str, roster: &Roster) -> RaceInfo {
    RaceInfo {
        v: Version,
        race: race.clone(),
        track: TrackInfo { name: scenario.track.name().to_owned(), csv: csv.to_owned() },
        obstacles: scenario.obstacles.clone(),
        laps: scenario.laps,
        ts: scenario.ts,
        time_limit_s: scenario.time_limit_s,
        clock: clock_mode(scenario.clock),
        cars: scenario
            .cars
            .iter()
            .enumerate()
            .map(|(i, c)| CarSlot {
                id: roster.car(i).clone(),
                profile: c.profile.name.clone(),
                taken: roster.is_taken(i),
                lidar: c.lidar.map(|l| lidar_info(&l)),
            })
            .collect(),
        plans: scenario.cars.iter().any(|c| c.profile.controller.reads_plans()),
    }
}

/// A lidar as the race info describes it.
pub fn lidar_info(l: &LidarSpec) -> proto::LidarInfo {
    proto::LidarInfo {
        beams: l.beams as u32,
        fov_rad: l.fov_rad,
        range_m: l.range_m,
        sigma_m: l.sigma_m,
        mount_m: l.mount_m,
        every: l.every,
    }
}

/// The `car/<car>/scan` message of a scan taken with `lidar`.
pub fn scan(scan: &CarScan, lidar: &LidarSpec) -> proto::Scan {
    proto::Scan {
        tick: scan.tick,
        angle_min_rad: lidar.angle_min(),
        angle_step_rad: lidar.angle_step(),
        range_m: lidar.range_m,
        mount_m: lidar.mount_m,
        ranges: scan.ranges.clone(),
    }
}

/// The `tick` message of a snapshot; `ids` are the cars' wire ids, in starting order; sent at
/// `sent_ns` on the server's clock.
pub fn tick(snapshot: &Snapshot, ids: &[CarId], sent_ns: u64) -> Tick {
    let cars = snapshot
        .cars
        .iter()
        .zip(ids)
        .map(|(c, id)| CarTick {
            id: id.clone(),
            state: c.measured,
            status: match c.status {
                sim::RaceStatus::Running => CarStatus::Running,
                sim::RaceStatus::Finished => CarStatus::Finished,
                sim::RaceStatus::Retired => CarStatus::Retired {
                    reason: c.reason.map_or("retired", |r| r.name()).to_owned(),
                },
            },
            laps: c.laps,
        })
        .collect();
    Tick { v: Version, tick: snapshot.tick, t: snapshot.t_s, sent_ns, cars }
}

/// The server's clock: ns since the Unix epoch (0 for a clock set before it).
pub fn clock_ns() -> u64 {
    let since = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH);
    since.map_or(0, |d| d.as_nanos() as u64)
}

/// A world event on the wire: its `event` tag as the kind, its time, the other fields as data.
pub fn event(e: &RaceEvent) -> proto::Event {
    let mut data = serde_json::to_value(e).unwrap_or_default();
    let kind = match data.as_object_mut() {
        Some(map) => {
            map.remove("t_s");
            match map.remove("event") {
                Some(serde_json::Value::String(s)) => s,
                _ => "unknown".to_owned(),
            }
        }
        None => "unknown".to_owned(),
    };
    proto::Event { v: Version, kind, t: e.t_s, data }
}

/// The kind of the event the server sends when it stops a race before its end (the world's
/// own end is its `race_over` event): agents leave on either.
pub fn aborted(t: f64, why: &str) -> proto::Event {
    proto::Event {
        v: Version,
        kind: "race_over".to_owned(),
        t,
        data: serde_json::json!({ "reason": "aborted", "why": why }),
    }
}

/// The live standings: the world's leaderboard as it stands.
pub fn standings(world: &sim::World) -> Standings {
    let data = StandingsData {
        ticks: world.tick_index(),
        over: world.over_reason(),
        leaderboard: world.leaderboard(),
    };
    Standings { v: Version, t: world.time(), data: serde_json::to_value(data).unwrap_or_default() }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sim::{EventKind, RetireReason};

    /// Plans are asked of the agents exactly when some car of the scenario reads them.
    #[test]
    fn the_info_asks_for_plans_only_when_a_car_reads_them() {
        for (file, plans) in [("aware-track1", true), ("blind-track1", false), ("four-cars", false)]
        {
            let s = crate::scenario::load_scenario(std::path::Path::new(&format!(
                "scenarios/{file}.toml"
            )))
            .unwrap();
            let race: RaceId = "r".parse().unwrap();
            let roster = Roster::new(
                race.clone(),
                s.cars.iter().map(|c| (c.id.parse().unwrap(), None)).collect(),
            );
            assert_eq!(race_info(&race, &s, "", &roster).plans, plans, "{file}");
        }
    }

    #[test]
    fn world_events_keep_their_fields_under_their_kind() {
        let e = RaceEvent {
            t_s: 1.5,
            kind: EventKind::Retired { car: "a".into(), reason: RetireReason::AgentLost },
        };
        let w = event(&e);
        assert_eq!((w.kind.as_str(), w.t), ("retired", 1.5));
        assert_eq!(w.data, serde_json::json!({"car": "a", "reason": "agent_lost"}));
        let bytes = proto::encode(&w);
        assert_eq!(proto::decode::<proto::Event>(&bytes).unwrap(), w);
    }
}
