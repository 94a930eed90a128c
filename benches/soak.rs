//! The soak: 16 cars, lockstep, 20 minutes of race time over Zenoh on loopback. Is memory
//! flat, and does the race slow down?
//!
//! A `pitwall server` child process (so that its RSS is the server's alone, not this bench's)
//! and one `pitwall agent` process per car, every car on the `nmpc-paper` profile, contact
//! `ghost`, on the paper's track 1, for [`RACE_S`] s of race time (`PITWALL_SOAK_RACE_S`
//! shortens it for a quick check). The server's progress lines (every 5 s of race time) mark
//! the windows: at the end of each [`WINDOW_S`] of race time (`PITWALL_SOAK_WINDOW_S`) the
//! bench reads VmRSS from `/proc/<pid>/status` and the CPU time from `/proc/<pid>/stat` for
//! the server and every agent, and the wall time, which gives the window's rate (simulated s
//! per wall s) and CPU time per tick.
//!
//! Printed: one row per window, then the memory of the first and the last window compared,
//! the speed of the first three windows against the last three (medians: rate and CPU time per
//! tick, which the machine's other load barely moves), and a verdict line. Run: `cargo bench --bench soak`
//! (about 20 minutes of race time take several wall minutes; it loads every core).

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant};

use pitwall::net::{free_loopback_port, loopback_endpoint};

#[path = "support/mod.rs"]
mod support;
use support::{env_f64, repo};

const RACE_S: f64 = 1200.0;
const WINDOW_S: f64 = 60.0;
const CARS: usize = 16;
/// The scenario's tick (the default Ts).
const TS: f64 = 0.033;
/// What "flat" and "no slowdown" allow between the first and the last window.
const RSS_GROWTH_OK: f64 = 1.10;
const RATE_DROP_OK: f64 = 0.90;

/// A race that runs to its time limit: more laps than anyone drives in it.
fn write_scenario(dir: &Path, race_s: f64) -> PathBuf {
    let keys = format!("ts = {TS}\nlaps = 1000\ntime_limit_s = {race_s}");
    support::ghost_field(
        dir,
        "soak",
        "tracks/paper-track1.csv",
        CARS,
        &keys,
        "stuck_after_s = 1000000\n",
    )
}

/// The 1-minute load average: the rate depends on what else the machine runs.
fn loadavg() -> f64 {
    let text = std::fs::read_to_string("/proc/loadavg").unwrap_or_default();
    text.split_whitespace().next().and_then(|v| v.parse().ok()).unwrap_or(f64::NAN)
}

/// VmRSS of `pid` in MiB, or 0 once the process is gone.
fn rss_mib(pid: u32) -> f64 {
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).unwrap_or_default();
    status
        .lines()
        .find_map(|l| l.strip_prefix("VmRSS:"))
        .and_then(|v| v.trim().trim_end_matches("kB").trim().parse::<f64>().ok())
        .map_or(0.0, |kb| kb / 1024.0)
}

/// CPU time (user + system, all threads) of `pid` in seconds, from `/proc/<pid>/stat` (in
/// USER_HZ = 100 ticks a second), or 0 once the process is gone.
fn cpu_s(pid: u32) -> f64 {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).unwrap_or_default();
    // The command name (field 2) may hold spaces: count from the ')' that ends it.
    let rest = stat.rsplit_once(')').map_or("", |(_, r)| r);
    let f: Vec<f64> = rest.split_whitespace().map(|v| v.parse().unwrap_or(0.0)).collect();
    // utime and stime are fields 14 and 15 of stat, 12 and 13 after the ')'.
    (f.get(11).unwrap_or(&0.0) + f.get(12).unwrap_or(&0.0)) / 100.0
}

/// The median of `xs` (NaN for none).
fn median(mut xs: Vec<f64>) -> f64 {
    xs.sort_by(f64::total_cmp);
    match xs.len() {
        0 => f64::NAN,
        n if n % 2 == 1 => xs[n / 2],
        n => 0.5 * (xs[n / 2 - 1] + xs[n / 2]),
    }
}

/// The race time of a server progress line `[  65.0 s] leader ...`.
fn progress_t(line: &str) -> Option<f64> {
    let inner = line.strip_prefix('[')?.split_once(" s]")?.0;
    inner.trim().parse().ok()
}

/// Kills the children if the bench panics.
struct Children(Vec<Child>);

impl Drop for Children {
    fn drop(&mut self) {
        for c in &mut self.0 {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

struct Window {
    t_end: f64,
    wall_s: f64,
    rate: f64,
    server_mib: f64,
    agents_mib: f64,
    agent_max_mib: f64,
    /// CPU time per tick over the window (µs): the server's, and the agents' per car.
    server_us: f64,
    agent_us: f64,
}

fn main() {
    let race_s = env_f64("PITWALL_SOAK_RACE_S", RACE_S);
    let window_s = env_f64("PITWALL_SOAK_WINDOW_S", WINDOW_S).min(race_s);
    let tmp = tempfile::tempdir().expect("a temporary folder");
    let scenario = write_scenario(tmp.path(), race_s);
    let endpoint = loopback_endpoint(free_loopback_port().expect("a free port"));
    let exe = env!("CARGO_BIN_EXE_pitwall");
    let mut server = Command::new(exe)
        .args(["server", &scenario.display().to_string(), "--race-id", "soak", "--out"])
        .arg(tmp.path().join("run"))
        .args(["--listen", &endpoint, "--no-multicast-scouting"])
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .expect("starting the server");
    let (tx, lines) = mpsc::channel::<(Instant, String)>();
    let err = server.stderr.take().expect("piped stderr");
    std::thread::spawn(move || {
        for line in BufReader::new(err).lines().map_while(Result::ok) {
            let _ = tx.send((Instant::now(), line));
        }
    });
    let server_pid = server.id();
    let mut children = Children(vec![server]);
    let next = |what: &str| {
        lines
            .recv_timeout(Duration::from_secs(300))
            .unwrap_or_else(|_| panic!("no {what} from the server"))
    };
    while !next("ready line").1.contains(": ready on ") {}
    let mut agent_pids = Vec::new();
    for i in 0..CARS {
        let child = Command::new(exe)
            .args([
                "agent",
                "--race",
                "soak",
                "--car",
                &format!("car{i}"),
                "--profile",
                &repo("agents/nmpc-paper.toml"),
            ])
            .args(["--connect", &endpoint, "--no-multicast-scouting"])
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .expect("starting an agent");
        agent_pids.push(child.id());
        children.0.push(child);
    }
    let (mut mark, _) = loop {
        let (at, line) = next("start line");
        if line.contains("started with") {
            assert!(line.contains(&format!("started with {CARS} of {CARS}")), "{line}");
            break (at, line);
        }
    };
    println!("Soak: {CARS} nmpc-paper agents, lockstep over Zenoh (loopback), {race_s} s of race time, windows of {window_s} s");
    println!(
        "{:>9} {:>9} {:>10} {:>12} {:>13} {:>14} {:>11} {:>11}",
        "race (s)",
        "wall (s)",
        "sim s / s",
        "server MiB",
        "agents MiB",
        "max agent MiB",
        "server µs",
        "agent µs"
    );
    let (mut windows, mut t_mark, mut over) = (Vec::<Window>::new(), 0.0, false);
    let started = mark;
    let load_before = loadavg();
    // Memory and CPU as of the last progress line of a running race: the line that reports
    // the end comes after the agents left and the server began writing its results.
    let mut memory = (0.0, 0.0, 0.0);
    let cpu = || (cpu_s(server_pid), agent_pids.iter().map(|&p| cpu_s(p)).sum::<f64>());
    let (mut cpu_mark, mut cpu_now) = (cpu(), cpu());
    while !over {
        let (at, line) = next("progress line");
        let Some(t) = progress_t(&line) else { continue };
        over = line.ends_with("(over)");
        if !over {
            let agents: Vec<f64> = agent_pids.iter().map(|&p| rss_mib(p)).collect();
            let max = agents.iter().copied().fold(0.0, f64::max);
            memory = (rss_mib(server_pid), agents.iter().sum(), max);
            cpu_now = cpu();
        }
        if t + 1e-6 < t_mark + window_s && !over {
            continue;
        }
        let wall_s = at.duration_since(mark).as_secs_f64();
        let ticks = ((t - t_mark) / TS).max(1.0);
        let w = Window {
            t_end: t,
            wall_s,
            rate: (t - t_mark) / wall_s.max(1e-9),
            server_mib: memory.0,
            agents_mib: memory.1,
            agent_max_mib: memory.2,
            server_us: (cpu_now.0 - cpu_mark.0) / ticks * 1e6,
            agent_us: (cpu_now.1 - cpu_mark.1) / ticks / CARS as f64 * 1e6,
        };
        // A last sliver shorter than half a window says little about the rate: not a row.
        if !(over && t - t_mark < window_s / 2.0 && !windows.is_empty()) {
            println!(
                "{:>9.0} {:>9.2} {:>10.2} {:>12.1} {:>13.1} {:>14.1} {:>11.0} {:>11.0}",
                w.t_end,
                w.wall_s,
                w.rate,
                w.server_mib,
                w.agents_mib,
                w.agent_max_mib,
                w.server_us,
                w.agent_us
            );
            windows.push(w);
        }
        (mark, t_mark, cpu_mark) = (at, t, cpu_now);
    }
    let total = mark.duration_since(started).as_secs_f64();
    let status = children.0[0].wait().expect("waiting for the server");
    assert!(status.success(), "the server exited with {status}");
    for c in &mut children.0[1..] {
        let _ = c.wait();
    }
    let (first, last) = (&windows[0], &windows[windows.len() - 1]);
    println!();
    println!(
        "race time {t_mark:.0} s in {total:.1} s of wall time: {:.2} sim s / s overall",
        t_mark / total
    );
    let ratio = |a: f64, b: f64| if a > 0.0 { b / a } else { f64::NAN };
    let server_ratio = ratio(first.server_mib, last.server_mib);
    let agents_ratio = ratio(first.agents_mib, last.agents_mib);
    println!(
        "server RSS  {:>8.1} -> {:>8.1} MiB  ({server_ratio:.3}x, first window to last)",
        first.server_mib, last.server_mib
    );
    println!(
        "agents RSS  {:>8.1} -> {:>8.1} MiB  ({agents_ratio:.3}x, {CARS} processes)",
        first.agents_mib, last.agents_mib
    );
    // Speed: the median of the first three windows against that of the last three (one
    // window swings by ±10 % on a shared 2-core machine), as wall-clock rate and as CPU time
    // per tick (what a leak or a growing per-tick cost would show; others' load barely moves it).
    // Disjoint when there are two windows or more: a short run compares halves.
    let k = (windows.len() / 2).clamp(1, 3);
    let early = |f: fn(&Window) -> f64| median(windows[..k].iter().map(f).collect());
    let late = |f: fn(&Window) -> f64| median(windows[windows.len() - k..].iter().map(f).collect());
    let rates = (early(|w| w.rate), late(|w| w.rate));
    let server_cpu = (early(|w| w.server_us), late(|w| w.server_us));
    let agent_cpu = (early(|w| w.agent_us), late(|w| w.agent_us));
    let rate_ratio = ratio(rates.0, rates.1);
    let server_cpu_ratio = ratio(server_cpu.0, server_cpu.1);
    let agent_cpu_ratio = ratio(agent_cpu.0, agent_cpu.1);
    println!("medians of the first {k} windows against the last {k}:");
    println!("  rate        {:>8.2} -> {:>8.2} sim s / s  ({rate_ratio:.3}x)", rates.0, rates.1);
    println!(
        "  server CPU  {:>8.0} -> {:>8.0} µs / tick  ({server_cpu_ratio:.3}x)",
        server_cpu.0, server_cpu.1
    );
    println!(
        "  agent CPU   {:>8.0} -> {:>8.0} µs / tick / car  ({agent_cpu_ratio:.3}x)",
        agent_cpu.0, agent_cpu.1
    );
    // Growth per car per tick over the windows after the first (start-up excluded): 8 bytes
    // is one f64 kept per car per tick.
    if windows.len() >= 3 {
        let (a, b) = (&windows[1], &windows[windows.len() - 1]);
        let ticks = (b.t_end - a.t_end) / TS;
        let per = |x: f64, y: f64| (y - x) * 1024.0 * 1024.0 / (ticks * CARS as f64);
        println!(
            "growth after the first window: server {:+.1} B, agents {:+.1} B per car per tick",
            per(a.server_mib, b.server_mib),
            per(a.agents_mib, b.agents_mib)
        );
    }
    println!("load average (1 min) {load_before:.1} at the start, {:.1} at the end (2 cores; others' work counts)", loadavg());
    let flat = server_ratio <= RSS_GROWTH_OK && agents_ratio <= RSS_GROWTH_OK;
    let steady = rate_ratio >= RATE_DROP_OK
        && server_cpu_ratio <= 1.0 / RATE_DROP_OK
        && agent_cpu_ratio <= 1.0 / RATE_DROP_OK;
    println!(
        "verdict: memory {} (limit {RSS_GROWTH_OK}x), speed {} (limits: rate {RATE_DROP_OK}x, CPU per tick {:.2}x)",
        if flat { "flat" } else { "GROWS" },
        if steady { "steady" } else { "SLOWS DOWN" },
        1.0 / RATE_DROP_OK
    );
}
