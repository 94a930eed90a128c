//! Scripted races on the paper's track 1 (and one synthetic track with a thin wall): every
//! test is deterministic, steps simulated time only, and checks what the world recorded.

use std::f64::consts::{FRAC_PI_2, PI};
use std::sync::Arc;

use super::collide::{clearance, Place, Shapes};
use super::laps::{LapTracker, StartLine};
use super::*;
use crate::drive::Body;
use crate::model::{Input, Plant, State, VehicleParams, PHI, PX, PY, VX};
use crate::pure_pursuit::{PurePursuit, PurePursuitTuning};
use crate::track::{Obstacle, Track};

const T1: &str = include_str!("../../tracks/paper-track1.csv");

fn track1() -> Arc<Track> {
    Arc::new(Track::from_csv_str("paper-track1", T1, Track::DEFAULT_SPACING).expect("track 1"))
}

fn specs(ids: &[&str]) -> Vec<CarSpec> {
    ids.iter().map(|id| CarSpec { id: id.to_string(), profile: format!("{id}-profile") }).collect()
}

fn world(track: Arc<Track>, obstacles: Vec<Obstacle>, rules: RaceRules, ids: &[&str]) -> World {
    let plant = Plant::new(VehicleParams::default());
    World::new(track, obstacles, plant, rules, specs(ids)).expect("valid world")
}

fn pursuit(track: &Arc<Track>) -> PurePursuit {
    PurePursuit::new(PurePursuitTuning::default(), VehicleParams::default(), track.clone())
}

/// Steps until `stop` says so or the race is over; returns every event.
fn run(w: &mut World, mut drive: impl FnMut(&World) -> Vec<Input>, max_s: f64) -> Vec<Event> {
    let mut all = Vec::new();
    while !w.is_over() && w.time() < max_s - 1e-9 {
        let u = drive(w);
        all.extend(w.step(&u));
    }
    all
}

fn obs(w: &World, i: usize) -> State {
    w.observation(i).expect("car exists")
}

fn standing<'a>(r: &'a Results, car: &str) -> &'a Standing {
    r.leaderboard.iter().find(|s| s.car == car).expect("car on the board")
}

#[test]
fn grid_is_staggered_behind_the_line_at_rest() {
    let track = track1();
    let w = world(track.clone(), vec![], RaceRules::default(), &["a", "b", "c"]);
    let line = StartLine::of(&track);
    for i in 0..3 {
        let x = obs(&w, i);
        let p = track.project([x[PX], x[PY]], None);
        let behind = track.length() - p.s;
        assert!((behind - 0.6 * (i + 1) as f64).abs() < 0.01, "car {i}: {behind} m behind");
        let side = if i % 2 == 0 { 0.5 } else { -0.5 };
        assert!((p.lateral - side).abs() < 0.01, "car {i}: {x:?} {p:?}");
        assert!((x[PHI] - p.heading).abs() < 0.01 && x[3..].iter().all(|v| *v == 0.0), "{x:?}");
        assert!(line.ahead([x[PX], x[PY]]) < -0.4, "behind the line: {x:?}");
    }
}

#[test]
fn bad_worlds_are_refused_with_the_reason() {
    let plant = Plant::new(VehicleParams::default());
    let bad = RaceRules { grace_s: -1.0, ..RaceRules::default() };
    let e = World::new(track1(), vec![], plant, bad, specs(&["a"])).err().expect("refused");
    assert!(e.to_string().contains("grace_s"), "{e}");
    let e = World::new(track1(), vec![], plant, RaceRules::default(), specs(&["a", "a"]));
    assert_eq!(e.err(), Some(SimError::DuplicateCar("a".into())));
    assert_eq!(
        World::new(track1(), vec![], plant, RaceRules::default(), vec![]).err(),
        Some(SimError::NoCars)
    );
}

/// (a) A car parked on the start line never laps, is retired as stuck and ranks last.
#[test]
fn parked_car_is_stuck_and_last() {
    let track = track1();
    let rules = RaceRules { laps: Some(1), time_limit_s: 60.0, ..RaceRules::default() };
    let mut w = world(track.clone(), vec![], rules, &["driver", "parked"]);
    // On the line itself, 1 m to the right of the driver's line.
    w.place(1, [0.0, -1.0, 0.0, 0.0, 0.0, 0.0]);
    let mut pp = pursuit(&track);
    let events = run(&mut w, |w| vec![pp.step(&obs(w, 0)), [0.0, 0.0]], 60.0);
    let retired: Vec<_> = events
        .iter()
        .filter_map(|e| match &e.kind {
            EventKind::Retired { car, reason } => Some((e.t_s, car.as_str(), *reason)),
            _ => None,
        })
        .collect();
    assert_eq!(retired.len(), 1, "{retired:?}");
    let (t, car, reason) = retired[0];
    assert_eq!((car, reason), ("parked", RetireReason::Stuck));
    assert!(t > 10.0 && t < 10.1, "stuck after {t} s");
    let r = w.results();
    assert_eq!(r.over, Some(OverReason::NoCarRunning));
    let (first, last) = (&r.leaderboard[0], &r.leaderboard[1]);
    assert_eq!((first.car.as_str(), first.status, first.laps), ("driver", CarStatus::Finished, 1));
    assert_eq!(
        (last.car.as_str(), last.status, last.reason),
        ("parked", CarStatus::Retired, Some(RetireReason::Stuck))
    );
    assert_eq!((last.position, last.laps, last.laps_down), (2, 0, Some(1)));
    assert_eq!(first.gap_s, Some(0.0));
}

/// (a, grace) Without the stuck rule the parked car runs on; the race ends 10 s after the
/// leader's finish, and the parked car is a lap down.
#[test]
fn race_ends_a_grace_period_after_the_leader() {
    let track = track1();
    let rules = RaceRules { laps: Some(1), stuck_after_s: 1000.0, ..RaceRules::default() };
    let mut w = world(track.clone(), vec![], rules, &["driver", "parked"]);
    w.place(1, [0.0, -1.0, 0.0, 0.0, 0.0, 0.0]);
    let mut pp = pursuit(&track);
    let events = run(&mut w, |w| vec![pp.step(&obs(w, 0)), [0.0, 0.0]], 120.0);
    let r = w.results();
    let finish = standing(&r, "driver").total_time_s;
    assert_eq!(r.over, Some(OverReason::GraceExpired));
    assert!(r.time_s >= finish + 10.0 - 1e-9 && r.time_s < finish + 10.0 + 0.034, "{}", r.time_s);
    let parked = standing(&r, "parked");
    assert_eq!(
        (parked.status, parked.laps_down, parked.gap_s),
        (CarStatus::Running, Some(1), None)
    );
    let over: Vec<_> =
        events.iter().filter(|e| matches!(e.kind, EventKind::RaceOver { .. })).collect();
    assert_eq!(over.len(), 1);
}

/// Scripted head-on-from-behind: `parked` at 5 m on the first straight, `rammer` 3 m behind
/// it at full throttle, straight.
fn ram(contact: ContactPolicy, d: f64) -> (World, Vec<Event>) {
    let rules = RaceRules { contact, ..RaceRules::default() };
    let mut w = world(track1(), vec![], rules, &["parked", "rammer"]);
    w.place(0, [5.0, 0.0, 0.0, 0.0, 0.0, 0.0]);
    w.place(1, [2.0, 0.0, 0.0, 0.0, 0.0, 0.0]);
    // 2.5 s: through the parked car, and still on the straight.
    let events = run(&mut w, |_| vec![[0.0, 0.0], [d, 0.0]], 2.5);
    (w, events)
}

/// (b) Ghost: one `car_car` incident, both ids, a start, an end once the rammer is through,
/// a depth, a closing speed; nobody retired.
#[test]
fn ramming_a_parked_car_is_one_car_car_incident() {
    let (w, events) = ram(ContactPolicy::Ghost, 1.0);
    let r = w.results();
    assert_eq!(r.incidents.len(), 1, "{:#?}", r.incidents);
    let c = &r.incidents[0];
    assert_eq!(c.kind, IncidentKind::CarCar);
    assert_eq!(c.cars, vec!["parked".to_string(), "rammer".to_string()]);
    assert!(c.t_start_s > 0.5 && c.t_start_s < 3.0, "{c:?}");
    let end = c.t_end_s.expect("the ghost passes through");
    assert!(end > c.t_start_s, "{c:?}");
    assert!(c.max_penetration_m > 0.2, "{c:?}");
    assert!(c.relative_speed_mps > 1.0 && c.relative_speed_mps < 5.0, "{c:?}");
    // Where it began: the rammer's nose meets the parked car's tail at x = 4.8.
    assert!((c.x - 4.8).abs() < 0.02 && c.y.abs() < 0.13, "{c:?}");
    assert!((c.s_m - 4.8).abs() < 0.05, "{c:?}");
    let started = events.iter().filter(|e| matches!(e.kind, EventKind::IncidentStarted { .. }));
    let ended = events.iter().filter(|e| matches!(e.kind, EventKind::IncidentEnded { .. }));
    assert_eq!((started.count(), ended.count()), (1, 1));
    assert!(r.leaderboard.iter().all(|s| s.status == CarStatus::Running && s.incidents == 1));
    assert!(standing(&r, "rammer").min_clearance_m.is_some_and(|c| c < 0.0));
}

/// (b) Retire: past the threshold both cars are out for contact, and the incident ends then.
#[test]
fn ramming_under_retire_retires_both() {
    let (w, events) = ram(ContactPolicy::Retire { threshold_m: 0.05 }, 1.0);
    let r = w.results();
    for s in &r.leaderboard {
        assert_eq!(
            (s.status, s.reason),
            (CarStatus::Retired, Some(RetireReason::Contact)),
            "{s:?}"
        );
    }
    assert_eq!(r.incidents.len(), 1);
    let c = &r.incidents[0];
    let end = c.t_end_s.expect("ended at the retirement");
    assert!(end - c.t_start_s < 0.1, "{c:?}");
    assert!(c.max_penetration_m > 0.05);
    let retired = events.iter().filter(|e| matches!(e.kind, EventKind::Retired { .. })).count();
    assert_eq!(retired, 2);
    assert_eq!(r.over, Some(OverReason::NoCarRunning));
    // Below the threshold the same contact costs nothing.
    let (w, _) = ram(ContactPolicy::Retire { threshold_m: 10.0 }, 1.0);
    assert!(w.results().leaderboard.iter().all(|s| s.status == CarStatus::Running));
}

/// (c) Off the right edge of the first straight, into open ground: one `track_limits`
/// incident, still ongoing while the car sits outside.
#[test]
fn off_the_track_and_never_back() {
    let track = track1();
    let mut w = world(track.clone(), vec![], RaceRules::default(), &["a"]);
    w.place(0, [5.0, -1.0, -0.6, 0.0, 0.0, 0.0]);
    let mut out_at = None;
    run(
        &mut w,
        |w| {
            let off = w.results().incidents.first().map(|c| c.t_start_s);
            out_at = out_at.or(off);
            // Full throttle until a second after leaving the track, then coast to a stop.
            if out_at.is_some_and(|t| w.time() > t + 1.0) {
                vec![[0.0, 0.0]]
            } else {
                vec![[0.5, 0.0]]
            }
        },
        8.0,
    );
    let r = w.results();
    assert_eq!(r.incidents.len(), 1, "{:#?}", r.incidents);
    let c = &r.incidents[0];
    assert_eq!(
        (c.kind, c.cars.as_slice()),
        (IncidentKind::TrackLimits, ["a".to_string()].as_slice())
    );
    assert_eq!(c.t_end_s, None, "{c:?}");
    assert!(c.max_penetration_m > 0.5, "{c:?}");
    assert!(c.relative_speed_mps > 1.0, "{c:?}");
    let x = obs(&w, 0);
    assert!(x[VX] == 0.0 && track.excess([x[PX], x[PY]], None) > 0.5, "{x:?}");
}

/// (c) Steering left into the first right-hander, then pure pursuit brings the car back:
/// the excursion has an end, a duration and a depth.
#[test]
fn off_the_track_and_back() {
    let track = track1();
    let mut w = world(track.clone(), vec![], RaceRules::default(), &["a"]);
    let mut pp = pursuit(&track);
    run(
        &mut w,
        |w| {
            let x = obs(w, 0);
            let u = pp.step(&x);
            let t = w.time();
            // Half a second of hard left at the entry of the first right-hander.
            if (3.5..4.0).contains(&t) {
                vec![[0.6, 0.3]]
            } else {
                vec![u]
            }
        },
        15.0,
    );
    let r = w.results();
    let limits: Vec<_> =
        r.incidents.iter().filter(|c| c.kind == IncidentKind::TrackLimits).collect();
    assert_eq!(limits.len(), 1, "{limits:#?}");
    let c = limits[0];
    let end = c.t_end_s.expect("back on the track");
    assert!(c.t_start_s > 3.5 && end > c.t_start_s + 0.2 && end < 15.0, "{c:?}");
    assert!(c.max_penetration_m > 0.05, "{c:?}");
    assert_eq!(standing(&r, "a").incidents, 1);
}

/// A stadium whose straights are 4.01 m apart with 2 m half-widths: between them the track's
/// inner edges make a wall 1 cm thick.
fn thin_wall_track() -> Arc<Track> {
    let (len, r) = (20.0, 2.005);
    let mut csv = String::from("# x_m,y_m,w_tr_right_m,w_tr_left_m\n");
    let arc = PI * r;
    let total = 2.0 * len + 2.0 * arc;
    let n = (total / 0.1).round() as usize;
    for k in 0..n {
        let s = k as f64 * total / n as f64;
        let (x, y) = if s < len {
            (s, 0.0)
        } else if s < len + arc {
            let a = (s - len) / r - FRAC_PI_2;
            (len + r * a.cos(), r + r * a.sin())
        } else if s < 2.0 * len + arc {
            (len - (s - len - arc), 2.0 * r)
        } else {
            let a = (s - 2.0 * len - arc) / r + FRAC_PI_2;
            (r * a.cos(), r + r * a.sin())
        };
        csv.push_str(&format!("{x:.6},{y:.6},2.0,2.0\n"));
    }
    Arc::new(Track::from_csv_str("thin-wall", &csv, 0.1).expect("stadium"))
}

/// (d) At 5 m/s across a 1 cm wall with a tick long enough (0.1 s: 0.5 m, more than the
/// body's 0.40 m) to be on either side of it at the tick's ends: only the swept check sees
/// it. (At Ts = 0.033 s a 0.40 × 0.25 m body moves 0.165 m per tick at 5 m/s, so no end pose
/// can straddle a perpendicular edge; the long tick makes the jump possible.)
#[test]
fn a_fast_car_cannot_jump_a_thin_edge() {
    let track = thin_wall_track();
    let rules = RaceRules { ts: 0.1, ..RaceRules::default() };
    let mut w = world(track.clone(), vec![], rules, &["a"]);
    let x0 = [10.0, 1.75, FRAC_PI_2, 5.0, 0.0, 0.0];
    w.place(0, x0);
    let events = w.step(&[[1.0, 0.0]]);
    let x1 = obs(&w, 0);

    // The claim of the test: the end poses alone show nothing.
    let shapes = Shapes::new(&Body::default(), &[], &track);
    let origin = Place { x: 0.0, y: 0.0, phi: 0.0 };
    for x in [x0, x1] {
        let p = Place { x: x[PX], y: x[PY], phi: x[PHI] };
        for e in &shapes.edges {
            assert!(
                clearance(&p, &shapes.car, &origin, e, 0.0).is_none(),
                "end pose {x:?} touches"
            );
        }
        for c in Body::default().corners(x[PX], x[PY], x[PHI]) {
            assert!(track.excess(c, None) < 0.0, "corner {c:?} of {x:?} outside");
        }
    }
    assert!(x1[PY] - 0.2 > 2.01, "the rear cleared the wall: {x1:?}");

    let r = w.results();
    assert_eq!(r.incidents.len(), 1, "{:#?}", r.incidents);
    let c = &r.incidents[0];
    assert_eq!(c.kind, IncidentKind::TrackLimits);
    // Nose at 1.95 reaches the wall at 2.0 after 5 cm: about a tenth of the tick.
    assert!((c.t_start_s - 0.01).abs() < 0.002, "{c:?}");
    let end = c.t_end_s.expect("through the wall within the tick");
    // Tail leaves 2.01 after 0.46 m of 0.495.
    assert!(end > 0.08 && end <= 0.1, "{c:?}");
    assert!(c.max_penetration_m > 0.0 && (c.y - 2.0).abs() < 0.02, "{c:?}");
    assert_eq!(events.len(), 2, "{events:?}");
}

/// (d) Two cars closing at 10 m/s pass through each other within one 0.2 s tick: the sweep
/// still sees the contact.
#[test]
fn cars_cannot_tunnel_through_each_other() {
    let rules = RaceRules { ts: 0.2, ..RaceRules::default() };
    let mut w = world(track1(), vec![], rules, &["a", "b"]);
    w.place(0, [5.0, 0.0, 0.0, 5.0, 0.0, 0.0]);
    w.place(1, [6.5, 0.0, PI, 5.0, 0.0, 0.0]);
    w.step(&[[1.0, 0.0], [1.0, 0.0]]);
    let (a, b) = (obs(&w, 0), obs(&w, 1));
    assert!(a[PX] - b[PX] > 0.4, "passed each other: {a:?} {b:?}");
    let r = w.results();
    let cc: Vec<_> = r.incidents.iter().filter(|c| c.kind == IncidentKind::CarCar).collect();
    assert_eq!(cc.len(), 1, "{:#?}", r.incidents);
    assert!(cc[0].t_end_s.is_some() && cc[0].max_penetration_m > 0.1, "{:?}", cc[0]);
    assert!((cc[0].relative_speed_mps - 10.0).abs() < 1e-9);
}

/// A tiny obstacle brushed by a corner mid-tick is an incident even at the real Ts.
#[test]
fn a_small_obstacle_is_seen_between_ticks() {
    // Sliding at 45° to the body (vx = vy = 3.5 m/s): the two end boxes of one tick leave a
    // gap on the path of the front-right corner that the swept body covers. A 5 mm post sits
    // where that corner is halfway through the tick.
    let x0 = [3.0, 0.0, 0.0, 3.5, 3.5, 0.0];
    let x1 = Plant::new(VehicleParams::default()).advance(&x0, &[0.0, 0.0], 0.033);
    let mid = super::collide::Motion {
        a: Place { x: x0[PX], y: x0[PY], phi: x0[PHI] },
        b: Place { x: x1[PX], y: x1[PY], phi: x1[PHI] },
        radius: 0.0,
    }
    .at(0.5);
    let (s, c) = mid.phi.sin_cos();
    let post =
        Obstacle { x: mid.x + 0.2 * c + 0.125 * s, y: mid.y + 0.2 * s - 0.125 * c, radius: 0.005 };
    let body = Body::default();
    for x in [x0, x1] {
        let gap = body.clearance(x[PX], x[PY], x[PHI], &post);
        assert!(gap > 0.01, "end pose {x:?} within {gap} m of the post");
    }
    let mut w = world(track1(), vec![post], RaceRules::default(), &["a"]);
    w.place(0, x0);
    w.step(&[[0.0, 0.0]]);
    assert_eq!(obs(&w, 0), x1);
    let r = w.results();
    assert_eq!(r.incidents.len(), 1, "{:#?}", r.incidents);
    let i = &r.incidents[0];
    assert_eq!((i.kind, i.obstacle), (IncidentKind::CarObstacle, Some(0)));
    assert!(
        i.t_start_s > 0.0 && i.t_end_s.is_some_and(|t| t < 0.033) && i.max_penetration_m > 0.0,
        "{i:?}"
    );
}

/// (e) Pure pursuit from the grid: the first crossing is not a lap, then two laps of about 29 s
/// whose sectors add up, then the finish.
#[test]
fn laps_are_counted_at_the_line() {
    let track = track1();
    let rules = RaceRules { laps: Some(2), ..RaceRules::default() };
    let mut w = world(track.clone(), vec![], rules, &["a"]);
    let mut pp = pursuit(&track);
    let events = run(&mut w, |w| vec![pp.step(&obs(w, 0))], 120.0);
    let laps: Vec<_> = events
        .iter()
        .filter_map(|e| match &e.kind {
            EventKind::LapCompleted { lap, lap_time_s, sectors_s, .. } => {
                Some((e.t_s, *lap, *lap_time_s, *sectors_s))
            }
            _ => None,
        })
        .collect();
    assert_eq!(laps.len(), 2, "{laps:?}");
    for (t, n, lap, sectors) in &laps {
        assert!((25.0..35.0).contains(lap), "lap {n}: {lap} s at {t}");
        assert!(sectors.iter().all(|s| *s > 5.0), "{sectors:?}");
        assert!((sectors.iter().sum::<f64>() - lap).abs() < 1e-9);
    }
    // Lap 1 starts at the first crossing, a fraction of a second after the start.
    let first_crossing = laps[0].0 - laps[0].2;
    assert!(first_crossing > 0.1 && first_crossing < 1.5, "{first_crossing}");
    assert!((laps[1].0 - laps[0].0 - laps[1].2).abs() < 1e-9);
    let r = w.results();
    let a = &r.leaderboard[0];
    assert_eq!((a.status, a.laps, a.position), (CarStatus::Finished, 2, 1));
    assert!((a.total_time_s - laps[1].0).abs() < 1e-12);
    assert_eq!(a.best_lap_s, Some(laps[0].2.min(laps[1].2)));
    assert_eq!(a.sector_times_s.len(), 2);
    let fin: Vec<_> = events
        .iter()
        .filter(|e| matches!(e.kind, EventKind::Finished { position: 1, .. }))
        .collect();
    assert_eq!(fin.len(), 1);
    assert_eq!(r.over, Some(OverReason::NoCarRunning));
}

/// (e) Crossing backwards never counts, and neither does going back and forth after a lap.
#[test]
fn backwards_crossings_do_not_count() {
    let track = track1();
    let line = StartLine::of(&track);
    let l = track.length();
    let mut lt = LapTracker::default();
    let step = |lt: &mut LapTracker, a: f64, b: f64, gain: f64, t: f64| {
        lt.step(&line, l, ([a, 0.0], [b, 0.0]), gain, (t, 0.1))
    };
    assert!(step(&mut lt, -0.1, 0.1, 0.2, 0.0).is_none(), "the grid crossing is a reference");
    assert!(lt.started());
    // A lap's worth of progress, then backwards over the line: not a lap.
    lt.progress += l;
    assert!(step(&mut lt, 0.1, -0.1, -0.2, 30.0).is_none());
    // Forwards again, with the lap's progress still there: that one counts.
    let lap = step(&mut lt, -0.1, 0.1, 0.2, 31.0).expect("a lap");
    assert!((lap.time_s - 31.0).abs() < 1e-9 && lap.number == 1, "{lap:?}");
    // Back and forth right after: nothing.
    assert!(step(&mut lt, 0.1, -0.1, -0.2, 32.0).is_none());
    assert!(step(&mut lt, -0.1, 0.1, 0.2, 33.0).is_none());
    assert_eq!(lt.laps.len(), 1);

    // In the world: a car rolling backwards over the line from the front does not even start.
    let mut w = world(track.clone(), vec![], RaceRules::default(), &["a"]);
    w.place(0, [1.0, 0.0, PI, 3.0, 0.0, 0.0]);
    run(&mut w, |_| vec![[0.0, 0.0]], 3.0);
    let x = obs(&w, 0);
    assert!(x[PX] < -0.2 && x[VX] == 0.0, "rolled back over the line: {x:?}");
    let r = w.results();
    assert_eq!(r.leaderboard[0].laps, 0);
    assert!(r.leaderboard[0].progress_m < -1.0);
}

/// Pure pursuit along any polyline (the rear-axle law of `pure_pursuit`), at a fixed duty.
fn follow(path: &[[f64; 2]], hint: &mut usize, x: &State) -> Input {
    let vp = VehicleParams::default();
    let (s, c) = x[PHI].sin_cos();
    let rear = [x[PX] - vp.lr * c, x[PY] - vp.lr * s];
    let d2 = |p: [f64; 2]| (p[0] - rear[0]).powi(2) + (p[1] - rear[1]).powi(2);
    let window =
        (*hint..(*hint + 40).min(path.len())).min_by(|&a, &b| d2(path[a]).total_cmp(&d2(path[b])));
    *hint = window.unwrap_or(*hint);
    // 0.1 m between path points: 1.2 m ahead.
    let target = path[(*hint + 12).min(path.len() - 1)];
    let (dx, dy) = (target[0] - rear[0], target[1] - rear[1]);
    let (fwd, left) = (dx * c + dy * s, -dx * s + dy * c);
    let l = fwd.hypot(left).max(1e-6);
    let delta = (2.0 * (vp.lf + vp.lr) * left / (l * l)).atan();
    [0.45, delta]
}

/// (e) A short cut across the infield: the crossing after it is not a lap.
#[test]
fn a_short_cut_does_not_count() {
    let track = track1();
    let l = track.length();
    let (a, b) = (15.0, 78.0);
    let mut path: Vec<[f64; 2]> = Vec::new();
    let mut s = -1.0;
    while s < a {
        path.push(track.point_at(s));
        s += 0.1;
    }
    let (p, q) = (track.point_at(a), track.point_at(b));
    let n = ((q[0] - p[0]).hypot(q[1] - p[1]) / 0.1).ceil() as usize;
    for k in 1..n {
        let f = k as f64 / n as f64;
        path.push([p[0] + f * (q[0] - p[0]), p[1] + f * (q[1] - p[1])]);
    }
    s = b;
    while s < l + 10.0 {
        path.push(track.point_at(s));
        s += 0.1;
    }
    let mut w = world(
        track.clone(),
        vec![],
        RaceRules { laps: Some(1), ..RaceRules::default() },
        &["cutter"],
    );
    let mut hint = 0;
    let line = StartLine::of(&track);
    let mut crossings = 0;
    let mut last = obs(&w, 0);
    while crossings < 2 && w.time() < 60.0 {
        let x = obs(&w, 0);
        w.step(&[follow(&path, &mut hint, &x)]);
        let y = obs(&w, 0);
        if line.crossing([last[PX], last[PY]], [y[PX], y[PY]]).is_some() {
            crossings += 1;
        }
        last = y;
    }
    assert_eq!(crossings, 2, "the cut lap ends at the line");
    let r = w.results();
    let c = &r.leaderboard[0];
    assert_eq!((c.laps, c.status), (0, CarStatus::Running), "{c:?}");
    assert!(c.progress_m < 0.7 * l, "credited {} m of {l}", c.progress_m);
}

/// (f) The digest is a function of the inputs.
#[test]
fn same_inputs_same_digest() {
    let one = |d: f64| ram(ContactPolicy::Ghost, d).0.results();
    let (a, b, c) = (one(1.0), one(1.0), one(0.999));
    assert_eq!(a.digest, b.digest);
    assert_eq!(a, b);
    assert_ne!(a.digest, c.digest);
}

fn entry(car: &str, status: CarStatus, laps: u32, progress: f64, total: f64) -> Standing {
    Standing {
        position: 0,
        car: car.into(),
        profile: "p".into(),
        status,
        reason: (status == CarStatus::Retired).then_some(RetireReason::AgentLost),
        laps,
        progress_m: progress,
        total_time_s: total,
        penalty_s: 0.0,
        best_lap_s: None,
        lap_times_s: vec![],
        sector_times_s: vec![],
        gap_s: None,
        laps_down: None,
        incidents: 0,
        overtakes: 0,
        solve_ms: SolveMs::default(),
        missed_ticks: 0,
        late_ticks: 0,
        min_clearance_m: None,
    }
}

/// (g) Finished by time, then the rest by laps and progress; gaps in s or laps.
#[test]
fn ranking_and_gaps() {
    use CarStatus::*;
    let mut board = vec![
        entry("slow", Finished, 3, 330.0, 100.0),
        entry("e", Retired, 0, 20.0, 5.0),
        entry("c", Running, 2, 250.0, 110.0),
        entry("fast", Finished, 3, 331.0, 98.0),
        entry("d", Retired, 2, 260.0, 80.0),
    ];
    rank(&mut board);
    let order: Vec<_> = board.iter().map(|s| s.car.as_str()).collect();
    assert_eq!(order, ["fast", "slow", "d", "c", "e"]);
    assert_eq!(board.iter().map(|s| s.position).collect::<Vec<_>>(), [1, 2, 3, 4, 5]);
    assert_eq!(board[0].gap_s, Some(0.0));
    assert!((board[1].gap_s.expect("finished") - 2.0).abs() < 1e-12);
    assert_eq!(
        board.iter().map(|s| s.laps_down).collect::<Vec<_>>(),
        [None, None, Some(1), Some(1), Some(3)]
    );

    // With nobody finished, everyone is counted in laps behind the leader.
    let mut timed = vec![entry("x", Running, 4, 400.0, 60.0), entry("y", Running, 5, 500.0, 60.0)];
    rank(&mut timed);
    assert_eq!(
        (timed[0].car.as_str(), timed[0].laps_down, timed[1].laps_down),
        ("y", Some(0), Some(1))
    );

    let r = Results {
        track: "t".into(),
        ts: 0.033,
        laps: Some(3),
        time_s: 110.0,
        ticks: 3333,
        over: Some(OverReason::GraceExpired),
        leaderboard: board,
        incidents: vec![],
        digest: "0".into(),
    };
    let md = leaderboard_md(&r);
    assert_eq!(md.lines().filter(|l| l.starts_with("| ")).count(), 6, "{md}");
    assert!(
        md.contains("| 2 | slow |")
            && md.contains("+2.000 s")
            && md.contains("retired (agent_lost)"),
        "{md}"
    );
    assert!(collisions_md(&r).contains("No incidents."));
}

/// The names `results.json` promises, and events that read back.
#[test]
fn results_and_events_serialise_with_the_promised_names() {
    let (w, events) = ram(ContactPolicy::Ghost, 1.0);
    let r = w.results();
    let v = serde_json::to_value(&r).expect("results serialise");
    let s = &v["leaderboard"][0];
    for key in [
        "position",
        "car",
        "profile",
        "status",
        "laps",
        "total_time_s",
        "best_lap_s",
        "lap_times_s",
        "missed_ticks",
        "late_ticks",
        "gap_s",
        "incidents",
        "overtakes",
        "penalty_s",
    ] {
        assert!(s.get(key).is_some(), "leaderboard entry lacks {key}: {s}");
    }
    for key in ["mean", "p50", "p99", "max"] {
        assert!(s["solve_ms"].get(key).is_some(), "solve_ms lacks {key}");
    }
    let i = &v["incidents"][0];
    assert_eq!(i["kind"], "car_car");
    assert_eq!(i["fault"]["kind"], "rear_end");
    assert_eq!(i["fault"]["at_fault"], "rammer");
    for key in ["cars", "t_start_s", "t_end_s", "x", "y", "max_penetration_m", "relative_speed_mps", "fault"]
    {
        assert!(i.get(key).is_some(), "incident lacks {key}: {i}");
    }
    assert!(v.get("digest").is_some());
    let back: Results = serde_json::from_value(v).expect("results read back");
    assert_eq!(back, r);
    for e in &events {
        let j = serde_json::to_string(e).expect("event serialises");
        let kind_ok = j.contains("\"event\":\"incident_") || j.contains("\"event\":\"overtake\"");
        assert!(j.starts_with("{\"t_s\":") && kind_ok, "{j}");
        assert_eq!(&serde_json::from_str::<Event>(&j).expect("reads back"), e);
    }
    let md = collisions_md(&r);
    assert!(md.contains("| 1 | car_car (rear end, rammer behind, at fault rammer) | parked × rammer |"), "{md}");

}

/// Missed ticks: more than the limit in a row retires the car; a tick on time resets the run.
#[test]
fn missed_ticks_in_a_row_retire() {
    let rules = RaceRules { max_missed_ticks: 3, ..RaceRules::default() };
    let mut w = world(track1(), vec![], rules, &["a", "b"]);
    for _ in 0..3 {
        assert!(w.report_missed(0).is_empty());
        w.step(&[[0.0, 0.0], [0.0, 0.0]]);
    }
    w.step(&[[0.0, 0.0], [0.0, 0.0]]);
    for _ in 0..3 {
        assert!(w.report_missed(0).is_empty());
        w.step(&[[0.0, 0.0], [0.0, 0.0]]);
    }
    let events = w.report_missed(0);
    assert!(
        matches!(
            &events[..],
            [Event { kind: EventKind::Retired { reason: RetireReason::MissedTicks, .. }, .. }]
        ),
        "{events:?}"
    );
    w.report_late(1);
    w.report_solve(1, 4.0);
    w.report_solve(1, f64::NAN);
    let lost = w.retire(1, RetireReason::AgentLost);
    assert_eq!(lost.len(), 2, "retired, then the race is over: {lost:?}");
    assert!(w.is_over() && w.step(&[]).is_empty());
    let r = w.results();
    let (a, b) = (standing(&r, "a"), standing(&r, "b"));
    assert_eq!((a.missed_ticks, a.reason), (7, Some(RetireReason::MissedTicks)));
    assert_eq!((b.late_ticks, b.solve_ms.max, b.reason), (1, 4.0, Some(RetireReason::AgentLost)));
    assert!(w.retire(1, RetireReason::Withdrawn).is_empty(), "already out");
}

/// Garbage in: a non-finite or out-of-range command is tamed, never a NaN state.
#[test]
fn bad_inputs_do_not_break_the_world() {
    let mut w = world(track1(), vec![], RaceRules::default(), &["a"]);
    for k in 0..60 {
        let u = if k % 2 == 0 { [f64::NAN, f64::INFINITY] } else { [7.0, -9.0] };
        w.step(&[u]);
    }
    assert!(obs(&w, 0).iter().all(|v| v.is_finite()));
    // A missing input coasts.
    w.step(&[]);
    assert!(w.observation(5).is_none() && !w.is_running(5));
}


/// Rear end: the rammer (behind) is at fault, and with a penalty its race time grows by it,
/// with a `penalty` event; without one, the judgement is recorded and nothing added.
#[test]
fn a_rear_end_is_the_fault_of_the_car_behind_and_can_cost_it_time() {
    for penalty in [0.0, 5.0] {
        let rules = RaceRules { rear_end_penalty_s: penalty, ..RaceRules::default() };
        let mut w = world(track1(), vec![], rules, &["parked", "rammer"]);
        w.place(0, [5.0, 0.0, 0.0, 0.0, 0.0, 0.0]);
        w.place(1, [2.0, 0.0, 0.0, 0.0, 0.0, 0.0]);
        let events = run(&mut w, |_| vec![[0.0, 0.0], [1.0, 0.0]], 2.5);
        let r = w.results();
        let f = r.incidents[0].fault.as_ref().expect("car-car contacts are judged");
        assert_eq!((f.kind, f.behind.as_str(), f.at_fault.as_deref()), (FaultKind::RearEnd, "rammer", Some("rammer")));
        assert_eq!(f.penalty_s, penalty);
        assert_eq!(standing(&r, "rammer").penalty_s, penalty);
        assert_eq!(standing(&r, "parked").penalty_s, 0.0);
        let given = events.iter().filter(|e| matches!(&e.kind, EventKind::Penalty { car, .. } if car == "rammer"));
        assert_eq!(given.count(), usize::from(penalty > 0.0));
    }
}

/// A penalty moves a finisher down: ranked, and gapped, by race time plus penalties.
#[test]
fn penalties_count_in_the_ranking() {
    let mut board = vec![
        entry("a", CarStatus::Finished, 3, 300.0, 60.0),
        entry("b", CarStatus::Finished, 3, 300.0, 61.0),
    ];
    board[0].penalty_s = 5.0;
    rank(&mut board);
    assert_eq!(board[0].car, "b");
    assert_eq!(board[1].car, "a");
    assert!((board[1].gap_s.unwrap() - 4.0).abs() < 1e-12, "{:?}", board[1]);
    assert_eq!(board[1].time_text(), "60.000 + 5 pen.");
}
