//! One NMPC step with the other cars as moving obstacles, against the same step blind to them.
//!
//! `scenarios/aware-track1.toml` is raced in process first; each aware car's observations
//! (its state, its previous input, the three other cars' states) are then replayed in order
//! through a fresh controller twice: with the other cars (`opponents`) and without (`solo`,
//! the same states and inputs). The ratio of the two is the cost of opponent awareness.
//! Printed alongside: how many cars the selection put in the horizon, on average and at most.
//! Run: `cargo bench --bench nmpc_opponents`.

use std::collections::HashMap;
use std::path::Path;

use criterion::{criterion_group, criterion_main, Criterion};
use pitwall::control::{Controller, Observation};
use pitwall::model::State;
use pitwall::race::drive::controller_for;
use pitwall::race::{read_run, run_in_process};
use pitwall::scenario::load_scenario;

/// Per car, per tick while it ran: state and applied input, from the run folder.
fn telemetry(dir: &Path) -> HashMap<String, Vec<(State, [f64; 2])>> {
    let run = read_run(dir).unwrap();
    run.cars
        .iter()
        .map(|c| (c.car.clone(), c.running().map(|k| (c.x[k], c.u[k])).collect()))
        .collect()
}

fn bench(c: &mut Criterion) {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let scenario = load_scenario(&root.join("scenarios/aware-track1.toml")).unwrap();
    let tmp = tempfile::tempdir().unwrap();
    run_in_process(&scenario, "bench-aware", &tmp.path().join("run"), |_| {}).unwrap();
    let cars = telemetry(&tmp.path().join("run"));
    let mut group = c.benchmark_group("controller_step_among");
    for car in scenario.cars.iter().filter(|c| c.id == "paper-1" || c.id == "strict-1") {
        let own = &cars[&car.id];
        // Ticks while every car still ran: the others' states at the same tick.
        let ticks = cars.values().map(Vec::len).min().unwrap_or(0).min(own.len());
        let others: Vec<Vec<State>> = (0..ticks)
            .map(|k| cars.iter().filter(|(id, _)| **id != car.id).map(|(_, v)| v[k].0).collect())
            .collect();
        for with in [false, true] {
            let mut controller: Controller = controller_for(car, &scenario);
            let (mut k, mut seen, mut most, mut steps) = (0usize, 0usize, 0usize, 0usize);
            let name = format!("{}/{}", car.id, if with { "opponents" } else { "solo" });
            group.bench_function(&name, |b| {
                b.iter(|| {
                    let i = k % ticks;
                    k += 1;
                    let u_prev = if i == 0 { [0.0, 0.0] } else { own[i - 1].1 };
                    let opponents: &[State] = if with { &others[i] } else { &[] };
                    let o = Observation {
                        t: 0.0,
                        state: own[i].0,
                        u_prev,
                        obstacles: &scenario.obstacles,
                        opponents,
                        plans: &[],
                        scan: None,
                    };
                    let cmd = std::hint::black_box(controller.step(&o));
                    if let Controller::Nmpc(n) = &controller {
                        let chosen = n.opponents_in_last_solve();
                        (seen, most, steps) = (seen + chosen, most.max(chosen), steps + 1);
                    }
                    cmd
                })
            });
            if with && steps > 0 {
                println!(
                    "{name}: {:.2} cars in the horizon per step on average, {most} at most",
                    seen as f64 / steps as f64
                );
            }
        }
    }
    group.finish();
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(20).measurement_time(std::time::Duration::from_secs(4));
    targets = bench
}
criterion_main!(benches);
