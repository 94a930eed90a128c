//! The live view: a race watched in the browser while it runs (`pitwall view --race ID`,
//! `pitwall race --view`).
//!
//! A Zenoh client session, like an agent's but claiming no car, reads the race's `info` (the
//! track and obstacles) and follows `tick`, `events`, `standings`, `car/*/plan` and, in a race
//! with lidar, `car/*/scan`; a small HTTP server on 127.0.0.1 serves a self-contained page and
//! a stream of server-sent events that the page draws: the cars moving on the track, their
//! plans when agents publish them, a lidar car's scan when chosen, the leaderboard, the
//! incidents, the race time. When the race is over the page shows the
//! final leaderboard and says so; the view lingers a few seconds so that a browser gets the
//! last state, then stops.
//!
//! - `feed`: the Zenoh side (callbacks that never wait).
//! - `hub`: the latest state and the bounded channels between the two sides: a slow or
//!   hostile browser skips messages, it never holds up the race or grows memory.
//! - `http`: the page and the stream (axum). `msg`: what the page is sent (pure).
//!
//! The view publishes nothing, so watching a race does not change it. A lockstep race runs
//! much faster than real time, which no one can watch: `pitwall race --view` paces the
//! server's clock (`ServerOptions::pace`), which changes no result.

mod feed;
pub mod http;
pub mod hub;
pub mod msg;

use std::future::Future;
use std::net::SocketAddr;
use std::sync::Arc;
use std::time::{Duration, Instant};

use tokio::net::TcpListener;
use zenoh::Session;

use crate::net::{NetArgs, NetError};
use crate::proto::RaceId;
use hub::Hub;

pub use feed::open;

/// The port the view serves on when none is given.
pub const DEFAULT_PORT: u16 = 8747;
/// How long the view stays up after the end, by default, so that a browser gets the last state.
pub const DEFAULT_LINGER: Duration = Duration::from_secs(5);
/// After the linger, how long open streams get to close before the server is dropped.
const CLOSE_WITHIN: Duration = Duration::from_secs(2);

/// What went wrong.
#[derive(Debug, thiserror::Error)]
pub enum LiveError {
    #[error(
        "the live view cannot listen on 127.0.0.1:{port}: {error}; is another program using \
         that port? Choose another with --view-port (0: any free port)"
    )]
    Bind { port: u16, error: std::io::Error },
    #[error("no race {race} answered at {endpoints}: {last}; is the server of race {race} running there?")]
    NoRace { race: RaceId, endpoints: String, last: String },
    #[error("race {race}: {source}")]
    Open {
        race: RaceId,
        #[source]
        source: NetError,
    },
    #[error(transparent)]
    Net(#[from] NetError),
    #[error("protocol error: {0}")]
    Protocol(String),
}

/// How a view ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Ending {
    /// The race is over (finished, timed out or aborted by its server).
    RaceOver,
    /// The server went away before the end of the race.
    ServerGone,
    /// Stopped (ctrl-c) before the end.
    Stopped,
}

/// What to watch.
#[derive(Debug, Clone)]
pub struct ViewOptions {
    pub race: RaceId,
    /// Zenoh flags (client mode by default), as an agent takes them.
    pub net: NetArgs,
    /// Give up if the race cannot be reached within this long.
    pub connect_within: Duration,
    /// Stay up this long after the end.
    pub linger: Duration,
}

/// The view's HTTP listener, bound before anything else so that a port in use is reported at
/// once and the URL can be printed before the race is reached.
pub struct View {
    listener: TcpListener,
    addr: SocketAddr,
}

impl View {
    /// Binds 127.0.0.1:`port` (0: a port the system chooses).
    pub async fn bind(port: u16) -> Result<View, LiveError> {
        let bind_err = |error| LiveError::Bind { port, error };
        let listener = TcpListener::bind(("127.0.0.1", port)).await.map_err(bind_err)?;
        let addr = listener.local_addr().map_err(bind_err)?;
        Ok(View { listener, addr })
    }

    pub fn addr(&self) -> SocketAddr {
        self.addr
    }

    /// `http://127.0.0.1:PORT/`.
    pub fn url(&self) -> String {
        format!("http://{}/", self.addr)
    }

    /// Serves the page while it connects to the race and follows it, until the race is over
    /// (then [`ViewOptions::linger`] longer), the server goes away, or `shutdown` resolves.
    pub async fn run(
        self,
        opts: ViewOptions,
        shutdown: impl Future<Output = ()>,
    ) -> Result<Ending, LiveError> {
        self.watch(None, opts, shutdown).await
    }

    /// [`Self::run`] on a session opened already with [`open`]: `pitwall race --view` opens
    /// one that listens before it starts the server, which then connects to it.
    pub async fn run_on(
        self,
        session: Session,
        opts: ViewOptions,
        shutdown: impl Future<Output = ()>,
    ) -> Result<Ending, LiveError> {
        self.watch(Some(session), opts, shutdown).await
    }

    async fn watch(
        self,
        session: Option<Session>,
        opts: ViewOptions,
        shutdown: impl Future<Output = ()>,
    ) -> Result<Ending, LiveError> {
        let hub = Arc::new(Hub::default());
        let http = tokio::spawn(http::serve(self.listener, hub.clone()));
        let framer = tokio::spawn(hub.clone().frame_loop());
        let mut shutdown = std::pin::pin!(shutdown);
        let deadline = Instant::now() + opts.connect_within;
        let connect = async {
            let session = match session {
                Some(s) => s,
                None => feed::open(&opts.race, &opts.net, deadline).await?,
            };
            feed::connect(session, &opts.race, &opts.net, deadline, hub.clone()).await
        };
        let connected = tokio::select! {
            f = connect => Some(f),
            _ = &mut shutdown => None,
        };
        let (ending, feed) = match connected {
            None => (Ok(Ending::Stopped), None),
            Some(Err(e)) => (Err(e), None),
            Some(Ok(feed)) => {
                let mut ending = tokio::select! {
                    _ = hub.ended() => Ending::RaceOver,
                    _ = feed.server_gone() => Ending::ServerGone,
                    _ = &mut shutdown => Ending::Stopped,
                };
                if ending == Ending::ServerGone {
                    // The end may have come with the server's last messages.
                    if hub.is_over() {
                        ending = Ending::RaceOver;
                    } else {
                        hub.end(None, "server_gone");
                    }
                }
                (Ok(ending), Some(feed))
            }
        };
        if matches!(ending, Ok(Ending::RaceOver | Ending::ServerGone)) {
            tokio::select! {
                _ = tokio::time::sleep(opts.linger) => {}
                _ = &mut shutdown => {}
            }
        }
        if hub.scans_dropped() > 0 {
            tracing::warn!(
                dropped = hub.scans_dropped(),
                "scans that failed the checks were dropped"
            );
        }
        hub.stop();
        let mut http = http;
        if tokio::time::timeout(CLOSE_WITHIN, &mut http).await.is_err() {
            tracing::debug!("the live view's connections did not close in time");
            http.abort();
        }
        framer.abort();
        if let Some(feed) = feed {
            feed.close().await;
        }
        ending
    }
}
