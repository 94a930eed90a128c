//! The NMPC of the paper, problem (7), solved by PANOC inside OpEn's augmented-Lagrangian and
//! penalty method (`optimization_engine`, the solver the authors used through opengen).
//!
//! [`Nmpc`] owns everything a solve needs, built once: the [`ocp::Ocp`] (rollout cache,
//! Jacobians), the ALM/PANOC cache, the warm start and the multipliers. A solve allocates
//! nothing. Non-convergence is a [`SolveStatus`], not an error; `Err` is for a non-finite
//! computation, after which the caller holds the shifted plan.
//!
//! [`dead_time`] predicts the measured state over the steering's dead time, for a tuning
//! that believes in one (`dead_time_s`).
//!
//! With `cost = "progress"` the cost is the MPCC of [`progress`] and the solver also owns the
//! N virtual speeds v_θ (after the 2N inputs in the decision vector); that cost reads the
//! centre line, so such an NMPC needs [`Nmpc::with_track`].

pub mod dead_time;
pub mod ocp;
pub mod progress;
pub mod progress_line;
pub mod tuning;

use std::cell::RefCell;
use std::sync::Arc;
use std::time::{Duration, Instant};

use optimization_engine::alm::{AlmCache, AlmOptimizer, AlmProblem};
use optimization_engine::constraints::{BallInf, Constraint, Rectangle};
use optimization_engine::core::ExitStatus;
use optimization_engine::panoc::PANOCCache;
use optimization_engine::{FunctionCallResult, SolverError};
use serde::Serialize;

use crate::control::planner::Reference;
use crate::model::{Forces, Input, Prediction, State, VehicleParams, NU, PX, PY, VX};
use crate::track::{Obstacle, Track};
use ocp::{CorridorSet, Ocp, Violations, Weights};
use progress::Progress;
use progress_line::RacingLine;
use tuning::ProgressLine;

/// Another car over the horizon, as a moving obstacle: its predicted centre for each stage
/// (`path[j]` for `p_{j+1}`; the last one is held if the path is short) and Γ.
#[derive(Debug, Clone, Copy)]
pub struct Opponent<'a> {
    pub path: &'a [[f64; 2]],
    pub gamma: f64,
}
use tuning::NmpcTuning;

/// Centre-line samples per sample of the minimum-curvature line (0.5 m at 0.1 m spacing).
const LINE_EVERY: usize = 5;

/// Bound on each ALM multiplier (OpEn projects them on a compact set Y).
const MAX_MULTIPLIER: f64 = 1e6;

/// OpEn sees each steering input as `z = δ + PROBE_OFFSET` (the drive inputs and the virtual
/// speeds as they are). A translation changes nothing in PANOC (its steps, fixed-point
/// residual, L-BFGS pairs and tolerances are all differences) except where OpEn probes for its
/// first Lipschitz estimate at every (outer) start: `u + h` with `h_i = max(1e-12, 1e-6 u_i)`.
/// On the raw inputs that probe runs along the drive inputs (δ is often negative: 1e-12), while
/// the cost curves most along the steering (the terminal cost's sensitivity to δ); the
/// estimate came out about 2^6 too small and PANOC's backtracking doubled it six times, a
/// rollout each. Offset, the probe runs mostly along the steering; 3 takes the fewest
/// rollouts a step of the offsets tried (the README's "Solve times" has the figures).
const PROBE_OFFSET: f64 = 3.0;

/// How a solve ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum SolveStatus {
    /// Inner and outer tolerances met.
    Converged,
    /// An iteration limit was reached first (the best iterate is used).
    MaxIterations,
    /// The wall-clock budget ran out first (the best iterate is used).
    OutOfTime,
    /// The solver failed (non-finite values): the shifted previous plan is used.
    Failed,
}

impl SolveStatus {
    pub fn name(self) -> &'static str {
        match self {
            SolveStatus::Converged => "converged",
            SolveStatus::MaxIterations => "max_iterations",
            SolveStatus::OutOfTime => "out_of_time",
            SolveStatus::Failed => "failed",
        }
    }
}

/// What one solve did.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct SolveReport {
    pub status: SolveStatus,
    pub inner_iterations: usize,
    pub outer_iterations: usize,
    /// Forward rollouts of the prediction model in this solve (PANOC's costs and gradients at
    /// new points): the unit of a solve's work, which the iterations alone do not count.
    pub rollouts: u64,
    /// f(u*) of (7a) plus the slip term (no penalty terms).
    pub cost: f64,
    /// The final ALM/penalty parameter c.
    pub penalty: f64,
    /// Worst violation per constraint family of the returned plan.
    pub violations: Violations,
    /// Wall-clock time of the solve (s); reported, never used to decide anything.
    pub solve_time_s: f64,
}

/// The NMPC: problem (7) at each step, warm-started from the previous solution.
pub struct Nmpc {
    tuning: NmpcTuning,
    ocp: RefCell<Ocp>,
    alm_cache: AlmCache,
    /// The box of z (see [`PROBE_OFFSET`]): (7f) for the inputs, [0, v_θ,max] for v_θ.
    z_lo: Vec<f64>,
    z_hi: Vec<f64>,
    /// z − u per entry: [`PROBE_OFFSET`] on the steering entries, 0 elsewhere.
    z_offset: Vec<f64>,
    /// u = z − offset, for OpEn's calls into the problem.
    u_of_z: RefCell<Vec<f64>>,
    /// The current solution (after a solve) or warm start (after [`Nmpc::shift`]).
    u: Vec<f64>,
    /// The warm start of the running solve, restored if it fails.
    u_warm: Vec<f64>,
    /// Multipliers of the last solve, shifted for the next.
    y: Vec<f64>,
    y_zero: Vec<f64>,
    solved_once: bool,
    positions: Vec<[f64; 2]>,
    /// Scratch for the warm start's rollout: states x_0..x_N and forces.
    warm_xs: Vec<State>,
    warm_forces: Vec<Forces>,
    /// The line the progress cost follows (none with the paper's cost).
    line: Option<RacingLine>,
    /// v_θ,0 of the last solve: the progress cost's previous virtual speed.
    v_prev: f64,
}

impl Nmpc {
    /// Builds the solver and its caches; `ts` is the control period (the prediction step).
    pub fn new(tuning: NmpcTuning, vehicle: VehicleParams, ts: f64) -> Self {
        let n = tuning.n;
        let mut model = Prediction::new(vehicle, ts);
        model.vx_floor = tuning.vx_floor;
        let set = CorridorSet {
            radius: vec![1.0; n],
            vx_min: tuning.vx_min,
            vx_max: tuning.vx_max,
            du_max: tuning.du_max,
        };
        let weights = Weights { q1: tuning.q1, q2: tuning.q2, slip: tuning.slip_weight };
        let mut ocp = Ocp::new(model, n, weights, set, tuning.max_obstacles + tuning.max_opponents);
        ocp.progress = tuning.progress.map(|w| Progress::new(w, n, ts));
        let nz = ocp.n_vars();
        // The model's own clamp sits one box-width outside the box, so that the cost stays
        // smooth across the box (PANOC's Lipschitz estimate probes just outside it).
        for i in 0..NU {
            let width = tuning.u_max[i] - tuning.u_min[i];
            ocp.u_min[i] = tuning.u_min[i] - width;
            ocp.u_max[i] = tuning.u_max[i] + width;
        }
        let (n1, n2) = (ocp.n1(), ocp.n2());
        let panoc = PANOCCache::new(nz, tuning.tolerance, tuning.lbfgs_memory);
        let alm_cache = AlmCache::new(panoc, n1, n2);
        // The inputs' box (7f), then v_θ in [0, v_θ,max].
        let v_max = tuning.progress.map_or(0.0, |w| w.v_theta_max);
        let z_offset: Vec<f64> =
            (0..nz).map(|i| if i < NU * n && i % NU == 1 { PROBE_OFFSET } else { 0.0 }).collect();
        let u_lo = (0..nz).map(|i| if i < NU * n { tuning.u_min[i % NU] } else { 0.0 });
        let u_hi = (0..nz).map(|i| if i < NU * n { tuning.u_max[i % NU] } else { v_max });
        let z_lo = u_lo.zip(&z_offset).map(|(u, o)| u + o).collect();
        let z_hi = u_hi.zip(&z_offset).map(|(u, o)| u + o).collect();
        Self {
            ocp: RefCell::new(ocp),
            alm_cache,
            z_lo,
            z_hi,
            z_offset,
            u_of_z: RefCell::new(vec![0.0; nz]),
            u: vec![0.0; nz],
            u_warm: vec![0.0; nz],
            y: vec![0.0; n1],
            y_zero: vec![0.0; n1],
            solved_once: false,
            positions: vec![[0.0; 2]; n],
            warm_xs: vec![[0.0; crate::model::NX]; n + 1],
            warm_forces: vec![Forces::default(); n],
            line: None,
            v_prev: 0.0,
            tuning,
        }
    }

    /// The track, from which the progress cost builds its line (needed with `cost =
    /// "progress"`, ignored otherwise): the centre line or the minimum-curvature line,
    /// computed here once.
    pub fn with_track(mut self, track: Arc<Track>) -> Self {
        if let Some(w) = self.tuning.progress {
            self.line = Some(match w.line {
                ProgressLine::Centre => RacingLine::centre(&track),
                ProgressLine::MinCurvature => {
                    RacingLine::min_curvature(&track, w.line_margin, LINE_EVERY)
                }
            });
        }
        self
    }

    pub fn tuning(&self) -> &NmpcTuning {
        &self.tuning
    }

    /// The prediction model the solves roll out (the vehicle it believes, Ts, its vx floor).
    pub fn model(&self) -> Prediction {
        self.ocp.borrow().model.clone()
    }

    pub fn horizon(&self) -> usize {
        self.tuning.n
    }

    /// Forgets the warm start (a new race); the virtual speeds v_θ start at 0.
    pub fn reset(&mut self, u_prev: Input) {
        for k in 0..self.tuning.n {
            self.u[NU * k] = u_prev[0];
            self.u[NU * k + 1] = u_prev[1];
        }
        self.u[NU * self.tuning.n..].fill(0.0);
        self.v_prev = 0.0;
        self.y.fill(0.0);
        self.solved_once = false;
    }

    /// Shifts the solution by one step (`u_k ← u_{k+1}`, last repeated) to warm-start the next
    /// solve, and the multipliers by one stage. Never cold-start: it is 5–7× slower.
    pub fn shift(&mut self) {
        if !self.solved_once {
            return;
        }
        let n = self.tuning.n;
        let (u, v) = self.u.split_at_mut(NU * n);
        u.copy_within(NU.., 0);
        let last = NU * (n - 1);
        u.copy_within(last - NU..last, last);
        // The last v_θ stays where it was: repeated, like the last input.
        if !v.is_empty() {
            v.copy_within(1.., 0);
        }
        let s = self.y.len() / n;
        self.y.copy_within(s.., 0);
        let lasty = s * (n - 1);
        self.y.copy_within(lasty - s..lasty, lasty);
    }

    /// Positions p_1..p_N of the warm start rolled out from `x0`: the previous plan whose
    /// projections give the corridor centres p'_k of eq. (6).
    pub fn warm_positions(&mut self, x0: &State) -> &[[f64; 2]] {
        let ocp = self.ocp.get_mut();
        let u = &self.u[..NU * self.tuning.n];
        ocp.model.rollout(x0, u, &ocp.u_min, &ocp.u_max, &mut self.warm_xs, &mut self.warm_forces);
        for (p, x) in self.positions.iter_mut().zip(&self.warm_xs[1..]) {
            *p = [x[PX], x[PY]];
        }
        &self.positions
    }

    /// The first input of the current solution (or warm start).
    pub fn first_input(&self) -> Input {
        [self.u[0], self.u[1]]
    }

    /// The inputs u_0..u_{N−1}, flattened.
    pub fn inputs(&self) -> &[f64] {
        &self.u[..NU * self.tuning.n]
    }

    /// The virtual speeds v_θ0..v_θ,N−1 of the progress cost (empty with the paper's).
    pub fn virtual_speeds(&self) -> &[f64] {
        &self.u[NU * self.tuning.n..]
    }

    /// A copy of problem (7) as the last solve loaded it (its data, its rollout cache and
    /// its evaluation counters since this solver was built), for benchmarks and inspection.
    pub fn problem(&self) -> Ocp {
        self.ocp.borrow().clone()
    }

    /// The predicted states x_0..x_N of the last solve.
    pub fn predicted_states(&self) -> Vec<State> {
        self.ocp.borrow().states().to_vec()
    }

    /// The predicted positions p_1..p_N of the last solve (the plan an agent publishes).
    pub fn predicted_positions(&self) -> Vec<[f64; 2]> {
        self.ocp.borrow().states().iter().skip(1).map(|x| [x[PX], x[PY]]).collect()
    }

    /// Loads the data of problem (7) for this step: x(t_i), u(t_{i−1}), the reference, and the
    /// obstacles nearest the warm-start path (up to `max_obstacles`).
    fn load(
        &mut self,
        x0: &State,
        u_prev: &Input,
        reference: &Reference,
        obstacles: &[Obstacle],
        opponents: &[Opponent],
    ) {
        let t = &self.tuning;
        let ocp = self.ocp.get_mut();
        ocp.x0 = *x0;
        ocp.u_prev = *u_prev;
        ocp.p_d = reference.p_d;
        for j in 0..t.n {
            let (c, r) = match (reference.centres.get(j), reference.radii.get(j)) {
                (Some(c), Some(r)) => (*c, *r),
                _ => (reference.p_prime, reference.radii.first().copied().unwrap_or(1.0)),
            };
            ocp.centres[j] = c;
            ocp.set.radius[j] = (r - t.r_c).max(0.05);
        }
        // Obstacle slots: the nearest to the warm-start path, by clearance. Selection sort of
        // the few slots keeps this allocation-free.
        ocp.gamma2.iter_mut().for_each(|g| *g = 0.0);
        ocp.active_obstacles = 0;
        let clearance = |o: &Obstacle| {
            self.positions
                .iter()
                .map(|p| ((p[0] - o.x).powi(2) + (p[1] - o.y).powi(2)).sqrt() - o.radius)
                .fold(f64::INFINITY, f64::min)
        };
        let slots = ocp.slots().min(t.max_obstacles);
        let mut last = f64::NEG_INFINITY;
        for slot in 0..slots {
            let mut best: Option<(f64, &Obstacle)> = None;
            for o in obstacles {
                let c = clearance(o);
                if c > last && best.is_none_or(|(bc, _)| c < bc) {
                    best = Some((c, o));
                }
            }
            let Some((c, o)) = best else { break };
            last = c;
            let gamma = o.radius + t.gamma_margin;
            ocp.set_obstacle(slot, [o.x, o.y], gamma * gamma);
            ocp.active_obstacles = slot + 1;
        }
        // The other cars after the obstacles, contiguous, as the caller chose them.
        for opp in opponents.iter().filter(|o| !o.path.is_empty()).take(t.max_opponents) {
            let slot = ocp.active_obstacles;
            let last = opp.path.len() - 1;
            ocp.set_moving(slot, |j| opp.path[j.min(last)], opp.gamma * opp.gamma);
            ocp.active_obstacles = slot + 1;
        }
        if let Some(p) = ocp.progress.as_mut() {
            // The line from two samples behind the car's nearest centre-line sample i*.
            let line = self.line.as_ref().expect("the progress cost needs Nmpc::with_track");
            let j0 = line.index_for(reference.i_star) + line.len() - 2;
            p.load([x0[PX], x0[PY]], self.v_prev, |j| line.sample(j0 + j), &self.u[NU * t.n..]);
        }
        ocp.invalidate();
    }

    /// Solves problem (7) from `x0` with the previous input `u_prev`, the reference of eq. (6)
    /// and the obstacles. Call [`Nmpc::shift`] and [`Nmpc::warm_positions`] first (the
    /// controller in `control` does); then the plan is in [`Nmpc::first_input`].
    pub fn solve(
        &mut self,
        x0: &State,
        u_prev: &Input,
        reference: &Reference,
        obstacles: &[Obstacle],
    ) -> Result<SolveReport, SolverError> {
        self.solve_among(x0, u_prev, reference, obstacles, &[])
    }

    /// [`Nmpc::solve`] with other cars as moving obstacles (at most `max_opponents` of them,
    /// in the order given).
    pub fn solve_among(
        &mut self,
        x0: &State,
        u_prev: &Input,
        reference: &Reference,
        obstacles: &[Obstacle],
        opponents: &[Opponent],
    ) -> Result<SolveReport, SolverError> {
        let start = Instant::now();
        let rollouts_before = self.ocp.get_mut().rollouts;
        if !self.solved_once {
            self.reset(*u_prev);
            // The virtual speeds start at the car's speed.
            let n = self.tuning.n;
            self.u[NU * n..].fill(x0[VX].max(0.0));
            self.v_prev = x0[VX].max(0.0);
            self.warm_positions(x0);
        }
        self.load(x0, u_prev, reference, obstacles, opponents);
        self.u_warm.copy_from_slice(&self.u);
        let result = self.run_optimizer();
        let elapsed = start.elapsed().as_secs_f64();
        match result {
            Ok((status, inner, outer, penalty)) => {
                self.solved_once = true;
                self.v_prev = self.u.get(NU * self.tuning.n).copied().unwrap_or(0.0);
                let ocp = self.ocp.get_mut();
                let violations = ocp.violations(&self.u)?;
                let cost = ocp.psi(&self.u, &[])?;
                Ok(SolveReport {
                    status,
                    inner_iterations: inner,
                    outer_iterations: outer,
                    rollouts: ocp.rollouts - rollouts_before,
                    cost,
                    penalty,
                    violations,
                    solve_time_s: elapsed,
                })
            }
            Err(e) => {
                self.u.copy_from_slice(&self.u_warm);
                Err(e)
            }
        }
    }

    fn run_optimizer(&mut self) -> Result<(SolveStatus, usize, usize, f64), SolverError> {
        let t = &self.tuning;
        let ocp = &self.ocp;
        let (n1, n2) = {
            let o = ocp.borrow();
            (o.n1(), o.n2())
        };
        let u_of = |z: &[f64]| {
            let mut u = self.u_of_z.borrow_mut();
            for ((u, z), o) in u.iter_mut().zip(z).zip(&self.z_offset) {
                *u = z - o;
            }
            u
        };
        let set_c = SetOf(ocp);
        let bounds = Rectangle::new(Some(&self.z_lo), Some(&self.z_hi));
        let set_y = BallInf::new(None, MAX_MULTIPLIER);
        let problem = AlmProblem::new(
            bounds,
            Some(set_c),
            Some(set_y),
            // A translation: the gradient in z is the gradient in u.
            |z: &[f64], xi: &[f64], cost: &mut f64| {
                *cost = ocp.borrow_mut().psi(&u_of(z), xi)?;
                Ok(())
            },
            |z: &[f64], xi: &[f64], g: &mut [f64]| ocp.borrow_mut().grad(&u_of(z), xi, g),
            Some(|z: &[f64], out: &mut [f64]| ocp.borrow_mut().f1(&u_of(z), out)),
            Some(|z: &[f64], out: &mut [f64]| ocp.borrow_mut().f2(&u_of(z), out)),
            n1,
            n2,
        );
        let y0 = if t.warm_start_multipliers { &self.y } else { &self.y_zero };
        let mut optimizer = AlmOptimizer::new(&mut self.alm_cache, problem)
            .with_max_outer_iterations(t.max_outer_iterations)
            .with_max_inner_iterations(t.max_inner_iterations)
            .with_epsilon_tolerance(t.tolerance)
            .with_initial_inner_tolerance(t.initial_tolerance.max(t.tolerance))
            .with_delta_tolerance(t.constraint_tolerance)
            .with_initial_penalty(t.initial_penalty)
            .with_penalty_update_factor(t.penalty_update_factor)
            .with_initial_lagrange_multipliers(y0);
        if let Some(b) = t.time_budget_s {
            optimizer = optimizer.with_max_duration(Duration::from_secs_f64(b));
        }
        self.u.iter_mut().zip(&self.z_offset).for_each(|(u, o)| *u += o);
        let status = optimizer.solve(&mut self.u);
        self.u.iter_mut().zip(&self.z_offset).for_each(|(z, o)| *z -= o);
        let status = status?;
        // Multipliers of a converged solve estimate the KKT multipliers and carry over; those
        // of an unconverged one may have been pushed by a huge penalty and would poison the
        // next solve.
        match status.lagrange_multipliers() {
            Some(y) if status.exit_status() == ExitStatus::Converged => self.y.copy_from_slice(y),
            _ => self.y.fill(0.0),
        }
        let s = match status.exit_status() {
            ExitStatus::Converged => SolveStatus::Converged,
            ExitStatus::NotConvergedIterations => SolveStatus::MaxIterations,
            ExitStatus::NotConvergedOutOfTime => SolveStatus::OutOfTime,
        };
        Ok((s, status.num_inner_iterations(), status.num_outer_iterations(), status.penalty()))
    }
}

/// The ALM set C as OpEn sees it: the [`CorridorSet`] inside the shared problem, borrowed
/// only for the projection (OpEn calls F1 and the projection one after the other).
struct SetOf<'a>(&'a RefCell<Ocp>);

impl Constraint for SetOf<'_> {
    fn project(&self, x: &mut [f64]) -> FunctionCallResult {
        self.0.borrow().set.project(x)
    }

    fn is_convex(&self) -> bool {
        true
    }
}

#[cfg(test)]
mod tests;
