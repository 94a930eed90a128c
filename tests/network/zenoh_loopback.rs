//! The wire over real Zenoh sessions on loopback: a router (the server's role) and a client (an
//! agent's), on an explicit free port, multicast and gossip scouting off. Every await is under
//! a timeout; readiness comes from Zenoh's own signals (matching status, liveliness, replies),
//! never from sleeping.

use std::time::{Duration, Instant};

use pitwall::net::{
    self, control_publisher, decode_query, decode_sample, events_publisher, free_loopback_port,
    open_with_retry, open_with_retry_observed, put_json, query_json, query_json_with, reply_json,
    wait_for_subscribers, wait_for_token, Mode, NetArgs, NetError,
};
use pitwall::proto::keys;
use pitwall::proto::*;
use pitwall::track::Obstacle;
use zenoh::bytes::Encoding;
use zenoh::sample::SampleKind;
use zenoh::Session;

use crate::support::shared;

/// Generous: loopback operations take milliseconds, but CI shares 2 cores with the build.
const LIMIT: Duration = Duration::from_secs(10);

/// `ztimeout!` in the zenoh tests' spirit: the test fails with what it was waiting for.
macro_rules! within {
    ($what:expr, $fut:expr) => {
        net::within($what, LIMIT, $fut).await.unwrap_or_else(|e| panic!("{e}"))
    };
}

fn deadline() -> Instant {
    Instant::now() + LIMIT
}

fn race() -> RaceId {
    RaceId::new("loopback").unwrap()
}

fn car(id: &str) -> CarId {
    CarId::new(id).unwrap()
}

async fn open(args: NetArgs, default_mode: Mode) -> Session {
    let config = args.config(default_mode).expect("building the Zenoh config");
    within!("opening a session", open_with_retry(config, deadline())).expect("opening a session")
}

/// A router on a free loopback port and a client connected to it.
async fn router_and_client() -> (Session, Session) {
    let port = free_loopback_port().expect("finding a free port");
    let router = open(NetArgs::loopback_router(port), Mode::Router).await;
    let client = open(NetArgs::loopback_client(port), Mode::Client).await;
    (router, client)
}

fn race_info() -> RaceInfo {
    RaceInfo {
        v: Version,
        race: race(),
        track: TrackInfo { name: "oval".into(), csv: "0,0,1,1\n1,0,1,1\n1,1,1,1\n".into() },
        obstacles: vec![Obstacle { x: 0.5, y: 0.5, radius: 0.1 }],
        laps: 2,
        ts: 0.033,
        time_limit_s: 60.0,
        clock: ClockMode::Lockstep,
        cars: vec![
            CarSlot { id: car("blue"), profile: "nmpc-paper".into(), taken: false, lidar: None },
            CarSlot { id: car("red"), profile: "pure-pursuit".into(), taken: true, lidar: None },
        ],
        plans: false,
    }
}

#[tokio::test(flavor = "multi_thread")]
async fn a_client_gets_race_info_and_joins_through_queryables() {
    let _turn = shared();
    let (router, client) = router_and_client().await;
    let r = race();

    let info = race_info();
    let info_q = within!("declaring the info queryable", router.declare_queryable(keys::info(&r)))
        .expect("declaring the info queryable");
    let served = info.clone();
    let info_task = tokio::spawn(async move {
        while let Ok(q) = info_q.recv_async().await {
            reply_json(&q, &served).await.expect("replying race info");
        }
    });

    // One queryable for every car's join, as the server has it; the car comes from the key.
    let join_q =
        within!("declaring the join queryable", router.declare_queryable(keys::join_all(&r)))
            .expect("declaring the join queryable");
    let jr = r.clone();
    let join_task = tokio::spawn(async move {
        while let Ok(q) = join_q.recv_async().await {
            let key_car =
                keys::car_of(&jr, q.key_expr().as_str()).expect("a join key names its car");
            let outcome = match decode_query::<JoinRequest>(&q) {
                Ok(req) if req.car != key_car => {
                    JoinOutcome::Refused { reason: "payload car differs from key".into() }
                }
                Ok(req) if req.credential == "s3cret" => {
                    JoinOutcome::Accepted { session_key: format!("session-{}", req.car) }
                }
                Ok(_) => JoinOutcome::Refused { reason: "bad credential".into() },
                Err(e) => JoinOutcome::Refused { reason: e.to_string() },
            };
            let reply = JoinReply { v: Version, car: key_car, outcome };
            reply_json(&q, &reply).await.expect("replying to a join");
        }
    });

    let got: RaceInfo =
        within!("querying info", query_json(&client, &keys::info(&r), LIMIT)).expect("race info");
    assert_eq!(got, info);

    let blue = car("blue");
    let ask = |credential: &str| JoinRequest {
        v: Version,
        car: blue.clone(),
        credential: credential.into(),
        agent: "zenoh_loopback test".into(),
    };
    let reply: JoinReply =
        within!("joining", query_json_with(&client, &keys::join(&r, &blue), &ask("s3cret"), LIMIT))
            .expect("join reply");
    assert_eq!(reply.outcome, JoinOutcome::Accepted { session_key: "session-blue".into() });
    let reply: JoinReply = within!(
        "joining with a bad credential",
        query_json_with(&client, &keys::join(&r, &blue), &ask("guess"), LIMIT)
    )
    .expect("join reply");
    assert_eq!(reply.outcome, JoinOutcome::Refused { reason: "bad credential".into() });

    // Nobody serves another race: the query ends with a clear error, not a hang.
    let other = RaceId::new("nobody-here").unwrap();
    let err = within!(
        "querying a race nobody serves",
        query_json::<RaceInfo>(&client, &keys::info(&other), Duration::from_millis(300))
    )
    .unwrap_err();
    assert!(matches!(err, NetError::NoReply { .. }), "{err}");
    assert!(err.to_string().contains("pitwall/nobody-here/info"), "{err}");

    within!("closing the client", client.close()).expect("closing the client");
    within!("closing the router", router.close()).expect("closing the router");
    info_task.abort();
    join_task.abort();
}

#[tokio::test(flavor = "multi_thread")]
async fn ticks_reach_the_client_and_commands_reach_the_router() {
    let _turn = shared();
    let (router, client) = router_and_client().await;
    let (r, blue) = (race(), car("blue"));

    // Server → agent: the tick, on the control-loop publisher.
    let ticks = within!("subscribing to ticks", client.declare_subscriber(keys::tick(&r)))
        .expect("subscribing to ticks");
    let tick_pub = control_publisher(&router, keys::tick(&r)).await.expect("tick publisher");
    wait_for_subscribers(&tick_pub, LIMIT).await.expect("the agent's tick subscriber");
    let tick = Tick {
        v: Version,
        tick: 12,
        t: 0.396,
        sent_ns: 1_700_000_000_000_000_000,
        cars: vec![CarTick {
            id: blue.clone(),
            state: [1.25, -3.5, 0.785, 2.0, 0.01, -0.2],
            status: CarStatus::Running,
            laps: 0,
        }],
    };
    put_json(&tick_pub, &tick).await.expect("publishing a tick");
    let sample = within!("receiving the tick", ticks.recv_async()).expect("tick sample");
    assert_eq!(sample.encoding(), &Encoding::APPLICATION_JSON);
    assert_eq!(decode_sample::<Tick>(&sample).expect("decoding the tick"), tick);

    // Agent → server: the command, on the server's one wildcard subscriber.
    let cmds = within!("subscribing to commands", router.declare_subscriber(keys::cmd_all(&r)))
        .expect("subscribing to commands");
    let cmd_pub = control_publisher(&client, keys::cmd(&r, &blue)).await.expect("cmd publisher");
    wait_for_subscribers(&cmd_pub, LIMIT).await.expect("the server's command subscriber");
    let cmd = Command {
        v: Version,
        car: blue.clone(),
        tick: 12,
        input: [0.8, -0.05],
        stats: SolveStats {
            status: SolveStatus::Converged,
            solve_ms: 4.5,
            inner_iterations: 37,
            outer_iterations: 1,
        },
        proof: "session-blue".into(),
    };
    put_json(&cmd_pub, &cmd).await.expect("publishing a command");
    let sample = within!("receiving the command", cmds.recv_async()).expect("command sample");
    assert_eq!(keys::car_of(&r, sample.key_expr().as_str()), Some(blue.clone()));
    let got = decode_sample::<Command>(&sample).expect("decoding the command");
    assert_eq!(got.validate(), Ok(()));
    assert_eq!(got, cmd);

    // Events go on the blocking publisher; same JSON path.
    let events = within!("subscribing to events", client.declare_subscriber(keys::events(&r)))
        .expect("subscribing to events");
    let ev_pub = events_publisher(&router, keys::events(&r)).await.expect("events publisher");
    wait_for_subscribers(&ev_pub, LIMIT).await.expect("the viewer's event subscriber");
    let ev =
        Event { v: Version, kind: "lap".into(), t: 30.1, data: serde_json::json!({"car": "blue"}) };
    put_json(&ev_pub, &ev).await.expect("publishing an event");
    let sample = within!("receiving the event", events.recv_async()).expect("event sample");
    assert_eq!(decode_sample::<Event>(&sample).expect("decoding the event"), ev);

    within!("closing the client", client.close()).expect("closing the client");
    within!("closing the router", router.close()).expect("closing the router");
}

#[tokio::test(flavor = "multi_thread")]
async fn an_agent_token_appears_and_vanishes_with_its_session() {
    let _turn = shared();
    let (router, client) = router_and_client().await;
    let (r, blue) = (race(), car("blue"));

    let presence = within!(
        "declaring the liveliness subscriber",
        router.liveliness().declare_subscriber(keys::agents_all(&r)).history(true)
    )
    .expect("declaring the liveliness subscriber");

    let token_key = keys::agent_token(&r, &blue);
    let _token =
        within!("declaring the agent token", client.liveliness().declare_token(token_key.clone()))
            .expect("declaring the agent token");

    let joined =
        within!("seeing the token appear", presence.recv_async()).expect("liveliness sample");
    assert_eq!(joined.kind(), SampleKind::Put);
    assert_eq!(joined.key_expr().as_str(), token_key);
    assert_eq!(keys::car_of(&r, joined.key_expr().as_str()), Some(blue.clone()));

    // The helper sees a token that is already there (history).
    let seen = wait_for_token(&router, &keys::agents_all(&r), LIMIT).await.expect("wait_for_token");
    assert_eq!(seen, token_key);

    // The agent goes away (its session closes, the token with it): the server is told.
    within!("closing the client", client.close()).expect("closing the client");
    let left =
        within!("seeing the token vanish", presence.recv_async()).expect("liveliness sample");
    assert_eq!(left.kind(), SampleKind::Delete);
    assert_eq!(left.key_expr().as_str(), token_key);
    // ...and a late look finds no token: the wait ends in a timeout that names the key.
    let err = within!(
        "looking for a vanished token",
        wait_for_token(&router, &token_key, Duration::from_millis(200))
    )
    .unwrap_err();
    assert!(
        matches!(err, NetError::Timeout { .. }) && err.to_string().contains(&token_key),
        "{err}"
    );

    within!("closing the router", router.close()).expect("closing the router");
}

#[tokio::test(flavor = "multi_thread")]
async fn a_client_started_before_its_router_connects_by_retrying() {
    let _turn = shared();
    let port = free_loopback_port().expect("finding a free port");
    let client_config = NetArgs::loopback_client(port).config(Mode::Client).expect("client config");

    // The client starts first and tells us when its first attempt has failed: only then does
    // the router come up, so the connection below is the retry's doing.
    let (failed_tx, failed_rx) = tokio::sync::oneshot::channel::<String>();
    let mut failed_tx = Some(failed_tx);
    let client_task =
        tokio::spawn(open_with_retry_observed(client_config, deadline(), move |_, e| {
            if let Some(tx) = failed_tx.take() {
                let _ = tx.send(e.to_string());
            }
        }));
    let first_error =
        within!("the client's first failed attempt", failed_rx).expect("first failure");
    assert!(!first_error.is_empty());

    let router = open(NetArgs::loopback_router(port), Mode::Router).await;
    let client = within!("the client's retry", client_task)
        .expect("the client task")
        .expect("the client opened after retrying");

    let routers: Vec<_> =
        within!("listing the client's routers", client.info().routers_zid()).collect();
    let router_zid = within!("reading the router's id", router.info().zid());
    assert_eq!(routers, vec![router_zid]);

    within!("closing the client", client.close()).expect("closing the client");
    within!("closing the router", router.close()).expect("closing the router");
}

#[tokio::test(flavor = "multi_thread")]
async fn opening_gives_up_at_the_deadline_and_says_where_it_tried() {
    let _turn = shared();
    let port = free_loopback_port().expect("finding a free port");
    let config = NetArgs::loopback_client(port).config(Mode::Client).expect("client config");
    let started = Instant::now();
    let err = within!(
        "giving up on a router that never comes",
        open_with_retry(config, Instant::now() + Duration::from_millis(300))
    )
    .err()
    .expect("no router: opening must fail");
    assert!(started.elapsed() < Duration::from_secs(5));
    let msg = err.to_string();
    assert!(matches!(err, NetError::Open { attempts, .. } if attempts >= 2), "{msg}");
    assert!(msg.contains(&format!("127.0.0.1:{port}")) && msg.contains("in client mode"), "{msg}");
}

/// A router configured by `NetArgs` reassembles at most the protocol's largest message: a
/// client's 8 MiB publication is dropped by Zenoh before it reaches anyone (instead of the
/// router buffering up to Zenoh's default of 1 GiB per link), and the link goes on carrying
/// the next one. The publisher blocks rather than drops when its queue is full: with Zenoh's
/// default (drop), a loaded machine's queue may still hold the 8 MiB's fragments when the
/// small message comes, and drop that instead.
#[tokio::test(flavor = "multi_thread")]
async fn a_router_drops_what_is_larger_than_any_message_and_keeps_the_link() {
    let _turn = shared();
    let (router, client) = router_and_client().await;
    let key = "pitwall/loopback/car/blue/cmd";
    let sub = within!("subscribing", router.declare_subscriber(key)).expect("subscriber");
    let publisher = within!(
        "declaring",
        client.declare_publisher(key).congestion_control(zenoh::qos::CongestionControl::Block)
    )
    .expect("publisher");
    within!("matching", wait_for_subscribers(&publisher, LIMIT)).expect("matching");
    within!("publishing 8 MiB", publisher.put(vec![b'x'; 8 << 20])).expect("put");
    within!("publishing a small one", publisher.put(b"small".to_vec())).expect("put");
    let got = within!("receiving", sub.recv_async()).expect("a sample");
    assert_eq!(got.payload().to_bytes().as_ref(), b"small");
}
