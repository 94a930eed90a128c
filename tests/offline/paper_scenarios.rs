//! The paper's six scenarios, closed loop (release mode: `cargo test --release`).
//!
//! `nmpc-strict` must finish both laps of every scenario with no body corner ever outside the
//! track and no obstacle contact; `nmpc-paper` and pure pursuit are run too and must finish
//! with finite numbers, whatever their violations (those are reported, not judged, here).
//! The closed loop is deterministic: the same scenario twice gives the same digest.

use std::path::Path;

use pitwall::race::drive::{run_scenario, CarSummary};
use pitwall::scenario::embedded;
use pitwall::scenario::{load_scenario, parse_scenario, Scenario};

fn scenario(path: &str) -> Scenario {
    load_scenario(&Path::new(env!("CARGO_MANIFEST_DIR")).join(path)).expect("paper scenario loads")
}

fn car<'a>(cars: &'a [CarSummary], id: &str) -> &'a CarSummary {
    cars.iter().find(|c| c.id == id).expect("car in scenario")
}

#[test]
fn strict_nmpc_drives_all_six_paper_scenarios_cleanly() {
    for path in embedded::PAPER_SCENARIOS {
        let s = scenario(path);
        let report = run_scenario(&s, &[], None);
        let strict = car(&report.cars, "strict");
        let r = &strict.run;
        assert_eq!(r.laps_completed, 2, "{path}: {r:?}");
        assert_eq!(r.track_limit_violations, 0, "{path}: max excess {} m", r.max_track_excess_m);
        assert_eq!(r.obstacle_contacts, 0, "{path}");
        if !s.obstacles.is_empty() {
            let clearance = r.min_obstacle_clearance_m.expect("clearance with obstacles");
            assert!(clearance > 0.0, "{path}: clearance {clearance}");
        }
        assert!(
            r.lap_times_s.iter().all(|t| (15.0..30.0).contains(t)),
            "{path}: {:?}",
            r.lap_times_s
        );
        assert_eq!(strict.preset, Some("strict"));
        // Every step had a solve, and most converged.
        let solves: usize = r.solver_status.values().sum();
        assert_eq!(solves, r.steps);
        assert!(
            r.solver_status.get("converged").copied().unwrap_or(0) * 10 >= solves * 9,
            "{path}: {:?}",
            r.solver_status
        );
        assert_eq!(r.solver_status.get("failed"), None, "{path}");

        for other in ["paper", "pure-pursuit"] {
            let o = &car(&report.cars, other).run;
            assert_eq!(o.laps_completed, 2, "{path}: {other} {o:?}");
            assert!(o.max_track_excess_m.is_finite() && o.solve_ms.mean.is_finite());
        }
        assert_eq!(car(&report.cars, "paper").preset, Some("paper"));
    }
}

#[test]
fn the_paper_preset_runs_one_outer_iteration_per_step() {
    let s = scenario("scenarios/paper-track1.toml");
    let mut rows = Vec::new();
    run_scenario(&s, &["paper".to_owned()], Some(&mut rows));
    let steps = &rows[0].1;
    assert!(steps.iter().all(|r| r.outer_iterations == 1), "paper preset: one ALM outer iteration");
    assert!(steps.iter().all(|r| r.inner_iterations >= 1));
}

#[test]
fn the_closed_loop_is_deterministic() {
    let s = scenario("scenarios/paper-track3-obstacles.toml");
    let only = ["strict".to_owned(), "paper".to_owned()];
    let a = run_scenario(&s, &only, None);
    let b = run_scenario(&s, &only, None);
    for (x, y) in a.cars.iter().zip(&b.cars) {
        assert_eq!(x.run.digest, y.run.digest, "{}", x.id);
        assert_eq!(x.run.lap_times_s, y.run.lap_times_s);
    }
    assert_ne!(a.cars[0].run.digest, a.cars[1].run.digest);
}

#[test]
fn the_built_in_scenario_is_the_file_on_disk() {
    let p = Path::new(embedded::DEFAULT_SCENARIO);
    let built_in = parse_scenario(p, &embedded::read(p).unwrap(), embedded::read).unwrap();
    let on_disk = scenario(embedded::DEFAULT_SCENARIO);
    assert_eq!(built_in.source, on_disk.source);
    assert_eq!(built_in.obstacles, on_disk.obstacles);
    assert_eq!(built_in.track.length(), on_disk.track.length());
}
