//! Child `pitwall` processes for the race, fault and wire tests: stderr read line by line with the
//! instant each line arrived (the tests measure wall time from those), kept for failure
//! messages; killed when dropped, so that a failing test leaves no process behind. Every wait
//! is bounded; readiness comes from the processes' own lines, never from sleeping.

use std::io::{BufRead, BufReader, Read};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::sync::mpsc::{self, Receiver, RecvTimeoutError};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// Generous: each race takes seconds, but the test binary shares 2 cores with others.
pub const LIMIT: Duration = Duration::from_secs(120);

pub fn repo(rel: &str) -> String {
    Path::new(env!("CARGO_MANIFEST_DIR")).join(rel).display().to_string()
}

pub fn strings(args: &[&str]) -> Vec<String> {
    args.iter().map(|s| s.to_string()).collect()
}

/// `pitwall race SCENARIO --out OUT --no-db` and `extra`: a race over loopback (an agent
/// process per car unless `extra` says otherwise) that leaves the results database alone.
pub fn race_args(scenario: &Path, out: &Path, extra: &[&str]) -> Vec<String> {
    let (scenario, out) = (scenario.display().to_string(), out.display().to_string());
    let mut args = strings(&["race", &scenario, "--out", &out, "--no-db"]);
    args.extend(strings(extra));
    args
}

/// A scenario on the paper's track 1 written into `dir`, with absolute paths to the repo's
/// track and profiles; `cars` are `(id, profile file under agents/)`.
pub fn scenario(dir: &Path, name: &str, keys: &str, cars: &[(&str, &str)]) -> PathBuf {
    let mut text = format!(
        "name = \"{name}\"\ntrack = {:?}\nseed = 7\n{keys}\n",
        repo("tracks/paper-track1.csv")
    );
    for (id, profile) in cars {
        text += &format!(
            "\n[[cars]]\nid = \"{id}\"\nprofile = {:?}\n",
            repo(&format!("agents/{profile}"))
        );
    }
    let path = dir.join(format!("{name}.toml"));
    std::fs::write(&path, text).expect("writing the scenario");
    path
}

pub struct Proc {
    pub name: String,
    pub child: Child,
    lines: Receiver<(Instant, String)>,
    log: Arc<Mutex<String>>,
    stdout: Option<std::thread::JoinHandle<String>>,
    exited: Option<ExitStatus>,
}

impl Drop for Proc {
    fn drop(&mut self) {
        if self.exited.is_none() {
            let _ = self.child.kill();
            let _ = self.child.wait();
        }
    }
}

/// SIGKILLs every process of the process group `pgid` (with `kill(1)`: no libc needed).
pub fn kill_group(pgid: u32) {
    let _ = Command::new("kill")
        .args(["-KILL", "--", &format!("-{pgid}")])
        .stderr(Stdio::null())
        .status();
}

impl Proc {
    /// Starts the binary with `args`. A `race` or `sweep` must say where its results go
    /// (`--db` or `--no-db`): a test never writes to the user's results database.
    pub fn spawn(name: &str, args: &[String]) -> Proc {
        Proc::spawn_in(name, None, args)
    }

    /// [`Proc::spawn`] inside the network namespace `netns` (`ip netns exec`), when given.
    pub fn spawn_in(name: &str, netns: Option<&str>, args: &[String]) -> Proc {
        let records = matches!(args.first().map(String::as_str), Some("race" | "sweep"));
        assert!(
            !records || args.iter().any(|a| a == "--db" || a == "--no-db"),
            "{name}: pass --db or --no-db, so that the test leaves runs/pitwall.sqlite alone"
        );
        let exe = env!("CARGO_BIN_EXE_pitwall");
        let mut command = match netns {
            Some(ns) => {
                let mut c = Command::new("ip");
                c.args(["netns", "exec", ns, exe]);
                c
            }
            None => Command::new(exe),
        };
        let mut child = command
            .args(args)
            .env("NO_COLOR", "1")
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap_or_else(|e| panic!("starting {name}: {e}"));
        let (tx, lines) = mpsc::channel();
        let log = Arc::new(Mutex::new(String::new()));
        let (err, l) = (child.stderr.take().expect("piped stderr"), log.clone());
        std::thread::spawn(move || {
            for line in BufReader::new(err).lines().map_while(Result::ok) {
                l.lock().unwrap().push_str(&(line.clone() + "\n"));
                let _ = tx.send((Instant::now(), line));
            }
        });
        let mut out = child.stdout.take().expect("piped stdout");
        let stdout = Some(std::thread::spawn(move || {
            let mut s = String::new();
            let _ = out.read_to_string(&mut s);
            s
        }));
        Proc { name: name.to_owned(), child, lines, log, stdout, exited: None }
    }

    pub fn pid(&self) -> u32 {
        self.child.id()
    }

    /// Sends `signal` (`KILL`, `STOP`, `CONT`, `TERM`) with `kill(1)`: no libc needed.
    pub fn signal(&self, signal: &str) {
        let status = Command::new("kill")
            .args([format!("-{signal}"), self.pid().to_string()])
            .status()
            .expect("running kill");
        assert!(status.success(), "kill -{signal} {} ({}) failed", self.pid(), self.name);
    }

    pub fn stdout(&mut self) -> String {
        self.stdout.take().and_then(|t| t.join().ok()).unwrap_or_default()
    }

    pub fn log(&self) -> String {
        self.log.lock().unwrap().clone()
    }

    /// Waits up to `limit` for a stderr line that satisfies `pred`: when it arrived, and the
    /// line.
    pub fn wait_line_within(
        &self,
        what: &str,
        limit: Duration,
        pred: impl Fn(&str) -> bool,
    ) -> (Instant, String) {
        let deadline = Instant::now() + limit;
        loop {
            let left = deadline.saturating_duration_since(Instant::now());
            match self.lines.recv_timeout(left) {
                Ok((t, line)) if pred(&line) => return (t, line),
                Ok(_) => continue,
                Err(RecvTimeoutError::Timeout) => {
                    panic!("{}: no {what} within {limit:?}; stderr:\n{}", self.name, self.log())
                }
                Err(RecvTimeoutError::Disconnected) => {
                    panic!("{}: exited before {what}; stderr:\n{}", self.name, self.log())
                }
            }
        }
    }

    pub fn wait_line(&self, what: &str, pred: impl Fn(&str) -> bool) -> (Instant, String) {
        self.wait_line_within(what, LIMIT, pred)
    }

    /// Waits up to `limit` for the process to exit (its stderr closing is the signal).
    pub fn exit_within(&mut self, limit: Duration) -> ExitStatus {
        if let Some(s) = self.exited {
            return s;
        }
        let deadline = Instant::now() + limit;
        loop {
            let left = deadline.saturating_duration_since(Instant::now());
            match self.lines.recv_timeout(left) {
                Ok(_) => continue,
                Err(RecvTimeoutError::Disconnected) => break,
                Err(RecvTimeoutError::Timeout) => {
                    panic!("{}: did not exit within {limit:?}; stderr:\n{}", self.name, self.log())
                }
            }
        }
        let status = self.child.wait().expect("reaping the process");
        self.exited = Some(status);
        status
    }

    pub fn exit(&mut self) -> ExitStatus {
        self.exit_within(LIMIT)
    }

    pub fn succeeds(&mut self) {
        let status = self.exit();
        assert!(status.success(), "{} exited with {status}; stderr:\n{}", self.name, self.log());
    }

    /// Reaps a process this test killed.
    pub fn reap(&mut self) -> ExitStatus {
        let status = self.child.wait().expect("reaping the process");
        self.exited = Some(status);
        status
    }
}

/// `pitwall server` on `endpoint`, once it says it is ready.
pub fn server(scenario: &Path, race: &str, out: &Path, endpoint: &str, extra: &[&str]) -> Proc {
    server_on(scenario, race, out, &[endpoint], extra)
}

/// `pitwall server` listening on every one of `endpoints`, once it says it is ready.
pub fn server_on(
    scenario: &Path,
    race: &str,
    out: &Path,
    endpoints: &[&str],
    extra: &[&str],
) -> Proc {
    let mut args = strings(&["server", &scenario.display().to_string(), "--race-id", race]);
    args.extend(strings(&["--out", &out.display().to_string(), "--no-multicast-scouting"]));
    for endpoint in endpoints {
        args.extend(strings(&["--listen", endpoint]));
    }
    args.extend(strings(extra));
    let p = Proc::spawn("server", &args);
    p.wait_line("ready line", |l| pitwall::server::launch::is_ready_line(l, race));
    p
}

pub fn agent(race: &str, car: &str, profile: &str, connect: &str, extra: &[&str]) -> Proc {
    let mut args = strings(&["agent", "--race", race, "--car", car, "--profile"]);
    args.extend(strings(&[&repo(&format!("agents/{profile}")), "--connect", connect]));
    args.extend(strings(&["--no-multicast-scouting"]));
    args.extend(strings(extra));
    Proc::spawn(&format!("agent {car}"), &args)
}

pub fn json(path: &Path) -> serde_json::Value {
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    serde_json::from_str(&text).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

/// The leaderboard entry of car `id` in a `results.json`.
pub fn standing<'a>(results: &'a serde_json::Value, id: &str) -> &'a serde_json::Value {
    results["leaderboard"]
        .as_array()
        .expect("a leaderboard")
        .iter()
        .find(|s| s["car"] == id)
        .unwrap_or_else(|| panic!("no {id}: {results}"))
}

/// Every line of a run folder's `events.jsonl`.
pub fn events(run: &Path) -> Vec<serde_json::Value> {
    let text = std::fs::read_to_string(run.join("events.jsonl")).expect("events.jsonl");
    text.lines().map(|l| serde_json::from_str(l).expect("an event line")).collect()
}
