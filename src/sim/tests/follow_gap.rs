//! Follow the gap round the paper's tracks with the paper's obstacles, driving on its lidar
//! scan alone: each tick the car's scan of the walls, the obstacles and the other cars
//! (`sim::lidar`), the controller stepped on an observation holding that scan and nothing
//! else it could steer by (no obstacles, no opponents), the world stepped on its command.
//!
//! `cargo test --release --lib sim::tests::follow_gap -- --nocapture` prints each race's laps,
//! lap times, track-limit ticks, contacts and closest approaches (all five races: about 1 s).

use parry2d::math::Vector;
use parry2d::shape::Cuboid;
use serde::Deserialize;

use super::*;
use crate::control::follow_gap::FollowTheGapTuning;
use crate::control::{Controller, Observation, ScanView};
use crate::sim::lidar::{Lidar, LidarSpec, NoiseKey, Scene, Walls};

const T2: &str = include_str!("../../../tracks/paper-track2.csv");
const T3: &str = include_str!("../../../tracks/paper-track3.csv");
const S1: &str = include_str!("../../../scenarios/paper-track1-obstacles.toml");
const S2: &str = include_str!("../../../scenarios/paper-track2-obstacles.toml");
const S3: &str = include_str!("../../../scenarios/paper-track3-obstacles.toml");

/// What the harness reads of a paper scenario: its laps and its obstacles.
#[derive(Deserialize)]
struct Paper {
    laps: u32,
    obstacles: Vec<Obstacle>,
}

/// The follow-the-gap car's race.
#[derive(Debug)]
struct Outcome {
    laps: u32,
    lap_times_s: Vec<f64>,
    /// Ticks during which part of its body was outside the track, and how far at most (m).
    limit_ticks: u32,
    limit_depth_m: f64,
    obstacle_contacts: usize,
    car_contacts: usize,
    /// Ticks whose scan had a beam end on the other car's body.
    saw_other: u32,
    /// The least room between its body and the track's edge, and an obstacle (m).
    min_edge_m: f64,
    min_obstacle_m: f64,
}

/// The paper scenario's race on `track`: the follow-the-gap car (default tuning) with a lidar
/// of `spec`, alone or on the grid behind a pure-pursuit car held to `slow` m/s.
fn race(track: Arc<Track>, paper: Paper, spec: LidarSpec, slow: Option<f64>) -> Outcome {
    let rules = RaceRules { laps: Some(paper.laps), time_limit_s: 180.0, ..RaceRules::default() };
    let ids: &[&str] = if slow.is_some() { &["slow", "ftg"] } else { &["ftg"] };
    let me = ids.len() - 1;
    let mut w = world(track.clone(), paper.obstacles.clone(), rules, ids);
    let vehicle = VehicleParams::default();
    let mut ftg = Controller::follow_the_gap(FollowTheGapTuning::default(), vehicle);
    let pursuit = PurePursuitTuning { v_max: slow.unwrap_or(1.0), ..PurePursuitTuning::default() };
    let mut pp = PurePursuit::new(pursuit, vehicle, track.clone());

    let lidar = Lidar::new(spec);
    let walls = Walls::new(&track);
    let body = Body::default();
    let (hl, hw) = (0.5 * body.length, 0.5 * body.width);
    let cuboid = Cuboid::new(Vector::new(hl as f32, hw as f32));
    let (mut ranges, mut others) = (Vec::new(), Vec::new());
    let (mut u_prev, mut limits_open) = ([0.0, 0.0], false);
    let (mut limit_ticks, mut saw_other) = (0, 0);
    let (mut min_edge_m, mut min_obstacle_m) = (f64::INFINITY, f64::INFINITY);
    let place = |x: State| Place { x: x[PX], y: x[PY], phi: x[PHI] };
    while !w.is_over() {
        let x = obs(&w, me);
        others.clear();
        others.extend((0..me).filter(|&j| w.is_running(j)).map(|j| place(obs(&w, j))));
        let scene = Scene {
            walls: &walls,
            obstacles: &paper.obstacles,
            body: &cuboid,
            body_radius: hl.hypot(hw),
            others: &others,
        };
        let key = NoiseKey { seed: 1, tick: w.tick_index(), car: me };
        lidar.scan(&scene, &place(x), key, &mut ranges);
        saw_other += u32::from(others.iter().any(|o| beam_ends_on(&spec, &x, &ranges, o, &body)));
        let scan = ScanView {
            tick: w.tick_index(),
            angle_min_rad: spec.beam_angle(0),
            angle_step_rad: spec.fov_rad / (spec.beams - 1) as f64,
            range_m: spec.range_m,
            mount_m: spec.mount_m,
            ranges: &ranges,
        };
        let seen = Observation {
            t: w.time(),
            state: x,
            u_prev,
            obstacles: &[],
            opponents: &[],
            plans: &[],
            scan: Some(scan),
        };
        let u = ftg.step(&seen).u;
        u_prev = u;
        let mut inputs = vec![u];
        if slow.is_some() {
            inputs.insert(0, pp.step(&obs(&w, 0)));
        }
        let mut touched = limits_open;
        for e in w.step(&inputs) {
            match e.kind {
                EventKind::IncidentStarted { kind: IncidentKind::TrackLimits, cars, .. }
                    if cars[0] == "ftg" =>
                {
                    (touched, limits_open) = (true, true)
                }
                EventKind::IncidentEnded { kind: IncidentKind::TrackLimits, cars, .. }
                    if cars[0] == "ftg" =>
                {
                    limits_open = false
                }
                _ => {}
            }
        }
        limit_ticks += u32::from(touched);
        if w.is_running(me) {
            let x = obs(&w, me);
            for c in body.corners(x[PX], x[PY], x[PHI]) {
                min_edge_m = min_edge_m.min(-track.excess(c, None));
            }
            for o in &paper.obstacles {
                min_obstacle_m = min_obstacle_m.min(body.clearance(x[PX], x[PY], x[PHI], o));
            }
        }
    }
    let r = w.results();
    let me = standing(&r, "ftg");
    let mine = |k: IncidentKind| {
        r.incidents.iter().filter(move |i| i.kind == k && i.cars.iter().any(|c| c == "ftg"))
    };
    Outcome {
        laps: me.laps,
        lap_times_s: me.lap_times_s.clone(),
        limit_ticks,
        limit_depth_m: mine(IncidentKind::TrackLimits)
            .map(|i| i.max_penetration_m)
            .fold(0.0, f64::max),
        obstacle_contacts: mine(IncidentKind::CarObstacle).count(),
        car_contacts: mine(IncidentKind::CarCar).count(),
        saw_other,
        min_edge_m,
        min_obstacle_m,
    }
}

/// Whether a beam of the scan taken from `x` ends on the body of the car at `other`.
fn beam_ends_on(spec: &LidarSpec, x: &State, ranges: &[f32], other: &Place, body: &Body) -> bool {
    let (s, c) = x[PHI].sin_cos();
    let o = [x[PX] + spec.mount_m * c, x[PY] + spec.mount_m * s];
    ranges.iter().enumerate().any(|(i, &r)| {
        let a = x[PHI] + spec.beam_angle(i);
        let end = [o[0] + f64::from(r) * a.cos(), o[1] + f64::from(r) * a.sin()];
        let hit = Obstacle { x: end[0], y: end[1], radius: 0.01 };
        body.clearance(other.x, other.y, other.phi, &hit) <= 0.0
    })
}

fn paper(text: &str) -> Paper {
    toml::from_str(text).expect("a paper scenario")
}

fn track(name: &str, csv: &str) -> Arc<Track> {
    Arc::new(Track::from_csv_str(name, csv, Track::DEFAULT_SPACING).expect("a paper track"))
}

/// Every lap of the scenario, no obstacle touched, and at most a few ticks with a corner over.
fn laps_clean(name: &str, csv: &str, scenario: &str, spec: LidarSpec) {
    let p = paper(scenario);
    let laps = p.laps;
    let o = race(track(name, csv), p, spec, None);
    eprintln!(
        "{name} with obstacles, lidar noise {} m: {} laps {:.2?} s; {} track-limit ticks \
         (deepest {:.3} m); {} obstacle contacts; closest {:.2} m to an edge, {:.2} m to an \
         obstacle",
        spec.sigma_m,
        o.laps,
        o.lap_times_s,
        o.limit_ticks,
        o.limit_depth_m,
        o.obstacle_contacts,
        o.min_edge_m,
        o.min_obstacle_m
    );
    assert_eq!(o.laps, laps, "{o:?}");
    assert_eq!(o.obstacle_contacts, 0, "{o:?}");
    assert!(o.limit_ticks <= 10, "{o:?}");
}

#[test]
fn follow_the_gap_laps_paper_track1_with_obstacles() {
    laps_clean("paper-track1", T1, S1, LidarSpec::default());
}

#[test]
fn follow_the_gap_laps_paper_track2_with_obstacles() {
    laps_clean("paper-track2", T2, S2, LidarSpec::default());
}

#[test]
fn follow_the_gap_laps_paper_track3_with_obstacles() {
    laps_clean("paper-track3", T3, S3, LidarSpec::default());
}

/// The tightest track with 2 cm of range noise on every beam: noise far below `disparity_m`
/// makes no edges of its own.
#[test]
fn follow_the_gap_laps_paper_track3_on_a_noisy_scan() {
    laps_clean("paper-track3", T3, S3, LidarSpec { sigma_m: 0.02, ..LidarSpec::default() });
}

/// Behind a pure-pursuit car at 2 m/s on track 1: the scan sees it, and it is not hit. Not
/// so on tracks 2 and 3: there the same race has one or two contacts, the pure-pursuit car
/// (blind to other cars) drifting onto the follow-the-gap car's line off the staggered grid,
/// or the follow-the-gap car moving across in front of the car it has just passed, which is
/// then behind its lidar's field of view (135° either side).
#[test]
fn follow_the_gap_sees_a_slower_car_ahead_and_does_not_hit_it() {
    let o = race(track1(), paper(S1), LidarSpec::default(), Some(2.0));
    eprintln!(
        "paper-track1 with obstacles, behind pure pursuit at 2 m/s: {} laps {:.2?} s; {} ticks \
         seeing it; {} car contacts; {} track-limit ticks; {} obstacle contacts",
        o.laps, o.lap_times_s, o.saw_other, o.car_contacts, o.limit_ticks, o.obstacle_contacts
    );
    assert!(o.saw_other > 30, "{o:?}");
    assert_eq!(o.car_contacts, 0, "{o:?}");
    assert_eq!(o.obstacle_contacts, 0, "{o:?}");
    assert_eq!(o.laps, 2, "{o:?}");
}
