//! Physical contact: impacts stop and deflect cars, walls hold, resting contacts rest.

use super::*;
use crate::model::{OMEGA, VY};

const PHYSICAL: ContactPolicy =
    ContactPolicy::Physical { restitution: 0.3, friction: 0.5, walls: true };

fn physical(contact: ContactPolicy, ids: &[&str]) -> World {
    world(track1(), vec![], RaceRules { contact, ..RaceRules::default() }, ids)
}

fn energy(x: &State) -> f64 {
    let p = VehicleParams::default();
    0.5 * p.m * (x[VX] * x[VX] + x[VY] * x[VY]) + 0.5 * p.iz * x[OMEGA] * x[OMEGA]
}

/// How far the body reaches outside the track (m; negative inside): its worst corner.
fn outside(w: &World, x: &State) -> f64 {
    let track = w.track();
    Body::default()
        .corners(x[PX], x[PY], x[PHI])
        .into_iter()
        .map(|c| track.excess(c, None))
        .fold(f64::NEG_INFINITY, f64::max)
}

/// The right edge of the first straight at x = 5 (y < 0).
fn right_edge(w: &World) -> f64 {
    let k = w.track().nearest_index([5.0, 0.0], None);
    -w.track().width_right(k)
}

/// At 10 m/s, 60° into the right edge, full throttle for 5 s: the body never crosses it (a
/// corner may reach the polyline's chord error past the track's own edge, never more); it is
/// deflected, and the contact is a track-limits incident with an impulse. Without walls the
/// same car leaves the track.
#[test]
fn a_car_driven_into_a_wall_at_10_mps_never_passes_it() {
    for walls in [true, false] {
        let contact = ContactPolicy::Physical { restitution: 0.3, friction: 0.5, walls };
        let mut w = physical(contact, &["a"]);
        let y = right_edge(&w) + 0.4;
        w.place(0, [5.0, y, -FRAC_PI_2 / 1.5, 10.0, 0.0, 0.0]);
        let mut worst = f64::NEG_INFINITY;
        run(
            &mut w,
            |w| {
                worst = worst.max(outside(w, &obs(w, 0)));
                vec![[1.0, 0.0]]
            },
            5.0,
        );
        if !walls {
            assert!(worst > 1.0, "no wall, and still on the track: {worst}");
            continue;
        }
        assert!(worst < 0.01, "through the wall by {worst} m");
        let r = w.results();
        let c = r.incidents.iter().find(|c| c.kind == IncidentKind::TrackLimits).expect("hit");
        assert!(c.impulse_ns.is_some_and(|j| j > 10.0), "{c:?}");
        // The normal closing speed at the corner: 10 m/s at 60° is 8.7 m/s, less the yaw.
        assert!(c.closing_speed_mps.is_some_and(|v| v > 5.0 && v < 10.5), "{c:?}");
    }
}

/// A car at rest touching a wall, or another car nose to tail, stays exactly where it is:
/// no impulse, no correction, no energy.
#[test]
fn cars_at_rest_in_contact_stay_at_rest() {
    let mut w = physical(PHYSICAL, &["a", "b", "c"]);
    let body = Body::default();
    // Car a against the right edge, a millimetre into it (within the slop).
    let y = right_edge(&w) + 0.5 * body.width - 0.001;
    let start = [
        [5.0, y, 0.0, 0.0, 0.0, 0.0],
        // b and c nose to tail, touching, in the middle of the straight.
        [8.0, 0.0, 0.0, 0.0, 0.0, 0.0],
        [8.0 + body.length - 0.0005, 0.0, 0.0, 0.0, 0.0, 0.0],
    ];
    for (i, x) in start.iter().enumerate() {
        w.place(i, *x);
    }
    assert!(outside(&w, &obs(&w, 0)) > -0.01, "a touches the edge");
    run(&mut w, |_| vec![[0.0, 0.0]; 3], 10.0);
    for (i, x) in start.iter().enumerate() {
        assert_eq!(obs(&w, i), *x, "car {i} moved");
    }
}

/// Full throttle straight into the wall from rest for 5 s: the car stays there, no
/// drift along or through it, and its energy at the end of every tick stays that of one
/// tick's push.
#[test]
fn a_car_pushing_against_a_wall_does_not_drift_or_jitter() {
    let mut w = physical(PHYSICAL, &["a"]);
    let body = Body::default();
    let y = right_edge(&w) + 0.5 * body.length + 0.0005;
    let start = [5.0, y, -FRAC_PI_2, 0.0, 0.0, 0.0];
    w.place(0, start);
    let mut most = 0.0f64;
    run(
        &mut w,
        |w| {
            let x = obs(w, 0);
            most = most.max(energy(&x));
            assert!((x[PX] - 5.0).abs() < 0.002 && (x[PY] - y).abs() < 0.003, "{x:?}");
            // Pressed on, the car sinks a few mm a tick and is pushed back out (poses
            // only): the heading moves by the f32 geometry's rounding, microradians.
            assert!((x[PHI] + FRAC_PI_2).abs() < 1e-4, "{x:?}");
            vec![[1.0, 0.0]]
        },
        5.0,
    );
    // One tick of full throttle from rest: about 0.1 m/s, 0.03 J.
    assert!(most < 0.1, "{most} J");
}

/// The rammer at full throttle into the parked car: it never drives through, the parked car
/// is pushed forward, and the incident keeps its judgement (a rear end, the rammer's fault)
/// with the impulse and the closing speed.
#[test]
fn ramming_under_physical_pushes_the_parked_car() {
    let (w, _) = ram(PHYSICAL, 1.0);
    let r = w.results();
    let (parked, rammer) = (obs(&w, 0), obs(&w, 1));
    assert!(parked[PX] > 5.3, "parked not pushed: {parked:?}");
    assert!(rammer[PX] < parked[PX] - 0.39, "through: {rammer:?} {parked:?}");
    let c = r.incidents.iter().find(|c| c.kind == IncidentKind::CarCar).expect("contact");
    assert!(c.max_penetration_m < 0.005, "{c:?}");
    assert!(c.impulse_ns.is_some_and(|j| j > 1.0), "{c:?}");
    assert!(c.closing_speed_mps.is_some_and(|v| v > 1.0 && v < 5.0), "{c:?}");
    // Square from behind: a push, no spin.
    assert!(c.peak_yaw_rate_radps.is_some_and(|r| r < 1.0) && !c.spun(), "{c:?}");
    let f = c.fault.as_ref().expect("judged");
    assert_eq!((f.kind, f.at_fault.as_deref()), (FaultKind::RearEnd, Some("rammer")));
    assert!(r.leaderboard.iter().all(|s| s.status == RaceStatus::Running));
}

/// Two cars head on at 6.5 m/s each (over 10 m/s closing), slightly offset: they never pass
/// through each other, they spin off the hit, and no energy appears from it.
#[test]
fn a_head_on_at_10_mps_closing_does_not_tunnel_and_spins_the_cars() {
    let contact = ContactPolicy::Physical { restitution: 0.3, friction: 0.5, walls: false };
    let mut w = physical(contact, &["a", "b"]);
    w.place(0, [4.5, 0.05, 0.0, 6.5, 0.0, 0.0]);
    w.place(1, [6.5, -0.05, PI, 6.5, 0.0, 0.0]);
    let car = Shapes::new(&Body::default(), &[], w.track()).car;
    let mut deepest = 0.0f64;
    let mut before = energy(&obs(&w, 0)) + energy(&obs(&w, 1));
    let mut spin = 0.0f64;
    while w.time() < 1.0 {
        w.step(&[[0.0, 0.0], [0.0, 0.0]]);
        let (a, b) = (obs(&w, 0), obs(&w, 1));
        let pa = Place { x: a[PX], y: a[PY], phi: a[PHI] };
        let pb = Place { x: b[PX], y: b[PY], phi: b[PHI] };
        if let Some(d) = clearance(&pa, &car, &pb, &car, 0.0) {
            deepest = deepest.min(d);
        }
        // Coasting: the plant only takes energy, and so must the impact.
        let now = energy(&a) + energy(&b);
        assert!(now <= before + 1e-9, "{before} -> {now} at {}", w.time());
        before = now;
        spin = spin.max(a[OMEGA].abs()).max(b[OMEGA].abs());
        assert!(a[PX] < b[PX], "passed through: {a:?} {b:?}");
    }
    assert!(deepest > -0.005, "{deepest}");
    assert!(spin > 0.5, "no yaw from an offset hit: {spin}");
    let c = &w.results().incidents[0];
    // Head on: the closing speed at the point is all of the relative speed (the tick's end
    // against its start: a little less).
    assert!(c.relative_speed_mps > 10.0, "{c:?}");
    let rel = c.relative_speed_mps;
    assert!(c.closing_speed_mps.is_some_and(|v| v > 0.9 * rel && v <= rel), "{c:?}");
    // The incident watched the yaw rates from its first impulse, at every tick's end, as this
    // loop did (still within the window at 1 s).
    assert_eq!(c.peak_yaw_rate_radps, Some(spin), "{c:?}");
    assert_eq!(c.spun(), spin > crate::sim::SPIN_YAW_RATE_RADPS);
    // The collision report counts it, with the impulse and the peak in their columns.
    let md = crate::sim::collisions_md(&w.results());
    let spins = if c.spun() { "1 spin" } else { "0 spins" };
    let head = format!("1 incident: 1 car–car, 0 car–obstacle, 0 track limits; {spins} (");
    assert!(md.contains(&head), "{md}");
    let cells = format!(" {:.2} | {:.2}", c.impulse_ns.unwrap(), spin);
    assert!(
        md.contains("| Impulse (N·s) | Peak yaw rate (rad/s) |") && md.contains(&cells),
        "{md}"
    );
}
