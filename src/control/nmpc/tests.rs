use super::*;
use crate::control::nmpc::tuning::Preset;
use crate::control::{NmpcController, Observation};
use crate::model::{Plant, NX};

const TS: f64 = 0.033;
const T2: &str = include_str!("../../../tracks/paper-track2.csv");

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

/// `y` shifted by one stage of `s` entries, the last stage repeated: what [`Nmpc::shift`] does.
fn shifted(y: &[f64], s: usize) -> Vec<f64> {
    let mut out = y[s..].to_vec();
    out.extend_from_slice(&y[y.len() - s..]);
    out
}

/// `strict` (multipliers warm-started) after five converged solves of the swerve, as in
/// [`strict_solution_satisfies_the_constraints_to_tolerance`].
fn converged_swerve() -> (Nmpc, State, Reference) {
    let tuning = NmpcTuning { max_outer_iterations: 10, ..NmpcTuning::preset(Preset::Strict) };
    assert!(tuning.warm_start_multipliers);
    let mut nmpc = Nmpc::new(tuning.clone(), VehicleParams::default(), 0.033);
    let x0: State = [0.0, 0.0, 0.0, 3.0, 0.0, 0.0];
    let reference = straight_reference(&x0, tuning.n);
    let mut report = None;
    for _ in 0..5 {
        nmpc.shift();
        nmpc.warm_positions(&x0);
        report = Some(nmpc.solve(&x0, &[0.5, 0.0], &reference, &obstacle()).unwrap());
    }
    let r = report.unwrap();
    assert_eq!(r.status, SolveStatus::Converged, "{r:?}");
    (nmpc, x0, reference)
}

#[test]
fn multipliers_are_kept_shifted_after_a_converged_solve_and_dropped_after_an_unconverged_one() {
    let (mut nmpc, x0, reference) = converged_swerve();
    let y = nmpc.y.clone();
    // The corridor binds in the swerve: the converged multipliers are not all zero, so that
    // keeping and dropping them differ.
    assert!(y.iter().any(|v| *v != 0.0), "no active constraint: the test would prove nothing");
    let n = nmpc.horizon();
    let s = y.len() / n;
    nmpc.shift();
    assert_eq!(
        nmpc.y,
        shifted(&y, s),
        "the next solve's multipliers are the converged ones, shifted"
    );

    // One PANOC iteration in one outer iteration, the obstacle moved across the line: the
    // solve stops unconverged. OpEn hands back the multipliers it updated from the kept ones.
    let (mut twin, _, _) = converged_swerve();
    twin.shift();
    twin.y.fill(0.0);
    let moved = [Obstacle { x: 4.0, y: -0.3, radius: 1.0 }];
    let unconverged = |nmpc: &mut Nmpc| {
        nmpc.tuning.max_outer_iterations = 1;
        nmpc.tuning.max_inner_iterations = 1;
        nmpc.warm_positions(&x0);
        let r = nmpc.solve(&x0, &[0.5, 0.0], &reference, &moved).unwrap();
        assert_eq!(r.status, SolveStatus::MaxIterations, "{r:?}");
        nmpc.inputs().to_vec()
    };
    let kept = unconverged(&mut nmpc);
    assert!(nmpc.y.iter().all(|v| *v == 0.0), "unconverged multipliers kept: {:?}", &nmpc.y[..s]);
    nmpc.shift();
    assert!(nmpc.y.iter().all(|v| *v == 0.0), "the next solve does not start from zero");
    // The kept multipliers did enter that solve: from zero ones the same iteration lands
    // elsewhere.
    assert_ne!(kept, unconverged(&mut twin), "the solve ignored its warm-started multipliers");
}

/// `paper` on the straight, three steps from a cruise at 3 m/s: its plan and its state.
fn paper_cruise() -> (Nmpc, State, Reference, Vec<f64>) {
    let tuning = NmpcTuning::preset(Preset::Paper);
    let mut nmpc = Nmpc::new(tuning.clone(), VehicleParams::default(), 0.033);
    let plant = Plant::new(VehicleParams::default());
    let (mut x, mut u): (State, Input) = ([0.0, 0.0, 0.0, 3.0, 0.0, 0.0], [0.5, 0.0]);
    let mut reference = straight_reference(&x, tuning.n);
    for _ in 0..3 {
        nmpc.shift();
        nmpc.warm_positions(&x);
        reference = straight_reference(&x, tuning.n);
        nmpc.solve(&x, &u, &reference, &obstacle()).unwrap();
        u = nmpc.first_input();
        x = plant.advance(&x, &u, 0.033);
    }
    let plan = nmpc.inputs().to_vec();
    (nmpc, x, reference, plan)
}

#[test]
fn a_non_finite_computation_is_an_error_and_holds_the_shifted_plan() {
    let (mut nmpc, x, reference, plan) = paper_cruise();
    // The plan is not constant, so that the shifted plan, the plan and zeros all differ.
    assert!(plan.windows(4).any(|w| w[0] != w[2] || w[1] != w[3]), "{plan:?}");
    let held = shifted(&plan, NU);
    nmpc.shift();
    let mut bad = x;
    bad[VX] = f64::NAN;
    nmpc.warm_positions(&bad);
    let e = nmpc.solve(&bad, &[plan[0], plan[1]], &reference, &obstacle()).unwrap_err();
    assert!(matches!(e, SolverError::NotFiniteComputation(_)), "{e:?}");
    assert_eq!(nmpc.inputs(), &held[..], "the plan held is not the previous one shifted");
    assert_eq!(nmpc.first_input(), [plan[2], plan[3]]);
    // And the next step, from a finite state, solves again from that shifted plan.
    nmpc.shift();
    nmpc.warm_positions(&x);
    let r = nmpc.solve(&x, &[plan[2], plan[3]], &reference, &obstacle()).unwrap();
    assert!(r.cost.is_finite() && nmpc.inputs().iter().all(|v| v.is_finite()), "{r:?}");
}

/// Track 2 with the two parked cars of its obstacle scenario (`paper-track2-obstacles`).
fn track2_obstacles() -> (Arc<Track>, [Obstacle; 2]) {
    let track = Track::from_csv_str("paper-track2", T2, Track::DEFAULT_SPACING).expect("track 2");
    let parked =
        [Obstacle { x: -30.0, y: 7.0, radius: 1.0 }, Obstacle { x: -3.0, y: 9.0, radius: 1.0 }];
    (Arc::new(track), parked)
}

fn observe<'a>(k: usize, x: State, u_prev: Input, obstacles: &'a [Obstacle]) -> Observation<'a> {
    let t = k as f64 * TS;
    Observation { t, state: x, u_prev, obstacles, opponents: &[], plans: &[], scan: None }
}

/// Worst excess of a plan's input rates over `du`, per input (d, δ), the first input's
/// against `u_prev`: what `|u_k − u_{k−1}| <= du_max` allows, computed from the inputs alone.
fn rate_excess(plan: &[f64], u_prev: Input, du: [f64; 2]) -> [f64; 2] {
    let mut worst = [f64::NEG_INFINITY; 2];
    let mut prev = u_prev;
    for u in plan.chunks_exact(NU) {
        for i in 0..NU {
            worst[i] = worst[i].max((u[i] - prev[i]).abs() - du[i]);
        }
        prev = [u[0], u[1]];
    }
    worst
}

/// Drives `tuning` closed loop with the plant from the start of track 2 with its obstacles
/// for `steps` steps; hands each step's report, plan and previous input to `check`.
fn drive_track2(
    tuning: NmpcTuning,
    steps: usize,
    mut check: impl FnMut(usize, &SolveReport, &[f64], Input),
) {
    let (track, parked) = track2_obstacles();
    let mut ctrl = NmpcController::new(tuning.clone(), VehicleParams::default(), track.clone(), TS);
    let plant = Plant::new(VehicleParams::default());
    let p = track.point(0);
    let mut x: State = [p[0], p[1], track.heading(0), 0.0, 0.0, 0.0];
    let mut u_prev: Input = [0.0, 0.0];
    for k in 0..steps {
        let a = ctrl.step(&observe(k, x, u_prev, &parked));
        let r = a.solve.expect("every step is a solve (no recovery)");
        let plan = ctrl.nmpc.inputs();
        let first = [0, 1].map(|i| plan[i].clamp(tuning.u_min[i], tuning.u_max[i]));
        assert_eq!(a.u, first, "step {k}: the command is not the plan's first input");
        check(k, &r, plan, u_prev);
        u_prev = a.u;
        x = plant.advance(&x, &a.u, TS);
    }
}

#[test]
fn the_controller_reports_a_failed_solve_and_commands_the_shifted_plan() {
    let (track, parked) = track2_obstacles();
    let tuning = NmpcTuning::preset(Preset::Paper);
    let mut ctrl = NmpcController::new(tuning, VehicleParams::default(), track.clone(), TS);
    let plant = Plant::new(VehicleParams::default());
    let p = track.point(0);
    let mut x: State = [p[0], p[1], track.heading(0), 0.0, 0.0, 0.0];
    let mut u_prev: Input = [0.0, 0.0];
    for k in 0..30 {
        let a = ctrl.step(&observe(k, x, u_prev, &parked));
        assert_ne!(a.status(), SolveStatus::Failed, "step {k}");
        u_prev = a.u;
        x = plant.advance(&x, &a.u, TS);
    }
    let plan = ctrl.nmpc.inputs().to_vec();
    assert!(plan[2..4] != plan[0..2] && plan[2..4] != [0.0, 0.0], "{plan:?}");
    // A non-finite previous input makes the cost non-finite.
    let a = ctrl.step(&observe(30, x, [f64::NAN, u_prev[1]], &parked));
    assert_eq!(a.status(), SolveStatus::Failed, "{a:?}");
    assert_eq!(a.u, [plan[2], plan[3]], "the command is not the shifted plan's first input");
    assert_eq!(ctrl.nmpc.inputs(), &shifted(&plan, NU)[..]);
    // So does a non-finite measured state (the reference generator's walk along the centre
    // line must end on a NaN position, not go round for ever): the plan shifts once more.
    let plan = ctrl.nmpc.inputs().to_vec();
    let a = ctrl.step(&observe(31, [f64::NAN; 6], u_prev, &parked));
    assert_eq!(a.status(), SolveStatus::Failed, "{a:?}");
    assert_eq!(a.u, [plan[2], plan[3]], "the command is not the shifted plan's first input");
    assert_eq!(ctrl.nmpc.inputs(), &shifted(&plan, NU)[..]);
}

#[test]
fn paper_rate_limits_enter_each_solve_and_are_reported_as_they_are() {
    // The paper's numbers, not the preset's: a preset or a solver that loosened them fails.
    let du = [0.5, 0.025];
    let tuning = NmpcTuning::preset(Preset::Paper);
    assert_eq!(tuning.du_max, Some(du));
    let nmpc = Nmpc::new(tuning.clone(), VehicleParams::default(), TS);
    assert_eq!(nmpc.problem().set.du_max, Some(du), "the solver's set C has other limits");
    // `paper` is one ALM outer iteration at penalty 1 from zero multipliers: the limits
    // are soft. Over these 700 steps (a lap of track 2 with its obstacles) every solve ends
    // `max_iterations` (OpEn's exit test needs a second outer iteration) and 43 plans break
    // |Δδ| <= 0.025, by up to 0.149 (|Δd| by up to 0.099). What must hold: the worst rate
    // violation a report gives is the one of its plan, the first input counted against the
    // input applied before.
    let (mut broken, mut worst_excess) = (0, [0.0_f64; 2]);
    drive_track2(tuning, 700, |k, r, plan, u_prev| {
        let ex = rate_excess(plan, u_prev, du);
        let worst = ex[0].max(ex[1]).max(0.0);
        assert!((r.violations.rate - worst).abs() <= 1e-12, "step {k}: {r:?}, plan's {ex:?}");
        broken += usize::from(ex[1] > 0.0);
        worst_excess = [worst_excess[0].max(ex[0]), worst_excess[1].max(ex[1])];
    });
    // The figures the README quotes (`--nocapture`).
    eprintln!(
        "paper: {broken} of 700 plans break |Δδ| <= 0.025; worst excess |Δd| {:.3}, |Δδ| {:.3}",
        worst_excess[0], worst_excess[1]
    );
}

#[test]
fn rate_limits_hold_to_the_constraint_tolerance_on_converged_solves() {
    // `strict`'s ALM with the paper's rate limits: the limits are enforced, to δ, wherever
    // the solve converges (612 of these 700 steps; the rest reach 8e-3).
    let du = [0.5, 0.025];
    let tuning = NmpcTuning { du_max: Some(du), ..NmpcTuning::preset(Preset::Strict) };
    let delta = tuning.constraint_tolerance;
    let (mut converged, mut nearest) = (0, f64::NEG_INFINITY);
    drive_track2(tuning, 700, |k, r, plan, u_prev| {
        if r.status != SolveStatus::Converged {
            return;
        }
        converged += 1;
        let ex = rate_excess(plan, u_prev, du);
        assert!(ex[0] <= delta && ex[1] <= delta, "step {k}: rates over the limits by {ex:?}");
        nearest = nearest.max(ex[1]);
    });
    assert!(converged >= 350, "{converged} of 700 solves converged");
    // The steering limit binds somewhere, or the check above would prove nothing.
    assert!(nearest >= -delta, "|Δδ| stays {} below its limit", -nearest);
}
