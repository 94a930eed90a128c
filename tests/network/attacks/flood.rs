//! A flood on car `paper`'s command key from a bystander, for the whole race: forgeries for
//! the tick on (valid commands, bad proofs) and replays of the car's own latest command
//! (good proofs, old ticks), as fast as one client can send them. The car's queue at the
//! server overflows, yet the agent's own commands still get in (wire.rs: past a full queue, a
//! new signed command has places of its own), so no tick is missed and the race is the
//! undisturbed race to the digest.
//!
//! In lockstep the server republishes a tick every 100 ms until it has every answer, so a
//! lost command only costs time; in realtime it is a missed tick. So the realtime race is the
//! one that shows the agent's places: car `paper` (flooded) misses no more ticks than its twin
//! beside it (the same NMPC, not flooded, same machine and load); a flood that takes the
//! agent's places makes it miss (10 and 11 of 182 ticks against none, in two runs with those
//! places taken away).

use std::time::Duration;

use pitwall::net;
use pitwall::proto::{self, keys, CarId, Command, Event, RaceId, Tick};
use zenoh::handlers::RingChannel;
use zenoh::qos::CongestionControl;
use zenoh::sample::Locality;
use zenoh::Session;

use super::{bystander, none, wire_of, Served};
use crate::support::alone;
use crate::support::procs::{self, scenario, standing};

const KEYS: &str = "laps = 1\ntime_limit_s = 60\n[rules]\ntick_timeout_ms = 200";
/// Six seconds of realtime racing, no car retired for its misses.
const REALTIME: &str =
    "clock = \"realtime\"\nlaps = 1\ntime_limit_s = 6\n[rules]\nmax_missed_ticks = 100000";

/// Messages put on the car's key between two looks at the race.
const BURST: usize = 256;

#[derive(Debug, Default)]
struct Flood {
    forged: u64,
    replayed: u64,
}

async fn flood(session: Session, race: RaceId) -> Flood {
    let car = CarId::new("paper").unwrap();
    let ticks =
        session.declare_subscriber(keys::tick(&race)).with(RingChannel::new(1)).await.unwrap();
    // The agent's commands only: a session's subscriber also gets its own puts, and a full
    // channel of those would block the flood's own `put`.
    let cmds = session
        .declare_subscriber(keys::cmd(&race, &car))
        .allowed_origin(Locality::Remote)
        .with(RingChannel::new(1))
        .await
        .unwrap();
    let events = session.declare_subscriber(keys::events(&race)).await.unwrap();
    // Dropping, as a flood would: the sender never waits for the network.
    let publisher = session
        .declare_publisher(keys::cmd(&race, &car))
        .congestion_control(CongestionControl::Drop)
        .await
        .unwrap();
    net::wait_for_subscribers(&publisher, procs::LIMIT).await.unwrap();
    let (mut flood, mut tick, mut own) = (Flood::default(), 0u64, None::<Vec<u8>>);
    loop {
        while let Ok(Some(t)) = ticks.try_recv() {
            tick = tick.max(net::decode_sample::<Tick>(&t).unwrap().tick);
        }
        while let Ok(Some(c)) = cmds.try_recv() {
            if let Ok(c) = net::decode_sample::<Command>(&c) {
                own = Some(proto::encode(&c));
            }
        }
        while let Ok(Some(e)) = events.try_recv() {
            if net::decode_sample::<Event>(&e).unwrap().kind == "race_over" {
                return flood;
            }
        }
        let mut forged = forgery(&car, tick);
        for k in 0..BURST {
            match (&own, k % 2) {
                (Some(replay), 1) => {
                    publisher.put(replay.clone()).await.unwrap();
                    flood.replayed += 1;
                }
                _ => {
                    forged.input[0] = (k as f64 / BURST as f64).min(1.0);
                    publisher.put(proto::encode(&forged)).await.unwrap();
                    flood.forged += 1;
                }
            }
        }
        tokio::task::yield_now().await;
    }
}

/// A command for `tick` that decodes and is in range, with a proof that is not its MAC.
fn forgery(car: &CarId, tick: u64) -> Command {
    Command {
        v: proto::Version,
        car: car.clone(),
        tick,
        input: [0.0, 0.5],
        stats: proto::SolveStats {
            status: proto::SolveStatus::Converged,
            solve_ms: 1.0,
            inner_iterations: 1,
            outer_iterations: 1,
        },
        proof: format!("00{}", "e".repeat(62)),
    }
}

#[tokio::test(flavor = "multi_thread")]
async fn a_flood_on_a_car_s_key_does_not_crowd_out_its_agent() {
    let _alone = alone();
    let tmp = tempfile::tempdir().unwrap();
    let (clean, clean_wire) = Served::new(tmp.path(), "calm", KEYS, &[]).race(none).await;
    let served = Served::new(tmp.path(), "flooded", KEYS, &[]);
    let flooder = tokio::spawn(flood(bystander(served.port).await, served.race.clone()));
    tokio::time::sleep(Duration::from_millis(300)).await;
    let (hit, hit_wire) = served.race(none).await;
    let sent = flooder.await.unwrap();
    let w = wire_of(&hit_wire, "paper");
    eprintln!("flood: {sent:?}; paper's wire counts: {w}");
    // The flood did fill the car's queue at the server, for much of the race.
    assert!(w["overflow"].as_u64().unwrap() > 1000, "{w}");
    assert!(sent.forged > 10_000 && sent.replayed > 1000, "{sent:?}");
    assert_eq!(wire_of(&clean_wire, "paper")["overflow"], 0);
    for car in ["paper", "pp"] {
        let (a, b) = (standing(&clean, car), standing(&hit, car));
        assert_eq!(a["status"], "finished", "{a}");
        assert_eq!(b["missed_ticks"], 0, "{b}");
        assert_eq!((&a["status"], &a["total_time_s"]), (&b["status"], &b["total_time_s"]), "{b}");
    }
    assert_eq!(hit["digest"], clean["digest"], "the flood changed the race");
}

#[tokio::test(flavor = "multi_thread")]
async fn in_realtime_a_flooded_car_misses_no_more_ticks_than_the_car_beside_it() {
    let _alone = alone();
    let tmp = tempfile::tempdir().unwrap();
    let twins = [("paper", "nmpc-paper.toml"), ("twin", "nmpc-paper.toml")];
    let path = scenario(tmp.path(), "realtime", REALTIME, &twins);
    let served = Served::of(&path, &twins, tmp.path(), "realtime", &[]);
    let flooder = tokio::spawn(flood(bystander(served.port).await, served.race.clone()));
    tokio::time::sleep(Duration::from_millis(300)).await;
    let (results, wire) = served.race(none).await;
    let sent = flooder.await.unwrap();
    let w = wire_of(&wire, "paper");
    let missed = |car: &str| standing(&results, car)["missed_ticks"].as_u64().unwrap();
    let ticks = results["ticks"].as_u64().unwrap_or(180);
    eprintln!(
        "realtime flood: {sent:?}; paper missed {} of {ticks} ticks, its twin {}; paper's wire \
         counts: {w}",
        missed("paper"),
        missed("twin")
    );
    assert!(w["overflow"].as_u64().unwrap() > 1000, "{w}");
    assert!(missed("paper") <= missed("twin") + 2, "{results}");
}
