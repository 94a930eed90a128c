//! The agent's race loop, once it has joined: ticks in, commands out, until the race is over,
//! its cars are out, the server is gone or it is asked to stop.

use std::future::Future;
use std::sync::{Arc, Mutex};
use std::time::Duration;

use rayon::prelude::*;
use zenoh::handlers::{FifoChannelHandler, RingChannelHandler};
use zenoh::pubsub::Publisher;
use zenoh::sample::Sample;
use zenoh::Session;

use super::car::JoinedCar;
use super::latency::{Latency, PROBE_EVERY};
use super::plans::{Kept, SharedBook};
use super::scans::ScanSlot;
use super::{AgentError, AgentReport, Ending};
use crate::control::view::FieldCar;
use crate::model::State;
use crate::net::{self, NetError};
use crate::proto::{self, keys, CarId, CarStatus, Command, RaceId, Scan, Tick};
use crate::track::Obstacle;

/// How often the agent checks that its router (the server) is still connected, and how many
/// checks in a row must find none before it gives up.
const WATCHDOG_PERIOD: Duration = Duration::from_millis(250);
const WATCHDOG_MISSES: u32 = 3;

/// One of our cars to step at a tick: its index, its state and its newest scan (a car with a
/// lidar).
type Work = (usize, State, Option<Arc<Scan>>);

/// The field of a tick as this agent knows it: every car of the race, in the tick's (starting)
/// order, with its state, whether it is running, and the newest plan kept of it from before
/// the tick.
struct Field(Vec<(CarId, State, bool, Option<Kept>)>);

impl Field {
    fn view(&self) -> Vec<FieldCar<'_>> {
        let cars = self.0.iter();
        cars.map(|(id, state, running, plan)| FieldCar {
            id: id.as_str(),
            state: *state,
            running: *running,
            plan: plan.as_ref().map(|k| (k.tick, &k.positions[..])),
        })
        .collect()
    }
}

/// The cars of a joined agent and what it last did.
pub struct Running {
    joined: Vec<JoinedCar>,
    publishers: Vec<Publisher<'static>>,
    /// Each car's `car/<car>/plan` publisher, when some car of the race reads plans (see [`crate::proto::RaceInfo::plans`]).
    plan_publishers: Option<Vec<Publisher<'static>>>,
    /// The other cars' plans, when one of our cars takes opponents into account.
    book: Option<SharedBook>,
    obstacles: Arc<[Obstacle]>,
    /// Each car's last status, from ticks and events; none before the first tick.
    status: Vec<Option<CarStatus>>,
    last_tick: Option<u64>,
    /// The commands answering `last_tick`, sent again if that tick comes again.
    sent: Vec<(usize, Command)>,
    /// Per joined car with a lidar, its scans; and whether the race is in lockstep, where a
    /// tick is answered only with the scan taken at it.
    scans: Vec<Option<Arc<ScanSlot>>>,
    lockstep: bool,
    /// The link to the server, measured (shared with the round-trip probe).
    latency: Arc<Mutex<Latency>>,
}

/// The agent's clock: ns since the Unix epoch.
fn clock_ns() -> u64 {
    let since = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH);
    since.map_or(0, |d| d.as_nanos() as u64)
}

impl Running {
    pub fn new(
        joined: Vec<JoinedCar>,
        (publishers, plan_publishers): (Vec<Publisher<'static>>, Option<Vec<Publisher<'static>>>),
        book: Option<SharedBook>,
        obstacles: Arc<[Obstacle]>,
        (scans, lockstep): (Vec<Option<Arc<ScanSlot>>>, bool),
    ) -> Self {
        let status = vec![None; joined.len()];
        Self {
            joined,
            publishers,
            plan_publishers,
            book,
            obstacles,
            status,
            last_tick: None,
            sent: Vec::new(),
            scans,
            lockstep,
            latency: Arc::default(),
        }
    }

    /// In lockstep, whether one of our running cars has a scan due at `tick` that has not
    /// come (it was dropped on the way): the tick is left unanswered, and answered when the
    /// server publishes it again, with its scans. In realtime, the newest scan is used.
    fn scan_missing(&self, tick: &Tick) -> bool {
        let slots = self.joined.iter().zip(&self.scans);
        self.lockstep
            && slots.filter_map(|(d, s)| Some((d, s.as_ref()?))).any(|(d, slot)| {
                let running =
                    tick.cars.iter().any(|c| c.id == d.car && c.status == CarStatus::Running);
                running && slot.due(tick.tick) && slot.latest().is_none_or(|l| l.tick != tick.tick)
            })
    }

    /// Notes tick `t`'s apparent delay, and sets each car's lag for its step (realtime only).
    fn note_delay(&mut self, t: &Tick, received_ns: u64, ts: f64) {
        let mut latency = self.latency.lock().unwrap_or_else(|p| p.into_inner());
        let apparent = latency.tick(t.sent_ns, received_ns);
        for d in self.joined.iter_mut() {
            d.lag = if self.lockstep { 0 } else { latency.lag_ticks(apparent, d.last_solve_s, ts) };
        }
    }

    fn report(&self, ending: Ending) -> AgentReport {
        let cars = self.joined.iter().zip(&self.status);
        AgentReport {
            ending,
            cars: cars.map(|(d, s)| (d.car.clone(), s.clone(), d.steps)).collect(),
            predictions: self.joined.iter().map(|d| d.predictions()).collect(),
        }
    }

    fn all_out(&self) -> bool {
        self.status.iter().all(|s| matches!(s, Some(s) if *s != CarStatus::Running))
    }

    pub async fn race(
        mut self,
        session: &Session,
        (race, ts): (&RaceId, f64),
        ticks: &RingChannelHandler<Sample>,
        events: &FifoChannelHandler<Sample>,
        shutdown: impl Future<Output = ()>,
    ) -> Result<AgentReport, AgentError> {
        let mut watchdog = tokio::time::interval(WATCHDOG_PERIOD);
        let mut no_router = 0u32;
        let mut shutdown = std::pin::pin!(shutdown);
        let closed = |what: &str| AgentError::Net(NetError::Closed { what: what.to_owned() });
        let probe =
            tokio::spawn(probe(session.clone(), keys::standings(race), self.latency.clone()));
        let _stop_probe = AbortOnDrop(probe);
        let mut said = tokio::time::Instant::now();
        loop {
            tokio::select! {
                biased;
                _ = &mut shutdown => return Ok(self.report(Ending::Shutdown)),
                event = events.recv_async() => {
                    let sample = event.map_err(|_| closed("receiving events"))?;
                    match net::decode_sample::<proto::Event>(&sample) {
                        Ok(e) if e.kind == "race_over" => return Ok(self.report(Ending::RaceOver)),
                        Ok(e) => self.note_event(&e),
                        Err(e) => tracing::warn!(error = %e, "dropping an event that does not decode"),
                    }
                }
                tick = ticks.recv_async() => {
                    let sample = tick.map_err(|_| closed("receiving ticks"))?;
                    let received_ns = clock_ns();
                    match net::decode_sample::<Tick>(&sample) {
                        Ok(t) => {
                            self.note_delay(&t, received_ns, ts);
                            self.on_tick(&t).await?
                        }
                        Err(e) => tracing::warn!(error = %e, "dropping a tick that does not decode"),
                    }
                    if self.all_out() {
                        return Ok(self.report(Ending::CarsOut));
                    }
                }
                _ = watchdog.tick() => {
                    if said.elapsed() >= SAY_EVERY {
                        said = tokio::time::Instant::now();
                        if let Some(e) = self.latency.lock().unwrap_or_else(|p| p.into_inner()).estimate() {
                            tracing::info!(
                                "link to the server: round trip {:.1} ms, one way {:.1} ms, \
                                 this clock {:+.1} ms from the server's",
                                e.rtt_s * 1e3, e.one_way_s * 1e3, e.offset_s * 1e3
                            );
                        }
                    }
                    let routers = session.info().routers_zid().await.count();
                    no_router = if routers == 0 { no_router + 1 } else { 0 };
                    if no_router >= WATCHDOG_MISSES {
                        let ending = if self.all_out() { Ending::CarsOut } else { Ending::ServerGone };
                        return Ok(self.report(ending));
                    }
                }
            }
        }
    }

    /// One tick: every running car's step, then its command. An older tick is stale; the
    /// tick just answered, again, means the server did not get a command (lost on the way):
    /// the same commands are sent again.
    async fn on_tick(&mut self, tick: &Tick) -> Result<(), AgentError> {
        if self.last_tick.is_some_and(|k| tick.tick < k) {
            return Ok(());
        }
        if self.last_tick == Some(tick.tick) {
            for (i, cmd) in &self.sent {
                net::put_json(&self.publishers[*i], cmd).await?;
            }
            return Ok(());
        }
        for slot in self.scans.iter().flatten() {
            slot.saw(tick.tick);
        }
        if self.scan_missing(tick) {
            tracing::debug!(tick = tick.tick, "a scan of this tick has not come; waiting for it");
            return Ok(());
        }
        self.last_tick = Some(tick.tick);
        let (work, field) = self.todo_list(tick);
        if work.is_empty() {
            self.sent.clear();
            return Ok(());
        }
        let joined = std::mem::take(&mut self.joined);
        let (joined, commands) =
            step_all(joined, (work, field), (tick.tick, tick.t), self.obstacles.clone()).await?;
        self.joined = joined;
        // Each plan before its command: on the same link and priority, it reaches the other
        // agents before the tick that the command completes (see `plans`).
        for (i, _) in &commands {
            self.publish_plan(*i).await?;
        }
        for (i, cmd) in &commands {
            net::put_json(&self.publishers[*i], cmd).await?;
        }
        self.sent = commands;
        Ok(())
    }

    /// Publishes car `i`'s plan of its last step, if it has one and the race reads plans. Not
    /// by the publisher's matching status: that lags a new subscriber's declaration, and a plan
    /// skipped for it would change what an opponent predicts.
    async fn publish_plan(&mut self, i: usize) -> Result<(), AgentError> {
        let Some(publishers) = &self.plan_publishers else {
            return Ok(());
        };
        let Some(plan) = self.joined[i].plan() else {
            return Ok(());
        };
        if let Some(book) = &self.book {
            let car = plan.car.clone();
            book.lock().unwrap_or_else(|p| p.into_inner()).offer(&car, plan.clone());
        }
        net::put_json(&publishers[i], &plan).await?;
        Ok(())
    }

    /// Which of our cars are running at this tick, with their states, and the field they see;
    /// records every status.
    fn todo_list(&mut self, tick: &Tick) -> (Vec<Work>, Field) {
        let mut work = Vec::new();
        let mut book = self.book.as_ref().map(|b| b.lock().unwrap_or_else(|p| p.into_inner()));
        if let Some(b) = book.as_mut() {
            b.now = b.now.max(tick.tick);
        }
        for (i, d) in self.joined.iter().enumerate() {
            let Some(c) = tick.cars.iter().find(|c| c.id == d.car) else {
                tracing::warn!(car = %d.car, tick = tick.tick, "the tick does not list this car");
                continue;
            };
            if self.status[i].as_ref() != Some(&c.status) && c.status != CarStatus::Running {
                tracing::info!(car = %d.car, status = ?c.status, "car out of the race");
            }
            self.status[i] = Some(c.status.clone());
            if c.status == CarStatus::Running {
                let scan = self.scans[i].as_ref().and_then(|s| s.latest());
                work.push((i, c.state, scan));
            }
        }
        let field = tick.cars.iter().map(|o| {
            let plan = book.as_ref().and_then(|b| b.before(&o.id, tick.tick));
            (o.id.clone(), o.state, o.status == CarStatus::Running, plan)
        });
        (work, Field(field.collect()))
    }

    /// A finish or retirement of one of our cars, from the `events` stream: a car's last
    /// status, which no later tick may show (the race can end at the same step).
    fn note_event(&mut self, e: &proto::Event) {
        let Some(car) = e.data.get("car").and_then(|c| c.as_str()) else {
            return;
        };
        let Some(i) = self.joined.iter().position(|d| d.car.as_str() == car) else {
            return;
        };
        match e.kind.as_str() {
            "finished" => self.status[i] = Some(CarStatus::Finished),
            "retired" => {
                let reason = e.data.get("reason").and_then(|r| r.as_str()).unwrap_or("retired");
                self.status[i] = Some(CarStatus::Retired { reason: reason.to_owned() });
            }
            _ => {}
        }
    }
}

/// How often the agent logs its link's estimates (at info level: `RUST_LOG=info`).
const SAY_EVERY: Duration = Duration::from_secs(5);

/// Aborts a task when dropped: the probe ends with the race loop.
struct AbortOnDrop(tokio::task::JoinHandle<()>);

impl Drop for AbortOnDrop {
    fn drop(&mut self) {
        self.0.abort();
    }
}

/// Times a round trip to the server every [`PROBE_EVERY`]: a `get` of `standings`, which the
/// server answers from its race loop. A query that gets no answer within a second is no
/// sample (the link may be cut).
async fn probe(session: Session, key: String, latency: Arc<Mutex<Latency>>) {
    let mut every = tokio::time::interval(PROBE_EVERY);
    loop {
        every.tick().await;
        let start = std::time::Instant::now();
        let answer = net::query_json::<proto::Standings>(&session, &key, Duration::from_secs(1));
        if answer.await.is_ok() {
            latency.lock().unwrap_or_else(|p| p.into_inner()).round_trip(start.elapsed());
        }
    }
}

/// Runs the controller steps of one tick and hands the joined cars back with the commands.
///
/// On the agent's own task (blocking its thread for the tick's steps): the agent has nothing
/// else to do until the commands are out, and in a lockstep race on few cores every thread
/// hand-over per tick costs more than keeping the solves off this thread saves. One car (the
/// usual agent): its step runs right here. Several cars: on rayon's pool (one thread per
/// core, started once), one car a job, so that a thread done with a fast solve steals the
/// next car. Before, every tick handed the cars to tokio's blocking pool, which
/// spawned the other threads anew: three thread hand-overs and a thread start a tick.
async fn step_all(
    mut joined: Vec<JoinedCar>,
    (work, field): (Vec<Work>, Field),
    at: (u64, f64),
    obstacles: Arc<[Obstacle]>,
) -> Result<(Vec<JoinedCar>, Vec<(usize, Command)>), AgentError> {
    let field = field.view();
    let step = std::panic::AssertUnwindSafe(|| {
        if let [(i, x, scan)] = work.as_slice() {
            return vec![(*i, joined[*i].step(at, (*x, scan.as_deref()), &obstacles, &field))];
        }
        // Our cars stepped this tick with their work, in the joined cars' order.
        let mut jobs: Vec<(usize, &mut JoinedCar, &Work)> = joined
            .iter_mut()
            .enumerate()
            .filter_map(|(i, d)| work.iter().find(|w| w.0 == i).map(|w| (i, d, w)))
            .collect();
        jobs.par_iter_mut()
            .with_max_len(1)
            .map(|(i, d, (_, x, scan))| (*i, d.step(at, (*x, scan.as_deref()), &obstacles, &field)))
            .collect()
    });
    // A panicking controller is a bug: the agent stops with its message rather than hide it.
    let commands =
        std::panic::catch_unwind(step).map_err(|p| AgentError::Panicked(panic_text(&*p)))?;
    drop(field);
    Ok((joined, commands))
}

/// The message of a caught panic.
fn panic_text(p: &(dyn std::any::Any + Send)) -> String {
    let text = p
        .downcast_ref::<&str>()
        .map(|s| s.to_string())
        .or_else(|| p.downcast_ref::<String>().cloned());
    text.unwrap_or_else(|| "(no message)".into())
}
