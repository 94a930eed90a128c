//! Hostile input on the wire against a live server (release mode; loopback only): a `pitwall
//! server` races three cars in lockstep — two `pitwall agent` processes and a puppet, a car
//! driven by this test with the library's own `JoinedCar`, so that the test holds a session key —
//! while a fuzzer publishes over 10^5 hostile messages on the cars' command keys and on keys
//! of no car, and asks hostile joins. The race must give the same digest as the same race
//! without them (every car's trajectory untouched), the server must not panic, `wire.json`
//! must count every hostile message against its car under its kind, and the log must stay at
//! about one warning per car per second.
//!
//! The fuzzer sends in rounds of [`ROUND`] messages per car and then asks `standings`: the
//! reply comes from the race loop after it took everything sent before (same link, same
//! queue), so no car's queue ever holds more than a round and the counts are exact. Once, a
//! burst of [`BURST`] forged commands on one car's key goes unpaced: that car's queue
//! overflows (counted), the other cars' do not.

mod hostile;
mod puppet;

use std::collections::HashMap;
use std::path::Path;
use std::time::Instant;

use hostile::{command, hostile};
use pitwall::net::{self, free_loopback_port, loopback_endpoint, Mode, NetArgs};
use pitwall::proto::{self, keys, CarId, RaceId, Standings, Version};
use puppet::{puppet, Puppet};
use zenoh::qos::CongestionControl;
use zenoh::Session;

use crate::support::alone;
use crate::support::procs::{agent, json, scenario, server, Proc, LIMIT};

const CARS: [(&str, &str); 3] =
    [("a", "nmpc-paper.toml"), ("b", "pure-pursuit.toml"), ("p", "pure-pursuit.toml")];
const PUPPET: &str = "p";
const HOSTILE: u64 = 100_000;
const ROUND: u64 = 32;
const BURST: u64 = 5_000;
const SEED: u64 = 0xf022;

/// The kinds `wire.json` counts, as the desk names them.
const KINDS: [&str; 7] = [
    "malformed",
    "wrong_version",
    "bad_proof",
    "out_of_range",
    "wrong_tick",
    "oversize",
    "overflow",
];

type Counts = HashMap<(String, &'static str), u64>;

/// Publishes hostile traffic until [`HOSTILE`] messages went out; returns what it sent by
/// car and kind, and how many of them went out while the race was still on.
async fn fuzz(session: Session, race: RaceId) -> (Counts, u64, u64) {
    let mut pubs = Vec::new();
    for (car, _) in CARS.iter().chain(&[("nobody", "")]) {
        let key = keys::cmd(&race, &CarId::new(*car).unwrap());
        let p = session
            .declare_publisher(key)
            .congestion_control(CongestionControl::Block)
            .await
            .unwrap();
        net::wait_for_subscribers(&p, LIMIT).await.unwrap();
        pubs.push((car.to_string(), p));
    }
    // The race is on once a tick is out.
    let ticks = session.declare_subscriber(keys::tick(&race)).await.unwrap();
    net::within("waiting for the first tick", LIMIT, ticks.recv_async()).await.unwrap().unwrap();
    drop(ticks);
    // Joins that must be refused: garbage, a car of no race, another car's name in the body.
    let mut refused = 0;
    for k in 0..100u64 {
        let car = CarId::new(CARS[(k % 3) as usize].0).unwrap();
        let body = match k % 3 {
            0 => b"{\"v\":3,\"car\":".to_vec(),
            1 => proto::encode(&proto::JoinRequest {
                v: Version,
                car: CarId::new("ghost").unwrap(),
                credential: String::new(),
                agent: "fuzz".into(),
            }),
            _ => proto::encode(&proto::JoinRequest {
                v: Version,
                car: car.clone(),
                credential: String::new(),
                agent: "fuzz".into(),
            }),
        };
        let reply =
            session.get(keys::join(&race, &car)).payload(body).timeout(LIMIT).await.unwrap();
        if let Ok(r) = reply.recv_async().await {
            let r: proto::JoinReply =
                proto::decode(&r.result().unwrap().payload().to_bytes()).unwrap();
            assert!(matches!(r.outcome, proto::JoinOutcome::Refused { .. }), "{r:?}");
            refused += 1;
        }
    }
    assert_eq!(refused, 100);
    let mut sent: Counts = HashMap::new();
    let (mut total, mut j, mut racing) = (0u64, 0u64, 0u64);
    let mut burst_done = false;
    while total < HOSTILE {
        for (car, p) in &pubs {
            for _ in 0..ROUND {
                let (bytes, kind) = hostile(car, j);
                j += 1;
                p.put(bytes).await.unwrap();
                *sent
                    .entry((car.clone(), if car == "nobody" { "unknown_car" } else { kind }))
                    .or_default() += 1;
                total += 1;
            }
        }
        if !burst_done && total > HOSTILE / 2 {
            // A flood on car a's key, unpaced: its queue overflows, nobody else's.
            let forged = proto::encode(&command("a", 0, [0.5, 0.0], 1.0, "forged"));
            for _ in 0..BURST {
                pubs[0].1.put(forged.clone()).await.unwrap();
            }
            *sent.entry(("a".into(), "burst")).or_default() += BURST;
            total += BURST;
            burst_done = true;
        }
        let s: Standings = net::query_json(&session, &keys::standings(&race), LIMIT).await.unwrap();
        if s.data["over"].is_null() {
            racing = total;
        }
    }
    session.close().await.unwrap();
    (sent, total, racing)
}

struct Race {
    digest: String,
    wire: serde_json::Value,
    puppet: Puppet,
    fuzz: Option<(Counts, u64, u64)>,
    log: String,
    wall_s: f64,
}

async fn run(dir: &Path, path: &Path, name: &str, evil: bool) -> Race {
    let race = RaceId::new(name).unwrap();
    let out = dir.join(name);
    let port = free_loopback_port().unwrap();
    let endpoint = loopback_endpoint(port);
    let started = Instant::now();
    let (p, e) = (path.to_owned(), endpoint.clone());
    let (o, r) = (out.clone(), name.to_owned());
    let mut srv: Proc =
        tokio::task::spawn_blocking(move || server(&p, &r, &o, &e, &[])).await.unwrap();
    let mut agents: Vec<Proc> =
        CARS[..2].iter().map(|(car, profile)| agent(name, car, profile, &endpoint, &[])).collect();
    let open = || async {
        let config = NetArgs::loopback_client(port).config(Mode::Client).unwrap();
        net::open_with_retry(config, Instant::now() + LIMIT).await.unwrap()
    };
    let puppet_task = tokio::spawn(puppet(open().await, race.clone(), evil));
    let fuzzer = if evil {
        Some(tokio::spawn(fuzz(open().await, race.clone())).await.unwrap())
    } else {
        None
    };
    let puppet = puppet_task.await.unwrap();
    let (srv, agents) = tokio::task::spawn_blocking(move || {
        srv.succeeds();
        for a in &mut agents {
            a.succeeds();
        }
        (srv, agents)
    })
    .await
    .unwrap();
    drop(agents);
    let results = json(&out.join("results.json"));
    assert_eq!(
        (results["aborted"].as_bool(), results["over"].as_str()),
        (Some(false), Some("no_car_running")),
        "{results}"
    );
    Race {
        digest: results["digest"].as_str().unwrap().to_owned(),
        wire: json(&out.join("wire.json")),
        puppet,
        fuzz: fuzzer,
        log: srv.log(),
        wall_s: started.elapsed().as_secs_f64(),
    }
}

fn count(wire: &serde_json::Value, car: &str, kind: &str) -> u64 {
    let c = wire["cars"].as_array().unwrap().iter().find(|c| c["car"] == car).unwrap();
    c[kind].as_u64().unwrap_or_else(|| panic!("no {kind} in {c}"))
}

#[tokio::test(flavor = "multi_thread")]
async fn a_hundred_thousand_hostile_messages_change_nothing_in_the_race() {
    let _alone = alone();
    let tmp = tempfile::tempdir().unwrap();
    // Everyone finishes three laps (pure pursuit is 40 % slower than the NMPC), and the race
    // lasts longer than the fuzzing.
    let path = scenario(
        tmp.path(),
        "fuzz",
        "laps = 3\ntime_limit_s = 150\n\n[rules]\ngrace_s = 40",
        &CARS,
    );
    let clean = run(tmp.path(), &path, "clean", false).await;
    let fuzzed = run(tmp.path(), &path, "fuzzed", true).await;
    let (sent, total, racing) = fuzzed.fuzz.as_ref().unwrap();
    let p = &fuzzed.puppet;
    eprintln!(
        "clean race {:.2} s, fuzzed {:.2} s; {total} hostile messages from the fuzzer ({racing} while racing), {} from the puppet; {} joins refused",
        clean.wall_s,
        fuzzed.wall_s,
        p.hostile.values().sum::<u64>(),
        100
    );
    eprintln!("wire.json: {}", fuzzed.wire);
    if let Some(l) = fuzzed.log.lines().find(|l| l.contains("dropping commands")) {
        eprintln!("a warning: {l}");
    }

    assert_eq!(fuzzed.digest, clean.digest, "the hostile messages changed the race");
    assert!(
        *total >= HOSTILE && *racing >= HOSTILE,
        "{racing} of {total} sent while the race was on"
    );
    assert!(!fuzzed.log.contains("panicked"), "{}", fuzzed.log);

    // Every hostile message is counted against its car, under its kind.
    let sent_of = |car: &str, kind: &str| sent.get(&(car.to_owned(), kind)).copied().unwrap_or(0);
    for (car, _) in CARS {
        for kind in ["malformed", "wrong_version", "oversize"] {
            let mine = if car == PUPPET { p.hostile.get(kind).copied().unwrap_or(0) } else { 0 };
            // The test's own car sends until the race ends: its last few messages may arrive
            // after the server stopped counting (seen once under CI load: 1 of 18 113).
            let (got, want) = (count(&fuzzed.wire, car, kind), sent_of(car, kind) + mine);
            let slack = if car == PUPPET { 10 } else { 0 };
            assert!(
                got <= want && got + slack >= want,
                "{car} {kind}: {got} counted, {want} sent: {}",
                fuzzed.wire
            );
        }
        let expected = sent_of(car, "bad_proof") + sent_of(car, "burst");
        let (bad, over) =
            (count(&fuzzed.wire, car, "bad_proof"), count(&fuzzed.wire, car, "overflow"));
        if car == "a" {
            // The burst's forged commands, and perhaps a few of the agent's own caught in it.
            assert!(
                over > 0 && bad + over >= expected && bad + over <= expected + 50,
                "a: {bad} + {over} vs {expected}"
            );
        } else {
            assert_eq!((bad, over), (expected, 0), "{car}: {}", fuzzed.wire);
        }
    }
    assert_eq!(fuzzed.wire["unknown_car"].as_u64(), Some(sent_of("nobody", "unknown_car")));
    // As above: the puppet's last few messages may arrive after the server stopped counting.
    const END_SLACK: u64 = 10;
    let oor = count(&fuzzed.wire, PUPPET, "out_of_range");
    assert!(
        oor <= p.hostile["out_of_range"] && oor + END_SLACK >= p.hostile["out_of_range"],
        "{oor} vs {p:?}"
    );
    let wt = count(&fuzzed.wire, PUPPET, "wrong_tick");
    assert!(
        wt + END_SLACK >= p.hostile["wrong_tick"] && wt <= p.hostile["wrong_tick"] + p.repeats,
        "{wt} vs {p:?}"
    );
    // Without the fuzzer, nothing is dropped (stale repeats aside).
    for (car, _) in CARS {
        for kind in KINDS.iter().filter(|k| **k != "wrong_tick") {
            assert_eq!(count(&clean.wire, car, kind), 0, "clean {car} {kind}: {}", clean.wire);
        }
    }

    // About one warning per car per second, not one per message.
    let warnings = fuzzed.log.lines().filter(|l| l.contains("dropping commands")).count();
    let bound = (CARS.len() as f64 * (fuzzed.wall_s + 2.0)) as usize;
    eprintln!("{warnings} warning lines for {total} messages (bound {bound})");
    assert!(warnings <= bound && warnings > 0, "{warnings} warning lines");
}
