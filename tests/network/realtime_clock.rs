//! The realtime clock on the wire (protocol.md §4.5): a `pitwall server` races one pure-pursuit
//! agent on the realtime clock, and this test listens to the ticks as any agent would,
//! noting when each arrives. Ticks come every Ts of wall time; and a server that falls behind
//! (here: SIGSTOPped for [`STALL`], well within the lease and the grace) starts the period
//! from now, with no burst of catch-up ticks, so that race time stays behind wall time by
//! about the stall. The exact rule is the unit test of `src/server/clock.rs`; here the checks
//! are ones a loaded 2-core machine meets: the median interval, and a lag that load only
//! makes longer.

use std::time::{Duration, Instant};

use pitwall::net::{self, free_loopback_port, loopback_endpoint, Mode, NetArgs};
use pitwall::proto::{keys, Event, RaceId, Tick};

use crate::support::alone;
use crate::support::procs::{self, agent, json, scenario, server};

const TS: f64 = 0.05;
const STALL: Duration = Duration::from_millis(400);

/// One tick as the listener got it: when, its number, its race time.
#[derive(Debug, Clone, Copy)]
struct Heard {
    at: Instant,
    tick: u64,
    t: f64,
}

/// Listens to the race's ticks until `race_over`; SIGSTOPs the server (`pid`) for [`STALL`]
/// once 40 ticks are in. Returns the ticks and the instants of the stop and the continue.
async fn listen(port: u16, race: RaceId, pid: u32) -> (Vec<Heard>, Instant, Instant) {
    let config = NetArgs::loopback_client(port).config(Mode::Client).unwrap();
    let session = net::open_with_retry(config, Instant::now() + procs::LIMIT).await.unwrap();
    let ticks = session.declare_subscriber(keys::tick(&race)).await.unwrap();
    let events = session.declare_subscriber(keys::events(&race)).await.unwrap();
    let signal = |s: &str| {
        let ok = std::process::Command::new("kill")
            .args([format!("-{s}"), pid.to_string()])
            .status()
            .is_ok_and(|st| st.success());
        assert!(ok, "kill -{s} {pid}");
    };
    let (mut heard, mut stall) = (Vec::new(), None);
    let deadline = tokio::time::Instant::now() + procs::LIMIT;
    loop {
        tokio::select! {
            e = events.recv_async() => {
                let e: Event = net::decode_sample(&e.unwrap()).unwrap();
                if e.kind == "race_over" { break; }
            }
            t = ticks.recv_async() => {
                let at = Instant::now();
                let t: Tick = net::decode_sample(&t.unwrap()).unwrap();
                heard.push(Heard { at, tick: t.tick, t: t.t });
                if heard.len() == 40 && stall.is_none() {
                    let stopped = Instant::now();
                    signal("STOP");
                    std::thread::sleep(STALL);
                    let continued = Instant::now();
                    signal("CONT");
                    stall = Some((stopped, continued));
                }
            }
            _ = tokio::time::sleep_until(deadline) => panic!("no race_over within {:?}", procs::LIMIT),
        }
    }
    session.close().await.unwrap();
    let (stopped, continued) = stall.expect("the race lasted 40 ticks");
    (heard, stopped, continued)
}

fn median(mut xs: Vec<f64>) -> f64 {
    xs.sort_by(f64::total_cmp);
    xs[xs.len() / 2]
}

#[test]
fn realtime_ticks_come_every_ts_and_a_server_behind_restarts_the_period_from_now() {
    let _alone = alone();
    let tmp = tempfile::tempdir().unwrap();
    let keys = format!("clock = \"realtime\"\nts = {TS}\ntime_limit_s = 4");
    let path = scenario(tmp.path(), "clock", &keys, &[("pp", "pure-pursuit.toml")]);
    let (race, out) = ("realtime-clock", tmp.path().join("run"));
    let port = free_loopback_port().unwrap();
    let mut srv = server(&path, race, &out, &loopback_endpoint(port), &[]);
    let rt = tokio::runtime::Runtime::new().unwrap();
    let listening = rt.spawn(listen(port, RaceId::new(race).unwrap(), srv.pid()));
    let mut pp = agent(race, "pp", "pure-pursuit.toml", &loopback_endpoint(port), &[]);
    let (heard, stopped, continued) = rt.block_on(listening).unwrap();
    srv.succeeds();
    pp.succeeds();
    let results = json(&out.join("results.json"));
    assert_eq!(results["over"], "time_limit", "{results}");

    // Every Ts: the intervals between consecutive ticks, the stall's aside.
    let intervals: Vec<f64> = heard
        .windows(2)
        .filter(|w| w[1].tick == w[0].tick + 1 && (w[1].at < stopped || w[0].at > continued))
        .map(|w| w[1].at.duration_since(w[0].at).as_secs_f64())
        .collect();
    assert!(intervals.len() >= 40, "{} intervals", intervals.len());
    let m = median(intervals.clone());
    // How far race time is behind wall time at each tick, from the first tick.
    let first = heard[0];
    let lag = |h: &Heard| h.at.duration_since(first.at).as_secs_f64() - (h.t - first.t);
    let before = heard.iter().filter(|h| h.at < stopped).map(lag).fold(f64::INFINITY, f64::min);
    let after = heard.iter().filter(|h| h.at > continued).map(lag).fold(f64::INFINITY, f64::min);
    let stall = STALL.as_secs_f64();
    eprintln!(
        "realtime clock: {} ticks, median interval {:.1} ms (Ts {:.0} ms); race time behind \
         wall time by {:.0} ms before the {:.0} ms stall and {:.0} ms after it",
        heard.len(),
        m * 1e3,
        TS * 1e3,
        before * 1e3,
        stall * 1e3,
        after * 1e3
    );
    assert!((m - TS).abs() <= 0.2 * TS, "median interval {m} s, Ts {TS} s");
    // Catch-up ticks would bring race time back to wall time; starting from now keeps it
    // behind by the stall (less at most a period), and a loaded machine only adds to that.
    assert!(
        after - before >= stall / 2.0,
        "race time caught up after the stall: behind by {before} s before, {after} s after"
    );
}
