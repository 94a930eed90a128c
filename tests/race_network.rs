//! Races over Zenoh between real processes on loopback (release mode: `cargo test --release`):
//! a `pitwall server` and `pitwall agent`s (or the one-command `pitwall race`), each on a free
//! port, multicast scouting off. Every wait is bounded; readiness comes from signals (the
//! server's ready line, a queryable's matching status, a process's stderr closing), never
//! from sleeping. Races are short: one lap of the paper's track 1, or a few seconds.

use std::io::{BufRead, BufReader, Read};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::sync::mpsc::{self, Receiver, RecvTimeoutError};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use pitwall::agent::{self, AgentError};
use pitwall::net::{self, free_loopback_port, loopback_endpoint, Mode, NetArgs};
use pitwall::proto::{self, keys, CarId, RaceId};
use pitwall::race::run_in_process;
use pitwall::scenario::load_scenario;
use serde_json::Value;

/// Generous: the races take a few seconds, but the test binary shares 2 cores with others.
const LIMIT: Duration = Duration::from_secs(180);

fn repo(rel: &str) -> String {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join(rel)
        .display()
        .to_string()
}

/// A scenario on the paper's track 1 written into `dir`; `cars` are `(id, profile file)`.
fn scenario(dir: &Path, name: &str, keys: &str, cars: &[(&str, &str)]) -> PathBuf {
    let mut text = format!(
        "name = \"{name}\"\ntrack = {:?}\nseed = 7\n{keys}\n",
        repo("tracks/paper-track1.csv")
    );
    for (id, profile) in cars {
        text += &format!(
            "\n[[cars]]\nid = \"{id}\"\nprofile = {:?}\n",
            repo(&format!("agents/{profile}"))
        );
    }
    let path = dir.join(format!("{name}.toml"));
    std::fs::write(&path, text).expect("writing the scenario");
    path
}

const THREE: [(&str, &str); 3] = [
    ("paper", "nmpc-paper.toml"),
    ("strict", "nmpc-strict.toml"),
    ("pp", "pure-pursuit.toml"),
];

/// A child process whose stderr is read line by line (and kept, for failure messages); killed
/// when dropped, so that a failing test leaves no process behind.
struct Proc {
    name: String,
    child: Child,
    lines: Receiver<String>,
    log: Arc<Mutex<String>>,
    stdout: Option<std::thread::JoinHandle<String>>,
}

impl Drop for Proc {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

impl Proc {
    fn spawn(name: &str, args: &[String]) -> Proc {
        let mut child = Command::new(env!("CARGO_BIN_EXE_pitwall"))
            .args(args)
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap_or_else(|e| panic!("starting {name}: {e}"));
        let (tx, lines) = mpsc::channel();
        let log = Arc::new(Mutex::new(String::new()));
        let (err, l) = (child.stderr.take().expect("piped stderr"), log.clone());
        std::thread::spawn(move || {
            for line in BufReader::new(err).lines().map_while(Result::ok) {
                l.lock().unwrap().push_str(&(line.clone() + "\n"));
                let _ = tx.send(line);
            }
        });
        let mut out = child.stdout.take().expect("piped stdout");
        let stdout = Some(std::thread::spawn(move || {
            let mut s = String::new();
            let _ = out.read_to_string(&mut s);
            s
        }));
        Proc {
            name: name.to_owned(),
            child,
            lines,
            log,
            stdout,
        }
    }

    /// Everything the process printed on stdout; call after it exited.
    fn stdout(&mut self) -> String {
        self.stdout
            .take()
            .and_then(|t| t.join().ok())
            .unwrap_or_default()
    }

    fn log(&self) -> String {
        self.log.lock().unwrap().clone()
    }

    /// Waits for a stderr line that satisfies `pred`.
    fn wait_line(&self, what: &str, pred: impl Fn(&str) -> bool) {
        let deadline = Instant::now() + LIMIT;
        loop {
            let left = deadline.saturating_duration_since(Instant::now());
            match self.lines.recv_timeout(left) {
                Ok(line) if pred(&line) => return,
                Ok(_) => continue,
                Err(RecvTimeoutError::Timeout) => {
                    panic!(
                        "{}: no {what} within {LIMIT:?}; stderr:\n{}",
                        self.name,
                        self.log()
                    )
                }
                Err(RecvTimeoutError::Disconnected) => {
                    panic!(
                        "{}: exited before {what}; stderr:\n{}",
                        self.name,
                        self.log()
                    )
                }
            }
        }
    }

    /// Waits for the process to exit: its stderr closing is the signal.
    fn exit(&mut self) -> ExitStatus {
        let deadline = Instant::now() + LIMIT;
        loop {
            let left = deadline.saturating_duration_since(Instant::now());
            match self.lines.recv_timeout(left) {
                Ok(_) => continue,
                Err(RecvTimeoutError::Disconnected) => break,
                Err(RecvTimeoutError::Timeout) => {
                    panic!(
                        "{}: did not exit within {LIMIT:?}; stderr:\n{}",
                        self.name,
                        self.log()
                    )
                }
            }
        }
        self.child.wait().expect("reaping the process")
    }

    fn succeeds(&mut self) {
        let status = self.exit();
        assert!(
            status.success(),
            "{} exited with {status}; stderr:\n{}",
            self.name,
            self.log()
        );
    }
}

fn strings(args: &[&str]) -> Vec<String> {
    args.iter().map(|s| s.to_string()).collect()
}

/// `pitwall server` on `listen`, once it says it is ready.
fn server(scenario: &Path, race: &str, out: &Path, listen: &[String], extra: &[&str]) -> Proc {
    let mut args = strings(&["server", &scenario.display().to_string(), "--race-id", race]);
    args.extend(strings(&[
        "--out",
        &out.display().to_string(),
        "--no-multicast-scouting",
    ]));
    for l in listen {
        args.extend(strings(&["--listen", l]));
    }
    args.extend(strings(extra));
    let p = Proc::spawn("server", &args);
    p.wait_line("ready line", |l| {
        pitwall::server::launch::is_ready_line(l, race)
    });
    p
}

fn agent(race: &str, car: &str, profile: &str, connect: &str, extra: &[&str]) -> Proc {
    let mut args = strings(&["agent", "--race", race, "--car", car, "--profile"]);
    args.extend(strings(&[
        &repo(&format!("agents/{profile}")),
        "--connect",
        connect,
    ]));
    args.extend(strings(&["--no-multicast-scouting"]));
    args.extend(strings(extra));
    Proc::spawn(&format!("agent {car}"), &args)
}

fn json(path: &Path) -> Value {
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    serde_json::from_str(&text).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

fn board(results: &Value) -> &Vec<Value> {
    results["leaderboard"].as_array().expect("a leaderboard")
}

fn car<'a>(results: &'a Value, id: &str) -> &'a Value {
    board(results)
        .iter()
        .find(|s| s["car"] == id)
        .unwrap_or_else(|| panic!("no {id}: {results}"))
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
    let tmp = tempfile::tempdir().unwrap();
    let path = scenario(
        tmp.path(),
        "lockstep-three",
        "laps = 1\ntime_limit_s = 60",
        &THREE,
    );
    let (race, out) = ("lockstep-three", tmp.path().join("run"));
    let endpoint = loopback_endpoint(free_loopback_port().unwrap());
    let mut srv = server(&path, race, &out, std::slice::from_ref(&endpoint), &[]);
    let mut agents: Vec<Proc> = THREE
        .iter()
        .map(|(car, profile)| agent(race, car, profile, &endpoint, &[]))
        .collect();
    srv.succeeds();
    for a in &mut agents {
        a.succeeds();
    }

    let results = json(&out.join("results.json"));
    everyone_accounted_for(&results);
    assert_eq!(results["clock"], "lockstep");
    assert_eq!(
        results["over"], "no_car_running",
        "all three finish one lap: {results}"
    );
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
    assert!(
        stdout.contains("# Race lockstep-three") && stdout.contains("| paper |"),
        "{stdout}"
    );
}

#[test]
fn lockstep_races_repeat_to_the_same_digest_which_is_the_in_process_digest() {
    let tmp = tempfile::tempdir().unwrap();
    let path = scenario(tmp.path(), "twice", "laps = 1\ntime_limit_s = 60", &THREE);
    let mut digests = Vec::new();
    for n in 1..=2 {
        let out = tmp.path().join(format!("run{n}"));
        let args = strings(&[
            "race",
            &path.display().to_string(),
            "--out",
            &out.display().to_string(),
        ]);
        let mut race = Proc::spawn(&format!("pitwall race #{n}"), &args);
        race.succeeds();
        let stdout = race.stdout();
        assert!(
            stdout.contains("run folder:") && stdout.contains("## Leaderboard"),
            "{stdout}"
        );
        let results = json(&out.join("results.json"));
        everyone_accounted_for(&results);
        assert_eq!(results["over"], "no_car_running");
        digests.push(results["digest"].as_str().unwrap().to_owned());
    }
    assert_eq!(
        digests[0], digests[1],
        "same scenario, same seed, same race"
    );

    // The in-process race drives the same Session with the same controllers: same bytes.
    let s = load_scenario(&path).unwrap();
    let r = run_in_process(&s, "twice-in-process", &tmp.path().join("run3"), |_| {}).unwrap();
    assert_eq!(
        r.results.digest, digests[0],
        "networked lockstep equals in-process lockstep"
    );
}

/// `pitwall race --agent-processes 2` with three cars: one agent process drives the first
/// car, another the other two (its steps run on one thread per core; a single car steps on
/// the agent's own task). Either way, the race is the in-process race. The two cars of the
/// second process have pitwall credentials, which the launcher hands that process together.
#[test]
fn pitwall_race_with_two_agent_processes_for_three_cars_is_the_in_process_race() {
    let tmp = tempfile::tempdir().unwrap();
    let path = scenario(tmp.path(), "shared", "laps = 1\ntime_limit_s = 60", &THREE);
    let mut text = std::fs::read_to_string(&path).unwrap();
    for (car, _) in &THREE[1..] {
        let id = format!("id = \"{car}\"\n");
        text = text.replacen(&id, &format!("{id}credential = \"cred-{car}\"\n"), 1);
    }
    std::fs::write(&path, text).unwrap();
    let out = tmp.path().join("run");
    let args = strings(&[
        "race",
        &path.display().to_string(),
        "--out",
        &out.display().to_string(),
        "--agent-processes",
        "2",
    ]);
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
    let r = run_in_process(&s, "shared-in-process", &tmp.path().join("in-process"), |_| {}).unwrap();
    assert_eq!(results["digest"], r.results.digest.as_str(), "two agent processes equal in-process");
}

/// More cars than a 2-core machine's threads: the agent's threads take the cars in turn, and
/// the race is still the in-process one.
#[test]
fn one_agent_process_drives_three_cars_to_the_in_process_digest() {
    let tmp = tempfile::tempdir().unwrap();
    let path = scenario(tmp.path(), "all-in-one", "laps = 1\ntime_limit_s = 60", &THREE);
    let (race, out) = ("all-in-one", tmp.path().join("run"));
    let endpoint = loopback_endpoint(free_loopback_port().unwrap());
    let mut srv = server(&path, race, &out, std::slice::from_ref(&endpoint), &[]);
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
    let r = run_in_process(&s, "all-in-one-in-process", &tmp.path().join("in-process"), |_| {}).unwrap();
    assert_eq!(results["digest"], r.results.digest.as_str(), "three cars in one agent equal in-process");
}

#[test]
fn agents_on_the_server_s_second_endpoint_join_the_same_race() {
    let tmp = tempfile::tempdir().unwrap();
    let cars = [
        ("one", "pure-pursuit.toml"),
        ("two", "pure-pursuit.toml"),
        ("three", "nmpc-paper.toml"),
    ];
    let path = scenario(tmp.path(), "two-doors", "time_limit_s = 5", &cars);
    let (race, out) = ("two-doors", tmp.path().join("run"));
    let first = loopback_endpoint(free_loopback_port().unwrap());
    let second = loopback_endpoint(free_loopback_port().unwrap());
    let mut srv = server(&path, race, &out, &[first.clone(), second.clone()], &[]);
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
    let tmp = tempfile::tempdir().unwrap();
    let cars = [("a", "pure-pursuit.toml"), ("b", "pure-pursuit.toml")];
    let path = scenario(tmp.path(), "doorman", "time_limit_s = 5", &cars);
    let text = std::fs::read_to_string(&path).unwrap();
    let text = text.replacen("id = \"b\"\n", "id = \"b\"\ncredential = \"s3cret\"\n", 1);
    std::fs::write(&path, text).unwrap();
    let (race, out) = ("doorman", tmp.path().join("run"));
    let port = free_loopback_port().unwrap();
    // Nobody holds a token: after the join timeout both cars are retired and the race ends.
    let mut srv = server(
        &path,
        race,
        &out,
        &[loopback_endpoint(port)],
        &["--join-timeout-s", "6"],
    );

    let config = NetArgs::loopback_client(port).config(Mode::Client).unwrap();
    let session = net::open_with_retry(config, Instant::now() + LIMIT)
        .await
        .unwrap();
    let r = RaceId::new(race).unwrap();
    let info = agent::race_info(&session, &r, Instant::now() + LIMIT)
        .await
        .unwrap();
    assert_eq!(info.cars.len(), 2);
    assert!(
        info.track.csv.lines().count() > 1000,
        "the track travels with the info"
    );
    let id = |s: &str| CarId::new(s).unwrap();
    let refused = |r: Result<String, AgentError>| match r {
        Err(AgentError::Refused { reason, .. }) => reason,
        other => panic!("expected a refusal, got {other:?}"),
    };

    let reason = refused(agent::claim(&session, &r, &id("ghost"), None).await);
    assert!(
        reason.contains("no car ghost") && reason.contains("a, b"),
        "{reason}"
    );
    let key = agent::claim(&session, &r, &id("a"), None)
        .await
        .expect("car a is free");
    let reason = refused(agent::claim(&session, &r, &id("a"), None).await);
    assert!(reason.contains("car a is taken"), "{reason}");
    let reason = refused(agent::claim(&session, &r, &id("b"), Some("guess")).await);
    assert!(reason.contains("wrong credential"), "{reason}");
    agent::claim(&session, &r, &id("b"), Some("s3cret"))
        .await
        .expect("the right credential");

    // A command with a forged proof, and bytes that are no command: dropped and counted. The
    // info query after them, on the same link at the same priority, arrives after them.
    let publisher = session
        .declare_publisher(keys::cmd(&r, &id("a")))
        .await
        .unwrap();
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
        proof: format!("{key}x"),
    };
    publisher.put(proto::encode(&forged)).await.unwrap();
    publisher
        .put(b"{\"v\": 1, \"car\": \"a\", \"tick\": }".to_vec())
        .await
        .unwrap();
    let again = agent::race_info(&session, &r, Instant::now() + LIMIT)
        .await
        .unwrap();
    assert!(again.cars.iter().all(|c| c.taken), "{:?}", again.cars);
    drop(publisher);
    session.close().await.unwrap();

    tokio::task::spawn_blocking(move || srv.succeeds())
        .await
        .unwrap();
    let wire = json(&out.join("wire.json"));
    let a = &wire["cars"][0];
    assert_eq!(
        (
            a["car"].as_str(),
            a["bad_proof"].as_u64(),
            a["malformed"].as_u64()
        ),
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
    let tmp = tempfile::tempdir().unwrap();
    let cars = [
        ("quick", "pure-pursuit.toml"),
        ("slow", "pure-pursuit.toml"),
    ];
    let path = scenario(
        tmp.path(),
        "realtime",
        "clock = \"realtime\"\nts = 0.033\ntime_limit_s = 4",
        &cars,
    );
    let (race, out) = ("realtime", tmp.path().join("run"));
    let endpoint = loopback_endpoint(free_loopback_port().unwrap());
    let mut srv = server(&path, race, &out, std::slice::from_ref(&endpoint), &[]);
    let mut quick = agent(race, "quick", "pure-pursuit.toml", &endpoint, &[]);
    let mut slow = agent(
        race,
        "slow",
        "pure-pursuit.toml",
        &endpoint,
        &["--extra-compute-ms", "50"],
    );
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
