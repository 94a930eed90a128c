use super::*;
use crate::control::nmpc::tuning::Preset;
use crate::model::{Plant, NX};

/// A straight corridor along +x, 2 m half-width, an obstacle just off the line ahead.
fn straight_reference(x0: &State, n: usize) -> Reference {
    let centres: Vec<[f64; 2]> = (1..=n).map(|k| [x0[0] + 0.1 * k as f64, 0.0]).collect();
    Reference {
        i_star: 0,
        p_prime: [x0[0], 0.0],
        p_d: [x0[0] + 9.0, 0.0],
        radii: vec![2.0; n],
        centres,
    }
}

fn obstacle() -> [Obstacle; 1] {
    [Obstacle { x: 4.0, y: 0.3, radius: 1.0 }]
}

#[test]
fn strict_solution_satisfies_the_constraints_to_tolerance() {
    // The swerve leaves a gap of 0.56 m between the obstacle's Γ and the corridor: a hard
    // problem, on which the preset's 6 outer iterations do not always reach the 1e-3
    // tolerance. This test is about the solution, so it gives the solver room.
    let tuning = NmpcTuning { max_outer_iterations: 10, ..NmpcTuning::preset(Preset::Strict) };
    let mut nmpc = Nmpc::new(tuning.clone(), VehicleParams::default(), 0.033);
    let x0: State = [0.0, 0.0, 0.0, 3.0, 0.0, 0.0];
    let reference = straight_reference(&x0, tuning.n);
    // Warm up over a few identical steps, as a closed loop would.
    let mut report = None;
    for _ in 0..5 {
        nmpc.shift();
        nmpc.warm_positions(&x0);
        report = Some(nmpc.solve(&x0, &[0.5, 0.0], &reference, &obstacle()).unwrap());
    }
    let r = report.unwrap();
    assert_eq!(r.status, SolveStatus::Converged, "{r:?}");
    // The plan must actually go around: its closest approach respects Γ = 1.5 m.
    let v = r.violations;
    assert!(v.obstacle_m <= 1e-3, "obstacle violated by {} m", v.obstacle_m);
    assert!(v.corridor_m <= 1e-3, "corridor violated by {} m", v.corridor_m);
    assert!(v.vx_mps <= 1e-3, "vx bound violated by {}", v.vx_mps);
    let states = nmpc.predicted_states();
    let passes = states.iter().any(|x| x[0] > 4.0);
    assert!(passes, "plan does not reach the obstacle: the test would prove nothing");
    for x in &states {
        let d = ((x[0] - 4.0).powi(2) + (x[1] - 0.3).powi(2)).sqrt();
        assert!(d >= 1.5 - 1e-3, "plan point {x:?} is {d} m from the obstacle");
        assert!(x[1].abs() <= 2.0 - tuning.r_c + 1e-3);
    }
    // The first input stays in the box.
    let u = nmpc.first_input();
    assert!((0.0..=1.0).contains(&u[0]) && u[1].abs() <= std::f64::consts::FRAC_PI_6 + 1e-12);
}

#[test]
fn paper_preset_runs_one_outer_iteration_and_reports_it() {
    let tuning = NmpcTuning::preset(Preset::Paper);
    let mut nmpc = Nmpc::new(tuning.clone(), VehicleParams::default(), 0.033);
    let x0: State = [0.0, 0.0, 0.0, 3.0, 0.0, 0.0];
    let reference = straight_reference(&x0, tuning.n);
    nmpc.warm_positions(&x0);
    let r = nmpc.solve(&x0, &[0.5, 0.0], &reference, &obstacle()).unwrap();
    assert_eq!(r.outer_iterations, 1);
    assert!(r.inner_iterations >= 1);
    assert_eq!(r.penalty, 1.0);
    assert!(r.cost.is_finite() && r.solve_time_s > 0.0);
    // The evaluation counters: PANOC takes two gradients to start (the point and its Lipschitz
    // probe) and one an iteration at least, each at a point it rolled out for its cost.
    let p = nmpc.problem();
    assert_eq!(p.rollouts, r.rollouts);
    assert!(p.gradients >= r.inner_iterations as u64 + 2, "{} gradients, {r:?}", p.gradients);
    assert!(p.gradients <= p.rollouts, "{} gradients, {r:?}", p.gradients);
}

#[test]
fn closed_loop_from_standstill_is_deterministic_and_finite() {
    let tuning = NmpcTuning::preset(Preset::Strict);
    let run = || {
        let mut nmpc = Nmpc::new(tuning.clone(), VehicleParams::default(), 0.033);
        let plant = Plant::new(VehicleParams::default());
        let mut x: State = [0.0; NX];
        let mut u = [0.0, 0.0];
        for _ in 0..60 {
            nmpc.shift();
            nmpc.warm_positions(&x);
            let reference = straight_reference(&x, tuning.n);
            nmpc.solve(&x, &u, &reference, &[]).unwrap();
            u = nmpc.first_input();
            x = plant.advance(&x, &u, 0.033);
        }
        x
    };
    let (a, b) = (run(), run());
    assert_eq!(a, b);
    assert!(a.iter().all(|v| v.is_finite()));
    assert!(a[3] > 2.0, "the car should be under way after 2 s: {a:?}");
}

#[test]
fn the_first_lipschitz_estimate_needs_few_doublings() {
    // PANOC's first step size comes from OpEn's probe of the gradient at every (outer) start;
    // where the probe misses the steering's curvature, each doubling of the estimate costs a
    // rollout (see PROBE_OFFSET). A solve's rollouts: at each start the cost, the probe, the
    // half step and the doublings; two per iteration (the candidate and its half step) and
    // more when a line search backtracks. On the raw inputs this loop takes 11.8 rollouts per
    // start beyond two per iteration, 2.3 with the offset. (`strict`'s later outer starts,
    // with their larger penalty, take more doublings either way: 11.4 against 10.2 here.)
    let tuning = NmpcTuning::preset(Preset::Paper);
    let mut nmpc = Nmpc::new(tuning.clone(), VehicleParams::default(), 0.033);
    let plant = Plant::new(VehicleParams::default());
    let (mut x, mut u): (State, Input) = ([0.0; NX], [0.0, 0.0]);
    let (mut extra, mut starts) = (0i64, 0i64);
    for _ in 0..90 {
        nmpc.shift();
        nmpc.warm_positions(&x);
        let reference = straight_reference(&x, tuning.n);
        let r = nmpc.solve(&x, &u, &reference, &[]).unwrap();
        extra += r.rollouts as i64 - 2 * r.inner_iterations as i64;
        starts += r.outer_iterations as i64;
        u = nmpc.first_input();
        x = plant.advance(&x, &u, 0.033);
    }
    let per_start = extra as f64 / starts as f64;
    assert!(per_start <= 4.0, "paper: {per_start:.2} rollouts per start beyond two per iteration");
}
