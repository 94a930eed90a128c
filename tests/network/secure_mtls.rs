//! Mutual TLS end to end (release mode; loopback only, bounded in time): the race of
//! [`crate::secure`] with `pitwall secure init --auth certificate`, where every account is a
//! client certificate signed by the race's CA (common name `car-<car>` or `viewer`) and the
//! server's listener asks for one. The strangers, each asserted:
//! 1. TLS trusting the race's CA, but no client certificate: the session does not open;
//! 2. car a's common name on a certificate from another race's CA (a second `secure init`
//!    folder, same race id): the session does not open; nor does that folder's agent file as
//!    it is (it trusts the other CA, not this server).
//!
//! And the same rogues as over passwords ([`crate::secure`], cases 3 and 4), now holding
//! certificates: car b's certificate publishing on car a's keys is dropped by the router's
//! ACL (it matches `cert_common_names`); car a's bad proofs are exactly what car a's own
//! holder sent; the digest and car a's trajectory equal the clean race's.
//!
//! Races alone on the machine: two races, each with six sessions of rogues beside it.

use std::path::Path;

use pitwall::secure::Auth;
use zenoh::Config;

use crate::secure::{self, open, refused, spawn_init, RACE};
use crate::support::alone;

/// A client configuration written by hand with file names, as a tool without pitwall's files
/// would: TLS to `port` trusting `ca`, presenting `cert` (certificate, key) if given.
fn by_files(port: u16, ca: &Path, cert: Option<(&Path, &Path)>) -> Config {
    let mut tls = serde_json::json!({ "root_ca_certificate": ca });
    if let Some((cert, key)) = cert {
        tls["enable_mtls"] = true.into();
        tls["connect_certificate"] = serde_json::json!(cert);
        tls["connect_private_key"] = serde_json::json!(key);
    }
    let text = serde_json::json!({
        "mode": "client",
        "connect": { "endpoints": [format!("tls/127.0.0.1:{port}")] },
        "scouting": { "multicast": { "enabled": false }, "gossip": { "enabled": false } },
        "transport": { "link": { "tls": tls } },
    });
    Config::from_json5(&text.to_string()).unwrap()
}

/// Cases 1 and 2 with client certificates, against the live server on `port` whose folder is
/// `keys`. The second race's folder is written beside it, from the same `scenario`.
pub(crate) async fn strangers_cannot_connect(scenario: &Path, keys: &Path, port: u16) {
    let other = keys.with_file_name("other-race");
    let listen = format!("tls/127.0.0.1:{port}");
    let flags = ["--race", RACE, "--listen", &listen, "--auth", "certificate"];
    spawn_init("second secure init", scenario, &other, &flags).succeeds();
    let ca = keys.join("ca.pem");
    let foreign = (other.join("car-a.pem"), other.join("car-a-key.pem"));
    tokio::join!(
        refused("1: the race's CA, no client certificate", by_files(port, &ca, None)),
        refused(
            "2: car a's name, certificate from another race's CA",
            by_files(port, &ca, Some((&foreign.0, &foreign.1))),
        ),
        refused("2: another race's agent-a.json5", secure::client(&other, "agent-a.json5")),
    );
    // The same with this race's certificate opens: the refusals were the certificate's doing
    // (and the .pem files work for a tool that takes files).
    let mine = (keys.join("car-a.pem"), keys.join("car-a-key.pem"));
    let session = open(by_files(port, &ca, Some((&mine.0, &mine.1)))).await;
    session.close().await.unwrap();
}

#[tokio::test(flavor = "multi_thread")]
async fn over_mutual_tls_only_the_right_certificate_and_credential_move_a_car() {
    let _alone = alone();
    let tmp = tempfile::tempdir().unwrap();
    let clean = secure::race(tmp.path(), "clean", Auth::Certificate, false).await;
    let attacked = secure::race(tmp.path(), "attacked", Auth::Certificate, true).await;
    secure::the_rogues_changed_nothing(&clean, &attacked);
}
