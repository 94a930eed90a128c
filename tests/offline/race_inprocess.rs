//! A four-car race in process (release mode: `cargo test --release`): the run folder it
//! writes, field by field, and its determinism. The race is `scenarios/four-cars.toml` cut to
//! one lap, so that the whole file stays a few seconds long.

use std::collections::BTreeSet;
use std::fs;
use std::path::{Path, PathBuf};

use pitwall::race::{run_in_process, RaceResults};
use pitwall::scenario::{parse_scenario, Scenario};
use pitwall::sim::RaceStatus;
use serde_json::Value;

const FOUR_CARS: &str = "scenarios/four-cars.toml";

/// The four-car scenario, one lap instead of three (the text as run says so too).
fn four_cars_one_lap() -> Scenario {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join(FOUR_CARS);
    let text = fs::read_to_string(&path).expect("the scenario is shipped");
    assert!(text.contains("\nlaps = 3\n"), "four-cars.toml races three laps");
    let text = text.replace("\nlaps = 3\n", "\nlaps = 1\n");
    parse_scenario(&path, &text, |p: &Path| fs::read_to_string(p)).unwrap_or_else(|e| panic!("{e}"))
}

fn race(scenario: &Scenario, dir: &Path) -> RaceResults {
    let mut reports = 0;
    let r = run_in_process(scenario, "four-cars-test", dir, |_| reports += 1)
        .unwrap_or_else(|e| panic!("{e}"));
    assert!(reports >= 2, "progress is reported along the way and at the end");
    r
}

fn run_dir() -> (tempfile::TempDir, PathBuf) {
    let tmp = tempfile::tempdir().expect("a temporary folder");
    let dir = tmp.path().join("run");
    (tmp, dir)
}

fn keys(v: &Value, keys: &[&str], what: &str) {
    for k in keys {
        assert!(v.get(k).is_some(), "{what} lacks `{k}`: {v}");
    }
}

#[test]
fn a_four_car_race_writes_a_complete_run_folder() {
    let scenario = four_cars_one_lap();
    let (_tmp, dir) = run_dir();
    let results = race(&scenario, &dir);
    let ids: Vec<&str> = scenario.cars.iter().map(|c| c.id.as_str()).collect();
    assert_eq!(ids, ["paper", "strict", "pure-pursuit", "strict-n30"]);

    // Every car finished, or was retired with a reason.
    assert!(!results.aborted && results.results.over.is_some());
    for s in &results.results.leaderboard {
        let ok = s.status == RaceStatus::Finished
            || (s.status == RaceStatus::Retired && s.reason.is_some());
        assert!(ok, "{}: {:?} {:?}", s.car, s.status, s.reason);
    }

    // results.json, field by field.
    let json: Value = serde_json::from_str(&fs::read_to_string(dir.join("results.json")).unwrap())
        .expect("results.json is JSON");
    keys(
        &json,
        &["race_id", "clock", "seed", "leaderboard", "incidents", "digest", "aborted"],
        "results",
    );
    assert_eq!(
        (json["race_id"].as_str(), json["clock"].as_str()),
        (Some("four-cars-test"), Some("lockstep"))
    );
    assert_eq!((json["seed"].as_u64(), json["aborted"].as_bool()), (Some(1), Some(false)));
    let board = json["leaderboard"].as_array().unwrap();
    assert_eq!(board.len(), 4);
    for (i, e) in board.iter().enumerate() {
        keys(
            e,
            &[
                "position",
                "car",
                "profile",
                "status",
                "laps",
                "total_time_s",
                "best_lap_s",
                "lap_times_s",
                "missed_ticks",
                "solve_ms",
            ],
            "a leaderboard entry",
        );
        assert_eq!(e["position"].as_u64(), Some(i as u64 + 1));
        keys(&e["solve_ms"], &["mean", "p50", "p99", "max"], "solve_ms");
        assert_eq!(e["missed_ticks"].as_u64(), Some(0), "in process, no tick is missed");
    }
    let incidents = json["incidents"].as_array().unwrap();
    // Pure pursuit is blind to the parked cars, and ghosts through them.
    assert!(!incidents.is_empty());
    for i in incidents {
        keys(
            i,
            &[
                "kind",
                "cars",
                "t_start_s",
                "t_end_s",
                "x",
                "y",
                "max_penetration_m",
                "relative_speed_mps",
            ],
            "an incident",
        );
        assert!(
            ["car_car", "car_obstacle", "track_limits"].contains(&i["kind"].as_str().unwrap()),
            "{i}"
        );
    }
    let back: RaceResults = serde_json::from_value(json).expect("results.json reads back");
    assert_eq!(back.results.digest, results.results.digest);

    // events.jsonl: every line one JSON event; the last one ends the race.
    let log = fs::read_to_string(dir.join("events.jsonl")).unwrap();
    let events: Vec<Value> = log
        .lines()
        .map(|l| serde_json::from_str(l).unwrap_or_else(|e| panic!("{e}: {l}")))
        .collect();
    assert!(events.iter().all(|e| e["t_s"].is_number() && e["event"].is_string()));
    assert_eq!(events.last().unwrap()["event"], "race_over");
    let laps = events.iter().filter(|e| e["event"] == "lap_completed").count();
    assert!(laps >= 3, "{laps} laps completed");

    // telemetry.csv: one row per car per tick, in starting order.
    let csv = fs::read_to_string(dir.join("telemetry.csv")).unwrap();
    let mut lines = csv.lines();
    assert_eq!(
        lines.next(),
        Some("tick,t,car,px,py,phi,vx,vy,omega,d,delta,solve_ms,status,missed,late,car_status")
    );
    let rows: Vec<Vec<&str>> = lines.map(|l| l.split(',').collect()).collect();
    let ticks = results.results.ticks as usize;
    assert_eq!(rows.len(), ticks * ids.len());
    for (k, tick) in rows.chunks(ids.len()).enumerate() {
        let cars: Vec<&str> = tick.iter().map(|r| r[2]).collect();
        assert_eq!(cars, ids, "tick {k}");
        assert!(tick.iter().all(|r| r.len() == 16 && r[0] == k.to_string()), "tick {k}: {tick:?}");
    }
    let statuses: BTreeSet<&str> = rows.iter().map(|r| r[15]).collect();
    assert!(statuses.contains("running") && statuses.contains("finished"), "{statuses:?}");

    // The Markdown reports and the scenario as run.
    for file in ["leaderboard.md", "collisions.md"] {
        let md = fs::read_to_string(dir.join(file)).unwrap();
        for id in &ids {
            assert!(md.contains(&format!("| {id} |")), "{file} does not mention {id}:\n{md}");
        }
    }
    assert_eq!(fs::read_to_string(dir.join("scenario.toml")).unwrap(), scenario.source);
}

#[test]
fn the_same_scenario_twice_gives_the_same_race() {
    let scenario = four_cars_one_lap();
    let ((_a, da), (_b, db)) = (run_dir(), run_dir());
    let (a, b) = (race(&scenario, &da), race(&scenario, &db));
    assert_eq!(a.results.digest, b.results.digest);
    assert_eq!(a.results.ticks, b.results.ticks);
    for (x, y) in a.results.leaderboard.iter().zip(&b.results.leaderboard) {
        assert_eq!((&x.car, &x.lap_times_s, x.status), (&y.car, &y.lap_times_s, y.status));
    }
    assert_eq!(a.results.incidents, b.results.incidents);
    let strip = |p: &Path| {
        // Column 12 is the measured solve time: wall clock, the one thing allowed to differ.
        let csv = fs::read_to_string(p.join("telemetry.csv")).unwrap();
        csv.lines()
            .map(|l| {
                l.split(',')
                    .enumerate()
                    .filter(|(i, _)| *i != 11)
                    .map(|(_, f)| f)
                    .collect::<Vec<_>>()
                    .join(",")
            })
            .collect::<Vec<_>>()
    };
    assert_eq!(strip(&da), strip(&db), "the telemetry is the same but for solve times");
    assert_eq!(
        fs::read_to_string(da.join("events.jsonl")).unwrap(),
        fs::read_to_string(db.join("events.jsonl")).unwrap()
    );
}
