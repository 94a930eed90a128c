//! The progress-maximising NMPC against the physical limit (release mode: it drives the NMPC).
//!
//! The limit lap of the scenario's car on its track (`pitwall::limit`, README "Racing against
//! the limit") is what `nmpc-progress` is measured against: lap 2 (a flying lap) and lap 3 of
//! `scenarios/flying-lap-track{1,2,3}.toml` in a band around it (see [`BAND`]) with no body
//! corner ever outside the track; and the paper's obstacle scenarios with no contact either.

use std::path::Path;

use pitwall::limit::{LimitCar, LimitLap};
use pitwall::race::drive::run_scenario;
use pitwall::scenario::{load_scenario, parse_scenario, Scenario};

/// A flying lap's time over the limit lap's. The limit lap is quasi-steady-state on the fastest
/// line between minimum curvature and the shortest path (92.4 / 93.0 / 86.3 m, 20.81 / 21.04 /
/// 19.75 s), and `nmpc-progress` still beats it: measured 0.969 / 0.932 / 0.926 on tracks
/// 1 / 2 / 3, deterministic, because its transients (yaw and sideslip between bends, up to
/// 7.4 m/s² lateral against about 6 in the steady state) are not in QSS. The band keeps about
/// 3 % below those and stops at 1: a car slower than the limit lap, or a limit lap that moved
/// by more than that, fails.
const BAND: (f64, f64) = (0.90, 1.00);

fn path(rel: &str) -> std::path::PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join(rel)
}

#[test]
fn progress_nmpc_flying_laps_are_close_to_the_limit_lap() {
    for t in 1..=3 {
        let s = load_scenario(&path(&format!("scenarios/flying-lap-track{t}.toml")))
            .expect("scenario loads");
        let car = LimitCar::new(s.plant.vehicle, s.race_rules().max_steer_rad);
        let limit = LimitLap::of_track(&s.track, &car).expect("a limit lap").time_s;
        let report = run_scenario(&s, &["progress".to_owned()], None);
        let r = &report.cars[0].run;
        assert_eq!(r.laps_completed, 3, "track {t}: {r:?}");
        assert_eq!(r.track_limit_violations, 0, "track {t}: max excess {} m", r.max_track_excess_m);
        // Lap 2, and lap 3 as fast: the second is no fluke.
        for k in [1, 2] {
            let ratio = r.lap_times_s[k] / limit;
            assert!(
                (BAND.0..=BAND.1).contains(&ratio),
                "track {t}: lap {} {:.2} s, limit lap {limit:.2} s: {ratio:.3} of it",
                k + 1,
                r.lap_times_s[k]
            );
        }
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
