//! What the page is sent: one JSON object per server-sent event, tagged by `"type"`.
//!
//! | type | when | what |
//! | --- | --- | --- |
//! | `info` | first, once per connection | race, laps, Ts, clock, cars (and whether each has a lidar), obstacles, the body size, and the track as the page draws it: centre line, both edges, start line, bounds |
//! | `tick` | at most [`super::hub::TICK_EVERY`] apart | tick, race time, each car's pose, speed, status and laps, the plans the agents publish (absent when they do not), and the lidar cars' newest scans (absent without; see [`LiveScan`]) |
//! | `standings` | as the server publishes them (about once a second) | the server's live leaderboard, as it sent it |
//! | `event` | as they happen | a race event (lap, incident, retirement, finish, overtake, race over), as the server sent it |
//! | `over` | once, at the end | why the race ended (`no_car_running`, `time_limit`, `aborted`, `server_gone`, ...) |
//!
//! Pure: built from [`crate::proto`] messages, no I/O. Coordinates are rounded to the
//! millimetre, which keeps a tick of four cars near 600 bytes and is finer than a pixel.

use std::collections::HashMap;

use serde::Serialize;
use serde_json::{json, Value};

use crate::proto::{CarId, CarStatus, ClockMode, Event, Plan, RaceInfo, Scan, Standings, Tick};
use crate::sim::laps::StartLine;
use crate::sim::Body;
use crate::track::{Obstacle, Track, TrackError};

/// A plan older than this many ticks is not drawn: its agent stopped publishing plans.
pub const PLAN_STALE_TICKS: u64 = 30;
/// Most beams of a scan sent to the page (every `k`-th beam, `k` the smallest that fits).
pub const SCAN_BEAMS: usize = 120;

/// A scan as the page draws it: at most [`SCAN_BEAMS`] beams, ranges in centimetres, and the
/// car's pose at the scan's tick (from that tick's message) so that it is drawn where it was
/// taken.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct LiveScan {
    pub tick: u64,
    /// `[x, y, phi]` of the car at `tick` (m, rad); none until that tick is here.
    pub pose: Option<[f64; 3]>,
    pub mount: f64,
    /// Bearing of the first beam kept from the heading, and between two kept (rad).
    pub a0: f64,
    pub da: f64,
    /// A range of this many centimetres or more met nothing.
    pub max: u32,
    pub r: Vec<u32>,
}

impl LiveScan {
    /// The car's pose at the scan's tick, from its state then.
    pub fn set_pose(&mut self, state: &[f64; 6]) {
        self.pose = Some([mm(state[0]), mm(state[1]), mm(state[2])]);
    }

    /// Every `k`-th beam of `scan`, to the centimetre.
    pub fn of(scan: &Scan) -> LiveScan {
        let stride = scan.ranges.len().div_ceil(SCAN_BEAMS).max(1);
        let cm = |r: f64| (r * 100.0).round() as u32;
        LiveScan {
            tick: scan.tick,
            pose: None,
            mount: mm(scan.mount_m),
            a0: scan.angle_min_rad,
            da: scan.angle_step_rad * stride as f64,
            max: cm(scan.range_m),
            r: scan.ranges.iter().step_by(stride).map(|&r| cm(f64::from(r))).collect(),
        }
    }
}

fn mm(v: f64) -> f64 {
    (v * 1000.0).round() / 1000.0
}

fn mm2(p: [f64; 2]) -> [f64; 2] {
    [mm(p[0]), mm(p[1])]
}

#[derive(Serialize)]
struct InfoMsg<'a> {
    #[serde(rename = "type")]
    kind: &'static str,
    race: &'a str,
    laps: u32,
    ts: f64,
    time_limit_s: f64,
    clock: ClockMode,
    cars: Vec<Value>,
    obstacles: &'a [Obstacle],
    /// The car body (m), drawn to scale.
    body: [f64; 2],
    track: TrackMsg<'a>,
}

#[derive(Serialize)]
struct TrackMsg<'a> {
    name: &'a str,
    centre: Vec<[f64; 2]>,
    left: Vec<[f64; 2]>,
    right: Vec<[f64; 2]>,
    /// The start/finish line's two ends.
    start: [[f64; 2]; 2],
    /// `[x_min, y_min, x_max, y_max]` of the edges and obstacles (m).
    bounds: [f64; 4],
}

/// The `info` message: the track is built from the CSV the server sent, exactly as an agent
/// builds it, so the page draws the edges the race world checks.
pub fn info(info: &RaceInfo) -> Result<String, TrackError> {
    let track = Track::from_csv_str(&info.track.name, &info.track.csv, Track::DEFAULT_SPACING)?;
    let edges = track.boundaries();
    let line = StartLine::of(&track);
    let normal = [-line.dir[1], line.dir[0]];
    let end = |w: f64| mm2([line.origin[0] + w * normal[0], line.origin[1] + w * normal[1]]);
    let mut bounds = [f64::INFINITY, f64::INFINITY, f64::NEG_INFINITY, f64::NEG_INFINITY];
    let mut grow = |x: f64, y: f64, r: f64| {
        bounds = [
            bounds[0].min(x - r),
            bounds[1].min(y - r),
            bounds[2].max(x + r),
            bounds[3].max(y + r),
        ];
    };
    for p in edges.left.iter().chain(&edges.right) {
        grow(p[0], p[1], 0.0);
    }
    for o in &info.obstacles {
        grow(o.x, o.y, o.radius);
    }
    let body = Body::default();
    let msg = InfoMsg {
        kind: "info",
        race: info.race.as_str(),
        laps: info.laps,
        ts: info.ts,
        time_limit_s: info.time_limit_s,
        clock: info.clock,
        cars: info
            .cars
            .iter()
            .map(|c| json!({ "id": c.id, "profile": c.profile, "lidar": c.lidar.is_some() }))
            .collect(),
        obstacles: &info.obstacles,
        body: [body.length, body.width],
        track: TrackMsg {
            name: &info.track.name,
            centre: (0..track.len()).map(|i| mm2(track.point(i))).collect(),
            left: edges.left.iter().copied().map(mm2).collect(),
            right: edges.right.iter().copied().map(mm2).collect(),
            start: [end(line.width_left), end(-line.width_right)],
            bounds: bounds.map(mm),
        },
    };
    Ok(to_string(&msg))
}

/// The `tick` message, with the plans that are about this tick's neighbourhood and the scans
/// given (a race without lidar gives none: no `scans` key).
pub fn tick(tick: &Tick, plans: &HashMap<CarId, Plan>, scans: &[(&CarId, &LiveScan)]) -> String {
    let cars: Vec<Value> = tick
        .cars
        .iter()
        .map(|c| {
            let [x, y, phi, vx, vy, _] = c.state;
            let status = match &c.status {
                CarStatus::Running => json!("running"),
                CarStatus::Finished => json!("finished"),
                CarStatus::Retired { reason } => json!(format!("retired ({reason})")),
            };
            json!({
                "id": c.id, "x": mm(x), "y": mm(y), "phi": mm(phi),
                "v": mm(vx.hypot(vy)), "status": status, "laps": c.laps,
            })
        })
        .collect();
    let plans: serde_json::Map<String, Value> = plans
        .iter()
        .filter(|(_, p)| {
            p.tick + PLAN_STALE_TICKS >= tick.tick && p.tick <= tick.tick + PLAN_STALE_TICKS
        })
        .map(|(car, p)| {
            let pts: Vec<[f64; 2]> = p.positions.iter().copied().map(mm2).collect();
            (car.to_string(), json!(pts))
        })
        .collect();
    let mut msg =
        json!({ "type": "tick", "tick": tick.tick, "t": mm(tick.t), "cars": cars, "plans": plans });
    if !scans.is_empty() {
        let scans: serde_json::Map<String, Value> =
            scans.iter().map(|(car, s)| (car.to_string(), json!(s))).collect();
        msg["scans"] = Value::Object(scans);
    }
    to_string(&msg)
}

/// The `standings` message: the server's leaderboard, passed on.
pub fn standings(s: &Standings) -> String {
    to_string(&json!({ "type": "standings", "t": s.t, "data": s.data }))
}

/// Why the race is over, if published standings say it is: their `over` (`null` while the
/// race runs).
pub fn standings_over(s: &Standings) -> Option<String> {
    match s.data.get("over")? {
        Value::String(why) => Some(why.clone()),
        Value::Null | Value::Bool(false) => None,
        _ => Some("over".to_owned()),
    }
}

/// The `event` message: the server's event, passed on.
pub fn event(e: &Event) -> String {
    to_string(&json!({ "type": "event", "kind": e.kind, "t": e.t, "data": e.data }))
}

/// The server's word that the race is over (its `race_over` event), and why.
pub fn race_over_reason(e: &Event) -> Option<String> {
    (e.kind == "race_over")
        .then(|| e.data.get("reason").and_then(Value::as_str).unwrap_or("over").to_owned())
}

/// The `over` message.
pub fn over(t: Option<f64>, reason: &str) -> String {
    to_string(&json!({ "type": "over", "t": t, "reason": reason }))
}

/// Serializes one of the values above; these hold only strings, finite numbers (a non-finite
/// one becomes `null`) and maps with string keys, which serde_json always writes.
fn to_string<T: Serialize>(v: &T) -> String {
    serde_json::to_string(v).unwrap_or_else(|_| "{}".to_owned())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::proto::{CarSlot, CarTick, TrackInfo, Version};

    fn race_info() -> RaceInfo {
        let csv = crate::scenario::embedded::read(std::path::Path::new("tracks/paper-track1.csv"))
            .unwrap();
        RaceInfo {
            v: Version,
            race: "r".parse().unwrap(),
            track: TrackInfo { name: "paper-track1".into(), csv },
            obstacles: vec![Obstacle { x: 1.0, y: 2.0, radius: 1.0 }],
            laps: 2,
            ts: 0.033,
            time_limit_s: 120.0,
            clock: ClockMode::Lockstep,
            cars: vec![CarSlot {
                id: "a".parse().unwrap(),
                profile: "nmpc-paper".into(),
                taken: true,
                lidar: None,
            }],
            plans: false,
        }
    }

    #[test]
    fn the_info_carries_the_track_as_drawn() {
        let v: Value = serde_json::from_str(&info(&race_info()).unwrap()).unwrap();
        assert_eq!(v["type"], "info");
        for side in ["centre", "left", "right"] {
            assert!(v["track"][side].as_array().unwrap().len() > 100, "{side}");
        }
        let b: Vec<f64> = serde_json::from_value(v["track"]["bounds"].clone()).unwrap();
        assert!(b[0] < b[2] && b[1] < b[3], "{b:?}");
        assert_eq!(v["cars"][0]["id"], "a");
        assert_eq!(v["obstacles"][0]["radius"], 1.0);
    }

    #[test]
    fn ticks_carry_poses_and_only_fresh_plans() {
        let state = [1.23456, -2.0, 0.5, 3.0, 4.0, 0.0];
        let t = Tick {
            v: Version,
            tick: 100,
            t: 3.3,
            sent_ns: 0,
            cars: vec![CarTick {
                id: "a".parse().unwrap(),
                state,
                status: CarStatus::Running,
                laps: 1,
            }],
        };
        let plan = |car: &str, tick| Plan {
            v: Version,
            car: car.parse().unwrap(),
            tick,
            positions: vec![[0.0, 0.0], [1.0, 1.0]],
        };
        let plans: HashMap<CarId, Plan> =
            [("a".parse().unwrap(), plan("a", 99)), ("b".parse().unwrap(), plan("b", 10))].into();
        let v: Value = serde_json::from_str(&tick(&t, &plans, &[])).unwrap();
        assert_eq!(v["cars"][0]["x"], 1.235);
        assert_eq!(v["cars"][0]["v"], 5.0);
        assert_eq!(v["cars"][0]["status"], "running");
        assert!(v["plans"]["a"].is_array());
        assert!(v["plans"].get("b").is_none(), "a stale plan is not drawn: {v}");
        assert!(v.get("scans").is_none(), "no scans, no key: {v}");
    }

    #[test]
    fn a_scan_is_thinned_to_whole_centimetres() {
        let scan = Scan {
            tick: 6,
            angle_min_rad: -2.35,
            angle_step_rad: 4.7 / 1079.0,
            range_m: 10.0,
            mount_m: 0.2,
            ranges: (0..1080).map(|i| if i % 9 == 0 { 1.23456 } else { 9.0 }).collect(),
        };
        let s = LiveScan::of(&scan);
        assert_eq!(s.r.len(), SCAN_BEAMS);
        assert!(s.r.iter().all(|&r| r == 123), "every 9th beam: {:?}", &s.r[..3]);
        assert_eq!((s.max, s.tick), (1000, 6));
        assert!((s.da - 9.0 * 4.7 / 1079.0).abs() < 1e-12);
        let few = Scan { ranges: vec![1.0; 50], ..scan };
        assert_eq!(LiveScan::of(&few).r.len(), 50, "a small scan is sent whole");
        let car: CarId = "a".parse().unwrap();
        let t = Tick { v: Version, tick: 6, t: 0.2, sent_ns: 0, cars: vec![] };
        let v: Value = serde_json::from_str(&tick(&t, &HashMap::new(), &[(&car, &s)])).unwrap();
        assert_eq!(v["scans"]["a"]["r"].as_array().map(Vec::len), Some(SCAN_BEAMS), "{v}");
    }

    #[test]
    fn the_end_is_read_from_events_and_standings() {
        let e = |kind: &str, data| Event { v: Version, kind: kind.into(), t: 1.0, data };
        assert_eq!(
            race_over_reason(&e("race_over", json!({"reason": "time_limit"}))).as_deref(),
            Some("time_limit")
        );
        assert_eq!(race_over_reason(&e("lap_completed", json!({}))), None);
        let s = |over| Standings {
            v: Version,
            t: 1.0,
            data: json!({ "over": over, "leaderboard": [] }),
        };
        assert_eq!(standings_over(&s(json!("time_limit"))).as_deref(), Some("time_limit"));
        assert_eq!(standings_over(&s(Value::Null)), None);
    }
}
