//! The cost curve: 1 to 64 `nmpc-paper` cars (ghost contacts, blind to each other) on the
//! paper's track 2, whose grid of 64 slots (0.6 m apart, 38.4 m of its 108.5 m) lies on the
//! track, each field raced for 20 s of race time (`PITWALL_SCALE_RACE_S`):
//!
//! 1. in process on one thread (`race::run_in_process`): its CPU time is the compute, and
//!    `ideal` = that CPU time / the machine's cores;
//! 2. in process on one thread per core (`race::run_in_process_on`);
//! 3. networked, lockstep over Zenoh on loopback, the server in this process and the cars in
//!    `pitwall agent` processes: one process, and as many as the cores (at most one per car);
//!    the faster of the two is the field's networked figure.
//!
//! Printed per field: the real-time factor (race time / wall time) of each, the CPU per car per
//! tick, each wall time against `ideal`, and where the cores' time went (shares of cores ×
//! wall): `server` (the world's step, the session, encoding and checking messages: the
//! in-process race's CPU beside the solves, or the server's own threads), `agents` (the
//! controllers' solves, as the cars report them), `zenoh` (the server's Zenoh threads, and the
//! agent processes' CPU beside their solves: decoding, encoding, their Zenoh threads) and
//! `idle`. CPU times are read from `/proc` (Linux; 10 ms ticks a thread). Then the largest field
//! faster than real time in each layout, and how many cars one core holds at real time from
//! the CPU times (the solves' times are wall clock: a loaded machine stretches them, so
//! `server` reads low and `agents` high there). The plot (real-time factor against cars) is written as an SVG to
//! `PITWALL_SCALE_SVG` (default `target/scale.svg`).
//!
//! Run: `cargo bench --bench scale` (the whole curve, a few minutes on two cores);
//! `PITWALL_SCALE_CARS=16` for one field.

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};
use std::time::Instant;

use plotters::prelude::*;

use pitwall::net::{free_loopback_port, loopback_endpoint, NetArgs};
use pitwall::proto::RaceId;
use pitwall::race::{run_in_process, run_in_process_on, RaceResults};
use pitwall::scenario::{load_scenario, Scenario};
use pitwall::server::{self, ServerOptions};
use pitwall::sim::RaceStatus;

#[path = "support/mod.rs"]
mod support;

const SIZES: [usize; 7] = [1, 2, 4, 8, 16, 32, 64];
const RACE_S: f64 = 20.0;
const TRACK: &str = "tracks/paper-track2.csv";

/// CPU seconds of each thread of process `pid` (`self` for this one), by thread id, with
/// its name.
fn thread_cpu(pid: &str) -> HashMap<u32, (String, f64)> {
    let mut out = HashMap::new();
    let Ok(tasks) = std::fs::read_dir(format!("/proc/{pid}/task")) else { return out };
    for t in tasks.flatten() {
        let Ok(stat) = std::fs::read_to_string(t.path().join("stat")) else { continue };
        let (Some(open), Some(close)) = (stat.find('('), stat.rfind(')')) else { continue };
        let name = stat[open + 1..close].to_owned();
        let f: Vec<&str> = stat[close + 2..].split(' ').collect();
        // Fields 14 and 15 of stat (utime, stime), counted from the state (field 3).
        let ticks: f64 = f[11].parse::<f64>().unwrap_or(0.0) + f[12].parse::<f64>().unwrap_or(0.0);
        let tid = t.file_name().to_string_lossy().parse().unwrap_or(0);
        out.insert(tid, (name, ticks / 100.0));
    }
    out
}

/// CPU seconds of the threads of `after` since `before` (a thread new since counts whole),
/// split by `is_server` on the thread's id and name: (server, other).
fn split_cpu(
    before: &HashMap<u32, (String, f64)>,
    after: &HashMap<u32, (String, f64)>,
    is_server: impl Fn(u32, &str) -> bool,
) -> (f64, f64) {
    let (mut server, mut other) = (0.0, 0.0);
    for (tid, (name, cpu)) in after {
        let d = cpu - before.get(tid).map_or(0.0, |b| b.1);
        if is_server(*tid, name) {
            server += d;
        } else {
            other += d;
        }
    }
    (server, other)
}

fn process_cpu(pid: &str) -> f64 {
    thread_cpu(pid).values().map(|t| t.1).sum()
}

/// The solves' CPU: every car's mean solve time × the ticks it ran (the bench's cars run to the
/// time limit).
fn solve_s(r: &RaceResults) -> f64 {
    r.results.leaderboard.iter().map(|s| s.solve_ms.mean * 1e-3 * r.results.ticks as f64).sum()
}

fn check_field(r: &RaceResults, n: usize) {
    assert_eq!(r.results.leaderboard.len(), n);
    for s in &r.results.leaderboard {
        assert_eq!(s.status, RaceStatus::Running, "car {} stopped in the bench race", s.car);
    }
}

/// Where the cores' time went, as shares of cores × wall.
#[derive(Clone, Copy, Default)]
struct Shares {
    server: f64,
    agents: f64,
    zenoh: f64,
    idle: f64,
}

impl Shares {
    fn of(cores: usize, wall: f64, server: f64, agents: f64, zenoh: f64) -> Shares {
        let all = cores as f64 * wall;
        let idle = (all - server - agents - zenoh).max(0.0);
        Shares { server: server / all, agents: agents / all, zenoh: zenoh / all, idle: idle / all }
    }

    fn text(&self) -> String {
        let p = |x: f64| format!("{:.0}", 100.0 * x);
        format!("{}/{}/{}/{}", p(self.server), p(self.agents), p(self.zenoh), p(self.idle))
    }
}

/// One networked race: wall time of the race proper and its shares.
fn network_race(scenario: &Scenario, processes: usize, dir: &Path, cores: usize) -> (f64, Shares) {
    let n = scenario.cars.len();
    let port = free_loopback_port().expect("a free port");
    let endpoint = loopback_endpoint(port);
    let race = scenario.name.clone();
    let mut net = NetArgs::loopback_router(port);
    net.listen = vec![endpoint.clone()];
    let mut opts = ServerOptions::new(RaceId::new(race.clone()).unwrap(), dir.join("run"), net);
    let agents =
        support::agents_on_ready(&mut opts, race, endpoint, scenario.cars.clone(), processes);
    // At the start and at the end: the time, this process's threads, the agents' CPU.
    type Mark = (Instant, HashMap<u32, (String, f64)>, f64);
    let marks: Arc<Mutex<(Option<Mark>, Option<Mark>)>> = Arc::default();
    let mark = {
        let agents = agents.clone();
        move || {
            let pids: Vec<String> =
                agents.lock().unwrap().iter().map(|c| c.id().to_string()).collect();
            let cpu = pids.iter().map(|p| process_cpu(p)).sum();
            (Instant::now(), thread_cpu("self"), cpu)
        }
    };
    let (m, at) = (marks.clone(), mark.clone());
    opts.on_start = Some(Box::new(move |joined| {
        assert_eq!(joined, n, "every agent joined");
        m.lock().unwrap().0 = Some(at());
    }));
    let m = marks.clone();
    opts.progress = Some(Box::new(move |p| {
        if p.over {
            m.lock().unwrap().1.get_or_insert_with(&mark);
        }
    }));
    let rt = tokio::runtime::Builder::new_multi_thread()
        .thread_name("server")
        .enable_all()
        .build()
        .unwrap();
    let results = rt.block_on(server::run(scenario, opts, std::future::pending()));
    for mut child in agents.lock().unwrap().drain(..) {
        if results.is_err() {
            let _ = child.kill();
        }
        let _ = child.wait();
    }
    let results = results.expect("the race runs");
    check_field(&results, n);
    let (start, end) = std::mem::take(&mut *marks.lock().unwrap());
    let (t0, threads0, agents0) = start.expect("the race started");
    let (t1, threads1, agents1) = end.expect("the end was reported");
    let wall = (t1 - t0).as_secs_f64();
    let main = std::process::id();
    let (server_cpu, zenoh_server) =
        split_cpu(&threads0, &threads1, |tid, name| tid == main || name.starts_with("server"));
    let solves = solve_s(&results);
    let agent_other = (agents1 - agents0 - solves).max(0.0);
    (wall, Shares::of(cores, wall, server_cpu, solves, zenoh_server + agent_other))
}

/// One field's figures.
struct Row {
    cars: usize,
    race_s: f64,
    /// The control period (s).
    ts: f64,
    cpu_per_car_tick_ms: f64,
    serial_wall: f64,
    ideal: f64,
    parallel_wall: f64,
    parallel: Shares,
    net_wall: f64,
    net_processes: usize,
    net: Shares,
}

fn field(n: usize, dir: &Path, cores: usize) -> Row {
    let keys =
        format!("laps = 3\ntime_limit_s = {}", support::env_f64("PITWALL_SCALE_RACE_S", RACE_S));
    let name = format!("scale-{n}");
    let path = support::ghost_field(dir, &name, TRACK, n, &keys, "stuck_after_s = 1000000\n");
    let scenario = load_scenario(&path).expect("the bench scenario loads");

    let cpu0 = process_cpu("self");
    let t0 = Instant::now();
    let serial = run_in_process(&scenario, &name, &dir.join("serial"), |_| {}).unwrap();
    let serial_wall = t0.elapsed().as_secs_f64();
    let serial_cpu = process_cpu("self") - cpu0;
    check_field(&serial, n);
    let ticks = serial.results.ticks as f64;
    let race_s = serial.results.time_s;

    let cpu0 = process_cpu("self");
    let t0 = Instant::now();
    let par = run_in_process_on(&scenario, &name, &dir.join("parallel"), cores, |_| {}).unwrap();
    let parallel_wall = t0.elapsed().as_secs_f64();
    let parallel_cpu = process_cpu("self") - cpu0;
    check_field(&par, n);
    assert_eq!(par.results.digest, serial.results.digest, "{n} cars: threads change the race");
    let solves = solve_s(&par);
    let parallel = Shares::of(cores, parallel_wall, (parallel_cpu - solves).max(0.0), solves, 0.0);

    let mut layouts = vec![1, n.min(cores)];
    layouts.dedup();
    let (net_processes, (net_wall, net)) = layouts
        .into_iter()
        .map(|k| (k, network_race(&scenario, k, &dir.join(format!("net-{k}")), cores)))
        .min_by(|a, b| a.1 .0.total_cmp(&b.1 .0))
        .expect("a layout");

    let per = n as f64 * ticks;
    Row {
        cars: n,
        race_s,
        ts: scenario.ts,
        cpu_per_car_tick_ms: serial_cpu * 1e3 / per,
        serial_wall,
        ideal: serial_cpu / cores as f64,
        parallel_wall,
        parallel,
        net_wall,
        net_processes,
        net,
    }
}

/// One layout's wall time of a field.
type WallOf = Box<dyn Fn(&Row) -> f64>;

fn plot(rows: &[Row], cores: usize, path: &Path) {
    if let Some(dir) = path.parent() {
        let _ = std::fs::create_dir_all(dir);
    }
    let root = SVGBackend::new(path, (720, 460)).into_drawing_area();
    root.fill(&WHITE).unwrap();
    let top = rows.iter().map(|r| r.race_s / r.parallel_wall.min(r.net_wall)).fold(1.0, f64::max);
    let low = rows.iter().map(|r| r.race_s / r.serial_wall).fold(1.0, f64::min);
    let mut chart = ChartBuilder::on(&root)
        .caption(
            format!("nmpc-paper cars on track 2, {cores} cores: real-time factor"),
            ("sans-serif", 18),
        )
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(56)
        .build_cartesian_2d((0.8f64..80.0).log_scale(), (low * 0.5..top * 2.0).log_scale())
        .unwrap();
    chart
        .configure_mesh()
        .x_desc("cars")
        .y_desc("race time / wall time")
        .x_label_formatter(&|x| format!("{x:.0}"))
        .y_label_formatter(&|y| format!("{y:.1}"))
        .draw()
        .unwrap();
    let series: [(&str, RGBColor, WallOf); 3] = [
        ("in process, 1 thread", RGBColor(120, 120, 120), Box::new(|r| r.serial_wall)),
        ("in process, a thread per core", RGBColor(31, 119, 180), Box::new(|r| r.parallel_wall)),
        ("networked, best layout", RGBColor(214, 39, 40), Box::new(|r| r.net_wall)),
    ];
    for (label, colour, wall) in series {
        let points: Vec<(f64, f64)> =
            rows.iter().map(|r| (r.cars as f64, r.race_s / wall(r))).collect();
        chart
            .draw_series(LineSeries::new(points.clone(), colour.stroke_width(2)))
            .unwrap()
            .label(label)
            .legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 20, y)], colour.stroke_width(2))
            });
        chart.draw_series(points.iter().map(|p| Circle::new(*p, 3, colour.filled()))).unwrap();
    }
    chart
        .draw_series(LineSeries::new([(0.8, 1.0), (80.0, 1.0)], BLACK.stroke_width(1)))
        .unwrap()
        .label("real time")
        .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], BLACK));
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .draw()
        .unwrap();
    root.present().unwrap();
}

fn main() {
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    let sizes: Vec<usize> = match std::env::var("PITWALL_SCALE_CARS") {
        Ok(v) => v.split(',').filter_map(|n| n.trim().parse().ok()).filter(|n| *n > 0).collect(),
        Err(_) => SIZES.to_vec(),
    };
    let tmp = tempfile::tempdir().expect("a temporary folder");
    // A short race first, not timed: the binary and the track files in the page cache.
    let _ = field(1, &tmp.path().join("warm"), cores);
    println!(
        "nmpc-paper cars on {TRACK}, ghost contacts, {} s of race time, {cores} cores",
        support::env_f64("PITWALL_SCALE_RACE_S", RACE_S)
    );
    println!("real-time factor (RTF) = race time / wall time; ideal = 1-thread CPU time / cores");
    println!("shares of cores x wall: server/agents/zenoh/idle (%)");
    println!(
        "{:>4} {:>7} {:>11} {:>8} | {:>8} {:>8} {:>11} | {:>3} {:>8} {:>8} {:>11}",
        "cars",
        "ms/c/t",
        "1-thread RTF",
        "ideal s",
        "par. RTF",
        "/ ideal",
        "shares",
        "K",
        "net RTF",
        "/ ideal",
        "shares"
    );
    let mut rows = Vec::new();
    for &n in &sizes {
        let r = field(n, &tmp.path().join(format!("f{n}")), cores);
        println!(
            "{:>4} {:>7.3} {:>11.2} {:>8.2} | {:>8.2} {:>7.2}x {:>11} | {:>3} {:>8.2} {:>7.2}x {:>11}",
            r.cars,
            r.cpu_per_car_tick_ms,
            r.race_s / r.serial_wall,
            r.ideal,
            r.race_s / r.parallel_wall,
            r.parallel_wall / r.ideal,
            r.parallel.text(),
            r.net_processes,
            r.race_s / r.net_wall,
            r.net_wall / r.ideal,
            r.net.text(),
        );
        rows.push(r);
    }
    let largest = |wall: &dyn Fn(&Row) -> f64| {
        rows.iter().filter(|r| r.race_s / wall(r) > 1.0).map(|r| r.cars).max().unwrap_or(0)
    };
    println!();
    println!("largest field faster than real time (of those raced):");
    println!("  in process, 1 thread: {}", largest(&|r| r.serial_wall));
    println!("  in process, {cores} threads: {}", largest(&|r| r.parallel_wall));
    println!("  networked: {}", largest(&|r| r.net_wall));
    // What one core holds at real time: Ts over the CPU of a car's tick (the solve and its
    // share of the world's step), from the CPU times, not the solves' wall-clock times (which
    // a loaded machine stretches).
    for r in &rows {
        println!(
            "  {} cars: one core holds {:.0} cars at real time (Ts {:.3} s / {:.3} ms a car-tick)",
            r.cars,
            r.ts * 1e3 / r.cpu_per_car_tick_ms,
            r.ts,
            r.cpu_per_car_tick_ms
        );
    }
    let svg = std::env::var("PITWALL_SCALE_SVG")
        .map(PathBuf::from)
        .unwrap_or_else(|_| Path::new(env!("CARGO_MANIFEST_DIR")).join("target/scale.svg"));
    plot(&rows, cores, &svg);
    println!("plot: {}", svg.display());
}
