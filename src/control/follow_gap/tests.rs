//! The controller on synthetic scans laid out as the race's lidar (1080 beams over 4.7 rad,
//! 10 m, 0.2 m ahead of the centre of gravity), ranges drawn from simple scenes.

use super::*;

const BEAMS: usize = 1080;
const FOV: f64 = 4.7;
const RANGE: f64 = 10.0;

fn step_rad() -> f64 {
    FOV / (BEAMS - 1) as f64
}

fn bearing(i: usize) -> f64 {
    -0.5 * FOV + i as f64 * step_rad()
}

/// The ranges of a scene: `f(bearing)`, capped at the lidar's range.
fn ranges(f: impl Fn(f64) -> f64) -> Vec<f32> {
    (0..BEAMS).map(|i| f(bearing(i)).min(RANGE) as f32).collect()
}

fn view(ranges: &[f32]) -> ScanView<'_> {
    ScanView {
        tick: 0,
        angle_min_rad: -0.5 * FOV,
        angle_step_rad: step_rad(),
        range_m: RANGE,
        mount_m: 0.2,
        ranges,
    }
}

fn ftg() -> FollowTheGap {
    FollowTheGap::new(FollowTheGapTuning::default(), VehicleParams::default())
}

/// A straight corridor along the heading: walls `left` m to the left and `right` m to the
/// right of the lidar, open ahead and behind.
fn corridor(left: f64, right: f64) -> Vec<f32> {
    ranges(|a| match a.sin() {
        s if s > 1e-9 => left / s,
        s if s < -1e-9 => right / -s,
        _ => RANGE,
    })
}

#[test]
fn defaults_are_valid_and_each_bad_field_is_named() {
    let ok = FollowTheGapTuning::default();
    assert_eq!(ok.validate(), Ok(()));
    type Spoil = fn(&mut FollowTheGapTuning);
    let cases: [(&str, Spoil); 12] = [
        ("window_rad", |t| t.window_rad = 0.0),
        ("window_rad", |t| t.window_rad = 4.0),
        ("half_width_m", |t| t.half_width_m = f64::NAN),
        ("margin_m", |t| t.margin_m = -0.1),
        ("disparity_m", |t| t.disparity_m = 0.0),
        ("tie_m", |t| t.tie_m = f64::INFINITY),
        ("steer_gain", |t| t.steer_gain = -1.0),
        ("delta_max", |t| t.delta_max = 2.0),
        ("side_m", |t| t.side_m = -1.0),
        ("v_min", |t| t.v_min = 5.0),
        ("a_brake", |t| t.a_brake = 0.0),
        ("speed_gain", |t| t.speed_gain = -0.5),
    ];
    for (field, spoil) in cases {
        let mut t = ok.clone();
        spoil(&mut t);
        let (name, msg) = t.validate().expect_err(field);
        assert_eq!(name, field, "{msg}");
    }
}

#[test]
fn tuning_reads_partial_toml_and_rejects_unknown_keys() {
    let t: FollowTheGapTuning = toml::from_str("v_max = 3.0").unwrap();
    assert_eq!(t, FollowTheGapTuning { v_max: 3.0, ..Default::default() });
    assert!(toml::from_str::<FollowTheGapTuning>("bubble_m = 0.5").is_err());
}

#[test]
fn no_scan_coasts_straight() {
    let mut c = ftg();
    assert_eq!(c.step(None, 3.0), [0.0, 0.0]);
    assert!(c.choice().is_none());
    // Nor a scan it cannot read: one beam, or a step of zero.
    let one = [5.0f32];
    assert_eq!(c.step(Some(&view(&one)), 3.0), [0.0, 0.0]);
    let r = corridor(1.0, 1.0);
    let flat = ScanView { angle_step_rad: 0.0, ..view(&r) };
    assert_eq!(c.step(Some(&flat), 3.0), [0.0, 0.0]);
}

#[test]
fn in_a_corridor_it_steers_to_the_centre() {
    let mut c = ftg();
    // Centred: straight on, at top speed (nothing ahead).
    let r = corridor(1.0, 1.0);
    let [d, delta] = c.step(Some(&view(&r)), 2.0);
    assert!(delta.abs() < 0.01, "{delta}");
    assert!(d > 0.0 && c.choice().unwrap().v_ref == c.tuning().v_max, "{:?}", c.choice());
    // Right of the centre it steers left, left of it right; the farther off, the harder.
    let mut last = 0.0;
    for off in [0.3, 0.6, 0.9] {
        let r = corridor(1.0 + off, 1.0 - off);
        let delta = c.step(Some(&view(&r)), 2.0)[1];
        assert!(delta > last, "{off} m right of the centre: {delta}");
        last = delta;
        let r = corridor(1.0 - off, 1.0 + off);
        let mirror = c.step(Some(&view(&r)), 2.0)[1];
        assert!((mirror + delta).abs() < 0.01, "{off}: {delta} against {mirror}");
    }
}

#[test]
fn a_gap_to_the_left_is_steered_into() {
    // Everything 2 m away but an opening from 0.6 to 1.0 rad left that reads 8 m.
    let gap = (0.6, 1.0);
    let r = ranges(|a| if a > gap.0 && a < gap.1 { 8.0 } else { 2.0 });
    let mut c = ftg();
    let [d, delta] = c.step(Some(&view(&r)), 1.0);
    let choice = c.choice().unwrap();
    assert!(choice.bearing_rad > gap.0 && choice.bearing_rad < gap.1, "{choice:?}");
    assert_eq!(delta, c.tuning().steer_gain * choice.bearing_rad);
    // Turning: the speed of the lateral acceleration allowed on that curvature; driving from
    // 1 m/s, coasting from 3.5 m/s.
    let wheelbase = VehicleParams::default().lf + VehicleParams::default().lr;
    let v_turn = (c.tuning().a_lat_max * wheelbase / delta.tan()).sqrt();
    assert!((choice.v_ref - v_turn).abs() < 1e-12, "{choice:?}");
    assert!(d > 0.0);
    assert_eq!(c.step(Some(&view(&r)), 3.5)[0], 0.0);
}

#[test]
fn a_disparity_is_extended_by_the_half_width_and_the_target_keeps_clear_of_it() {
    // A near edge at 1.5 m up to 0.2 rad left of the heading, a gap at 6 m to 0.6 rad, then 3 m.
    let (edge, near, far_edge) = (0.2, 1.5, 0.6);
    let r = ranges(|a| match a {
        a if a < edge => near,
        a if a < far_edge => 6.0,
        _ => 3.0,
    });
    let mut c = ftg();
    c.step(Some(&view(&r)), 1.0);
    let t = c.tuning().clone();
    let reach = t.half_width_m + t.margin_m;
    // Beams past the edge, up to asin(reach / near) of it, read the edge's range.
    let first_far = (0..BEAMS).find(|&i| bearing(i) >= edge).unwrap();
    let k = ((reach / near).asin() / step_rad()).ceil() as usize;
    let ext = c.extended();
    assert!(ext[first_far..first_far + k].iter().all(|&v| f64::from(v) == near));
    assert_eq!(f64::from(ext[first_far + k]), 6.0);
    // The near side is untouched.
    assert!(ext[..first_far].iter().zip(&r).all(|(a, b)| a == b));
    // The ray to the target passes the edge's corner by at least the half-width (plus the
    // margin), where the middle of the raw gap would not.
    let choice = c.choice().unwrap();
    let pass = |bearing: f64| near * (bearing - edge).sin();
    assert!(pass(choice.bearing_rad) >= reach - 1e-9, "{choice:?}: {}", pass(choice.bearing_rad));
    let clear_of_far = far_edge - (reach / 3.0).asin();
    assert!(choice.bearing_rad < clear_of_far + 1e-9, "clear of the far edge too: {choice:?}");
    let bare = FollowTheGapTuning { half_width_m: 1e-3, margin_m: 0.0, ..t };
    let mut b = FollowTheGap::new(bare, VehicleParams::default());
    b.step(Some(&view(&r)), 1.0);
    assert!(pass(b.choice().unwrap().bearing_rad) < reach, "{:?}", b.choice());
}

#[test]
fn speed_falls_with_the_free_distance_ahead() {
    // A corridor 1 m either side, closed by a wall `ahead` m in front of the lidar.
    let closed = |ahead: f64| {
        ranges(move |a: f64| {
            let side = if a.sin().abs() > 1e-9 { 1.0 / a.sin().abs() } else { RANGE };
            let front = if a.cos() > 1e-9 { ahead / a.cos() } else { RANGE };
            side.min(front)
        })
    };
    let mut c = ftg();
    let mut last = f64::INFINITY;
    for ahead in [9.0, 4.0, 2.5, 0.6] {
        let r = closed(ahead);
        c.step(Some(&view(&r)), 2.0);
        let choice = c.choice().unwrap();
        assert!((choice.free_m - ahead).abs() < 1e-3, "{choice:?}");
        assert!(choice.v_ref < last, "{ahead}: {choice:?}");
        last = choice.v_ref;
    }
    assert_eq!(last, c.tuning().v_min);
}

#[test]
fn it_does_not_turn_into_something_beside_it() {
    // A gap to the right, and beside the car's right flank a wall 0.25 m from its axis (0.125
    // m from the body), from the lidar back: the side check (0.2 m) keeps the wheels straight.
    let r = ranges(|a| {
        let gap = if a > -1.0 && a < -0.5 { 8.0 } else { 2.0 };
        if a <= -FRAC_PI_2 {
            0.25 / -a.sin()
        } else {
            gap
        }
    });
    let tight = FollowTheGapTuning { margin_m: 0.05, side_m: 0.2, ..Default::default() };
    let mut c = FollowTheGap::new(tight.clone(), VehicleParams::default());
    assert_eq!(c.step(Some(&view(&r)), 1.0)[1], 0.0, "{:?}", c.choice());
    assert!(c.choice().unwrap().bearing_rad < -0.5, "the gap is the target: {:?}", c.choice());
    let off = FollowTheGapTuning { side_m: 0.0, ..tight };
    let mut c = FollowTheGap::new(off, VehicleParams::default());
    assert!(c.step(Some(&view(&r)), 1.0)[1] < 0.0);
}

#[test]
fn bad_ranges_are_read_as_near_or_as_the_range() {
    // Far right behind, a beam that is not a number reads 0 (and, as anything touching the
    // lidar, hides a quarter turn either side); straight ahead an infinite one reads the range.
    let mut r = corridor(1.0, 1.0);
    (r[10], r[540]) = (f32::NAN, f32::INFINITY);
    let mut c = ftg();
    let u = c.step(Some(&view(&r)), 1.0);
    assert!(u.iter().all(|v| v.is_finite()) && u[1].abs() < 0.01, "{u:?}");
    assert_eq!((c.extended()[10], c.extended()[540]), (0.0, 10.0));
    // One below zero reads 0.
    let mut r = corridor(1.0, 1.0);
    r[20] = -1.0;
    c.step(Some(&view(&r)), 1.0);
    assert_eq!(c.extended()[20], 0.0);
}
