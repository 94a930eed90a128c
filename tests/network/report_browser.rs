//! The report of `scenarios/paper-track1-obstacles.toml` (a full two-lap race, in process)
//! opened in headless Chromium by `tests/browser/report.mjs` (playwright-core driving Debian's
//! /usr/bin/chromium): no console error, every figure rendered with a size, a screenshot of each
//! figure type into `target/report-screenshots/` (beside the report itself), and the replay's
//! Play button moves a car.
//!
//! What it needs, and when it may skip: `support/browser.rs`.

use std::path::Path;
use std::process::Command;
use std::time::Duration;

use pitwall::race::{read_run, run_in_process};
use pitwall::scenario::load_scenario;

use crate::support::{browser, shared};

/// Longest the browser script may run.
const LIMIT: Duration = Duration::from_secs(180);

#[test]
fn the_report_renders_in_chromium_and_its_replay_plays() {
    let _turn = shared();
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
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
    let summary: serde_json::Value = serde_json::from_str(stdout.lines().last().unwrap_or(""))
        .expect("report.mjs prints its summary");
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
    eprintln!("screenshots in {}", out.display());
}
