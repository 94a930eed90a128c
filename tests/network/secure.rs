//! Transport security end to end (release mode; loopback only, bounded in time): `pitwall
//! secure init` writes a race's CA, accounts, access control and Zenoh files; a `pitwall
//! server --zenoh-config server.json5` listens on TLS; two `pitwall agent` processes with
//! their `agent-<car>.json5` race it. Then the rogues, each asserted:
//! 1. no CA, or plain TCP: the session does not open;
//! 2. TLS with no user/password, or a wrong password: refused;
//! 3. car b's account publishing on car a's keys (and the viewer's publishing anywhere):
//!    dropped by the router's ACL: the server never sees them (car a's counters stay at what
//!    the other rogue sent), and car a's trajectory and the race digest equal the clean race's;
//! 4. car a's own account without car a's pitwall credential: its joins are refused, and its
//!    commands (no session key) are rejected and counted as `bad_proof` in `wire.json`, with
//!    the server's warning line;
//! 5. car b's account answering `info` and car a's `join` beside the server, and publishing
//!    ticks and `race_over` events: dropped by the router; the agents race on (car a
//!    finishes), to the clean race's digest.
//!
//! Readiness comes from the processes' lines and Zenoh's matching status; the rogues flush
//! with a `standings` query, whose reply the race loop sends after it took everything sent
//! before on the same link (as in `wire_fuzz.rs`).
//!
//! The race, its rogues and the files are made here for both of `secure init`'s modes;
//! [`crate::secure_mtls`] races with client certificates (`--auth certificate`).

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use pitwall::net::{self, free_loopback_port, Mode, NetArgs};
use pitwall::proto::{
    self, keys, CarId, Command, RaceId, SolveStats, SolveStatus, Standings, Version,
};
use pitwall::secure::Auth;
use zenoh::qos::CongestionControl;
use zenoh::query::{Query, Queryable};
use zenoh::{Config, Session, Wait};

use crate::support::procs::{self, json, repo, strings, Proc, LIMIT};
use crate::support::shared;

pub(crate) const RACE: &str = "secure";
const CREDENTIALS: [(&str, &str, &str); 2] = [
    ("a", "nmpc-paper.toml", "pitwall-cred-a-5b1e"),
    ("b", "pure-pursuit.toml", "pitwall-cred-b-93c0"),
];
/// Forged commands per publisher per round, and rounds: a round stays below the server's
/// per-car queue (64), so that every message that reaches the server is counted.
pub(crate) const ROUND: u64 = 32;
pub(crate) const ROUNDS: u64 = 3;
/// How long a refused session may take to fail (Zenoh's open timeout is 10 s).
pub(crate) const OPEN_LIMIT: Duration = Duration::from_secs(30);

pub(crate) fn scenario(dir: &Path) -> PathBuf {
    let mut text = format!(
        "name = \"secure\"\ntrack = {:?}\nseed = 7\nlaps = 3\ntime_limit_s = 150\n",
        repo("tracks/paper-track1.csv")
    );
    for (id, profile, credential) in CREDENTIALS {
        text += &format!(
            "\n[[cars]]\nid = \"{id}\"\nprofile = {:?}\ncredential = \"{credential}\"\n",
            repo(&format!("agents/{profile}"))
        );
    }
    let path = dir.join("secure.toml");
    std::fs::write(&path, text).unwrap();
    path
}

/// `pitwall secure init SCENARIO --out KEYS` with `extra` flags.
pub(crate) fn spawn_init(name: &str, scenario: &Path, keys: &Path, extra: &[&str]) -> Proc {
    let (scenario, keys) = (scenario.display().to_string(), keys.display().to_string());
    let mut args = strings(&["secure", "init", &scenario, "--out", &keys]);
    args.extend(strings(extra));
    Proc::spawn(name, &args)
}

/// `pitwall secure init --auth AUTH` into `dir/keys` for a TLS listener on `port`.
pub(crate) fn init(dir: &Path, scenario: &Path, port: u16, auth: Auth) -> PathBuf {
    let keys = dir.join("keys");
    let listen = format!("tls/127.0.0.1:{port}");
    let auth = match auth {
        Auth::Password => "password",
        Auth::Certificate => "certificate",
    };
    let flags = ["--race", RACE, "--listen", &listen, "--auth", auth];
    spawn_init("secure init", scenario, &keys, &flags).succeeds();
    keys
}

fn server(scenario: &Path, keys: &Path, out: &Path) -> Proc {
    let s = Proc::spawn(
        "server",
        &strings(&[
            "server",
            &scenario.display().to_string(),
            "--race-id",
            RACE,
            "--out",
            &out.display().to_string(),
            "--zenoh-config",
            &keys.join("server.json5").display().to_string(),
            "--no-multicast-scouting",
        ]),
    );
    s.wait_line("ready line", |l| pitwall::server::launch::is_ready_line(l, RACE));
    s
}

fn agents(keys: &Path, port: u16) -> Vec<Proc> {
    CREDENTIALS
        .iter()
        .map(|(car, profile, credential)| {
            let args = strings(&[
                "agent",
                "--race",
                RACE,
                "--car",
                car,
                "--profile",
                &repo(&format!("agents/{profile}")),
                "--zenoh-config",
                &keys.join(format!("agent-{car}.json5")).display().to_string(),
                "--connect",
                &format!("tls/127.0.0.1:{port}"),
                "--credential",
                &format!("{car}={credential}"),
                "--no-multicast-scouting",
                // A loopback race of two cars runs at about 60x real time: 1 ms more per step
                // (which changes no input) gives the rogues a race that lasts seconds.
                "--extra-compute-ms",
                "1",
            ]);
            Proc::spawn(&format!("agent {car}"), &args)
        })
        .collect()
}

/// The client configuration of a file `secure init` wrote.
pub(crate) fn client(keys: &Path, file: &str) -> Config {
    let args = NetArgs {
        zenoh_config: Some(keys.join(file)),
        no_multicast_scouting: true,
        lease_ms: Some(1000),
        ..NetArgs::default()
    };
    args.config(Mode::Client).unwrap()
}

pub(crate) async fn open(config: Config) -> Session {
    net::open_with_retry(config, Instant::now() + LIMIT).await.unwrap()
}

/// One attempt to open a session that must fail (an error, or no session within the limit).
pub(crate) async fn refused(what: &str, config: Config) {
    match tokio::time::timeout(OPEN_LIMIT, zenoh::open(config)).await {
        Ok(Ok(_)) => panic!("{what}: the session opened"),
        Ok(Err(e)) => eprintln!("{what}: refused: {e}"),
        Err(_) => eprintln!("{what}: no session within {OPEN_LIMIT:?}"),
    }
}

/// The viewer's password, from the dictionary.
fn password(keys: &Path, user: &str) -> String {
    let text = std::fs::read_to_string(keys.join("users.txt")).unwrap();
    let line = text.lines().find(|l| l.starts_with(&format!("{user}:"))).unwrap();
    line.split_once(':').unwrap().1.to_owned()
}

/// Cases 1 and 2, against the live TLS server on `port`, with passwords.
async fn strangers_cannot_connect(keys: &Path, port: u16) {
    let pw = password(keys, "viewer");
    let tls = format!("tls/127.0.0.1:{port}");
    let hand = |endpoint: &str, auth: serde_json::Value| {
        let text = serde_json::json!({
            "mode": "client",
            "connect": { "endpoints": [endpoint] },
            "scouting": { "multicast": { "enabled": false }, "gossip": { "enabled": false } },
            "transport": { "auth": { "usrpwd": auth } },
        });
        Config::from_json5(&text.to_string()).unwrap()
    };
    let account = serde_json::json!({ "user": "viewer", "password": pw });
    let no_ca = hand(&tls, account.clone());
    let plain = hand(&format!("tcp/127.0.0.1:{port}"), account);
    let mut anonymous = client(keys, "viewer.json5");
    anonymous.insert_json5("transport/auth/usrpwd", "{}").unwrap();
    let mut wrong = client(keys, "viewer.json5");
    wrong.insert_json5("transport/auth/usrpwd/password", "\"not-the-password\"").unwrap();
    tokio::join!(
        refused("1: TLS without the race's CA", no_ca),
        refused("1: plain TCP to the TLS listener", plain),
        refused("2: TLS without user/password", anonymous),
        refused("2: TLS with a wrong password", wrong),
    );
    // The same with everything right opens: the refusals were the missing piece's doing.
    let viewer = open(client(keys, "viewer.json5")).await;
    viewer.close().await.unwrap();
}

fn forged(car: &str) -> Vec<u8> {
    let stats = SolveStats {
        status: SolveStatus::Converged,
        solve_ms: 1.0,
        inner_iterations: 1,
        outer_iterations: 1,
    };
    proto::encode(&Command {
        v: Version,
        car: CarId::new(car).unwrap(),
        tick: 0,
        input: [1.0, 0.3],
        stats,
        proof: "00112233445566778899aabbccddeeff".into(),
    })
}

/// Case 4 before the agents start: car a's account asks for car a without, then with a
/// wrong, credential; car b's account cannot even ask (no reply: the ACL drops the query).
async fn joins_without_the_credential_are_refused(
    rogue_a: &Session,
    rogue_b: &Session,
    race: &RaceId,
) {
    let a = CarId::new("a").unwrap();
    for (credential, reason) in [("", "needs a credential"), ("guess", "wrong credential")] {
        let request = proto::JoinRequest {
            v: Version,
            car: a.clone(),
            credential: credential.into(),
            agent: "rogue".into(),
        };
        let key = keys::join(race, &a);
        let reply: proto::JoinReply =
            net::query_json_with(rogue_a, &key, &request, LIMIT).await.unwrap();
        match reply.outcome {
            proto::JoinOutcome::Refused { reason: got } => assert!(got.contains(reason), "{got}"),
            other => panic!("a join without the credential was answered {other:?}"),
        }
        let err = net::query_json_with::<_, proto::JoinReply>(
            rogue_b,
            &key,
            &request,
            Duration::from_secs(2),
        )
        .await;
        assert!(err.is_err(), "car b's account got an answer on car a's join key: {err:?}");
    }
}

/// Case 5 before the agents start: car b's account answers `info` and car a's `join` with
/// answers of its own (kept declared for the race). The router drops the declarations (no
/// account may declare a queryable): were they routed, the agents would see two different
/// answers and stop (protocol.md §2.4), and car a would not finish.
async fn rogue_queryables(rogue_b: &Session, race: &RaceId) -> Vec<Queryable<()>> {
    let a = CarId::new("a").unwrap();
    let join = proto::JoinReply {
        v: Version,
        car: a.clone(),
        outcome: proto::JoinOutcome::Accepted { session_key: "0".repeat(32) },
    };
    let answers = [
        (keys::info(race), b"{\"v\":3,\"race\":\"rogue\"}".to_vec()),
        (keys::join(race, &a), proto::encode(&join)),
    ];
    let mut queryables = Vec::new();
    for (key, answer) in answers {
        let q = rogue_b
            .declare_queryable(&key)
            .callback(move |q: Query| {
                let _ = q.reply(q.key_expr().clone(), answer.clone()).wait();
            })
            .await
            .unwrap();
        queryables.push(q);
    }
    queryables
}

/// Case 5 during the race: car b's account publishes ticks (the race's own, a thousand ticks
/// ahead, every car moved) and `race_over` events. The router drops them (only the server's
/// session may put on `tick` and `events`): were they routed, the agents would answer ticks
/// that are not on and leave at the first `race_over`, and car a would not finish.
async fn forge_broadcasts(rogue_b: &Session, race: &RaceId) -> u64 {
    let ticks = rogue_b.declare_subscriber(keys::tick(race)).await.unwrap();
    let tick = net::within("waiting for a tick", LIMIT, ticks.recv_async()).await.unwrap().unwrap();
    let mut tick: proto::Tick = net::decode_sample(&tick).unwrap();
    drop(ticks);
    let tick_pub = rogue_b.declare_publisher(keys::tick(race)).await.unwrap();
    let event_pub = rogue_b.declare_publisher(keys::events(race)).await.unwrap();
    let over = proto::Event {
        v: Version,
        kind: "race_over".into(),
        t: tick.t,
        data: serde_json::json!({ "reason": "all_finished" }),
    };
    for _ in 0..ROUND {
        tick.tick += 1000;
        for c in &mut tick.cars {
            c.state[0] += 1.0;
        }
        tick_pub.put(proto::encode(&tick)).await.unwrap();
        event_pub.put(proto::encode(&over)).await.unwrap();
    }
    ROUND
}

/// Cases 3 and 4 during the race: forged commands from car b's account (on a's and its own
/// key), car a's account (on its own and b's key) and the viewer's (on a's key), in rounds
/// flushed with a standings query. Returns how many went out per publisher.
async fn forge_commands(rogues: &[(&str, &Session)], race: &RaceId) -> u64 {
    let targets = [("b", "a"), ("b", "b"), ("a", "a"), ("a", "b"), ("viewer", "a")];
    let mut pubs = Vec::new();
    for (who, car) in targets {
        let session = rogues.iter().find(|(w, _)| *w == who).unwrap().1;
        let key = keys::cmd(race, &CarId::new(car).unwrap());
        let p = session
            .declare_publisher(key)
            .congestion_control(CongestionControl::Block)
            .await
            .unwrap();
        net::wait_for_subscribers(&p, LIMIT).await.unwrap();
        pubs.push((car, p));
    }
    // The viewer's account may watch: its subscription gets the ticks.
    let viewer = rogues.iter().find(|(w, _)| *w == "viewer").unwrap().1;
    let ticks = viewer.declare_subscriber(keys::tick(race)).await.unwrap();
    net::within("waiting for the first tick", LIMIT, ticks.recv_async()).await.unwrap().unwrap();
    drop(ticks);
    for _ in 0..ROUNDS {
        for (car, p) in &pubs {
            for _ in 0..ROUND {
                p.put(forged(car)).await.unwrap();
            }
        }
        for (who, session) in rogues {
            let s: Standings =
                net::query_json(session, &keys::standings(race), LIMIT).await.unwrap();
            assert!(s.data["over"].is_null(), "{who}: the race ended before the rogues were done");
        }
    }
    ROUNDS * ROUND
}

pub(crate) fn count(wire: &serde_json::Value, car: &str, kind: &str) -> u64 {
    let c = wire["cars"].as_array().unwrap().iter().find(|c| c["car"] == car).unwrap();
    c[kind].as_u64().unwrap_or_else(|| panic!("no {kind} in {c}"))
}

/// Car `car`'s trajectory in a run folder's telemetry: tick, time, state and inputs.
pub(crate) fn trajectory(run: &Path, car: &str) -> Vec<String> {
    let text = std::fs::read_to_string(run.join("telemetry.csv")).unwrap();
    text.lines()
        .skip(1)
        .filter(|l| l.split(',').nth(2) == Some(car))
        .map(|l| l.split(',').take(11).collect::<Vec<_>>().join(","))
        .collect()
}

/// A finished race: its run folder, digest, `wire.json` and the server's log.
pub(crate) struct Race {
    pub(crate) run: PathBuf,
    pub(crate) digest: String,
    pub(crate) wire: serde_json::Value,
    pub(crate) log: String,
}

/// A race secured by `secure init --auth AUTH` in `dir/name`; `attacked`, with the strangers
/// (cases 1 and 2, or their client-certificate counterparts) and the rogues (cases 3, 4).
pub(crate) async fn race(dir: &Path, name: &str, auth: Auth, attacked: bool) -> Race {
    let port = free_loopback_port().unwrap();
    let scenario = scenario(dir);
    let keys = init(&dir.join(name), &scenario, port, auth);
    let run = dir.join(name).join("run");
    let (s, k, r) = (scenario.clone(), keys.clone(), run.clone());
    let mut srv = tokio::task::spawn_blocking(move || server(&s, &k, &r)).await.unwrap();
    let race = RaceId::new(RACE).unwrap();
    let mut forged_each = 0;
    let agents = if attacked {
        match auth {
            Auth::Password => strangers_cannot_connect(&keys, port).await,
            Auth::Certificate => {
                crate::secure_mtls::strangers_cannot_connect(&scenario, &keys, port).await
            }
        }
        let rogue_a = open(client(&keys, "agent-a.json5")).await;
        let rogue_b = open(client(&keys, "agent-b.json5")).await;
        let viewer = open(client(&keys, "viewer.json5")).await;
        joins_without_the_credential_are_refused(&rogue_a, &rogue_b, &race).await;
        let queryables = rogue_queryables(&rogue_b, &race).await;
        let agents = agents(&keys, port);
        let broadcasts = forge_broadcasts(&rogue_b, &race).await;
        let rogues = [("b", &rogue_b), ("a", &rogue_a), ("viewer", &viewer)];
        forged_each = forge_commands(&rogues, &race).await;
        eprintln!("{broadcasts} forged ticks and race_over events from car b's account");
        drop(queryables);
        for s in [rogue_a, rogue_b, viewer] {
            s.close().await.unwrap();
        }
        agents
    } else {
        agents(&keys, port)
    };
    let (srv, _agents) = tokio::task::spawn_blocking(move || {
        srv.succeeds();
        let mut agents = agents;
        for a in &mut agents {
            a.succeeds();
        }
        (srv, agents)
    })
    .await
    .unwrap();
    let results = json(&run.join("results.json"));
    assert_eq!(results["aborted"], false, "{results}");
    // The leader finishes; pure pursuit is a lap down when the grace ends, still running.
    assert_eq!(procs::standing(&results, "a")["status"], "finished", "{results}");
    assert_ne!(procs::standing(&results, "b")["status"], "retired", "{results}");
    let wire = json(&run.join("wire.json"));
    if attacked {
        eprintln!("{forged_each} forged commands per rogue publisher; wire.json: {wire}");
    }
    Race { run, digest: results["digest"].as_str().unwrap().to_owned(), wire, log: srv.log() }
}

#[tokio::test(flavor = "multi_thread")]
async fn over_tls_only_the_right_account_and_credential_move_a_car() {
    let _turn = shared();
    let tmp = tempfile::tempdir().unwrap();
    let clean = race(tmp.path(), "clean", Auth::Password, false).await;
    let attacked = race(tmp.path(), "attacked", Auth::Password, true).await;
    the_rogues_changed_nothing(&clean, &attacked);
}

/// Cases 3 and 4 asserted on a race with rogues and one without (in either mode).
pub(crate) fn the_rogues_changed_nothing(clean: &Race, attacked: &Race) {
    let sent = ROUNDS * ROUND;
    // 3: car b's and the viewer's forgeries on car a's key never reached the server; car a's
    // bad proofs are exactly car a's own account's (case 4), car b's exactly car b's account's.
    assert_eq!(count(&attacked.wire, "a", "bad_proof"), sent, "{}", attacked.wire);
    assert_eq!(count(&attacked.wire, "b", "bad_proof"), sent, "{}", attacked.wire);
    // Car a's account's two joins without the credential (case 4) are counted; car b's
    // account's join on car a's key never reached the server (dropped by the ACL).
    assert_eq!(count(&attacked.wire, "a", "join_refused"), 2, "{}", attacked.wire);
    assert_eq!(count(&clean.wire, "a", "join_refused"), 0, "{}", clean.wire);
    for car in ["a", "b"] {
        for kind in ["malformed", "wrong_version", "out_of_range", "oversize", "overflow"] {
            assert_eq!(count(&attacked.wire, car, kind), 0, "{car} {kind}: {}", attacked.wire);
        }
        assert_eq!(count(&clean.wire, car, "bad_proof"), 0, "{}", clean.wire);
    }
    assert_eq!(attacked.wire["unknown_car"].as_u64(), Some(0), "{}", attacked.wire);
    // Nothing the rogues did moved a car.
    assert_eq!(attacked.digest, clean.digest, "the rogues changed the race");
    assert_eq!(trajectory(&attacked.run, "a"), trajectory(&clean.run, "a"));
    assert!(!trajectory(&clean.run, "a").is_empty());
    // 4: the rejections are security events in the server's log, not silence.
    for car in ["a", "b"] {
        assert!(
            attacked.log.lines().any(|l| l.contains(&format!("car {car}: dropping commands"))),
            "no warning for car {car}:\n{}",
            attacked.log
        );
    }
    assert!(!attacked.log.contains("panicked"), "{}", attacked.log);
}
