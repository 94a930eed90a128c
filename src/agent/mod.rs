//! The car agent: state in, command out, for one or several cars of one race.
//!
//! An agent needs its profile files and the address of the server, nothing else: the track,
//! the obstacles and `Ts` come in the race info, so a remote agent carries no track file.
//!
//! 1. open a client session, retrying until the server (the router) is up;
//! 2. `get info`, build the track from its CSV text;
//! 3. declare the `tick` and `events` subscribers and the command publishers, and wait until
//!    the server's command subscriber matches (a `put` right after a remote declaration can
//!    be lost);
//! 4. claim each car on `join/<car>`, then declare its liveliness token `agents/<car>` — last,
//!    so that when the server sees the token, everything the race needs is already routed;
//! 5. per tick, per car: the controller's step off the async runtime, then the command.
//!
//! Ticks arrive in a one-slot ring: an agent slower than the clock always works on the newest
//! state instead of a queue of stale ones (realtime); in lockstep there is only ever one.
//!
//! Faults, from the agent's side:
//! - restarted after a crash or a hang, an agent claims its car again with its credential; the
//!   server may still see its predecessor for up to a lease, so a "taken" refusal is asked
//!   again for [`TAKEN_RETRY_MIN`] (or two leases, if longer) before it is final;
//! - the server gone (no router for 0.75 s, see `running`): the agent stops with
//!   [`Ending::ServerGone`]; with [`AgentOptions::wait_for_server`] it first waits that long
//!   for a server of the same race to answer again and joins its race (a new race: the world
//!   of the old one died with its server).
//!
//! - `car`: one car's controller, built from a profile ([`controller_from_profile`]).
//! - `join`: race info and the claim of a car ([`race_info`], [`claim`]).
//! - `plans`: the other cars' plans heard on `car/*/plan` (subscribed only by an agent with
//!   an opponent-aware car), kept for the opponents' predictions. Agents publish their own
//!   only when some car of the race reads them ([`crate::proto::RaceInfo::plans`]).
//! - `latency`: the link's delay and the clocks' offset, from the ticks' clock and timed
//!   round trips; the realtime prediction over the delay (a profile's `compensate_link_delay`).
//! - `running`: the loop once joined.

mod car;
mod join;
mod latency;
mod plans;
mod running;
mod scans;

use std::future::Future;
use std::path::PathBuf;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use zenoh::handlers::RingChannel;
use zenoh::Session;

pub use car::{controller_from_profile, JoinedCar};
pub use join::{claim, claim_retrying, race_info, wait_for_queryable};
pub use plans::Kept;

use crate::net::{self, Mode, NetArgs, NetError, DEFAULT_ROUTER_LISTEN, FAST_LEASE_MS};
use crate::proto::{keys, CarId, CarStatus, ClockMode, RaceId};
use crate::scenario::{load_profile, ConfigError, ControllerConfig, Profile};
use crate::track::{Track, TrackError};
use plans::PlanBook;
use running::Running;

/// One car an agent process drives.
#[derive(Debug, Clone)]
pub struct AgentCar {
    pub car: CarId,
    /// The agent profile (controller, tuning, believed vehicle).
    pub profile: PathBuf,
    /// What the scenario asks this car's agent to present, if anything.
    pub credential: Option<String>,
}

/// What `pitwall agent` was asked to do.
#[derive(Debug, Clone)]
pub struct AgentOptions {
    pub race: RaceId,
    pub cars: Vec<AgentCar>,
    /// Zenoh flags. With no `--connect`, a client connects to the server's default endpoint
    /// on this machine; with no `--lease-ms`, the lease is [`FAST_LEASE_MS`] so that the
    /// server notices a hung agent in about a second.
    pub net: NetArgs,
    /// How long to keep trying to reach the server and its race before giving up.
    pub connect_within: Duration,
    /// Test knob: a busy wait added to every controller step, counted in its solve time, to
    /// make an agent deterministically slower than `Ts` (the realtime late-tick test).
    pub extra_compute: Duration,
    /// When the server goes away before the end of the race, wait this long for it to come
    /// back and join its race again; `None`: stop at once.
    pub wait_for_server: Option<Duration>,
}

/// Why an agent stopped without error.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Ending {
    /// The server announced the end of the race.
    RaceOver,
    /// Every car of this agent finished or retired.
    CarsOut,
    /// Asked to stop (ctrl-c).
    Shutdown,
    /// The server went away (no router connected any more) before the race was over, and did
    /// not come back within [`AgentOptions::wait_for_server`].
    ServerGone,
}

/// How an agent's race went, for its exit message.
#[derive(Debug, Clone)]
pub struct AgentReport {
    pub ending: Ending,
    /// Each car, its last status seen in a tick, and the commands it sent.
    pub cars: Vec<(CarId, Option<CarStatus>, u64)>,
    /// Per car: how many times an opponent's motion was predicted from its plan, and by CTRV.
    pub predictions: Vec<(u64, u64)>,
}

/// What stopped an agent.
#[derive(Debug, thiserror::Error)]
pub enum AgentError {
    #[error(transparent)]
    Net(#[from] NetError),
    #[error("car {car}: {error}")]
    Profile { car: CarId, error: ConfigError },
    #[error("car {car}: profile {path}: nmpc.{field}: {message} (with the server's Ts = {ts} s)")]
    Tuning { car: CarId, path: PathBuf, field: &'static str, message: String, ts: f64 },
    #[error("the track {name:?} the server sent does not load: {error}")]
    Track { name: String, error: TrackError },
    #[error("the server refused car {car}: {reason}")]
    Refused { car: CarId, reason: String },
    #[error("no race {race} answered before the connect deadline (last: {last})")]
    NoServer { race: RaceId, last: String },
    #[error("protocol error: {0}")]
    Protocol(String),
    #[error("a controller step panicked: {0}")]
    Panicked(String),
    #[error("give at least one --car with its --profile")]
    NoCars,
    #[error("car {0} is listed twice")]
    DuplicateCar(CarId),
}

/// How long to wait for the server's command subscriber to match a new publisher.
const MATCH_TIMEOUT: Duration = Duration::from_secs(10);
/// Shortest time a "car is taken" refusal is asked again (see the module documentation).
pub const TAKEN_RETRY_MIN: Duration = Duration::from_secs(3);

/// Runs an agent until the race is over, its cars are out, the server is gone (and did not
/// come back within [`AgentOptions::wait_for_server`]) or `shutdown` resolves.
pub async fn run(
    opts: AgentOptions,
    shutdown: impl Future<Output = ()>,
) -> Result<AgentReport, AgentError> {
    let mut deadline = Instant::now() + opts.connect_within;
    let profiles = load_profiles(&opts)?;
    let net = agent_net(&opts.net);
    let config = net.config(Mode::Client)?;
    let lease = Duration::from_millis(net.lease_ms.unwrap_or(FAST_LEASE_MS));
    let taken_for = TAKEN_RETRY_MIN.max(2 * lease);
    let mut shutdown = std::pin::pin!(shutdown);
    let mut before: Option<AgentReport> = None;
    loop {
        let open = tokio::select! {
            biased;
            _ = &mut shutdown => return Ok(stopped(&opts, before)),
            s = net::open_with_retry(config.clone(), deadline) => s,
        };
        let result = match open {
            Ok(session) => {
                let r =
                    race(&session, &opts, &profiles, (deadline, taken_for), &mut shutdown).await;
                // Closing undeclares the tokens at once: the server sees the agent leave
                // without waiting for the lease.
                if let Err(e) = session.close().await {
                    tracing::debug!(error = %e, "closing the agent's session");
                }
                r
            }
            Err(e) => Err(e.into()),
        };
        let report = match (result, before.take()) {
            // Waiting for a server that did not come back: the earlier race's report.
            (
                Err(AgentError::NoServer { .. } | AgentError::Net(NetError::Open { .. })),
                Some(b),
            ) => return Ok(b),
            (Err(e), _) => return Err(e),
            (Ok(r), b) => merged(r, b),
        };
        match (report.ending, opts.wait_for_server) {
            (Ending::ServerGone, Some(wait)) => {
                tracing::warn!(
                    race = %opts.race,
                    "the server is gone before the end of the race; waiting up to {wait:?} for it"
                );
                deadline = Instant::now() + wait;
                before = Some(report);
            }
            _ => return Ok(report),
        }
    }
}

/// Stopped while waiting for a server: what the earlier races did, if any.
fn stopped(opts: &AgentOptions, before: Option<AgentReport>) -> AgentReport {
    let mut r = before.unwrap_or_else(|| AgentReport {
        ending: Ending::Shutdown,
        cars: opts.cars.iter().map(|c| (c.car.clone(), None, 0)).collect(),
        predictions: vec![(0, 0); opts.cars.len()],
    });
    r.ending = Ending::Shutdown;
    r
}

/// A race's report with the commands of the earlier races (before the server came back)
/// added in.
fn merged(mut r: AgentReport, before: Option<AgentReport>) -> AgentReport {
    if let Some(b) = before {
        for ((_, _, sent), (_, _, earlier)) in r.cars.iter_mut().zip(&b.cars) {
            *sent += earlier;
        }
        for (now, earlier) in r.predictions.iter_mut().zip(&b.predictions) {
            (now.0, now.1) = (now.0 + earlier.0, now.1 + earlier.1);
        }
    }
    r
}

/// The agent's Zenoh flags with its defaults filled in.
fn agent_net(given: &NetArgs) -> NetArgs {
    let mut n = given.clone();
    // A --zenoh-config file that names its own connect endpoints keeps them.
    if n.connect.is_empty()
        && n.mode_or(Mode::Client) == Mode::Client
        && !n.file_connects().unwrap_or(false)
    {
        n.connect.push(DEFAULT_ROUTER_LISTEN.to_string());
    }
    n.lease_ms.get_or_insert(FAST_LEASE_MS);
    n
}

fn load_profiles(opts: &AgentOptions) -> Result<Vec<Profile>, AgentError> {
    if opts.cars.is_empty() {
        return Err(AgentError::NoCars);
    }
    for (i, c) in opts.cars.iter().enumerate() {
        if opts.cars[..i].iter().any(|d| d.car == c.car) {
            return Err(AgentError::DuplicateCar(c.car.clone()));
        }
    }
    opts.cars
        .iter()
        .map(|c| {
            load_profile(&c.profile)
                .map_err(|error| AgentError::Profile { car: c.car.clone(), error })
        })
        .collect()
}

/// One race: info, track, subscribers, claims, tokens, then the loop. `deadline` bounds the
/// wait for the server, `taken_for` the retries of a "taken" refusal.
async fn race(
    session: &Session,
    opts: &AgentOptions,
    profiles: &[Profile],
    (deadline, taken_for): (Instant, Duration),
    shutdown: impl Future<Output = ()>,
) -> Result<AgentReport, AgentError> {
    let race = &opts.race;
    let info = join::race_info(session, race, deadline).await?;
    // The info is network input like any other: a period the controllers cannot run at is
    // refused here rather than discovered as NaN in the first solve.
    if !(info.ts.is_finite() && info.ts > 0.0) {
        return Err(AgentError::Protocol(format!(
            "the server's Ts = {} s is not a period",
            info.ts
        )));
    }
    let track = Track::from_csv_str(&info.track.name, &info.track.csv, Track::DEFAULT_SPACING)
        .map_err(|error| AgentError::Track { name: info.track.name.clone(), error })?;
    let track = Arc::new(track);
    for (c, p) in opts.cars.iter().zip(profiles) {
        if let ControllerConfig::Nmpc(t) = &p.controller {
            t.validate(info.ts).map_err(|(field, message)| AgentError::Tuning {
                car: c.car.clone(),
                path: c.profile.clone(),
                field,
                message,
                ts: info.ts,
            })?;
        }
    }

    let zerr = |what: String| move |source| NetError::Zenoh { what, source };
    let tick_key = keys::tick(race);
    let ticks = session
        .declare_subscriber(&tick_key)
        .with(RingChannel::new(1))
        .await
        .map_err(zerr(format!("subscribing to {tick_key}")))?;
    let events_key = keys::events(race);
    let events = session
        .declare_subscriber(&events_key)
        .await
        .map_err(zerr(format!("subscribing to {events_key}")))?;

    // Subscribed before any claim, so that it is routed before the race can start.
    let aware = profiles.iter().any(|p| p.controller.reads_plans());
    let book: Option<plans::SharedBook> =
        aware.then(|| Arc::new(Mutex::new(PlanBook::new(info.cars.iter().map(|c| c.id.clone())))));
    let _plan_subscriber = match &book {
        Some(book) => {
            let (book, race_id) = (book.clone(), race.clone());
            let key = keys::plan_all(race);
            let sub = session
                .declare_subscriber(&key)
                .callback(move |sample| {
                    book.lock().unwrap_or_else(|p| p.into_inner()).offer_sample(&race_id, &sample)
                })
                .await
                .map_err(zerr(format!("subscribing to {key}")))?;
            Some(sub)
        }
        None => None,
    };

    // Each lidar car's scans, subscribed before its claim for the same reason.
    let (mut scan_subscribers, mut scans) = (Vec::new(), Vec::new());
    for c in &opts.cars {
        let lidar = info.cars.iter().find(|s| s.id == c.car).and_then(|s| s.lidar);
        scans.push(match lidar {
            Some(lidar) => {
                let (subscriber, slot) = scans::subscribe(session, (race, &c.car), lidar).await?;
                scan_subscribers.push(subscriber);
                Some(slot)
            }
            None => None,
        });
    }

    let mut publishers = Vec::new();
    let mut plan_publishers = Vec::new();
    let mut joined = Vec::new();
    for (c, p) in opts.cars.iter().zip(profiles) {
        plan_publishers.push(net::control_publisher(session, keys::plan(race, &c.car)).await?);
        let publisher = net::control_publisher(session, keys::cmd(race, &c.car)).await?;
        net::wait_for_subscribers(&publisher, MATCH_TIMEOUT).await?;
        let until = Instant::now() + taken_for;
        let key =
            join::claim_retrying(session, race, &c.car, c.credential.as_deref(), until).await?;
        let controller = controller_from_profile(p, track.clone(), info.ts);
        let ids = (race.clone(), c.car.clone());
        let mut car = JoinedCar::new(ids, controller, key, opts.extra_compute);
        if info.clock == ClockMode::Realtime && p.compensate_link_delay {
            car.predictor =
                Some(latency::Predictor::new(crate::model::Prediction::new(p.vehicle, info.ts)));
        }
        joined.push(car);
        publishers.push(publisher);
    }
    // Held until the agent returns: dropping a token tells the server the car is gone.
    let mut tokens = Vec::new();
    for c in &opts.cars {
        let key = keys::agent_token(race, &c.car);
        let token = session
            .liveliness()
            .declare_token(&key)
            .await
            .map_err(zerr(format!("declaring the liveliness token {key}")))?;
        tokens.push(token);
    }
    tracing::info!(race = %race, cars = joined.len(), "joined; waiting for ticks");
    // Plans go out when some car of the race reads them: the scenario says (`info.plans`), or
    // one of ours does (its profile may differ from the scenario's).
    let plan_publishers = (info.plans || aware).then_some(plan_publishers);
    let run = Running::new(
        joined,
        (publishers, plan_publishers),
        book.clone(),
        info.obstacles.clone().into(),
        (scans.clone(), info.clock == ClockMode::Lockstep),
    );
    let report = run.race(session, (race, info.ts), &ticks, &events, shutdown).await;
    if let Some(b) = &book {
        let dropped = b.lock().unwrap_or_else(|p| p.into_inner()).dropped;
        if dropped > 0 {
            tracing::warn!(
                dropped,
                "plans dropped: not from the car their key names, or malformed"
            );
        }
    }
    for (c, slot) in opts.cars.iter().zip(&scans) {
        let dropped =
            slot.as_ref().map_or(0, |s| s.dropped.load(std::sync::atomic::Ordering::Relaxed));
        if dropped > 0 {
            tracing::warn!(car = %c.car, dropped, "scans dropped: malformed, another lidar's or not newer");
        }
    }
    drop(scan_subscribers);
    // The tokens go last: until here, the server sees the cars' agents as present.
    drop(tokens);
    report
}
