//! Recovery from rest: from `PITWALL_RECOVERY_POSES` (default 100) legal poses at rest per
//! paper track, anywhere on the track and facing any way (`race::from_rest::legal_starts`,
//! seed `PITWALL_RECOVERY_SEED`, default 1), the fraction from which each built-in controller
//! drives a lap (a lap's progress along the centre line) within 60 s of race time, alone on
//! the track without obstacles. A car that gains less than 0.5 m in 10 s is retired `stuck`,
//! as in a race (one driving the wrong way round gains none: the table counts those failures
//! as "wrong way"). `PITWALL_RECOVERY_PROFILES=nmpc-paper,pure-pursuit` for some of them.
//!
//! The starts are split over the machine's cores. A plain `main` (`harness = false`): the
//! figures are printed as a table, then the first failed starts of each row.
//!
//! Run: `cargo bench --bench recovery`.

use std::path::Path;
use std::sync::Arc;

use pitwall::control::Controller;
use pitwall::model::State;
use pitwall::race::drive::{drive_config, DriveConfig};
use pitwall::race::from_rest::{attempt, describe, legal_starts, Attempt};
use pitwall::scenario::{embedded, load_profile, parse_scenario};
use pitwall::sim::lidar::LidarSpec;
use pitwall::sim::Body;
use pitwall::track::Track;

/// Race time allowed for a lap from rest (s).
const WITHIN_S: f64 = 60.0;
const PROFILES: [&str; 5] =
    ["nmpc-paper", "nmpc-strict", "nmpc-progress", "pure-pursuit", "follow-the-gap"];
/// A failed start that lost this much progress (m) drove the wrong way round.
const WRONG_WAY_M: f64 = 5.0;
/// Failed starts printed per row.
const SHOW_FAILED: usize = 5;

fn main() {
    let poses = std::env::var("PITWALL_RECOVERY_POSES")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(100usize);
    let seed =
        std::env::var("PITWALL_RECOVERY_SEED").ok().and_then(|v| v.parse().ok()).unwrap_or(1u64);
    let profiles: Vec<String> = match std::env::var("PITWALL_RECOVERY_PROFILES") {
        Ok(v) => v.split(',').map(|p| p.trim().to_owned()).filter(|p| !p.is_empty()).collect(),
        Err(_) => PROFILES.iter().map(|p| p.to_string()).collect(),
    };
    let threads = std::thread::available_parallelism().map_or(1, |n| n.get());
    println!(
        "Recovery from rest: {poses} legal poses at rest per track (seed {seed}), a lap within {WITHIN_S} s"
    );
    println!(
        "{:<14} {:<16} {:>8} {:>10} {:>14} {:>10} {:>10}",
        "track", "controller", "lapped", "fraction", "mean lap at", "failed", "wrong way"
    );
    let mut failures = Vec::new();
    for n in 1..=3 {
        let path = format!("scenarios/paper-track{n}.toml");
        let path = Path::new(&path);
        let scenario = parse_scenario(path, &embedded::read(path).unwrap(), embedded::read)
            .expect("the paper scenario parses");
        let track: Arc<Track> = scenario.track.clone();
        let starts = legal_starts(&track, &[], &Body::default(), seed, poses);
        for name in &profiles {
            let profile_path =
                Path::new(env!("CARGO_MANIFEST_DIR")).join(format!("agents/{name}.toml"));
            let profile = load_profile(&profile_path).expect("a built-in profile");
            let lidar = (name == "follow-the-gap").then(LidarSpec::default);
            let cfg = DriveConfig { lidar, ..drive_config(&scenario) };
            let make = || Controller::from_profile(&profile, track.clone(), scenario.ts);
            let results = run_all(&starts, threads, |x0| {
                attempt(&track, &[], &cfg, &mut make(), *x0, WITHIN_S)
            });
            let lapped: Vec<f64> = results.iter().filter_map(|a| a.lapped_at_s).collect();
            let failed = poses - lapped.len();
            // Failed starts that drove the wrong way round: got going, the wrong way.
            let wrong_way = results
                .iter()
                .filter(|a| a.lapped_at_s.is_none() && a.progress_m <= -WRONG_WAY_M)
                .count();
            let mean = if lapped.is_empty() {
                "-".to_owned()
            } else {
                format!("{:.1} s", lapped.iter().sum::<f64>() / lapped.len() as f64)
            };
            println!(
                "{:<14} {:<16} {:>4}/{:<3} {:>9.0}% {:>14} {:>10} {:>10}",
                track.name(),
                name,
                lapped.len(),
                poses,
                100.0 * lapped.len() as f64 / poses as f64,
                mean,
                failed,
                wrong_way
            );
            let failed = starts.iter().zip(&results).enumerate();
            let failed = failed.filter(|(_, (_, a))| a.lapped_at_s.is_none()).take(SHOW_FAILED);
            for (k, (x0, a)) in failed {
                failures.push(format!(
                    "{} {name}: start {k}: {}; progress {:.1} m",
                    track.name(),
                    describe(x0, &track),
                    a.progress_m
                ));
            }
        }
    }
    if !failures.is_empty() {
        println!();
        println!("First failed starts (up to {SHOW_FAILED} a row):");
        for line in failures {
            println!("  {line}");
        }
    }
}

/// `f` on every start, on `threads` threads, in the starts' order.
fn run_all(starts: &[State], threads: usize, f: impl Fn(&State) -> Attempt + Sync) -> Vec<Attempt> {
    let chunk = starts.len().div_ceil(threads.max(1)).max(1);
    std::thread::scope(|s| {
        let handles: Vec<_> = starts
            .chunks(chunk)
            .map(|part| s.spawn(|| part.iter().map(&f).collect::<Vec<_>>()))
            .collect();
        handles.into_iter().flat_map(|h| h.join().expect("a recovery thread")).collect()
    })
}
