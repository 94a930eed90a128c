//! A bystander guesses car `paper`'s credential in a default race: 40 joins with wrong
//! credentials, as fast as it can ask, just before the agents start. The server checks five
//! at once and five a second after that (join_limit.rs), and refuses the rest unread, counted
//! apart (`join_rate_limited`); the budget is the car's, so the car's own agent, starting
//! while it is spent, is refused too and asks again (join.rs) until it gets in. The race is
//! the race without a guesser, to the digest.

use std::time::{Duration, Instant};

use pitwall::net;
use pitwall::proto::{keys, CarId, JoinOutcome, JoinReply, JoinRequest, RaceId, Version};

use super::{bystander, wire_of, Served, CARS};
use crate::support::alone;
use crate::support::procs::{scenario, standing};

const CREDENTIAL: &str = "pitwall-cred-paper-31f6";
const GUESSES: usize = 40;

/// What the guesser was told: checked and wrong, or refused unread.
#[derive(Debug, Default)]
struct Told {
    wrong: u64,
    limited: u64,
    /// From the first guess to the last answer.
    took: Duration,
}

async fn guess(port: u16, race: &RaceId) -> Told {
    let session = bystander(port).await;
    let car = CarId::new("paper").unwrap();
    let (mut told, start) = (Told::default(), Instant::now());
    for k in 0..GUESSES {
        let request = JoinRequest {
            v: Version,
            car: car.clone(),
            credential: format!("guess-{k}"),
            agent: "guesser".into(),
        };
        let reply: JoinReply = net::query_json_with(
            &session,
            &keys::join(race, &car),
            &request,
            Duration::from_secs(5),
        )
        .await
        .unwrap();
        match reply.outcome {
            JoinOutcome::Refused { reason } if reason.contains("too many wrong credentials") => {
                assert!(reason.contains("retry in"), "{reason}");
                told.limited += 1;
            }
            JoinOutcome::Refused { reason } if reason.contains("wrong credential") => {
                told.wrong += 1
            }
            other => panic!("guess {k}: {other:?}"),
        }
    }
    told.took = start.elapsed();
    session.close().await.unwrap();
    told
}

#[tokio::test(flavor = "multi_thread")]
async fn guessing_a_credential_is_rate_limited_and_counted_and_the_agent_still_joins() {
    let _alone = alone();
    let tmp = tempfile::tempdir().unwrap();
    let mut races = Vec::new();
    for (name, guessed) in [("unguessed", false), ("guessed", true)] {
        let path = scenario(tmp.path(), name, "laps = 1\ntime_limit_s = 60", &CARS);
        let text = std::fs::read_to_string(&path).unwrap();
        let with = format!("id = \"paper\"\ncredential = \"{CREDENTIAL}\"");
        std::fs::write(&path, text.replace("id = \"paper\"", &with)).unwrap();
        let served = Served::of(&path, &CARS, tmp.path(), name, &[]);
        let told = match guessed {
            true => Some(guess(served.port, &served.race).await),
            false => None,
        };
        let credential = |car: &str| match car {
            "paper" => vec!["--credential".to_owned(), format!("paper={CREDENTIAL}")],
            _ => Vec::new(),
        };
        races.push((served.race(credential).await, told));
    }
    let ((clean, clean_wire), _) = &races[0];
    let ((hit, hit_wire), told) = &races[1];
    let told = told.as_ref().unwrap();
    let w = wire_of(hit_wire, "paper");
    eprintln!("guesser told {told:?}; paper's wire counts: {w}");
    // Five at once, then five a second (one more for a budget refilled as the guess came).
    let budget = 5 + (told.took.as_secs_f64() * 5.0).ceil() as u64 + 1;
    assert!(told.wrong >= 5 && told.wrong <= budget, "{told:?}");
    assert_eq!(told.wrong + told.limited, GUESSES as u64);
    assert_eq!(w["join_refused"].as_u64(), Some(told.wrong), "{w}");
    // The guesser's refusals unread, and any of the agent's own while the budget refilled.
    assert!(w["join_rate_limited"].as_u64().unwrap() >= told.limited, "{w}");
    let c = wire_of(clean_wire, "paper");
    assert_eq!((c["join_refused"].as_u64(), c["join_rate_limited"].as_u64()), (Some(0), Some(0)));
    assert_eq!(standing(hit, "paper")["status"], "finished", "{hit}");
    assert_eq!(hit["digest"], clean["digest"], "the guesser changed the race");
}
