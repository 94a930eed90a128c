//! Races over Zenoh between real processes on loopback (release mode: `cargo test --release`):
//! a `pitwall server` and `pitwall agent`s (or the one-command `pitwall race`), each on a free
//! port, multicast scouting off. Every wait is bounded; readiness comes from signals (the
//! server's ready line, a queryable's matching status, a process's stderr closing), never
//! from sleeping. Races are short: one lap of the paper's track 1, or a few seconds.

use std::time::Instant;

use pitwall::agent::{self, AgentError};
use pitwall::net::{self, free_loopback_port, loopback_endpoint, Mode, NetArgs};
use pitwall::proto::{self, keys, CarId, RaceId};
use pitwall::race::run_in_process;
use pitwall::scenario::load_scenario;
use serde_json::Value;

use crate::support::procs::{
    agent, json, race_args, repo, scenario, server, server_on, standing as car, Proc, LIMIT,
};
use crate::support::shared;

const THREE: [(&str, &str); 3] =
    [("paper", "nmpc-paper.toml"), ("strict", "nmpc-strict.toml"), ("pp", "pure-pursuit.toml")];

fn board(results: &Value) -> &Vec<Value> {
    results["leaderboard"].as_array().expect("a leaderboard")
}

/// Every car finished, or retired with a reason.
fn everyone_accounted_for(results: &Value) {
    assert_eq!(results["aborted"], false, "{results}");
    assert!(!results["over"].is_null(), "{results}");
    for s in board(results) {
        let ok = s["status"] == "finished" || (s["status"] == "retired" && s["reason"].is_string());
        assert!(ok, "{s}");
    }
}

#[test]
fn a_server_and_three_agent_processes_race_one_lap_to_the_finish_in_lockstep() {
    let _turn = shared();
    let tmp = tempfile::tempdir().unwrap();
    let path = scenario(tmp.path(), "lockstep-three", "laps = 1\ntime_limit_s = 60", &THREE);
    let (race, out) = ("lockstep-three", tmp.path().join("run"));
    let endpoint = loopback_endpoint(free_loopback_port().unwrap());
    let mut srv = server(&path, race, &out, &endpoint, &[]);
    let mut agents: Vec<Proc> =
        THREE.iter().map(|(car, profile)| agent(race, car, profile, &endpoint, &[])).collect();
    srv.succeeds();
    for a in &mut agents {
        a.succeeds();
    }

    let results = json(&out.join("results.json"));
    everyone_accounted_for(&results);
    assert_eq!(results["clock"], "lockstep");
    assert_eq!(results["over"], "no_car_running", "all three finish one lap: {results}");
    for s in board(&results) {
        assert_eq!(
            (s["missed_ticks"].as_u64(), s["late_ticks"].as_u64()),
            (Some(0), Some(0)),
            "{s}"
        );
    }
    // Every command went through the desk, none was dropped.
    let wire = json(&out.join("wire.json"));
    for c in wire["cars"].as_array().unwrap() {
        assert!(c["accepted"].as_u64().unwrap() > 0, "{c}");
        for k in ["malformed", "wrong_version", "bad_proof", "out_of_range"] {
            assert_eq!(c[k], 0, "{k}: {c}");
        }
    }
    let stdout = srv.stdout();
    assert!(stdout.contains("# Race lockstep-three") && stdout.contains("| paper |"), "{stdout}");
}

#[test]
fn lockstep_races_repeat_to_the_same_digest_which_is_the_in_process_digest() {
    let _turn = shared();
    let tmp = tempfile::tempdir().unwrap();
    let path = scenario(tmp.path(), "twice", "laps = 1\ntime_limit_s = 60", &THREE);
    let mut digests = Vec::new();
    for n in 1..=2 {
        let out = tmp.path().join(format!("run{n}"));
        let args = race_args(&path, &out, &[]);
        let mut race = Proc::spawn(&format!("pitwall race #{n}"), &args);
        race.succeeds();
        let stdout = race.stdout();
        assert!(stdout.contains("run folder:") && stdout.contains("## Leaderboard"), "{stdout}");
        let results = json(&out.join("results.json"));
        everyone_accounted_for(&results);
        assert_eq!(results["over"], "no_car_running");
        digests.push(results["digest"].as_str().unwrap().to_owned());
    }
    assert_eq!(digests[0], digests[1], "same scenario, same seed, same race");

    // The in-process race drives the same Session with the same controllers: same bytes.
    let s = load_scenario(&path).unwrap();
    let r = run_in_process(&s, "twice-in-process", &tmp.path().join("run3"), |_| {}).unwrap();
    assert_eq!(r.results.digest, digests[0], "networked lockstep equals in-process lockstep");
}

/// `pitwall race --agent-processes 2` with three cars: one agent process drives the first
/// car, another the other two (its steps run on one thread per core; a single car steps on
/// the agent's own task). Either way, the race is the in-process race. The two cars of the
/// second process have pitwall credentials, which the launcher hands that process together.
#[test]
fn pitwall_race_with_two_agent_processes_for_three_cars_is_the_in_process_race() {
    let _turn = shared();
    let tmp = tempfile::tempdir().unwrap();
    let path = scenario(tmp.path(), "shared", "laps = 1\ntime_limit_s = 60", &THREE);
    let mut text = std::fs::read_to_string(&path).unwrap();
    for (car, _) in &THREE[1..] {
        let id = format!("id = \"{car}\"\n");
        text = text.replacen(&id, &format!("{id}credential = \"cred-{car}\"\n"), 1);
    }
    std::fs::write(&path, text).unwrap();
    let out = tmp.path().join("run");
    let args = race_args(&path, &out, &["--agent-processes", "2"]);
    let mut race = Proc::spawn("pitwall race --agent-processes 2", &args);
    race.succeeds();
    let log = race.log();
    assert!(
        log.contains("2 agent process(es) started for 3 car(s)"),
        "the launcher's line names the layout:\n{log}"
    );
    let (first, rest) = (THREE[0].0, format!("{},{}", THREE[1].0, THREE[2].0));
    for prefix in [format!("[{first}] "), format!("[{rest}] ")] {
        assert!(log.contains(&prefix), "no lines from the agent of {prefix}:\n{log}");
    }
    let results = json(&out.join("results.json"));
    everyone_accounted_for(&results);
    assert_eq!(results["over"], "no_car_running", "{results}");
    for s in board(&results) {
        assert_eq!(s["missed_ticks"].as_u64(), Some(0), "{s}");
        assert_eq!(s["status"], "finished", "every car joined and finished: {s}");
    }
    let s = load_scenario(&path).unwrap();
    assert!(s.cars[1].credential.is_some() && s.cars[2].credential.is_some());
    let r =
        run_in_process(&s, "shared-in-process", &tmp.path().join("in-process"), |_| {}).unwrap();
    assert_eq!(
        results["digest"],
        r.results.digest.as_str(),
        "two agent processes equal in-process"
    );
}

/// More cars than a 2-core machine's threads: the agent's threads take the cars in turn, and
/// the race is still the in-process one.
#[test]
fn one_agent_process_drives_three_cars_to_the_in_process_digest() {
    let _turn = shared();
    let tmp = tempfile::tempdir().unwrap();
    let path = scenario(tmp.path(), "all-in-one", "laps = 1\ntime_limit_s = 60", &THREE);
    let (race, out) = ("all-in-one", tmp.path().join("run"));
    let endpoint = loopback_endpoint(free_loopback_port().unwrap());
    let mut srv = server(&path, race, &out, &endpoint, &[]);
    let profiles: Vec<String> = THREE.iter().map(|c| repo(&format!("agents/{}", c.1))).collect();
    let mut extra = Vec::new();
    for (c, p) in THREE.iter().zip(&profiles).skip(1) {
        extra.extend(["--car", c.0, "--profile", p.as_str()]);
    }
    let mut all = agent(race, THREE[0].0, THREE[0].1, &endpoint, &extra);
    srv.succeeds();
    all.succeeds();
    let results = json(&out.join("results.json"));
    everyone_accounted_for(&results);
    assert_eq!(results["over"], "no_car_running", "{results}");
    let s = load_scenario(&path).unwrap();
    let r = run_in_process(&s, "all-in-one-in-process", &tmp.path().join("in-process"), |_| {})
        .unwrap();
    assert_eq!(
        results["digest"],
        r.results.digest.as_str(),
        "three cars in one agent equal in-process"
    );
}

#[test]
fn agents_on_the_server_s_second_endpoint_join_the_same_race() {
    let _turn = shared();
    let tmp = tempfile::tempdir().unwrap();
    let cars =
        [("one", "pure-pursuit.toml"), ("two", "pure-pursuit.toml"), ("three", "nmpc-paper.toml")];
    let path = scenario(tmp.path(), "two-doors", "time_limit_s = 5", &cars);
    let (race, out) = ("two-doors", tmp.path().join("run"));
    let first = loopback_endpoint(free_loopback_port().unwrap());
    let second = loopback_endpoint(free_loopback_port().unwrap());
    let mut srv = server_on(&path, race, &out, &[&first, &second], &[]);
    // Two cars through the second endpoint, one through the first: all meet in one race.
    let mut agents = vec![
        agent(race, "one", "pure-pursuit.toml", &second, &[]),
        agent(race, "two", "pure-pursuit.toml", &second, &[]),
        agent(race, "three", "nmpc-paper.toml", &first, &[]),
    ];
    srv.succeeds();
    for a in &mut agents {
        a.succeeds();
    }
    let results = json(&out.join("results.json"));
    assert_eq!(
        (results["aborted"].as_bool(), results["over"].as_str()),
        (Some(false), Some("time_limit"))
    );
    for id in ["one", "two", "three"] {
        let s = car(&results, id);
        assert_eq!(
            (s["status"].as_str(), s["missed_ticks"].as_u64()),
            (Some("running"), Some(0)),
            "{s}"
        );
        assert!(s["progress_m"].as_f64().unwrap() > 1.0, "{s}");
    }
}

#[tokio::test(flavor = "multi_thread")]
async fn joins_for_an_unknown_car_or_a_taken_car_are_refused_with_their_reasons() {
    let _turn = shared();
    let tmp = tempfile::tempdir().unwrap();
    let cars = [("a", "pure-pursuit.toml"), ("b", "pure-pursuit.toml")];
    let path = scenario(tmp.path(), "doorman", "time_limit_s = 5", &cars);
    let text = std::fs::read_to_string(&path).unwrap();
    let text = text.replacen("id = \"b\"\n", "id = \"b\"\ncredential = \"s3cret\"\n", 1);
    std::fs::write(&path, text).unwrap();
    let (race, out) = ("doorman", tmp.path().join("run"));
    let port = free_loopback_port().unwrap();
    // Nobody holds a token: after the join timeout both cars are retired and the race ends.
    let mut srv = server(&path, race, &out, &loopback_endpoint(port), &["--join-timeout-s", "6"]);

    let config = NetArgs::loopback_client(port).config(Mode::Client).unwrap();
    let session = net::open_with_retry(config, Instant::now() + LIMIT).await.unwrap();
    let r = RaceId::new(race).unwrap();
    let info = agent::race_info(&session, &r, Instant::now() + LIMIT).await.unwrap();
    assert_eq!(info.cars.len(), 2);
    assert!(info.track.csv.lines().count() > 1000, "the track travels with the info");
    let id = |s: &str| CarId::new(s).unwrap();
    let refused = |r: Result<String, AgentError>| match r {
        Err(AgentError::Refused { reason, .. }) => reason,
        other => panic!("expected a refusal, got {other:?}"),
    };

    let reason = refused(agent::claim(&session, &r, &id("ghost"), None).await);
    assert!(reason.contains("no car ghost") && reason.contains("a, b"), "{reason}");
    let key = agent::claim(&session, &r, &id("a"), None).await.expect("car a is free");
    let reason = refused(agent::claim(&session, &r, &id("a"), None).await);
    assert!(reason.contains("car a is taken"), "{reason}");
    let reason = refused(agent::claim(&session, &r, &id("b"), Some("guess")).await);
    assert!(reason.contains("wrong credential"), "{reason}");
    agent::claim(&session, &r, &id("b"), Some("s3cret")).await.expect("the right credential");

    // A command with the session key itself as its proof (what protocol v1 sent), and bytes that are no command: dropped and counted. The
    // info query after them, on the same link at the same priority, arrives after them.
    let publisher = session.declare_publisher(keys::cmd(&r, &id("a"))).await.unwrap();
    net::wait_for_subscribers(&publisher, LIMIT).await.unwrap();
    let forged = proto::Command {
        v: proto::Version,
        car: id("a"),
        tick: 0,
        input: [0.5, 0.0],
        stats: proto::SolveStats {
            status: proto::SolveStatus::Converged,
            solve_ms: 1.0,
            inner_iterations: 1,
            outer_iterations: 1,
        },
        proof: key.clone(),
    };
    publisher.put(proto::encode(&forged)).await.unwrap();
    publisher.put(b"{\"v\": 2, \"car\": \"a\", \"tick\": }".to_vec()).await.unwrap();
    let again = agent::race_info(&session, &r, Instant::now() + LIMIT).await.unwrap();
    assert!(again.cars.iter().all(|c| c.taken), "{:?}", again.cars);
    drop(publisher);
    session.close().await.unwrap();

    tokio::task::spawn_blocking(move || srv.succeeds()).await.unwrap();
    let wire = json(&out.join("wire.json"));
    let a = &wire["cars"][0];
    assert_eq!(
        (a["car"].as_str(), a["bad_proof"].as_u64(), a["malformed"].as_u64()),
        (Some("a"), Some(1), Some(1)),
        "{wire}"
    );
    let results = json(&out.join("results.json"));
    for id in ["a", "b"] {
        let s = car(&results, id);
        assert_eq!(
            (s["status"].as_str(), s["reason"].as_str()),
            (Some("retired"), Some("agent_lost")),
            "{s}"
        );
    }
}

/// The test knob: `pitwall agent --extra-compute-ms 50` busy-waits 50 ms in every step, so
/// that agent is deterministically slower than Ts = 33 ms.
#[test]
fn a_slow_agent_in_a_realtime_race_is_counted_late_and_the_race_goes_on() {
    let _turn = shared();
    let tmp = tempfile::tempdir().unwrap();
    let cars = [("quick", "pure-pursuit.toml"), ("slow", "pure-pursuit.toml")];
    let path = scenario(
        tmp.path(),
        "realtime",
        "clock = \"realtime\"\nts = 0.033\ntime_limit_s = 4",
        &cars,
    );
    let (race, out) = ("realtime", tmp.path().join("run"));
    let endpoint = loopback_endpoint(free_loopback_port().unwrap());
    let mut srv = server(&path, race, &out, &endpoint, &[]);
    let mut quick = agent(race, "quick", "pure-pursuit.toml", &endpoint, &[]);
    let mut slow =
        agent(race, "slow", "pure-pursuit.toml", &endpoint, &["--extra-compute-ms", "50"]);
    srv.succeeds();
    quick.succeeds();
    slow.succeeds();

    let results = json(&out.join("results.json"));
    assert_eq!(
        (results["clock"].as_str(), results["over"].as_str()),
        (Some("realtime"), Some("time_limit"))
    );
    let ticks = results["ticks"].as_u64().unwrap();
    let s = car(&results, "slow");
    let late = s["late_ticks"].as_u64().unwrap();
    // At 50 ms a solve, at most every other tick can get a command, and each one is late.
    assert!(late * 5 >= ticks, "slow: {late} late ticks of {ticks}: {s}");
    assert_eq!(s["status"], "running", "the slow car races on: {s}");
    assert!(s["solve_ms"]["mean"].as_f64().unwrap() >= 50.0, "{s}");
    let q = car(&results, "quick");
    assert!(q["late_ticks"].as_u64().unwrap() < late, "{q}");
    assert_eq!(q["status"], "running", "{q}");
    // The leaderboard shows the late ticks too.
    let md = std::fs::read_to_string(out.join("leaderboard.md")).unwrap();
    assert!(md.contains(&format!(" {late} |")), "{md}");
}
