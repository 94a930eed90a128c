//! The race server: one race, its world and its clock, on a Zenoh router session.
//!
//! One task owns everything that changes during the race — the [`crate::race::Session`]
//! (world and run folder), who drives which car, the commands waiting for their tick — and
//! loops over what wakes it: an input from the network (a command, a join, an `info` or
//! `standings` query), an agent's token appearing or disappearing, a deadline (the tick's
//! timeout, the end of a lost agent's hold, the next realtime tick), or the shutdown. Zenoh
//! callbacks only filter and hand over (see `wire`). No locks, no shared world.
//!
//! The race, in the server's words:
//! 1. open a router session on explicit endpoints (never Zenoh's all-interfaces default),
//!    declare the command and presence subscribers, the `info`, `join/*` and `standings`
//!    queryables, and the publishers;
//! 2. gather: wait until every car is claimed (`join/<car>`, credential checked if the
//!    scenario has one) and its agent's liveliness token is alive, or the join timeout —
//!    then the cars without an agent are retired (`agent_lost`);
//! 3. race under the scenario's clock (`referee`): lockstep or realtime;
//! 4. a car whose agent shows no sign of life (a valid signed command for a newer tick) for
//!    [`ServerOptions::lost_grace`] (while a token stands, in lockstep: the tick timeout if
//!    longer) is retired `agent_lost`, whether or not a token `agents/<car>` stands (anyone
//!    may declare one); a car whose token disappears is held meanwhile (a new agent may take
//!    it over, with the car's credential and a new session key): a killed agent's token goes
//!    at once, a hung one's when the lease expires, and either way a lockstep clock waits no
//!    longer than that (see `roster`);
//! 5. at the end: final standings, the `race_over` event (the world's, or one saying the race
//!    was aborted), the run folder finished, `wire.json` written, and a bounded wait for the
//!    agents to leave.
//!
//! `wire.json` in the run folder: per car, the commands accepted and dropped by reason (see
//! `desk`; `overflow` is a flood the car's queue could not take, see `wire`) and the joins
//! refused (`join_refused`, and `join_rate_limited` past the budget), and the queries dropped
//! (`overflow`) and samples for no car of the race (`unknown_car`).
//!
//! - `referee`: the loop and the two clocks; `clock`: the realtime period, pure. `inputs`: what
//!   it does with each input.
//! - `roster`: joins, session keys, presence and holds; `join_limit`: each car's budget of
//!   wrong credentials. `desk`: command checks.
//! - `wire`: the Zenoh declarations and callbacks, per-car admission. [`publish`]: sim → wire
//!   messages. `limiter`: one warning per car per second.
//! - [`launch`]: `pitwall race`'s server and agents as child processes.

mod clock;
mod desk;
mod inputs;
mod join_limit;
pub mod launch;
mod limiter;
pub mod publish;
mod referee;
mod roster;
mod wire;

use std::future::Future;
use std::path::PathBuf;
use std::sync::atomic::Ordering;
use std::time::Duration;

use serde::Serialize;

pub use desk::WireCounts;
pub use publish::track_csv;
pub use wire::{PER_CAR_QUEUE, QUERY_QUEUE};

use crate::net::{Mode, NetArgs, NetError, FAST_LEASE_MS};
use crate::proto::{KeyError, RaceId};
use crate::race::{Progress, RaceError, RaceResults, Session};
use crate::scenario::Scenario;
use crate::track::Track;
use referee::{Flow, Referee};
use roster::Roster;
use wire::Wire;

/// A lost agent's car is held this long before it is retired (`agent_lost`).
pub const DEFAULT_LOST_GRACE: Duration = Duration::from_secs(2);
/// How long the server waits for every car to get an agent before the race starts without
/// the missing ones.
pub const DEFAULT_JOIN_TIMEOUT: Duration = Duration::from_secs(60);
/// Wall-clock time between two `standings` publications.
pub const STANDINGS_EVERY: Duration = Duration::from_secs(1);
/// After the finish, how long the server waits for the agents to leave before it closes.
const LEAVE_WITHIN: Duration = Duration::from_secs(3);

/// What [`ServerOptions::progress`] calls.
pub type ProgressFn = Box<dyn FnMut(&Progress) + Send>;

/// How to run one race.
pub struct ServerOptions {
    pub race_id: RaceId,
    /// The run folder (created; must not hold files).
    pub out_dir: PathBuf,
    /// Zenoh flags: mode router by default, listening only where `--listen` says (else
    /// [`crate::net::DEFAULT_ROUTER_LISTEN`]); with no `--lease-ms`, [`FAST_LEASE_MS`], so that a
    /// hung agent's token disappears in about a second.
    pub net: NetArgs,
    pub join_timeout: Duration,
    /// How long a car's agent may show no sign of life (a signed command for a newer tick)
    /// before the car is retired `agent_lost`, token or no token; while a token stands, in
    /// lockstep, the scenario's tick timeout if that is longer. Should be at least the lease,
    /// which is how long a hung agent's token lasts.
    pub lost_grace: Duration,
    pub standings_every: Duration,
    /// Lockstep only: race time may run at most this many times as fast as wall time (1.0:
    /// real time), for a race people watch (`pitwall race --view`). Pacing only adds waits
    /// before a tick is published when the race is ahead of the wall clock; the clock still
    /// waits for every command, so the results are the same byte for byte. `None`: as fast as
    /// the agents compute. A realtime race ignores it (it runs at real time already).
    pub pace: Option<f64>,
    /// Called every few seconds of race time and at the end.
    pub progress: Option<ProgressFn>,
    /// Called once the server listens and can be heard: agents started after it find their
    /// race at the first attempt.
    pub on_ready: Option<Box<dyn FnOnce() + Send>>,
    /// Called once when the race starts (the first tick is about to be published), with the
    /// number of cars that have an agent: the start line, and the start of a benchmark's clock.
    pub on_start: Option<Box<dyn FnOnce(usize) + Send>>,
}

impl ServerOptions {
    /// The defaults for race `race_id` written to `out_dir`.
    pub fn new(race_id: RaceId, out_dir: PathBuf, net: NetArgs) -> Self {
        Self {
            race_id,
            out_dir,
            net,
            join_timeout: DEFAULT_JOIN_TIMEOUT,
            lost_grace: DEFAULT_LOST_GRACE,
            standings_every: STANDINGS_EVERY,
            pace: None,
            progress: None,
            on_ready: None,
            on_start: None,
        }
    }
}

/// What stopped a server.
#[derive(Debug, thiserror::Error)]
pub enum ServerError {
    #[error(transparent)]
    Race(#[from] RaceError),
    #[error(transparent)]
    Net(#[from] NetError),
    #[error("a car id of the scenario is not a wire id: {0}")]
    Key(#[from] KeyError),
    #[error("reading the track {} to send it to the agents: {error}", path.display())]
    TrackText { path: PathBuf, error: std::io::Error },
    #[error(
        "the track file {} no longer builds the track the scenario loaded (changed since?)",
        path.display()
    )]
    TrackChanged { path: PathBuf },
    #[error("could not listen on {endpoints}: {error}")]
    Listen { endpoints: String, error: zenoh::Error },
    #[error("writing {}: {error}", path.display())]
    Write { path: PathBuf, error: std::io::Error },
}

/// `wire.json`: what the network brought that the race did not use.
#[derive(Debug, Serialize)]
struct WireReport<'a> {
    cars: Vec<CarWire<'a>>,
    /// Queries dropped because the race loop had too many waiting.
    overflow: u64,
    /// Commands, tokens and joins naming no car of the race.
    unknown_car: u64,
}

#[derive(Debug, Serialize)]
struct CarWire<'a> {
    car: &'a str,
    #[serde(flatten)]
    counts: WireCounts,
}

/// Runs one race to its end (or until `shutdown` resolves: the race is then written as
/// aborted), and returns its results.
pub async fn run(
    scenario: &Scenario,
    mut opts: ServerOptions,
    shutdown: impl Future<Output = ()> + Send,
) -> Result<RaceResults, ServerError> {
    let race = opts.race_id.clone();
    let csv = track_csv(scenario)
        .map_err(|error| ServerError::TrackText { path: scenario.track_path.clone(), error })?;
    let rebuilt = Track::from_csv_str(scenario.track.name(), &csv, Track::DEFAULT_SPACING);
    if rebuilt
        .map_or(true, |t| t.len() != scenario.track.len() || t.length() != scenario.track.length())
    {
        return Err(ServerError::TrackChanged { path: scenario.track_path.clone() });
    }
    let roster = Roster::of(race.clone(), scenario)?;
    let ids = (0..roster.len()).map(|i| roster.car(i).clone()).collect();
    let session = Session::new(scenario, race.as_str(), &opts.out_dir)?;

    let lease = *opts.net.lease_ms.get_or_insert(FAST_LEASE_MS);
    if opts.lost_grace < Duration::from_millis(lease) {
        tracing::warn!(
            "the lost grace ({:?}) is shorter than the Zenoh lease ({lease} ms): a hung agent's car \
             is retired only when its lease expires",
            opts.lost_grace
        );
    }
    let config = opts.net.config(Mode::Router)?;
    let endpoints = config.get_json("listen/endpoints").unwrap_or_else(|_| "?".into());
    let zenoh =
        zenoh::open(config).await.map_err(|error| ServerError::Listen { endpoints, error })?;
    let lidars: Vec<bool> = scenario.cars.iter().map(|c| c.lidar.is_some()).collect();
    let (wire, inputs, presence) = Wire::declare(zenoh, &race, (ids, &lidars)).await?;
    tracing::info!(race = %race, "server up");
    if let Some(ready) = opts.on_ready.take() {
        ready();
    }

    let mut referee = Referee::new(
        session,
        wire,
        roster,
        scenario,
        csv,
        opts,
        inputs,
        presence,
        Box::pin(shutdown),
    );
    let flow = match referee.gather().await? {
        Some(flow) => flow,
        None => referee.race().await?,
    };
    referee.publish_standings().await;
    if flow == Flow::Shutdown {
        referee.publish_aborted("the server was shut down").await;
    }
    referee.report_progress();
    if flow == Flow::Over {
        referee.leave(LEAVE_WITHIN).await;
    }
    let Referee { session, wire, desk, ids, .. } = referee;
    let report = WireReport {
        cars: ids
            .iter()
            .enumerate()
            .map(|(i, c)| CarWire {
                car: c.as_str(),
                counts: WireCounts {
                    overflow: wire.dropped.cars[i].overflow.load(Ordering::Relaxed),
                    ..desk.counts(i)
                },
            })
            .collect(),
        overflow: wire.dropped.overflow.load(Ordering::Relaxed),
        unknown_car: wire.dropped.unknown_car.load(Ordering::Relaxed),
    };
    let path = session.run_dir().join("wire.json");
    let results = session.finish(flow == Flow::Shutdown)?;
    let text = serde_json::to_string_pretty(&report).unwrap_or_default() + "\n";
    std::fs::write(&path, text).map_err(|error| ServerError::Write { path, error })?;
    if let Err(e) = wire.session.close().await {
        tracing::debug!(error = %e, "closing the server's session");
    }
    Ok(results)
}
