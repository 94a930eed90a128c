//! The track's edges as polylines, for drawing and for collision checks.
//!
//! Each edge starts as the centre-line samples offset along their normals by the width on that
//! side. Where the centre line bends tighter than the width (a hairpin of radius 1.5 m on a
//! 2.0 m half-width), that offset folds over itself on the inner side: it runs backwards in a
//! small loop ("swallowtail") whose points are closer than their width to another part of the
//! centre line, i.e. inside the track. The same happens where another part of the loop passes
//! within twice the width. Those points are dropped, and the two arcs on either side are joined
//! at the corner where they meet (when a point is not already there), so that the edge is the
//! true envelope: every point of it lies at its width (±[`FOLD_TOL`]) from the centre-line
//! polyline. With their start line closed (see `seam`), no paper track folds anywhere.

use super::{Boundaries, Track};

/// An offset point closer than its width minus this (m) to the centre line is inside the track.
/// Larger than the O(ds²/R) chord error of the polyline, far smaller than any fold.
pub(super) const FOLD_TOL: f64 = 0.005;

/// One edge and what was done to it.
#[derive(Debug, Clone)]
pub(super) struct Edge {
    pub points: Vec<[f64; 2]>,
    /// Offset points dropped as folded.
    pub dropped: usize,
    /// Corners inserted where the arcs around a fold meet.
    pub corners: usize,
}

/// What removing the folds did to a track's edges.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Folds {
    /// Offset points dropped as folded, left and right.
    pub dropped_left: usize,
    pub dropped_right: usize,
    /// Corners inserted where the arcs around a fold meet, left and right.
    pub corners_left: usize,
    pub corners_right: usize,
}

pub(super) fn build(track: &Track) -> (Boundaries, Folds) {
    let (l, r) = (edge(track, true), edge(track, false));
    let folds = Folds {
        dropped_left: l.dropped,
        dropped_right: r.dropped,
        corners_left: l.corners,
        corners_right: r.corners,
    };
    (Boundaries { left: l.points, right: r.points }, folds)
}

/// The left (`left = true`) or right edge, starting at the first kept sample at or after 0.
pub(super) fn edge(track: &Track, left: bool) -> Edge {
    let k = track.len();
    let sign = if left { 1.0 } else { -1.0 };
    let width: Vec<f64> =
        (0..k).map(|i| if left { track.width_left(i) } else { track.width_right(i) }).collect();
    let raw: Vec<[f64; 2]> = (0..k)
        .map(|i| {
            let (p, (sn, cs)) = (track.point(i), track.heading(i).sin_cos());
            [p[0] - sign * sn * width[i], p[1] + sign * cs * width[i]]
        })
        .collect();
    // A global distance: a fold can also come from another part of the loop passing close by.
    let keep: Vec<bool> =
        (0..k).map(|i| track.distance_to_line(raw[i]) >= width[i] - FOLD_TOL).collect();
    let dropped = keep.iter().filter(|&&kept| !kept).count();
    if dropped == 0 {
        return Edge { points: raw, dropped, corners: 0 };
    }
    let Some(start) = keep.iter().position(|&kept| kept) else {
        // Every offset point is inside the track: this side has no edge at all.
        return Edge { points: Vec::new(), dropped, corners: 0 };
    };

    let mut points = Vec::with_capacity(k - dropped + 8);
    let mut corners = 0;
    let mut j = 0;
    while j < k {
        let i = (start + j) % k;
        if keep[i] {
            points.push(raw[i]);
            j += 1;
            continue;
        }
        // A dropped run: from the kept sample a before it to the kept sample b after it.
        let a = (i + k - 1) % k;
        let mut run = 0;
        while !keep[(i + run) % k] {
            run += 1;
        }
        let b = (i + run) % k;
        let ok = keep[(a + k - 1) % k] && keep[(b + 1) % k];
        if let Some(x) = ok.then(|| corner(&raw, a, b)).flatten() {
            let w = 0.5 * (width[a] + width[b]);
            if (track.distance_to_line(x) - w).abs() <= FOLD_TOL {
                points.push(x);
                corners += 1;
            }
        }
        j += run;
    }
    Edge { points, dropped, corners }
}

/// Where the last kept segment before a fold (a−1 → a), extended forward, meets the first kept
/// segment after it (b → b+1), extended backward. None when they do not meet nearby.
fn corner(raw: &[[f64; 2]], a: usize, b: usize) -> Option<[f64; 2]> {
    let k = raw.len();
    let (pa, pb) = (raw[a], raw[b]);
    let (qa, qb) = (raw[(a + k - 1) % k], raw[(b + 1) % k]);
    let d1 = [pa[0] - qa[0], pa[1] - qa[1]];
    let d2 = [qb[0] - pb[0], qb[1] - pb[1]];
    let r = [pb[0] - pa[0], pb[1] - pa[1]];
    let cross = |u: [f64; 2], v: [f64; 2]| u[0] * v[1] - u[1] * v[0];
    let den = cross(d1, d2);
    if den.abs() < 1e-12 {
        return None;
    }
    let (u, v) = (cross(r, d2) / den, cross(r, d1) / den);
    // Generous: the caller checks that the corner lies on the envelope.
    let reach = 4.0 * r[0].hypot(r[1]) + 1e-9;
    let (n1, n2) = (d1[0].hypot(d1[1]), d2[0].hypot(d2[1]));
    if u < 0.0 || v > 0.0 || u * n1 > reach || -v * n2 > reach {
        return None;
    }
    Some([pa[0] + u * d1[0], pa[1] + u * d1[1]])
}
