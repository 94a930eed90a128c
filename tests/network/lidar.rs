//! Lidar races over Zenoh: the scans a networked agent reads are the in-process race's, to the
//! bit, so a car that drives on its scan alone (follow-the-gap) gives the same race either way.

use pitwall::race::run_in_process;
use pitwall::scenario::load_scenario;

use crate::support::procs::{json, race_args, scenario, standing, Proc};
use crate::support::shared;

/// Two follow-the-gap cars and pure pursuit on track 1 with an obstacle, every car with a
/// noisy lidar scanning every second tick: `pitwall race` (an agent process per car) and the
/// in-process race give one digest, and both gap followers lap.
#[test]
fn a_networked_lidar_race_is_the_in_process_race() {
    let _turn = shared();
    let tmp = tempfile::tempdir().unwrap();
    let keys = "laps = 1\ntime_limit_s = 60\n\
                [[obstacles]]\nx = 31.0\ny = -4.0\nradius = 1.0\n\
                [sensors.lidar]\nsigma_m = 0.02\nevery = 2\n";
    let cars = [
        ("gap-a", "follow-the-gap.toml"),
        ("pp", "pure-pursuit.toml"),
        ("gap-b", "follow-the-gap.toml"),
    ];
    let path = scenario(tmp.path(), "lidar", keys, &cars);
    let out = tmp.path().join("run");
    let args = race_args(&path, &out, &[]);
    let mut race = Proc::spawn("pitwall race (lidar)", &args);
    race.succeeds();
    let log = race.log();
    assert!(!log.contains("scans dropped"), "every scan was read:\n{log}");
    let results = json(&out.join("results.json"));
    for car in ["gap-a", "gap-b"] {
        let s = standing(&results, car);
        assert_eq!(s["status"], "finished", "{car} laps on its scan: {s}");
        assert_eq!(s["missed_ticks"].as_u64(), Some(0), "{s}");
    }
    let s = load_scenario(&path).unwrap();
    assert!(s.cars.iter().all(|c| c.lidar.is_some_and(|l| l.every == 2 && l.sigma_m == 0.02)));
    let r = run_in_process(&s, "lidar-in-process", &tmp.path().join("in-process"), |_| {}).unwrap();
    assert_eq!(results["digest"], r.results.digest.as_str(), "networked equals in-process");
}
