//! Contacts: car on car, the track's edges, obstacles, and no tunnelling through any.

use super::*;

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
    assert!(r.leaderboard.iter().all(|s| s.status == RaceStatus::Running && s.incidents == 1));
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
            (RaceStatus::Retired, Some(RetireReason::Contact)),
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
    assert!(w.results().leaderboard.iter().all(|s| s.status == RaceStatus::Running));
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
