//! The schema on strings, with an in-memory file system: what the corpus in `tests/scenarios`
//! does not pin down (path resolution, read errors, defaults of the profile tables).

use std::collections::HashMap;
use std::io;
use std::path::{Path, PathBuf};

use super::*;
use crate::nmpc::tuning::{NmpcTuning, Preset};

/// A closed circle of radius 5 m, 2 m each side, in the F1TENTH format.
fn circle() -> String {
    let mut csv = String::from("# x_m,y_m,w_tr_right_m,w_tr_left_m\n");
    for k in 0..100 {
        let t = std::f64::consts::TAU * f64::from(k) / 100.0;
        csv += &format!("{},{},2.0,2.0\n", 5.0 * t.sin(), 5.0 - 5.0 * t.cos());
    }
    csv
}

fn files(entries: &[(&str, &str)]) -> impl Fn(&Path) -> io::Result<String> {
    let map: HashMap<PathBuf, String> =
        entries.iter().map(|(p, t)| (PathBuf::from(p), (*t).to_owned())).collect();
    move |p: &Path| map.get(p).cloned().ok_or_else(|| io::ErrorKind::NotFound.into())
}

const SCENARIO: &str =
    "track = \"../tracks/c.csv\"\n[[cars]]\nid = \"a\"\nprofile = \"../agents/p.toml\"\n";

#[test]
fn relative_paths_resolve_against_the_scenario_folder() {
    let track = circle();
    let read = files(&[
        ("races/../tracks/c.csv", &track),
        ("races/../agents/p.toml", "controller = \"nmpc\""),
    ]);
    let s = parse_scenario(Path::new("races/s.toml"), SCENARIO, read).unwrap();
    assert_eq!(s.track_path, Path::new("races/../tracks/c.csv"));
    assert_eq!(s.cars[0].profile_path, Path::new("races/../agents/p.toml"));
    assert_eq!(s.name, "s");
    // No [nmpc] table: the paper preset as it is.
    assert_eq!(
        s.cars[0].profile.controller,
        ControllerConfig::Nmpc(NmpcTuning::preset(Preset::Paper))
    );
    assert_eq!(s.cars[0].profile.name, "p");
}

#[test]
fn a_file_that_cannot_be_read_is_reported_at_the_key_naming_it() {
    let read = |_: &Path| -> io::Result<String> { Err(io::ErrorKind::PermissionDenied.into()) };
    let e = parse_scenario(Path::new("s.toml"), SCENARIO, read).unwrap_err().to_string();
    assert!(e.starts_with("s.toml:1:9: track: cannot read \"../tracks/c.csv\""), "{e}");
}

#[test]
fn a_missing_scenario_file_names_itself() {
    let e = load_scenario(Path::new("no/such/scenario.toml")).unwrap_err();
    assert!(matches!(e, ConfigError::Read { .. }));
    assert!(e.location().is_none());
    assert!(e.to_string().starts_with("no/such/scenario.toml: cannot read the file"), "{e}");
}

#[test]
fn a_profile_alone_is_checked_without_ts() {
    // A solve budget is only meaningful against a control period, which a profile lacks.
    let p =
        parse_profile(Path::new("p.toml"), "controller = \"nmpc\"\n[nmpc]\ntime_budget_s = 0.05\n");
    assert_eq!(p.unwrap().controller.preset(), Some(Preset::Paper));
}

#[test]
fn profile_errors_name_the_profile_field() {
    let e = parse_profile(
        Path::new("p.toml"),
        "controller = \"pure-pursuit\"\n[pure_pursuit]\nlookahead = 2\n",
    )
    .unwrap_err()
    .to_string();
    assert!(e.starts_with("p.toml:3:1: pure_pursuit.lookahead: unknown field"), "{e}");
    let e = parse_profile(Path::new("p.toml"), "controller = \"nmpc\"\n[nmpc]\nvx_max = 0.5\n")
        .unwrap_err()
        .to_string();
    // vx_min is not written: the error falls back to the [nmpc] header.
    assert!(e.starts_with("p.toml:2:1: nmpc.vx_min: vx_min must be below vx_max"), "{e}");
    let e = parse_profile(Path::new("p.toml"), "name = \"\"\ncontroller = \"nmpc\"\n").unwrap_err();
    assert!(e.to_string().starts_with("p.toml:1:8: name: must not be empty"), "{e}");
}

#[test]
fn a_missing_required_key_in_a_profile_is_named() {
    let e = parse_profile(Path::new("p.toml"), "name = \"x\"\n").unwrap_err().to_string();
    assert!(e.contains("controller: missing field `controller`"), "{e}");
}
