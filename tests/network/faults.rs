//! Agent faults in real races (release mode; loopback only, bounded in time): a `pitwall
//! server` and three `pitwall agent` processes race one lap of the paper's track 1 in
//! lockstep, and mid-race one agent, chosen with a seeded generator, is SIGKILLed (its Zenoh
//! session vanishes at once) or SIGSTOPped (frozen: its session goes silent until the lease
//! expires). Every race must finish with its results, the other cars finished, and the faulty
//! car retired by the rule of protocol.md §3.6: the grace after its agent's last sign of life.
//!
//! The kill comes after the server's first progress line (5 s of race time) plus a seeded
//! delay of up to 50 ms of wall time, which spreads it over many ticks: mid-race, whatever the
//! machine's speed (the 20 s of race left take 0.25 s or more at the speed of this project's
//! 2-core machine, where a delay of up to 300 ms once landed after the finish).
//!
//! How the rule is checked, without a threshold a loaded machine could miss. Times are the
//! server's own, from the stamps of its `car X retired (reason)` and `its agent's token is
//! gone` lines, against the instant of the signal:
//! - not before the grace: a loaded machine only delays a retirement, and the victim's last
//!   sign of life precedes the signal by at most a step of its own ([`EARLY_S`]);
//! - counted from the last sign of life, not from the token's end: a frozen agent's token goes
//!   about a lease after the signal, measured in the same race; the retirement must come
//!   before the token's end plus the grace by at least half that measured lease (a grace
//!   counted from the token's end would miss it by as much the other way);
//! - a loose upper bound ([`WALL_MARGIN_S`]) for a retirement that waits for something else.
//!
//! Race time says nothing here: lockstep waits for a held car, so race time stands still
//! between the victim's last command and its retirement, whatever the rule. (In realtime it
//! does not, and the realtime test bounds it.) The grace is 1.5 s and the lease 1 s, so that
//! 20 races take about a minute and a half; the restart test uses the defaults.

mod server_gone;

use std::path::Path;
use std::time::{Duration, Instant};

use pitwall::net::{free_loopback_port, loopback_endpoint};
use pitwall::stats::hash_uniform;

use crate::support::procs::{self, agent, events, json, scenario, server, standing, Proc};
use crate::support::{alone, shared};

const CARS: [(&str, &str); 3] =
    [("a", "nmpc-paper.toml"), ("b", "nmpc-paper.toml"), ("c", "pure-pursuit.toml")];
const GRACE_S: f64 = 1.5;
const LEASE_MS: &str = "1000";
/// What the wall-clock measurement may add to the grace: the server loop's wake-up on a loaded
/// 2-core machine (a fresh-clone CI run saw 0.5 s once). Only a loose bound, for a retirement
/// that waits for something else, such as the default grace; the rule's own checks are the
/// lower bound and the comparison with the lease.
const WALL_MARGIN_S: f64 = 0.9;
/// How long before the signal the victim's last sign of life may be: one step of its own (a
/// few ms for the paper's NMPC), which a loaded machine may stretch.
const EARLY_S: f64 = 0.25;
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
    /// From the signal to the server's retirement line, by the line's stamp (s).
    wall_s: f64,
    /// From the signal to the server's line that the victim's token is gone (s).
    gone_s: f64,
    /// Wall time of the whole race, server start to exit (s).
    total_s: f64,
}

/// The telemetry's race time of `car`'s last command: its last row with a solve time while
/// running (a held car's rows have none).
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

/// The wall-clock time of day (s since midnight, UTC) of a log line's stamp, as the server's
/// log writes it (`2025-01-01T12:34:56.789012Z  WARN ...`); `None` for a line without one.
pub fn stamp(line: &str) -> Option<f64> {
    let t = line.split_whitespace().next()?.split_once('T')?.1.strip_suffix('Z')?;
    let mut f = t.split(':').map(|x| x.parse::<f64>().ok());
    Some(f.next()?? * 3600.0 + f.next()?? * 60.0 + f.next()??)
}

/// The time of day (s since midnight, UTC) now, on the clock the server's stamps use.
pub fn time_of_day() -> f64 {
    let now = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).unwrap();
    now.as_secs_f64() % 86_400.0
}

/// Seconds from `from` to `to`, both times of day, across a midnight if need be.
pub fn since(from: f64, to: f64) -> f64 {
    let d = to - from;
    if d < -43_200.0 {
        d + 86_400.0
    } else {
        d
    }
}

/// The server's stamp of its line that satisfies `pred`, at most `limit` after now.
pub fn stamped(p: &Proc, what: &str, pred: impl Fn(&str) -> bool) -> (f64, String) {
    let (_, line) = p.wait_line(what, pred);
    let t = stamp(&line).unwrap_or_else(|| panic!("{what}: no time stamp in {line:?}"));
    (t, line)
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
    let kill_at = time_of_day();
    agents[k].signal(match fault {
        Fault::Kill => "KILL",
        Fault::Stop => "STOP",
    });
    // The token goes before the retirement (at once for a killed agent, a lease later for a
    // frozen one, which is still before the grace): the lines come in that order.
    let (gone_at, _) = stamped(&srv, &format!("the end of {victim}'s token"), |l| {
        l.contains(&format!("car {victim}: its agent's token is gone"))
    });
    let (retired_at, line) = stamped(&srv, &format!("{victim}'s retirement"), |l| {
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
    let (wall_s, gone_s) = (since(kill_at, retired_at), since(kill_at, gone_at));
    Measured { victim, reason, wall_s, gone_s, total_s }
}

/// How many races [`races`] runs: `PITWALL_FAULT_RACES`, 10 by default. Zero, or anything but
/// a number, is refused: it would turn the fault tests into ones that check nothing.
fn race_count(var: Option<&str>) -> u64 {
    match var {
        None => 10,
        Some(s) => match s.trim().parse::<u64>() {
            Ok(n) if n > 0 => n,
            _ => panic!("PITWALL_FAULT_RACES={s:?}: give a number of races of at least 1"),
        },
    }
}

#[test]
fn the_number_of_fault_races_is_at_least_one() {
    let _turn = shared();
    assert_eq!((race_count(None), race_count(Some("3"))), (10, 3));
    for bad in ["0", "", "ten", "-1"] {
        let refused = std::panic::catch_unwind(|| race_count(Some(bad)));
        assert!(refused.is_err(), "PITWALL_FAULT_RACES={bad:?} was taken");
    }
}

fn races(fault: Fault, first: u64) {
    let count = race_count(std::env::var("PITWALL_FAULT_RACES").ok().as_deref());
    let tmp = tempfile::tempdir().unwrap();
    let path = scenario(tmp.path(), "faults", "laps = 1\ntime_limit_s = 90", &CARS);
    let (mut first_s, mut last_s) = (f64::INFINITY, 0.0f64);
    for n in first..first + count {
        let m = faulty_race(tmp.path(), &path, n, fault);
        eprintln!("{fault:?} race {n}: {m:?}");
        assert!(m.wall_s >= GRACE_S - EARLY_S, "retired before the grace: race {n}: {m:?}");
        assert!(m.wall_s <= GRACE_S + WALL_MARGIN_S, "race {n}: {m:?}");
        if fault == Fault::Stop {
            // The frozen agent's token outlived it by about a lease (at least half of one).
            let lease_s = LEASE_MS.parse::<f64>().unwrap() / 1000.0;
            assert!(m.gone_s >= lease_s / 2.0, "the token went before the lease: {m:?}");
            assert!(
                m.wall_s <= m.gone_s + GRACE_S - m.gone_s / 2.0,
                "retired as if the grace counted from the token's end: race {n}: {m:?}"
            );
        }
        (first_s, last_s) = (first_s.min(m.wall_s), last_s.max(m.wall_s));
    }
    eprintln!(
        "{fault:?}: {count} races; signal→retirement {first_s:.3}–{last_s:.3} s (grace {GRACE_S} s)"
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

/// Realtime, with one agent SIGKILLed and another SIGSTOPped at once: the clock never waits, so
/// the third car drives on; each victim is retired `agent_lost` by the rule, and a held car
/// counts no misses. Race time runs here, and it bounds the rule whatever the machine's load:
/// ticks come at most one every Ts (a server that falls behind starts the period from now),
/// so between the victim's last command, applied at tick c, and the tick before its
/// retirement less than the grace and one Ts of race time can pass; its retirement, at the
/// next tick, is less than the grace and 2 Ts after its last command. A grace counted from the
/// frozen agent's token end, a lease later, would put it a lease beyond (unless the machine
/// were so loaded that race time ran at a third of wall time).
#[test]
fn in_a_realtime_race_killed_and_frozen_agents_cars_are_retired_by_the_grace_and_held() {
    let _alone = alone();
    let tmp = tempfile::tempdir().unwrap();
    let cars = [
        ("quick", "pure-pursuit.toml"),
        ("killed", "pure-pursuit.toml"),
        ("frozen", "pure-pursuit.toml"),
    ];
    let ts = 0.033;
    // No retirement for misses: the frozen car's are counted until its token goes.
    let keys = format!(
        "clock = \"realtime\"\nts = {ts}\ntime_limit_s = 5\n[rules]\nmax_missed_ticks = 1000"
    );
    let path = scenario(tmp.path(), "realtime-fault", &keys, &cars);
    let (race, out) = ("realtime-fault", tmp.path().join("run"));
    let endpoint = loopback_endpoint(free_loopback_port().unwrap());
    let grace = GRACE_S.to_string();
    let mut srv =
        server(&path, race, &out, &endpoint, &["--lost-grace-s", &grace, "--lease-ms", LEASE_MS]);
    let mut agents: Vec<Proc> = cars
        .iter()
        .map(|(car, profile)| agent(race, car, profile, &endpoint, &["--lease-ms", LEASE_MS]))
        .collect();
    srv.wait_line("the start", |l| l.contains("started with 3 of 3 cars"));
    std::thread::sleep(Duration::from_millis(500));
    let kill_at = time_of_day();
    agents[1].signal("KILL");
    agents[2].signal("STOP");
    let mut wall = Vec::new();
    for car in ["killed", "frozen"] {
        let (t, _) = stamped(&srv, &format!("{car}'s retirement"), |l| {
            l.contains(&format!("car {car} retired (agent_lost)"))
        });
        wall.push(since(kill_at, t));
    }
    srv.succeeds();
    agents[1].reap();
    agents[2].signal("CONT");
    let status = agents[2].exit_within(Duration::from_secs(20));
    assert!(status.code().is_some(), "the frozen agent died of a signal: {status}");
    agents[0].succeeds();
    let results = json(&out.join("results.json"));
    assert_eq!(
        (results["aborted"].as_bool(), results["over"].as_str()),
        (Some(false), Some("time_limit"))
    );
    assert_eq!(standing(&results, "quick")["status"], "running");
    let events = events(&out);
    for (car, wall_s) in ["killed", "frozen"].into_iter().zip(wall) {
        let s = standing(&results, car);
        assert_eq!(
            (s["status"].as_str(), s["reason"].as_str()),
            (Some("retired"), Some("agent_lost")),
            "{s}"
        );
        let retired = events
            .iter()
            .find(|e| e["event"] == "retired" && e["car"] == car)
            .unwrap_or_else(|| panic!("no retirement of {car} in events.jsonl"));
        let race_s = retired["t_s"].as_f64().unwrap() - last_command_t(&out, car);
        let silent = (race_s / ts).round() as u64;
        let missed = s["missed_ticks"].as_u64().unwrap();
        eprintln!(
            "realtime: {car} retired {wall_s:.3} s after the signal, {race_s:.3} s of race time \
             ({silent} ticks, {missed} missed) after its last command"
        );
        assert!(wall_s >= GRACE_S - EARLY_S, "{car}: retired before the grace: {wall_s}");
        assert!(race_s < GRACE_S + 2.0 * ts + 1e-6, "{car}: {race_s} s of race time");
        // Held, not missing: the killed agent's token went at once, so at most a few of its
        // silent ticks count; the frozen one's stood about a lease, and its ticks after that
        // count none.
        if car == "killed" {
            assert!(missed * 4 <= silent, "{car}: {missed} of {silent} silent ticks missed");
        } else {
            assert!(missed < silent, "{car}: {missed} of {silent} silent ticks missed");
        }
    }
}

/// The children of `pid` (from `/proc/*/stat`).
fn children_of(pid: u32) -> Vec<u32> {
    let mut out = Vec::new();
    for entry in std::fs::read_dir("/proc").unwrap().flatten() {
        let Some(p) = entry.file_name().to_str().and_then(|s| s.parse::<u32>().ok()) else {
            continue;
        };
        let stat = std::fs::read_to_string(entry.path().join("stat")).unwrap_or_default();
        // pid (comm) state ppid ...: the comm may hold spaces, the rest does not.
        let ppid =
            stat.rsplit_once(')').and_then(|(_, r)| r.split_whitespace().nth(1)?.parse().ok());
        if ppid == Some(pid) {
            out.push(p);
        }
    }
    out
}

/// Whether process `pid` still runs (a zombie does not).
fn runs(pid: u32) -> bool {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).unwrap_or_default();
    stat.rsplit_once(')').is_some_and(|(_, r)| !r.trim_start().starts_with('Z'))
}

/// `pitwall race` SIGKILLed mid-race (as a failing test's cleanup kills it, or the OOM killer)
/// leaves no process behind: its server and agents get SIGTERM when it dies. The race is
/// paced at a tenth of real time, so that an orphaned server would print its first progress
/// line (5 s of race time), and die of the closed pipe, only 50 s after the start: well past
/// the 20 s this test waits, however loaded the machine.
#[test]
fn a_sigkilled_pitwall_race_takes_its_server_and_agents_with_it() {
    let _turn = shared();
    let tmp = tempfile::tempdir().unwrap();
    let path = scenario(tmp.path(), "orphans-race", "laps = 3\ntime_limit_s = 120", &CARS);
    let args = procs::race_args(&path, &tmp.path().join("run"), &["--pace", "0.1"]);
    let mut race = Proc::spawn("pitwall race", &args);
    race.wait_line("the start", |l| l.contains("started with 3 of 3 cars"));
    let children = children_of(race.pid());
    assert_eq!(children.len(), 1 + CARS.len(), "a server and an agent a car: {children:?}");
    race.signal("KILL");
    race.reap();
    let deadline = Instant::now() + Duration::from_secs(20);
    let mut left = children.clone();
    while !left.is_empty() && Instant::now() < deadline {
        std::thread::sleep(Duration::from_millis(50));
        left.retain(|&p| runs(p));
    }
    for p in &left {
        let _ = std::process::Command::new("kill").args(["-KILL", &p.to_string()]).status();
    }
    assert!(
        left.is_empty(),
        "still running 20 s after pitwall race died: {left:?} of {children:?}"
    );
}
