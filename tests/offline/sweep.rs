//! `pitwall sweep`: nine tunings of the strict NMPC on the paper's track 1 each race (nine
//! different races), the sweep prints them ranked, and `pitwall leaderboard --sweep` reads the
//! same ranking back from the database. Each override reaches the controller: its horizon is
//! the one the variant's NMPC solves over, and the laps move as the tuning predicts; each
//! `--by` key ranks the variants as their run folders say. A bad sweep file is one clear error.

use std::collections::HashSet;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use pitwall::control::Controller;
use pitwall::race::drive::controller_for;
use pitwall::race::read_run;
use pitwall::scenario::sweep::{load_sweep, scenario_of};
use serde_json::Value;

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
    // Nine tunings, nine races: an override ignored would race the preset twice.
    let digests: HashSet<String> = (1..=9)
        .map(|i| {
            results(&Path::new(out).join(format!("strict-n-q1/v{i:02}")))["digest"].to_string()
        })
        .collect();
    assert_eq!(digests.len(), 9, "{digests:?}");
    let hashes: HashSet<&str> =
        rows.as_array().unwrap().iter().map(|r| r["tuning_hash"].as_str().unwrap()).collect();
    assert_eq!(hashes.len(), 9);
}

fn results(run: &Path) -> Value {
    let text = std::fs::read_to_string(run.join("results.json")).expect("results.json");
    serde_json::from_str(&text).unwrap()
}

/// A sweep of one car of the paper's track 1 with its obstacles, two laps, in `dir`: its
/// top speed cut to 2.5 and 3.5 m/s, its horizon at 15 and at the preset's 50 steps, and its
/// radius R_c at 0.05 m instead of 0.24 (a corridor wider by 0.19 m a side).
fn tuning_sweep(dir: &Path) -> PathBuf {
    let root = env!("CARGO_MANIFEST_DIR");
    let text = format!(
        "name = \"tune\"\nscenario = '{root}/scenarios/paper-track1-obstacles.toml'\n\
         car = \"strict\"\n[[variant]]\nvx_max = 2.5\n[[variant]]\nvx_max = 3.5\n\
         [[variant]]\nn = 15\n[[variant]]\nn = 50\n[[variant]]\nr_c = 0.05\n"
    );
    let path = dir.join("tune.toml");
    std::fs::write(&path, text).unwrap();
    path
}

/// What the run folder of one variant says: (best lap, mean lap, finished, incidents per
/// lap, mean solve time, top speed).
struct Outcome {
    label: String,
    profile: String,
    best: f64,
    mean: f64,
    finished: bool,
    per_lap: f64,
    solve: f64,
    top_speed: f64,
}

fn outcome(run: &Path) -> Outcome {
    let r = results(run);
    let s = &r["leaderboard"][0];
    let laps: Vec<f64> =
        s["lap_times_s"].as_array().unwrap().iter().map(|t| t.as_f64().unwrap()).collect();
    let record = read_run(run).unwrap();
    let car = &record.cars[0];
    let solves = car.solve_times();
    Outcome {
        label: run.file_name().unwrap().to_string_lossy().into_owned(),
        profile: s["profile"].as_str().unwrap().to_owned(),
        best: s["best_lap_s"].as_f64().unwrap(),
        mean: laps.iter().sum::<f64>() / laps.len() as f64,
        finished: s["status"] == "finished",
        per_lap: s["incidents"].as_f64().unwrap() / laps.len() as f64,
        solve: solves.iter().sum::<f64>() / solves.len() as f64,
        top_speed: car.running().map(|k| car.x[k][3]).fold(0.0, f64::max),
    }
}

/// The order `--by key` must give: that key first, the others in the leaderboard's order
/// (best lap, mean lap, finishes, incidents, solve) to break ties, then the profile.
fn expected(outcomes: &[Outcome], key: &str) -> Vec<String> {
    use std::cmp::Ordering;
    let cmp = |k: &str, a: &Outcome, b: &Outcome| match k {
        "best-lap" => a.best.total_cmp(&b.best),
        "mean-lap" => a.mean.total_cmp(&b.mean),
        "finishes" => b.finished.cmp(&a.finished),
        "incidents" => a.per_lap.total_cmp(&b.per_lap),
        "solve" => a.solve.total_cmp(&b.solve),
        _ => unreachable!(),
    };
    let mut v: Vec<&Outcome> = outcomes.iter().collect();
    v.sort_by(|a, b| {
        [key, "best-lap", "mean-lap", "finishes", "incidents", "solve"]
            .iter()
            .fold(Ordering::Equal, |o, k| o.then_with(|| cmp(k, a, b)))
            .then_with(|| a.profile.cmp(&b.profile))
    });
    v.iter().map(|o| o.profile.trim_start_matches("nmpc-strict ").to_owned()).collect()
}

/// Every override reaches the variant's controller and moves its laps the way the tuning
/// says: a lower top speed laps slower and never goes faster than it; a horizon of 15 steps
/// (0.5 s) laps slower than the preset's 50; a smaller R_c leaves the track more often.
#[test]
fn each_override_reaches_the_controller_and_moves_the_laps() {
    let tmp = tempfile::tempdir().unwrap();
    let sweep_file = tuning_sweep(tmp.path());
    // The controller each variant races: the profile the sweep wrote, built as the race
    // builds it; its horizon is the length of the plan it solves for.
    let sweep = load_sweep(&sweep_file).unwrap();
    let want_n = [50, 50, 15, 50, 50];
    for (v, n) in sweep.variants.iter().zip(want_n) {
        let scenario = scenario_of(&sweep, v);
        let Controller::Nmpc(c) = controller_for(&scenario.cars[0], &scenario) else {
            panic!("{}: an NMPC", v.label)
        };
        let t = c.nmpc.tuning();
        assert_eq!((t.n, c.plan().len()), (n, n), "{}: {:?}", v.label, v.overrides);
        let vx = [2.5, 3.5, 5.0, 5.0, 5.0][v.label[1..].parse::<usize>().unwrap() - 1];
        assert_eq!(t.vx_max, vx, "{}", v.label);
        assert_eq!(t.r_c, if v.label == "v05" { 0.05 } else { 0.24 }, "{}", v.label);
    }

    let (out, db) = (tmp.path().join("sweeps"), tmp.path().join("db.sqlite"));
    let (out_s, db_s) = (out.to_str().unwrap(), db.to_str().unwrap());
    for (round, key) in
        ["best-lap", "mean-lap", "finishes", "incidents", "solve"].iter().enumerate()
    {
        let run = pitwall(&[
            "sweep",
            sweep_file.to_str().unwrap(),
            "--out",
            out_s,
            "--db",
            db_s,
            "--by",
            key,
        ]);
        let stdout = String::from_utf8_lossy(&run.stdout);
        assert!(run.status.success(), "{}", String::from_utf8_lossy(&run.stderr));
        let label = if round == 0 { "tune".to_owned() } else { format!("tune-{}", round + 1) };
        let outcomes: Vec<Outcome> =
            (1..=5).map(|i| outcome(&out.join(&label).join(format!("v{i:02}")))).collect();
        // The variants' suffixes have no space: the first word is the whole override.
        let shown: Vec<String> =
            ranking(&stdout).iter().map(|p| p.split(' ').next().unwrap().to_owned()).collect();
        assert_eq!(shown, expected(&outcomes, key), "--by {key}:\n{stdout}");
        if round > 0 {
            continue;
        }
        let o = |label: &str| outcomes.iter().find(|o| o.label == label).unwrap();
        let (slow, slower, short, preset, wide) =
            (o("v02"), o("v01"), o("v03"), o("v04"), o("v05"));
        assert!(outcomes.iter().all(|o| o.finished));
        assert!(slower.best > slow.best && slow.best > preset.best, "lower vx_max, slower laps");
        for (o, cap) in [(slower, 2.5), (slow, 3.5)] {
            assert!(
                o.top_speed <= cap + 0.02 && o.top_speed > cap - 0.1,
                "{}: {}",
                o.label,
                o.top_speed
            );
        }
        assert!(preset.top_speed > 4.5, "the preset's 5 m/s: {}", preset.top_speed);
        assert!(short.best > preset.best + 1.0, "N = 15: {} against {}", short.best, preset.best);
        assert!(wide.per_lap > preset.per_lap, "R_c 0.05: {} incidents a lap", wide.per_lap);
        let digests: HashSet<String> = outcomes
            .iter()
            .map(|o| results(&out.join("tune").join(&o.label))["digest"].to_string())
            .collect();
        assert_eq!(digests.len(), 5);
    }
    // The keys rank differently here: a ranking that ignored --by would fail one of them.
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
