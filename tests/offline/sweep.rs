//! `pitwall sweep`: nine tunings of the strict NMPC on the paper's track 1 each race, the sweep
//! prints them ranked, and `pitwall leaderboard --sweep` reads the same ranking back from the
//! database. A bad sweep file is one clear error.

use std::path::Path;
use std::process::{Command, Output};

fn pitwall(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_pitwall"))
        .args(args)
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .output()
        .expect("the pitwall binary runs")
}

/// The profile column of a ranked table, in order (the rows start with their rank).
fn ranking(stdout: &str) -> Vec<String> {
    stdout
        .lines()
        .filter(|l| l.trim_start().split(' ').next().is_some_and(|r| r.parse::<usize>().is_ok()))
        .map(|l| {
            l.split(" nmpc-strict ")
                .nth(1)
                .unwrap_or(l)
                .split("  ")
                .next()
                .unwrap_or("")
                .trim()
                .to_owned()
        })
        .collect()
}

#[test]
fn nine_variants_rank_and_the_database_reads_the_ranking_back() {
    let tmp = tempfile::tempdir().unwrap();
    let (out, db) = (tmp.path().join("sweeps"), tmp.path().join("db.sqlite"));
    let (out, db) = (out.to_str().unwrap(), db.to_str().unwrap());
    let run = pitwall(&["sweep", "scenarios/sweeps/strict-n-q1.toml", "--out", out, "--db", db]);
    let stdout = String::from_utf8_lossy(&run.stdout);
    assert!(run.status.success(), "{}", String::from_utf8_lossy(&run.stderr));
    let ranked = ranking(&stdout);
    assert_eq!(ranked.len(), 9, "{stdout}");
    for n in [30, 40, 50] {
        assert_eq!(
            ranked.iter().filter(|p| p.starts_with(&format!("n={n} "))).count(),
            3,
            "{ranked:?}"
        );
    }
    for i in 1..=9 {
        let report = Path::new(out).join(format!("strict-n-q1/v{i:02}/report.html"));
        assert!(report.exists(), "no {}", report.display());
    }
    let back = pitwall(&["leaderboard", "--sweep", "strict-n-q1", "--db", db]);
    assert!(back.status.success());
    assert_eq!(ranking(&String::from_utf8_lossy(&back.stdout)), ranked);
    // Best lap first, every variant finished.
    let json = pitwall(&["leaderboard", "--sweep", "strict-n-q1", "--db", db, "--json"]);
    let rows: serde_json::Value = serde_json::from_slice(&json.stdout).unwrap();
    let best: Vec<f64> =
        rows.as_array().unwrap().iter().map(|r| r["best_lap_s"].as_f64().unwrap()).collect();
    assert!(best.windows(2).all(|w| w[0] <= w[1]), "{best:?}");
    assert!(rows.as_array().unwrap().iter().all(|r| r["finishes"] == 1));
}

#[test]
fn a_bad_sweep_is_one_clear_error() {
    let tmp = tempfile::tempdir().unwrap();
    let root = env!("CARGO_MANIFEST_DIR");
    for (text, needle) in [
        ("scenario = 'x'\ncar = 'strict'\nbogus = 1\n", "unknown key `bogus`"),
        (&*format!("scenario = '{root}/scenarios/paper-track1.toml'\ncar = 'nobody'\n[grid]\nn = [30]\n"), "car `nobody` is not in scenario"),
        (&*format!("scenario = '{root}/scenarios/paper-track1.toml'\ncar = 'strict'\n[grid]\nn = [0]\n"), "nmpc.n: horizon N must be in 1..=500 (got 0)"),
        (&*format!("scenario = '{root}/scenarios/paper-track1.toml'\ncar = 'pure-pursuit'\n[grid]\nn = [30]\n"), "does not run an NMPC"),
    ] {
        let path = tmp.path().join("bad.toml");
        std::fs::write(&path, text).unwrap();
        let out = pitwall(&["sweep", path.to_str().unwrap(), "--out", tmp.path().join("o").to_str().unwrap(), "--no-db"]);
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(1), "{text}: {stderr}");
        assert!(stderr.contains(needle) && stderr.contains("bad.toml"), "{text}: {stderr}");
    }
}
