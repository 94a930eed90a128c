//! The race report and the results database, end to end (release mode: `cargo test --release`):
//! the report of a real race in process has every figure; every number its tables print (the
//! leaderboard with its penalties and gaps, the lap times, the incidents, Table III) is the
//! run's `results.json` or `telemetry.csv` to the printed precision; the database ranks two races' variants
//! and lists them; a race killed mid-way (SIGKILL, in process or its server) is reported and
//! recorded as aborted from what its logs hold; broken run folders are named. Every wait is
//! bounded and waits for a line or an exit, never for a fixed time.

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::sync::mpsc::{self, Receiver, RecvTimeoutError};
use std::time::{Duration, Instant};

use pitwall::db::{Db, Filter, RankBy};
use pitwall::race::{read_run, run_in_process};
use pitwall::report::{html, FIGURE_KINDS};
use pitwall::scenario::{parse_scenario, Scenario};

use crate::support::shared;

mod numbers;

/// Longest any process of these tests may take to reach a point or to exit.
const LIMIT: Duration = Duration::from_secs(240);

fn root() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

/// A shipped scenario, its laps and time limit changed when given.
fn scenario(name: &str, laps: Option<u32>) -> Scenario {
    let path = root().join("scenarios").join(name);
    let mut text = std::fs::read_to_string(&path).expect("the scenario is shipped");
    if let Some(n) = laps {
        assert!(text.contains("\nlaps = 2\n"), "{name} races two laps");
        text = text.replace("\nlaps = 2\n", &format!("\nlaps = {n}\n"));
    }
    parse_scenario(&path, &text, |p: &Path| std::fs::read_to_string(p))
        .unwrap_or_else(|e| panic!("{e}"))
}

fn pitwall(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_pitwall"))
        .args(args)
        .current_dir(root())
        .stdin(Stdio::null())
        .output()
        .expect("pitwall runs")
}

fn s(p: &Path) -> &str {
    p.to_str().expect("a UTF-8 path")
}

#[test]
fn the_report_of_a_real_race_has_every_figure_and_table() {
    let _turn = shared();
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("run");
    let sc = scenario("paper-track1-obstacles.toml", None);
    let results = run_in_process(&sc, "report-test", &dir, |_| {}).unwrap();
    assert!(!results.aborted);
    for f in ["race.json", "track.csv"] {
        assert!(dir.join(f).is_file(), "the run folder has {f}");
    }

    let run = read_run(&dir).unwrap_or_else(|e| panic!("{e}"));
    assert!(!run.recovered && run.dropped.is_empty(), "{:?}", run.dropped);
    assert_eq!(run.cars.len(), 3);
    assert!(
        run.cars.iter().all(|c| c.len() as u64 == results.results.ticks),
        "one row per tick per car"
    );
    // Input bounds from each profile: the NMPC's box, pure pursuit's [0, 1] and the steering stop.
    let bounds: Vec<([f64; 2], [f64; 2])> =
        run.setup.cars.iter().map(|e| (e.u_min, e.u_max)).collect();
    let pi6 = std::f64::consts::FRAC_PI_6;
    assert!(bounds.iter().all(|&(lo, hi)| lo == [0.0, -pi6] && hi == [1.0, pi6]), "{bounds:?}");
    assert_eq!(run.setup.obstacles.len(), 2);

    let started = Instant::now();
    let page = html(&run);
    eprintln!("report of a 2-lap 3-car race: {} kB in {:?}", page.len() / 1000, started.elapsed());
    for kind in FIGURE_KINDS {
        assert!(page.contains(&format!("data-kind=\"{kind}\"")), "the report has a {kind} figure");
    }
    for id in ["leaderboard-table", "solve-table", "laps-table", "incidents-table", "entries-table"]
    {
        assert!(page.contains(&format!("id=\"{id}\"")), "the report has #{id}");
    }
    // One trajectory, inputs and histogram figure per car; an svg in each.
    for kind in ["trajectory", "inputs", "solve-histogram"] {
        assert_eq!(page.matches(&format!("data-kind=\"{kind}\" data-car=")).count(), 3, "{kind}");
    }
    assert!(page.matches("<svg").count() >= 3 * 3 + 3 + results.results.incidents.len().min(60));
    // Self-contained: nothing fetched, no script or style from elsewhere.
    for bad in ["<link", "src=\"http", "href=\"http", "@import", "url(http"] {
        assert!(!page.contains(bad), "the page loads something from outside: {bad}");
    }
    // The replay's data is JSON with every car and every tick of this race.
    let start =
        page.find("id=\"replay-data\">").expect("replay data") + "id=\"replay-data\">".len();
    let end = start + page[start..].find("</script>").unwrap();
    let data: serde_json::Value = serde_json::from_str(&page[start..end]).expect("replay JSON");
    assert_eq!(data["cars"].as_array().unwrap().len(), 3);
    assert!(data.get("scans").is_none(), "a race without lidar embeds no scans");
    let layer = ["id=\"replay-scan\"", "function pitwallScanLayer"];
    assert!(!layer.iter().any(|l| page.contains(l)), "and no scan control or layer");
    assert_eq!(
        data["frames"].as_u64(),
        Some(results.results.ticks),
        "a short race is replayed whole"
    );
    assert!(page.contains("Ts = 33 ms"), "the histograms mark Ts");
    assert!(
        page.contains("speed (m/s)") && page.contains("δ (rad)"),
        "axes are labelled with units"
    );
}

/// `scenarios/four-cars.toml` over two laps with time penalties for the car at fault in a
/// car–car contact (5 s a rear end, 2 s blocking): strict-n30 runs into the cars ahead of it,
/// and its penalties put it behind pure pursuit, which finished 16 s later. Its report has
/// every kind of row: penalties, gaps, faults, laps, incidents.
pub(crate) fn penalty_race() -> Scenario {
    let path = root().join("scenarios/four-cars.toml");
    let text = std::fs::read_to_string(&path).expect("the scenario is shipped");
    assert!(text.contains("\nlaps = 3\n") && text.contains("\n[rules]\n"));
    let text = text
        .replace("\nlaps = 3\n", "\nlaps = 2\n")
        .replace("\n[rules]\n", "\n[rules]\nrear_end_penalty_s = 5\nblocking_penalty_s = 2\n");
    parse_scenario(&path, &text, |p: &Path| std::fs::read_to_string(p))
        .unwrap_or_else(|e| panic!("{e}"))
}

/// A table of the page: its header cells, and the raw cells (`<td` to `</td>`, attributes
/// kept) of each body row.
#[test]
fn the_database_ranks_the_variants_of_two_races_and_lists_them() {
    let _turn = shared();
    let tmp = tempfile::tempdir().unwrap();
    let db_path = tmp.path().join("results.sqlite");
    let mut db = Db::open(&db_path).unwrap();
    assert_eq!(db.journal_mode().unwrap(), "wal");
    assert_eq!(db.schema_version().unwrap(), pitwall::db::SCHEMA_VERSION);
    for (name, id) in [("paper-track1.toml", "a"), ("paper-track1-obstacles.toml", "b")] {
        let dir = tmp.path().join(id);
        run_in_process(&scenario(name, Some(1)), id, &dir, |_| {}).unwrap();
        let r = db.record(&read_run(&dir).unwrap(), None).unwrap();
        assert_eq!((r.status, r.replaced), ("finished", false));
    }
    // Recording a folder again replaces it.
    let again = db.record(&read_run(&tmp.path().join("a")).unwrap(), None).unwrap();
    assert!(again.replaced);

    let board = db.leaderboard(&Filter::default(), RankBy::BestLap).unwrap();
    let order: Vec<&str> = board.iter().map(|v| v.profile.as_str()).collect();
    assert_eq!(order, ["nmpc-paper", "nmpc-strict", "pure-pursuit"], "{board:#?}");
    for v in &board {
        assert_eq!((v.races, v.entries, v.finishes, v.laps), (2, 2, 2, 2), "{v:?}");
        assert!(v.best_lap_s.unwrap() <= v.mean_lap_s.unwrap());
        assert!(v.mean_solve_ms.unwrap() > 0.0 && v.incidents_per_lap.is_some());
        assert_eq!(v.tuning_hash.len(), 8);
    }
    let by_solve = db.leaderboard(&Filter::default(), RankBy::Solve).unwrap();
    assert_eq!(by_solve[0].profile, "pure-pursuit", "pure pursuit solves fastest");

    let runs = db.runs(&Filter::default(), 10).unwrap();
    assert_eq!(runs.len(), 2);
    assert!(runs.iter().all(|r| r.status == "finished" && !r.recovered && r.cars == 3));
    let only = Filter { scenario: Some("paper-track1".into()), ..Filter::default() };
    assert_eq!(db.runs(&only, 10).unwrap().len(), 1);
    assert_eq!(db.leaderboard(&only, RankBy::BestLap).unwrap()[0].races, 1);
    drop(db);

    // The same through the command line.
    let out = pitwall(&["leaderboard", "--db", s(&db_path), "--track", "paper-track1", "--json"]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let rows: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(rows[0]["profile"], "nmpc-paper");
    let out = pitwall(&["runs", "--db", s(&db_path)]);
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success() && text.lines().count() == 3, "{text}");
    let out = pitwall(&["leaderboard", "--db", s(&db_path), "--profile", "pure-pursuit"]);
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(text.contains("pure-pursuit") && !text.contains("nmpc-paper"), "{text}");
}

/// A child whose stderr lines arrive on a channel; killed when dropped.
struct Proc {
    child: Option<Child>,
    pid: u32,
    lines: Receiver<String>,
}

impl Proc {
    fn spawn(args: &[&str]) -> Proc {
        let mut child = Command::new(env!("CARGO_BIN_EXE_pitwall"))
            .args(args)
            .current_dir(root())
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .expect("pitwall starts");
        let (tx, lines) = mpsc::channel();
        let err = child.stderr.take().unwrap();
        std::thread::spawn(move || {
            for line in BufReader::new(err).lines().map_while(Result::ok) {
                let _ = tx.send(line);
            }
        });
        Proc { pid: child.id(), child: Some(child), lines }
    }

    /// Waits for a progress line (`[   5.0 s] leader ...`): some ticks are in the logs.
    fn wait_progress(&self) {
        let deadline = Instant::now() + LIMIT;
        loop {
            match self.lines.recv_timeout(deadline.saturating_duration_since(Instant::now())) {
                Ok(l) if l.starts_with('[') && l.contains(" s] leader ") => return,
                Ok(_) => {}
                Err(RecvTimeoutError::Timeout) => panic!("no progress line within {LIMIT:?}"),
                Err(RecvTimeoutError::Disconnected) => panic!("pitwall exited before any progress"),
            }
        }
    }

    /// SIGKILL: no handler runs, nothing more is written.
    fn kill(&mut self) {
        self.child.as_mut().expect("running").kill().unwrap();
    }

    /// The exit status, within [`LIMIT`] (a waiting thread signals it).
    fn exit(&mut self) -> std::process::ExitStatus {
        let mut child = self.child.take().expect("not waited for yet");
        let (tx, rx) = mpsc::channel();
        std::thread::spawn(move || {
            let _ = tx.send(child.wait());
        });
        match rx.recv_timeout(LIMIT) {
            Ok(status) => status.unwrap(),
            Err(_) => {
                let _ = Command::new("kill").args(["-KILL", &self.pid.to_string()]).status();
                panic!("pitwall did not exit within {LIMIT:?}")
            }
        }
    }
}

impl Drop for Proc {
    fn drop(&mut self) {
        if let Some(mut c) = self.child.take() {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

/// After the race in `dir` was killed: `pitwall report` works, the page says aborted, and the
/// database has the race as aborted with the laps and incidents of its logs.
fn killed_race_is_reported_and_recorded(dir: &Path, db_path: &Path) {
    assert!(!dir.join("results.json").exists(), "a killed race writes no results");
    let out = pitwall(&["report", s(dir), "--db", s(db_path)]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    assert!(stderr.contains("rebuilt from the logs") && stderr.contains("recorded in"), "{stderr}");
    let page = std::fs::read_to_string(dir.join("report.html")).unwrap();
    assert!(page.contains("badge bad\">aborted"), "the report says aborted");
    for kind in FIGURE_KINDS.iter().filter(|k| **k != "incident-map") {
        assert!(page.contains(&format!("data-kind=\"{kind}\"")), "{kind}");
    }
    let db = Db::open(db_path).unwrap();
    let runs = db.runs(&Filter::default(), 10).unwrap();
    let run = runs
        .iter()
        .find(|r| Path::new(&r.run_dir).ends_with(dir.file_name().unwrap()))
        .expect("recorded");
    assert_eq!((run.status.as_str(), run.recovered, run.cars), ("aborted", true, 3), "{run:?}");
    assert!(run.time_s >= 4.0, "what the logs had (flushed every 30 ticks): {run:?}");
    let record = read_run(dir).unwrap();
    let laps: u32 = record.results.results.leaderboard.iter().map(|s| s.laps).sum();
    let board = db.leaderboard(&Filter::default(), RankBy::BestLap).unwrap();
    assert_eq!(board.iter().map(|v| v.laps).sum::<i64>(), i64::from(laps));
}

#[test]
fn a_race_killed_mid_way_is_reported_and_recorded_as_aborted() {
    let _turn = shared();
    let tmp = tempfile::tempdir().unwrap();
    let (dir, db) = (tmp.path().join("killed"), tmp.path().join("db.sqlite"));
    let scenario = root().join("scenarios/paper-track1-obstacles.toml");
    let mut race =
        Proc::spawn(&["race", s(&scenario), "--in-process", "--out", s(&dir), "--db", s(&db)]);
    race.wait_progress();
    race.kill(); // no results, no report
    assert!(!race.exit().success());
    // What a kill during a telemetry write leaves: a torn last row.
    let mut f = std::fs::OpenOptions::new().append(true).open(dir.join("telemetry.csv")).unwrap();
    std::io::Write::write_all(&mut f, b"99999,3299.967,pap").unwrap();
    drop(f);
    let record = read_run(&dir).unwrap();
    assert!(record.recovered && record.results.aborted);
    assert!(
        record.dropped.iter().any(|d| d.file == "telemetry.csv" && d.why.contains("torn")),
        "{:?}",
        record.dropped
    );
    killed_race_is_reported_and_recorded(&dir, &db);

    // The next race beside it finds nothing left to record (report did), and records itself.
    let next = tmp.path().join("next");
    let short = tmp.path().join("short.toml");
    let text = std::fs::read_to_string(root().join("scenarios/paper-track1.toml")).unwrap();
    let text = text
        .replace("\nlaps = 2\n", "\nlaps = 1\n")
        .replace("\"../", &format!("\"{}/", root().display()));
    std::fs::write(&short, text).unwrap();
    let out = pitwall(&["race", s(&short), "--in-process", "--out", s(&next), "--db", s(&db)]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert!(next.join("report.html").is_file());
    let runs = Db::open(&db).unwrap().runs(&Filter::default(), 10).unwrap();
    assert_eq!(runs.iter().map(|r| r.status.as_str()).collect::<Vec<_>>(), ["finished", "aborted"]);
}

/// Five networked races whose server is SIGKILLed, after 5, 10, ..., 25 s of race time: each
/// leaves a run folder that `pitwall race` (on its way out) and `pitwall report` turn into a
/// report and a record of an aborted race, with what the logs had.
#[test]
fn five_races_whose_server_is_killed_are_recorded_as_aborted() {
    let _turn = shared();
    if !cfg!(target_os = "linux") {
        eprintln!("skipped: finds the server child through /proc");
        return;
    }
    let tmp = tempfile::tempdir().unwrap();
    let scenario = root().join("scenarios/paper-track1-obstacles.toml");
    for k in 1..=5 {
        // Each race its own folder root and database, so that nothing sweeps up another's.
        let (dir, db) =
            (tmp.path().join(format!("{k}/net-{k}")), tmp.path().join(format!("db-{k}.sqlite")));
        let mut race = Proc::spawn(&["race", s(&scenario), "--out", s(&dir), "--db", s(&db)]);
        for _ in 0..k {
            race.wait_progress();
        }
        let server = children(race.pid)
            .into_iter()
            .find(|pid| cmdline(*pid).iter().any(|a| a == "server"))
            .expect("the race's server process");
        let status = Command::new("kill").args(["-KILL", &server.to_string()]).status().unwrap();
        assert!(status.success());
        assert!(!race.exit().success(), "a race whose server died fails");
        // `pitwall race` reported and recorded it on its way out.
        assert!(dir.join("report.html").is_file());
        let runs = Db::open(&db).unwrap().runs(&Filter::default(), 10).unwrap();
        assert_eq!(runs.len(), 1);
        let run = runs
            .iter()
            .find(|r| Path::new(&r.run_dir).ends_with(format!("net-{k}")))
            .expect("recorded");
        assert_eq!((run.status.as_str(), run.recovered), ("aborted", true));
        assert!(run.time_s >= 5.0 * k as f64 - 1.0, "killed after {k} progress lines: {run:?}");
        killed_race_is_reported_and_recorded(&dir, &db);
    }
}

/// The child processes of `pid` (every thread's, as tokio spawns from worker threads).
fn children(pid: u32) -> Vec<u32> {
    let Ok(tasks) = std::fs::read_dir(format!("/proc/{pid}/task")) else { return Vec::new() };
    tasks
        .filter_map(|t| std::fs::read_to_string(t.ok()?.path().join("children")).ok())
        .flat_map(|s| s.split_whitespace().filter_map(|p| p.parse().ok()).collect::<Vec<u32>>())
        .collect()
}

fn cmdline(pid: u32) -> Vec<String> {
    std::fs::read(format!("/proc/{pid}/cmdline"))
        .map(|b| b.split(|&c| c == 0).map(|a| String::from_utf8_lossy(a).into_owned()).collect())
        .unwrap_or_default()
}

#[test]
fn a_missing_or_broken_run_folder_is_named() {
    let _turn = shared();
    let tmp = tempfile::tempdir().unwrap();
    let missing = tmp.path().join("nope");
    let err = |dir: &PathBuf| {
        let out = pitwall(&["report", s(dir), "--no-db"]);
        assert!(!out.status.success());
        String::from_utf8_lossy(&out.stderr).into_owned()
    };
    assert!(err(&missing).contains(s(&missing)), "{}", err(&missing));

    let dir = tmp.path().join("run");
    run_in_process(&scenario("paper-track1.toml", Some(1)), "broken", &dir, |_| {}).unwrap();
    let telemetry = std::fs::read_to_string(dir.join("telemetry.csv")).unwrap();
    std::fs::write(dir.join("telemetry.csv"), telemetry.replacen("tick,t,", "tick,time,", 1))
        .unwrap();
    let e = err(&dir);
    assert!(e.contains("telemetry.csv") && e.contains("header"), "{e}");
    std::fs::remove_file(dir.join("race.json")).unwrap();
    let e = err(&dir);
    assert!(e.contains("race.json") && e.contains("missing"), "{e}");
}

#[test]
fn a_database_from_a_newer_pitwall_is_refused_untouched() {
    let _turn = shared();
    let tmp = tempfile::tempdir().unwrap();
    let path = tmp.path().join("sub/db.sqlite");
    drop(Db::open(&path).unwrap()); // creates the folder and the schema
    let conn = rusqlite::Connection::open(&path).unwrap();
    conn.execute("UPDATE schema_version SET version = 99", []).unwrap();
    drop(conn);
    let err = Db::open(&path).err().expect("refused").to_string();
    assert!(err.contains("db.sqlite") && err.contains("99") && err.contains("newer"), "{err}");
}
