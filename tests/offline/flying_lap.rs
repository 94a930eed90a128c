//! The progress-maximising NMPC against the physical limit (release mode: it drives the NMPC).
//!
//! The minimum flying-lap times of this vehicle model on the paper's tracks are about 20.0,
//! 19.2 and 18.0 s (README, "Against the limit"). `nmpc-progress` must do lap 2 (a flying lap)
//! of `scenarios/flying-lap-track{1,2,3}.toml` within 3 % of them with no body corner ever
//! outside the track, and drive the paper's obstacle scenarios with no contact either.

use std::path::Path;

use pitwall::race::drive::run_scenario;
use pitwall::scenario::{load_scenario, parse_scenario, Scenario};

/// Minimum flying-lap time of the paper's tracks 1, 2, 3 (s).
const LIMIT_S: [f64; 3] = [20.0, 19.2, 18.0];

fn path(rel: &str) -> std::path::PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join(rel)
}

#[test]
fn progress_nmpc_flying_laps_are_within_three_percent_of_the_limit() {
    for (t, limit) in (1..=3).zip(LIMIT_S) {
        let s = load_scenario(&path(&format!("scenarios/flying-lap-track{t}.toml")))
            .expect("scenario loads");
        let report = run_scenario(&s, &["progress".to_owned()], None);
        let r = &report.cars[0].run;
        assert_eq!(r.laps_completed, 3, "track {t}: {r:?}");
        assert_eq!(r.track_limit_violations, 0, "track {t}: max excess {} m", r.max_track_excess_m);
        let lap2 = r.lap_times_s[1];
        assert!(
            lap2 <= 1.03 * limit,
            "track {t}: lap 2 {lap2:.2} s, limit {limit} s (+{:.1} %)",
            100.0 * (lap2 / limit - 1.0)
        );
        // The third lap is as fast: the second is no fluke.
        assert!(r.lap_times_s[2] <= 1.03 * limit, "track {t}: lap 3 {:.2} s", r.lap_times_s[2]);
        assert_eq!(r.solver_status.get("failed"), None, "track {t}");
    }
}

/// The paper's obstacle scenario of track `t` with its `strict` car on the progress profile.
fn with_obstacles(t: u8) -> Scenario {
    let rel = format!("scenarios/paper-track{t}-obstacles.toml");
    let text = std::fs::read_to_string(path(&rel)).unwrap();
    let text = text.replace("../agents/nmpc-strict.toml", "../agents/nmpc-progress.toml");
    parse_scenario(&path(&rel), &text, |p: &Path| std::fs::read_to_string(p))
        .expect("scenario loads")
}

#[test]
fn progress_nmpc_passes_the_papers_obstacles_cleanly() {
    for t in 1..=3 {
        let s = with_obstacles(t);
        let report = run_scenario(&s, &["strict".to_owned()], None);
        let car = &report.cars[0];
        assert_eq!(car.profile, "nmpc-progress");
        let r = &car.run;
        assert_eq!(r.laps_completed, 2, "track {t}: {r:?}");
        assert_eq!(r.track_limit_violations, 0, "track {t}: max excess {} m", r.max_track_excess_m);
        assert_eq!(r.obstacle_contacts, 0, "track {t}");
        let clearance = r.min_obstacle_clearance_m.expect("obstacles");
        assert!(clearance > 0.25, "track {t}: clearance {clearance} m");
        assert_eq!(r.solver_status.get("failed"), None, "track {t}");
    }
}
