//! The race with every agent a plain controller in this process: no network, the
//! same [`Session`] (one world, one set of rules) as the networked server drives.
//!
//! The controllers' steps of a tick may run on several threads ([`run_in_process_on`]); the
//! world's step is one, in one order, on the calling thread.
//!
//! Lockstep by construction: each tick every running car's controller is called in turn on
//! the snapshot, and the world steps once all have answered. A slow solve stalls the race
//! instead of missing its tick, so `rules.tick_timeout_ms` has nothing to time here and no
//! tick is ever missed or late: the race depends on the scenario alone, and the same scenario
//! gives the same digest on any machine.

use std::path::Path;

use rayon::prelude::*;
use serde::Serialize;

use super::drive::controller_for;
use super::results::RaceResults;
use super::session::{CarCommand, Session};
use super::RaceError;
use crate::control::view::{step_car, FieldCar};
use crate::control::Controller;
use crate::scenario::{Clock, Scenario};
use crate::sim::RaceStatus;

/// Simulated time between two progress reports (s).
pub const PROGRESS_EVERY_S: f64 = 5.0;

/// How the race stands, for a progress line.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Progress {
    /// Ticks stepped so far.
    pub tick: u64,
    /// Race time (s).
    pub t_s: f64,
    /// The car in first place, and its laps.
    pub leader: String,
    pub leader_laps: u32,
    /// Laps to finish.
    pub laps: u32,
    pub running: usize,
    pub finished: usize,
    pub retired: usize,
    /// The last report: the race is over.
    pub over: bool,
}

/// Runs `scenario` to its end with every car's controller in process, lockstep, on this
/// thread: [`run_in_process_on`] with one thread.
pub fn run_in_process(
    scenario: &Scenario,
    race_id: &str,
    out_dir: &Path,
    progress: impl FnMut(&Progress),
) -> Result<RaceResults, RaceError> {
    run_in_process_on(scenario, race_id, out_dir, 1, progress)
}

/// Runs `scenario` to its end with every car's controller in process, lockstep, writing the
/// run folder `out_dir` (see [`Session::new`]). `progress` is called every
/// [`PROGRESS_EVERY_S`] of simulated time and once at the end.
///
/// `threads` > 1: the controllers' steps of a tick run on a pool of that many threads, one
/// car a job so that an idle thread steals the next car (solve times differ by 50× between
/// cars). Every step reads only the tick's snapshot, the plans of the tick before and its
/// own controller, and writes only its own command, so the order the steps run in cannot
/// change an answer; the world then steps once, on this thread, as in the serial race. The
/// results and the digest are the same for any `threads` (tested).
pub fn run_in_process_on(
    scenario: &Scenario,
    race_id: &str,
    out_dir: &Path,
    threads: usize,
    mut progress: impl FnMut(&Progress),
) -> Result<RaceResults, RaceError> {
    if scenario.clock == Clock::Realtime {
        return Err(RaceError::RealtimeInProcess);
    }
    let pool = match threads {
        0 | 1 => None,
        n => Some(
            rayon::ThreadPoolBuilder::new()
                .num_threads(n)
                .thread_name(|i| format!("car-step-{i}"))
                .build()
                .map_err(|e| RaceError::Threads(e.to_string()))?,
        ),
    };
    let mut session = Session::new(scenario, race_id, out_dir)?;
    let mut controllers: Vec<Controller> =
        scenario.cars.iter().map(|car| controller_for(car, scenario)).collect();
    let mut commands = vec![CarCommand::default(); controllers.len()];
    let mut next_report = PROGRESS_EVERY_S;
    // Each car's plan of its last step and that step's tick, as its agent would publish it:
    // at tick k every car sees the others' plans of tick k − 1, as networked agents do.
    // Kept only when some car looks at them.
    let mut plans: Vec<Option<(u64, Vec<[f64; 2]>)>> = vec![None; controllers.len()];
    let aware = controllers
        .iter()
        .any(|c| matches!(c, Controller::Nmpc(n) if n.nmpc.tuning().max_opponents > 0));
    let mut tick = 0u64;
    while !session.is_over() {
        let snapshot = session.observations();
        let field: Vec<FieldCar> = snapshot
            .cars
            .iter()
            .zip(&plans)
            .map(|(c, plan)| FieldCar {
                id: &c.id,
                state: c.measured,
                running: c.status == RaceStatus::Running,
                plan: plan.as_ref().map(|(k, p)| (*k, p.as_slice())),
            })
            .collect();
        let at = (tick, snapshot.t_s);
        // Car i's step: a pure function of the tick's snapshot, the field and its controller.
        let step = |i: usize, controller: &mut Controller, command: &mut CarCommand| {
            *command = CarCommand::default();
            let car = &snapshot.cars[i];
            if car.status != RaceStatus::Running {
                return;
            }
            let me = (car.id.as_str(), car.measured, car.input);
            let scan = session.scan_view(i);
            let c = step_car(controller, me, at, &scenario.obstacles, &field, scan);
            command.input = Some(c.u);
            command.solve_ms = Some(c.compute_s * 1e3);
            command.status = Some(c.status().name().to_owned());
        };
        match &pool {
            None => {
                for (i, (controller, command)) in
                    controllers.iter_mut().zip(&mut commands).enumerate()
                {
                    step(i, controller, command);
                }
            }
            Some(pool) => pool.install(|| {
                controllers
                    .par_iter_mut()
                    .zip(&mut commands)
                    .enumerate()
                    .with_max_len(1)
                    .for_each(|(i, (controller, command))| step(i, controller, command));
            }),
        }
        // Published after every car's step: none of this tick's plans is seen at this tick.
        for (((car, controller), plan), command) in
            snapshot.cars.iter().zip(&controllers).zip(&mut plans).zip(&commands)
        {
            if aware && car.status == RaceStatus::Running && command.input.is_some() {
                if let Some(p) = controller.plan() {
                    *plan = Some((tick, p));
                }
            }
        }
        tick += 1;
        session.step(&commands)?;
        if session.observations().t_s >= next_report - 1e-9 {
            next_report += PROGRESS_EVERY_S;
            progress(&Progress::of(&session, scenario.laps));
        }
    }
    progress(&Progress::of(&session, scenario.laps));
    session.finish(false)
}

impl Progress {
    /// How the race of `session` stands now (the networked server reports the same).
    pub fn of(session: &Session, laps: u32) -> Progress {
        let world = session.world();
        let board = world.leaderboard();
        let cars = &session.observations().cars;
        let count = |s: RaceStatus| cars.iter().filter(|c| c.status == s).count();
        let leader = board.first();
        Progress {
            tick: world.tick_index(),
            t_s: world.time(),
            leader: leader.map_or_else(String::new, |s| s.car.clone()),
            leader_laps: leader.map_or(0, |s| s.laps),
            laps,
            running: count(RaceStatus::Running),
            finished: count(RaceStatus::Finished),
            retired: count(RaceStatus::Retired),
            over: session.is_over(),
        }
    }
}
