//! The race world: the cars, their plants, the clock in ticks, and one [`World::step`].
//!
//! A step is one control period Ts, in four phases:
//! 1. physics: every running car's plant advances once, holding the input it was given (or,
//!    with the plant's actuator lags, the input passing through the car's own actuators);
//! 2. contacts (`contacts`), after the response under physical contact (`physical`): car–car, car–obstacle and car–edge over the tick's
//!    motion, incidents opened and closed, retirements for contact;
//! 3. laps and rules: progress, line crossings, finishes, stuck cars;
//! 4. the race-over check, and the digest.
//!
//! A car that finishes or retires leaves the track: its state is frozen at rest where it
//! stopped, its inputs are ignored and it takes no part in collisions (a retired car is towed
//! away, not left as a wreck for the next car).
//!
//! Under [`ContactPolicy::Ghost`](super::ContactPolicy) and `Retire` there are no contact
//! dynamics: touching shapes do not push each other (ghost: cars drive through each other and
//! through obstacles, and the contacts are only recorded; retire: a deep enough contact ends
//! the car's race instead of deflecting it). Under `Physical` a response phase (`physical`)
//! comes between the plant and the contacts: impacts stop the cars and impulses set their
//! speeds, and the contact phase records what is left.

use std::sync::Arc;

use crate::model::{Actuators, Input, Plant, State, PHI, PX, PY, VX};
use crate::sim::Body;
use crate::stats::{Digest, LogHistogram};
use crate::track::{Obstacle, Track};

use super::collide::{Motion, Place, Shapes};
use super::events::{EventKind, RaceEvent};
use super::impulse::Material;
use super::laps::{LapTracker, StartLine};
use super::overtakes::{PassTracker, PassView};
use super::record::IncidentRecord;
use super::results::OverReason;
use super::rules::{grid, ContactPolicy, RaceRules, RetireReason};
use super::touches::{Other, Push, Touch};

/// A car entered in the race.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct CarSpec {
    pub id: String,
    /// The agent profile it runs (for the leaderboard).
    pub profile: String,
}

/// Why a world could not be built.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SimError {
    #[error("rules.{field}: {message}")]
    BadRule { field: &'static str, message: String },
    #[error("a race needs at least one car")]
    NoCars,
    #[error("car id `{0}` appears twice; give every car its own id")]
    DuplicateCar(String),
    #[error("obstacle {index}: the radius must be a finite number > 0 (got {radius})")]
    BadObstacle { index: usize, radius: f64 },
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) enum Status {
    Running,
    Finished { at: f64 },
    Retired { reason: RetireReason, at: f64 },
}

/// One car's race.
#[derive(Debug, Clone)]
pub(super) struct Car {
    pub spec: CarSpec,
    pub x: State,
    /// The car's steering and motor between command and tyres, when the plant has lags
    /// (`None`: the plant holds each command over the tick, as it always did).
    pub actuators: Option<Actuators>,
    /// The state at the start of the current tick.
    pub prev: State,
    pub status: Status,
    /// Projection of the CoG: nearest sample (the next search's hint) and arc length.
    pub hint: usize,
    pub s: f64,
    /// Set when the hint cannot be trusted (the body went over an edge): search globally.
    pub lost: bool,
    pub laps: LapTracker,
    pub best_progress: f64,
    pub best_at: f64,
    pub missed: u32,
    pub missed_run: u32,
    pub missed_now: bool,
    pub late: u32,
    pub solve_ms: LogHistogram,
    pub incidents: usize,
    pub min_clearance: Option<f64>,
    /// Race distance at the grid: the slot's arc length behind the line (m, ≤ 0).
    pub start_m: f64,
    pub overtakes: u32,
    /// Time penalties given (s).
    pub penalty_s: f64,
}

/// A car's id by its index, for the incident record (see `record`).
pub(super) fn car_ids(cars: &[Car]) -> impl Fn(u32) -> String + '_ {
    move |i| cars[i as usize].spec.id.clone()
}

impl Car {
    pub fn place(&self) -> Place {
        Place { x: self.x[PX], y: self.x[PY], phi: self.x[PHI] }
    }
    pub fn running(&self) -> bool {
        self.status == Status::Running
    }
}

/// The race world. Pure: no clock, no thread, no I/O; the caller drives it tick by tick.
pub struct World {
    pub(super) track: Arc<Track>,
    pub(super) obstacles: Vec<Obstacle>,
    pub(super) plant: Plant,
    pub(super) rules: RaceRules,
    pub(super) body: Body,
    pub(super) shapes: Shapes,
    pub(super) line: StartLine,
    pub(super) cars: Vec<Car>,
    pub(super) incidents: Vec<IncidentRecord>,
    /// Open incident per car pair (`i * n + j`, `i < j`), per car and obstacle (`i * m + k`),
    /// per car on the track limits.
    pub(super) open_pair: Vec<Option<usize>>,
    pub(super) open_obstacle: Vec<Option<usize>>,
    pub(super) open_limits: Vec<Option<usize>>,
    /// Scratch, reused every tick: each car's motion, whether it moved, whether it must retire.
    pub(super) motions: Vec<Motion>,
    pub(super) moved: Vec<bool>,
    pub(super) doomed: Vec<bool>,
    pub(super) tick: u64,
    pub(super) digest: Digest,
    pub(super) over: Option<OverReason>,
    pub(super) leader_at: Option<f64>,
    pub(super) finishers: u32,
    pub(super) passes: PassTracker,
    /// Scratch: overtakes made per car this tick.
    pub(super) made: Vec<u32>,
    /// Scratch of the physical response: what each car may hit, where each stopped (tick
    /// fraction), the contacts at the end poses, and the impulses for the incidents.
    pub(super) candidates: Vec<(usize, Other)>,
    pub(super) cut: Vec<f64>,
    pub(super) touches: Vec<Touch>,
    pub(super) pushes: Vec<Push>,
    /// The incidents whose cars' yaw rate is watched for a spin (see `watch_spins`).
    pub(super) spinning: Vec<usize>,
}

impl World {
    /// A race on `track` with `obstacles`, every car simulated by `plant`, cars on the grid
    /// in the order given (see [`grid`]).
    pub fn new(
        track: Arc<Track>,
        obstacles: Vec<Obstacle>,
        plant: Plant,
        rules: RaceRules,
        cars: Vec<CarSpec>,
    ) -> Result<World, SimError> {
        rules.validate().map_err(|(field, message)| SimError::BadRule { field, message })?;
        if cars.is_empty() {
            return Err(SimError::NoCars);
        }
        for (i, c) in cars.iter().enumerate() {
            if cars[..i].iter().any(|d| d.id == c.id) {
                return Err(SimError::DuplicateCar(c.id.clone()));
            }
        }
        for (index, o) in obstacles.iter().enumerate() {
            if !o.radius.is_finite() || o.radius <= 0.0 || !o.x.is_finite() || !o.y.is_finite() {
                return Err(SimError::BadObstacle { index, radius: o.radius });
            }
        }
        let body = Body::default();
        let (n, m) = (cars.len(), obstacles.len());
        let starts = grid(&track, &body, n);
        let cars = cars
            .into_iter()
            .zip(starts)
            .map(|(spec, x)| {
                let proj = track.project([x[PX], x[PY]], None);
                Car {
                    spec,
                    x,
                    actuators: plant.actuators(rules.ts),
                    prev: x,
                    status: Status::Running,
                    hint: proj.index,
                    s: proj.s,
                    lost: false,
                    laps: LapTracker::default(),
                    best_progress: 0.0,
                    best_at: 0.0,
                    missed: 0,
                    missed_run: 0,
                    missed_now: false,
                    late: 0,
                    solve_ms: LogHistogram::default(),
                    incidents: 0,
                    min_clearance: None,
                    start_m: track.progress_delta(0.0, proj.s).min(0.0),
                    overtakes: 0,
                    penalty_s: 0.0,
                }
            })
            .collect::<Vec<Car>>();
        let passes = PassTracker::new(&cars.iter().map(|c: &Car| c.start_m).collect::<Vec<_>>());
        Ok(World {
            shapes: Shapes::new(&body, &obstacles, &track),
            line: StartLine::of(&track),
            track,
            obstacles,
            plant,
            rules,
            body,
            cars,
            incidents: Vec::new(),
            open_pair: vec![None; n * n],
            open_obstacle: vec![None; n * m],
            open_limits: vec![None; n],
            motions: vec![Motion::fixed(); n],
            moved: vec![false; n],
            doomed: vec![false; n],
            tick: 0,
            digest: Digest::default(),
            over: None,
            leader_at: None,
            finishers: 0,
            passes,
            made: vec![0; n],
            candidates: Vec::new(),
            cut: Vec::new(),
            touches: Vec::new(),
            pushes: Vec::new(),
            spinning: Vec::new(),
        })
    }

    pub fn rules(&self) -> &RaceRules {
        &self.rules
    }
    pub fn track(&self) -> &Arc<Track> {
        &self.track
    }
    pub fn num_cars(&self) -> usize {
        self.cars.len()
    }
    /// The index of the car with this id.
    pub fn car_index(&self, id: &str) -> Option<usize> {
        self.cars.iter().position(|c| c.spec.id == id)
    }
    /// Race time (s): ticks × Ts, never a sum that drifts.
    pub fn time(&self) -> f64 {
        self.tick as f64 * self.rules.ts
    }
    pub fn tick_index(&self) -> u64 {
        self.tick
    }
    /// The car's true state (the plant's), for the agent that drives it.
    pub fn observation(&self, car: usize) -> Option<State> {
        self.cars.get(car).map(|c| c.x)
    }
    /// Whether the car is still racing (not finished, not retired).
    pub fn is_running(&self, car: usize) -> bool {
        self.cars.get(car).is_some_and(Car::running)
    }
    pub fn is_over(&self) -> bool {
        self.over.is_some()
    }
    pub fn over_reason(&self) -> Option<OverReason> {
        self.over
    }

    /// Moves a car to `x` without crediting any progress — for scripted situations and tests.
    /// Its lap bookkeeping is untouched: a teleport is a short cut like any other.
    pub fn place(&mut self, car: usize, x: State) {
        let Some(c) = self.cars.get_mut(car) else { return };
        if !c.running() || x.iter().any(|v| !v.is_finite()) {
            return;
        }
        let proj = self.track.project([x[PX], x[PY]], None);
        (c.x, c.prev, c.hint, c.s) = (x, x, proj.index, proj.s);
    }

    /// One control period: `inputs[i]` drives car `i` for Ts. Inputs for cars that are not
    /// running are ignored; a missing one coasts (`[0, 0]`); a non-finite component is taken
    /// as 0 and the steering is clamped to the rules' stop. Returns what happened, in time
    /// order. After the race is over, does nothing.
    pub fn step(&mut self, inputs: &[Input]) -> Vec<RaceEvent> {
        let mut events = Vec::new();
        if self.over.is_some() {
            return events;
        }
        let (ts, t0) = (self.rules.ts, self.time());
        let steer = self.rules.max_steer_rad;
        for (i, c) in self.cars.iter_mut().enumerate() {
            self.moved[i] = c.running();
            self.doomed[i] = false;
            let a = c.place();
            c.prev = c.x;
            if c.running() {
                let u = inputs.get(i).copied().unwrap_or([0.0, 0.0]);
                let u = u.map(|v| if v.is_finite() { v } else { 0.0 });
                let u = [u[0], u[1].clamp(-steer, steer)];
                let x = match c.actuators.as_mut() {
                    Some(a) => self.plant.advance_lagged(&c.x, &u, ts, a),
                    None => self.plant.advance(&c.x, &u, ts),
                };
                if x.iter().all(|v| v.is_finite()) {
                    c.x = x;
                } else {
                    self.doomed[i] = true;
                }
            }
            self.motions[i] = Motion { a, b: c.place(), radius: self.shapes.car_radius };
        }
        self.tick += 1;
        let t1 = self.time();
        for i in 0..self.cars.len() {
            if self.doomed[i] {
                self.doomed[i] = false;
                self.moved[i] = false;
                self.retire_at(i, RetireReason::InvalidState, t1, &mut events);
            }
        }

        if let ContactPolicy::Physical { restitution, friction, walls } = self.rules.contact {
            self.respond(Material { restitution, friction }, walls);
        }
        self.contacts(t0, &mut events);
        self.watch_spins(t1);
        self.laps_and_rules(t0, &mut events);
        self.overtakes(t1, &mut events);
        for c in &mut self.cars {
            if !c.missed_now {
                c.missed_run = 0;
            }
            c.missed_now = false;
        }
        self.check_over(&mut events);
        events.sort_by(|a, b| a.t_s.total_cmp(&b.t_s));

        self.digest.add_f64(self.tick as f64);
        for c in &self.cars {
            for v in c.x {
                self.digest.add_f64(v);
            }
        }
        for e in &events {
            digest_event(&mut self.digest, e);
        }
        events
    }

    /// Progress, laps, finishes and stuck cars, for the cars that moved this tick.
    fn laps_and_rules(&mut self, t0: f64, events: &mut Vec<RaceEvent>) {
        let (ts, t1, length) = (self.rules.ts, self.time(), self.track.length());
        let mut finishing: Vec<(usize, f64)> = Vec::new();
        for (i, c) in self.cars.iter_mut().enumerate() {
            if !self.moved[i] || !c.running() {
                continue;
            }
            let (p0, p1) = ([c.prev[PX], c.prev[PY]], [c.x[PX], c.x[PY]]);
            let proj = self.track.project(p1, (!c.lost).then_some(c.hint));
            let ds = self.track.progress_delta(c.s, proj.s);
            let gain = LapTracker::credit(ds, self.motions[i].travel());
            (c.hint, c.s, c.lost) = (proj.index, proj.s, false);
            if let Some(lap) = c.laps.step(&self.line, length, (p0, p1), gain, (t0, ts)) {
                events.push(RaceEvent {
                    t_s: lap.at_s,
                    kind: EventKind::LapCompleted {
                        car: c.spec.id.clone(),
                        lap: lap.number,
                        lap_time_s: lap.time_s,
                        sectors_s: lap.sectors_s,
                    },
                });
                if self.rules.laps.is_some_and(|n| lap.number >= n) {
                    finishing.push((i, lap.at_s));
                    continue;
                }
            }
            if c.laps.progress > c.best_progress + self.rules.stuck_progress_m {
                (c.best_progress, c.best_at) = (c.laps.progress, t1);
            } else if t1 - c.best_at > self.rules.stuck_after_s {
                self.doomed[i] = true;
            }
        }
        finishing.sort_by(|a, b| a.1.total_cmp(&b.1));
        for (i, at) in finishing {
            self.finishers += 1;
            self.leader_at.get_or_insert(at);
            let c = &mut self.cars[i];
            c.status = Status::Finished { at };
            c.x[VX..].fill(0.0);
            events.push(RaceEvent {
                t_s: at,
                kind: EventKind::Finished {
                    car: c.spec.id.clone(),
                    position: self.finishers,
                    total_time_s: at,
                },
            });
            self.leave_track(i, at, events);
        }
        for i in 0..self.cars.len() {
            if std::mem::take(&mut self.doomed[i]) {
                self.retire_at(i, RetireReason::Stuck, t1, events);
            }
        }
    }

    /// Changes of race order among the cars still running after this tick's rules.
    fn overtakes(&mut self, t1: f64, events: &mut Vec<RaceEvent>) {
        if self.cars.len() < 2 {
            return;
        }
        let view: Vec<PassView> = self
            .cars
            .iter()
            .map(|c| PassView {
                distance: c.start_m + c.laps.progress,
                running: c.running(),
                id: &c.spec.id,
                laps: c.laps.laps.len() as u32,
            })
            .collect();
        self.made.iter_mut().for_each(|m| *m = 0);
        self.passes.update(t1, &view, &mut self.made, events);
        for (c, m) in self.cars.iter_mut().zip(&self.made) {
            c.overtakes += m;
        }
    }

    fn check_over(&mut self, events: &mut Vec<RaceEvent>) {
        let t = self.time();
        let reason = if !self.cars.iter().any(Car::running) {
            Some(OverReason::NoCarRunning)
        } else if self.leader_at.is_some_and(|a| t >= a + self.rules.grace_s - 1e-9) {
            Some(OverReason::GraceExpired)
        } else if t >= self.rules.time_limit_s - 1e-9 {
            Some(OverReason::TimeLimit)
        } else {
            None
        };
        if let Some(reason) = reason {
            self.over = Some(reason);
            events.push(RaceEvent { t_s: t, kind: EventKind::RaceOver { reason } });
        }
    }

    /// Records a solve time (ms) the car's agent reported for this tick. Non-finite or
    /// negative values are dropped.
    pub fn report_solve(&mut self, car: usize, solve_ms: f64) {
        if let Some(c) = self.cars.get_mut(car).filter(|c| c.running()) {
            if solve_ms.is_finite() && solve_ms >= 0.0 {
                c.solve_ms.add(solve_ms);
            }
        }
    }

    /// The car's command for the coming tick did not arrive in time (the caller holds its last
    /// one). Call before [`World::step`]; more than [`RaceRules::max_missed_ticks`] in a row
    /// retire the car, and the events say so.
    pub fn report_missed(&mut self, car: usize) -> Vec<RaceEvent> {
        let limit = self.rules.max_missed_ticks;
        let Some(c) = self.cars.get_mut(car).filter(|c| c.running()) else { return Vec::new() };
        c.missed += 1;
        c.missed_run += 1;
        c.missed_now = true;
        if c.missed_run > limit {
            return self.retire(car, RetireReason::MissedTicks);
        }
        Vec::new()
    }

    /// The car's command arrived after its tick (realtime mode): counted, nothing else.
    pub fn report_late(&mut self, car: usize) {
        if let Some(c) = self.cars.get_mut(car).filter(|c| c.running()) {
            c.late += 1;
        }
    }

    /// Takes a running car out of the race now; the events (the retirement, and the race's
    /// end if it was the last car running) are returned and digested. Nothing for a car that
    /// is not running.
    pub fn retire(&mut self, car: usize, reason: RetireReason) -> Vec<RaceEvent> {
        let mut events = Vec::new();
        if !self.is_running(car) || self.over.is_some() {
            return events;
        }
        self.retire_at(car, reason, self.time(), &mut events);
        self.check_over(&mut events);
        for e in &events {
            digest_event(&mut self.digest, e);
        }
        events
    }

    pub(super) fn retire_at(
        &mut self,
        i: usize,
        reason: RetireReason,
        at: f64,
        events: &mut Vec<RaceEvent>,
    ) {
        let c = &mut self.cars[i];
        if !c.running() {
            return;
        }
        c.status = Status::Retired { reason, at };
        c.x[VX..].fill(0.0);
        events.push(RaceEvent {
            t_s: at,
            kind: EventKind::Retired { car: c.spec.id.clone(), reason },
        });
        self.leave_track(i, at, events);
    }
}

/// Adds an event to the digest through its JSON form: every field, in a fixed order.
fn digest_event(d: &mut Digest, e: &RaceEvent) {
    if let Ok(bytes) = serde_json::to_vec(e) {
        for chunk in bytes.chunks(8) {
            let mut w = [0u8; 8];
            w[..chunk.len()].copy_from_slice(chunk);
            d.add_f64(f64::from_bits(u64::from_le_bytes(w)));
        }
    }
}
