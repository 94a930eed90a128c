//! One race in progress: the world, the commands held for each car, and the run folder's logs.
//!
//! The session does not know where commands come from or how long to wait for them: the
//! caller owns the clock (lockstep: wait for every running car or `rules.tick_timeout_ms`;
//! realtime: every Ts) and hands [`Session::step`] one [`CarCommand`] per car saying what
//! arrived. The session applies the rules that follow from it — held inputs, missed and late
//! ticks, retirements — identically for the networked server and the in-process runner.

use std::fs;
use std::path::{Path, PathBuf};

use serde::Serialize;

use super::log::{EventLog, Row, TelemetryLog};
use super::results::{collisions_page, leaderboard_page, CarInfo, RaceResults};
use super::run_dir::check_race_id;
use super::setup::{track_csv, RaceSetup};
use super::RaceError;
use crate::control::ScanView;
use crate::model::{Input, State};
use crate::scenario::{Clock, Scenario};
use crate::sim::collide::Place;
use crate::sim::lidar::{Lidar, Walls};
use crate::sim::odometry::Told;
use crate::sim::{CarSpec, EventKind, RaceEvent, RaceStatus, RetireReason, Sensors, World};

/// What arrived for one car before a tick.
///
/// - `input: None`: nothing new; the car's last input is held (`[0, 0]` before the first).
/// - `missed`: the tick is stepped without a command meant for it (lockstep: the timeout
///   passed; realtime: nothing arrived since the last tick). Counted; more than
///   `rules.max_missed_ticks` in a row retire the car.
/// - `late` (realtime): `input` was computed for an earlier tick and is applied now. Counted.
/// - `solve_ms`, `status`: the agent's report for this command (its solver status as text,
///   e.g. `converged`), for the results and the telemetry.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct CarCommand {
    pub input: Option<[f64; 2]>,
    pub solve_ms: Option<f64>,
    pub status: Option<String>,
    pub missed: bool,
    pub late: bool,
}

/// One car as the agents see it at the current tick.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct CarView {
    pub id: String,
    /// The car's true (plant) state `[px, py, phi, vx, vy, omega]`; frozen once it stops.
    pub state: State,
    /// What the sensors report: `state` with the scenario's measurement noise and bias
    /// ([`Sensors::measure`]), at its rate, dead-reckoned for odometry ([`Told`]); what the
    /// agents are told. `state` itself without any of these.
    pub measured: State,
    /// The input held for it: what was applied over the last tick, `u(t_{k−1})`.
    pub input: Input,
    pub status: RaceStatus,
    /// Why it retired, for a retired car.
    pub reason: Option<RetireReason>,
    /// Laps completed.
    pub laps: u32,
    /// Its lidar's newest scan, for a car that carries one (published on `car/<car>/scan`).
    #[serde(skip)]
    pub scan: Option<CarScan>,
}

/// A lidar scan as the race took it.
#[derive(Debug, Clone, PartialEq)]
pub struct CarScan {
    /// The tick it was taken at: the snapshot's, or an earlier one for a lidar that scans
    /// every k ticks.
    pub tick: u64,
    /// Range per beam (m), beam 0 the rightmost.
    pub ranges: Vec<f32>,
}

impl CarScan {
    /// The scan as a controller reads it, for a lidar of `lidar`.
    pub fn view<'a>(&'a self, lidar: &crate::sim::lidar::LidarSpec) -> ScanView<'a> {
        ScanView {
            tick: self.tick,
            angle_min_rad: lidar.angle_min(),
            angle_step_rad: lidar.angle_step(),
            range_m: lidar.range_m,
            mount_m: lidar.mount_m,
            ranges: &self.ranges,
        }
    }
}

/// Each car's told state at the start, from its snapshot's true state.
fn cars_told(cars: &[CarView], scenario: &Scenario) -> Vec<Told> {
    let start =
        |(i, c): (usize, &CarView)| Told::start(&scenario.sensors, scenario.seed, i, &c.state);
    cars.iter().enumerate().map(start).collect()
}

/// The lidars of a race: each car's, and the track's walls they scan (built once).
struct Lidars {
    walls: Walls,
    cars: Vec<Option<Lidar>>,
    /// Scratch for the other cars' poses.
    others: Vec<Place>,
}

/// The race at the current tick, before its commands: what the server publishes on `tick`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Snapshot {
    /// The tick about to be stepped (0 at the start).
    pub tick: u64,
    /// Race time (s): `tick × Ts`.
    pub t_s: f64,
    /// In starting order.
    pub cars: Vec<CarView>,
}

/// A race and its run folder. See the [module](super) for the loop.
pub struct Session {
    world: World,
    race_id: String,
    scenario: String,
    clock: Clock,
    seed: u64,
    sensors: Sensors,
    /// None when no car carries a lidar.
    lidars: Option<Lidars>,
    /// What each car's agent was told last (a rate, odometry: [`Told`]).
    told: Vec<Told>,
    cars: Vec<CarInfo>,
    dir: PathBuf,
    snapshot: Snapshot,
    events: EventLog,
    telemetry: TelemetryLog,
    /// Scratch, reused every tick: who was running when the tick began, the inputs applied.
    running: Vec<bool>,
    inputs: Vec<Input>,
}

impl Session {
    /// Builds the scenario's world and creates the run folder `out_dir` (which must not exist
    /// or be empty): `scenario.toml`, `track.csv` and `race.json` written (see
    /// [`super::setup`]), `events.jsonl` and `telemetry.csv` opened.
    pub fn new(scenario: &Scenario, race_id: &str, out_dir: &Path) -> Result<Session, RaceError> {
        check_race_id(race_id)?;
        let plant = scenario.plant.plant();
        let specs = scenario
            .cars
            .iter()
            .map(|c| CarSpec { id: c.id.clone(), profile: c.profile.name.clone() })
            .collect();
        let world = World::new(
            scenario.track.clone(),
            scenario.obstacles.clone(),
            plant,
            scenario.race_rules(),
            specs,
        )?;

        let in_use = fs::read_dir(out_dir).map(|mut d| d.next().is_some()).unwrap_or(false);
        if in_use {
            return Err(RaceError::RunDirInUse { path: out_dir.to_owned() });
        }
        fs::create_dir_all(out_dir).map_err(RaceError::io(out_dir, "create the run folder"))?;
        let setup = RaceSetup::of(scenario, race_id);
        let setup = serde_json::to_string_pretty(&setup).unwrap_or_else(|_| "{}".into()) + "\n";
        // What a report needs besides the logs: written before the first tick, so that a race
        // killed at any point still has them.
        for (name, text) in [
            ("scenario.toml", scenario.redacted_source()),
            ("track.csv", track_csv(scenario)),
            ("race.json", setup),
        ] {
            let path = out_dir.join(name);
            fs::write(&path, text).map_err(RaceError::io(path, "write"))?;
        }
        let events = EventLog::create(out_dir.join("events.jsonl"))?;
        let telemetry = TelemetryLog::create(out_dir.join("telemetry.csv"))?;

        let cars: Vec<CarView> = (0..world.num_cars())
            .map(|i| {
                let state = world.observation(i).unwrap_or_default();
                let measured = Told::start(&scenario.sensors, scenario.seed, i, &state).state;
                CarView {
                    id: scenario.cars[i].id.clone(),
                    state,
                    measured,
                    input: [0.0, 0.0],
                    status: RaceStatus::Running,
                    reason: None,
                    laps: 0,
                    scan: None,
                }
            })
            .collect();
        let told = cars_told(&cars, scenario);
        let lidars = scenario.cars.iter().any(|c| c.lidar.is_some()).then(|| Lidars {
            walls: Walls::new(&scenario.track),
            cars: scenario.cars.iter().map(|c| c.lidar.map(Lidar::new)).collect(),
            others: Vec::new(),
        });
        let mut session = Session {
            snapshot: Snapshot { tick: world.tick_index(), t_s: world.time(), cars },
            world,
            race_id: race_id.to_owned(),
            scenario: scenario.name.clone(),
            clock: scenario.clock,
            seed: scenario.seed,
            sensors: scenario.sensors,
            cars: CarInfo::of(scenario),
            dir: out_dir.to_owned(),
            events,
            telemetry,
            running: Vec::new(),
            inputs: Vec::new(),
            lidars,
            told,
        };
        session.scan();
        Ok(session)
    }

    /// The lidar car `i` carries, if any.
    pub fn lidar(&self, i: usize) -> Option<&crate::sim::lidar::LidarSpec> {
        self.lidars.as_ref()?.cars.get(i)?.as_ref().map(|l| &l.spec)
    }

    /// Car `i`'s newest scan as its controller reads it, for a car with a lidar.
    pub fn scan_view(&self, i: usize) -> Option<ScanView<'_>> {
        let scan = self.snapshot.cars.get(i)?.scan.as_ref()?;
        Some(scan.view(self.lidar(i)?))
    }

    /// Every running car with a lidar that scans at this tick: its scan into the snapshot.
    fn scan(&mut self) {
        let Some(lidars) = self.lidars.as_mut() else { return };
        let tick = self.world.tick_index();
        for (i, car) in self.snapshot.cars.iter_mut().enumerate() {
            let Some(lidar) = &lidars.cars[i] else { continue };
            if !self.world.is_running(i) || !lidar.spec.scans_at(tick) {
                continue;
            }
            let scan = car.scan.get_or_insert_with(|| CarScan { tick, ranges: Vec::new() });
            scan.tick = tick;
            let walls = (lidar, &lidars.walls);
            self.world.scan(i, walls, self.seed, &mut lidars.others, &mut scan.ranges);
        }
    }

    /// The race as it stands before the next step. Updated in place by every step: borrowing
    /// it costs nothing per tick.
    pub fn observations(&self) -> &Snapshot {
        &self.snapshot
    }

    /// The world, for what the session does not wrap (live standings, the track, the rules).
    pub fn world(&self) -> &World {
        &self.world
    }

    pub fn race_id(&self) -> &str {
        &self.race_id
    }

    pub fn run_dir(&self) -> &Path {
        &self.dir
    }

    pub fn is_over(&self) -> bool {
        self.world.is_over()
    }

    /// One tick: `commands[i]` is what arrived for car `i` (see [`CarCommand`]). Reports the
    /// misses, lates and solve times to the world, steps it holding each car's last input,
    /// appends the tick's telemetry rows and logs its events, which it also returns (for the
    /// `events` publication). After the race is over, does nothing.
    pub fn step(&mut self, commands: &[CarCommand]) -> Result<Vec<RaceEvent>, RaceError> {
        let n = self.snapshot.cars.len();
        if commands.len() != n {
            return Err(RaceError::CommandCount { got: commands.len(), cars: n });
        }
        if self.world.is_over() {
            return Ok(Vec::new());
        }
        let mut events = Vec::new();
        self.running.clear();
        self.running.extend((0..n).map(|i| self.world.is_running(i)));
        for (i, cmd) in commands.iter().enumerate() {
            if !self.running[i] {
                continue;
            }
            if let Some(u) = cmd.input {
                self.snapshot.cars[i].input = u;
            }
            if let Some(ms) = cmd.solve_ms {
                self.world.report_solve(i, ms);
            }
            if cmd.late {
                self.world.report_late(i);
            }
            if cmd.missed {
                events.extend(self.world.report_missed(i));
            }
        }
        self.apply(&events);
        let (tick, t) = (self.snapshot.tick, self.snapshot.t_s);
        for ((car, cmd), &running) in self.snapshot.cars.iter().zip(commands).zip(&self.running) {
            // The flags as reported to the world: for the cars running when the tick began
            // (a miss that retired the car shows, next to its new status).
            self.telemetry.row(&Row {
                tick,
                t,
                car: &car.id,
                x: &car.state,
                u: &car.input,
                solve_ms: cmd.solve_ms.filter(|_| running),
                status: cmd.status.as_deref().filter(|_| running),
                missed: cmd.missed && running,
                late: cmd.late && running,
                car_status: car.status,
            });
        }
        self.telemetry.end_tick()?;

        self.inputs.clear();
        self.inputs.extend(self.snapshot.cars.iter().map(|c| c.input));
        let stepped = self.world.step(&self.inputs);
        self.apply(&stepped);
        events.extend(stepped);
        self.snapshot.tick = self.world.tick_index();
        self.snapshot.t_s = self.world.time();
        let tick = self.snapshot.tick;
        for (i, car) in self.snapshot.cars.iter_mut().enumerate() {
            car.state = self.world.observation(i).unwrap_or(car.state);
            let ts = self.world.rules().ts;
            car.measured = self.told[i].next(&self.sensors, (self.seed, tick, i), &car.state, ts);
        }
        self.scan();
        for e in &events {
            self.events.write(e)?;
        }
        Ok(events)
    }

    /// Takes a car out of the race now (its agent was lost, an operator withdrew it, ...); the
    /// events are logged and returned. Nothing happens to a car that is not running.
    pub fn retire(&mut self, car: &str, reason: RetireReason) -> Result<Vec<RaceEvent>, RaceError> {
        let i = self.world.car_index(car).ok_or_else(|| RaceError::UnknownCar(car.to_owned()))?;
        let events = self.world.retire(i, reason);
        self.apply(&events);
        for e in &events {
            self.events.write(e)?;
        }
        Ok(events)
    }

    /// Ends the race: the last telemetry written, `results.json`, `leaderboard.md` and
    /// `collisions.md` written, the results returned. `aborted` says the race was stopped
    /// early (a shutdown, a lost server); a race finished before it is over counts as aborted
    /// either way.
    pub fn finish(mut self, aborted: bool) -> Result<RaceResults, RaceError> {
        self.telemetry.flush()?;
        let results = RaceResults {
            race_id: self.race_id,
            scenario: self.scenario,
            clock: self.clock,
            seed: self.seed,
            aborted: aborted || !self.world.is_over(),
            cars: self.cars,
            results: self.world.results(),
        };
        let json = serde_json::to_string_pretty(&results).unwrap_or_else(|_| "{}".into()) + "\n";
        for (name, text) in [
            ("results.json", json),
            ("leaderboard.md", leaderboard_page(&results)),
            ("collisions.md", collisions_page(&results)),
        ] {
            let path = self.dir.join(name);
            fs::write(&path, text).map_err(RaceError::io(path, "write"))?;
        }
        Ok(results)
    }

    /// Keeps the snapshot's statuses and laps in step with the world, from its events: every
    /// change of either is an event, so nothing is recomputed per tick.
    fn apply(&mut self, events: &[RaceEvent]) {
        for e in events {
            let car = match &e.kind {
                EventKind::LapCompleted { car, .. }
                | EventKind::Finished { car, .. }
                | EventKind::Retired { car, .. } => car,
                _ => continue,
            };
            let Some(c) = self.snapshot.cars.iter_mut().find(|c| &c.id == car) else { continue };
            match &e.kind {
                EventKind::LapCompleted { lap, .. } => c.laps = *lap,
                EventKind::Finished { .. } => c.status = RaceStatus::Finished,
                EventKind::Retired { reason, .. } => {
                    (c.status, c.reason) = (RaceStatus::Retired, Some(*reason));
                }
                _ => {}
            }
        }
    }
}
