//! Allocations of the NMPC step, counted by a global allocator.
//!
//! pitwall's own part of a step (the rollout, ψ, the adjoint gradient, F1, F2, the reference
//! generator, the warm start) allocates nothing once built. `optimization_engine` 0.12 (pinned)
//! allocates a few gradient-sized vectors inside every solve: `PANOCCache::set_akkt_tolerance`
//! makes a new one on each call (three per solve and one per outer iteration), the Lipschitz
//! estimator one per inner solve, and the status a copy of the multipliers. The closed-loop
//! test holds the step to exactly that budget, so any allocation of ours would show.

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::path::Path;

use pitwall::control::Observation;
use pitwall::model::Plant;
use pitwall::race::drive::controller_for;
use pitwall::scenario::load_scenario;

struct Counting;

thread_local! {
    /// Per thread: the test harness runs tests side by side.
    static ALLOCATIONS: Cell<usize> = const { Cell::new(0) };
}

fn allocations() -> usize {
    ALLOCATIONS.with(Cell::get)
}

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        ALLOCATIONS.with(|c| c.set(c.get() + 1));
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

#[test]
fn an_nmpc_step_allocates_only_what_optimization_engine_does() {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("scenarios/paper-track1-obstacles.toml");
    let scenario = load_scenario(&path).unwrap();
    for id in ["paper", "strict"] {
        let car = scenario.cars.iter().find(|c| c.id == id).unwrap();
        let mut controller = controller_for(car, &scenario);
        let plant = Plant::new(scenario.plant.vehicle);
        let mut x = pitwall::race::drive::start_state(&scenario.track);
        let mut u = [0.0, 0.0];
        let (mut during, mut budget) = (0, 0);
        for k in 0..400 {
            let obs = Observation {
                t: 0.0,
                state: x,
                u_prev: u,
                obstacles: &scenario.obstacles,
                opponents: &[],
                plans: &[],
                scan: None,
            };
            let before = allocations();
            let cmd = controller.step(&obs);
            if k >= 200 {
                during += allocations() - before;
                // OpEn's: 3 + 1 per outer iteration (AKKT tolerance), 1 per outer iteration
                // (Lipschitz workspace), 1 (multipliers in the status).
                budget += 4 + 2 * cmd.solve.unwrap().outer_iterations;
            }
            u = cmd.u;
            x = plant.advance(&x, &u, scenario.ts);
        }
        assert!(x[3] > 2.0, "{id}: the car must be racing, not parked: {x:?}");
        assert!(
            during <= budget,
            "{id}: {during} allocations in 200 steps, OpEn accounts for {budget}"
        );
    }
}

#[test]
fn the_problem_evaluations_and_reference_generator_do_not_allocate() {
    use pitwall::control::nmpc::ocp::{CorridorSet, Ocp, Weights};
    use pitwall::control::planner::{Reference, ReferenceGenerator};
    use pitwall::model::{Prediction, VehicleParams};

    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("scenarios/paper-track1-obstacles.toml");
    let scenario = load_scenario(&path).unwrap();
    let n = 50;
    let set =
        CorridorSet { radius: vec![1.76; n], vx_min: 0.0, vx_max: 5.0, du_max: Some([0.5, 0.025]) };
    let w = Weights { q1: [10.0, 10.0], q2: [10.0, 10.0], slip: 1.0 };
    let mut ocp = Ocp::new(Prediction::new(VehicleParams::default(), 0.033), n, w, set, 2);
    ocp.x0 = [0.0, 0.0, 0.0, 3.0, 0.0, 0.0];
    ocp.set_obstacle(0, [4.0, 0.3], 2.25);
    let mut planner = ReferenceGenerator::new(90, n);
    let mut reference = Reference::default();
    let plan: Vec<[f64; 2]> = (1..=n).map(|k| [0.1 * k as f64, 0.0]).collect();
    planner.update(&scenario.track, [0.0, 0.0], &plan, &mut reference);
    let mut u = vec![0.5; 2 * n];
    let xi: Vec<f64> =
        std::iter::once(10.0).chain((0..ocp.n1()).map(|i| 0.01 * i as f64)).collect();
    let (mut g, mut f1, mut f2) = (vec![0.0; 2 * n], vec![0.0; ocp.n1()], vec![0.0; ocp.n2()]);
    ocp.psi(&u, &xi).unwrap();
    let before = allocations();
    for k in 0..100 {
        u[k % (2 * n)] += 1e-3;
        ocp.psi(&u, &xi).unwrap();
        ocp.grad(&u, &xi, &mut g).unwrap();
        ocp.f1(&u, &mut f1).unwrap();
        ocp.f2(&u, &mut f2).unwrap();
        ocp.violations(&u).unwrap();
        planner.update(&scenario.track, [0.01 * k as f64, 0.0], &plan, &mut reference);
    }
    assert_eq!(allocations() - before, 0);
}
