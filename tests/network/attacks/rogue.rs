//! Rogue queryables in a default race: a bystander answers `info`, or car `paper`'s `join`,
//! beside the server. Each agent asks every queryable and keeps every reply (net.rs), so it
//! sees two different answers and stops with an error naming protocol §2.4, rather than race
//! on the rogue's track or sign with the rogue's key. The race goes on without it (the car is
//! retired `agent_lost`). What a default race cannot keep from a rogue `join` queryable is
//! the request itself, credential and all: that takes `secure init` (see `secure.rs`, whose
//! car accounts cannot declare a queryable).

use std::time::Duration;

use pitwall::net;
use pitwall::proto::{self, keys, CarId, JoinOutcome, JoinReply, RaceId, RaceInfo, Version};
use zenoh::query::Query;
use zenoh::{Session, Wait};

use super::{bystander, Served};
use crate::support::alone;
use crate::support::procs::{agent, standing};

/// Declares a queryable on `key` that answers every query with `answer`, and waits until it
/// is routed (an `info` query sees it).
async fn answer_with(
    session: &Session,
    key: String,
    answer: Vec<u8>,
) -> zenoh::query::Queryable<()> {
    let q = session
        .declare_queryable(&key)
        .callback(move |q: Query| {
            let _ = q.reply(q.key_expr().clone(), answer.clone()).wait();
        })
        .await
        .unwrap();
    tokio::time::sleep(Duration::from_millis(300)).await;
    q
}

/// The race info the server gives, with the track's name changed.
async fn forged_info(session: &Session, race: &RaceId) -> Vec<u8> {
    let mut info: RaceInfo =
        net::query_json(session, &keys::info(race), Duration::from_secs(5)).await.unwrap();
    info.track.name = "rogue".into();
    proto::encode(&info)
}

#[tokio::test(flavor = "multi_thread")]
async fn a_rogue_info_or_join_queryable_stops_the_agent_with_a_clear_error() {
    let _alone = alone();
    let tmp = tempfile::tempdir().unwrap();
    // The rogue info: both agents refuse to race on it.
    let served = Served::new(tmp.path(), "info", "laps = 1", &["--join-timeout-s", "3"]);
    let rogue = bystander(served.port).await;
    let info = forged_info(&rogue, &served.race).await;
    let _q = answer_with(&rogue, keys::info(&served.race), info).await;
    for (car, profile) in super::CARS {
        let mut a = agent(served.race.as_str(), car, profile, &served.endpoint, &[]);
        let status = tokio::task::spawn_blocking(move || (a.exit(), a.log())).await.unwrap();
        assert!(!status.0.success(), "agent {car} raced on a rogue's info:\n{}", status.1);
        for words in ["two different answers", "protocol.md §2.4", "\"rogue\""] {
            assert!(status.1.contains(words), "agent {car}: no {words:?} in:\n{}", status.1);
        }
    }
    drop(_q);
    let mut srv = served.server;
    tokio::task::spawn_blocking(move || srv.succeeds()).await.unwrap();

    // The rogue join for car `paper`, accepting with a key of its own: paper's agent stops;
    // car `pp` races its lap.
    let keys = "laps = 1\ntime_limit_s = 60";
    let served = Served::new(tmp.path(), "join", keys, &["--join-timeout-s", "3"]);
    let rogue = bystander(served.port).await;
    let paper = CarId::new("paper").unwrap();
    let accepted = JoinReply {
        v: Version,
        car: paper.clone(),
        outcome: JoinOutcome::Accepted { session_key: "0".repeat(32) },
    };
    let _q = answer_with(&rogue, keys::join(&served.race, &paper), proto::encode(&accepted)).await;
    let out = served.out.clone();
    let mut agents: Vec<_> = super::CARS
        .iter()
        .map(|(car, profile)| agent(served.race.as_str(), car, profile, &served.endpoint, &[]))
        .collect();
    let mut srv = served.server;
    let paper_log = tokio::task::spawn_blocking(move || {
        let status = agents[0].exit();
        assert!(!status.success(), "paper's agent raced with a rogue's key:\n{}", agents[0].log());
        agents[1].succeeds();
        srv.succeeds();
        agents[0].log()
    })
    .await
    .unwrap();
    for words in ["two different answers", "protocol.md §2.4", "join/paper"] {
        assert!(paper_log.contains(words), "no {words:?} in:\n{paper_log}");
    }
    let results = crate::support::procs::json(&out.join("results.json"));
    let s = standing(&results, "paper");
    assert_eq!((s["status"].as_str(), s["reason"].as_str()), (Some("retired"), Some("agent_lost")));
    assert_eq!(standing(&results, "pp")["status"], "finished", "{results}");
}
