//! Where an NMPC step's time goes: the problem's own evaluations against the rest.
//!
//! For each NMPC car of the paper's six scenarios (both presets), the closed loop is first
//! driven, then replayed `REPLAYS` times from its recorded observations (every replay starts
//! each step from the warm start the real loop had). Reported per preset, over the six:
//!
//! - `step`: the mean over the steps of each step's fastest replay (ms), as `pitwall bench`;
//! - `rollouts`, `gradients`: evaluations per step (deterministic; counted by the problem);
//! - the cost of one evaluation of each kind (µs), timed on copies of the problems the loop
//!   solved (every `SNAPSHOT_EVERY`-th step), at the step's solution and at a point next to
//!   it so that each call rolls out anew; fastest of `BATCHES` batches:
//!   `rollout` (the prediction model over N stages), `cost` (ψ: rollout, f(u), the ALM and
//!   penalty terms), `gradient` (∇ψ at the point just rolled out: Jacobians, adjoint pass)
//!   and, of it, `jacobians` (the model's discrete Jacobians of the N stages alone);
//! - `problem`: rollouts × cost + gradients × gradient, the problem's share of a step (µs);
//! - `rest`: step − problem: OpEn's PANOC, L-BFGS and ALM, the reference generator, the
//!   solve's bookkeeping.
//!
//! Run: `cargo bench --bench nmpc_parts`. A plain `main` (`harness = false`).

use std::path::Path;
use std::time::Instant;

use pitwall::control::nmpc::ocp::Ocp;
use pitwall::control::nmpc::Nmpc;
use pitwall::control::{Controller, Observation};
use pitwall::model::{Forces, SlipPartials, NU, NX};
use pitwall::race::drive::{controller_for, run_scenario};
use pitwall::scenario::embedded;
use pitwall::scenario::{parse_scenario, CarEntry, Scenario};

const REPLAYS: usize = 5;
const SNAPSHOT_EVERY: usize = 20;
const BATCHES: usize = 15;
/// Evaluations of each snapshot per batch (alternating between its two points).
const CALLS: usize = 20;

/// One car's loop: its figures summed over the steps, for the preset's totals.
#[derive(Default)]
struct Parts {
    steps: usize,
    step_s: f64,
    rollouts: u64,
    gradients: u64,
    /// Sums of per-call seconds over scenarios (divided by `loops` at the end).
    rollout_s: f64,
    cost_s: f64,
    gradient_s: f64,
    jacobians_s: f64,
    loops: usize,
}

impl Parts {
    /// Adds another loop's figures (a preset's totals over its scenarios).
    fn add(&mut self, p: &Parts) {
        self.steps += p.steps;
        self.step_s += p.step_s;
        self.rollouts += p.rollouts;
        self.gradients += p.gradients;
        self.rollout_s += p.rollout_s;
        self.cost_s += p.cost_s;
        self.gradient_s += p.gradient_s;
        self.jacobians_s += p.jacobians_s;
        self.loops += p.loops;
    }
}

fn nmpc(c: &Controller) -> Option<&Nmpc> {
    match c {
        Controller::Nmpc(c) => Some(&c.nmpc),
        _ => None,
    }
}

/// The observations of a car's closed loop: the state before step k and the input of k − 1.
fn observations(scenario: &Scenario, car: &CarEntry) -> Vec<([f64; 6], [f64; 2])> {
    let mut rows = Vec::new();
    run_scenario(scenario, std::slice::from_ref(&car.id), Some(&mut rows));
    let mut obs = vec![([0.0; 6], [0.0, 0.0])];
    for r in &rows[0].1 {
        obs.push(([r.px, r.py, r.phi, r.vx, r.vy, r.omega], [r.d, r.delta]));
    }
    obs.pop();
    obs
}

/// Fastest per-call time (s) of `eval` over the snapshots, in batches.
fn time_calls(
    snaps: &mut [(Ocp, Vec<f64>, Vec<f64>)],
    mut eval: impl FnMut(&mut Ocp, &[f64]),
) -> f64 {
    let mut best = f64::INFINITY;
    for _ in 0..BATCHES {
        let start = Instant::now();
        for (ocp, a, b) in snaps.iter_mut() {
            for i in 0..CALLS {
                eval(ocp, if i % 2 == 0 { a } else { b });
            }
        }
        best = best.min(start.elapsed().as_secs_f64() / (snaps.len() * CALLS) as f64);
    }
    best
}

/// Fastest per-call time (s) of the model's Jacobians along each snapshot's two rollouts
/// (rolled out beforehand), in batches.
fn time_jacobians(snaps: &[(Ocp, Vec<f64>, Vec<f64>)]) -> f64 {
    struct Along {
        xs: Vec<[f64; NX]>,
        f: Vec<Forces>,
    }
    let n = snaps[0].0.n;
    let mut along = Vec::new();
    for (ocp, a, b) in snaps {
        for u in [a, b] {
            let mut xs = vec![[0.0; NX]; n + 1];
            let mut f = vec![Forces::default(); n];
            ocp.model.rollout(&ocp.x0, u, &ocp.u_min, &ocp.u_max, &mut xs, &mut f);
            along.push((ocp, u, Along { xs, f }));
        }
    }
    let (mut ja, mut jb) = (vec![[[0.0; NX]; NX]; n], vec![[[0.0; NU]; NX]; n]);
    let mut jd = vec![SlipPartials::default(); n];
    let mut best = f64::INFINITY;
    for _ in 0..BATCHES {
        let start = Instant::now();
        for (ocp, u, r) in &along {
            for _ in 0..CALLS / 2 {
                let out = (&mut ja[..], &mut jb[..], &mut jd[..]);
                ocp.model.jacobians_along(&r.xs, u, &ocp.u_min, &ocp.u_max, &r.f, out);
                std::hint::black_box(&ja);
            }
        }
        best = best.min(start.elapsed().as_secs_f64() / (along.len() * CALLS / 2) as f64);
    }
    best
}

fn measure(scenario: &Scenario, car: &CarEntry) -> Parts {
    let obs = observations(scenario, car);
    let mut fastest = vec![f64::INFINITY; obs.len()];
    let mut snaps = Vec::new();
    let mut counts = (0, 0);
    let mut penalty = 0.0;
    for replay in 0..REPLAYS {
        let mut controller = controller_for(car, scenario);
        for (k, (state, u_prev)) in obs.iter().enumerate() {
            let o = Observation {
                t: 0.0,
                state: *state,
                u_prev: *u_prev,
                obstacles: &scenario.obstacles,
                opponents: &[],
                plans: &[],
                scan: None,
            };
            let start = Instant::now();
            std::hint::black_box(controller.step(&o));
            fastest[k] = fastest[k].min(start.elapsed().as_secs_f64());
            let nmpc = nmpc(&controller).expect("an NMPC car");
            if replay == 0 && k % SNAPSHOT_EVERY == SNAPSHOT_EVERY - 1 {
                let u = nmpc.inputs().to_vec();
                let mut near = u.clone();
                near.iter_mut().skip(1).step_by(NU).for_each(|d| *d += 1e-9);
                snaps.push((nmpc.problem(), u, near));
            }
        }
        // The loop is deterministic: the first replay's counts are every replay's.
        if replay == 0 {
            let nmpc = nmpc(&controller).expect("an NMPC car");
            let p = nmpc.problem();
            counts = (p.rollouts, p.gradients);
            penalty = nmpc.tuning().initial_penalty;
        }
    }
    let n1 = snaps[0].0.n1();
    let mut xi = vec![0.0; 1 + n1];
    xi[0] = penalty;
    let rollout_s = time_calls(&mut snaps, |ocp, u| {
        ocp.rollout(u).expect("a finite rollout");
    });
    let cost_s = time_calls(&mut snaps, |ocp, u| {
        std::hint::black_box(ocp.psi(u, &xi).expect("a finite cost"));
    });
    let mut g = vec![0.0; snaps[0].1.len()];
    let both_s = time_calls(&mut snaps, |ocp, u| {
        std::hint::black_box(ocp.psi(u, &xi).expect("a finite cost"));
        ocp.grad(u, &xi, &mut g).expect("a finite gradient");
    });
    let jacobians_s = time_jacobians(&snaps);
    Parts {
        steps: obs.len(),
        step_s: fastest.iter().sum(),
        rollouts: counts.0,
        gradients: counts.1,
        rollout_s,
        cost_s,
        gradient_s: both_s - cost_s,
        jacobians_s,
        loops: 1,
    }
}

fn main() {
    let mut presets: Vec<(&'static str, Parts)> = Vec::new();
    for path in embedded::PAPER_SCENARIOS {
        let path = Path::new(path);
        let text = embedded::read(path).expect("a built-in scenario");
        let scenario = parse_scenario(path, &text, embedded::read).expect("a valid scenario");
        for car in &scenario.cars {
            let Some(preset) = car.profile.controller.preset().map(|p| p.name()) else { continue };
            let p = measure(&scenario, car);
            let i = presets.iter().position(|(n, _)| *n == preset).unwrap_or_else(|| {
                presets.push((preset, Parts::default()));
                presets.len() - 1
            });
            presets[i].1.add(&p);
        }
    }
    println!("Where an NMPC step goes, the paper's six scenarios (per-step minimum of {REPLAYS} replays; per-call fastest of {BATCHES} batches)");
    println!(
        "{:<8} {:>6} {:>10} {:>9} {:>10} {:>12} {:>9} {:>13} {:>14} {:>14} {:>11}",
        "preset",
        "steps",
        "step (ms)",
        "rollouts",
        "gradients",
        "rollout (us)",
        "cost (us)",
        "gradient (us)",
        "jacobians (us)",
        "problem (us)",
        "rest (us)"
    );
    for (name, t) in &presets {
        let steps = t.steps as f64;
        let loops = t.loops as f64;
        let (r, g) = (t.rollouts as f64 / steps, t.gradients as f64 / steps);
        let (tr, tc, tg) =
            (t.rollout_s / loops * 1e6, t.cost_s / loops * 1e6, t.gradient_s / loops * 1e6);
        let tj = t.jacobians_s / loops * 1e6;
        let step_us = t.step_s / steps * 1e6;
        let problem = r * tc + g * tg;
        println!(
            "{name:<8} {:>6} {:>10.4} {r:>9.1} {g:>10.1} {tr:>12.2} {tc:>9.2} {tg:>13.2} {tj:>14.2} {problem:>8.1} ({:>2.0} %) {:>6.1} ({:>2.0} %)",
            t.steps,
            step_us / 1e3,
            100.0 * problem / step_us,
            step_us - problem,
            100.0 * (step_us - problem) / step_us
        );
    }
}
