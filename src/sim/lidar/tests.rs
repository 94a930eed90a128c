use std::f64::consts::{FRAC_PI_2, PI, TAU};

use super::*;
use crate::stats::hash_uniform;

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

/// The scan as it was first written, kept as the reference the fast path must equal bit for
/// bit: every wall segment within range swept in turn, with no culling at all.
fn scan_all_segments(lidar: &Lidar, scene: &Scene, me: &Place, out: &mut Vec<f32>) {
    fn bearing(y: f64, x: f64) -> f64 {
        let (ax, ay) = (x.abs(), y.abs());
        let (num, den) = if ay > ax { (ax, ay) } else { (ay, ax) };
        if den == 0.0 {
            return 0.0;
        }
        let z = num / den;
        let z2 = z * z;
        let poly = (-0.01172120f64).mul_add(z2, 0.05265332);
        let poly = poly.mul_add(z2, -0.11643287).mul_add(z2, 0.19354346);
        let mut a = z * poly.mul_add(z2, -0.33262347).mul_add(z2, 0.99997726);
        if ay > ax {
            a = FRAC_PI_2 - a;
        }
        if x < 0.0 {
            a = PI - a;
        }
        if y < 0.0 {
            -a
        } else {
            a
        }
    }
    fn wrap_pi(a: f64) -> f64 {
        (a + PI).rem_euclid(TAU) - PI
    }
    fn for_beams(first: f64, step: f64, n: usize, from: f64, span: f64, mut f: impl FnMut(usize)) {
        let hair = 5.0 * BEARING_ERROR;
        let lo = (from - first).rem_euclid(TAU) - hair;
        let hi = lo + span + 2.0 * hair;
        for shift in [-TAU, 0.0, TAU] {
            let (a, b) = (((lo + shift) / step).ceil(), ((hi + shift) / step).floor());
            let (a, b) = (a.max(0.0), b.min((n - 1) as f64));
            if a > b {
                continue;
            }
            for i in a as usize..=b as usize {
                f(i);
            }
        }
    }
    let spec = &lidar.spec;
    assert_eq!(spec.sigma_m, 0.0, "the reference has no noise");
    let (s, c) = me.phi.sin_cos();
    let o = [me.x + spec.mount_m * c, me.y + spec.mount_m * s];
    let range = spec.range_m;
    let mut best = vec![range; spec.beams];
    let dirs: Vec<[f64; 2]> =
        lidar.beams.iter().map(|&(bc, bs)| [c * bc - s * bs, s * bc + c * bs]).collect();
    let first = me.phi - 0.5 * spec.fov_rad;
    let step = spec.fov_rad / (spec.beams - 1) as f64;
    let reach = range + scene.walls.longest;
    for w in &scene.walls.segments {
        let (p, q) = ([w[0] - o[0], w[1] - o[1]], [w[2] - o[0], w[3] - o[1]]);
        if p[0].abs() > reach || p[1].abs() > reach {
            continue;
        }
        let e = [q[0] - p[0], q[1] - p[1]];
        let (bp, bq) = (bearing(p[1], p[0]), bearing(q[1], q[0]));
        let mut span = wrap_pi(bq - bp);
        let mut from = bp;
        if span < 0.0 {
            (from, span) = (bq, -span);
        }
        for_beams(first, step, spec.beams, from, span, |i| {
            let d = dirs[i];
            let den = d[0] * e[1] - d[1] * e[0];
            if den == 0.0 {
                return;
            }
            let t = (p[0] * e[1] - p[1] * e[0]) / den;
            let u = (p[0] * d[1] - p[1] * d[0]) / den;
            if t >= 0.0 && (0.0..=1.0).contains(&u) && t < best[i] {
                best[i] = t;
            }
        });
    }
    let mut shapes = |x: f64, y: f64, r: f64, cast: &dyn Fn(&Ray, f32) -> Option<f32>| {
        let (dx, dy) = (x - o[0], y - o[1]);
        let dist = dx.hypot(dy);
        if dist - r > range {
            return;
        }
        let (from, span) = if dist <= r {
            (0.0, TAU)
        } else {
            let half = (r / dist).asin();
            (dy.atan2(dx) - half, 2.0 * half)
        };
        let origin = Vector::new(o[0] as f32, o[1] as f32);
        for_beams(first, step, spec.beams, from, span, |i| {
            let ray = Ray::new(origin, Vector::new(dirs[i][0] as f32, dirs[i][1] as f32));
            if let Some(t) = cast(&ray, best[i] as f32) {
                best[i] = best[i].min(f64::from(t));
            }
        });
    };
    for b in scene.obstacles {
        let (pose, ball) = (Pose::translation(b.x as f32, b.y as f32), Ball::new(b.radius as f32));
        shapes(b.x, b.y, b.radius, &|ray, max| ball.cast_ray(&pose, ray, max, true));
    }
    for p in scene.others {
        let pose = Pose::new(Vector::new(p.x as f32, p.y as f32), p.phi as f32);
        let body = scene.body;
        shapes(p.x, p.y, scene.body_radius, &|ray, max| body.cast_ray(&pose, ray, max, true));
    }
    out.clear();
    out.extend(best.iter().map(|&r| r as f32));
}

/// The three paper tracks, built as a race builds them.
fn paper_tracks() -> Vec<Track> {
    ["paper-track1", "paper-track2", "paper-track3"]
        .iter()
        .map(|name| {
            let path = format!("{}/tracks/{name}.csv", env!("CARGO_MANIFEST_DIR"));
            let text = std::fs::read_to_string(&path).unwrap();
            Track::from_csv_str(name, &text, Track::DEFAULT_SPACING).unwrap()
        })
        .collect()
}

#[test]
fn a_scan_equals_the_sweep_over_every_segment_on_and_off_the_track() {
    // Random poses on every paper track: on the track, past either edge (the half-width is
    // 2 m), exactly on an edge's vertex or on a segment between two, and anywhere in the
    // track's box (the infield, outside); headings at random. Every range must be the
    // all-segments sweep's to the bit, with and without other cars and obstacles near by.
    let b = body();
    let u = |k: u64, j: u64| hash_uniform(11, k, j);
    let specs = [
        LidarSpec::default(),
        LidarSpec {
            beams: 1081,
            fov_rad: TAU,
            range_m: 30.0,
            mount_m: 0.0,
            ..LidarSpec::default()
        },
        LidarSpec { beams: 90, fov_rad: 1.0, range_m: 3.0, ..LidarSpec::default() },
    ];
    let (mut got, mut want) = (Vec::new(), Vec::new());
    let mut poses = 0;
    for (t, track) in paper_tracks().iter().enumerate() {
        let walls = Walls::new(track);
        let edges = track.boundaries();
        let points: Vec<[f64; 2]> = edges.left.iter().chain(&edges.right).copied().collect();
        let (lo, hi) = points.iter().fold(([f64::MAX; 2], [f64::MIN; 2]), |(lo, hi), p| {
            ([lo[0].min(p[0]), lo[1].min(p[1])], [hi[0].max(p[0]), hi[1].max(p[1])])
        });
        for k in 0..400u64 {
            let key = (t as u64) << 32 | k;
            // Headings up to five turns on, as after laps (the remainder's every path).
            let phi = TAU * u(key, 0) - PI + TAU * (u(key, 6) * 6.0).floor();
            let spec = &specs[k as usize % specs.len()];
            let lidar = Lidar::new(*spec);
            // The lidar's own point, then the car's centre behind it.
            let o = match k % 4 {
                0 | 1 => {
                    let i = (u(key, 1) * track.len() as f64) as usize;
                    let [x, y] = track.point(i);
                    let (s, c) = track.heading(i).sin_cos();
                    let off = 6.0 * u(key, 2) - 3.0;
                    [x - s * off, y + c * off]
                }
                2 => {
                    let i = (u(key, 1) * points.len() as f64) as usize;
                    let (p, q) = (points[i], points[(i + 1) % points.len()]);
                    let f = if k % 8 == 2 { 0.0 } else { u(key, 2) };
                    [p[0] + f * (q[0] - p[0]), p[1] + f * (q[1] - p[1])]
                }
                _ => [lo[0] + (hi[0] - lo[0]) * u(key, 1), lo[1] + (hi[1] - lo[1]) * u(key, 2)],
            };
            let (s, c) = phi.sin_cos();
            let me = at(o[0] - spec.mount_m * c, o[1] - spec.mount_m * s, phi);
            let near = |j: u64| {
                let (r, a) = (4.0 * u(key, 10 + j), TAU * u(key, 20 + j));
                (o[0] + r * a.cos(), o[1] + r * a.sin())
            };
            let others: Vec<Place> =
                (0..3).map(near).map(|(x, y)| at(x, y, TAU * u(key, 30))).collect();
            let obstacles: Vec<Obstacle> =
                (3..5).map(near).map(|(x, y)| Obstacle { x, y, radius: 0.3 }).collect();
            for (others, obstacles) in [(&[][..], &[][..]), (&others[..], &obstacles[..])] {
                let s = scene(&walls, obstacles, others, &b);
                lidar.scan(&s, &me, KEY, &mut got);
                scan_all_segments(&lidar, &s, &me, &mut want);
                assert_eq!(got.len(), want.len());
                let differ = got.iter().zip(&want).position(|(g, w)| g.to_bits() != w.to_bits());
                if let Some(i) = differ {
                    let (g, w) = (got[i], want[i]);
                    panic!("track {t}, pose {k} at {o:?}, {phi} rad: beam {i} reads {g}, not {w}");
                }
                poses += 1;
            }
        }
    }
    assert_eq!(poses, 2400);
}

#[test]
fn the_remainder_of_a_turn_is_the_librarys_to_the_bit() {
    let same = |x: f64| {
        let (got, want) = (rem_tau(x), x.rem_euclid(TAU));
        assert!(got.to_bits() == want.to_bits() || (got.is_nan() && want.is_nan()), "{x}");
        let (got, want) = (wrap_pi(x), (x + PI).rem_euclid(TAU) - PI);
        assert!(got.to_bits() == want.to_bits() || (got.is_nan() && want.is_nan()), "{x}");
    };
    // What the remainder's exactness rests on: three turns are a float.
    assert_eq!(3.0 * TAU - 2.0 * TAU, TAU);
    // Whole turns and their neighbours a few floats either way, where the whole turns and the
    // remainder's sign decide; then at random, up to six turns either way.
    for k in -6..=6 {
        let at = f64::from(k) * TAU;
        let mut up = at;
        let mut down = at;
        for _ in 0..4 {
            same(up);
            same(down);
            (up, down) = (up.next_up(), down.next_down());
        }
    }
    for x in [0.0, -0.0, 3.0 * TAU, -3.0 * TAU, f64::NAN, f64::INFINITY, f64::NEG_INFINITY, 1e300] {
        same(x);
    }
    for k in 0..200_000 {
        same(12.0 * TAU * (hash_uniform(5, k, 0) - 0.5));
    }
}
