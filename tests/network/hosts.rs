//! A race across machines: a server host and agent hosts as network namespaces
//! (`support::netns`), each with its own Zenoh router, joined through misbehaving links
//! (`support::link`) — see `support::deployed`. Skipped, with the reason, where namespaces
//! cannot be made (not root, no `ip`); `.ci/run` runs as root and sets PITWALL_REQUIRE_NETNS=1,
//! which makes the skip a failure.

use std::process::Command;
use std::time::Duration;

use pitwall::race::run_in_process;
use pitwall::scenario::load_scenario;

use crate::support::deployed::{Deployed, Plan};
use crate::support::link::Shape;
use crate::support::netns::hosts_or_skip;
use crate::support::procs::{json, scenario, standing};
use crate::support::shared;

const MS: Duration = Duration::from_millis(1);

/// A host reaches another only through its link: the agent hosts have no route to the server
/// host's address, and the server host none to theirs.
#[test]
fn hosts_reach_each_other_only_through_the_middle() {
    let _turn = shared();
    let Some(hosts) = hosts_or_skip(2) else { return };
    let route = |ns: &str, to: &str| {
        Command::new("ip").args(["-n", ns, "route", "get", to]).output().unwrap().status.success()
    };
    assert!(route(&hosts.ns("a1"), "10.99.1.2"), "a1 reaches its side of the middle");
    assert!(!route(&hosts.ns("a1"), "10.99.0.1"), "a1 has a route to the server host");
    assert!(!route(&hosts.ns("a1"), "10.99.2.1"), "a1 has a route to a2");
    assert!(!route(&hosts.ns("srv"), "10.99.1.1"), "the server host has a route to a1");
    assert!(!route(&hosts.ns("a2"), "8.8.8.8"), "a2 has a route out of the test's namespaces");
    let ns = hosts.ns("a1");
    drop(hosts);
    let list = Command::new("ip").args(["netns", "list"]).output().unwrap();
    assert!(!String::from_utf8_lossy(&list.stdout).contains(&ns), "{ns} left behind");
}

/// Lockstep across three hosts, each link 20 ms ± 5 ms one-way with 1 % loss (each loss a
/// 200 ms retransmission): the same race, to the bit, as the in-process one.
#[test]
fn lockstep_across_three_hosts_over_a_bad_link_is_the_loopback_race() {
    let _turn = shared();
    let Some(hosts) = hosts_or_skip(2) else { return };
    let tmp = tempfile::tempdir().unwrap();
    let cars = [("a", "nmpc-paper.toml"), ("b", "pure-pursuit.toml")];
    let path = scenario(tmp.path(), "hosts", "laps = 1\ntime_limit_s = 60", &cars);
    let out = tmp.path().join("run");
    let shape = Shape { loss: 0.01, rto: 200 * MS, ..Shape::delay_ms(20.0, 5.0) };
    let plan = Plan {
        race: "hosts",
        scenario: &path,
        out: &out,
        cars: &[&cars[..1], &cars[1..]],
        shape,
        lease_ms: 1000,
        server_flags: &[],
        agent_flags: &[],
    };
    let mut race = Deployed::start(hosts, &plan);
    race.finish();
    let results = json(&out.join("results.json"));
    for (car, _) in cars {
        assert_eq!(standing(&results, car)["status"], "finished", "{results}");
    }
    let lost: u64 = race.links.iter().map(|l| l.up().lost + l.down().lost).sum();
    let chunks: u64 = race.links.iter().map(|l| l.up().chunks + l.down().chunks).sum();
    eprintln!("the links carried {chunks} chunks, {lost} of them lost and retransmitted");
    assert!(lost > 0 && chunks > 1000, "the links were exercised: {lost} of {chunks}");
    let s = load_scenario(&path).unwrap();
    let r = run_in_process(&s, "hosts-in-process", &tmp.path().join("in-process"), |_| {}).unwrap();
    assert_eq!(results["digest"], r.results.digest.as_str(), "across hosts equals in-process");
}

/// The longest gap (race time, s) between two commands of `car` applied while it was running:
/// a cut's length plus the time from the heal to driving again.
fn longest_gap(run: &std::path::Path, car: &str) -> f64 {
    let text = std::fs::read_to_string(run.join("telemetry.csv")).expect("telemetry.csv");
    let mut times = Vec::new();
    for row in text.lines().skip(1) {
        let f: Vec<&str> = row.split(',').collect();
        if f[2] == car && !f[11].is_empty() && f[15] == "running" {
            times.push(f[1].parse::<f64>().unwrap());
        }
    }
    times.windows(2).map(|w| w[1] - w[0]).fold(0.0, f64::max)
}

/// A realtime race across three hosts with a 2 s lost grace and a lease of `lease_ms`; 5 s
/// into it, agent host a1 is cut off for `cut`. Returns car a's status and reason, and the longest gap in its commands.
fn partitioned(n: u32, cut: Duration, lease_ms: u64) -> Option<(String, String, f64)> {
    let hosts = hosts_or_skip(2)?;
    let tmp = tempfile::tempdir().unwrap();
    let cars = [("a", "nmpc-paper.toml"), ("b", "pure-pursuit.toml")];
    let keys = "clock = \"realtime\"\nlaps = 1\ntime_limit_s = 40";
    let path = scenario(tmp.path(), "cut", keys, &cars);
    let out = tmp.path().join("run");
    let race = format!("cut-{n}");
    let plan = Plan {
        race: &race,
        scenario: &path,
        out: &out,
        cars: &[&cars[..1], &cars[1..]],
        shape: Shape::delay_ms(2.0, 0.0),
        lease_ms,
        server_flags: &["--lost-grace-s", "2"],
        agent_flags: &[],
    };
    let mut d = Deployed::start(hosts, &plan);
    d.server.wait_line("the start", |l| l.contains("started with 2 of 2 cars"));
    d.server.wait_line("the first progress line", |l| l.contains("] leader "));
    d.cut(1, cut);
    d.finish();
    let results = json(&out.join("results.json"));
    assert_eq!(results["aborted"], false, "{results}");
    assert_eq!(standing(&results, "b")["status"], "finished", "b drives on: {results}");
    // The run folder reads back whole: the report is written from it alone.
    let report = Command::new(env!("CARGO_BIN_EXE_pitwall"))
        .args(["report", &out.display().to_string(), "--no-db"])
        .output()
        .unwrap();
    assert!(report.status.success(), "{}", String::from_utf8_lossy(&report.stderr));
    let a = standing(&results, "a");
    let status = a["status"].as_str().unwrap().to_owned();
    let reason = a["reason"].as_str().unwrap_or("").to_owned();
    Some((status, reason, longest_gap(&out, "a")))
}

/// How many races each partition trial runs: 1, or `PITWALL_PARTITION_RUNS`.
fn runs() -> u32 {
    std::env::var("PITWALL_PARTITION_RUNS").ok().and_then(|v| v.parse().ok()).unwrap_or(1)
}

/// Cut for 0.5 s, less than the lease and the grace: the car drives on and finishes, its
/// commands back within a few ticks of the heal.
#[test]
fn an_agent_host_cut_for_half_a_second_drives_on() {
    let _turn = crate::support::alone();
    for n in 0..runs() {
        let Some((status, reason, gap)) = partitioned(n, 500 * MS, 1000) else { return };
        eprintln!("cut 0.5 s, run {n}: a {status} {reason}; longest gap {gap:.3} s");
        assert_eq!(status, "finished", "{reason}");
        assert!((0.45..1.5).contains(&gap), "gap {gap:.3} s for a 0.5 s cut");
    }
}

/// Cut for 3 s, beyond the 2 s grace: the car is retired `agent_lost`, the race goes on. The
/// lease is 500 ms here, so that the server holds the car (and counts no missed tick) long
/// before 30 missed ticks (1 s) would retire it `missed_ticks`.
#[test]
fn an_agent_host_cut_beyond_the_grace_is_retired_and_the_race_goes_on() {
    let _turn = crate::support::alone();
    for n in 0..runs() {
        let Some((status, reason, gap)) = partitioned(100 + n, 3000 * MS, 500) else { return };
        eprintln!("cut 3 s, run {n}: a {status} {reason}; longest gap {gap:.3} s");
        assert_eq!((status.as_str(), reason.as_str()), ("retired", "agent_lost"));
    }
}
