//! Where a point is relative to the centre line: nearest sample (eq. 6's i*), projection,
//! lateral offset, and how far outside the track it is.
//!
//! Two projections, each for what it is good at:
//! - the distance to the polyline (closest point on the segments around the nearest sample)
//!   gives the lateral offset and [`Track::excess`]: it is what "inside the track" means, and
//!   it stays well defined where the line bends tighter than the half-width;
//! - the arc length `s` comes from the normals interpolated between samples (the point lies on
//!   the line through P(t) along N(t)): unlike the closest polyline point, which jumps by about
//!   `offset × curvature × spacing` when a point on the inner side of a bend crosses a sample's
//!   bisector, this `s` is continuous, and a sample offset along its normal projects back to
//!   exactly that sample.

use super::resample::{lerp, wrap_angle};
use super::{Projection, Track};

/// Closest point of the polyline to a point, near sample `nearest`: segment `seg` → `seg + 1`
/// at fraction `t`, and the signed distance (positive left).
#[derive(Debug, Clone, Copy)]
pub(super) struct Foot {
    pub nearest: usize,
    pub seg: usize,
    pub t: f64,
    pub lateral: f64,
}

impl Track {
    /// Nearest sample to `p` (eq. 6's i*). With a hint (the last known index) only ±
    /// [`Track::search_window`] samples around it are searched, O(window) instead of O(K); the
    /// global search takes over when the in-window best is farther than the widest half-width
    /// + 1 m (the car is not where the hint says) or lies on the window's edge (it moved out).
    pub fn nearest_index(&self, p: [f64; 2], hint: Option<usize>) -> usize {
        let Some(h) = hint else { return self.nearest_global(p) };
        let k = self.len() as isize;
        let w = self.window as isize;
        let (mut best, mut best_d2, mut best_off) = (0, f64::INFINITY, 0);
        for off in -w..=w {
            let i = (h as isize + off).rem_euclid(k) as usize;
            let d2 = dist2(self.points[i], p);
            if d2 < best_d2 {
                (best, best_d2, best_off) = (i, d2, off);
            }
        }
        let limit = self.max_half_width + 1.0;
        let whole_loop = 2 * w + 1 >= k;
        if best_d2 > limit * limit || (!whole_loop && best_off.abs() == w) {
            self.nearest_global(p)
        } else {
            best
        }
    }

    /// Nearest sample to a point known to be close to the sample `hint` (the next stage of a
    /// plan, a car one tick later): walks downhill in the distance from `hint`, which is
    /// O(samples moved) instead of O(window). Where the point is farther than the track's
    /// half-width plus 1 m from the sample found, the windowed search decides instead.
    /// Samples examined on each side of the downhill walk's end.
    const NEAR_SETTLE: usize = 8;

    pub fn nearest_index_near(&self, p: [f64; 2], hint: usize) -> usize {
        let k = self.len();
        let mut best = hint % k;
        let mut best_d2 = dist2(self.points[best], p);
        for dir in [1, k - 1] {
            loop {
                let i = (best + dir) % k;
                let d2 = dist2(self.points[i], p);
                // A NaN point compares false with everything: it must end the walk rather
                // than make it go round for ever.
                if d2.is_nan() || d2 >= best_d2 {
                    break;
                }
                (best, best_d2) = (i, d2);
            }
        }
        // Inside a tight bend the distance is nearly flat along the inner side and has
        // shallow local minima: settle among the neighbours.
        let centre = best;
        for off in 1..=Self::NEAR_SETTLE {
            for i in [(centre + off) % k, (centre + k - off) % k] {
                let d2 = dist2(self.points[i], p);
                if d2 < best_d2 {
                    (best, best_d2) = (i, d2);
                }
            }
        }
        let limit = self.max_half_width + 1.0;
        if best_d2 > limit * limit {
            self.nearest_index(p, Some(hint))
        } else {
            best
        }
    }

    pub(super) fn nearest_global(&self, p: [f64; 2]) -> usize {
        let mut best = (0, f64::INFINITY);
        for (i, &q) in self.points.iter().enumerate() {
            let d2 = dist2(q, p);
            if d2 < best.1 {
                best = (i, d2);
            }
        }
        best.0
    }

    /// The four segments around sample `i`: two before it, two after. Two on each side make
    /// the closest point robust to near-ties on the inner side of a bend.
    fn segments_around(&self, i: usize) -> impl Iterator<Item = usize> {
        let k = self.len();
        [i + k - 2, i + k - 1, i, i + 1].into_iter().map(move |j| j % k)
    }

    /// Closest point of the polyline to `p`, searched on the segments around `nearest`.
    pub(super) fn foot(&self, p: [f64; 2], nearest: usize) -> Foot {
        let mut best = (f64::INFINITY, nearest, 0.0, self.points[nearest]);
        for seg in self.segments_around(nearest) {
            let (t, q) = segment_foot(self.points[seg], self.point(seg + 1), p);
            let d2 = dist2(q, p);
            if d2 < best.0 {
                best = (d2, seg, t, q);
            }
        }
        let (d2, seg, t, q) = best;
        let (a, b) = (self.points[seg], self.point(seg + 1));
        let cross = (b[0] - a[0]) * (p[1] - q[1]) - (b[1] - a[1]) * (p[0] - q[0]);
        let lateral = if cross >= 0.0 { d2.sqrt() } else { -d2.sqrt() };
        Foot { nearest, seg, t, lateral }
    }

    /// The (segment, fraction) whose interpolated normal passes through `p`: solves
    /// `(p − P(t)) × N(t) = 0` with `P(t) = a + t (b − a)`, `N(t) = n_a + t (n_b − n_a)`, a
    /// quadratic in t, on the segments around `nearest`; the root with the closest P(t) wins.
    /// None where no normal passes through `p` in [0, 1] (beyond a centre of curvature).
    fn normal_foot(&self, p: [f64; 2], nearest: usize) -> Option<(usize, f64)> {
        let cross = |u: [f64; 2], v: [f64; 2]| u[0] * v[1] - u[1] * v[0];
        let normal = |i: usize| {
            let (s, c) = self.heading(i).sin_cos();
            [-s, c]
        };
        let mut best: Option<(f64, usize, f64)> = None;
        for seg in self.segments_around(nearest) {
            let (a, b) = (self.points[seg], self.point(seg + 1));
            let (na, nb) = (normal(seg), normal(seg + 1));
            let e = [b[0] - a[0], b[1] - a[1]];
            let dn = [nb[0] - na[0], nb[1] - na[1]];
            let r = [p[0] - a[0], p[1] - a[1]];
            let (qa, qb, qc) = (-cross(e, dn), cross(r, dn) - cross(e, na), cross(r, na));
            for t in quadratic_roots(qa, qb, qc).into_iter().flatten() {
                if !(-1e-9..=1.0 + 1e-9).contains(&t) {
                    continue;
                }
                let t = t.clamp(0.0, 1.0);
                let d2 = dist2(p, [a[0] + t * e[0], a[1] + t * e[1]]);
                let better = match best {
                    None => true,
                    Some((bd, ..)) => d2 < bd,
                };
                if better {
                    best = Some((d2, seg, t));
                }
            }
        }
        best.map(|(_, seg, t)| (seg, t))
    }

    /// Projection of `p` onto the centre line: continuous arc length in [0, L) and the point
    /// and heading there (interpolated normals), signed lateral offset (distance to the
    /// polyline, positive left).
    pub fn project(&self, p: [f64; 2], hint: Option<usize>) -> Projection {
        let f = self.foot(p, self.nearest_index(p, hint));
        let (seg, t) = self.normal_foot(p, f.nearest).unwrap_or((f.seg, f.t));
        let mut s = (seg as f64 + t) * self.spacing;
        if s >= self.length {
            s -= self.length;
        }
        let (a, b) = (self.points[seg], self.point(seg + 1));
        let h0 = self.heading[seg];
        let heading = wrap_angle(h0 + t * wrap_angle(self.heading(seg + 1) - h0));
        let point = [lerp(a[0], b[0], t), lerp(a[1], b[1], t)];
        Projection { index: f.nearest, s, lateral: f.lateral, point, heading }
    }

    /// How far `p` is outside the track (m): positive outside, negative the margin left inside.
    /// Distance to the nearest polyline point minus the width on that side, interpolated there;
    /// unlike a normal offset this stays right on the inner side of a bend tighter than the
    /// half-width.
    pub fn excess(&self, p: [f64; 2], hint: Option<usize>) -> f64 {
        let f = self.foot(p, self.nearest_index(p, hint));
        let w = if f.lateral >= 0.0 { &self.width_left } else { &self.width_right };
        let width = lerp(w[f.seg], w[(f.seg + 1) % self.len()], f.t);
        f.lateral.abs() - width
    }

    /// Distance (m) from `p` to the centre-line polyline, by a global search.
    pub fn distance_to_line(&self, p: [f64; 2]) -> f64 {
        self.foot(p, self.nearest_global(p)).lateral.abs()
    }
}

/// Real roots of `a t² + b t + c = 0`, in the cancellation-free form (a = 0 allowed).
fn quadratic_roots(a: f64, b: f64, c: f64) -> [Option<f64>; 2] {
    let disc = b * b - 4.0 * a * c;
    if disc < 0.0 {
        return [None, None];
    }
    let q = -0.5 * (b + b.signum() * disc.sqrt());
    let r1 = (q != 0.0).then(|| c / q);
    let r2 = (a != 0.0).then(|| q / a);
    [r1, r2]
}

#[inline]
pub(super) fn dist2(a: [f64; 2], b: [f64; 2]) -> f64 {
    let (dx, dy) = (a[0] - b[0], a[1] - b[1]);
    dx * dx + dy * dy
}

/// Closest point of segment a→b to p: (fraction t in [0, 1], point).
#[inline]
pub(super) fn segment_foot(a: [f64; 2], b: [f64; 2], p: [f64; 2]) -> (f64, [f64; 2]) {
    let (ux, uy) = (b[0] - a[0], b[1] - a[1]);
    let l2 = ux * ux + uy * uy;
    let t = if l2 > 0.0 {
        (((p[0] - a[0]) * ux + (p[1] - a[1]) * uy) / l2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    (t, [a[0] + t * ux, a[1] + t * uy])
}
