//! Zenoh's TLS link under load in both directions at once (release mode; loopback only,
//! bounded in time). A router on TLS and a client trusting only its CA each publish a long
//! numbered stream to the other, at the same time; each side must receive the other's
//! stream whole and in order, on one session that never drops.
//!
//! This is the load under which the published zenoh-link-tls 1.10.2 races its reading task
//! against its writing task on one rustls connection (upstream eclipse-zenoh/zenoh#2557): a
//! write that overlaps a read sees rustls' state half swapped, and either fails (the link
//! closes, the client reconnects, samples are lost) or aborts the process. pitwall builds
//! against the patched copy in `patches/zenoh-link-tls` (see its PATCHED.md); this test is
//! what tells the two apart.

use std::path::Path;
use std::time::{Duration, Instant};

use pitwall::net::{self, free_loopback_port, open_with_retry};
use pitwall::secure::certs;
use serde_json::json;
use tokio::sync::mpsc;
use zenoh::pubsub::Subscriber;
use zenoh::qos::CongestionControl;
use zenoh::{Config, Session};

use crate::support::shared;

/// Samples per direction, and the bytes of each: enough TLS records both ways that reads and
/// writes overlap thousands of times.
const SAMPLES: u32 = 20_000;
const SAMPLE_BYTES: usize = 2048;
/// Generous for about 80 MB of TLS on a shared 2-core machine.
const LIMIT: Duration = Duration::from_secs(120);

fn config(body: serde_json::Value) -> Config {
    Config::from_json5(&body.to_string()).expect("a valid Zenoh config")
}

async fn open(config: Config) -> Session {
    let deadline = Instant::now() + LIMIT;
    net::within("opening a TLS session", LIMIT, open_with_retry(config, deadline))
        .await
        .unwrap_or_else(|e| panic!("{e}"))
        .expect("opening a TLS session")
}

/// A router on TLS at a free loopback port, and a client that trusts only its CA; the PEM
/// files go to `dir`.
async fn router_and_client(dir: &Path) -> (Session, Session) {
    let port = free_loopback_port().expect("a free port");
    let endpoint = format!("tls/127.0.0.1:{port}");
    let issued = certs::issue("tls-link", &["127.0.0.1".to_string()], &[]).expect("certificates");
    let pem = |name: &str, text: &str| {
        let path = dir.join(name);
        std::fs::write(&path, text).expect("writing a PEM file");
        path.display().to_string()
    };
    let scouting = json!({ "multicast": { "enabled": false }, "gossip": { "enabled": false } });
    let router = config(json!({
        "mode": "router",
        "listen": { "endpoints": [endpoint] },
        "scouting": scouting,
        "transport": { "link": { "tls": {
            "listen_certificate": pem("server.pem", &issued.server.cert_pem),
            "listen_private_key": pem("server-key.pem", &issued.server.key_pem),
        } } },
    }));
    let client = config(json!({
        "mode": "client",
        "connect": { "endpoints": [endpoint] },
        "scouting": scouting,
        "transport": { "link": { "tls": {
            "root_ca_certificate": pem("ca.pem", &issued.ca_pem),
        } } },
    }));
    let router = open(router).await;
    let client = open(client).await;
    (router, client)
}

/// Subscribes to `key`: the subscriber (alive while held) and a channel of the sequence
/// numbers received, in order.
async fn receive(
    session: &Session,
    key: &'static str,
) -> (Subscriber<()>, mpsc::UnboundedReceiver<u32>) {
    let (tx, rx) = mpsc::unbounded_channel();
    let subscriber = session
        .declare_subscriber(key)
        .callback(move |sample| {
            let bytes = sample.payload().to_bytes();
            let seq = u32::from_le_bytes(bytes[..4].try_into().expect("4 bytes"));
            assert_eq!(bytes.len(), SAMPLE_BYTES, "sample {seq} arrived cut");
            let _ = tx.send(seq);
        })
        .await
        .expect("declaring a subscriber");
    (subscriber, rx)
}

/// Publishes `SAMPLES` numbered samples on `key`, reliable and blocking when congested (so
/// none is dropped by Zenoh's own choice), once the other side's subscriber matches.
async fn send(session: Session, key: &'static str) {
    let publisher = session
        .declare_publisher(key)
        .congestion_control(CongestionControl::Block)
        .await
        .expect("declaring a publisher");
    net::wait_for_subscribers(&publisher, LIMIT).await.expect("the other side subscribed");
    let mut payload = vec![0xA5_u8; SAMPLE_BYTES];
    for seq in 0..SAMPLES {
        payload[..4].copy_from_slice(&seq.to_le_bytes());
        publisher.put(payload.clone()).await.expect("publishing");
    }
}

/// Waits for `SAMPLES` sequence numbers on `rx` and checks they are 0, 1, 2, ... in order.
async fn all_in_order(what: &str, mut rx: mpsc::UnboundedReceiver<u32>) {
    for want in 0..SAMPLES {
        let got = tokio::time::timeout(LIMIT, rx.recv())
            .await
            .unwrap_or_else(|_| panic!("{what}: sample {want} of {SAMPLES} never came"))
            .expect("the subscriber lives");
        assert_eq!(got, want, "{what}: samples lost or reordered (the link dropped?)");
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn tls_link_carries_both_directions_at_once_whole_and_in_order() {
    let _turn = shared();
    let dir = tempfile::tempdir().expect("a temporary folder");
    let (router, client) = router_and_client(dir.path()).await;
    let (_up, up) = receive(&router, "stress/up").await;
    let (_down, down) = receive(&client, "stress/down").await;
    let writers = [
        tokio::spawn(send(client.clone(), "stress/up")),
        tokio::spawn(send(router.clone(), "stress/down")),
    ];
    tokio::join!(all_in_order("client to router", up), all_in_order("router to client", down));
    for writer in writers {
        writer.await.expect("a publisher finished");
    }
}
