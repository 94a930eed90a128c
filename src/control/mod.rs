//! What drives a car: the controller variants behind one interface, an [`Observation`] in, an
//! [`Answer`] out.
//!
//! A closed set, so an enum ([`Controller`]): the paper's NMPC (reference generator of eq. (6)
//! feeding problem (7)), the pure-pursuit baseline, the follow-the-gap baseline on a lidar
//! scan, and the system-identification driver. Each is built once per car and reused every
//! tick.
//!
//! - [`view`]: what a car sees of the others at a tick, and its step on it: the one function
//!   the in-process race, the agent and the benches call.
//! - [`planner`]: the reference generator of eq. (6): `p_d` and the corridor centres `p'_k`.
//! - [`nmpc`]: problem (7), solved by PANOC inside OpEn's ALM/penalty method; its presets.
//! - [`pure_pursuit`]: the geometric baseline.
//! - [`follow_gap`]: the reactive baseline, follow the gap on the lidar scan alone.
//! - [`scan`]: a lidar scan as a controller reads it.
//! - [`opponents`]: which other cars enter a solve, and where each will be.
//! - [`excitation`]: the identification's programme of manoeuvres, and its driver.
//! - [`profile`]: the values a profile file configures these with.
//!
//! Pure: depends on `model` and `track` only.

pub mod excitation;
pub mod follow_gap;
pub mod nmpc;
pub mod opponents;
pub mod planner;
pub mod profile;
pub mod pure_pursuit;
pub mod recovery;
pub mod scan;
pub mod view;

use std::sync::Arc;
use std::time::Instant;

use serde::Serialize;

use crate::control::excitation::Excitation;
use crate::control::follow_gap::{FollowTheGap, FollowTheGapTuning};
use crate::control::nmpc::dead_time::DeadTime;
use crate::control::nmpc::tuning::NmpcTuning;
use crate::control::nmpc::{Nmpc, Opponent, SolveReport, SolveStatus};
use crate::control::planner::{Reference, ReferenceGenerator};
use crate::control::pure_pursuit::{PurePursuit, PurePursuitTuning};
use crate::control::recovery::Recovery;
use crate::model::{Input, State, VehicleParams, VX};
use crate::track::{Obstacle, Track};
use opponents::PlanView;
use profile::{ControllerConfig, Profile};
pub use scan::ScanView;

/// What a controller sees at tick k.
#[derive(Debug, Clone, Copy)]
pub struct Observation<'a> {
    /// Race time (s).
    pub t: f64,
    /// The measured state x(t_i).
    pub state: State,
    /// The input applied over the last period, u(t_{i−1}).
    pub u_prev: Input,
    /// The static obstacles the controller knows of.
    pub obstacles: &'a [Obstacle],
    /// The other cars still racing, as measured (empty when alone or not told).
    pub opponents: &'a [State],
    /// The plans those cars published, where known: `plans[i]` for `opponents[i]` (empty, or
    /// `None` at i, when not known). A usable plan replaces the CTRV prediction.
    pub plans: &'a [Option<PlanView<'a>>],
    /// The car's newest lidar scan, for a car that carries a lidar (`[sensors.lidar]`).
    pub scan: Option<ScanView<'a>>,
}

/// What a controller answers.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Answer {
    /// `[d, delta]`, inside the controller's input box.
    pub u: Input,
    /// Wall-clock time of the whole step: reference generation and solve (s).
    pub compute_s: f64,
    /// The NMPC's solve report (none for pure pursuit).
    pub solve: Option<SolveReport>,
}

impl Answer {
    /// The solver status, or `converged` for controllers without a solver.
    pub fn status(&self) -> SolveStatus {
        self.solve.map_or(SolveStatus::Converged, |s| s.status)
    }
}

/// The paper's controller: the reference generator of eq. (6) and the NMPC of problem (7).
pub struct NmpcController {
    pub nmpc: Nmpc,
    planner: ReferenceGenerator,
    reference: Reference,
    track: Arc<Track>,
    ts: f64,
    /// Scratch for the opponents of a step: chosen indices and their predicted paths.
    chosen: Vec<usize>,
    paths: Vec<Vec<[f64; 2]>>,
    /// Opponent predictions made so far: from the opponent's plan, by CTRV.
    predictions: (u64, u64),
    /// The commands in flight over the steering's dead time, with a tuning that believes in
    /// one (`dead_time_s > 0`); none: solve from the measured state.
    dead_time: Option<DeadTime>,
    /// Drives a car at rest facing away from the line, or stalled, until it is going.
    recovery: Recovery,
}

impl NmpcController {
    pub fn new(tuning: NmpcTuning, vehicle: VehicleParams, track: Arc<Track>, ts: f64) -> Self {
        let planner = ReferenceGenerator::new(tuning.lookahead, tuning.n);
        let paths = vec![Vec::with_capacity(tuning.n); tuning.max_opponents];
        let dead_time_s = tuning.dead_time_s;
        let nmpc = Nmpc::new(tuning, vehicle, ts).with_track(track.clone());
        let dead_time = (dead_time_s > 0.0).then(|| DeadTime::new(dead_time_s, nmpc.model()));
        let chosen = Vec::new();
        let delta_max = nmpc.tuning().u_max[1];
        let recovery = Recovery::new(vehicle, track.clone(), ts, delta_max);
        Self {
            nmpc,
            planner,
            reference: Reference::default(),
            track,
            ts,
            chosen,
            paths,
            predictions: (0, 0),
            dead_time,
            recovery,
        }
    }

    /// How many other cars the last step put in the horizon as moving obstacles.
    pub fn opponents_in_last_solve(&self) -> usize {
        self.chosen.len()
    }

    /// The plan of the last step, to publish: the predicted centres p_1..p_N, one per period
    /// after the step's tick (see [`PlanView`]).
    pub fn plan(&self) -> Vec<[f64; 2]> {
        self.nmpc.predicted_positions()
    }

    /// Opponent predictions made so far: (from their plans, by CTRV).
    pub fn predictions(&self) -> (u64, u64) {
        self.predictions
    }

    /// The reference of the last step (p_d and the corridor).
    pub fn reference(&self) -> &Reference {
        &self.reference
    }

    pub fn step(&mut self, obs: &Observation) -> Answer {
        let start = Instant::now();
        if let Some(u) = self.recovery.step(&obs.state) {
            return self.recovering(obs, u, start);
        }
        self.nmpc.shift();
        // Solve from where the car will be when this command reaches it: the measured state
        // predicted over the dead time through the commands still in flight.
        let x = match self.dead_time.as_mut() {
            Some(d) => d.predict(&obs.state, &obs.u_prev),
            None => obs.state,
        };
        let plan = self.nmpc.warm_positions(&x);
        self.planner.update(&self.track, [x[0], x[1]], plan, &mut self.reference);
        let (k, n, r_c, margin, vmax) = {
            let t = self.nmpc.tuning();
            (t.max_opponents, t.n, t.r_c, t.opponent_margin, t.vx_max)
        };
        let reach = vmax * n as f64 * self.ts + 1.0;
        opponents::select(&self.track, &x, obs.opponents, k, reach, &mut self.chosen);
        for (path, &i) in self.paths.iter_mut().zip(&self.chosen) {
            let x = &obs.opponents[i];
            let planned = obs.plans.get(i).copied().flatten();
            if planned.is_some_and(|p| opponents::predict_from_plan(x, &p, n, path)) {
                self.predictions.0 += 1;
            } else {
                opponents::predict_ctrv(x, self.ts, n, path);
                self.predictions.1 += 1;
            }
        }
        let gamma = 2.0 * r_c + margin;
        let mut cars = [Opponent { path: &[], gamma }; 8];
        for (slot, path) in cars.iter_mut().zip(self.paths.iter().take(self.chosen.len())) {
            slot.path = path;
        }
        let cars = &cars[..self.chosen.len().min(8)];
        let solve = match self.nmpc.solve_among(
            &x,
            &obs.u_prev,
            &self.reference,
            obs.obstacles,
            cars,
        ) {
            Ok(report) => report,
            Err(e) => {
                tracing::warn!(t = obs.t, error = %e, "NMPC solve failed; holding the shifted plan");
                SolveReport {
                    status: SolveStatus::Failed,
                    inner_iterations: 0,
                    outer_iterations: 0,
                    rollouts: 0,
                    cost: f64::NAN,
                    penalty: f64::NAN,
                    violations: Default::default(),
                    solve_time_s: start.elapsed().as_secs_f64(),
                }
            }
        };
        let t = self.nmpc.tuning();
        let u = self.nmpc.first_input();
        let u = [u[0].clamp(t.u_min[0], t.u_max[0]), u[1].clamp(t.u_min[1], t.u_max[1])];
        if let Some(d) = self.dead_time.as_mut() {
            d.sent(u);
        }
        Answer { u, compute_s: start.elapsed().as_secs_f64(), solve: Some(solve) }
    }
}

impl NmpcController {
    /// A step that [`Recovery`] drives: its command, no solve. The warm start is dropped for
    /// the command held (within the NMPC's input box), so that the first solve after recovery
    /// starts from it, and the plan to publish is that command held over the horizon. The
    /// command itself may back up: a negative duty, the plant's reverse gear, outside the
    /// box of problem (7), which only races forward.
    fn recovering(&mut self, obs: &Observation, u: Input, start: Instant) -> Answer {
        let t = self.nmpc.tuning();
        let delta = u[1].clamp(t.u_min[1], t.u_max[1]);
        let held = [u[0].clamp(t.u_min[0], t.u_max[0]), delta];
        self.nmpc.reset(held);
        self.nmpc.warm_positions(&obs.state);
        self.chosen.clear();
        if let Some(d) = self.dead_time.as_mut() {
            d.sent(held);
        }
        let u = if u[0] < 0.0 { [u[0].max(-1.0), delta] } else { held };
        Answer { u, compute_s: start.elapsed().as_secs_f64(), solve: None }
    }
}

/// A controller variant.
pub enum Controller {
    Nmpc(Box<NmpcController>),
    PurePursuit(PurePursuit),
    FollowTheGap(FollowTheGap),
    /// Not a racing controller: the system-identification experiment's driver.
    Excitation(Box<Excitation>),
}

impl Controller {
    pub fn nmpc(tuning: NmpcTuning, vehicle: VehicleParams, track: Arc<Track>, ts: f64) -> Self {
        Controller::Nmpc(Box::new(NmpcController::new(tuning, vehicle, track, ts)))
    }

    pub fn pure_pursuit(
        tuning: PurePursuitTuning,
        vehicle: VehicleParams,
        track: Arc<Track>,
    ) -> Self {
        Controller::PurePursuit(PurePursuit::new(tuning, vehicle, track))
    }

    pub fn follow_the_gap(tuning: FollowTheGapTuning, vehicle: VehicleParams) -> Self {
        Controller::FollowTheGap(FollowTheGap::new(tuning, vehicle))
    }

    /// The controller a profile asks for, believing the profile's vehicle parameters, on
    /// `track` at the control period `ts`.
    pub fn from_profile(profile: &Profile, track: Arc<Track>, ts: f64) -> Self {
        let vehicle = profile.vehicle;
        match &profile.controller {
            ControllerConfig::Nmpc(t) => Controller::nmpc(t.clone(), vehicle, track, ts),
            ControllerConfig::PurePursuit(t) => Controller::pure_pursuit(t.clone(), vehicle, track),
            ControllerConfig::FollowTheGap(t) => Controller::follow_the_gap(t.clone(), vehicle),
            ControllerConfig::Excitation(p) => {
                Controller::Excitation(Box::new(Excitation::new(p.clone(), vehicle, track)))
            }
        }
    }

    /// The plan of the last step, for controllers that have one (the NMPC's).
    pub fn plan(&self) -> Option<Vec<[f64; 2]>> {
        match self {
            Controller::Nmpc(c) => Some(c.plan()),
            _ => None,
        }
    }

    /// The NMPC's opponent predictions so far: (from their plans, by CTRV).
    pub fn predictions(&self) -> Option<(u64, u64)> {
        match self {
            Controller::Nmpc(c) => Some(c.predictions()),
            _ => None,
        }
    }

    /// The variant's name as results print it.
    pub fn variant(&self) -> &'static str {
        match self {
            Controller::Nmpc(_) => "nmpc",
            Controller::PurePursuit(_) => "pure-pursuit",
            Controller::FollowTheGap(_) => "follow-the-gap",
            Controller::Excitation(_) => "excitation",
        }
    }

    pub fn step(&mut self, obs: &Observation) -> Answer {
        match self {
            Controller::Nmpc(c) => c.step(obs),
            Controller::PurePursuit(pp) => {
                let start = Instant::now();
                let u = pp.step(&obs.state);
                Answer { u, compute_s: start.elapsed().as_secs_f64(), solve: None }
            }
            Controller::FollowTheGap(f) => {
                let start = Instant::now();
                let u = f.step(obs.scan.as_ref(), obs.state[VX]);
                Answer { u, compute_s: start.elapsed().as_secs_f64(), solve: None }
            }
            Controller::Excitation(e) => {
                let start = Instant::now();
                let u = e.step(obs.t, &obs.state);
                Answer { u, compute_s: start.elapsed().as_secs_f64(), solve: None }
            }
        }
    }
}
