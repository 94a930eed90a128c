//! One NMPC step (reference generation + solve) on a recorded closed loop.
//!
//! The loop of each preset is first driven on the built-in `paper-track1-obstacles` scenario;
//! the benchmark then replays its observations in order, so every measured step starts from
//! the warm start the real loop had. Run: `cargo bench --bench nmpc_step`.

use std::path::Path;

use criterion::{criterion_group, criterion_main, Criterion};
use pitwall::control::{Controller, Observation};
use pitwall::race::drive::{controller_for, run_scenario};
use pitwall::scenario::embedded;
use pitwall::scenario::parse_scenario;

fn bench(c: &mut Criterion) {
    let path = Path::new("scenarios/paper-track1-obstacles.toml");
    let scenario = parse_scenario(path, &embedded::read(path).unwrap(), embedded::read).unwrap();
    let mut group = c.benchmark_group("controller_step");
    for car in &scenario.cars {
        let mut rows = Vec::new();
        run_scenario(&scenario, std::slice::from_ref(&car.id), Some(&mut rows));
        let steps = &rows[0].1;
        // Observation k is the state before step k and the input applied at step k − 1.
        let mut obs = vec![([0.0; 6], [0.0, 0.0])];
        for w in steps.windows(1) {
            let r = &w[0];
            obs.push(([r.px, r.py, r.phi, r.vx, r.vy, r.omega], [r.d, r.delta]));
        }
        obs.pop();
        let mut controller: Controller = controller_for(car, &scenario);
        let mut k = 0usize;
        group.bench_function(&car.id, |b| {
            b.iter(|| {
                let (state, u_prev) = obs[k % obs.len()];
                k += 1;
                let o = Observation {
                    t: 0.0,
                    state,
                    u_prev,
                    obstacles: &scenario.obstacles,
                    opponents: &[],
                    plans: &[],
                    scan: None,
                };
                std::hint::black_box(controller.step(&o))
            })
        });
    }
    group.finish();
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(30).measurement_time(std::time::Duration::from_secs(5));
    targets = bench
}
criterion_main!(benches);
