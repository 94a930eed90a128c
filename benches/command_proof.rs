//! The cost of a command's proof (`src/proto/proof.rs`): signing one command (the agent, every
//! tick and car) and checking one (the server, every command it receives), on the protocol's
//! test-vector command.
//!
//! Run: `cargo bench --bench command_proof`.

use std::hint::black_box;

use criterion::{criterion_group, criterion_main, Criterion};
use pitwall::proto::{proof, CarId, Command, RaceId, SolveStats, SolveStatus, Version};

const KEY: &str = "9f3c2a7be01d44c58a6e0b1f2d3c4e5a";

fn bench(c: &mut Criterion) {
    let race = RaceId::new("paper-track1-obstacles-1").unwrap();
    let mut cmd = Command {
        v: Version,
        car: CarId::new("paper").unwrap(),
        tick: 42,
        input: [0.7, -0.12],
        stats: SolveStats {
            status: SolveStatus::MaxIterations,
            solve_ms: 3.25,
            inner_iterations: 120,
            outer_iterations: 1,
        },
        proof: String::new(),
    };
    c.bench_function("sign", |b| b.iter(|| proof::sign(black_box(KEY), &race, black_box(&cmd))));
    proof::seal(&mut cmd, KEY, &race);
    assert!(proof::verifies(KEY, &race, &cmd));
    c.bench_function("verify", |b| {
        b.iter(|| proof::verifies(black_box(KEY), &race, black_box(&cmd)))
    });
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(50).measurement_time(std::time::Duration::from_secs(3));
    targets = bench
}
criterion_main!(benches);
