//! A slow agent is not a lost one (protocol.md §3.6): the allowance before a silent car is
//! retired `agent_lost` is the grace, or in lockstep the scenario's tick timeout if that is
//! longer, and a command signed for a newer tick is a sign of life even when it comes too late
//! for its tick. A `pitwall server` races car `s` (pure pursuit, one lap of the paper's track
//! 1, lockstep) driven by this test through the library's `JoinedCar`, which holds its answers
//! back as told. The grace is 1 s and the lease 500 ms, as in the fault races.

use std::path::Path;
use std::sync::Arc;
use std::time::{Duration, Instant};

use pitwall::agent::{self, controller_from_profile, JoinedCar};
use pitwall::control::view::FieldCar;
use pitwall::net::{self, free_loopback_port, loopback_endpoint, Mode, NetArgs};
use pitwall::proto::{self, keys, CarId, CarStatus, Event, RaceId, Tick};
use pitwall::scenario::load_profile;
use pitwall::track::Track;
use zenoh::qos::CongestionControl;

use crate::support::alone;
use crate::support::procs::{self, json, repo, scenario, server, standing};

const CAR: &str = "s";

/// How the driver holds its answers back: from tick `from` on, `answers` answers each wait
/// `ms`.
#[derive(Debug, Clone, Copy)]
struct Stall {
    from: u64,
    answers: u64,
    ms: u64,
}

/// Drives car `s` until the race is over, always answering the newest tick it has.
async fn drive(port: u16, race: RaceId, mut stall: Option<Stall>) {
    let config = NetArgs::loopback_client(port).config(Mode::Client).unwrap();
    let session = net::open_with_retry(config, Instant::now() + procs::LIMIT).await.unwrap();
    let car = CarId::new(CAR).unwrap();
    let info = agent::race_info(&session, &race, Instant::now() + procs::LIMIT).await.unwrap();
    let track = Arc::new(
        Track::from_csv_str(&info.track.name, &info.track.csv, Track::DEFAULT_SPACING).unwrap(),
    );
    let profile = load_profile(Path::new(&repo("agents/pure-pursuit.toml"))).unwrap();
    let ticks = session.declare_subscriber(keys::tick(&race)).await.unwrap();
    let events = session.declare_subscriber(keys::events(&race)).await.unwrap();
    let publisher = session
        .declare_publisher(keys::cmd(&race, &car))
        .congestion_control(CongestionControl::Block)
        .await
        .unwrap();
    net::wait_for_subscribers(&publisher, procs::LIMIT).await.unwrap();
    let key = agent::claim(&session, &race, &car, None).await.unwrap();
    let _token = session.liveliness().declare_token(keys::agent_token(&race, &car)).await.unwrap();
    let mut driver = JoinedCar::new(
        (race.clone(), car.clone()),
        controller_from_profile(&profile, track, info.ts),
        key,
        Duration::ZERO,
    );
    let mut answered: Option<(u64, Vec<u8>)> = None;
    loop {
        tokio::select! {
            e = events.recv_async() => {
                let e: Event = net::decode_sample(&e.unwrap()).unwrap();
                if e.kind == "race_over" { break; }
            }
            t = ticks.recv_async() => {
                let mut t: Tick = net::decode_sample(&t.unwrap()).unwrap();
                // Behind after a stall: the newest tick waiting is the one to answer.
                while let Ok(Some(s)) = ticks.try_recv() {
                    t = net::decode_sample(&s).unwrap();
                }
                match &answered {
                    // A republished tick: the command again (it may have been lost).
                    Some((k, bytes)) if *k == t.tick => {
                        publisher.put(bytes.clone()).await.unwrap();
                        continue;
                    }
                    Some((k, _)) if *k > t.tick => continue,
                    _ => {}
                }
                let me = t.cars.iter().find(|c| c.id == car).unwrap();
                if me.status != CarStatus::Running { continue; }
                let field: Vec<FieldCar> = t.cars.iter().map(|o| FieldCar {
                    id: o.id.as_str(),
                    state: o.state,
                    running: o.status == CarStatus::Running,
                    plan: None,
                }).collect();
                let c = driver.step((t.tick, t.t), (me.state, None), &info.obstacles, &field);
                if let Some(s) = stall.as_mut().filter(|s| t.tick >= s.from && s.answers > 0) {
                    s.answers -= 1;
                    tokio::time::sleep(Duration::from_millis(s.ms)).await;
                }
                let bytes = proto::encode(&c);
                publisher.put(bytes.clone()).await.unwrap();
                answered = Some((t.tick, bytes));
            }
        }
    }
    session.close().await.unwrap();
}

/// One race of car `s` alone, with `[rules] tick_timeout_ms = timeout_ms`: its results and
/// `wire.json`.
fn race(
    dir: &Path,
    name: &str,
    timeout_ms: u64,
    stall: Option<Stall>,
) -> (serde_json::Value, serde_json::Value) {
    let keys = format!("laps = 1\ntime_limit_s = 60\n[rules]\ntick_timeout_ms = {timeout_ms}");
    let path = scenario(dir, name, &keys, &[(CAR, "pure-pursuit.toml")]);
    let out = dir.join(name);
    let port = free_loopback_port().unwrap();
    let mut srv = server(
        &path,
        name,
        &out,
        &loopback_endpoint(port),
        &["--lost-grace-s", "1", "--lease-ms", "500"],
    );
    let rt = tokio::runtime::Runtime::new().unwrap();
    rt.block_on(drive(port, RaceId::new(name).unwrap(), stall));
    srv.succeeds();
    (json(&out.join("results.json")), json(&out.join("wire.json")))
}

fn car_counts(wire: &serde_json::Value) -> &serde_json::Value {
    wire["cars"].as_array().unwrap().iter().find(|c| c["car"] == CAR).unwrap()
}

/// A stall of 1.6 s, longer than the 1 s grace but shorter than the scenario's 2.5 s tick
/// timeout: lockstep waits it out, and the race is the undisturbed one to the digest.
#[test]
fn a_stall_within_a_long_tick_timeout_keeps_the_car_and_changes_nothing() {
    let _alone = alone();
    let dir = tempfile::tempdir().unwrap();
    let (clean, _) = race(dir.path(), "slow-clean", 2500, None);
    let stall = Stall { from: 40, answers: 1, ms: 1600 };
    let (slow, _) = race(dir.path(), "slow-once", 2500, Some(stall));
    assert_eq!(standing(&slow, CAR)["status"], "finished", "{slow}");
    assert_eq!(slow["digest"], clean["digest"], "no tick was missed");
}

/// With a 150 ms tick timeout, every one of 8 answers 300 ms late (2.4 s in all, far more than
/// the 1 s grace, and fewer misses than the 30 that retire a car): each late command is
/// refused for its tick but signed for a newer one, so the agent is alive, and the car, its
/// ticks missed, goes on to finish.
#[test]
fn late_but_signed_commands_are_signs_of_life() {
    let _alone = alone();
    let dir = tempfile::tempdir().unwrap();
    let stall = Stall { from: 40, answers: 8, ms: 300 };
    let (slow, wire) = race(dir.path(), "slow-late", 150, Some(stall));
    assert_eq!(standing(&slow, CAR)["status"], "finished", "{slow}");
    let late = car_counts(&wire)["wrong_tick"].as_u64().unwrap();
    assert!(late >= 8, "the stall's answers came in too late for their ticks: {wire}");
}
