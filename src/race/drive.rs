//! `pitwall drive`: every car of a scenario driven alone, in process, plant in the loop: one
//! car alone in a [`World`] (the race server's world: plant, laps at the start/finish line,
//! stuck rule), from the paper's standing start on the line. Pure: the caller writes the
//! results.

use std::collections::BTreeMap;
use std::sync::Arc;

use serde::Serialize;

use crate::control::{Controller, Observation};
use crate::model::{Input, Plant, State, OMEGA, PHI, PX, PY, VX, VY};
use crate::race::CarScan;
use crate::scenario::{CarEntry, Scenario};
use crate::sim::lidar::{Lidar, LidarSpec, Walls};
use crate::sim::{Body, CarSpec, RaceRules, RaceStatus, RetireReason, World};
use crate::stats::{Digest, Summary};
use crate::track::{Obstacle, Track};

/// How far behind the start line the car stands at the start (m).
const START_BEHIND_M: f64 = 0.01;

/// A car that gains less than 0.5 m of progress in this long is retired stuck (s).
pub const STUCK_AFTER_S: f64 = 10.0;

/// The loop's fixed settings.
#[derive(Debug, Clone, Copy)]
pub struct DriveConfig {
    pub ts: f64,
    pub laps: u32,
    pub time_limit_s: f64,
    pub plant: Plant,
    pub body: Body,
    /// The car's lidar, scanned as the race scans it (`[sensors.lidar]`), and the race seed
    /// its noise is keyed by.
    pub lidar: Option<LidarSpec>,
    pub seed: u64,
}

/// One row of telemetry: the step's state, input and solve.
#[derive(Debug, Clone, Serialize)]
pub struct TelemetryRow {
    pub t: f64,
    pub px: f64,
    pub py: f64,
    pub phi: f64,
    pub vx: f64,
    pub vy: f64,
    pub omega: f64,
    pub d: f64,
    pub delta: f64,
    pub solve_ms: f64,
    pub status: &'static str,
    pub inner_iterations: usize,
    pub outer_iterations: usize,
    pub rollouts: u64,
    pub max_violation: f64,
    pub progress_m: f64,
    pub lateral_m: f64,
}

/// How a car's run ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Outcome {
    Finished,
    TimeLimit,
    Stuck,
}

/// The results of one car's closed loop.
#[derive(Debug, Clone, Serialize)]
pub struct CarRun {
    pub outcome: Outcome,
    pub laps_completed: u32,
    pub lap_times_s: Vec<f64>,
    pub time_s: f64,
    pub steps: usize,
    /// Steps with any body corner outside the track.
    pub track_limit_violations: usize,
    /// Largest distance of a body corner outside the track (0 if never outside).
    pub max_track_excess_m: f64,
    /// Contacts with obstacles (a contact starts when the body touches a disc).
    pub obstacle_contacts: usize,
    /// Smallest body-to-obstacle distance (negative: penetration); none without obstacles.
    pub min_obstacle_clearance_m: Option<f64>,
    pub max_speed_mps: f64,
    pub mean_speed_mps: f64,
    /// Controller step time (reference generation + solve), in ms.
    pub solve_ms: Summary,
    pub solver_status: BTreeMap<&'static str, usize>,
    /// Worst predicted-plan constraint violation over the run (NMPC only).
    pub max_plan_violation: f64,
    /// Hash of the whole state and input trajectory.
    pub digest: String,
}

/// The standing start: at the first centre-line sample, facing along the line, at rest.
pub fn start_state(track: &Track) -> State {
    let p = track.point(0);
    [p[0], p[1], track.heading(0), 0.0, 0.0, 0.0]
}

/// Runs `controller` alone in a one-car [`World`] (the race server's world, so one set of
/// physics, laps and rules) from `x0` until `laps` laps, the time limit, or stuck. On top of
/// the world's incidents it measures, every step, what a controller study wants: body corners
/// outside the track, clearance to every obstacle, the solver's status.
pub fn drive_car(
    track: &Arc<Track>,
    obstacles: &[Obstacle],
    cfg: &DriveConfig,
    controller: &mut Controller,
    x0: State,
    mut telemetry: Option<&mut Vec<TelemetryRow>>,
) -> CarRun {
    let rules = RaceRules {
        ts: cfg.ts,
        laps: Some(cfg.laps),
        time_limit_s: cfg.time_limit_s,
        stuck_after_s: STUCK_AFTER_S,
        ..RaceRules::default()
    };
    let spec = CarSpec { id: "car".into(), profile: controller.variant().into() };
    let mut world =
        match World::new(track.clone(), obstacles.to_vec(), cfg.plant, rules, vec![spec]) {
            Ok(w) => w,
            Err(e) => panic!("a validated scenario builds a world: {e}"),
        };
    // The standing start of the paper: on the line, not on a grid slot behind it. The car
    // stands 1 cm behind it, so that the world sees it cross at once and takes that as the
    // reference crossing; lap 1 is then timed from the start signal (below).
    let (s, c) = x0[PHI].sin_cos();
    let x0 = [
        x0[PX] - START_BEHIND_M * c,
        x0[PY] - START_BEHIND_M * s,
        x0[PHI],
        x0[VX],
        x0[VY],
        x0[OMEGA],
    ];
    world.place(0, x0);
    let mut x = x0;
    let mut u_prev: Input = [0.0, 0.0];
    let mut proj = track.project([x[PX], x[PY]], None);
    let mut progress = 0.0;
    let mut run = CarRun {
        outcome: Outcome::TimeLimit,
        laps_completed: 0,
        lap_times_s: Vec::new(),
        time_s: 0.0,
        steps: 0,
        track_limit_violations: 0,
        max_track_excess_m: 0.0,
        obstacle_contacts: 0,
        min_obstacle_clearance_m: None,
        max_speed_mps: 0.0,
        mean_speed_mps: 0.0,
        solve_ms: Summary::default(),
        solver_status: BTreeMap::new(),
        max_plan_violation: 0.0,
        digest: String::new(),
    };
    let mut solve_ms = Vec::new();
    let mut in_contact = vec![false; obstacles.len()];
    let mut digest = Digest::default();
    let mut speed_sum = 0.0;
    let lidar = cfg.lidar.map(|spec| (Lidar::new(spec), Walls::new(track)));
    let mut scan = CarScan { tick: 0, ranges: Vec::new() };
    let mut others = Vec::new();

    while !world.is_over() {
        let t = world.time();
        if let Some((l, walls)) =
            lidar.as_ref().filter(|(l, _)| l.spec.scans_at(world.tick_index()))
        {
            scan.tick = world.tick_index();
            world.scan(0, (l, walls), cfg.seed, &mut others, &mut scan.ranges);
        }
        let scan = lidar.as_ref().map(|(l, _)| scan.view(&l.spec));
        let obs = Observation { t, state: x, u_prev, obstacles, opponents: &[], plans: &[], scan };
        let cmd = controller.step(&obs);
        let u = cmd.u;
        world.report_solve(0, cmd.compute_s * 1e3);
        world.step(&[u]);
        let Some(next) = world.observation(0) else { break };
        x = next;
        run.steps += 1;
        for v in x.iter().chain(u.iter()) {
            digest.add_f64(*v);
        }
        let p = track.project([x[PX], x[PY]], Some(proj.index));
        progress += track.progress_delta(proj.s, p.s);
        proj = p;

        // Track limits: any body corner outside.
        let excess = cfg
            .body
            .corners(x[PX], x[PY], x[PHI])
            .iter()
            .map(|c| track.excess(*c, Some(proj.index)))
            .fold(f64::NEG_INFINITY, f64::max);
        if excess > 0.0 {
            run.track_limit_violations += 1;
            run.max_track_excess_m = run.max_track_excess_m.max(excess);
        }

        // Obstacles: contacts are counted when they start.
        for (i, o) in obstacles.iter().enumerate() {
            let c = cfg.body.clearance(x[PX], x[PY], x[PHI], o);
            run.min_obstacle_clearance_m =
                Some(run.min_obstacle_clearance_m.map_or(c, |m| m.min(c)));
            if c < 0.0 && !in_contact[i] {
                run.obstacle_contacts += 1;
            }
            in_contact[i] = c < 0.0;
        }

        let status = cmd.status();
        *run.solver_status.entry(status.name()).or_default() += 1;
        solve_ms.push(cmd.compute_s * 1e3);
        let violation = cmd.solve.map_or(0.0, |s| s.violations.max());
        run.max_plan_violation = run.max_plan_violation.max(violation);
        run.max_speed_mps = run.max_speed_mps.max(x[VX]);
        speed_sum += x[VX];
        if let Some(rows) = telemetry.as_deref_mut() {
            rows.push(TelemetryRow {
                t: world.time(),
                px: x[0],
                py: x[1],
                phi: x[2],
                vx: x[3],
                vy: x[4],
                omega: x[5],
                d: u[0],
                delta: u[1],
                solve_ms: cmd.compute_s * 1e3,
                status: status.name(),
                inner_iterations: cmd.solve.map_or(0, |s| s.inner_iterations),
                outer_iterations: cmd.solve.map_or(0, |s| s.outer_iterations),
                rollouts: cmd.solve.map_or(0, |s| s.rollouts),
                max_violation: violation,
                progress_m: progress,
                lateral_m: proj.lateral,
            });
        }
        u_prev = u;
    }
    let results = world.results();
    let me = &results.leaderboard[0];
    run.lap_times_s = me.lap_times_s.clone();
    // The world times laps line to line; the first from the start signal instead, as a
    // standing-start lap is timed.
    if me.status == RaceStatus::Finished {
        let reference = me.total_time_s - me.lap_times_s.iter().sum::<f64>();
        if let Some(first) = run.lap_times_s.first_mut() {
            *first += reference.max(0.0);
        }
    }
    run.laps_completed = me.laps;
    run.outcome = match (me.status, me.reason) {
        (RaceStatus::Finished, _) => Outcome::Finished,
        (_, Some(RetireReason::Stuck)) => Outcome::Stuck,
        _ => Outcome::TimeLimit,
    };
    run.time_s = world.time();
    run.solve_ms = Summary::of(&solve_ms);
    run.mean_speed_mps = if run.steps > 0 { speed_sum / run.steps as f64 } else { 0.0 };
    run.digest = digest.hex();
    run
}

/// The controller a car's profile asks for, believing the profile's vehicle parameters.
pub fn controller_for(car: &CarEntry, scenario: &Scenario) -> Controller {
    Controller::from_profile(&car.profile, scenario.track.clone(), scenario.ts)
}

/// The loop settings of a scenario.
pub fn drive_config(scenario: &Scenario) -> DriveConfig {
    DriveConfig {
        ts: scenario.ts,
        laps: scenario.laps,
        time_limit_s: scenario.time_limit_s,
        plant: scenario.plant.plant(),
        body: Body::default(),
        lidar: None,
        seed: scenario.seed,
    }
}

/// One car's summary as `pitwall drive` prints it.
#[derive(Debug, Clone, Serialize)]
pub struct CarSummary {
    pub id: String,
    pub profile: String,
    pub variant: &'static str,
    /// The NMPC preset the profile starts from (none for other controllers).
    pub preset: Option<&'static str>,
    #[serde(flatten)]
    pub run: CarRun,
}

/// Everything `pitwall drive` reports.
#[derive(Debug, Clone, Serialize)]
pub struct DriveReport {
    pub scenario: String,
    pub track: String,
    pub ts: f64,
    pub laps: u32,
    pub obstacles: usize,
    pub cars: Vec<CarSummary>,
}

/// Drives the scenario's cars (those in `only`, or all) one after the other; `telemetry`
/// collects `(car id, rows)` when given.
pub fn run_scenario(
    scenario: &Scenario,
    only: &[String],
    mut telemetry: Option<&mut Vec<(String, Vec<TelemetryRow>)>>,
) -> DriveReport {
    let x0 = start_state(&scenario.track);
    let mut cars = Vec::new();
    for car in scenario.cars.iter().filter(|c| only.is_empty() || only.contains(&c.id)) {
        let cfg = DriveConfig { lidar: car.lidar, ..drive_config(scenario) };
        let mut controller = controller_for(car, scenario);
        let mut rows = telemetry.as_ref().map(|_| Vec::new());
        let run = drive_car(
            &scenario.track,
            &scenario.obstacles,
            &cfg,
            &mut controller,
            x0,
            rows.as_mut(),
        );
        if let (Some(t), Some(rows)) = (telemetry.as_deref_mut(), rows) {
            t.push((car.id.clone(), rows));
        }
        cars.push(CarSummary {
            id: car.id.clone(),
            profile: car.profile.name.clone(),
            variant: controller.variant(),
            preset: car.profile.controller.preset().map(|p| p.name()),
            run,
        });
    }
    DriveReport {
        scenario: scenario.name.clone(),
        track: scenario.track.name().to_owned(),
        ts: scenario.ts,
        laps: scenario.laps,
        obstacles: scenario.obstacles.len(),
        cars,
    }
}
