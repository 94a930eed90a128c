//! What every figure shares: the SVG-to-string frame, colours, ranges, the track drawn under a
//! trajectory, and HTML escaping.
//!
//! plotters with `svg_backend`, `line_series` and `point_series` only, as `sysid::report`:
//! without a font feature plotters estimates text extents and writes `<text>` elements that the
//! browser renders in its sans-serif, so no font file or system library is needed.

use std::error::Error;
use std::ops::Range;

use plotters::coord::types::RangedCoordf64;
use plotters::coord::Shift;
use plotters::prelude::*;

use crate::track::Track;

pub(super) const FONT: &str = "sans-serif";
pub(super) type Area<'a> = DrawingArea<SVGBackend<'a>, Shift>;
pub(super) type Drawn = Result<(), Box<dyn Error>>;
pub(super) type Chart<'a, 'b> =
    ChartContext<'a, SVGBackend<'b>, Cartesian2d<RangedCoordf64, RangedCoordf64>>;

pub(super) const TRACK_SURFACE: RGBColor = RGBColor(222, 222, 222);
pub(super) const TRACK_EDGE: RGBColor = RGBColor(90, 90, 90);
pub(super) const OBSTACLE: RGBColor = RGBColor(150, 95, 45);
pub(super) const BOUND: RGBColor = RGBColor(0, 0, 0);
pub(super) const TS_RED: RGBColor = RGBColor(214, 39, 40);

/// Draws a figure of `size` px into a standalone SVG string; a drawing error (which the
/// string backend has no way to produce) gives a small SVG that says so, not a panic.
pub(super) fn svg(size: (u32, u32), draw: impl FnOnce(&Area) -> Drawn) -> String {
    let mut out = String::new();
    let result = {
        let root = SVGBackend::with_string(&mut out, size).into_drawing_area();
        root.fill(&WHITE).map_err(|e| e.to_string()).and_then(|()| {
            draw(&root).map_err(|e| e.to_string())?;
            root.present().map_err(|e| e.to_string())
        })
    };
    match result {
        Ok(()) => out,
        Err(e) => message_svg(size, &format!("figure not drawn: {e}")),
    }
}

/// A figure that only says `text` (no data to draw).
pub(super) fn message_svg((w, h): (u32, u32), text: &str) -> String {
    format!(
        "<svg width=\"{w}\" height=\"{h}\" viewBox=\"0 0 {w} {h}\" \
         xmlns=\"http://www.w3.org/2000/svg\"><rect width=\"{w}\" height=\"{h}\" \
         fill=\"white\"/><text x=\"20\" y=\"40\" font-family=\"{FONT}\" font-size=\"15\">{}</text></svg>",
        escape(text)
    )
}

/// The matplotlib `tab10` colours, one per car in starting order.
pub(super) fn car_colour(i: usize) -> RGBColor {
    const TAB10: [(u8, u8, u8); 10] = [
        (31, 119, 180),
        (255, 127, 14),
        (44, 160, 44),
        (214, 39, 40),
        (148, 103, 189),
        (140, 86, 75),
        (227, 119, 194),
        (127, 127, 127),
        (188, 189, 34),
        (23, 190, 207),
    ];
    let (r, g, b) = TAB10[i % TAB10.len()];
    RGBColor(r, g, b)
}

pub(super) fn hex(c: RGBColor) -> String {
    format!("#{:02x}{:02x}{:02x}", c.0, c.1, c.2)
}

/// Viridis at `f ∈ [0, 1]` (perceptually uniform, readable in grey): nine anchors of the
/// matplotlib map, linearly interpolated.
pub(super) fn speed_colour(f: f64) -> RGBColor {
    const V: [(f64, f64, f64); 9] = [
        (68.0, 1.0, 84.0),
        (71.0, 44.0, 122.0),
        (59.0, 81.0, 139.0),
        (44.0, 113.0, 142.0),
        (33.0, 144.0, 141.0),
        (39.0, 173.0, 129.0),
        (92.0, 200.0, 99.0),
        (170.0, 220.0, 50.0),
        (253.0, 231.0, 37.0),
    ];
    let x = if f.is_finite() { f.clamp(0.0, 1.0) } else { 0.0 } * (V.len() - 1) as f64;
    let k = (x.floor() as usize).min(V.len() - 2);
    let t = x - k as f64;
    let mix = |a: f64, b: f64| (a + (b - a) * t).round() as u8;
    let (a, b) = (V[k], V[k + 1]);
    RGBColor(mix(a.0, b.0), mix(a.1, b.1), mix(a.2, b.2))
}

/// The span of the finite `values`, padded by `pad` of itself, never empty.
pub(super) fn span(values: impl Iterator<Item = f64>, pad: f64) -> Range<f64> {
    let (lo, hi) = values
        .filter(|v| v.is_finite())
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| (lo.min(v), hi.max(v)));
    if lo > hi {
        return 0.0..1.0;
    }
    let p = ((hi - lo) * pad).max(1e-3 * hi.abs().max(lo.abs())).max(1e-6);
    (lo - p)..(hi + p)
}

/// Ranges around `x` × `y` with equal metres per pixel on both axes, for a plotting area of
/// `px` pixels: the shorter side is widened about its centre.
pub(super) fn equal_aspect(
    x: Range<f64>,
    y: Range<f64>,
    px: (u32, u32),
) -> (Range<f64>, Range<f64>) {
    let (w, h) = (f64::from(px.0.max(1)), f64::from(px.1.max(1)));
    let scale = ((x.end - x.start) / w).max((y.end - y.start) / h);
    let grow = |r: Range<f64>, n: f64| {
        let c = 0.5 * (r.start + r.end);
        (c - 0.5 * n * scale)..(c + 0.5 * n * scale)
    };
    (grow(x, w), grow(y, h))
}

/// A circle as a polygon in data coordinates (a marker's pixel radius would not follow the
/// axes' scale).
pub(super) fn circle(x: f64, y: f64, r: f64) -> Vec<(f64, f64)> {
    (0..48)
        .map(|k| {
            let a = std::f64::consts::TAU * f64::from(k) / 48.0;
            (x + r * a.cos(), y + r * a.sin())
        })
        .collect()
}

/// The bounding box of the track's edges (x, y ranges).
pub(super) fn track_box(track: &Track) -> (Range<f64>, Range<f64>) {
    let b = track.boundaries_ref();
    let pts = || b.left.iter().chain(&b.right);
    (span(pts().map(|p| p[0]), 0.0), span(pts().map(|p| p[1]), 0.0))
}

fn area(poly: &[[f64; 2]]) -> f64 {
    let n = poly.len();
    0.5 * (0..n)
        .map(|i| {
            let (a, b) = (poly[i], poly[(i + 1) % n]);
            a[0] * b[1] - b[0] * a[1]
        })
        .sum::<f64>()
}

/// The part of `poly` inside the rectangle `x` × `y` (Sutherland–Hodgman: the window is
/// convex, so one pass per side suffices; edges along the window are harmless to a fill).
pub(super) fn clip_polygon(poly: &[(f64, f64)], x: &Range<f64>, y: &Range<f64>) -> Vec<(f64, f64)> {
    type Side = (fn(&(f64, f64), f64) -> bool, fn(&(f64, f64), &(f64, f64), f64) -> (f64, f64));
    let at_x =
        |a: &(f64, f64), b: &(f64, f64), v: f64| (v, a.1 + (b.1 - a.1) * (v - a.0) / (b.0 - a.0));
    let at_y =
        |a: &(f64, f64), b: &(f64, f64), v: f64| (a.0 + (b.0 - a.0) * (v - a.1) / (b.1 - a.1), v);
    let sides: [(Side, f64); 4] = [
        ((|p, v| p.0 >= v, at_x), x.start),
        ((|p, v| p.0 <= v, at_x), x.end),
        ((|p, v| p.1 >= v, at_y), y.start),
        ((|p, v| p.1 <= v, at_y), y.end),
    ];
    let mut out = poly.to_vec();
    for ((inside, cut), v) in sides {
        let input = std::mem::take(&mut out);
        for (i, b) in input.iter().enumerate() {
            let a = &input[(i + input.len() - 1) % input.len()];
            match (inside(a, v), inside(b, v)) {
                (true, true) => out.push(*b),
                (true, false) => out.push(cut(a, b, v)),
                (false, true) => {
                    out.push(cut(a, b, v));
                    out.push(*b);
                }
                (false, false) => {}
            }
        }
        if out.is_empty() {
            break;
        }
    }
    out
}

/// The part of the segment `a`–`b` inside the rectangle `x` × `y` (Liang–Barsky); an end
/// inside is returned as it is, so that consecutive segments still join exactly.
fn clip_segment(
    a: (f64, f64),
    b: (f64, f64),
    x: &Range<f64>,
    y: &Range<f64>,
) -> Option<((f64, f64), (f64, f64))> {
    let (dx, dy) = (b.0 - a.0, b.1 - a.1);
    let (mut t0, mut t1) = (0.0f64, 1.0f64);
    for (p, q) in [(-dx, a.0 - x.start), (dx, x.end - a.0), (-dy, a.1 - y.start), (dy, y.end - a.1)]
    {
        if p == 0.0 {
            if q < 0.0 {
                return None;
            }
            continue;
        }
        let r = q / p;
        if p < 0.0 {
            t0 = t0.max(r);
        } else {
            t1 = t1.min(r);
        }
        if t0 > t1 {
            return None;
        }
    }
    let at = |t: f64| match t {
        0.0 => a,
        1.0 => b,
        t => (a.0 + t * dx, a.1 + t * dy),
    };
    Some((at(t0), at(t1)))
}

/// The runs of the closed polyline `line` inside the window, cut where they cross it:
/// plotters pins a point outside a chart's ranges to its frame, so a line left whole would
/// be drawn along the frame.
pub(super) fn runs_in(
    line: &[(f64, f64)],
    window: Option<&(Range<f64>, Range<f64>)>,
) -> Vec<Vec<(f64, f64)>> {
    let mut closed = line.to_vec();
    closed.push(line[0]);
    let Some((x, y)) = window else { return vec![closed] };
    let mut runs: Vec<Vec<(f64, f64)>> = Vec::new();
    let mut current: Vec<(f64, f64)> = Vec::new();
    for w in closed.windows(2) {
        let Some((a, b)) = clip_segment(w[0], w[1], x, y) else {
            if !current.is_empty() {
                runs.push(std::mem::take(&mut current));
            }
            continue;
        };
        if current.last() != Some(&a) {
            if !current.is_empty() {
                runs.push(std::mem::take(&mut current));
            }
            current.push(a);
        }
        current.push(b);
    }
    if !current.is_empty() {
        runs.push(current);
    }
    // A run through the loop's first point is one run, not two.
    if runs.len() > 1 && runs.last().and_then(|r| r.last()) == runs[0].first() {
        if let Some(mut last) = runs.pop() {
            last.extend_from_slice(&runs[0][1..]);
            runs[0] = last;
        }
    }
    runs
}

/// The track under a trajectory: the surface (grey between the edges), the edges, the
/// start/finish line across it, and the obstacles (brown discs of radius R_j; a dashed ring at
/// Γ_j = R_j + `gamma` when the car's NMPC keeps one). With a `window` (x, y ranges: the
/// chart's) only what falls in it is drawn, cut at its edges, so that a small map does not
/// carry the whole track nor show what lies outside pinned to its frame.
pub(super) fn draw_track(
    chart: &mut Chart,
    track: &Track,
    obstacles: &[crate::track::Obstacle],
    gamma: Option<f64>,
    window: Option<(Range<f64>, Range<f64>)>,
) -> Drawn {
    let b = track.boundaries_ref();
    let (outer, inner) = if area(&b.left).abs() > area(&b.right).abs() {
        (&b.left, &b.right)
    } else {
        (&b.right, &b.left)
    };
    let pts = |p: &Vec<[f64; 2]>| p.iter().map(|q| (q[0], q[1])).collect::<Vec<_>>();
    let fill = |p: Vec<(f64, f64)>| match &window {
        Some((x, y)) => clip_polygon(&p, x, y),
        None => p,
    };
    chart.draw_series([Polygon::new(fill(pts(outer)), TRACK_SURFACE.filled())])?;
    chart.draw_series([Polygon::new(fill(pts(inner)), WHITE.filled())])?;
    for edge in [outer, inner] {
        let runs = runs_in(&pts(edge), window.as_ref());
        chart.draw_series(
            runs.into_iter().map(|r| PathElement::new(r, TRACK_EDGE.stroke_width(1))),
        )?;
    }
    let (p, h) = (track.point(0), track.heading(0));
    let n = (-h.sin(), h.cos());
    let (wl, wr) = (track.width_left(0), track.width_right(0));
    let line = ((p[0] - wr * n.0, p[1] - wr * n.1), (p[0] + wl * n.0, p[1] + wl * n.1));
    let line = match &window {
        Some((x, y)) => clip_segment(line.0, line.1, x, y),
        None => Some(line),
    };
    if let Some((a, b)) = line {
        chart.draw_series([PathElement::new(vec![a, b], BLACK.stroke_width(3))])?;
    }
    for o in obstacles {
        let disc = fill(circle(o.x, o.y, o.radius));
        if !disc.is_empty() {
            chart.draw_series([Polygon::new(disc, OBSTACLE.mix(0.85).filled())])?;
        }
        if let Some(g) = gamma {
            for ring in runs_in(&circle(o.x, o.y, o.radius + g), window.as_ref()) {
                chart.draw_series(DashedLineSeries::new(ring, 4, 4, OBSTACLE.stroke_width(1)))?;
            }
        }
    }
    Ok(())
}

/// The escaped text for HTML content and attribute values.
pub fn escape(s: &str) -> String {
    let mut out = String::with_capacity(s.len());
    for c in s.chars() {
        match c {
            '&' => out.push_str("&amp;"),
            '<' => out.push_str("&lt;"),
            '>' => out.push_str("&gt;"),
            '"' => out.push_str("&quot;"),
            '\'' => out.push_str("&#39;"),
            c => out.push(c),
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn equal_aspect_gives_both_axes_one_scale() {
        let (x, y) = equal_aspect(0.0..40.0, 0.0..10.0, (800, 400));
        let sx = (x.end - x.start) / 800.0;
        let sy = (y.end - y.start) / 400.0;
        assert!((sx - sy).abs() < 1e-12, "{sx} {sy}");
        assert!(x.start <= 0.0 && x.end >= 40.0 && y.start <= 0.0 && y.end >= 10.0);
    }

    #[test]
    fn clipping_keeps_the_part_inside_the_window() {
        let square = [(-1.0, -1.0), (3.0, -1.0), (3.0, 3.0), (-1.0, 3.0)];
        let clipped = clip_polygon(&square, &(0.0..2.0), &(0.0..2.0));
        assert!(clipped.iter().all(|p| (0.0..=2.0).contains(&p.0) && (0.0..=2.0).contains(&p.1)));
        assert_eq!(area(&clipped.iter().map(|p| [p.0, p.1]).collect::<Vec<_>>()).abs(), 4.0);
        let away = [(5.0, 5.0), (6.0, 5.0), (6.0, 6.0)];
        assert!(clip_polygon(&away, &(0.0..2.0), &(0.0..2.0)).is_empty());
    }

    #[test]
    fn lines_are_cut_at_the_window_and_keep_their_joints() {
        let (x, y) = (0.0..2.0, 0.0..2.0);
        assert_eq!(clip_segment((1.0, 1.0), (1.5, 1.5), &x, &y), Some(((1.0, 1.0), (1.5, 1.5))));
        assert_eq!(clip_segment((1.0, 1.0), (3.0, 1.0), &x, &y), Some(((1.0, 1.0), (2.0, 1.0))));
        assert_eq!(clip_segment((-1.0, 1.0), (3.0, 1.0), &x, &y), Some(((0.0, 1.0), (2.0, 1.0))));
        assert_eq!(clip_segment((3.0, 3.0), (4.0, 3.0), &x, &y), None);
        assert_eq!(clip_segment((-1.0, 1.5), (1.5, 4.0), &x, &y), None, "passes the corner by");
        // A square crossing the window's right side: one run, from the cut to the cut.
        let square = [(1.0, 0.5), (3.0, 0.5), (3.0, 1.5), (1.0, 1.5)];
        let runs = runs_in(&square, Some(&(x.clone(), y.clone())));
        assert_eq!(runs, vec![vec![(2.0, 1.5), (1.0, 1.5), (1.0, 0.5), (2.0, 0.5)]]);
        let all_inside = |r: &Vec<(f64, f64)>| r.iter().all(|p| x.contains(&p.0) || p.0 == 2.0);
        assert!(runs.iter().all(all_inside));
    }

    #[test]
    fn viridis_runs_from_purple_to_yellow() {
        assert_eq!(speed_colour(0.0), RGBColor(68, 1, 84));
        assert_eq!(speed_colour(1.0), RGBColor(253, 231, 37));
        assert_eq!(speed_colour(f64::NAN), RGBColor(68, 1, 84));
    }

    #[test]
    fn escaping_covers_markup_and_quotes() {
        assert_eq!(
            escape("<a href=\"x\">'&'</a>"),
            "&lt;a href=&quot;x&quot;&gt;&#39;&amp;&#39;&lt;/a&gt;"
        );
    }
}
