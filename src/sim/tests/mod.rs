//! Scripted races on the paper's track 1 (and one synthetic track with a thin wall): every
//! test is deterministic, steps simulated time only, and checks what the world recorded.

use std::f64::consts::{FRAC_PI_2, PI};
use std::sync::Arc;

use super::collide::{clearance, Place, Shapes};
use super::laps::{LapTracker, StartLine};
use super::*;
use crate::control::pure_pursuit::{PurePursuit, PurePursuitTuning};
use crate::model::{ActuatorLags, Input, Plant, State, VehicleParams, PHI, PX, PY, VX};
use crate::sim::Body;
use crate::track::{Obstacle, Track};

const T1: &str = include_str!("../../../tracks/paper-track1.csv");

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
fn run(w: &mut World, mut drive: impl FnMut(&World) -> Vec<Input>, max_s: f64) -> Vec<RaceEvent> {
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
    assert_eq!((first.car.as_str(), first.status, first.laps), ("driver", RaceStatus::Finished, 1));
    assert_eq!(
        (last.car.as_str(), last.status, last.reason),
        ("parked", RaceStatus::Retired, Some(RetireReason::Stuck))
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
        (RaceStatus::Running, Some(1), None)
    );
    let over: Vec<_> =
        events.iter().filter(|e| matches!(e.kind, EventKind::RaceOver { .. })).collect();
    assert_eq!(over.len(), 1);
}

/// Scripted head-on-from-behind: `parked` at 5 m on the first straight, `rammer` 3 m behind
/// it at full throttle, straight.
fn ram(contact: ContactPolicy, d: f64) -> (World, Vec<RaceEvent>) {
    let rules = RaceRules { contact, ..RaceRules::default() };
    let mut w = world(track1(), vec![], rules, &["parked", "rammer"]);
    w.place(0, [5.0, 0.0, 0.0, 0.0, 0.0, 0.0]);
    w.place(1, [2.0, 0.0, 0.0, 0.0, 0.0, 0.0]);
    // 2.5 s: through the parked car, and still on the straight.
    let events = run(&mut w, |_| vec![[0.0, 0.0], [d, 0.0]], 2.5);
    (w, events)
}

fn entry(car: &str, status: RaceStatus, laps: u32, progress: f64, total: f64) -> Standing {
    Standing {
        position: 0,
        car: car.into(),
        profile: "p".into(),
        status,
        reason: (status == RaceStatus::Retired).then_some(RetireReason::AgentLost),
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

mod contact;
mod follow_gap;
mod laps;
mod physical;

/// (f) The digest is a function of the inputs.
#[test]
fn same_inputs_same_digest() {
    let one = |d: f64| ram(ContactPolicy::Ghost, d).0.results();
    let (a, b, c) = (one(1.0), one(1.0), one(0.999));
    assert_eq!(a.digest, b.digest);
    assert_eq!(a, b);
    assert_ne!(a.digest, c.digest);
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
            [RaceEvent { kind: EventKind::Retired { reason: RetireReason::MissedTicks, .. }, .. }]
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

/// Each car of a world with plant lags steers through its own actuators, which start at rest
/// with every car; without lags a car's plant holds the command over the tick.
#[test]
fn each_car_steers_through_its_own_actuators() {
    let track = track1();
    let mut plant = Plant::new(VehicleParams::default());
    plant.lags =
        ActuatorLags { steering_dead_time_s: 0.04, steering_tau_s: 0.12, motor_tau_s: 0.0 };
    let rules = RaceRules::default();
    let mut w = World::new(track.clone(), vec![], plant, rules, specs(&["a", "b"])).unwrap();
    let mut plain = world(track, vec![], rules, &["a"]);
    let (mut xa, mut xb, mut xp) = (obs(&w, 0), obs(&w, 1), obs(&plain, 0));
    let mut act = [plant.actuators(rules.ts).unwrap(), plant.actuators(rules.ts).unwrap()];
    for k in 0..60 {
        let (ua, ub) = ([0.5, 0.1], [0.5, if k < 30 { 0.0 } else { -0.2 }]);
        w.step(&[ua, ub]);
        plain.step(&[ua]);
        xa = plant.advance_lagged(&xa, &ua, rules.ts, &mut act[0]);
        xb = plant.advance_lagged(&xb, &ub, rules.ts, &mut act[1]);
        xp = plant.advance(&xp, &ua, rules.ts);
        assert_eq!((obs(&w, 0), obs(&w, 1), obs(&plain, 0)), (xa, xb, xp), "tick {k}");
    }
    assert!(xa[PHI] != xp[PHI], "the lags changed the path");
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
        assert_eq!(
            (f.kind, f.behind.as_str(), f.at_fault.as_deref()),
            (FaultKind::RearEnd, "rammer", Some("rammer"))
        );
        assert_eq!(f.penalty_s, penalty);
        assert_eq!(standing(&r, "rammer").penalty_s, penalty);
        assert_eq!(standing(&r, "parked").penalty_s, 0.0);
        let given = events
            .iter()
            .filter(|e| matches!(&e.kind, EventKind::Penalty { car, .. } if car == "rammer"));
        assert_eq!(given.count(), usize::from(penalty > 0.0));
    }
}

/// A penalty moves a finisher down: ranked, and gapped, by race time plus penalties.
#[test]
fn penalties_count_in_the_ranking() {
    let mut board = vec![
        entry("a", RaceStatus::Finished, 3, 300.0, 60.0),
        entry("b", RaceStatus::Finished, 3, 300.0, 61.0),
    ];
    board[0].penalty_s = 5.0;
    rank(&mut board);
    assert_eq!(board[0].car, "b");
    assert_eq!(board[1].car, "a");
    assert!((board[1].gap_s.unwrap() - 4.0).abs() < 1e-12, "{:?}", board[1]);
    assert_eq!(board[1].time_text(), "60.000 + 5 pen.");
}
