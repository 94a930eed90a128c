//! The agents' side of a server fault: the server SIGKILLed mid-race. Agents notice it (no
//! router for 0.75 s), say so and exit with status 3; asked to wait (`--wait-for-server-s`),
//! they join the race of a server started again on the same endpoint. (The server's side, a
//! recoverable partial run folder, is `pitwall report`'s test.)

use std::time::{Duration, Instant};

use pitwall::net::{free_loopback_port, loopback_endpoint};

use crate::support::alone;
use crate::support::procs::{agent, json, scenario, server, standing, Proc};

use super::CARS;

/// Three agents race; the server is SIGKILLed mid-race. Without `--wait-for-server-s` every
/// agent notices within a second or two, says so and exits with status 3.
#[test]
fn agents_exit_with_a_message_when_the_server_dies_mid_race() {
    let _alone = alone();
    let tmp = tempfile::tempdir().unwrap();
    let path = scenario(tmp.path(), "orphans", "laps = 1\ntime_limit_s = 90", &CARS);
    let (race, out) = ("orphans", tmp.path().join("run"));
    let endpoint = loopback_endpoint(free_loopback_port().unwrap());
    let mut srv = server(&path, race, &out, &endpoint, &[]);
    let mut agents: Vec<Proc> =
        CARS.iter().map(|(car, profile)| agent(race, car, profile, &endpoint, &[])).collect();
    srv.wait_line("the first progress line", |l| l.contains("] leader "));
    let killed_at = Instant::now();
    srv.signal("KILL");
    srv.reap();
    for a in &mut agents {
        let status = a.exit_within(Duration::from_secs(10));
        let after = killed_at.elapsed().as_secs_f64();
        assert_eq!(status.code(), Some(3), "{}: {status}; stderr:\n{}", a.name, a.log());
        assert!(a.log().contains("the server is gone before the end of the race"), "{}", a.log());
        eprintln!("{} exited {after:.3} s after the server's kill", a.name);
    }
}

/// The same with `--wait-for-server-s 60`: the agents wait, a new server of the same race
/// comes up on the same endpoint, they join its race and drive it to the finish.
#[test]
fn agents_asked_to_wait_join_the_restarted_server_s_race() {
    let _alone = alone();
    let tmp = tempfile::tempdir().unwrap();
    let path = scenario(tmp.path(), "comeback", "laps = 1\ntime_limit_s = 90", &CARS);
    let race = "comeback";
    let endpoint = loopback_endpoint(free_loopback_port().unwrap());
    let mut srv = server(&path, race, &tmp.path().join("run1"), &endpoint, &[]);
    let wait = ["--wait-for-server-s", "60"];
    let mut agents: Vec<Proc> =
        CARS.iter().map(|(car, profile)| agent(race, car, profile, &endpoint, &wait)).collect();
    srv.wait_line("the first progress line", |l| l.contains("] leader "));
    srv.signal("KILL");
    srv.reap();
    for a in &agents {
        a.wait_line("waiting for the server", |l| l.contains("waiting up to"));
    }
    let out = tmp.path().join("run2");
    let mut srv = server(&path, race, &out, &endpoint, &[]);
    srv.succeeds();
    for a in &mut agents {
        a.succeeds();
    }
    let results = json(&out.join("results.json"));
    assert_eq!(results["aborted"], false, "{results}");
    for (c, _) in CARS {
        assert_eq!(standing(&results, c)["status"], "finished", "{results}");
    }
}
