//! The in-process race on several threads gives the serial race's results bit for bit: the
//! same digest at 1, 2 and 3 threads as on the calling thread alone, for the four-car race
//! (its digest as the README states it), a four-car race whose cars read each other's plans,
//! and a sixteen-car field on track 2 whose solve times differ from car to car.

use std::fmt::Write;
use std::path::Path;

use pitwall::race::{run_in_process, run_in_process_on, RaceResults};
use pitwall::scenario::{load_scenario, parse_scenario, Scenario};

fn root() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

fn race(scenario: &Scenario, threads: Option<usize>) -> RaceResults {
    let tmp = tempfile::tempdir().expect("a temporary folder");
    let dir = tmp.path().join("run");
    match threads {
        None => run_in_process(scenario, "threads", &dir, |_| {}),
        Some(n) => run_in_process_on(scenario, "threads", &dir, n, |_| {}),
    }
    .unwrap_or_else(|e| panic!("{e}"))
}

/// The leaderboard without the solve times (wall-clock measurements, not results).
fn order(r: &RaceResults) -> Vec<(String, u32, Vec<f64>, f64)> {
    let board = &r.results.leaderboard;
    board.iter().map(|s| (s.car.clone(), s.laps, s.lap_times_s.clone(), s.total_time_s)).collect()
}

/// The serial race's digest, then every thread count's against it, and the whole results.
fn same_on_any_threads(scenario: &Scenario, expected: Option<&str>) {
    let serial = race(scenario, None);
    if let Some(d) = expected {
        assert_eq!(serial.results.digest, d, "{}: the serial digest", scenario.name);
    }
    for n in [1, 2, 3] {
        let r = race(scenario, Some(n));
        assert_eq!(
            r.results.digest, serial.results.digest,
            "{}: {n} threads against the serial race",
            scenario.name
        );
        assert_eq!(r.results.ticks, serial.results.ticks, "{}: {n} threads", scenario.name);
        assert_eq!(order(&r), order(&serial), "{}: {n} threads", scenario.name);
    }
}

#[test]
fn the_four_car_race_has_its_digest_on_any_number_of_threads() {
    let s = load_scenario(&root().join("scenarios/four-cars.toml")).unwrap();
    same_on_any_threads(&s, Some("bebdc58cfe8542a0"));
}

#[test]
fn cars_that_read_plans_race_the_same_on_any_number_of_threads() {
    // Every car sees the others' plans of the tick before: none of the tick being stepped.
    let path = root().join("scenarios/aware-track1.toml");
    let text = std::fs::read_to_string(&path).unwrap();
    assert!(text.contains("\nlaps = 5\n"), "aware-track1.toml races five laps");
    let text = text.replace("\nlaps = 5\n", "\nlaps = 1\n");
    let s = parse_scenario(&path, &text, |p: &Path| std::fs::read_to_string(p)).unwrap();
    same_on_any_threads(&s, None);
}

#[test]
fn sixteen_cars_race_the_same_on_any_number_of_threads() {
    let mut text = "name = \"threads-16\"\ntrack = \"../tracks/paper-track2.csv\"\nlaps = 1\n\
                    time_limit_s = 40\nseed = 3\n[rules]\ncontact = \"ghost\"\n"
        .to_owned();
    for i in 0..16 {
        let _ =
            write!(text, "\n[[cars]]\nid = \"c{i:02}\"\nprofile = \"../agents/nmpc-paper.toml\"\n");
    }
    let path = root().join("scenarios/threads-16.toml");
    let s = parse_scenario(&path, &text, |p: &Path| std::fs::read_to_string(p)).unwrap();
    same_on_any_threads(&s, None);
}
