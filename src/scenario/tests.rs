//! The schema on strings, with an in-memory file system: what the corpus in `tests/scenarios`
//! does not pin down (path resolution, read errors, defaults of the profile tables).

use std::collections::HashMap;
use std::io;
use std::path::{Path, PathBuf};

use super::*;
use crate::control::nmpc::tuning::{NmpcTuning, Preset};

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
fn a_follow_the_gap_profile_takes_its_table_and_only_its_own() {
    use crate::control::follow_gap::FollowTheGapTuning;
    use crate::control::profile::ControllerConfig;
    let p = |text: &str| parse_profile(Path::new("p.toml"), text);
    let plain = p("controller = \"follow-the-gap\"\n").unwrap();
    assert_eq!(plain.controller, ControllerConfig::FollowTheGap(FollowTheGapTuning::default()));
    assert_eq!(plain.controller.variant_name(), "follow-the-gap");
    let tuned = p("controller = \"follow-the-gap\"\n[follow_the_gap]\nv_max = 3.0\n").unwrap();
    let want = FollowTheGapTuning { v_max: 3.0, ..Default::default() };
    assert_eq!(tuned.controller, ControllerConfig::FollowTheGap(want));
    let e = p("controller = \"follow-the-gap\"\n[follow_the_gap]\nv_min = 9.0\n").unwrap_err();
    assert!(e.to_string().starts_with("p.toml:3:9: follow_the_gap.v_min: must be <="), "{e}");
    let e = p("controller = \"follow-the-gap\"\n[follow_the_gap]\nbubble = 1\n").unwrap_err();
    assert!(e.to_string().starts_with("p.toml:3:1: follow_the_gap.bubble: unknown field"), "{e}");
    // Another controller's table is refused, and this one's with another controller.
    let e = p("controller = \"follow-the-gap\"\n[pure_pursuit]\n").unwrap_err().to_string();
    assert!(e.starts_with("p.toml:2:1: pure_pursuit: a [pure_pursuit] table is only read"), "{e}");
    let e = p("controller = \"nmpc\"\n[follow_the_gap]\n").unwrap_err().to_string();
    assert!(e.contains("follow_the_gap: a [follow_the_gap] table is only read with controller = \"follow-the-gap\""), "{e}");
}

#[test]
fn a_missing_required_key_in_a_profile_is_named() {
    let e = parse_profile(Path::new("p.toml"), "name = \"x\"\n").unwrap_err().to_string();
    assert!(e.contains("controller: missing field `controller`"), "{e}");
}

#[test]
fn race_keys_default_to_a_lockstep_ghost_race_with_the_worlds_rules() {
    let track = circle();
    let read = files(&[
        ("races/../tracks/c.csv", &track),
        ("races/../agents/p.toml", "controller = \"nmpc\""),
    ]);
    let s = parse_scenario(Path::new("races/s.toml"), SCENARIO, read).unwrap();
    assert_eq!(s.clock, Clock::Lockstep);
    assert_eq!(s.cars[0].credential, None);
    let world = crate::sim::RaceRules::default();
    let rules = s.race_rules();
    assert_eq!(rules.contact, crate::sim::ContactPolicy::Ghost);
    assert_eq!((rules.ts, rules.laps, rules.time_limit_s), (0.033, Some(1), 600.0));
    assert_eq!(
        (rules.grace_s, rules.max_missed_ticks, rules.stuck_after_s),
        (world.grace_s, world.max_missed_ticks, world.stuck_after_s)
    );
    assert_eq!(s.rules.tick_timeout_ms, 2000);
}

#[test]
fn physical_contact_reaches_the_rules_with_its_defaults() {
    use crate::sim::rules::{DEFAULT_FRICTION, DEFAULT_RESTITUTION};
    use crate::sim::ContactPolicy;
    let track = circle();
    let read = files(&[("c.csv", &track), ("p.toml", "controller = \"nmpc\"")]);
    let scenario = |rules: &str| {
        let text = format!(
            "track = \"c.csv\"\n[rules]\ncontact = \"physical\"\n{rules}\n\
             [[cars]]\nid = \"a\"\nprofile = \"p.toml\"\n"
        );
        parse_scenario(Path::new("s.toml"), &text, &read).map(|s| s.race_rules().contact)
    };
    let (restitution, friction) = (DEFAULT_RESTITUTION, DEFAULT_FRICTION);
    let walls = false;
    assert_eq!(scenario("").unwrap(), ContactPolicy::Physical { restitution, friction, walls });
    let set = scenario("restitution = 1.0\nfriction = 0\nwalls = true").unwrap();
    let expect = ContactPolicy::Physical { restitution: 1.0, friction: 0.0, walls: true };
    assert_eq!(set, expect);
    let e = scenario("restitution = -0.1").unwrap_err().to_string();
    assert!(e.contains("s.toml:4:") && e.contains("rules.restitution"), "{e}");
    let e = scenario("friction = inf").unwrap_err().to_string();
    assert!(e.contains("s.toml:4:") && e.contains("rules.friction"), "{e}");
    let e = scenario("contact_threshold_m = 0.1").unwrap_err().to_string();
    assert!(e.contains("rules.contact_threshold_m") && e.contains("\"physical\""), "{e}");
}

#[test]
fn race_keys_reach_the_rules() {
    let track = circle();
    let read = files(&[("c.csv", &track), ("p.toml", "controller = \"nmpc\"")]);
    let text = "track = \"c.csv\"\nclock = \"realtime\"\n[rules]\ncontact = \"retire\"\n\
                grace_s = 0\nmax_missed_ticks = 3\nstuck_after_s = 4.5\ntick_timeout_ms = 50\n\
                [[cars]]\nid = \"a\"\nprofile = \"p.toml\"\ncredential = \"k-1\"\n";
    let s = parse_scenario(Path::new("s.toml"), text, read).unwrap();
    assert_eq!(s.clock, Clock::Realtime);
    let r = s.race_rules();
    let threshold_m = DEFAULT_CONTACT_THRESHOLD_M;
    assert_eq!(r.contact, crate::sim::ContactPolicy::Retire { threshold_m });
    assert_eq!((r.grace_s, r.max_missed_ticks, r.stuck_after_s), (0.0, 3, 4.5));
    assert_eq!(s.rules.tick_timeout_ms, 50);
    let credential = s.cars[0].credential.as_ref().expect("a credential");
    assert_eq!(credential.as_str(), "k-1");
    // Logging a scenario must not print what lets an agent drive a car.
    assert!(!format!("{s:?}").contains("k-1"));
}

#[test]
fn a_stuck_timer_of_zero_is_refused_at_its_key() {
    let track = circle();
    let read = files(&[("c.csv", &track), ("p.toml", "controller = \"nmpc\"")]);
    let text = "track = \"c.csv\"\n[rules]\nstuck_after_s = 0\n[[cars]]\nid = \"a\"\n\
                profile = \"p.toml\"\n";
    let e = parse_scenario(Path::new("s.toml"), text, read).unwrap_err().to_string();
    assert!(e.starts_with("s.toml:3:17: rules.stuck_after_s: must be a finite number"), "{e}");
}

#[test]
fn the_redacted_source_keeps_everything_but_the_credentials() {
    let track = circle();
    let read = files(&[("c.csv", &track), ("p.toml", "controller = \"nmpc\"")]);
    let text = "track = \"c.csv\"\n[[cars]]\nid = \"a\"\nprofile = \"p.toml\"\n\
                credential = \"k-1\"  # the agent's key\n[[cars]]\nid = \"b\"\nprofile = \"p.toml\"\n";
    let s = parse_scenario(Path::new("s.toml"), text, &read).unwrap();
    let out = s.redacted_source();
    assert_eq!(out, text.replace("\"k-1\"", "\"<redacted>\""));
    let inline =
        "track = \"c.csv\"\ncars = [{ id = \"a\", profile = \"p.toml\", credential = \"k-2\" }]\n";
    let s = parse_scenario(Path::new("s.toml"), inline, &read).unwrap();
    assert!(!s.redacted_source().contains("k-2"), "{}", s.redacted_source());
}

#[test]
fn a_progress_weight_without_the_progress_cost_names_its_line() {
    let path = std::path::Path::new("agents/broken.toml");
    let text = "controller = \"nmpc\"\n[nmpc]\npreset = \"strict\"\nq_l = 5.0\n";
    let e = parse_profile(path, text).unwrap_err().to_string();
    assert!(
        e.contains("agents/broken.toml:4:")
            && e.contains("nmpc.q_l")
            && e.contains("cost = \"progress\""),
        "{e}"
    );
    let bad = "controller = \"nmpc\"\n[nmpc]\ncost = \"progress\"\nv_theta_max = -1.0\n";
    let e = parse_profile(path, bad).unwrap_err().to_string();
    assert!(e.contains("agents/broken.toml:4:") && e.contains("nmpc.v_theta_max"), "{e}");
    let good = "controller = \"nmpc\"\n[nmpc]\ncost = \"progress\"\nline = \"centre\"\nq_v = 3.0\n";
    let p = parse_profile(path, good).unwrap();
    match p.controller {
        ControllerConfig::Nmpc(t) => {
            let w = t.progress.expect("progress");
            assert_eq!((w.line, w.q_v), (crate::control::nmpc::tuning::ProgressLine::Centre, 3.0));
        }
        _ => panic!("an NMPC profile"),
    }
}

#[test]
fn another_seed_is_raced_and_recorded_in_the_source() {
    let track = circle();
    let read = files(&[("c.csv", &track), ("p.toml", "controller = \"nmpc\"")]);
    let text =
        "track = \"c.csv\"\nseed = 1 # the seed\n[[cars]]\nid = \"a\"\nprofile = \"p.toml\"\n";
    let s = parse_scenario(Path::new("s.toml"), text, &read).unwrap().with_seed(42);
    assert_eq!(s.seed, 42);
    let again = parse_scenario(Path::new("s.toml"), &s.source, &read).unwrap();
    assert_eq!(again.seed, 42, "{}", s.source);
    let unseeded = "track = \"c.csv\"\n[[cars]]\nid = \"a\"\nprofile = \"p.toml\"\n";
    let s = parse_scenario(Path::new("s.toml"), unseeded, &read).unwrap().with_seed(7);
    assert_eq!(parse_scenario(Path::new("s.toml"), &s.source, &read).unwrap().seed, 7);
}
