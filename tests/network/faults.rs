//! Agent faults in real races (release mode; loopback only, bounded in time): a `pitwall
//! server` and three `pitwall agent` processes race one lap of the paper's track 1 in
//! lockstep, and mid-race one agent, chosen with a seeded generator, is SIGKILLed (its Zenoh
//! session vanishes at once) or SIGSTOPped (frozen: its session goes silent until the lease
//! expires). Every race must finish with its results, the faulty car retired within the
//! grace — in wall time and in race time — and the other cars finished.
//!
//! The kill comes after the server's first progress line (5 s of race time) plus a seeded
//! delay of up to 50 ms of wall time, which spreads it over many ticks: mid-race, whatever the
//! machine's speed (the 20 s of race left take 0.25 s or more at the speed of this project's
//! 2-core machine, where a delay of up to 300 ms once landed after the finish). The retirement
//! is timed by the server's `car X retired (reason)` line. The grace is 1 s and the lease
//! 500 ms here, so that 20 races take about a minute; the restart test uses the defaults.

mod server_gone;

use std::path::Path;
use std::time::{Duration, Instant};

use pitwall::net::{free_loopback_port, loopback_endpoint};
use pitwall::stats::hash_uniform;

use crate::support::procs::{self, agent, events, json, scenario, server, standing, Proc};
use crate::support::{alone, shared};

const CARS: [(&str, &str); 3] =
    [("a", "nmpc-paper.toml"), ("b", "nmpc-paper.toml"), ("c", "pure-pursuit.toml")];
const GRACE_S: f64 = 1.0;
const LEASE_MS: &str = "500";
/// What the wall-clock measurement may add to the grace: the server loop's wake-up, the
/// line's trip through a pipe, a loaded 2-core machine (a fresh-clone CI run saw 1.505 s
/// once). The exact check is the race-time one; this bound only catches a retirement that
/// waits for something else, such as a whole lease more or the default grace.
const WALL_MARGIN_S: f64 = 0.9;
const SEED: u64 = 0x7a17;

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Fault {
    Kill,
    Stop,
}

/// What one faulty race measured (printed with `--nocapture`).
#[derive(Debug)]
#[allow(dead_code)]
struct Measured {
    victim: &'static str,
    reason: String,
    /// Wall time from the signal to the server's retirement line (s).
    wall_s: f64,
    /// Race time from the victim's last command to its retirement (s).
    race_s: f64,
    /// Wall time of the whole race, server start to exit (s).
    total_s: f64,
}

/// The telemetry's race time of the victim's last command: its last row with a solve time
/// while running.
fn last_command_t(run: &Path, car: &str) -> f64 {
    let text = std::fs::read_to_string(run.join("telemetry.csv")).expect("telemetry.csv");
    let mut last = None;
    for row in text.lines().skip(1) {
        let f: Vec<&str> = row.split(',').collect();
        if f[2] == car && !f[11].is_empty() && f[15] == "running" {
            last = Some(f[1].parse::<f64>().unwrap());
        }
    }
    last.unwrap_or_else(|| panic!("{car} sent no command"))
}

fn faulty_race(dir: &Path, path: &Path, n: u64, fault: Fault) -> Measured {
    let started = Instant::now();
    let race = format!("fault-{n}");
    let out = dir.join(format!("run-{n}"));
    let endpoint = loopback_endpoint(free_loopback_port().unwrap());
    let grace = GRACE_S.to_string();
    let mut srv =
        server(path, &race, &out, &endpoint, &["--lost-grace-s", &grace, "--lease-ms", LEASE_MS]);
    let mut agents: Vec<Proc> = CARS
        .iter()
        .map(|(car, profile)| agent(&race, car, profile, &endpoint, &["--lease-ms", LEASE_MS]))
        .collect();
    srv.wait_line("the start", |l| l.contains("started with 3 of 3 cars"));
    srv.wait_line("the first progress line", |l| l.contains("] leader "));
    let k = (hash_uniform(SEED, n, 0) * CARS.len() as f64) as usize;
    let victim = CARS[k].0;
    std::thread::sleep(Duration::from_secs_f64(0.05 * hash_uniform(SEED, n, 1)));
    let kill_at = Instant::now();
    agents[k].signal(match fault {
        Fault::Kill => "KILL",
        Fault::Stop => "STOP",
    });
    let (retired_at, line) = srv.wait_line(&format!("{victim}'s retirement"), |l| {
        l.contains(&format!("car {victim} retired"))
    });
    srv.succeeds();
    let total_s = started.elapsed().as_secs_f64();
    match fault {
        Fault::Kill => {
            agents[k].reap();
        }
        Fault::Stop => {
            // Woken after the race, the frozen agent finds no server and leaves by itself.
            agents[k].signal("CONT");
            let status = agents[k].exit_within(Duration::from_secs(20));
            assert!(status.code().is_some(), "{victim} died of a signal: {status}");
        }
    }
    for (i, a) in agents.iter_mut().enumerate() {
        if i != k {
            a.succeeds();
        }
    }

    let results = json(&out.join("results.json"));
    assert_eq!(results["aborted"], false, "race {n}: {results}");
    let s = standing(&results, victim);
    assert_eq!(s["status"], "retired", "race {n}: {s}");
    let reason = s["reason"].as_str().unwrap().to_owned();
    assert!(reason == "agent_lost" || reason == "missed_ticks", "race {n}: {s}");
    assert!(line.contains(&reason), "race {n}: {line}");
    for (car, _) in CARS.iter().filter(|(c, _)| *c != victim) {
        assert_eq!(standing(&results, car)["status"], "finished", "race {n}: {results}");
    }
    let retired = events(&out)
        .into_iter()
        .find(|e| e["event"] == "retired" && e["car"] == victim)
        .unwrap_or_else(|| panic!("race {n}: no retirement of {victim} in events.jsonl"));
    assert_eq!(retired["reason"], reason.as_str());
    let race_s = retired["t_s"].as_f64().unwrap() - last_command_t(&out, victim);
    let wall_s = retired_at.duration_since(kill_at).as_secs_f64();
    Measured { victim, reason, wall_s, race_s, total_s }
}

fn races(fault: Fault, first: u64) {
    let count: u64 =
        std::env::var("PITWALL_FAULT_RACES").ok().and_then(|s| s.parse().ok()).unwrap_or(10);
    let tmp = tempfile::tempdir().unwrap();
    let path = scenario(tmp.path(), "faults", "laps = 1\ntime_limit_s = 90", &CARS);
    let mut worst = (0.0f64, 0.0f64);
    for n in first..first + count {
        let m = faulty_race(tmp.path(), &path, n, fault);
        eprintln!("{fault:?} race {n}: {m:?}");
        assert!(m.wall_s <= GRACE_S + WALL_MARGIN_S, "race {n}: {m:?}");
        assert!(m.race_s <= GRACE_S + 1e-6, "race {n}: {m:?}");
        worst = (worst.0.max(m.wall_s), worst.1.max(m.race_s));
    }
    eprintln!(
        "{fault:?}: {count} races; worst signal→retirement {:.3} s wall, {:.3} s race time",
        worst.0, worst.1
    );
}

#[test]
fn ten_races_with_a_sigkilled_agent_finish_and_retire_it_within_the_grace() {
    let _alone = alone();
    races(Fault::Kill, 0);
}

#[test]
fn ten_races_with_a_sigstopped_agent_finish_and_retire_it_within_the_grace() {
    let _alone = alone();
    races(Fault::Stop, 100);
}

/// The defaults (grace 2 s, lease 1 s): an agent SIGKILLed and started again at once takes its
/// car back before the grace ends and drives it to the finish, without a missed tick (the
/// clock waits for the held car, then gives the new agent a whole timeout).
#[test]
fn an_agent_restarted_within_the_grace_reclaims_its_car_and_finishes() {
    let _alone = alone();
    let tmp = tempfile::tempdir().unwrap();
    let path = scenario(tmp.path(), "restart", "laps = 1\ntime_limit_s = 90", &CARS);
    let (race, out) = ("restart", tmp.path().join("run"));
    let endpoint = loopback_endpoint(free_loopback_port().unwrap());
    let mut srv = server(&path, race, &out, &endpoint, &[]);
    let mut agents: Vec<Proc> =
        CARS.iter().map(|(car, profile)| agent(race, car, profile, &endpoint, &[])).collect();
    srv.wait_line("the start", |l| l.contains("started with 3 of 3 cars"));
    srv.wait_line("the first progress line", |l| l.contains("] leader "));
    let killed_at = Instant::now();
    agents[0].signal("KILL");
    agents[0].reap();
    let (car, profile) = CARS[0];
    let mut again = agent(race, car, profile, &endpoint, &[]);
    srv.succeeds();
    eprintln!("restart: race over {:.3} s after the kill", killed_at.elapsed().as_secs_f64());
    again.succeeds();
    for a in &mut agents[1..] {
        a.succeeds();
    }
    let results = json(&out.join("results.json"));
    assert_eq!(results["aborted"], false, "{results}");
    for (c, _) in CARS {
        let s = standing(&results, c);
        assert_eq!(
            (s["status"].as_str(), s["missed_ticks"].as_u64()),
            (Some("finished"), Some(0)),
            "{s}"
        );
    }
    assert!(!events(&out).iter().any(|e| e["event"] == "retired"), "no retirement");
}

/// The claim behind a restart, step by step on the wire: a second session takes over the car
/// once the first one's token is gone, with a new session key, and the old key proves
/// nothing any more. (One car of two has no agent: the race stays on its grid meanwhile.)
#[tokio::test(flavor = "multi_thread")]
async fn a_reclaimed_car_gets_a_new_session_key_and_the_old_one_stops_working() {
    use pitwall::agent;
    use pitwall::net::{self, Mode, NetArgs};
    use pitwall::proto::{self, keys, CarId, RaceId};

    let _turn = shared();
    let tmp = tempfile::tempdir().unwrap();
    let cars = [("a", "pure-pursuit.toml"), ("b", "pure-pursuit.toml")];
    let path = scenario(tmp.path(), "reclaim", "time_limit_s = 5", &cars);
    let (race, out) = ("reclaim", tmp.path().join("run"));
    let port = free_loopback_port().unwrap();
    let endpoint = loopback_endpoint(port);
    let srv = server(&path, race, &out, &endpoint, &["--join-timeout-s", "5"]);
    let (r, a) = (RaceId::new(race).unwrap(), CarId::new("a").unwrap());
    let limit = procs::LIMIT;
    let open = || async {
        let config = NetArgs::loopback_client(port).config(Mode::Client).unwrap();
        net::open_with_retry(config, Instant::now() + limit).await.unwrap()
    };
    let command = |key: &str| {
        let mut c = proto::Command {
            v: proto::Version,
            car: a.clone(),
            tick: 0,
            input: [0.5, 0.0],
            stats: proto::SolveStats {
                status: proto::SolveStatus::Converged,
                solve_ms: 1.0,
                inner_iterations: 1,
                outer_iterations: 1,
            },
            proof: String::new(),
        };
        proto::proof::seal(&mut c, key, &r);
        proto::encode(&c)
    };

    let first = open().await;
    agent::race_info(&first, &r, Instant::now() + limit).await.unwrap();
    let old = agent::claim(&first, &r, &a, None).await.unwrap();
    let token = first.liveliness().declare_token(keys::agent_token(&r, &a)).await.unwrap();
    let p = first.declare_publisher(keys::cmd(&r, &a)).await.unwrap();
    net::wait_for_subscribers(&p, limit).await.unwrap();
    p.put(command(&old)).await.unwrap();
    drop((p, token));
    first.close().await.unwrap();

    let second = open().await;
    agent::race_info(&second, &r, Instant::now() + limit).await.unwrap();
    let new = agent::claim_retrying(&second, &r, &a, None, Instant::now() + limit).await.unwrap();
    assert_ne!(new, old);
    let p = second.declare_publisher(keys::cmd(&r, &a)).await.unwrap();
    net::wait_for_subscribers(&p, limit).await.unwrap();
    p.put(command(&old)).await.unwrap();
    p.put(command(&new)).await.unwrap();
    // Answered after the commands (same link, same priority): they are in when it is.
    agent::race_info(&second, &r, Instant::now() + limit).await.unwrap();
    drop(p);
    second.close().await.unwrap();

    let mut srv = srv;
    tokio::task::spawn_blocking(move || srv.succeeds()).await.unwrap();
    let wire = json(&out.join("wire.json"));
    let w = &wire["cars"][0];
    assert_eq!(
        (w["car"].as_str(), w["accepted"].as_u64(), w["bad_proof"].as_u64()),
        (Some("a"), Some(2), Some(1)),
        "{wire}"
    );
}

/// Realtime: the clock never waits, so the other car drives on at once; the killed car is
/// held (no missed ticks counted) and retired within the grace.
#[test]
fn in_a_realtime_race_a_sigkilled_agent_s_car_is_retired_within_the_grace() {
    let _alone = alone();
    let tmp = tempfile::tempdir().unwrap();
    let cars = [("quick", "pure-pursuit.toml"), ("doomed", "pure-pursuit.toml")];
    let path =
        scenario(tmp.path(), "realtime-fault", "clock = \"realtime\"\ntime_limit_s = 4", &cars);
    let (race, out) = ("realtime-fault", tmp.path().join("run"));
    let endpoint = loopback_endpoint(free_loopback_port().unwrap());
    let grace = GRACE_S.to_string();
    let mut srv =
        server(&path, race, &out, &endpoint, &["--lost-grace-s", &grace, "--lease-ms", LEASE_MS]);
    let mut agents: Vec<Proc> = cars
        .iter()
        .map(|(car, profile)| agent(race, car, profile, &endpoint, &["--lease-ms", LEASE_MS]))
        .collect();
    srv.wait_line("the start", |l| l.contains("started with 2 of 2 cars"));
    std::thread::sleep(Duration::from_millis(500));
    let kill_at = Instant::now();
    agents[1].signal("KILL");
    let (retired_at, _) =
        srv.wait_line("the retirement", |l| l.contains("car doomed retired (agent_lost)"));
    srv.succeeds();
    agents[1].reap();
    agents[0].succeeds();
    let wall_s = retired_at.duration_since(kill_at).as_secs_f64();
    eprintln!("realtime: retired {wall_s:.3} s after the kill");
    assert!(wall_s <= GRACE_S + WALL_MARGIN_S, "{wall_s}");
    let results = json(&out.join("results.json"));
    assert_eq!(
        (results["aborted"].as_bool(), results["over"].as_str()),
        (Some(false), Some("time_limit"))
    );
    let s = standing(&results, "doomed");
    assert_eq!(
        (s["status"].as_str(), s["reason"].as_str()),
        (Some("retired"), Some("agent_lost")),
        "{s}"
    );
    // Held, not missing: at most the ticks between its last command and the token's end.
    assert!(s["missed_ticks"].as_u64().unwrap() <= 3, "{s}");
    assert_eq!(standing(&results, "quick")["status"], "running");
}
