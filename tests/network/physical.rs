//! Physical contact over Zenoh: impulses between cars and against the walls are the server's,
//! computed on the world's state, so the networked race is the in-process race to the bit.

use pitwall::race::run_in_process;
use pitwall::scenario::load_scenario;

use crate::support::procs::{json, race_args, scenario, standing, Proc};
use crate::support::shared;

/// Two pure-pursuit cars and an `nmpc-paper` car blind to each other from the grid of track
/// 1, with physical contact and walls: they push each other in the first seconds and two of
/// them are stopped by a wall. `pitwall race` (an agent process per car) and the in-process
/// race give one digest, and the same impulses.
#[test]
fn a_networked_physical_race_is_the_in_process_race() {
    let _turn = shared();
    let tmp = tempfile::tempdir().unwrap();
    let keys = "laps = 1\ntime_limit_s = 60\n\
                [rules]\ncontact = \"physical\"\nrestitution = 0.3\nfriction = 0.5\nwalls = true\n";
    let cars =
        [("pp-a", "pure-pursuit.toml"), ("pp-b", "pure-pursuit.toml"), ("nmpc", "nmpc-paper.toml")];
    let path = scenario(tmp.path(), "physical", keys, &cars);
    let out = tmp.path().join("run");
    let args = race_args(&path, &out, &[]);
    Proc::spawn("pitwall race (physical)", &args).succeeds();
    let results = json(&out.join("results.json"));
    for (car, _) in cars {
        assert_eq!(standing(&results, car)["status"], "finished", "{car} laps after the pushes");
    }
    let pushed = |kind: &str| {
        results["incidents"]
            .as_array()
            .unwrap()
            .iter()
            .any(|i| i["kind"] == kind && i["impulse_ns"].as_f64().is_some_and(|j| j > 0.0))
    };
    assert!(pushed("car_car") && pushed("track_limits"), "cars and a wall pushed: {results}");

    let s = load_scenario(&path).unwrap();
    let r =
        run_in_process(&s, "physical-in-process", &tmp.path().join("in-process"), |_| {}).unwrap();
    assert_eq!(results["digest"], r.results.digest.as_str(), "networked equals in-process");
    let local = serde_json::to_value(&r.results.incidents).unwrap();
    assert_eq!(results["incidents"], local, "the same incidents, impulses and all");
}
