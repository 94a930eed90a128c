//! The puppet: car `p` driven by this test as an agent would drive it (the pure-pursuit
//! profile through the library's `JoinedCar`), so that the test holds the car's session key and
//! can send hostile commands the key makes pass the proof check.

use std::collections::HashMap;
use std::path::Path;
use std::sync::Arc;
use std::time::{Duration, Instant};

use pitwall::agent::{self, controller_from_profile, JoinedCar};
use pitwall::control::view::FieldCar;
use pitwall::net;
use pitwall::proto::{self, keys, CarId, Event, RaceId, Tick};
use pitwall::scenario::load_profile;
use pitwall::track::Track;
use zenoh::qos::CongestionControl;
use zenoh::Session;

use crate::support::procs::{repo, LIMIT};

use super::hostile::command;
use super::PUPPET;

/// What the puppet did: its good commands, repeats (a republished tick), and the hostile
/// commands it sent with its own key, by kind.
#[derive(Debug, Default)]
pub struct Puppet {
    pub good: u64,
    pub repeats: u64,
    pub hostile: HashMap<&'static str, u64>,
}

/// Drives car `p` like an agent (the pure-pursuit profile through the library's `JoinedCar`),
/// and when `evil`, follows each command with hostile ones under the car's own key.
pub async fn puppet(session: Session, race: RaceId, evil: bool) -> Puppet {
    let car = CarId::new(PUPPET).unwrap();
    let info = agent::race_info(&session, &race, Instant::now() + LIMIT).await.unwrap();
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
    net::wait_for_subscribers(&publisher, LIMIT).await.unwrap();
    let key = agent::claim(&session, &race, &car, None).await.unwrap();
    // A command signed with the car's own key: it passes the proof check.
    let signed = |mut c: proto::Command| {
        proto::proof::seal(&mut c, &key, &race);
        proto::encode(&c)
    };
    let token = session.liveliness().declare_token(keys::agent_token(&race, &car)).await.unwrap();
    let mut driver = JoinedCar::new(
        (race.clone(), car.clone()),
        controller_from_profile(&profile, track, info.ts),
        key.clone(),
        Duration::ZERO,
    );
    let mut done = Puppet::default();
    let mut last: Option<(u64, Vec<u8>)> = None;
    loop {
        tokio::select! {
            e = events.recv_async() => {
                let e: Event = net::decode_sample(&e.unwrap()).unwrap();
                if e.kind == "race_over" { break; }
            }
            t = ticks.recv_async() => {
                let t: Tick = net::decode_sample(&t.unwrap()).unwrap();
                let me = t.cars.iter().find(|c| c.id == car).unwrap();
                if let Some((k, bytes)) = &last {
                    if *k == t.tick {
                        publisher.put(bytes.clone()).await.unwrap();
                        done.repeats += 1;
                        continue;
                    }
                }
                if me.status != proto::CarStatus::Running { continue; }
                let field: Vec<FieldCar> = t
                    .cars
                    .iter()
                    .map(|o| FieldCar {
                        id: o.id.as_str(),
                        state: o.state,
                        running: o.status == proto::CarStatus::Running,
                        plan: None,
                    })
                    .collect();
                let c = driver.step((t.tick, t.t), (me.state, None), &info.obstacles, &field);
                let bytes = proto::encode(&c);
                publisher.put(bytes.clone()).await.unwrap();
                done.good += 1;
                last = Some((t.tick, bytes));
                if evil {
                    let k = t.tick;
                    let bad: [(Vec<u8>, &'static str); 6] = [
                        (signed(command(PUPPET, k, [1.5, 0.0], 1.0, "")), "out_of_range"),
                        (signed(command(PUPPET, k, [0.5, -3.0], 1.0, "")), "out_of_range"),
                        (signed(command(PUPPET, k, [0.5, 0.0], 1e9, "")), "out_of_range"),
                        // Never the next tick: that one can become current before this arrives.
                        (signed(command(PUPPET, k + 2, c.input, 1.0, "")), "wrong_tick"),
                        (signed(command(PUPPET, k.checked_sub(1).unwrap_or(u64::MAX), c.input, 1.0, "")), "wrong_tick"),
                        (String::from_utf8(proto::encode(&c)).unwrap().replacen("\"input\":[", "\"input\":[NaN,", 1).into_bytes(), "malformed"),
                    ];
                    for (b, kind) in bad {
                        publisher.put(b).await.unwrap();
                        *done.hostile.entry(kind).or_default() += 1;
                    }
                }
            }
        }
    }
    drop(token);
    session.close().await.unwrap();
    done
}
