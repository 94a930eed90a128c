//! The fuzzer's messages: well-formed commands and every way of breaking one, each with the
//! kind the server must count it as.

use pitwall::proto::{self, CarId, Command, SolveStats, SolveStatus, Version};
use pitwall::stats::hash_uniform;

use super::SEED;

pub fn command(car: &str, tick: u64, input: [f64; 2], solve_ms: f64, proof: &str) -> Command {
    let stats = SolveStats {
        status: SolveStatus::Converged,
        solve_ms,
        inner_iterations: 1,
        outer_iterations: 1,
    };
    Command {
        v: Version,
        car: CarId::new(car).unwrap(),
        tick,
        input,
        stats,
        proof: proof.to_owned(),
    }
}

/// The `j`-th hostile message for car `car` without its session key, and the kind the server
/// must count it as.
pub fn hostile(car: &str, j: u64) -> (Vec<u8>, &'static str) {
    let u = |b: u64| hash_uniform(SEED, j, b);
    let good = proto::encode(&command(
        car,
        (u(1) * 500.0) as u64,
        [u(2), u(3) - 0.5],
        u(4),
        "0123456789abcdef",
    ));
    let text = String::from_utf8(good.clone()).unwrap();
    match (u(0) * 14.0) as u64 {
        0 => (
            (0..(u(5) * 200.0) as usize)
                .map(|k| (hash_uniform(SEED, j, 100 + k as u64) * 256.0) as u8)
                .collect(),
            "malformed",
        ),
        1 => (good[..(u(5) * (good.len() - 1) as f64) as usize].to_vec(), "malformed"),
        2 => (text.replacen("\"tick\":", "\"tick\":\"", 1).into_bytes(), "malformed"),
        3 => (text.replacen("\"v\":3", "\"v\":4", 1).into_bytes(), "wrong_version"),
        4 => (text.replacen("\"v\":3", "\"v\":1", 1).into_bytes(), "wrong_version"),
        5 => (text.replacen("\"v\":3,", "", 1).into_bytes(), "malformed"),
        6 => (text.replacen('{', "{\"extra\":1,", 1).into_bytes(), "malformed"),
        7 => ([good.as_slice(), b" {}"].concat(), "malformed"),
        8 => (text.replacen("\"input\":[", "\"input\":[NaN,", 1).into_bytes(), "malformed"),
        9 => (text.replacen("\"input\":[", "\"input\":[1e999,", 1).into_bytes(), "malformed"),
        10 => (
            text.replacen(&format!("\"car\":\"{car}\""), "\"car\":\"zz\"", 1).into_bytes(),
            "malformed",
        ),
        11 if j % 16 == 0 => (vec![b' '; 64 * 1024 + 1 + (u(5) * 8000.0) as usize], "oversize"),
        12 if j % 8 == 0 => ("[".repeat(20_000).into_bytes(), "malformed"),
        _ => (good, "bad_proof"),
    }
}
