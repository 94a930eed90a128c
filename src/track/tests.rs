use super::boundary::edge;
use super::project::{dist2, segment_foot};
use super::*;

const T1: &str = include_str!("../../tracks/paper-track1.csv");
const T2: &str = include_str!("../../tracks/paper-track2.csv");
const T3: &str = include_str!("../../tracks/paper-track3.csv");

/// (name, text, length, min radius) from tracks/README.md.
const PAPER: [(&str, &str, f64, f64); 3] = [
    ("paper-track1", T1, 110.5, 2.1),
    ("paper-track2", T2, 108.5, 2.5),
    ("paper-track3", T3, 104.6, 1.7),
];

fn load(text: &str) -> Track {
    Track::from_csv_str("t", text, Track::DEFAULT_SPACING).expect("paper track loads")
}

fn normal(t: &Track, i: usize) -> [f64; 2] {
    let (s, c) = t.heading(i).sin_cos();
    [-s, c]
}

fn offset(t: &Track, i: usize, d: f64) -> [f64; 2] {
    let (p, n) = (t.point(i), normal(t, i));
    [p[0] + d * n[0], p[1] + d * n[1]]
}

/// Distance to the centre-line polyline over every segment: the reference for the fast paths.
fn brute_distance(t: &Track, p: [f64; 2]) -> f64 {
    (0..t.len())
        .map(|i| {
            let (_, q) = segment_foot(t.point(i), t.point(i + 1), p);
            dist2(p, q).sqrt()
        })
        .fold(f64::INFINITY, f64::min)
}

fn err(text: &str) -> TrackError {
    Track::from_csv_str("bad", text, 0.1).expect_err("must be rejected")
}

const SQUARE: &str = "# x_m,y_m,w_tr_right_m,w_tr_left_m\n0,0,1,1\n4,0,1,1\n4,4,1,1\n0,4,1,1\n";

/// Measured minimum radii (m) with the seam closed; see `readme_radii_of_tracks_1_and_3_are_the_seam`.
const MIN_RADIUS: [f64; 3] = [2.56, 2.52, 2.51];

#[test]
fn paper_tracks_match_the_readme() {
    for (j, (name, text, length, readme_radius)) in PAPER.into_iter().enumerate() {
        let t = load(text);
        assert!((t.length() - length).abs() < 0.005 * length, "{name}: length {}", t.length());
        assert_eq!(t.len(), (t.length() / 0.1).round() as usize);
        assert!((t.spacing() - 0.1).abs() < 1e-3);
        let r = t.min_radius();
        assert!((r - MIN_RADIUS[j]).abs() < 0.02 * MIN_RADIUS[j], "{name}: min radius {r}");
        if j == 1 {
            assert!((r - readme_radius).abs() < 0.02 * readme_radius, "{name}: min radius {r}");
        }
        assert!(t.signed_area() > 0.0, "{name} must be anticlockwise");
        assert_eq!(t.point(0), [0.0, 0.0], "{name} starts at the origin");
        assert!(t.heading(0).abs() < 0.035, "{name} starts heading +x: {}", t.heading(0));
        assert_eq!(t.point(t.len() + 3), t.point(3), "indices wrap");
        assert_eq!(t.max_half_width(), 2.0);
        assert!(t.tight_spots().is_empty(), "{name} is nowhere tighter than its half-width");
    }
}

/// The 1 m-chord radii of 2.1 m and 1.7 m in the README are the start line, where the lap
/// runs 5-7 cm past its first row and 2-8 cm beside it; elsewhere no paper track bends
/// tighter than 2.5 m. Closing the seam (see `seam`) removes that kink.
#[test]
fn readme_radii_of_tracks_1_and_3_are_the_seam() {
    for (name, text, _, readme_radius) in PAPER {
        let rows = parse::parse_rows(text).unwrap();
        let n = rows.len();
        let chord_radius = |i: usize| {
            let (a, b, c) = (rows[(i + n - 5) % n].p, rows[i].p, rows[(i + 5) % n].p);
            let cross = (b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0]);
            parse::dist(a, b) * parse::dist(b, c) * parse::dist(c, a) / (2.0 * cross.abs())
        };
        let (i_min, r_min) =
            (0..n).map(|i| (i, chord_radius(i))).min_by(|a, b| a.1.total_cmp(&b.1)).unwrap();
        assert!((r_min - readme_radius).abs() < 0.05 * readme_radius, "{name}: {r_min}");
        let away = (10..n - 10).map(chord_radius).fold(f64::INFINITY, f64::min);
        assert!(away > 2.5, "{name}: {away}");
        if name != "paper-track2" {
            assert!(i_min + 10 > n, "{name}: the raw minimum is at the seam (row {i_min} of {n})");
        }
    }
    let fixes: Vec<SeamFix> = PAPER.iter().map(|(_, text, ..)| load(text).seam_fix()).collect();
    assert_eq!(fixes.iter().map(|f| f.dropped_rows).collect::<Vec<_>>(), [1, 0, 1]);
    for (f, expect) in fixes.iter().zip([0.0228, 0.0001, 0.0843]) {
        assert!((f.lateral_shift_m - expect).abs() < 1e-3, "{f:?}");
    }
}

/// A rounded equilateral triangle (anticlockwise, 20 m sides) whose first corner has radius
/// `r0` and the others 5 m, 2 m wide on each side, sampled every 0.1 m. It starts at the
/// tangent point leaving the first corner, at the origin heading +x; the corner's vertex is
/// at (-r0 √3, 0).
fn rounded_triangle(r0: f64) -> Track {
    let radii = [r0, 5.0, 5.0];
    let t = |r: f64| r * 3.0_f64.sqrt();
    let mut out = String::new();
    let (mut p, mut th) = ([0.0_f64, 0.0_f64], 0.0_f64);
    for i in 0..3 {
        let (r_next, r_this) = (radii[(i + 1) % 3], radii[i]);
        let straight = 20.0 - t(r_this) - t(r_next);
        let arc = r_next * 2.0 * std::f64::consts::FRAC_PI_3;
        let (ns, na) = ((straight / 0.1).round() as usize, (arc / 0.1).round() as usize);
        for j in 0..ns {
            let s = j as f64 * straight / ns as f64;
            out += &format!("{},{},2,2\n", p[0] + s * th.cos(), p[1] + s * th.sin());
        }
        p = [p[0] + straight * th.cos(), p[1] + straight * th.sin()];
        let c = [p[0] - r_next * th.sin(), p[1] + r_next * th.cos()];
        for j in 0..na {
            let a = th + j as f64 * 2.0 * std::f64::consts::FRAC_PI_3 / na as f64;
            out += &format!("{},{},2,2\n", c[0] + r_next * a.sin(), c[1] - r_next * a.cos());
        }
        th += 2.0 * std::f64::consts::FRAC_PI_3;
        p = [c[0] + r_next * th.sin(), c[1] - r_next * th.cos()];
    }
    Track::from_csv_str("triangle", &out, 0.1).expect("triangle loads")
}

#[test]
fn a_corner_tighter_than_the_half_width_is_found() {
    let t = rounded_triangle(1.5);
    let per_radius = 2.0 * std::f64::consts::FRAC_PI_3 - 2.0 * 3.0_f64.sqrt();
    assert!((t.length() - (60.0 + 11.5 * per_radius)).abs() < 0.01, "{}", t.length());
    assert_eq!(t.seam_fix().dropped_rows, 0);
    assert!(t.seam_fix().lateral_shift_m < 0.005, "{:?}", t.seam_fix());
    assert!((t.min_radius() - 1.5).abs() < 0.05, "{}", t.min_radius());
    let tight = t.tight_spots();
    assert!(tight.len() > 10, "{}", tight.len());
    assert!(tight.iter().all(|&i| t.curvature(i) > 0.0 && t.s(i) > t.length() - 3.5));
    assert!(rounded_triangle(2.5).tight_spots().is_empty());
}

#[test]
fn curvature_of_a_circle() {
    let r = 5.0;
    let text: String = (0..300)
        .map(|j| {
            let a = j as f64 / 300.0 * std::f64::consts::TAU;
            format!("{},{},1.0,1.5\n", r * a.cos(), r * a.sin())
        })
        .collect();
    let t = Track::from_csv_str("circle", &text, 0.1).unwrap();
    for i in 0..t.len() {
        assert!((t.curvature(i) - 1.0 / r).abs() < 0.01 / r, "kappa {}", t.curvature(i));
        assert_eq!((t.width_left(i), t.width_right(i)), (1.5, 1.0));
    }
    assert!((t.length() - std::f64::consts::TAU * r).abs() < 0.01);
}

#[test]
fn resampling_closes_evenly_at_any_spacing() {
    let t = Track::from_csv_str("sq", SQUARE, 0.3).unwrap();
    assert_eq!(t.length(), 16.0);
    assert_eq!(t.len(), 53);
    assert!((t.spacing() - 16.0 / 53.0).abs() < 1e-12);
    assert!(t.signed_area() > 0.0);
    // The point at s = 5.0 lies on the second side of the square.
    let p = t.point_at(5.0);
    assert!((p[0] - 4.0).abs() < 1e-12 && (p[1] - 1.0).abs() < 1e-12, "{p:?}");
}

#[test]
fn bad_rows_name_their_line_and_field() {
    let e = err("# header\n0,0,1,1\n1,0,1\n");
    assert_eq!(e, TrackError::FieldCount { line: 3, found: 3, text: "1,0,1".into() });
    assert!(e.to_string().contains("line 3"), "{e}");

    let e = err("0,0,1,1\n\n1,0,1,abc\n");
    assert!(matches!(e, TrackError::NotANumber { line: 3, field: "w_tr_left_m", .. }), "{e:?}");
    assert!(e.to_string().contains("line 3, field w_tr_left_m"), "{e}");

    let e = err("0,0,1,1\n1,NaN,1,1\n");
    assert!(matches!(e, TrackError::NonFinite { line: 2, field: "y_m", .. }), "{e:?}");
    let e = err("0,0,1,1\ninf,0,1,1\n");
    assert!(matches!(e, TrackError::NonFinite { line: 2, field: "x_m", .. }), "{e:?}");

    let e = err("0,0,1,1\n1,0,0,1\n");
    assert!(matches!(e, TrackError::NonPositiveWidth { line: 2, field: "w_tr_right_m", .. }));
    let e = err("0,0,1,1\n1,0,1,-2\n");
    assert!(matches!(e, TrackError::NonPositiveWidth { line: 2, field: "w_tr_left_m", .. }));
    assert!(e.to_string().contains("line 2, field w_tr_left_m"), "{e}");
}

#[test]
fn bad_shapes_are_named() {
    assert_eq!(err(""), TrackError::TooFewPoints { found: 0 });
    assert_eq!(err("# only\n0,0,1,1\n1,0,1,1\n1,1,1,1\n"), TrackError::TooFewPoints { found: 3 });

    let e = err("0,0,1,1\n1,0,1,1\n1,0,1,1\n1,1,1,1\n0,1,1,1\n");
    assert!(matches!(e, TrackError::DuplicatePoint { line: 3, previous_line: 2, .. }), "{e:?}");
    assert!(e.to_string().contains("line 3") && e.to_string().contains("zero-length"), "{e}");

    let e = err("0,0,1,1\n4,0,1,1\n4,4,1,1\n0,4,1,1\n0,0,1,1\n");
    assert_eq!(e, TrackError::RepeatedFirstPoint { line: 5, first_line: 1 });

    // A half-drawn loop: 0.1 m steps that stop 3 m short of the start.
    let open: String = (0..=40).map(|j| format!("{},0,1,1\n", j as f64 * 0.1)).collect::<String>()
        + "4,0.1,1,1\n4,1,1,1\n";
    match err(&open) {
        TrackError::LoopNotClosed { line, gap, limit, .. } => {
            assert_eq!(line, 43);
            assert!(
                (gap - 4.0_f64.hypot(1.0)).abs() < 1e-9 && (limit - 0.5).abs() < 1e-9,
                "{gap} {limit}"
            );
        }
        e => panic!("{e:?}"),
    }
    // The tracks' own closing gaps (up to 0.111 m) are accepted.
    for (_, text, ..) in PAPER {
        load(text);
    }
}

#[test]
fn bad_spacing_is_rejected() {
    for s in [0.0, -0.1, f64::NAN, f64::INFINITY] {
        let e = Track::from_csv_str("sq", SQUARE, s).expect_err("bad spacing");
        assert!(matches!(e, TrackError::BadSpacing { .. }), "{s}: {e:?}");
    }
    let e = Track::from_csv_str("sq", SQUARE, 5.0).expect_err("coarse");
    assert!(matches!(e, TrackError::SpacingTooCoarse { .. }), "{e:?}");
}

#[test]
fn a_lateral_offset_projects_back() {
    for (name, text, ..) in PAPER {
        let t = load(text);
        for i in (0..t.len()).step_by(3) {
            for d in [0.7, -0.7] {
                let pr = t.project(offset(&t, i, d), Some(i));
                let ds = t.progress_delta(t.s(i), pr.s);
                assert!(ds.abs() < 1e-6, "{name} i={i} d={d}: s off by {ds}");
                assert!((pr.lateral - d).abs() < 2e-3, "{name} i={i}: lateral {}", pr.lateral);
                assert_eq!(pr.index, i);
                assert!((0.0..t.length()).contains(&pr.s));
                assert!(resample::wrap_angle(pr.heading - t.heading(i)).abs() < 0.01);
                assert!(dist2(pr.point, t.point(i)).sqrt() < 1e-6);
            }
        }
        // Just behind the start line the arc length wraps to just under L.
        let pr = t.project([-0.05, 0.3], Some(0));
        assert!((pr.s - (t.length() - 0.05)).abs() < 0.01, "{name}: s {}", pr.s);
        assert!((pr.lateral - 0.3).abs() < 0.01);
    }
}

#[test]
fn windowed_search_agrees_with_global_search() {
    for (name, text, ..) in PAPER {
        let t = load(text);
        let k = t.len();
        for i in 0..k {
            for d in [-1.9, -1.0, 0.0, 1.0, 1.9] {
                let p = offset(&t, i, d);
                let global = t.nearest_index(p, None);
                for hint in [i, (i + 20) % k, (i + k - 20) % k, (i + k / 2) % k] {
                    assert_eq!(
                        t.nearest_index(p, Some(hint)),
                        global,
                        "{name} i={i} d={d} hint={hint}"
                    );
                }
            }
        }
    }
}

#[test]
fn a_nan_point_ends_the_downhill_search() {
    let t = load(PAPER[0].1);
    assert_eq!(t.nearest_index_near([f64::NAN, 0.0], 7), 7);
    assert_eq!(t.nearest_index_near([f64::NAN; 2], t.len() + 3), 3);
}

#[test]
fn downhill_search_from_a_near_hint_agrees_with_global_search() {
    for (name, text, ..) in PAPER {
        let t = load(text);
        let k = t.len();
        for i in 0..k {
            for d in [-1.9, -1.0, 0.0, 1.0, 1.9] {
                let p = offset(&t, i, d);
                let global = t.nearest_index(p, None);
                // Hints as a plan gives them: the previous stage, up to ~0.2 m (2 samples)
                // behind or ahead, and a far one that must fall back.
                for hint in [i, (i + 2) % k, (i + k - 2) % k, (i + 30) % k, (i + k / 2) % k] {
                    assert_eq!(
                        t.nearest_index_near(p, hint),
                        global,
                        "{name} i={i} d={d} hint={hint}"
                    );
                }
            }
        }
    }
}

#[test]
fn progress_delta_wraps() {
    let t = load(T1);
    let l = t.length();
    assert!((t.progress_delta(l - 0.5, 0.5) - 1.0).abs() < 1e-12);
    assert!((t.progress_delta(0.5, l - 0.5) + 1.0).abs() < 1e-12);
    assert_eq!(t.progress_delta(0.0, l / 2.0), l / 2.0);
    assert!((t.progress_delta(10.0, 10.0 + l / 2.0 + 1e-6) + l / 2.0).abs() < 1e-5);
    assert!((t.progress_delta(3.0, 2.0) + 1.0).abs() < 1e-12);
    assert_eq!(t.progress_delta(1.0, 1.0), 0.0);
}

#[test]
fn excess_inside_and_outside() {
    for (name, text, ..) in PAPER {
        let t = load(text);
        for i in (0..t.len()).step_by(5) {
            let e = t.excess(t.point(i), Some(i));
            assert!((e + 2.0).abs() < 1e-9, "{name} i={i}: on the line {e}");
            // The outer side of every bend (and both sides of straights): 0.5 m outside.
            let outer = if t.curvature(i) > 0.0 { -2.5 } else { 2.5 };
            let e = t.excess(offset(&t, i, outer), Some(i));
            assert!((e - 0.5).abs() < 2e-3, "{name} i={i}: 2.5 m out {e}");
        }
    }
}

/// The apex of the tightest bend.
fn apex(t: &Track) -> usize {
    (0..t.len()).max_by(|&a, &b| t.curvature(a).abs().total_cmp(&t.curvature(b).abs())).unwrap()
}

/// The sample at the middle of the triangle's first (tight) corner, and the corner's vertex.
fn triangle_apex(t: &Track, r0: f64) -> (usize, [f64; 2]) {
    let v = [-r0 * 3.0_f64.sqrt(), 0.0];
    let mid = [v[0] + r0 * 0.5 * 3.0_f64.sqrt(), v[1] + r0 * 0.5];
    (t.nearest_index(mid, None), v)
}

/// Excess against the brute-force distance on an 8 m square grid around sample `c`: always
/// by the global search, and by the windowed one within 2.4 m of the line (farther out, a
/// point can be nearer to another part of the loop than the window's; the README's 2.5 m).
fn assert_excess_is_distance_minus_width(t: &Track, c: usize) {
    let q = t.point(c);
    for gx in -40..=40 {
        for gy in -40..=40 {
            let p = [q[0] + gx as f64 * 0.1, q[1] + gy as f64 * 0.1];
            let d = brute_distance(t, p);
            let got = t.excess(p, None);
            assert!((got - (d - 2.0)).abs() < 1e-3, "{}: p={p:?}: {got} vs {}", t.name(), d - 2.0);
            if d < 2.4 {
                let hint = (t.nearest_index(p, None) + 15) % t.len();
                assert_eq!(t.excess(p, Some(hint)), got, "{}: p={p:?}", t.name());
            }
        }
    }
}

#[test]
fn excess_is_the_distance_to_the_polyline_at_a_corner_tighter_than_the_half_width() {
    let t = rounded_triangle(1.5);
    let (a, v) = triangle_apex(&t, 1.5);
    // A normal offset by the half-width is not on the edge here: both legs of the corner are
    // closer than 2 m to it (1.75 m), so that point is well inside the track.
    let e = t.excess(offset(&t, a, 2.0), Some(a));
    assert!((e + 0.25).abs() < 0.01, "folded normal offset: excess {e}");
    // 2.3 m along the inner normal is "0.3 m outside" by a normal offset; by distance it is in.
    assert!(t.excess(offset(&t, a, 2.3), Some(a)) < 0.0);
    // The edge's corner, 4 m from the vertex along the bisector, is exactly on the edge.
    let x = [v[0] + 4.0 * 0.5 * 3.0_f64.sqrt(), v[1] + 4.0 * 0.5];
    assert!(t.excess(x, Some(a)).abs() < 2e-3, "{}", t.excess(x, Some(a)));
    assert_excess_is_distance_minus_width(&t, a);
    // The paper's track 3 at its tightest bend and across its start line.
    let t3 = load(T3);
    assert_excess_is_distance_minus_width(&t3, apex(&t3));
    assert_excess_is_distance_minus_width(&t3, 0);
}

fn assert_on_the_envelope(t: &Track, b: &Boundaries) {
    for p in b.left.iter().chain(&b.right) {
        let d = brute_distance(t, *p);
        assert!((d - 2.0).abs() <= 0.01, "{}: boundary point {p:?} at {d} m", t.name());
    }
}

#[test]
fn boundaries_are_the_true_envelope() {
    for (name, text, ..) in PAPER {
        let t = load(text);
        let b = t.boundaries();
        assert_eq!(&b, t.boundaries_ref());
        assert_on_the_envelope(&t, &b);
        let (l, r) = (edge(&t, true), edge(&t, false));
        eprintln!(
            "{name}: L {:.3} m, K {}, min radius {:.3} m, seam {:?}, dropped left {} right {}",
            t.length(),
            t.len(),
            t.min_radius(),
            t.seam_fix(),
            l.dropped,
            r.dropped,
        );
        // No paper track folds: with the seam closed they bend no tighter than 2.5 m.
        assert_eq!((l.dropped, r.dropped), (0, 0), "{name}");
        assert_eq!(t.folds(), Folds::default());
        assert_eq!((b.left.len(), b.right.len()), (t.len(), t.len()));
    }
}

#[test]
fn boundaries_drop_the_fold_of_a_corner_tighter_than_the_half_width() {
    let mut corners = 0;
    for r0 in [1.2, 1.5, 1.8] {
        let t = rounded_triangle(r0);
        let b = t.boundaries();
        assert_on_the_envelope(&t, &b);
        let (inner, outer) = (edge(&t, true), edge(&t, false));
        eprintln!(
            "triangle r0 = {r0} m: dropped inner {}, corners {}",
            inner.dropped, inner.corners
        );
        assert!(
            inner.dropped > 10 && inner.corners <= 1,
            "{r0}: {} {}",
            inner.dropped,
            inner.corners
        );
        corners += inner.corners;
        assert_eq!(
            (t.folds().dropped_left, t.folds().corners_left),
            (inner.dropped, inner.corners)
        );
        assert_eq!(inner.points.len() + inner.dropped, t.len() + inner.corners);
        assert_eq!((outer.dropped, outer.points.len()), (0, t.len()));
        // The folded offsets are gone, and the edge's corner is there instead: 4 m from the
        // vertex along the bisector, where both legs are 2 m away.
        let (a, v) = triangle_apex(&t, r0);
        let folded = offset(&t, a, 2.0);
        assert!(t.excess(folded, Some(a)) < -0.05 && !b.left.contains(&folded), "{r0}");
        let x = [v[0] + 2.0 * 3.0_f64.sqrt(), 2.0];
        assert!(b.left.iter().any(|p| dist2(*p, x).sqrt() < 0.01), "{r0}: corner {x:?} missing");
    }
    assert!(corners > 0, "no corner was inserted");
}
