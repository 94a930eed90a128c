//! `pitwall sysid` as a user runs it: the experiment over the network gives the same dataset
//! as in process; a fit writes a profile that loads and a report with its figure; the
//! checked-in identified profiles are what the README's commands produce; bad data and bad
//! experiments are one clear error each.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use pitwall::scenario::load_profile;
use pitwall::sysid::ZETA_NAMES;

use crate::support::shared;

fn pitwall(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_pitwall"))
        .args(args)
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .output()
        .expect("the pitwall binary runs")
}

fn ok(out: &Output) -> String {
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "exit {:?}: {stderr}", out.status);
    String::from_utf8_lossy(&out.stdout).into_owned()
}

fn s(p: &Path) -> &str {
    p.to_str().expect("a UTF-8 temporary path")
}

/// Records `scenario` (a repository path) in process into `dir`; returns the CSV's path.
fn record_in_process(scenario: &str, dir: &Path, name: &str) -> PathBuf {
    let csv = dir.join(format!("{name}.csv"));
    let run = dir.join(format!("{name}-run"));
    let args = [
        "sysid",
        "record",
        "--scenario",
        scenario,
        "--in-process",
        "--out",
        s(&csv),
        "--run-dir",
        s(&run),
    ];
    ok(&pitwall(&args));
    csv
}

#[test]
fn the_networked_experiment_records_what_the_in_process_one_does() {
    let _turn = shared();
    let tmp = tempfile::tempdir().unwrap();
    let local = record_in_process("scenarios/sysid-pad.toml", tmp.path(), "local");
    let net = tmp.path().join("net.csv");
    let run = tmp.path().join("net-run");
    let out = pitwall(&[
        "sysid",
        "record",
        "--out",
        s(&net),
        "--run-dir",
        s(&run),
        "--race-id",
        "sysid-net-test",
    ]);
    let stdout = ok(&out);
    assert!(stdout.contains("2420 samples in 20 segments"), "{stdout}");
    let (a, b) = (std::fs::read_to_string(local).unwrap(), std::fs::read_to_string(&net).unwrap());
    assert!(a.lines().count() > 2400);
    assert_eq!(a, b, "the built-in experiment over Zenoh and the in-process one differ");
    // The agent saw noisy states: at each sample, the logged vx is the plant's (telemetry.csv,
    // matched by time) plus noise of the scenario's σ = 0.01 m/s, no bias; not the same
    // number written another way, nor another sample's.
    let telemetry = std::fs::read_to_string(run.join("telemetry.csv")).unwrap();
    let field = |l: &str, i: usize| l.split(',').nth(i).unwrap().parse::<f64>().unwrap();
    let ms = |t: f64| (t * 1e3).round() as i64;
    let true_vx: std::collections::HashMap<i64, f64> =
        telemetry.lines().skip(1).map(|l| (ms(field(l, 1)), field(l, 6))).collect();
    let noise: Vec<f64> = a
        .lines()
        .skip(3)
        .filter_map(|l| Some(field(l, 6) - true_vx.get(&ms(field(l, 0)))?))
        .collect();
    assert!(noise.len() > 2400, "{} samples matched the telemetry", noise.len());
    let n = noise.len() as f64;
    let mean = noise.iter().sum::<f64>() / n;
    let sd = (noise.iter().map(|e| (e - mean).powi(2)).sum::<f64>() / (n - 1.0)).sqrt();
    eprintln!("measured vx - true vx over {n} samples: mean {mean:.5}, sd {sd:.5} m/s");
    assert!(mean.abs() < 0.001 && (0.009..0.011).contains(&sd), "mean {mean}, sd {sd}");
}

#[test]
fn a_fit_writes_a_profile_that_loads_and_a_report_with_its_figure() {
    let _turn = shared();
    let tmp = tempfile::tempdir().unwrap();
    let csv = record_in_process("scenarios/sysid-pad.toml", tmp.path(), "data");
    let profile = tmp.path().join("agents/mine.toml");
    let report = tmp.path().join("report");
    let args = [
        "sysid",
        "fit",
        s(&csv),
        "--out",
        s(&profile),
        "--report-dir",
        s(&report),
        "--truth",
        "scenarios/sysid-pad.toml",
    ];
    let stdout = ok(&pitwall(&args));
    assert!(stdout.contains("Cf and Df are not separable"), "{stdout}");
    assert!(stdout.contains("Cm2 is not determined"), "{stdout}");
    let p = load_profile(&profile).expect("the written profile loads");
    assert_eq!(p.name, "mine");
    assert_eq!(p.controller.variant_name(), "nmpc");
    let md = std::fs::read_to_string(report.join("report.md")).unwrap();
    for needle in ["| Cm1 |", "## Identifiability", "![Fig. 2](fig2.svg)", "| 2.00 | fitted |"] {
        assert!(md.contains(needle), "report.md lacks {needle:?}");
    }
    let svg = std::fs::read_to_string(report.join("fig2.svg")).unwrap();
    assert!(svg.starts_with("<svg") && svg.trim_end().ends_with("</svg>"));
}

/// ζ of a profile's `[vehicle]` table, in the paper's order.
fn zeta_of(profile: &Path) -> [f64; 10] {
    load_profile(profile).unwrap_or_else(|e| panic!("{e}")).vehicle.zeta()
}

/// The checked-in profiles come from the README's commands: rerun them, compare ζ.
#[test]
fn the_checked_in_identified_profiles_are_what_the_readme_commands_write() {
    let _turn = shared();
    let tmp = tempfile::tempdir().unwrap();
    for (scenario, checked_in) in [
        ("scenarios/sysid-pad.toml", "agents/identified.toml"),
        ("scenarios/sysid-pad-perturbed.toml", "agents/identified-perturbed.toml"),
    ] {
        let name = Path::new(checked_in).file_stem().unwrap().to_str().unwrap();
        let csv = record_in_process(scenario, tmp.path(), name);
        let out = tmp.path().join(format!("{name}.toml"));
        let report = tmp.path().join(format!("{name}-report"));
        ok(&pitwall(&[
            "sysid",
            "fit",
            s(&csv),
            "--out",
            s(&out),
            "--report-dir",
            s(&report),
            "--truth",
            scenario,
        ]));
        let (fresh, kept) =
            (zeta_of(&out), zeta_of(&Path::new(env!("CARGO_MANIFEST_DIR")).join(checked_in)));
        for i in 0..10 {
            let rel = (fresh[i] - kept[i]).abs() / kept[i].abs().max(1e-12);
            assert!(
                rel < 1e-6,
                "{checked_in}: {} is {} in the file, {} rerun",
                ZETA_NAMES[i],
                kept[i],
                fresh[i]
            );
        }
    }
}

/// Writes `text` as a dataset and fits it: the error, which must name the file.
fn fit_error(dir: &Path, name: &str, text: &str) -> String {
    let csv = dir.join(name);
    std::fs::write(&csv, text).unwrap();
    let out = pitwall(&["sysid", "fit", s(&csv), "--out", s(&dir.join("x.toml"))]);
    assert_eq!(out.status.code(), Some(1), "{name}: {out:?}");
    let stderr = String::from_utf8_lossy(&out.stderr).into_owned();
    assert!(stderr.contains(s(&csv)), "{name}: the error does not name the file: {stderr}");
    assert_eq!(stderr.trim_end().lines().count(), 1, "{name}: not one line: {stderr}");
    assert!(!dir.join("x.toml").exists(), "{name}: a profile was written anyway");
    stderr
}

const HEADER: &str = "# ts_s = 0.05\nt,segment,role,px,py,phi,vx,vy,omega,d,delta\n";

/// `n` samples of a car speeding up on a gentle curve, inputs varying.
fn rows(n: usize, constant_d: bool) -> String {
    (0..n)
        .map(|k| {
            let t = k as f64 * 0.05;
            let d = if constant_d { 0.4 } else { 0.3 + 0.2 * ((k / 20) % 2) as f64 };
            let delta = 0.1 * (t * 2.0).sin();
            format!(
                "{t},s,fit,{},{},0.1,{},0.01,0.2,{d},{delta}\n",
                t,
                0.1 * t,
                1.0 + 0.01 * k as f64
            )
        })
        .collect()
}

#[test]
fn bad_data_is_one_clear_error() {
    let _turn = shared();
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path();
    let e =
        fit_error(dir, "missing.csv", "t,segment,role,px,py,phi,vx,vy,d\n0,s,fit,0,0,0,1,0,0.3\n");
    assert!(e.contains("omega") && e.contains("delta"), "missing columns not named: {e}");

    let mut nan = format!("{HEADER}{}", rows(200, false));
    nan = nan.replacen(",0.01,0.2,", ",NaN,0.2,", 1);
    let e = fit_error(dir, "nan.csv", &nan);
    assert!(e.contains("nan.csv:3:") && e.contains("vy"), "NaN row not located: {e}");

    let e = fit_error(dir, "few.csv", &format!("{HEADER}{}", rows(12, false)));
    assert!(e.contains("11") && e.contains("50"), "too few samples not counted: {e}");

    let e = fit_error(dir, "constant.csv", &format!("{HEADER}{}", rows(200, true)));
    assert!(e.contains("d: constant at 0.4"), "constant input not named: {e}");

    let e = fit_error(dir, "empty.csv", "");
    assert!(e.contains("empty.csv"), "{e}");
}

#[test]
fn an_experiment_without_a_programme_or_time_is_refused() {
    let _turn = shared();
    let out =
        pitwall(&["sysid", "record", "--scenario", "scenarios/paper-track1.toml", "--in-process"]);
    assert_eq!(out.status.code(), Some(1));
    let e = String::from_utf8_lossy(&out.stderr);
    assert!(e.contains("scenarios/paper-track1.toml: no car runs an excitation programme"), "{e}");

    let tmp = tempfile::tempdir().unwrap();
    let text = std::fs::read_to_string(
        Path::new(env!("CARGO_MANIFEST_DIR")).join("scenarios/sysid-pad.toml"),
    )
    .unwrap()
    .replace("time_limit_s = 125", "time_limit_s = 60")
    .replace("\"../", &format!("\"{}/", env!("CARGO_MANIFEST_DIR")));
    let short = tmp.path().join("short.toml");
    std::fs::write(&short, text).unwrap();
    let out = pitwall(&["sysid", "record", "--scenario", s(&short), "--in-process"]);
    assert_eq!(out.status.code(), Some(1));
    let e = String::from_utf8_lossy(&out.stderr);
    assert!(e.contains("time_limit_s = 60 s ends the race before the programme"), "{e}");
}
