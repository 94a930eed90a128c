//! The report of `scenarios/paper-track1-obstacles.toml` (a full two-lap race, in process)
//! opened in headless Chromium by `tests/browser/report.mjs` (playwright-core driving Debian's
//! /usr/bin/chromium): no console error, every figure rendered with a size, a screenshot of each
//! figure type into `target/report-screenshots/` (beside the report itself), and the replay's
//! Play button moves a car.
//!
//! Needs node, /usr/bin/chromium (or `PITWALL_CHROMIUM`) and `tests/browser/node_modules`
//! (`npm ci` there); `.ci/run` installs them. Without them the test says so and passes, unless
//! `PITWALL_REQUIRE_BROWSER=1` (set by `.ci/run`), when it fails.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Duration;

use pitwall::race::{read_run, run_in_process};
use pitwall::scenario::load_scenario;

/// Longest the browser script may run.
const LIMIT: Duration = Duration::from_secs(180);

fn chromium() -> PathBuf {
    std::env::var_os("PITWALL_CHROMIUM").map_or_else(|| PathBuf::from("/usr/bin/chromium"), PathBuf::from)
}

/// What is missing to run the browser, if anything.
fn missing(browser_dir: &Path) -> Vec<String> {
    let mut out = Vec::new();
    if Command::new("node").arg("--version").output().map_or(true, |o| !o.status.success()) {
        out.push("node (apt-get install nodejs)".to_owned());
    }
    if !chromium().is_file() {
        out.push(format!("{} (apt-get install chromium)", chromium().display()));
    }
    if !browser_dir.join("node_modules/playwright-core/package.json").is_file() {
        out.push(format!("{}/node_modules (npm ci there)", browser_dir.display()));
    }
    out
}

#[test]
fn the_report_renders_in_chromium_and_its_replay_plays() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let browser_dir = root.join("tests/browser");
    let lacking = missing(&browser_dir);
    if !lacking.is_empty() {
        let msg = format!("the browser test needs {}", lacking.join(", "));
        if std::env::var("PITWALL_REQUIRE_BROWSER").is_ok_and(|v| v == "1") {
            panic!("{msg}; PITWALL_REQUIRE_BROWSER=1 says it must run (.ci/run installs them)");
        }
        eprintln!("SKIPPED: {msg}");
        return;
    }

    // Into target/report-screenshots/: the test suite's output, kept after the run.
    let out = Path::new(env!("CARGO_TARGET_TMPDIR")).parent().unwrap().join("report-screenshots");
    let run = out.join("run");
    let _ = std::fs::remove_dir_all(&out);
    std::fs::create_dir_all(&out).unwrap();
    let scenario = load_scenario(&root.join("scenarios/paper-track1-obstacles.toml")).unwrap();
    run_in_process(&scenario, "paper-track1-obstacles-browser", &run, |_| {}).unwrap();
    let report = run.join("report.html");
    std::fs::write(&report, pitwall::report::html(&read_run(&run).unwrap())).unwrap();

    let child = Command::new("node")
        .arg(browser_dir.join("report.mjs"))
        .arg(&report)
        .arg(&out)
        .current_dir(&browser_dir)
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .expect("node starts");
    // Bounded: the script times out its own waits; this catches a hung browser.
    let pid = child.id();
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        let _ = tx.send(child.wait_with_output());
    });
    let Ok(output) = rx.recv_timeout(LIMIT) else {
        let _ = Command::new("kill").args(["-KILL", &pid.to_string()]).status();
        panic!("the browser test did not finish within {LIMIT:?}");
    };
    let output = output.unwrap();
    let status = output.status;
    let (stdout, stderr) =
        (String::from_utf8_lossy(&output.stdout), String::from_utf8_lossy(&output.stderr));
    assert!(status.success(), "report.mjs failed:\n{stdout}\n{stderr}");
    let summary: serde_json::Value =
        serde_json::from_str(stdout.lines().last().unwrap_or("")).expect("report.mjs prints its summary");
    for kind in pitwall::report::FIGURE_KINDS {
        assert!(summary["figures"][kind].as_u64().unwrap_or(0) > 0, "{kind}: {summary}");
        assert!(out.read_dir().unwrap().any(|e| {
            e.unwrap().file_name().to_string_lossy().starts_with(kind)
        }), "a screenshot of {kind}");
    }
    assert_eq!(summary["errors"].as_array().map(Vec::len), Some(0), "{summary}");
    assert_ne!(summary["replay"]["before"], summary["replay"]["moved"], "Play moves the car");
    eprintln!("screenshots in {}", out.display());
}
