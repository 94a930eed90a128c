//! The report of a race with penalties (`scenarios/four-cars.toml` over two laps with time
//! penalties, [`crate::report::penalty_race`], in process) opened in headless Chromium by
//! `tests/browser/report.mjs` (playwright-core driving Debian's /usr/bin/chromium): no console
//! error, every figure rendered with a size, a screenshot of each figure type into
//! `target/report-screenshots/` (beside the report itself), the replay's Play button moves a
//! car, and every number of the leaderboard, the lap table, the incidents and Table III is
//! the one in the run's `results.json`. And the replay of a race with lidar draws a car's scan when asked
//! (`tests/browser/report_scan.mjs`).
//!
//! What it needs, and when it may skip: `support/browser.rs`.

use std::path::Path;
use std::time::Duration;

use pitwall::race::{read_run, run_in_process};

use crate::support::{browser, shared};

/// Longest the browser script may run.
const LIMIT: Duration = Duration::from_secs(180);

#[test]
fn the_report_renders_in_chromium_and_its_replay_plays() {
    let _turn = shared();
    let Some(browser_dir) = browser::browser_dir() else { return };

    // Into target/report-screenshots/: the test suite's output, kept after the run.
    let out = Path::new(env!("CARGO_TARGET_TMPDIR")).parent().unwrap().join("report-screenshots");
    let run = out.join("run");
    // Only this test's own files: the live view's screenshots share the folder.
    let _ = std::fs::remove_dir_all(&run);
    for e in std::fs::read_dir(&out).into_iter().flatten().flatten() {
        let name = e.file_name().to_string_lossy().into_owned();
        if name.ends_with(".png") && !name.starts_with("live-") {
            let _ = std::fs::remove_file(e.path());
        }
    }
    std::fs::create_dir_all(&out).unwrap();
    run_in_process(&crate::report::penalty_race(), "penalties-browser", &run, |_| {}).unwrap();
    let report = run.join("report.html");
    std::fs::write(&report, pitwall::report::html(&read_run(&run).unwrap())).unwrap();

    let summary = node(&browser_dir, "report.mjs", &report, &out);
    for kind in pitwall::report::FIGURE_KINDS {
        assert!(summary["figures"][kind].as_u64().unwrap_or(0) > 0, "{kind}: {summary}");
        assert!(
            out.read_dir()
                .unwrap()
                .any(|e| { e.unwrap().file_name().to_string_lossy().starts_with(kind) }),
            "a screenshot of {kind}"
        );
    }
    assert_eq!(summary["errors"].as_array().map(Vec::len), Some(0), "{summary}");
    assert_ne!(summary["replay"]["before"], summary["replay"]["moved"], "Play moves the car");
    // Four cars, two laps, a dozen incidents: some hundreds of cells compared.
    assert!(summary["compared"].as_u64().unwrap_or(0) > 100, "{summary}");
    eprintln!("screenshots in {}", out.display());
}

/// Runs `tests/browser/<script> REPORT OUTDIR` and returns the JSON summary it prints last;
/// fails on its failure.
fn node(browser_dir: &Path, script: &str, report: &Path, out: &Path) -> serde_json::Value {
    let output = browser::node(browser_dir, script, &[report.as_os_str(), out.as_os_str()], LIMIT);
    let (stdout, stderr) =
        (String::from_utf8_lossy(&output.stdout), String::from_utf8_lossy(&output.stderr));
    assert!(output.status.success(), "{script} failed:\n{stdout}\n{stderr}");
    serde_json::from_str(stdout.lines().last().unwrap_or(""))
        .unwrap_or_else(|e| panic!("{script} prints its summary ({e}):\n{stdout}"))
}

/// A two-lap race of the paper's track with obstacles: pure pursuit with the default lidar
/// (1080 beams, every tick), the paper's NMPC without one.
const LIDAR_RACE: &str = "name = \"lidar-replay\"\ntrack = \"tracks/paper-track1.csv\"\nlaps = 2\n\
    time_limit_s = 120\nseed = 3\n[[obstacles]]\nx = 31.0\ny = -4.0\nradius = 1.0\n\
    [sensors.lidar]\nsigma_m = 0.01\n\
    [[cars]]\nid = \"pp\"\nprofile = \"agents/pure-pursuit.toml\"\n\
    [[cars]]\nid = \"paper\"\nprofile = \"agents/nmpc-paper.toml\"\nlidar = false\n";

#[test]
fn the_replay_draws_a_lidar_car_s_scan_in_chromium() {
    let _turn = shared();
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let Some(browser_dir) = browser::browser_dir() else { return };
    let out = Path::new(env!("CARGO_TARGET_TMPDIR")).parent().unwrap().join("report-screenshots");
    std::fs::create_dir_all(&out).unwrap();
    let tmp = tempfile::tempdir().unwrap();
    let run = tmp.path().join("run");
    let path = root.join("lidar-replay.toml");
    let read = |p: &Path| std::fs::read_to_string(p);
    let scenario = pitwall::scenario::parse_scenario(&path, LIDAR_RACE, read).unwrap();
    run_in_process(&scenario, "lidar-replay-browser", &run, |_| {}).unwrap();
    let record = read_run(&run).unwrap();
    let page = pitwall::report::html(&record);
    // What the scans add: the page without them is the same race read without its lidar.
    let mut blind = record.clone();
    blind.lidars.iter_mut().for_each(|l| *l = None);
    let without = pitwall::report::html(&blind);
    eprintln!(
        "report of a 2-lap race with one lidar car: {} kB, {} kB of it the scans",
        page.len() / 1000,
        (page.len() - without.len()) / 1000
    );
    assert!(
        !without.contains("id=\"replay-scan\"") && !without.contains("function pitwallScanLayer")
    );
    let report = run.join("report.html");
    std::fs::write(&report, &page).unwrap();

    let summary = node(&browser_dir, "report_scan.mjs", &report, &out);
    assert_eq!(summary["options"], serde_json::json!(["off", "pp"]), "{summary}");
    assert!(summary["on"]["points"].as_u64().unwrap_or(0) > 10, "{summary}");
    assert!(summary["later"]["points"].as_u64().unwrap_or(0) > 10, "{summary}");
    assert_eq!(summary["offAgain"]["points"], 0, "{summary}");
    assert_eq!(summary["errors"].as_array().map(Vec::len), Some(0), "{summary}");
}
