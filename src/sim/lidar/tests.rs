use std::f64::consts::{FRAC_PI_2, PI, TAU};

use super::*;

const KEY: NoiseKey = NoiseKey { seed: 7, tick: 3, car: 1 };

fn at(x: f64, y: f64, phi: f64) -> Place {
    Place { x, y, phi }
}

/// A closed loop of `n` points on a circle of radius `r` about the origin.
fn polygon(n: usize, r: f64) -> Vec<[f64; 2]> {
    (0..n).map(|k| (k as f64 * TAU / n as f64).sin_cos()).map(|(s, c)| [r * c, r * s]).collect()
}

fn scene<'a>(
    walls: &'a Walls,
    obstacles: &'a [Obstacle],
    others: &'a [Place],
    body: &'a Cuboid,
) -> Scene<'a> {
    let radius = f64::from(body.half_extents.x).hypot(f64::from(body.half_extents.y));
    Scene { walls, obstacles, body, body_radius: radius, others }
}

fn body() -> Cuboid {
    Cuboid::new(Vector::new(0.2, 0.125))
}

/// From the lidar at the origin, three beams: right, ahead, left.
fn three(mount_m: f64) -> LidarSpec {
    LidarSpec { beams: 3, fov_rad: PI, mount_m, ..LidarSpec::default() }
}

fn close(got: f32, want: f64) {
    assert!((f64::from(got) - want).abs() < 1e-4, "{got} against {want}");
}

fn all_close(got: &[f32], want: &[f64]) {
    assert_eq!(got.len(), want.len());
    got.iter().zip(want).for_each(|(&g, &w)| close(g, w));
}

#[test]
fn a_beam_reads_the_distance_to_a_wall_an_obstacle_and_a_car() {
    let square = [[5.0, -5.0], [5.0, 5.0], [-5.0, 5.0], [-5.0, -5.0]];
    let walls = Walls::of(&[&square]);
    let b = body();
    let mut out = Vec::new();
    // Walls only: 5 m each way; mounted 0.2 m ahead of a car facing +y, 4.8 m ahead.
    scan(&three(0.0), &scene(&walls, &[], &[], &b), &at(0.0, 0.0, 0.0), KEY, &mut out);
    out.iter().for_each(|&r| close(r, 5.0));
    scan(&three(0.2), &scene(&walls, &[], &[], &b), &at(0.0, 0.0, FRAC_PI_2), KEY, &mut out);
    all_close(&out, &[5.0, 4.8, 5.0]);
    // A ball of 0.5 m at 3 m ahead: its near side; one off the beam is not seen.
    let ball =
        [Obstacle { x: 3.0, y: 0.0, radius: 0.5 }, Obstacle { x: 0.0, y: -2.0, radius: 0.1 }];
    scan(&three(0.0), &scene(&walls, &ball, &[], &b), &at(0.0, 0.0, 0.0), KEY, &mut out);
    all_close(&out, &[1.9, 2.5, 5.0]);
    // A car 4 m ahead: its rear at 3.8 m; turned across the beam, its side at 3.875 m.
    let ahead = [at(4.0, 0.0, 0.0)];
    scan(&three(0.0), &scene(&walls, &[], &ahead, &b), &at(0.0, 0.0, 0.0), KEY, &mut out);
    close(out[1], 3.8);
    let across = [at(4.0, 0.0, FRAC_PI_2)];
    scan(&three(0.0), &scene(&walls, &[], &across, &b), &at(0.0, 0.0, 0.0), KEY, &mut out);
    close(out[1], 3.875);
    // Nothing within range: the range.
    let far = LidarSpec { range_m: 2.0, ..three(0.0) };
    scan(&far, &scene(&walls, &[], &[], &b), &at(0.0, 0.0, 0.0), KEY, &mut out);
    out.iter().for_each(|&r| assert_eq!(r, 2.0));
}

#[test]
fn no_beam_passes_through_a_joint() {
    // A 64-gon of radius 3: from its centre, every beam of a full fan, and one aimed exactly at
    // each vertex, meets the chord it points at, at the analytic distance.
    let (n, r) = (64, 3.0);
    let walls = Walls::of(&[&polygon(n, r)]);
    let b = body();
    let chord = |a: f64| {
        let half = PI / n as f64;
        let k = (a.rem_euclid(TAU) / (2.0 * half)).floor();
        let mid = (2.0 * k + 1.0) * half;
        r * half.cos() / (a - mid).cos()
    };
    let fan = LidarSpec { beams: 1081, fov_rad: TAU, mount_m: 0.0, ..LidarSpec::default() };
    let mut out = Vec::new();
    scan(&fan, &scene(&walls, &[], &[], &b), &at(0.0, 0.0, 0.0), KEY, &mut out);
    for (i, &got) in out.iter().enumerate() {
        close(got, chord(fan.beam_angle(i)));
    }
    let at_vertices = LidarSpec { beams: n + 1, ..fan };
    scan(&at_vertices, &scene(&walls, &[], &[], &b), &at(0.0, 0.0, -PI), KEY, &mut out);
    out.iter().for_each(|&got| close(got, r));
}

#[test]
fn on_every_paper_track_every_beam_meets_a_wall() {
    let b = body();
    for name in ["paper-track1", "paper-track2", "paper-track3"] {
        let path = format!("{}/tracks/{name}.csv", env!("CARGO_MANIFEST_DIR"));
        let text = std::fs::read_to_string(&path).unwrap();
        let track = Track::from_csv_str(name, &text, Track::DEFAULT_SPACING).unwrap();
        let walls = Walls::new(&track);
        // A range past the track's far corner: from inside the closed track, every beam meets
        // a wall before it, so a beam that reads the range went through one.
        let edges = track.boundaries();
        let points = || edges.left.iter().chain(&edges.right);
        let span = |k: usize| {
            let (lo, hi) =
                points().fold((f64::MAX, f64::MIN), |(l, h), p| (l.min(p[k]), h.max(p[k])));
            hi - lo
        };
        let range_m = span(0).hypot(span(1)) + 1.0;
        let spec = LidarSpec { range_m, ..LidarSpec::default() };
        let mut out = Vec::new();
        for i in (0..track.len()).step_by(7) {
            let [x, y] = track.point(i);
            let me = at(x, y, track.heading(i));
            scan(&spec, &scene(&walls, &[], &[], &b), &me, KEY, &mut out);
            let (lo, hi) = out.iter().fold((f32::MAX, 0f32), |(lo, hi), &r| (lo.min(r), hi.max(r)));
            assert!(lo > 0.0 && f64::from(hi) < range_m, "{name} at {i}: ranges {lo} to {hi}");
        }
    }
}

#[test]
fn noise_is_seeded_has_its_sigma_and_stays_in_range() {
    let walls = Walls::of(&[&polygon(256, 3.0)]);
    let b = body();
    let spec = LidarSpec { sigma_m: 0.01, mount_m: 0.0, fov_rad: TAU, ..LidarSpec::default() };
    let exact = LidarSpec { sigma_m: 0.0, ..spec };
    let s = scene(&walls, &[], &[], &b);
    let (mut truth, mut noisy, mut again) = (Vec::new(), Vec::new(), Vec::new());
    scan(&exact, &s, &at(0.0, 0.0, 0.0), KEY, &mut truth);
    scan(&spec, &s, &at(0.0, 0.0, 0.0), KEY, &mut noisy);
    let e: Vec<f64> = truth.iter().zip(&noisy).map(|(t, n)| f64::from(n - t)).collect();
    let rms = (e.iter().map(|v| v * v).sum::<f64>() / e.len() as f64).sqrt();
    assert!((rms / 0.01 - 1.0).abs() < 0.1, "rms {rms}");
    scan(&spec, &s, &at(0.0, 0.0, 0.0), KEY, &mut again);
    assert_eq!(noisy, again, "the same key draws the same noise");
    scan(&spec, &s, &at(0.0, 0.0, 0.0), NoiseKey { tick: 4, ..KEY }, &mut again);
    assert_ne!(noisy, again);
    scan(&spec, &s, &at(0.0, 0.0, 0.0), NoiseKey { car: 2, ..KEY }, &mut again);
    assert_ne!(noisy, again);
    // Far beyond the range, the noise cannot push a reading past it.
    let short = LidarSpec { range_m: 1.0, sigma_m: 0.5, ..spec };
    scan(&short, &s, &at(0.0, 0.0, 0.0), KEY, &mut again);
    assert!(again.iter().all(|&r| (0.0..=1.0).contains(&r)));
}

#[test]
fn scans_come_every_k_ticks_and_bad_specs_name_their_field() {
    let spec = LidarSpec { every: 3, ..LidarSpec::default() };
    let ticks: Vec<u64> = (0..10).filter(|&k| spec.scans_at(k)).collect();
    assert_eq!(ticks, [0, 3, 6, 9]);
    assert!(LidarSpec::default().validate().is_ok());
    let cases = [
        (LidarSpec { beams: 1, ..LidarSpec::default() }, "beams"),
        (LidarSpec { fov_rad: 7.0, ..LidarSpec::default() }, "fov_rad"),
        (LidarSpec { range_m: f64::NAN, ..LidarSpec::default() }, "range_m"),
        (LidarSpec { sigma_m: -1.0, ..LidarSpec::default() }, "sigma_m"),
        (LidarSpec { mount_m: 2.0, ..LidarSpec::default() }, "mount_m"),
        (LidarSpec { every: 0, ..LidarSpec::default() }, "every"),
    ];
    for (spec, field) in cases {
        assert_eq!(spec.validate().unwrap_err().0, field);
    }
    // The middle beam of an odd fan points ahead; the first is on the right.
    let d = LidarSpec { beams: 1081, ..LidarSpec::default() };
    assert_eq!(d.beam_angle(540), 0.0);
    assert!((d.beam_angle(0) + 2.35).abs() < 1e-12);
}

#[test]
fn bearings_are_within_their_error_all_round() {
    let mut worst = 0.0f64;
    for k in 0..100_000 {
        let a = -PI + TAU * k as f64 / 100_000.0;
        for r in [1e-3, 0.7, 13.0] {
            let (y, x) = (r * a.sin(), r * a.cos());
            worst = worst.max((bearing(y, x) - y.atan2(x)).abs());
        }
    }
    assert!(worst < BEARING_ERROR / 2.0, "{worst}");
    assert_eq!(bearing(0.0, 0.0), 0.0);
}
