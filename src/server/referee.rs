//! The race loop: the one task that owns the race session, the roster and the command desk,
//! and mutates them without locks as inputs arrive. Phases: gathering (until every car has
//! an agent, or the join timeout), racing under one of the two clocks, and leaving (the final
//! messages, then a bounded wait for the agents to go).

use std::future::Future;
use std::pin::Pin;
use std::time::{Duration, Instant};

use tokio::sync::mpsc;

use super::clock;
use super::desk::Desk;
use super::limiter::{Limiter, WARN_EVERY};
use super::publish;
use super::roster::{Phase, Roster};
use super::wire::{Input, Presence, Wire};
use super::{ServerError, ServerOptions};
use crate::proto::{CarId, RaceId};
use crate::race::inprocess::PROGRESS_EVERY_S;
use crate::race::{CarCommand, Progress, Session};
use crate::scenario::{Clock, Scenario};
use crate::sim::{RaceEvent, RaceStatus, RetireReason};

/// How long lockstep waits for a tick's commands before it publishes the tick again.
pub const REPUBLISH_EVERY: Duration = Duration::from_millis(100);

/// What woke the loop.
enum Next {
    Input(Input),
    Presence(Presence),
    Deadline,
    Shutdown,
}

/// How a racing phase ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Flow {
    Over,
    Shutdown,
}

pub struct Referee<'a> {
    pub session: Session,
    pub wire: Wire,
    pub roster: Roster,
    pub desk: Desk,
    pub ids: Vec<CarId>,
    pub race: RaceId,
    pub scenario: &'a Scenario,
    pub csv: String,
    pub opts: ServerOptions,
    pub inputs: mpsc::Receiver<Input>,
    pub presence: mpsc::UnboundedReceiver<Presence>,
    pub shutdown: Pin<Box<dyn Future<Output = ()> + Send + 'a>>,
    pub phase: Phase,
    /// Publish the current tick again: an agent came (back) while the clock waited for it,
    /// and a publication it did not subscribe in time for would stall lockstep until the
    /// timeout.
    pub(super) republish: bool,
    last_standings: Instant,
    next_progress_s: f64,
    /// The tick of the last progress report, so that the end is not reported twice.
    progress_tick: Option<u64>,
    /// At most one warning per car per second about the commands it drops.
    pub(super) warnings: Limiter,
    /// The same for refused joins, apart: a flood of joins must not hide dropped commands.
    pub(super) join_warnings: Limiter,
    /// Each car's queue overflows as last seen by the loop, to warn about new ones.
    pub(super) overflow_seen: Vec<u64>,
}

impl<'a> Referee<'a> {
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        session: Session,
        wire: Wire,
        roster: Roster,
        scenario: &'a Scenario,
        csv: String,
        opts: ServerOptions,
        inputs: mpsc::Receiver<Input>,
        presence: mpsc::UnboundedReceiver<Presence>,
        shutdown: Pin<Box<dyn Future<Output = ()> + Send + 'a>>,
    ) -> Self {
        let ids: Vec<CarId> = (0..roster.len()).map(|i| roster.car(i).clone()).collect();
        let cars = ids.len();
        Self {
            desk: Desk::new(scenario.clock, roster.len()),
            race: opts.race_id.clone(),
            session,
            wire,
            roster,
            ids,
            scenario,
            csv,
            opts,
            inputs,
            presence,
            shutdown,
            phase: Phase::Gathering,
            republish: false,
            last_standings: Instant::now(),
            next_progress_s: PROGRESS_EVERY_S,
            progress_tick: None,
            warnings: Limiter::new(cars, WARN_EVERY),
            join_warnings: Limiter::new(cars, WARN_EVERY),
            overflow_seen: vec![0; cars],
        }
    }

    /// Waits for the next input, the deadline (if any) or the shutdown. The shutdown wins
    /// ties, then presence (a lost agent changes how long to wait), then the rest.
    async fn next(&mut self, until: Option<Instant>) -> Next {
        let sleep = async {
            match until {
                Some(t) => tokio::time::sleep_until(t.into()).await,
                None => std::future::pending().await,
            }
        };
        tokio::select! {
            biased;
            _ = &mut self.shutdown => Next::Shutdown,
            Some(p) = self.presence.recv() => Next::Presence(p),
            Some(i) = self.inputs.recv() => {
                self.wire.dropped.release(&i);
                Next::Input(i)
            }
            _ = sleep => Next::Deadline,
        }
    }

    /// Handles what woke the loop; true on shutdown.
    async fn wake(&mut self, next: Next) -> bool {
        match next {
            Next::Input(i) => self.input(i).await,
            Next::Presence(p) => self.arrived_or_left(p),
            Next::Deadline => {}
            Next::Shutdown => return true,
        }
        false
    }

    fn running(&self, i: usize) -> bool {
        self.session.observations().cars[i].status == RaceStatus::Running
    }

    /// Until every car has an agent, or the join timeout: then the cars without one are
    /// retired (`agent_lost`) and the race starts. `Some` when it ends before it starts.
    pub async fn gather(&mut self) -> Result<Option<Flow>, ServerError> {
        let deadline = Instant::now() + self.opts.join_timeout;
        while !self.roster.all_ready() && Instant::now() < deadline {
            let next = self.next(Some(deadline)).await;
            if self.wake(next).await {
                return Ok(Some(Flow::Shutdown));
            }
        }
        for i in 0..self.roster.len() {
            if !self.roster.is_ready(i) {
                tracing::warn!(car = %self.ids[i], "no agent joined in time: retired");
                let events = self.session.retire(self.ids[i].as_str(), RetireReason::AgentLost)?;
                self.publish_events(&events).await;
            }
        }
        self.phase = Phase::Racing;
        self.republish = false;
        self.roster.start(Instant::now());
        let ready = (0..self.roster.len()).filter(|&i| self.roster.is_ready(i)).count();
        if let Some(start) = self.opts.on_start.take() {
            start(ready);
        }
        Ok(self.session.is_over().then_some(Flow::Over))
    }

    /// Lockstep: publish tick k, wait until every running car's command for k is in (or its
    /// wait is over: `tick_timeout_ms` for a present agent, the end of the hold for one whose
    /// token is gone, the grace after its last sign of life; and for a present one, at the
    /// latest, the allowance after it, when it is retired `agent_lost`), step. The allowance
    /// is the grace, or the tick timeout if that is longer: a scenario that gives its agents
    /// a long timeout keeps a slow agent's car for it, token or no token (anyone may declare
    /// one). So a dead agent stalls the clock for at most the grace once its token is gone,
    /// and the allowance while someone else's stands. While it waits, tick k is
    /// published again every [`REPUBLISH_EVERY`]: ticks and commands go with congestion
    /// control `Drop`, and a lost one would otherwise cost a whole timeout and a miss (agents
    /// answer a repeated tick with the command they already sent), which would make the race
    /// depend on the network.
    pub async fn lockstep(&mut self) -> Result<Flow, ServerError> {
        let timeout = Duration::from_millis(self.scenario.rules.tick_timeout_ms);
        let grace = self.opts.lost_grace;
        let allowance = grace.max(timeout);
        let started = Instant::now();
        // The cars whose command for the last tick was applied: waiting on the server, not
        // silent, until the next tick is out.
        let mut answered = vec![false; self.ids.len()];
        while !self.session.is_over() {
            let k = self.session.observations().tick;
            if self.pace(started).await {
                return Ok(Flow::Shutdown);
            }
            self.publish_tick().await;
            let now = Instant::now();
            for i in (0..self.ids.len()).filter(|&i| answered[i]) {
                self.roster.heard(i, now);
            }
            let mut tick_deadline = Instant::now() + timeout;
            let mut republish_at = Instant::now() + REPUBLISH_EVERY;
            let mut extended = false;
            loop {
                let now = Instant::now();
                let arrived = std::mem::take(&mut self.republish);
                if arrived || now >= republish_at {
                    self.publish_tick().await;
                    republish_at = now + REPUBLISH_EVERY;
                }
                // An agent that (re)joined while the clock waited gets the whole timeout for
                // its first answer: it may have taken over a held car near the end of the
                // tick's wait, and missing the tick would be for nothing it did. Once per
                // tick, so that tokens coming and going cannot stall the clock.
                if arrived && !extended {
                    tick_deadline = tick_deadline.max(now + timeout);
                    extended = true;
                }
                let until = (0..self.ids.len())
                    .filter(|&i| self.running(i) && !self.desk.has(i, k))
                    .map(|i| self.roster.wait_until(i, grace, allowance, tick_deadline))
                    .filter(|&d| d > now)
                    .min();
                let Some(until) = until else { break };
                let next = self.next(Some(until.min(republish_at))).await;
                if self.wake(next).await {
                    return Ok(Flow::Shutdown);
                }
            }
            self.retire_lost(allowance, |desk, i| !desk.has(i, k)).await?;
            let commands: Vec<CarCommand> =
                (0..self.ids.len()).map(|i| self.desk.take(i, k, true)).collect();
            answered = commands.iter().map(|c| c.input.is_some()).collect();
            self.step(&commands).await?;
        }
        Ok(Flow::Over)
    }

    /// With [`ServerOptions::pace`], waits (serving inputs meanwhile) until the wall clock has
    /// caught up with race time: tick k goes out no earlier than `t_k / pace` after the start.
    /// Only when ahead: a race slower than the pace is never hurried, and no command waits
    /// for it (tick k is not out yet), so the results do not change. True on shutdown.
    async fn pace(&mut self, started: Instant) -> bool {
        // A pace that is not a positive number (no finite wait) paces nothing.
        let wait = self.opts.pace.and_then(|pace| {
            Duration::try_from_secs_f64(self.session.observations().t_s / pace).ok()
        });
        let Some(wait) = wait else {
            return false;
        };
        let due = started + wait;
        while Instant::now() < due {
            let next = self.next(Some(due)).await;
            if self.wake(next).await {
                return true;
            }
        }
        false
    }

    /// Realtime: a tick every Ts of wall-clock time. What arrived since the last tick applies
    /// (late if computed for an earlier tick); nothing new is a miss, except for a car whose
    /// agent is held, which the hold's end decides. A server that falls behind starts the
    /// next period from now: no burst of catch-up ticks no agent could answer.
    pub async fn realtime(&mut self) -> Result<Flow, ServerError> {
        let ts = Duration::from_secs_f64(self.scenario.ts);
        let grace = self.opts.lost_grace;
        self.publish_tick().await;
        let mut deadline = Instant::now() + ts;
        while !self.session.is_over() {
            match self.next(Some(deadline)).await {
                Next::Deadline => {}
                next => {
                    if self.wake(next).await {
                        return Ok(Flow::Shutdown);
                    }
                    continue;
                }
            }
            self.retire_lost(grace, |_, _| true).await?;
            let k = self.session.observations().tick;
            let commands: Vec<CarCommand> = (0..self.ids.len())
                .map(|i| {
                    let held = self.roster.hold_ends(i, grace).is_some();
                    self.desk.take(i, k, !held)
                })
                .collect();
            self.step(&commands).await?;
            if self.session.is_over() {
                break;
            }
            self.publish_tick().await;
            deadline = clock::next_deadline(deadline, Instant::now(), ts);
        }
        Ok(Flow::Over)
    }

    /// Retires the running cars the server is `waiting` on (lockstep: whose command for the
    /// tick is not in) that have shown no sign of life for the grace once held, or for
    /// `allowance` while a token stands: the token is no sign of life (see `roster`).
    async fn retire_lost(
        &mut self,
        allowance: Duration,
        waiting: impl Fn(&Desk, usize) -> bool,
    ) -> Result<(), ServerError> {
        let now = Instant::now();
        let grace = self.opts.lost_grace;
        for i in 0..self.ids.len() {
            let lost = self.roster.retire_at(i, grace, allowance).is_some_and(|t| t <= now);
            if lost && waiting(&self.desk, i) && self.running(i) {
                let silent = self.roster.allowed_silence(i, grace, allowance).as_secs_f64();
                tracing::warn!(car = %self.ids[i], "agent lost: no signed command for {silent} s");
                let events = self.session.retire(self.ids[i].as_str(), RetireReason::AgentLost)?;
                self.publish_events(&events).await;
            }
        }
        Ok(())
    }

    async fn step(&mut self, commands: &[CarCommand]) -> Result<(), ServerError> {
        let events = self.session.step(commands)?;
        self.publish_events(&events).await;
        let t = self.session.observations().t_s;
        if self.last_standings.elapsed() >= self.opts.standings_every {
            self.publish_standings().await;
        }
        if t >= self.next_progress_s - 1e-9 {
            self.next_progress_s += PROGRESS_EVERY_S;
            self.report_progress();
        }
        Ok(())
    }

    /// The tick, after the scans taken at it: on one link and priority, an agent has a car's
    /// scan before the tick it is for.
    async fn publish_tick(&mut self) {
        let snapshot = self.session.observations();
        for (i, car) in snapshot.cars.iter().enumerate() {
            let (Some(scan), Some(lidar)) = (&car.scan, self.session.lidar(i)) else { continue };
            if scan.tick == snapshot.tick && car.status == RaceStatus::Running {
                self.wire.put_scan(i, &publish::scan(scan, lidar)).await;
            }
        }
        let tick = publish::tick(self.session.observations(), &self.ids, publish::clock_ns());
        self.wire.put(&self.wire.tick, &tick).await;
    }

    async fn publish_events(&mut self, events: &[RaceEvent]) {
        for e in events {
            // One line per retirement, whatever its cause: operators (and the fault tests)
            // time retirements by it.
            if let crate::sim::EventKind::Retired { car, reason } = &e.kind {
                tracing::warn!("car {car} retired ({}) at {:.3} s", reason.name(), e.t_s);
            }
            self.wire.put(&self.wire.events, &publish::event(e)).await;
        }
    }

    pub async fn publish_standings(&mut self) {
        self.last_standings = Instant::now();
        let s = publish::standings(self.session.world());
        self.wire.put(&self.wire.standings, &s).await;
    }

    /// The race stopped before its end: agents are told, as they would be by the world's own
    /// `race_over`.
    pub async fn publish_aborted(&mut self, why: &str) {
        let e = publish::aborted(self.session.observations().t_s, why);
        self.wire.put(&self.wire.events, &e).await;
    }

    pub fn report_progress(&mut self) {
        let p = Progress::of(&self.session, self.scenario.laps);
        if self.progress_tick.replace(p.tick) == Some(p.tick) {
            return;
        }
        if let Some(f) = self.opts.progress.as_mut() {
            f(&p);
        }
    }

    /// After the finish: answers queries (joins are refused: the race is over) until every
    /// agent's token is gone or `limit` passes, so that the last messages reach the agents
    /// before the router closes.
    pub async fn leave(&mut self, limit: Duration) {
        self.phase = Phase::Over;
        let deadline = Instant::now() + limit;
        while (0..self.ids.len()).any(|i| self.roster.is_ready(i)) && Instant::now() < deadline {
            let next = self.next(Some(deadline)).await;
            if self.wake(next).await {
                return;
            }
        }
    }
}

impl Referee<'_> {
    /// Runs the racing phase of the scenario's clock.
    pub async fn race(&mut self) -> Result<Flow, ServerError> {
        match self.scenario.clock {
            Clock::Lockstep => self.lockstep().await,
            Clock::Realtime => self.realtime().await,
        }
    }
}
