//! The configuration corpus: every `tests/scenarios/valid-*.toml` loads, every `invalid-*.toml`
//! is refused with a message that contains its `# expect:` text and points at its `# line:`,
//! and the shipped scenarios and profiles load as the paper's.

use std::fs;
use std::path::{Path, PathBuf};

use pitwall::control::nmpc::tuning::Preset;
use pitwall::scenario::{load_profile, load_scenario, ConfigError, ControllerConfig};

/// Relative to the package root, where cargo runs integration tests, so that messages show
/// short paths.
const CORPUS: &str = "tests/scenarios";

fn corpus(prefix: &str) -> Vec<PathBuf> {
    let mut files: Vec<PathBuf> = fs::read_dir(CORPUS)
        .expect("the fixture folder exists")
        .map(|e| e.expect("readable entry").path())
        .filter(|p| {
            let name = p.file_name().and_then(|n| n.to_str()).unwrap_or_default();
            name.starts_with(prefix) && name.ends_with(".toml")
        })
        .collect();
    files.sort();
    assert!(!files.is_empty(), "no {prefix}*.toml fixtures in {CORPUS}");
    files
}

/// The value of a `# key: value` header comment.
fn header(text: &str, key: &str) -> Option<String> {
    let prefix = format!("# {key}: ");
    text.lines().find_map(|l| l.strip_prefix(&prefix)).map(|v| v.trim().to_owned())
}

#[test]
fn every_valid_fixture_loads() {
    for path in corpus("valid-") {
        if let Err(e) = load_scenario(&path) {
            panic!("{} should load, got: {e}", path.display());
        }
    }
}

#[test]
fn every_invalid_fixture_names_its_field_and_line() {
    let mut failures = Vec::new();
    for path in corpus("invalid-") {
        let text = fs::read_to_string(&path).expect("readable fixture");
        let expect = header(&text, "expect").expect("first line: # expect: <substring>");
        let line: usize = header(&text, "line").and_then(|l| l.parse().ok()).expect("# line: N");
        let name = path.file_name().and_then(|n| n.to_str()).unwrap_or_default().to_owned();
        let msg = match load_scenario(&path) {
            Ok(_) => {
                failures.push(format!("{name}: loaded, but should fail with {expect:?}"));
                continue;
            }
            Err(e) => e.to_string(),
        };
        if !msg.contains(&expect) {
            failures.push(format!("{name}: message lacks {expect:?}:\n    {msg}"));
        }
        // The message starts with the scenario's place: a clickable `file:LINE:COL`.
        let place = format!("{name}:{line}:");
        if !msg.contains(&place) {
            failures.push(format!("{name}: message does not point at line {line}:\n    {msg}"));
        }
        if msg.contains('\n') {
            failures.push(format!("{name}: message spans several lines:\n    {msg}"));
        }
    }
    assert!(failures.is_empty(), "\n{}", failures.join("\n"));
}

#[test]
fn a_bad_profile_is_reported_at_both_files() {
    let path = Path::new(CORPUS).join("invalid-profile-n-zero.toml");
    let Err(ConfigError::Profile { at, field, error, .. }) = load_scenario(&path) else {
        panic!("expected a profile error");
    };
    assert_eq!(field, "cars[0].profile");
    assert_eq!(at.line, 7);
    let inner = error.location().expect("the profile error has a place");
    assert!(inner.path.ends_with("agents/n-zero.toml"), "{}", inner.path.display());
    assert_eq!((inner.line, inner.col), (6, 5));
}

#[test]
fn overrides_reach_the_scenario() {
    let s = load_scenario(&Path::new(CORPUS).join("valid-plant-overrides.toml")).unwrap();
    assert_eq!(
        (s.name.as_str(), s.laps, s.ts, s.time_limit_s, s.seed),
        ("fixture-overrides", 3, 0.05, 60.0, 42)
    );
    assert_eq!(s.plant.substep_s, 0.002);
    assert_eq!((s.plant.vehicle.m, s.plant.vehicle.cm1), (6.5, 19.0));
    assert_eq!(s.plant.vehicle.lf, pitwall::model::VehicleParams::default().lf);
    let lags = pitwall::model::ActuatorLags {
        steering_dead_time_s: 0.04,
        steering_tau_s: 0.12,
        motor_tau_s: 0.05,
    };
    assert_eq!((s.plant.lags, s.plant.plant().lags), (lags, lags));
    let ids: Vec<&str> = s.cars.iter().map(|c| c.id.as_str()).collect();
    assert_eq!(ids, ["tuned_1", "paper-2"]);
    let tuned = &s.cars[0].profile;
    assert_eq!(tuned.name, "tuned");
    assert_eq!(tuned.vehicle.m, 6.0);
    let ControllerConfig::Nmpc(t) = &tuned.controller else { panic!("tuned is an NMPC") };
    assert_eq!((t.preset, t.n, t.du_max, t.q1), (Preset::Strict, 30, None, [20.0, 20.0]));
    assert_eq!(s.source, fs::read_to_string(&s.path).unwrap());
}

#[test]
fn defaults_fill_a_minimal_scenario() {
    let s = load_scenario(&Path::new(CORPUS).join("valid-minimal.toml")).unwrap();
    assert_eq!(s.name, "valid-minimal");
    assert_eq!((s.laps, s.ts, s.seed, s.plant.substep_s), (1, 0.033, 0, 0.001));
    assert!(s.obstacles.is_empty());
    assert_eq!(s.plant.vehicle, pitwall::model::VehicleParams::default());
    assert!(s.plant.lags.is_none(), "no lags unless asked for: {:?}", s.plant.lags);
    assert!(s.track_path.ends_with("tracks/oval.csv"));
}

#[test]
fn the_papers_six_scenarios_load() {
    let obstacles =
        [[(31.0, -4.0), (26.65, -6.65)], [(-30.0, 7.0), (-3.0, 9.0)], [(-8.0, 8.5), (-11.5, 11.0)]];
    for (t, obs) in (1..=3).zip(obstacles) {
        for with in [false, true] {
            let name = format!("paper-track{t}{}", if with { "-obstacles" } else { "" });
            let s = load_scenario(Path::new(&format!("scenarios/{name}.toml")))
                .unwrap_or_else(|e| panic!("{e}"));
            assert_eq!((s.name.as_str(), s.laps, s.ts), (name.as_str(), 2, 0.033));
            assert!(s.track_path.ends_with(format!("tracks/paper-track{t}.csv")));
            let got: Vec<(f64, f64)> = s.obstacles.iter().map(|o| (o.x, o.y)).collect();
            assert_eq!(got, if with { obs.to_vec() } else { vec![] });
            assert!(s.obstacles.iter().all(|o| o.radius == 1.0));
            let cars: Vec<(&str, &str)> =
                s.cars.iter().map(|c| (c.id.as_str(), c.profile.name.as_str())).collect();
            assert_eq!(
                cars,
                [
                    ("paper", "nmpc-paper"),
                    ("strict", "nmpc-strict"),
                    ("pure-pursuit", "pure-pursuit")
                ]
            );
        }
    }
}

#[test]
fn the_shipped_profiles_load_with_their_presets() {
    for (file, variant, preset) in [
        ("nmpc-paper", "nmpc", Some(Preset::Paper)),
        ("nmpc-strict", "nmpc", Some(Preset::Strict)),
        ("pure-pursuit", "pure-pursuit", None),
        ("follow-the-gap", "follow-the-gap", None),
    ] {
        let p = load_profile(Path::new(&format!("agents/{file}.toml")))
            .unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(p.name, file);
        assert_eq!(p.controller.variant_name(), variant);
        assert_eq!(p.controller.preset(), preset);
        assert!(!p.description.is_empty());
        assert_eq!(p.vehicle, pitwall::model::VehicleParams::default());
    }
}

#[test]
fn every_shipped_scenario_loads() {
    let mut n = 0;
    for entry in fs::read_dir("scenarios").expect("scenarios/ is readable") {
        let path = entry.expect("a directory entry").path();
        if path.extension().is_some_and(|e| e == "toml") {
            load_scenario(&path).unwrap_or_else(|e| panic!("{e}"));
            n += 1;
        }
    }
    assert!(n >= 20, "only {n} scenarios in scenarios/");
}
