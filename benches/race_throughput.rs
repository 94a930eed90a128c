//! Race throughput, and what the server's own step costs.
//!
//! 1. Lockstep races over Zenoh on loopback: the server in this process (`server::run`),
//!    `pitwall agent` processes driving every car on the `nmpc-paper` profile, 30 s of race
//!    time (`PITWALL_THROUGHPUT_RACE_S`) on the paper's track 2 (see [`TRACK`]). Reported: simulated seconds
//!    per wall second, from the race's start (every agent joined) to its end, for 1, 4 and 16
//!    cars (`PITWALL_THROUGHPUT_CARS=4,16` for others), best of two races; each field in two
//!    layouts: one agent process per car, and the cars split over as many agent processes as
//!    the machine has cores (an agent steps its cars on that many threads).
//!    `PITWALL_THROUGHPUT_AGENTS=K` runs K processes per field instead of both layouts.
//!    Then the same with a lidar on every car: `follow-the-gap` agents (which drive on their
//!    scans alone), a 1080-beam scan of every car every tick, taken by the server and
//!    published to its agent before the tick (`PITWALL_THROUGHPUT_LIDAR_CARS`, default 4 and
//!    16). A car that stops does not end its run: `stuck_after_s` is out of reach, so that
//!    every car scans and steps to the end (follow-the-gap cars sometimes stop behind a ghost
//!    they see in the scan).
//! 2. The server's step alone — physics and collisions, no agents, no network:
//!    `sim::World::step` for 1 to 64 cars (inputs from pure pursuit, computed outside the
//!    timing), per car per tick, best of three runs, and how it grows with the field; and the
//!    same cars under `contact = "physical"` with walls (cars that do not see each other run
//!    into each other, and bounce), against ghost. `PITWALL_THROUGHPUT_CARS=
//!    PITWALL_THROUGHPUT_LIDAR_CARS=` (empty) leaves out the networked races.
//!
//! Run: `cargo bench --bench race_throughput`. A plain `main` (`harness = false`): the figures
//! are printed as tables.

use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use pitwall::control::pure_pursuit::PurePursuitTuning;
use pitwall::control::view::step_car;
use pitwall::control::Controller;
use pitwall::model::{Plant, VehicleParams};
use pitwall::net::{free_loopback_port, loopback_endpoint, NetArgs};
use pitwall::proto::RaceId;
use pitwall::scenario::embedded;
use pitwall::scenario::{load_scenario, parse_scenario};
use pitwall::server::{self, ServerOptions};
use pitwall::sim::{CarSpec, ContactPolicy, RaceRules, RaceStatus, World};
use pitwall::track::Track;

#[path = "support/mod.rs"]
mod support;

/// Race time of each networked race (s), `PITWALL_THROUGHPUT_RACE_S` to change it: 30 s is a
/// standing start and more than a lap.
const RACE_S: f64 = 30.0;
/// The track of the networked races. Track 2's grid of 16 lies on its start straight, and
/// every car gets going. On track 1 the grid reaches into the last hairpin, where two
/// `nmpc-paper` cars of 16 never start and are retired `stuck` at 10 s; that race would time
/// 14 cars for most of its length.
const TRACK: &str = "tracks/paper-track2.csv";

fn race_s() -> f64 {
    support::env_f64("PITWALL_THROUGHPUT_RACE_S", RACE_S)
}
/// The numbers of agent processes to race a field of `cars` with: `PITWALL_THROUGHPUT_AGENTS`,
/// else one per car and, for a field larger than that, one per core.
fn layouts(cars: usize) -> Vec<usize> {
    if let Some(k) =
        std::env::var("PITWALL_THROUGHPUT_AGENTS").ok().and_then(|v| v.parse::<usize>().ok())
    {
        return vec![k.clamp(1, cars)];
    }
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    if cars > cores {
        vec![cars, cores]
    } else {
        vec![cars]
    }
}
const NETWORK_CARS: [usize; 3] = [1, 4, 16];
const LIDAR_CARS: [usize; 2] = [4, 16];
const STEP_CARS: [usize; 7] = [1, 2, 4, 8, 16, 32, 64];
const STEP_TICKS: usize = 900;

/// The two fields: every car an `nmpc-paper` agent, or a `follow-the-gap` agent with a lidar.
#[derive(Clone, Copy, PartialEq)]
enum Fleet {
    Nmpc,
    Lidar,
}

fn write_scenario(dir: &Path, n: usize, fleet: Fleet) -> PathBuf {
    let keys = format!("laps = 3\ntime_limit_s = {}", race_s());
    let name = format!("throughput-{n}");
    match fleet {
        Fleet::Nmpc => support::ghost_field(dir, &name, TRACK, n, &keys, ""),
        Fleet::Lidar => {
            let field = support::Field {
                profile: "agents/follow-the-gap.toml",
                tables: "[sensors.lidar]\nbeams = 1080\nevery = 1\n",
            };
            field.write(dir, &name, TRACK, n, &keys, "stuck_after_s = 1000000\n")
        }
    }
}

/// One networked race of `n` cars driven by `processes` agent processes: (ticks, simulated s,
/// wall s of the race proper).
fn network_race(n: usize, processes: usize, fleet: Fleet, dir: &Path) -> (u64, f64, f64) {
    let scenario = load_scenario(&write_scenario(dir, n, fleet)).expect("the bench scenario loads");
    let port = free_loopback_port().expect("a free port");
    let endpoint = loopback_endpoint(port);
    let race = format!("throughput-{n}");
    let mut net = NetArgs::loopback_router(port);
    net.listen = vec![endpoint.clone()];
    let mut opts =
        ServerOptions::new(RaceId::new(race.clone()).unwrap(), dir.join(format!("run-{n}")), net);

    // Agents start once the server listens; their processes are killed if the bench panics.
    let agents =
        support::agents_on_ready(&mut opts, race, endpoint, scenario.cars.clone(), processes);
    let marks: Arc<Mutex<(Option<Instant>, Option<Instant>)>> = Arc::default();
    let m = marks.clone();
    opts.on_start = Some(Box::new(move |joined| {
        assert_eq!(joined, n, "every agent joined");
        m.lock().unwrap().0 = Some(Instant::now());
    }));
    let m = marks.clone();
    opts.progress = Some(Box::new(move |p| {
        if p.over {
            m.lock().unwrap().1.get_or_insert_with(Instant::now);
        }
    }));

    let rt = tokio::runtime::Builder::new_multi_thread().enable_all().build().unwrap();
    let results = rt.block_on(server::run(&scenario, opts, std::future::pending()));
    for mut child in agents.lock().unwrap().drain(..) {
        if results.is_err() {
            let _ = child.kill();
        }
        let _ = child.wait();
    }
    let results = results.expect("the race runs");
    // The figure times the whole field: a car retired on the way would flatter it.
    for car in &results.results.leaderboard {
        assert!(
            car.status != RaceStatus::Retired,
            "car {} retired in the bench race: {car:?}",
            car.car
        );
    }
    let (start, end) = *marks.lock().unwrap();
    let wall = end.expect("the end was reported") - start.expect("the race started");
    (results.results.ticks, results.results.time_s, wall.as_secs_f64())
}

/// Best of three: µs per tick of `World::step` with `n` cars under `contact`.
fn world_step(n: usize, contact: ContactPolicy) -> f64 {
    let path = Path::new("scenarios/paper-track1-obstacles.toml");
    let scenario = parse_scenario(path, &embedded::read(path).unwrap(), embedded::read).unwrap();
    let track: Arc<Track> = scenario.track.clone();
    let rules = RaceRules {
        laps: None,
        time_limit_s: 1e9,
        stuck_after_s: 1e9,
        contact,
        ..RaceRules::default()
    };
    let mut best = f64::INFINITY;
    for _ in 0..3 {
        let cars = (0..n).map(|i| CarSpec { id: format!("c{i}"), profile: "pp".into() }).collect();
        let plant = Plant::new(VehicleParams::default());
        let mut world =
            World::new(track.clone(), scenario.obstacles.clone(), plant, rules, cars).unwrap();
        let mut drivers: Vec<Controller> = (0..n)
            .map(|_| {
                Controller::pure_pursuit(
                    PurePursuitTuning::default(),
                    VehicleParams::default(),
                    track.clone(),
                )
            })
            .collect();
        let mut inputs = vec![[0.0, 0.0]; n];
        let mut spent = Duration::ZERO;
        for _ in 0..STEP_TICKS {
            for (i, d) in drivers.iter_mut().enumerate() {
                let state = world.observation(i).unwrap();
                // Alone: an empty field, so each car's step is its own.
                let me = ("", state, inputs[i]);
                inputs[i] = step_car(d, me, (0, world.time()), &[], &[], None).u;
            }
            let t0 = Instant::now();
            std::hint::black_box(world.step(&inputs));
            spent += t0.elapsed();
        }
        best = best.min(spent.as_secs_f64() * 1e6 / STEP_TICKS as f64);
    }
    best
}

/// The field sizes to race: `var` as a comma-separated list, else `default`.
fn sizes(var: &str, default: &[usize]) -> Vec<usize> {
    match std::env::var(var) {
        Ok(v) => v.split(',').filter_map(|n| n.trim().parse().ok()).filter(|n| *n > 0).collect(),
        Err(_) => default.to_vec(),
    }
}

/// One table of networked races: each size in each layout, best of two.
fn network_table(title: &str, fleet: Fleet, sizes: &[usize], tmp: &Path) {
    println!("{title}, {} s of race time", race_s());
    println!(
        "{:>5} {:>7} {:>7} {:>10} {:>10} {:>12} {:>12}",
        "cars", "agents", "ticks", "sim (s)", "wall (s)", "sim s / s", "ms / tick"
    );
    let tag = if fleet == Fleet::Lidar { "lidar" } else { "nmpc" };
    for &n in sizes {
        for processes in layouts(n) {
            // Best of two: the first race of a size also pays for cold caches and process start.
            let (ticks, sim, wall) = (0..2)
                .map(|k| {
                    let dir = tmp.join(format!("{tag}-{n}-{processes}-{k}"));
                    network_race(n, processes, fleet, &dir)
                })
                .min_by(|a, b| a.2.total_cmp(&b.2))
                .expect("two races");
            println!(
                "{n:>5} {processes:>7} {ticks:>7} {sim:>10.2} {wall:>10.2} {:>12.2} {:>12.3}",
                sim / wall,
                wall * 1e3 / ticks as f64
            );
        }
    }
    println!();
}

fn main() {
    let tmp = tempfile::tempdir().expect("a temporary folder");
    network_table(
        "Lockstep race over Zenoh (loopback), nmpc-paper agents",
        Fleet::Nmpc,
        &sizes("PITWALL_THROUGHPUT_CARS", &NETWORK_CARS),
        tmp.path(),
    );
    network_table(
        "Lockstep race over Zenoh (loopback), follow-the-gap agents, a 1080-beam lidar each, every tick",
        Fleet::Lidar,
        &sizes("PITWALL_THROUGHPUT_LIDAR_CARS", &LIDAR_CARS),
        tmp.path(),
    );
    println!("Server step alone (sim::World::step: physics + collisions), best of 3 x {STEP_TICKS} ticks");
    println!("(ghost contacts; physical: restitution 0.3, friction 0.5, walls, the same cars)");
    println!(
        "{:>5} {:>12} {:>16} {:>14} {:>12} {:>18} {:>10}",
        "cars",
        "µs / tick",
        "µs / car / tick",
        "vs 1 car",
        "vs half",
        "physical µs / car",
        "vs ghost"
    );
    let physical = ContactPolicy::Physical { restitution: 0.3, friction: 0.5, walls: true };
    // One discarded run first, so that the 1-car row does not pay for cold caches.
    std::hint::black_box(world_step(8, ContactPolicy::Ghost));
    let (mut first, mut prev) = (None, None);
    for n in STEP_CARS {
        let per_tick = world_step(n, ContactPolicy::Ghost);
        let per_car = per_tick / n as f64;
        let base = *first.get_or_insert(per_car);
        let half = prev.map_or("-".to_owned(), |p: f64| format!("{:.2}x", per_car / p));
        let phys = world_step(n, physical) / n as f64;
        println!(
            "{n:>5} {per_tick:>12.2} {per_car:>16.3} {:>13.2}x {half:>12} {phys:>18.3} {:>9.2}x",
            per_car / base,
            phys / per_car
        );
        prev = Some(per_car);
    }
}
