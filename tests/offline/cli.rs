//! The `pitwall` binary as a user runs it: bad scenario files give one clear error and a
//! non-zero exit; a good one drives and prints JSON with the documented fields.

use std::path::Path;
use std::process::Command;

fn pitwall(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_pitwall"))
        .args(args)
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .output()
        .expect("the pitwall binary runs")
}

/// Every `tests/scenarios/invalid-*.toml` makes `pitwall drive` fail with its `# expect:`
/// text, its own file name and line, on one line of stderr, and nothing on stdout.
#[test]
fn every_invalid_scenario_is_one_clear_error_and_a_failing_exit() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/scenarios");
    let mut checked = 0;
    for entry in std::fs::read_dir(&dir).unwrap() {
        let path = entry.unwrap().path();
        let name = path.file_name().unwrap().to_str().unwrap().to_owned();
        if !name.starts_with("invalid-") {
            continue;
        }
        let text = std::fs::read_to_string(&path).unwrap();
        let expect =
            text.lines().next().and_then(|l| l.strip_prefix("# expect: ")).expect("# expect: line");
        let line =
            text.lines().nth(1).and_then(|l| l.strip_prefix("# line: ")).expect("# line: line");
        let rel = format!("tests/scenarios/{name}");
        let out = pitwall(&["drive", &rel]);
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "{name}: exit status {:?}", out.status);
        assert_eq!(out.status.code(), Some(1), "{name}");
        assert!(
            out.stdout.is_empty(),
            "{name}: printed {:?}",
            String::from_utf8_lossy(&out.stdout)
        );
        assert!(stderr.contains(expect), "{name}: {stderr}");
        assert!(stderr.contains(&format!("{rel}:{line}:")), "{name}: no {rel}:{line}: in {stderr}");
        assert_eq!(stderr.trim_end().lines().count(), 1, "{name}: not one line: {stderr}");
        checked += 1;
    }
    assert!(checked >= 20, "only {checked} invalid fixtures");
}

#[test]
fn the_issue_s_bad_files_each_name_their_field() {
    for (file, needle) in [
        ("invalid-missing-track-file.toml", "track"),
        ("invalid-unknown-key.toml", "unknown field"),
        ("invalid-obstacle-negative-radius.toml", "obstacles[1].radius"),
        ("invalid-profile-missing.toml", "cars[0].profile"),
        ("invalid-profile-n-zero.toml", "nmpc.n"),
        ("invalid-ts-zero.toml", "ts:"),
        ("invalid-ts-negative.toml", "ts:"),
    ] {
        let out = pitwall(&["drive", &format!("tests/scenarios/{file}")]);
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success() && stderr.contains(needle), "{file}: {stderr}");
    }
}

#[test]
fn a_missing_scenario_file_is_named() {
    let out = pitwall(&["drive", "scenarios/no-such-scenario.toml"]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1));
    assert!(stderr.contains("scenarios/no-such-scenario.toml"), "{stderr}");
}

#[test]
fn drive_json_has_the_documented_fields() {
    let out = pitwall(&["drive", "tests/scenarios/valid-minimal.toml", "--json"]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let cars = v["cars"].as_array().unwrap();
    assert!(!cars.is_empty());
    for c in cars {
        for key in [
            "id",
            "profile",
            "laps_completed",
            "lap_times_s",
            "track_limit_violations",
            "max_track_excess_m",
            "obstacle_contacts",
            "min_obstacle_clearance_m",
            "solve_ms",
            "solver_status",
        ] {
            assert!(c.get(key).is_some(), "missing {key} in {c}");
        }
        for key in ["mean", "p50", "p99", "max"] {
            assert!(c["solve_ms"][key].is_number(), "solve_ms.{key}");
        }
    }
}

#[test]
fn telemetry_has_one_row_per_step() {
    let dir = tempfile::tempdir().unwrap();
    let csv = dir.path().join("t.csv");
    let out = pitwall(&[
        "drive",
        "tests/scenarios/valid-minimal.toml",
        "--json",
        "--telemetry",
        csv.to_str().unwrap(),
    ]);
    assert!(out.status.success());
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let steps: u64 =
        v["cars"].as_array().unwrap().iter().map(|c| c["steps"].as_u64().unwrap()).sum();
    let text = std::fs::read_to_string(&csv).unwrap();
    let mut lines = text.lines();
    assert!(lines
        .next()
        .unwrap()
        .starts_with("car,t,px,py,phi,vx,vy,omega,d,delta,solve_ms,status"));
    assert_eq!(lines.count() as u64, steps);
}

/// `--agent-processes` splits the networked race's cars: with `--in-process`, or as 0, it is
/// refused before anything starts, with the flag named.
#[test]
fn agent_processes_refused_in_process_and_at_zero() {
    for (args, needle) in [
        (&["race", "--in-process", "--agent-processes", "2"][..], "leave out --in-process"),
        (&["race", "--agent-processes", "0"][..], "--agent-processes"),
    ] {
        let out = pitwall(args);
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "{args:?}: exit status {:?}", out.status);
        assert!(stderr.contains(needle), "{args:?}: {stderr}");
        assert!(
            out.stdout.is_empty(),
            "{args:?}: printed {:?}",
            String::from_utf8_lossy(&out.stdout)
        );
    }
}
