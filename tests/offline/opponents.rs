//! Racing each other: four NMPC cars, five laps from the grid on each paper track, once aware
//! of each other (the other cars as moving obstacles in every solve) and once blind to them
//! (the paper's controllers). Aware: no car–car contact, every car finishes, and the order
//! still changes on track. Blind: the same grid drives into each other.

use std::path::Path;

use pitwall::race::{run_in_process, RaceResults};
use pitwall::scenario::load_scenario;
use pitwall::sim::{IncidentKind, RaceStatus};

fn race(name: &str) -> RaceResults {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let scenario = load_scenario(&root.join(format!("scenarios/{name}.toml")))
        .unwrap_or_else(|e| panic!("{e}"));
    let tmp = tempfile::tempdir().unwrap();
    run_in_process(&scenario, name, &tmp.path().join("run"), |_| {}).unwrap()
}

fn car_car(r: &RaceResults) -> usize {
    r.results.incidents.iter().filter(|i| i.kind == IncidentKind::CarCar).count()
}

#[test]
fn aware_cars_race_without_touching_and_blind_ones_touch() {
    let (mut blind_contacts, mut overtakes) = (0, 0);
    for track in 1..=3 {
        let aware = race(&format!("aware-track{track}"));
        assert_eq!(
            car_car(&aware),
            0,
            "track {track}: aware cars touched: {:?}",
            aware.results.incidents
        );
        for s in &aware.results.leaderboard {
            assert_eq!(s.status, RaceStatus::Finished, "track {track}: {} did not finish", s.car);
            assert_eq!(s.laps, 5);
        }
        overtakes += aware.results.leaderboard.iter().map(|s| s.overtakes).sum::<u32>();
        let blind = race(&format!("blind-track{track}"));
        blind_contacts += car_car(&blind);
    }
    assert!(
        overtakes >= 3,
        "at least one overtake per aware race on average (got {overtakes} in 3)"
    );
    assert!(
        blind_contacts >= 3,
        "the blind races should show what awareness avoids (got {blind_contacts})"
    );
}
