//! Plans on the wire (release mode; loopback only): four opponent-aware NMPC cars race one lap
//! of the paper's track 1 from the grid in lockstep, a `pitwall server` and one `pitwall agent`
//! process per car. Every agent publishes its car's plan on `car/<car>/plan` before each
//! command and predicts the other cars from their plans of the tick before; the race is the
//! in-process race to the digest (where every car sees the others' plans of the tick before
//! by construction), so no plan came late or was lost, and the agents say they used them.

use pitwall::net::{free_loopback_port, loopback_endpoint};
use pitwall::race::run_in_process;
use pitwall::scenario::load_scenario;

use crate::support::procs::{agent, json, scenario, server, Proc};
use crate::support::shared;

const CARS: [(&str, &str); 4] = [
    ("paper-1", "nmpc-paper-aware.toml"),
    ("strict-1", "nmpc-strict-aware.toml"),
    ("paper-2", "nmpc-paper-aware.toml"),
    ("strict-2", "nmpc-strict-aware.toml"),
];

/// `(from plans, by CTRV)` from an agent's exit line for `car`.
fn predictions(log: &str, car: &str) -> (u64, u64) {
    let line = log
        .lines()
        .find(|l| l.starts_with(&format!("car {car}:")))
        .unwrap_or_else(|| panic!("no exit line for {car}:\n{log}"));
    let number = |after: &str| -> u64 {
        let rest = line.split(after).next().unwrap_or_else(|| panic!("{line}"));
        rest.split_whitespace()
            .last()
            .and_then(|w| w.parse().ok())
            .unwrap_or_else(|| panic!("{line}"))
    };
    (number(" times from their plans"), number(" times by CTRV"))
}

#[test]
fn aware_agents_race_on_each_other_s_plans_to_the_in_process_digest() {
    let _turn = shared();
    let tmp = tempfile::tempdir().unwrap();
    let path = scenario(tmp.path(), "plans", "laps = 1\ntime_limit_s = 90", &CARS);
    let (race, out) = ("plans", tmp.path().join("run"));
    let endpoint = loopback_endpoint(free_loopback_port().unwrap());
    let mut srv = server(&path, race, &out, &endpoint, &[]);
    let mut agents: Vec<Proc> =
        CARS.iter().map(|(car, profile)| agent(race, car, profile, &endpoint, &[])).collect();
    srv.succeeds();
    let mut planned = 0;
    for (a, (car, _)) in agents.iter_mut().zip(&CARS) {
        a.succeeds();
        let (from_plans, by_ctrv) = predictions(&a.log(), car);
        // Only the very first solves (before any plan exists) may fall back to CTRV.
        assert!(
            from_plans > 10 * by_ctrv.max(1),
            "{car}: {from_plans} from plans, {by_ctrv} by CTRV"
        );
        planned += from_plans;
    }
    assert!(planned > 1000, "{planned}");
    let networked = json(&out.join("results.json"));
    let s = load_scenario(&path).unwrap();
    let r = run_in_process(&s, "plans-in-process", &tmp.path().join("in-process"), |_| {}).unwrap();
    assert_eq!(
        networked["digest"],
        r.results.digest.as_str(),
        "networked lockstep with plans equals in-process"
    );
}
