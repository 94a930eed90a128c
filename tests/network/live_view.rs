//! The live view (`pitwall view`, `pitwall race --view`) over real processes on loopback
//! (release mode: `cargo test --release --test network live_view`): a server, agents and a
//! view, each on a free port, multicast scouting off; the view's stream read by a plain
//! HTTP/1.0 client. Every wait is bounded; readiness comes from the processes' lines and the
//! stream's messages, never from sleeping. Then pacing: a paced race is the same race. And the
//! browser: the page during a paced race with lidar in headless Chromium
//! (`tests/browser/live.mjs`), which draws a chosen car's scans.

use std::io::{BufRead, BufReader, Read, Write};
use std::net::TcpStream;
use std::path::{Path, PathBuf};
use std::sync::mpsc::{self, Receiver};
use std::time::{Duration, Instant};

use pitwall::net::{free_loopback_port, loopback_endpoint};
use serde_json::Value;

use crate::support::procs::{agent, json, scenario, server, strings, Proc, LIMIT};
use crate::support::{browser, shared};

const TWO: [(&str, &str); 2] = [("paper", "nmpc-paper.toml"), ("pp", "pure-pursuit.toml")];
/// One lap with an obstacle beside the line: a race of about 30 s of race time.
const KEYS: &str = "laps = 1\ntime_limit_s = 90\n\n[[obstacles]]\nx = 0.0\ny = 3.0\nradius = 0.5\n";

/// The port of the `live view: http://127.0.0.1:PORT/` line.
fn view_port(p: &Proc) -> u16 {
    let (_, line) =
        p.wait_line("the live view's URL", |l| l.starts_with("live view: http://127.0.0.1:"));
    let rest = line.trim_start_matches("live view: http://127.0.0.1:");
    rest.trim_end_matches('/').parse().unwrap_or_else(|_| panic!("a port in {line:?}"))
}

/// `GET path` over HTTP/1.0 (so the body is not chunked); the stream after the headers.
fn get(port: u16, path: &str) -> (String, BufReader<TcpStream>) {
    let mut s = TcpStream::connect(("127.0.0.1", port)).expect("connecting to the view");
    s.set_read_timeout(Some(LIMIT)).unwrap();
    write!(s, "GET {path} HTTP/1.0\r\nHost: 127.0.0.1\r\n\r\n").unwrap();
    let mut r = BufReader::new(s);
    let mut head = String::new();
    loop {
        let mut line = String::new();
        if r.read_line(&mut line).unwrap() == 0 || line == "\r\n" {
            return (head, r);
        }
        head += &line;
    }
}

/// The view's server-sent events, one JSON message each, as they come; the channel closes
/// when the view closes the stream.
fn stream(port: u16) -> Receiver<Value> {
    let (head, r) = get(port, "/stream");
    assert!(head.starts_with("HTTP/1.") && head.contains(" 200 "), "{head}");
    assert!(head.to_lowercase().contains("content-type: text/event-stream"), "{head}");
    let (tx, rx) = mpsc::channel();
    std::thread::spawn(move || {
        for line in r.lines().map_while(Result::ok) {
            if let Some(data) = line.strip_prefix("data: ") {
                let v: Value = serde_json::from_str(data).unwrap_or_else(|e| panic!("{e}: {data}"));
                if tx.send(v).is_err() {
                    return;
                }
            }
        }
    });
    rx
}

/// The next message, within the limit.
fn next(rx: &Receiver<Value>, what: &str) -> Value {
    rx.recv_timeout(LIMIT).unwrap_or_else(|e| panic!("no {what} within {LIMIT:?}: {e}"))
}

fn view(race: &str, connect: &str, extra: &[&str]) -> Proc {
    let mut args =
        strings(&["view", "--race", race, "--connect", connect, "--no-multicast-scouting"]);
    args.extend(strings(&["--view-port", "0"]));
    args.extend(strings(extra));
    Proc::spawn("view", &args)
}

#[test]
fn the_view_streams_the_track_cars_standings_and_finish_then_exits() {
    let _turn = shared();
    let tmp = tempfile::tempdir().unwrap();
    // The pure-pursuit car alone carries the lidar: its scans ride on the ticks.
    let keys = format!("{KEYS}[sensors.lidar]\n");
    let path = scenario(tmp.path(), "watched", &keys, &TWO);
    let text = std::fs::read_to_string(&path).unwrap();
    let text = text.replace("id = \"paper\"\n", "id = \"paper\"\nlidar = false\n");
    std::fs::write(&path, text).unwrap();
    let endpoint = loopback_endpoint(free_loopback_port().unwrap());
    let mut srv = server(&path, "watched", &tmp.path().join("run"), &endpoint, &[]);
    let mut v = view("watched", &endpoint, &["--linger-s", "1"]);
    let port = view_port(&v);

    let (head, mut page) = get(port, "/");
    let mut html = String::new();
    page.read_to_string(&mut html).unwrap();
    assert!(head.contains("text/html"), "{head}");
    assert!(html.contains("<svg") && html.contains("EventSource"), "the page draws and streams");
    assert!(!html.contains("src=\"http") && !html.contains("href=\"http"), "self-contained");

    // The info comes first. The agents start once it is here, and the server waits for them,
    // so the view sees the race from its first tick.
    let rx = stream(port);
    let info = next(&rx, "info");
    assert_eq!(info["type"], "info", "{info}");
    assert_eq!(info["race"], "watched");
    for side in ["centre", "left", "right"] {
        assert!(info["track"][side].as_array().unwrap().len() > 100, "{side}");
    }
    assert_eq!(info["obstacles"][0]["radius"], 0.5);
    let lidar: Vec<&Value> = info["cars"].as_array().unwrap().iter().map(|c| &c["lidar"]).collect();
    assert_eq!(lidar, [&Value::Bool(false), &Value::Bool(true)], "{info}");
    let mut agents: Vec<Proc> =
        TWO.iter().map(|(car, profile)| agent("watched", car, profile, &endpoint, &[])).collect();
    let started = Instant::now();

    let (mut ticks, mut standings, mut events) = (Vec::new(), Vec::new(), Vec::new());
    let over = loop {
        let m = next(&rx, "over message");
        match m["type"].as_str().unwrap() {
            "tick" => ticks.push(m),
            "standings" => standings.push(m),
            "event" => events.push(m),
            "over" => break m,
            other => panic!("a message of type {other}: {m}"),
        }
    };
    assert_eq!(over["reason"], "no_car_running", "{over}");
    // The lidar car's scans: thinned, placed, newer each time, at most ten a second.
    let scans: Vec<&Value> = ticks.iter().filter_map(|t| t.get("scans")).collect();
    let wall = started.elapsed().as_secs_f64();
    // At least a few: a lockstep race on a quiet machine can be over in half a second.
    assert!(scans.len() >= 3, "{} scans in {wall:.1} s", scans.len());
    assert!(scans.len() as f64 <= 10.0 * wall + 2.0, "{} scans in {wall:.1} s", scans.len());
    assert!(scans.iter().all(|s| s.get("paper").is_none()), "a car without a lidar scans not");
    let pp: Vec<&Value> = scans.iter().map(|s| &s["pp"]).collect();
    assert!(pp.iter().all(|s| s["r"].as_array().map(Vec::len) == Some(120)), "{:?}", pp[0]);
    assert!(pp.iter().all(|s| s["pose"].as_array().map(Vec::len) == Some(3)), "{:?}", pp[0]);
    assert!(
        pp.windows(2).all(|w| w[0]["tick"].as_u64() < w[1]["tick"].as_u64()),
        "newer each time"
    );
    assert!(events.iter().any(|e| e["kind"] == "finished"), "{events:?}");
    assert!(events.iter().any(|e| e["kind"] == "lap_completed"), "{events:?}");
    assert!(ticks.len() >= 5, "{} ticks", ticks.len());
    let at = |t: &Value| [t["cars"][0]["x"].as_f64().unwrap(), t["cars"][0]["y"].as_f64().unwrap()];
    let (first, last) = (at(&ticks[0]), at(&ticks[ticks.len() / 2]));
    assert!(
        (first[0] - last[0]).hypot(first[1] - last[1]) > 1.0,
        "the car moved: {first:?} {last:?}"
    );
    assert!(
        ticks.windows(2).all(|w| w[0]["tick"].as_u64() < w[1]["tick"].as_u64()),
        "ticks in order"
    );
    let board = &standings.last().expect("standings")["data"]["leaderboard"];
    assert_eq!(board.as_array().map(Vec::len), Some(2), "{board}");

    // The final standings follow the end; then the stream ends and the view exits.
    let rest: Vec<Value> = rx.iter().collect();
    assert!(
        rest.iter().any(|m| m["type"] == "standings" && m["data"]["over"] == "no_car_running"),
        "{rest:?}"
    );
    let status = v.exit();
    assert!(status.success(), "view exited with {status}:\n{}", v.log());
    assert!(v.log().contains("race watched: over"), "{}", v.log());
    srv.succeeds();
    for a in &mut agents {
        a.succeeds();
    }
}

#[test]
fn an_unknown_race_is_named_with_the_endpoint_after_the_timeout() {
    let _turn = shared();
    let tmp = tempfile::tempdir().unwrap();
    let path = scenario(tmp.path(), "real", KEYS, &TWO);
    let endpoint = loopback_endpoint(free_loopback_port().unwrap());
    let _srv = server(&path, "real", &tmp.path().join("run"), &endpoint, &[]);
    let mut v = view("nope", &endpoint, &["--connect-timeout-s", "1"]);
    let status = v.exit();
    let log = v.log();
    assert!(!status.success(), "{log}");
    assert!(log.contains("no race nope answered at") && log.contains(&endpoint), "{log}");
}

#[test]
fn a_port_in_use_is_named() {
    let _turn = shared();
    let taken = std::net::TcpListener::bind(("127.0.0.1", 0)).unwrap();
    let port = taken.local_addr().unwrap().port().to_string();
    let mut v = Proc::spawn(
        "view",
        &strings(&["view", "--race", "r", "--connect", "tcp/127.0.0.1:9", "--view-port", &port]),
    );
    let status = v.exit();
    let log = v.log();
    assert!(!status.success(), "{log}");
    assert!(log.contains(&format!("127.0.0.1:{port}")) && log.contains("--view-port"), "{log}");
}

/// `results.json` without what the wall clock decides (solve times, measured by the agents).
fn race_bytes(run: &Path) -> Value {
    fn strip(v: &mut Value) {
        match v {
            Value::Object(m) => {
                m.remove("solve_ms");
                m.values_mut().for_each(strip);
            }
            Value::Array(a) => a.iter_mut().for_each(strip),
            _ => {}
        }
    }
    let mut v = json(&run.join("results.json"));
    strip(&mut v);
    v
}

#[test]
fn a_paced_race_is_the_same_race() {
    let _turn = shared();
    let tmp = tempfile::tempdir().unwrap();
    let path = scenario(tmp.path(), "paced", KEYS, &TWO);
    let run = |name: &str, extra: &[&str]| -> (PathBuf, Duration) {
        let out = tmp.path().join(name);
        let mut args = strings(&[
            "race",
            &path.display().to_string(),
            "--no-db",
            "--out",
            &out.display().to_string(),
        ]);
        args.extend(strings(extra));
        let started = Instant::now();
        Proc::spawn(&format!("race {name}"), &args).succeeds();
        (out, started.elapsed())
    };
    let (fast, _) = run("unpaced", &[]);
    let pace = 8.0;
    let (paced, wall) = run("paced", &["--pace", "8"]);
    let (a, b) = (race_bytes(&fast), race_bytes(&paced));
    assert_eq!(a["digest"], b["digest"], "pacing changed the race");
    assert_eq!(a, b, "pacing changed results.json");
    // The one thing pacing does: race time does not run ahead of the wall clock by more than
    // the pace (a lower bound, which sleeping guarantees).
    let race_s = a["time_s"].as_f64().unwrap();
    assert!(wall.as_secs_f64() >= race_s / pace, "{race_s} s of race in {wall:?} at pace {pace}");
}

#[test]
fn the_live_page_draws_a_paced_race_in_chromium() {
    let _turn = shared();
    let Some(browser_dir) = browser::browser_dir() else { return };
    let tmp = tempfile::tempdir().unwrap();
    // Both cars with the default lidar: the page draws a chosen car's scans.
    let path = scenario(tmp.path(), "live", &format!("{KEYS}[sensors.lidar]\n"), &TWO);
    let out = tmp.path().join("run");
    let args = strings(&[
        "race",
        &path.display().to_string(),
        "--no-db",
        "--view",
        "--view-port",
        "0",
        "--pace",
        "3",
    ]);
    let mut race = Proc::spawn(
        "race --view",
        &[args, strings(&["--out", &out.display().to_string()])].concat(),
    );
    let port = view_port(&race);

    // Into target/report-screenshots/, beside the report's.
    let shots = Path::new(env!("CARGO_TARGET_TMPDIR")).parent().unwrap().join("report-screenshots");
    std::fs::create_dir_all(&shots).unwrap();
    let url = format!("http://127.0.0.1:{port}/");
    // pp laps slower than paper and so scans to the race's end: the page, up a few seconds
    // into the race, still gets its scans.
    let args = [url.as_ref(), shots.as_os_str(), "pp".as_ref()];
    let output = browser::node(&browser_dir, "live.mjs", &args, LIMIT + LIMIT / 2);
    let (stdout, stderr) =
        (String::from_utf8_lossy(&output.stdout), String::from_utf8_lossy(&output.stderr));
    assert!(output.status.success(), "live.mjs failed:\n{stdout}\n{stderr}\nrace:\n{}", race.log());
    let summary: Value = serde_json::from_str(stdout.lines().last().unwrap_or(""))
        .expect("live.mjs prints its summary");
    assert_ne!(summary["car"]["before"], summary["car"]["moved"], "{summary}");
    assert_eq!(summary["rows"], 2, "{summary}");
    assert_eq!(summary["scan"]["options"], serde_json::json!(["off", "paper", "pp"]), "{summary}");
    assert_eq!(summary["scan"]["car"], "pp", "{summary}");
    assert!(summary["scan"]["points"].as_u64().unwrap_or(0) > 10, "{summary}");
    assert_eq!(summary["errors"].as_array().map(Vec::len), Some(0), "{summary}");
    race.succeeds();
    assert!(out.join("results.json").is_file());
    eprintln!("screenshots in {}", shots.display());
}
