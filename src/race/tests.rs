//! The session's rules on a small circle, one tick at a time: held inputs, misses, retirements,
//! the run folder's files. The full race, in process, is `tests/offline/race_inprocess.rs`.

use std::collections::HashMap;
use std::io;
use std::path::{Path, PathBuf};

use super::run_dir::{check_race_id, run_folder_in};
use super::*;
use crate::scenario::{parse_scenario, Scenario};
use crate::sim::{EventKind, RaceStatus, RetireReason};

/// A closed circle of radius 5 m, 2 m each side, in the F1TENTH format.
fn circle() -> String {
    let mut csv = String::from("# x_m,y_m,w_tr_right_m,w_tr_left_m\n");
    for k in 0..100 {
        let t = std::f64::consts::TAU * f64::from(k) / 100.0;
        csv += &format!("{},{},2.0,2.0\n", 5.0 * t.sin(), 5.0 - 5.0 * t.cos());
    }
    csv
}

fn scenario(extra: &str, cars: &[&str]) -> Scenario {
    let mut text = format!("name = \"ring race\"\nseed = 7\ntrack = \"c.csv\"\n{extra}\n");
    for id in cars {
        text += &format!("[[cars]]\nid = \"{id}\"\nprofile = \"pp.toml\"\n");
    }
    parse(&text)
}

/// A scenario text on the circle, with pure-pursuit cars (`pp.toml`).
fn parse(text: &str) -> Scenario {
    let files: HashMap<PathBuf, String> =
        [("c.csv", circle()), ("pp.toml", "controller = \"pure-pursuit\"\n".to_owned())]
            .into_iter()
            .map(|(p, t)| (PathBuf::from(p), t))
            .collect();
    let read = |p: &Path| files.get(p).cloned().ok_or_else(|| io::ErrorKind::NotFound.into());
    parse_scenario(Path::new("ring.toml"), text, read).unwrap_or_else(|e| panic!("{e}"))
}

fn drive(u: [f64; 2]) -> CarCommand {
    CarCommand {
        input: Some(u),
        solve_ms: Some(0.5),
        status: Some("converged".into()),
        ..Default::default()
    }
}

fn missed() -> CarCommand {
    CarCommand { missed: true, ..Default::default() }
}

#[test]
fn a_missing_input_is_held_and_too_many_misses_retire_the_car() {
    let s = scenario("[rules]\nmax_missed_ticks = 2", &["a", "b"]);
    let dir = tempfile::tempdir().unwrap();
    let run = dir.path().join("run");
    let mut session = Session::new(&s, "ring-7", &run).unwrap();
    session.step(&[drive([0.6, 0.1]), drive([0.6, 0.0])]).unwrap();
    for k in 0..3 {
        let events = session.step(&[missed(), drive([0.6, 0.0])]).unwrap();
        let a = &session.observations().cars[0];
        assert_eq!(a.input, [0.6, 0.1], "tick {k}: the last input is held");
        let retired = events.iter().any(|e| {
            e.kind == EventKind::Retired { car: "a".into(), reason: RetireReason::MissedTicks }
        });
        // More than two in a row: the third miss retires the car.
        assert_eq!(retired, k == 2, "tick {k}: {events:?}");
    }
    let a = &session.observations().cars[0];
    assert_eq!((a.status, a.reason), (RaceStatus::Retired, Some(RetireReason::MissedTicks)));
    assert_eq!(session.observations().tick, 4);
    let results = session.finish(true).unwrap();
    assert!(results.aborted);
    assert_eq!(results.results.ticks, 4);

    let csv = std::fs::read_to_string(run.join("telemetry.csv")).unwrap();
    let rows: Vec<&str> = csv.lines().skip(1).collect();
    assert_eq!(rows.len(), 8, "one row per car per tick:\n{csv}");
    assert!(rows[0].starts_with("0,0,a,"), "{}", rows[0]);
    assert!(rows[0].ends_with(",0.6,0.1,0.5000,converged,0,0,running"), "{}", rows[0]);
    assert!(rows[2].ends_with(",0.6,0.1,,,1,0,running"), "{}", rows[2]);
    assert!(rows[6].ends_with(",1,0,retired"), "{}", rows[6]);
    let log = std::fs::read_to_string(run.join("events.jsonl")).unwrap();
    assert!(log.lines().any(|l| l.contains("\"event\":\"retired\"")), "{log}");
}

#[test]
fn a_hostile_status_stays_one_csv_field() {
    let s = scenario("", &["a"]);
    let dir = tempfile::tempdir().unwrap();
    let mut session = Session::new(&s, "ring-7", dir.path()).unwrap();
    let cmd = CarCommand { status: Some("ok,\nfake,row".into()), ..drive([0.5, 0.0]) };
    session.step(&[cmd]).unwrap();
    session.finish(true).unwrap();
    let csv = std::fs::read_to_string(dir.path().join("telemetry.csv")).unwrap();
    assert_eq!(csv.lines().count(), 2, "{csv}");
    assert!(csv.contains(",ok__fake_row,"), "{csv}");
}

#[test]
fn commands_go_one_per_car_and_cars_by_id() {
    let s = scenario("", &["a", "b"]);
    let dir = tempfile::tempdir().unwrap();
    let mut session = Session::new(&s, "ring-7", dir.path()).unwrap();
    let e = session.step(&[drive([0.5, 0.0])]).unwrap_err();
    assert!(matches!(e, RaceError::CommandCount { got: 1, cars: 2 }), "{e}");
    assert!(matches!(session.retire("zz", RetireReason::Withdrawn), Err(RaceError::UnknownCar(_))));
    session.retire("a", RetireReason::AgentLost).unwrap();
    assert!(!session.is_over());
    let events = session.retire("b", RetireReason::Withdrawn).unwrap();
    assert!(session.is_over(), "{events:?}");
    assert!(events.iter().any(|e| matches!(e.kind, EventKind::RaceOver { .. })));
    // Over: stepping does nothing, and the results are not aborted.
    assert!(session.step(&[drive([0.5, 0.0]), drive([0.5, 0.0])]).unwrap().is_empty());
    let r = session.finish(false).unwrap();
    assert!(!r.aborted);
    assert!(r.results.leaderboard.iter().all(|s| s.status == RaceStatus::Retired));
}

#[test]
fn a_run_folder_in_use_is_refused() {
    let s = scenario("", &["a"]);
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("results.json"), "{}").unwrap();
    let e = Session::new(&s, "ring-7", dir.path()).err().expect("refused");
    assert!(matches!(e, RaceError::RunDirInUse { .. }), "{e}");
    assert!(matches!(
        Session::new(&s, "a/b", &dir.path().join("x")),
        Err(RaceError::BadRaceId { .. })
    ));
}

#[test]
fn race_ids_default_to_name_and_seed_with_a_suffix_when_taken() {
    let s = scenario("", &["a"]);
    assert_eq!(default_race_id(&s), "ring-race-7");
    let root = tempfile::tempdir().unwrap();
    let (id, dir) = run_folder_in(root.path(), &s, None, None).unwrap();
    assert_eq!((id.as_str(), dir), ("ring-race-7", root.path().join("ring-race-7")));
    std::fs::create_dir(root.path().join("ring-race-7")).unwrap();
    std::fs::create_dir(root.path().join("ring-race-7-2")).unwrap();
    let (id, _) = run_folder_in(root.path(), &s, None, None).unwrap();
    assert_eq!(id, "ring-race-7-3");
    // An id given is kept as it is; the session refuses its folder if it is in use.
    let (id, _) = run_folder_in(root.path(), &s, Some("ring-race-7"), None).unwrap();
    assert_eq!(id, "ring-race-7");
    let out = Path::new("elsewhere");
    assert_eq!(run_folder_in(root.path(), &s, None, Some(out)).unwrap().1, out);
    for bad in ["", "a b", "a/b", "*", &"x".repeat(65)] {
        assert!(check_race_id(bad).is_err(), "{bad:?}");
    }
}

#[test]
fn in_process_races_refuse_the_realtime_clock() {
    let s = scenario("clock = \"realtime\"", &["a"]);
    let dir = tempfile::tempdir().unwrap();
    let e = run_in_process(&s, "ring-7", dir.path(), |_| {}).expect_err("refused");
    assert!(matches!(e, RaceError::RealtimeInProcess), "{e}");
}

#[test]
fn a_short_in_process_race_finishes_and_reports() {
    let s = scenario("laps = 1\n[rules]\ngrace_s = 30", &["a", "b"]);
    let dir = tempfile::tempdir().unwrap();
    let mut reports = Vec::new();
    let r = run_in_process(&s, "ring-7", dir.path(), |p| reports.push(p.clone())).unwrap();
    assert!(!r.aborted);
    assert_eq!(
        (r.race_id.as_str(), r.seed, r.clock),
        ("ring-7", 7, crate::scenario::Clock::Lockstep)
    );
    let last = reports.last().expect("a final report");
    assert!(last.over && last.finished + last.retired == 2, "{last:?}");
    assert!(reports.windows(2).all(|w| w[0].t_s < w[1].t_s));
    for file in [
        "scenario.toml",
        "events.jsonl",
        "telemetry.csv",
        "results.json",
        "leaderboard.md",
        "collisions.md",
    ] {
        assert!(dir.path().join(file).is_file(), "{file}");
    }
}

#[test]
fn the_run_folder_never_holds_a_credential() {
    let s = parse(
        "track = \"c.csv\"\n[[cars]]\nid = \"a\"\nprofile = \"pp.toml\"\n\
         credential = \"hunter2\"\n",
    );
    let dir = tempfile::tempdir().unwrap();
    let mut session = Session::new(&s, "ring-7", dir.path()).unwrap();
    session.step(&[drive([0.5, 0.0])]).unwrap();
    session.finish(true).unwrap();
    for entry in std::fs::read_dir(dir.path()).unwrap() {
        let path = entry.unwrap().path();
        let text = std::fs::read_to_string(&path).unwrap();
        assert!(!text.contains("hunter2"), "{} leaks the credential", path.display());
    }
    let kept = std::fs::read_to_string(dir.path().join("scenario.toml")).unwrap();
    assert!(kept.contains("credential = \"<redacted>\""), "{kept}");
}
