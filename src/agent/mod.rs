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
//! - [`driver`]: one car's controller, built from a profile ([`controller_from_profile`]).
//! - `join`: race info and the claim of a car ([`race_info`], [`claim`]).

mod driver;
mod join;

use std::future::Future;
use std::path::PathBuf;
use std::sync::Arc;
use std::time::{Duration, Instant};

use zenoh::handlers::RingChannel;
use zenoh::Session;

pub use driver::{controller_from_profile, Driver};
pub use join::{claim, race_info, wait_for_queryable};

use crate::net::{self, Mode, NetArgs, NetError, DEFAULT_ROUTER_LISTEN, FAST_LEASE_MS};
use crate::proto::{self, keys, CarId, CarStatus, Command, RaceId, Tick};
use crate::model::State;
use crate::scenario::{load_profile, ConfigError, ControllerConfig, Profile};
use crate::track::{Obstacle, Track, TrackError};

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
}

/// How an agent's race went, for its exit message.
#[derive(Debug, Clone)]
pub struct AgentReport {
    pub ending: Ending,
    /// Each car, its last status seen in a tick, and the commands it sent.
    pub cars: Vec<(CarId, Option<CarStatus>, u64)>,
}

/// What stopped an agent.
#[derive(Debug, thiserror::Error)]
pub enum AgentError {
    #[error(transparent)]
    Net(#[from] NetError),
    #[error("car {car}: {error}")]
    Profile {
        car: CarId,
        error: ConfigError,
    },
    #[error("car {car}: profile {path}: nmpc.{field}: {message} (with the server's Ts = {ts} s)")]
    Tuning { car: CarId, path: PathBuf, field: &'static str, message: String, ts: f64 },
    #[error("the track {name:?} the server sent does not load: {error}")]
    Track {
        name: String,
        error: TrackError,
    },
    #[error("the server refused car {car}: {reason}")]
    Refused { car: CarId, reason: String },
    #[error("no race {race} answered before the connect deadline (last: {last})")]
    NoServer { race: RaceId, last: String },
    #[error("the server is gone (no router connected) while car(s) {cars} still raced")]
    ServerGone { cars: String },
    #[error("protocol error: {0}")]
    Protocol(String),
    #[error("a controller step panicked: {0}")]
    Panicked(String),
    #[error("give at least one --car with its --profile")]
    NoCars,
    #[error("car {0} is listed twice")]
    DuplicateCar(CarId),
}

/// How often the agent checks that its router (the server) is still connected, and how many
/// checks in a row must find none before it gives up.
const WATCHDOG_PERIOD: Duration = Duration::from_millis(250);
const WATCHDOG_MISSES: u32 = 3;
/// How long to wait for the server's command subscriber to match a new publisher.
const MATCH_TIMEOUT: Duration = Duration::from_secs(10);

/// Runs an agent until the race is over, its cars are out, the server is gone or `shutdown`
/// resolves.
pub async fn run(
    opts: AgentOptions,
    shutdown: impl Future<Output = ()>,
) -> Result<AgentReport, AgentError> {
    let deadline = Instant::now() + opts.connect_within;
    let profiles = load_profiles(&opts)?;
    let config = agent_net(&opts.net).config(Mode::Client)?;
    let session = net::open_with_retry(config, deadline).await?;
    let result = race(&session, &opts, profiles, deadline, shutdown).await;
    // Closing undeclares the tokens at once: the server sees the agent leave without waiting
    // for the lease.
    if let Err(e) = session.close().await {
        tracing::debug!(error = %e, "closing the agent's session");
    }
    result
}

/// The agent's Zenoh flags with its defaults filled in.
fn agent_net(given: &NetArgs) -> NetArgs {
    let mut n = given.clone();
    if n.connect.is_empty() && n.mode_or(Mode::Client) == Mode::Client {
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
            load_profile(&c.profile).map_err(|error| AgentError::Profile {
                car: c.car.clone(),
                error,
            })
        })
        .collect()
}

async fn race(
    session: &Session,
    opts: &AgentOptions,
    profiles: Vec<Profile>,
    deadline: Instant,
    shutdown: impl Future<Output = ()>,
) -> Result<AgentReport, AgentError> {
    let race = &opts.race;
    let info = join::race_info(session, race, deadline).await?;
    let track = Track::from_csv_str(&info.track.name, &info.track.csv, Track::DEFAULT_SPACING)
        .map_err(|error| AgentError::Track { name: info.track.name.clone(), error })?;
    let track = Arc::new(track);
    for (c, p) in opts.cars.iter().zip(&profiles) {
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

    let mut publishers = Vec::new();
    let mut drivers = Vec::new();
    for (c, p) in opts.cars.iter().zip(&profiles) {
        let publisher = net::control_publisher(session, keys::cmd(race, &c.car)).await?;
        net::wait_for_subscribers(&publisher, MATCH_TIMEOUT).await?;
        let proof = join::claim(session, race, &c.car, c.credential.as_deref()).await?;
        let controller = controller_from_profile(p, track.clone(), info.ts);
        drivers.push(Driver::new(c.car.clone(), controller, proof, opts.extra_compute));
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
    tracing::info!(race = %race, cars = drivers.len(), "joined; waiting for ticks");

    let obstacles: Arc<[Obstacle]> = info.obstacles.clone().into();
    let mut status: Vec<Option<CarStatus>> = vec![None; drivers.len()];
    let mut last_tick: Option<u64> = None;
    let mut sent: Vec<(usize, Command)> = Vec::new();
    let mut watchdog = tokio::time::interval(WATCHDOG_PERIOD);
    let mut no_router = 0u32;
    let mut shutdown = std::pin::pin!(shutdown);
    let report = |ending, drivers: &[Driver], status: &[Option<CarStatus>]| AgentReport {
        ending,
        cars: drivers
            .iter()
            .zip(status)
            .map(|(d, s)| (d.car.clone(), s.clone(), d.steps))
            .collect(),
    };
    loop {
        tokio::select! {
            biased;
            _ = &mut shutdown => return Ok(report(Ending::Shutdown, &drivers, &status)),
            event = events.recv_async() => {
                let Ok(sample) = event else { continue };
                match net::decode_sample::<proto::Event>(&sample) {
                    Ok(e) if e.kind == "race_over" => {
                        return Ok(report(Ending::RaceOver, &drivers, &status));
                    }
                    Ok(e) => note_event(&e, &drivers, &mut status),
                    Err(e) => tracing::warn!(error = %e, "dropping an event that does not decode"),
                }
            }
            tick = ticks.recv_async() => {
                let Ok(sample) = tick else {
                    return Err(NetError::Closed { what: format!("receiving {tick_key}") }.into());
                };
                let tick = match net::decode_sample::<Tick>(&sample) {
                    Ok(t) => t,
                    Err(e) => {
                        tracing::warn!(error = %e, "dropping a tick that does not decode");
                        continue;
                    }
                };
                // An older tick is stale. The tick just answered again means the server did
                // not get a command (lost on the way): send the same ones again.
                if last_tick.is_some_and(|k| tick.tick < k) {
                    continue;
                }
                if last_tick == Some(tick.tick) {
                    for (i, cmd) in &sent {
                        net::put_json(&publishers[*i], cmd).await?;
                    }
                    continue;
                }
                last_tick = Some(tick.tick);
                let work = todo_list(&tick, &drivers, &mut status);
                if status.iter().all(|s| matches!(s, Some(s) if *s != CarStatus::Running)) {
                    return Ok(report(Ending::CarsOut, &drivers, &status));
                }
                let (back, commands) = step_all(drivers, work, tick.tick, tick.t, obstacles.clone()).await?;
                drivers = back;
                for (i, cmd) in &commands {
                    net::put_json(&publishers[*i], cmd).await?;
                }
                sent = commands;
            }
            _ = watchdog.tick() => {
                let routers = session.info().routers_zid().await.count();
                no_router = if routers == 0 { no_router + 1 } else { 0 };
                if no_router >= WATCHDOG_MISSES {
                    let cars: Vec<String> = drivers
                        .iter()
                        .zip(&status)
                        .filter(|(_, s)| !matches!(s, Some(s) if *s != CarStatus::Running))
                        .map(|(d, _)| d.car.to_string())
                        .collect();
                    if cars.is_empty() {
                        return Ok(report(Ending::CarsOut, &drivers, &status));
                    }
                    return Err(AgentError::ServerGone { cars: cars.join(", ") });
                }
            }
        }
    }
}

/// Which of our cars are running at this tick, with their states; records every car's status.
fn todo_list(tick: &Tick, drivers: &[Driver], status: &mut [Option<CarStatus>]) -> Vec<(usize, State)> {
    let mut work = Vec::new();
    for (i, d) in drivers.iter().enumerate() {
        match tick.cars.iter().find(|c| c.id == d.car) {
            Some(c) => {
                if status[i].as_ref() != Some(&c.status) && c.status != CarStatus::Running {
                    tracing::info!(car = %d.car, status = ?c.status, "car out of the race");
                }
                status[i] = Some(c.status.clone());
                if c.status == CarStatus::Running {
                    work.push((i, c.state));
                }
            }
            None => tracing::warn!(car = %d.car, tick = tick.tick, "the tick does not list this car"),
        }
    }
    work
}

/// Runs the controller steps of one tick on the blocking pool (an NMPC solve would stall the
/// async runtime for milliseconds), one thread per car when the agent drives several, and
/// hands the drivers back with the commands.
async fn step_all(
    mut drivers: Vec<Driver>,
    work: Vec<(usize, State)>,
    tick: u64,
    t: f64,
    obstacles: Arc<[Obstacle]>,
) -> Result<(Vec<Driver>, Vec<(usize, Command)>), AgentError> {
    let joined = tokio::task::spawn_blocking(move || {
        let mut out = Vec::with_capacity(work.len());
        if let [(i, x)] = work.as_slice() {
            out.push((*i, drivers[*i].step(tick, t, *x, &obstacles)));
        } else {
            std::thread::scope(|s| {
                let handles: Vec<_> = drivers
                    .iter_mut()
                    .enumerate()
                    .filter_map(|(i, d)| work.iter().find(|(j, _)| *j == i).map(|(_, x)| (i, d, *x)))
                    .map(|(i, d, x)| {
                        let obstacles = &obstacles;
                        s.spawn(move || (i, d.step(tick, t, x, obstacles)))
                    })
                    .collect();
                for h in handles {
                    // A panicking controller is a bug; resume the panic rather than hide it.
                    out.push(h.join().unwrap_or_else(|p| std::panic::resume_unwind(p)));
                }
            });
        }
        (drivers, out)
    })
    .await;
    joined.map_err(|e| AgentError::Panicked(e.to_string()))
}

/// A finish or retirement of one of our cars, from the `events` stream: a car's last status,
/// which no later tick may show (the race can end at the same step).
fn note_event(e: &proto::Event, drivers: &[Driver], status: &mut [Option<CarStatus>]) {
    let Some(car) = e.data.get("car").and_then(|c| c.as_str()) else { return };
    let Some(i) = drivers.iter().position(|d| d.car.as_str() == car) else { return };
    match e.kind.as_str() {
        "finished" => status[i] = Some(CarStatus::Finished),
        "retired" => {
            let reason = e.data.get("reason").and_then(|r| r.as_str()).unwrap_or("retired");
            status[i] = Some(CarStatus::Retired { reason: reason.to_owned() });
        }
        _ => {}
    }
}
