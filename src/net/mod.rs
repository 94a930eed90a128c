//! The Zenoh glue every process that opens a session shares: the command-line flags, the
//! session configuration, opening with retry, the publishers of the two traffic classes, JSON
//! in and out, and readiness signals that replace sleeps.
//!
//! Facts of zenoh 1.10.2 this module is built on:
//! - The server is the router (no separate router binary); agents are clients (or peers).
//! - Zenoh's default listen endpoint binds port 7447 on every interface, so
//!   [`NetArgs::config`] always writes `listen/endpoints` itself.
//! - A client's `open` fails at once when the router is not up yet: [`open_with_retry`].
//! - A `put` right after a remote declaration can be lost: wait with
//!   [`wait_for_subscribers`] or [`wait_for_token`] instead of sleeping.
//! - A hung peer is noticed only after the transport lease (10 s by default):
//!   [`FAST_LEASE_MS`] brings that to about a second.

pub mod exposure;
pub mod zenoh_file;

use std::future::IntoFuture;
use std::path::PathBuf;
use std::time::{Duration, Instant};

use zenoh::bytes::Encoding;
use zenoh::handlers::FifoChannelHandler;
use zenoh::matching::{MatchingListener, MatchingStatus};
use zenoh::pubsub::Publisher;
use zenoh::qos::{CongestionControl, Priority};
use zenoh::query::{ConsolidationMode, Query, QueryTarget};
use zenoh::sample::{Sample, SampleKind};
use zenoh::{Config, Session};

use crate::proto::{decode, encode, DecodeError, Message};

/// Where a router listens when no `--listen` is given: loopback only, on Zenoh's usual port.
/// Serving remote agents is a deliberate `--listen tcp/0.0.0.0:7447`.
pub const DEFAULT_ROUTER_LISTEN: &str = "tcp/127.0.0.1:7447";

/// A transport lease short enough that the server sees a hung agent's token vanish in about a
/// second (the default 10 s would stall a lockstep race that long).
pub const FAST_LEASE_MS: u64 = 1000;

/// First pause of [`open_with_retry`]; doubled after each failure up to [`MAX_BACKOFF`].
const INITIAL_BACKOFF: Duration = Duration::from_millis(20);
const MAX_BACKOFF: Duration = Duration::from_millis(500);
/// Even past its deadline, one open attempt gets this long (an open on loopback takes a few ms).
const MIN_ATTEMPT: Duration = Duration::from_millis(200);

/// What failed on the network, and where.
#[derive(Debug, thiserror::Error)]
pub enum NetError {
    #[error("invalid Zenoh configuration: {0}")]
    Config(String),
    #[error(
        "could not open a Zenoh session in {mode} mode (connect endpoints {endpoints}) after \
         {attempts} attempt(s) over {waited:?}: {last}; is the server (router) running there?"
    )]
    Open { mode: String, endpoints: String, attempts: u32, waited: Duration, last: String },
    #[error("{what}: {source}")]
    Zenoh {
        what: String,
        #[source]
        source: zenoh::Error,
    },
    #[error("timed out after {after:?} {what}")]
    Timeout { what: String, after: Duration },
    #[error("{what}: the Zenoh channel closed (session closed?)")]
    Closed { what: String },
    #[error("{what}: {source}")]
    Decode {
        what: String,
        #[source]
        source: DecodeError,
    },
    #[error("query on {key} was answered with an error: {reason}")]
    Reply { key: String, reason: String },
    #[error("query on {key}: no reply within {after:?} (is the server up and on this race?)")]
    NoReply { key: String, after: Duration },
    /// Two answers to one query that differ: someone besides the server answers the key.
    #[error(
        "query on {key}: two different answers, so someone besides the server answers this \
         key, and neither can be trusted (protocol.md §2.4; in a race secured with `pitwall \
         secure init` only the server may answer): {first} | {second}"
    )]
    TwoAnswers { key: String, first: String, second: String },
    #[error("{what}: {source}")]
    Io {
        what: String,
        #[source]
        source: std::io::Error,
    },
}

fn zerr(what: impl Into<String>) -> impl FnOnce(zenoh::Error) -> NetError {
    let what = what.into();
    move |source| NetError::Zenoh { what, source }
}

/// The role of a session in the Zenoh network.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, clap::ValueEnum)]
pub enum Mode {
    /// Routes for others: the race server.
    Router,
    /// Talks to peers directly and to routers.
    Peer,
    /// Talks only through one router: an agent.
    Client,
}

impl Mode {
    pub fn as_str(self) -> &'static str {
        match self {
            Mode::Router => "router",
            Mode::Peer => "peer",
            Mode::Client => "client",
        }
    }
}

/// The Zenoh flags of every command that opens a session; `#[command(flatten)]` it (as the
/// zenoh examples' `CommonArgs` are), so `server`, `agent` and `race` read them the same way.
#[derive(Debug, Clone, Default, PartialEq, Eq, clap::Args)]
pub struct NetArgs {
    /// Zenoh session mode [default: router for the server, client for an agent].
    #[arg(long, value_enum)]
    pub mode: Option<Mode>,
    /// Endpoint to connect to, e.g. tcp/192.168.1.10:7447 (repeatable).
    #[arg(long = "connect", value_name = "ENDPOINT", value_parser = parse_endpoint)]
    pub connect: Vec<String>,
    /// Endpoint to listen on, e.g. tcp/0.0.0.0:7447 (repeatable) [default: a router listens
    /// on tcp/127.0.0.1:7447 only; peers and clients do not listen].
    #[arg(long = "listen", value_name = "ENDPOINT", value_parser = parse_endpoint)]
    pub listen: Vec<String>,
    /// Disable multicast (and gossip) scouting: find the router only through --connect.
    #[arg(long)]
    pub no_multicast_scouting: bool,
    /// Transport lease in ms: how long a silent peer is still considered alive
    /// [Zenoh's default: 10000].
    #[arg(long, value_name = "MS", value_parser = clap::value_parser!(u64).range(100..))]
    pub lease_ms: Option<u64>,
    /// Zenoh's own JSON5 configuration file as the base (TLS, user/password or client
    /// certificates, access control: see `pitwall secure init`); the flags above are applied
    /// on top of it. Relative file names in it are taken from the file's folder. A file that
    /// sets listen (or connect) endpoints keeps them unless --listen (or --connect) is given.
    #[arg(long, value_name = "FILE")]
    pub zenoh_config: Option<PathBuf>,
}

/// Checks an endpoint when the command line is parsed, so that a typo is reported with the
/// flag that carried it rather than when the session opens.
fn parse_endpoint(s: &str) -> Result<String, String> {
    s.parse::<zenoh::config::EndPoint>()
        .map(|_| s.to_string())
        .map_err(|e| format!("{s:?} is not a Zenoh endpoint (like tcp/127.0.0.1:7447): {e}"))
}

/// The loopback endpoint for `port`: what `pitwall race` and the tests use.
pub fn loopback_endpoint(port: u16) -> String {
    format!("tcp/127.0.0.1:{port}")
}

impl NetArgs {
    /// A router on `127.0.0.1:port`: no scouting, fast lease. For `pitwall race` and tests.
    pub fn loopback_router(port: u16) -> Self {
        Self {
            mode: Some(Mode::Router),
            connect: Vec::new(),
            listen: vec![loopback_endpoint(port)],
            no_multicast_scouting: true,
            lease_ms: Some(FAST_LEASE_MS),
            zenoh_config: None,
        }
    }

    /// A client of the router on `127.0.0.1:port`: no scouting, fast lease.
    pub fn loopback_client(port: u16) -> Self {
        Self {
            mode: Some(Mode::Client),
            connect: vec![loopback_endpoint(port)],
            listen: Vec::new(),
            no_multicast_scouting: true,
            lease_ms: Some(FAST_LEASE_MS),
            zenoh_config: None,
        }
    }

    /// The mode in force: the flag, else the command's default.
    pub fn mode_or(&self, default_mode: Mode) -> Mode {
        self.mode.unwrap_or(default_mode)
    }

    /// The Zenoh configuration these flags describe.
    ///
    /// The base is `--zenoh-config` (Zenoh's own JSON5 file: TLS, user/password or client
    /// certificates, access control), else Zenoh's defaults; the flags are applied on top.
    /// The mode is always set (the flag, else the command's role). Always writes
    /// `listen/endpoints` (Zenoh's default binds 7447 on every interface), unless the file sets
    /// them and no `--listen` is given: the `--listen` endpoints, else
    /// [`DEFAULT_ROUTER_LISTEN`] for a router and nothing for a peer or client.
    /// `--no-multicast-scouting` turns off gossip scouting as well, so that the session talks
    /// only to the endpoints given. Refuses a client with nothing to connect to.
    pub fn config(&self, default_mode: Mode) -> Result<Config, NetError> {
        let mode = self.mode_or(default_mode);
        let (mut config, file) = match &self.zenoh_config {
            Some(path) => zenoh_file::load(path)?,
            None => (Config::default(), zenoh_file::Sets::default()),
        };
        if mode == Mode::Client
            && self.connect.is_empty()
            && !file.connect
            && self.no_multicast_scouting
        {
            return Err(NetError::Config(
                "client mode with multicast scouting off has no way to find a router: \
                 give --connect ENDPOINT (e.g. --connect tcp/127.0.0.1:7447)"
                    .into(),
            ));
        }
        insert(&mut config, "mode", serde_json::json!(mode.as_str()))?;
        if !self.connect.is_empty() {
            insert(&mut config, "connect/endpoints", serde_json::json!(self.connect))?;
        }
        if !self.listen.is_empty() || !file.listen {
            let listen: Vec<String> = if !self.listen.is_empty() {
                self.listen.clone()
            } else if mode == Mode::Router {
                vec![DEFAULT_ROUTER_LISTEN.to_string()]
            } else {
                Vec::new()
            };
            insert(&mut config, "listen/endpoints", serde_json::json!(listen))?;
        }
        if self.no_multicast_scouting {
            insert(&mut config, "scouting/multicast/enabled", serde_json::json!(false))?;
            insert(&mut config, "scouting/gossip/enabled", serde_json::json!(false))?;
            // With nothing to scout, waiting for scouted peers only delays `open` (by 500 ms,
            // measured, for a router).
            insert(&mut config, "scouting/delay", serde_json::json!(0))?;
        }
        if let Some(ms) = self.lease_ms {
            insert(&mut config, "transport/link/tx/lease", serde_json::json!(ms))?;
        }
        if mode == Mode::Router {
            // What a peer can make the router reassemble from fragments: Zenoh's default is
            // 1 GiB per link, which any client could fill. The protocol's largest message (the
            // race info) is sent by the server, never received; larger fragments are dropped
            // by Zenoh (and the link kept).
            let max = crate::proto::codec::LARGE_LIMIT;
            insert(&mut config, "transport/link/rx/max_message_size", serde_json::json!(max))?;
        }
        Ok(config)
    }

    /// Whether `--zenoh-config` names a file that sets connect endpoints itself: a caller
    /// that fills in a default `--connect` must not, or the file's endpoints are replaced.
    pub fn file_connects(&self) -> Result<bool, NetError> {
        match &self.zenoh_config {
            Some(path) => Ok(zenoh_file::load(path)?.1.connect),
            None => Ok(false),
        }
    }

    /// The endpoints a router opened with these flags listens on, for its ready line: the
    /// `--listen` endpoints, else the file's, else [`DEFAULT_ROUTER_LISTEN`].
    pub fn router_listen(&self) -> Result<Vec<String>, NetError> {
        if !self.listen.is_empty() {
            return Ok(self.listen.clone());
        }
        if let Some(path) = &self.zenoh_config {
            let (config, file) = zenoh_file::load(path)?;
            if file.listen {
                return Ok(zenoh_file::endpoints(&config, "listen/endpoints", Mode::Router));
            }
        }
        Ok(vec![DEFAULT_ROUTER_LISTEN.to_string()])
    }
}

/// `Config::insert_json5` with the value written by serde_json (JSON is JSON5), so that no
/// user-supplied string is ever spliced into configuration text.
fn insert(config: &mut Config, key: &str, value: serde_json::Value) -> Result<(), NetError> {
    config
        .insert_json5(key, &value.to_string())
        .map_err(|e| NetError::Config(format!("setting {key} = {value}: {e}")))
}

/// Opens a session, retrying with exponential backoff (20 ms doubling to 500 ms) until
/// `deadline`: a client's open fails at once while its router is not up yet, and the processes
/// of a race start in no particular order.
pub async fn open_with_retry(config: Config, deadline: Instant) -> Result<Session, NetError> {
    open_with_retry_observed(config, deadline, |_, _| {}).await
}

/// [`open_with_retry`], calling `on_failure(attempt, error)` after each failed attempt (for
/// logs, and for tests that must know a first attempt failed before they start the router).
pub async fn open_with_retry_observed(
    config: Config,
    deadline: Instant,
    mut on_failure: impl FnMut(u32, &zenoh::Error),
) -> Result<Session, NetError> {
    let started = Instant::now();
    let mut delay = INITIAL_BACKOFF;
    let mut attempts = 0u32;
    loop {
        attempts += 1;
        let budget = deadline.saturating_duration_since(Instant::now()).max(MIN_ATTEMPT);
        let last = match tokio::time::timeout(budget, zenoh::open(config.clone())).await {
            Ok(Ok(session)) => {
                tracing::debug!(attempts, "zenoh session open");
                return Ok(session);
            }
            Ok(Err(e)) => {
                tracing::debug!(attempts, error = %e, "zenoh open failed, retrying");
                on_failure(attempts, &e);
                e.to_string()
            }
            Err(_) => format!("the attempt did not finish within {budget:?}"),
        };
        let now = Instant::now();
        if now >= deadline {
            return Err(NetError::Open {
                mode: config
                    .get_json("mode")
                    .map(|m| m.trim_matches('"').to_string())
                    .unwrap_or_else(|_| "?".into()),
                endpoints: config.get_json("connect/endpoints").unwrap_or_else(|_| "?".into()),
                attempts,
                waited: now - started,
                last,
            });
        }
        // The last pause is cut short so that one more attempt happens at the deadline.
        tokio::time::sleep(delay.min(deadline - now)).await;
        delay = (delay * 2).min(MAX_BACKOFF);
    }
}

/// Where [`free_loopback_port`] looks: below Linux's ephemeral ports (32768–60999 by default,
/// `/proc/sys/net/ipv4/ip_local_port_range`), which the kernel hands out for every `bind` to
/// port 0 and every outgoing connection. A port found there could be taken by any such socket
/// between the check and the child's own `bind`; here only an explicit `bind` takes it.
pub const FREE_PORTS: std::ops::Range<u16> = 20000..32000;

/// A free TCP port on 127.0.0.1 for a server this process is about to start (a child
/// `pitwall server`, a test's router): the next port of [`FREE_PORTS`] that binds, released at
/// once. Never the same port twice in one process, so that tests running in parallel, which
/// each pick a port and then start a child that binds it, cannot be handed the same one; each
/// process starts at its own place in the range (from its pid), so that two processes rarely
/// walk the same ports, and a port another process holds does not bind and is skipped.
pub fn free_loopback_port() -> Result<u16, NetError> {
    use std::sync::atomic::{AtomicU32, Ordering};
    use std::sync::OnceLock;
    static NEXT: OnceLock<AtomicU32> = OnceLock::new();
    let span = u32::from(FREE_PORTS.end - FREE_PORTS.start);
    let next = NEXT.get_or_init(|| AtomicU32::new(std::process::id().wrapping_mul(2_654_435_761)));
    for _ in 0..span {
        let port = FREE_PORTS.start + (next.fetch_add(1, Ordering::Relaxed) % span) as u16;
        if std::net::TcpListener::bind(("127.0.0.1", port)).is_ok() {
            return Ok(port);
        }
    }
    Err(NetError::Io {
        what: format!("finding a free port on 127.0.0.1 in {FREE_PORTS:?}"),
        source: std::io::Error::new(std::io::ErrorKind::AddrInUse, "every port is in use"),
    })
}

/// Runs `fut` with a time limit; the error says what was being waited for. Takes anything
/// awaitable, Zenoh's builders included.
pub async fn within<F: IntoFuture>(
    what: &str,
    limit: Duration,
    fut: F,
) -> Result<F::Output, NetError> {
    tokio::time::timeout(limit, fut)
        .await
        .map_err(|_| NetError::Timeout { what: what.to_string(), after: limit })
}

/// The control-loop publisher (ticks, commands): batched rather than express, dropped rather
/// than queued under congestion (a stale state or command is worthless: the next tick
/// supersedes it), at real-time priority. Express with Drop loses commands when 16 cars
/// answer at once; this combination does not.
pub async fn control_publisher(
    session: &Session,
    key: String,
) -> Result<Publisher<'static>, NetError> {
    let what = format!("declaring the control publisher on {key}");
    session
        .declare_publisher(key)
        .encoding(Encoding::APPLICATION_JSON)
        .express(false)
        .congestion_control(CongestionControl::Drop)
        .priority(Priority::RealTime)
        .await
        .map_err(zerr(what))
}

/// The events publisher (laps, collisions, the finish): blocks under congestion, since every
/// event must reach the recorders and viewers.
pub async fn events_publisher(
    session: &Session,
    key: String,
) -> Result<Publisher<'static>, NetError> {
    let what = format!("declaring the events publisher on {key}");
    session
        .declare_publisher(key)
        .encoding(Encoding::APPLICATION_JSON)
        .congestion_control(CongestionControl::Block)
        .await
        .map_err(zerr(what))
}

/// The publisher of a car's lidar scans (`car/<car>/scan`, binary): the tick's priority and
/// congestion control, so that a scan reaches an agent before the tick it was taken at.
pub async fn scan_publisher(
    session: &Session,
    key: String,
) -> Result<Publisher<'static>, NetError> {
    let what = format!("declaring the scan publisher on {key}");
    session
        .declare_publisher(key)
        .encoding(Encoding::APPLICATION_OCTET_STREAM)
        .express(false)
        .congestion_control(CongestionControl::Drop)
        .priority(Priority::RealTime)
        .await
        .map_err(zerr(what))
}

/// Publishes a lidar scan's bytes ([`crate::proto::Scan::encode`]).
pub async fn put_scan(
    publisher: &Publisher<'_>,
    scan: &crate::proto::Scan,
) -> Result<(), NetError> {
    let what = format!("publishing a scan on {}", publisher.key_expr());
    publisher.put(scan.encode()).await.map_err(zerr(what))
}

/// Publishes `msg` as JSON with encoding `application/json`, so that any Zenoh client can read
/// it.
pub async fn put_json<T: Message>(publisher: &Publisher<'_>, msg: &T) -> Result<(), NetError> {
    publisher.put(encode(msg)).encoding(Encoding::APPLICATION_JSON).await.map_err(zerr(format!(
        "publishing a {} on {}",
        T::KIND,
        publisher.key_expr()
    )))
}

/// Answers `query` with `msg` as JSON, on the query's own key.
pub async fn reply_json<T: Message>(query: &Query, msg: &T) -> Result<(), NetError> {
    query
        .reply(query.key_expr().clone(), encode(msg))
        .encoding(Encoding::APPLICATION_JSON)
        .await
        .map_err(zerr(format!("replying a {} to the query on {}", T::KIND, query.key_expr())))
}

/// Decodes a sample's payload (through [`decode`]: size, version, unknown fields, trailing
/// bytes).
pub fn decode_sample<T: Message>(sample: &Sample) -> Result<T, DecodeError> {
    decode(&sample.payload().to_bytes())
}

/// Decodes a query's payload; a query without one is an empty payload.
pub fn decode_query<T: Message>(query: &Query) -> Result<T, DecodeError> {
    match query.payload() {
        Some(p) => decode(&p.to_bytes()),
        None => decode(&[]),
    }
}

/// Queries `key` and decodes its answer: `get info`. See [`query_json_with`].
pub async fn query_json<Resp: Message>(
    session: &Session,
    key: &str,
    timeout: Duration,
) -> Result<Resp, NetError> {
    query_inner(session, key, None, timeout).await
}

/// Queries `key` with `request` as payload and decodes its answer: `get join/<car>`.
///
/// Every queryable on the key is asked (`QueryTarget::All`), and every reply is kept
/// (no consolidation, which would keep one per key expression): one server gives one answer,
/// so two that differ in any byte, or an answer beside an error reply, mean that a rogue
/// queryable answers the key too ([`NetError::TwoAnswers`]), and the query fails rather than
/// take either (protocol.md §2.4).
pub async fn query_json_with<Req: Message, Resp: Message>(
    session: &Session,
    key: &str,
    request: &Req,
    timeout: Duration,
) -> Result<Resp, NetError> {
    query_inner(session, key, Some(encode(request)), timeout).await
}

/// An answer as the [`NetError::TwoAnswers`] message shows it: its text, cut at 120 bytes.
fn shown(bytes: &[u8]) -> String {
    let text = String::from_utf8_lossy(&bytes[..bytes.len().min(120)]).into_owned();
    if bytes.len() > 120 {
        format!("{text}...")
    } else {
        text
    }
}

async fn query_inner<Resp: Message>(
    session: &Session,
    key: &str,
    payload: Option<Vec<u8>>,
    timeout: Duration,
) -> Result<Resp, NetError> {
    let mut get = session
        .get(key)
        .target(QueryTarget::All)
        .consolidation(ConsolidationMode::None)
        .timeout(timeout);
    if let Some(p) = payload {
        get = get.payload(p).encoding(Encoding::APPLICATION_JSON);
    }
    let replies = get.await.map_err(zerr(format!("sending the query on {key}")))?;
    // Zenoh ends the reply channel once every queryable has answered, or at its own timeout;
    // ours is a backstop with some slack.
    let replies_done = timeout + Duration::from_secs(1);
    // The first answer as bytes: `Ok` a reply's payload, `Err` an error reply's text.
    let mut first: Option<Result<Vec<u8>, String>> = None;
    loop {
        let reply = match tokio::time::timeout(replies_done, replies.recv_async()).await {
            Ok(Ok(reply)) => reply,
            Ok(Err(_)) | Err(_) => break,
        };
        let answer = match reply.result() {
            Ok(sample) => Ok(sample.payload().to_bytes().into_owned()),
            Err(e) => Err(e
                .payload()
                .try_to_string()
                .map(|s| s.into_owned())
                .unwrap_or_else(|_| "(binary error payload)".into())),
        };
        if let Some(first) = &first {
            if *first != answer {
                let show = |a: &Result<Vec<u8>, String>| match a {
                    Ok(bytes) => shown(bytes),
                    Err(text) => format!("error reply {}", shown(text.as_bytes())),
                };
                let (first, second) = (show(first), show(&answer));
                return Err(NetError::TwoAnswers { key: key.to_string(), first, second });
            }
        }
        first.get_or_insert(answer);
    }
    match first {
        Some(Ok(bytes)) => decode(&bytes)
            .map_err(|source| NetError::Decode { what: format!("reply from {key}"), source }),
        Some(Err(reason)) => Err(NetError::Reply { key: key.to_string(), reason }),
        None => Err(NetError::NoReply { key: key.to_string(), after: timeout }),
    }
}

/// Waits until `publisher` has at least one matching subscriber, so that the first `put` is
/// not lost to a declaration still in flight. Listens for matching changes (declared before
/// the status is read, so no transition is missed) rather than polling.
pub async fn wait_for_subscribers(
    publisher: &Publisher<'_>,
    timeout: Duration,
) -> Result<(), NetError> {
    let key = publisher.key_expr().to_string();
    let listener = publisher
        .matching_listener()
        .await
        .map_err(zerr(format!("declaring a matching listener on {key}")))?;
    let status = publisher
        .matching_status()
        .await
        .map_err(zerr(format!("reading the matching status of {key}")))?;
    until_matching(
        &listener,
        status.matching(),
        format!("waiting for a subscriber on {key}"),
        timeout,
    )
    .await
}

/// Waits on a matching listener (declared before `matching_now` was read, so no transition is
/// missed) until the other side is there: a publisher's subscribers, a querier's queryables.
pub async fn until_matching(
    listener: &MatchingListener<FifoChannelHandler<MatchingStatus>>,
    matching_now: bool,
    what: String,
    timeout: Duration,
) -> Result<(), NetError> {
    if matching_now {
        return Ok(());
    }
    let wait = async {
        loop {
            match listener.recv_async().await {
                Ok(s) if s.matching() => return Ok(()),
                Ok(_) => continue,
                Err(_) => return Err(NetError::Closed { what: what.clone() }),
            }
        }
    };
    within(&what, timeout, wait).await?
}

/// Waits until a liveliness token matching `key_expr` (concrete, or a wildcard such as
/// `pitwall/<race>/agents/*`) is alive, and returns the concrete key of the first one. Tokens
/// declared before the call count too (the subscriber asks for history).
pub async fn wait_for_token(
    session: &Session,
    key_expr: &str,
    timeout: Duration,
) -> Result<String, NetError> {
    let sub = session
        .liveliness()
        .declare_subscriber(key_expr)
        .history(true)
        .await
        .map_err(zerr(format!("declaring a liveliness subscriber on {key_expr}")))?;
    let what = format!("waiting for a liveliness token on {key_expr}");
    let wait = async {
        loop {
            match sub.recv_async().await {
                Ok(s) if s.kind() == SampleKind::Put => return Ok(s.key_expr().to_string()),
                Ok(_) => continue,
                Err(_) => return Err(NetError::Closed { what: what.clone() }),
            }
        }
    };
    within(&what, timeout, wait).await?
}

#[cfg(test)]
mod tests {
    use super::*;

    fn json(c: &Config, key: &str) -> serde_json::Value {
        serde_json::from_str(&c.get_json(key).unwrap()).unwrap()
    }

    #[test]
    fn a_router_without_listen_flags_listens_on_loopback_only() {
        let c = NetArgs::default().config(Mode::Router).unwrap();
        assert_eq!(json(&c, "mode"), "router");
        assert_eq!(json(&c, "listen/endpoints"), serde_json::json!([DEFAULT_ROUTER_LISTEN]));
    }

    #[test]
    fn peers_and_clients_do_not_listen_unless_asked() {
        let c = NetArgs { connect: vec!["tcp/127.0.0.1:1".into()], ..Default::default() }
            .config(Mode::Client)
            .unwrap();
        assert_eq!(json(&c, "listen/endpoints"), serde_json::json!([]));
        assert_eq!(json(&c, "connect/endpoints"), serde_json::json!(["tcp/127.0.0.1:1"]));
        let c = NetArgs::default().config(Mode::Peer).unwrap();
        assert_eq!(json(&c, "listen/endpoints"), serde_json::json!([]));
    }

    #[test]
    fn loopback_presets_turn_scouting_off_and_shorten_the_lease() {
        let c = NetArgs::loopback_router(7000).config(Mode::Client).unwrap();
        assert_eq!(json(&c, "mode"), "router");
        assert_eq!(json(&c, "listen/endpoints"), serde_json::json!(["tcp/127.0.0.1:7000"]));
        assert_eq!(json(&c, "scouting/multicast/enabled"), false);
        assert_eq!(json(&c, "scouting/gossip/enabled"), false);
        assert_eq!(json(&c, "scouting/delay"), 0);
        assert_eq!(json(&c, "transport/link/tx/lease"), 1000);
        assert_eq!(json(&c, "transport/link/rx/max_message_size"), 4 * 1024 * 1024);
        let c = NetArgs::loopback_client(7000).config(Mode::Router).unwrap();
        assert_eq!(json(&c, "mode"), "client");
    }

    #[test]
    fn a_lonely_client_is_refused_with_a_hint() {
        let args = NetArgs { no_multicast_scouting: true, ..Default::default() };
        let err = args.config(Mode::Client).unwrap_err().to_string();
        assert!(err.contains("--connect"), "{err}");
    }

    #[test]
    fn flags_parse_and_bad_endpoints_are_reported() {
        use clap::Parser;
        #[derive(Parser)]
        struct Cli {
            #[command(flatten)]
            net: NetArgs,
        }
        let cli = Cli::try_parse_from([
            "x",
            "--mode",
            "peer",
            "--connect",
            "tcp/127.0.0.1:1",
            "--connect",
            "tcp/127.0.0.1:2",
            "--listen",
            "tcp/127.0.0.1:3",
            "--no-multicast-scouting",
            "--lease-ms",
            "1000",
        ])
        .unwrap();
        assert_eq!(cli.net.mode, Some(Mode::Peer));
        assert_eq!(cli.net.connect.len(), 2);
        assert!(cli.net.no_multicast_scouting);
        let err = Cli::try_parse_from(["x", "--connect", "nonsense"]).err().unwrap().to_string();
        assert!(err.contains("not a Zenoh endpoint"), "{err}");
        assert!(Cli::try_parse_from(["x", "--lease-ms", "0"]).is_err());
    }

    /// Ports handed out one after another (as parallel tests ask for them) are all different,
    /// free (each binds, while the ones before it are still held), and outside this machine's
    /// ephemeral range.
    #[test]
    fn free_ports_are_distinct_free_and_outside_the_ephemeral_range() {
        let ports: Vec<u16> = (0..200).map(|_| free_loopback_port().unwrap()).collect();
        let distinct: std::collections::BTreeSet<u16> = ports.iter().copied().collect();
        assert_eq!(distinct.len(), ports.len(), "a port was handed out twice: {ports:?}");
        let held: Vec<std::net::TcpListener> = ports
            .iter()
            .map(|&p| std::net::TcpListener::bind(("127.0.0.1", p)).expect("a free port binds"))
            .collect();
        assert_eq!(held.len(), 200);
        // Linux's default when /proc does not say.
        let (lo, hi) = std::fs::read_to_string("/proc/sys/net/ipv4/ip_local_port_range")
            .ok()
            .and_then(|t| {
                let mut f = t.split_whitespace().map(|x| x.parse::<u16>().ok());
                Some((f.next()??, f.next()??))
            })
            .unwrap_or((32768, 60999));
        for p in ports {
            assert!(FREE_PORTS.contains(&p), "{p} is not in {FREE_PORTS:?}");
            assert!(!(lo..=hi).contains(&p), "{p} is an ephemeral port ({lo}-{hi})");
        }
    }
}
