//! The line the progress cost contours against and measures progress along: the centre line
//! itself, or a minimum-curvature line through the track computed once when the controller
//! is built.
//!
//! Why a second line: the progress reward looks only N·Ts = 1.65 s ahead. Against the centre
//! line (small q_c) it dives to the inside of every bend, because that gains arc length within
//! the horizon, and then has to crawl round a radius the tyres cannot take at speed (measured:
//! 2.0 m/s with the steering at its 30° stop in track 3's hairpin). The minimum-curvature line
//! carries the part of the lap the horizon cannot see: where to be across the track to keep the
//! radius large (outside, apex, outside).
//!
//! Minimum curvature as in the classic racing-line QP (e.g. Heilmeier et al. 2019): samples
//! `every` centre-line samples apart, `p_i = c_i + n_i·ν_i` with ν_i the left normal and the
//! offset n_i boxed by the track's widths less `margin`, minimising `Σ ‖p_{i−1} − 2p_i + p_{i+1}‖²`
//! by accelerated projected gradient (FISTA) from the centre line. Deterministic, a few ms.
//!
//! [`RacingLine::compromise`] adds Heilmeier et al.'s length term, `w·Σ ‖p_{i+1} − p_i‖²`: from
//! the minimum-curvature line at w = 0 towards the shortest path as w grows (what a car
//! limited by its drivetrain rather than its grip wants; see `crate::limit`).

use crate::track::Track;

/// A closed reference line: points, headings and arc lengths, and which centre-line samples
/// they correspond to.
#[derive(Debug, Clone)]
pub struct RacingLine {
    points: Vec<[f64; 2]>,
    heading: Vec<f64>,
    /// Centre-line samples of the track (K): line sample j stands on centre-line sample
    /// `j·K / len` (as evenly spaced as the integers allow, the seam included).
    centre_len: usize,
}

/// Iterations of the projected gradient (enough for the offsets to settle to ~1 mm on the
/// paper's tracks; the objective is smooth and convex).
const ITERATIONS: usize = 4000;

impl RacingLine {
    /// The centre line, sample for sample.
    pub fn centre(track: &Track) -> Self {
        let points = (0..track.len()).map(|i| track.point(i)).collect();
        let heading = (0..track.len()).map(|i| track.heading(i)).collect();
        Self { points, heading, centre_len: track.len() }
    }

    /// The minimum-curvature line with the car's centre at least `margin` (m) inside the
    /// track's edges, on about every `every`-th centre-line sample.
    pub fn min_curvature(track: &Track, margin: f64, every: usize) -> Self {
        Self::compromise(track, margin, every, 0.0)
    }

    /// The line minimising `Σ ‖p_{i−1} − 2p_i + p_{i+1}‖² + w·Σ ‖p_{i+1} − p_i‖²` (w ≥ 0) under
    /// the same bounds as [`Self::min_curvature`], which is w = 0 bit for bit. The curvature
    /// term is about ds⁴κ² a sample and the length term ds², so w = λ·ds² weighs a metre of
    /// line like a metre bent at κ = √λ.
    pub fn compromise(track: &Track, margin: f64, every: usize, w: f64) -> Self {
        let w = w.max(0.0);
        let k_len = track.len();
        let m = (k_len / every.max(1)).max(3);
        let idx = |i: usize| i * k_len / m;
        let c: Vec<[f64; 2]> = (0..m).map(|i| track.point(idx(i))).collect();
        let nu: Vec<[f64; 2]> = (0..m)
            .map(|i| {
                let (s, co) = track.heading(idx(i)).sin_cos();
                [-s, co]
            })
            .collect();
        // Bounds on the offset: the widths less the margin, and on the inside of a bend
        // tighter than the half-width, the bend's radius less the margin (the edge folds there).
        let bounds: Vec<(f64, f64)> = (0..m)
            .map(|i| {
                let j = idx(i);
                let k = track.curvature(j);
                let (mut lo, mut hi) =
                    (-(track.width_right(j) - margin), track.width_left(j) - margin);
                if k > 1e-6 {
                    hi = hi.min(1.0 / k - margin);
                } else if k < -1e-6 {
                    lo = lo.max(-1.0 / -k + margin);
                }
                (lo.min(0.0), hi.max(0.0))
            })
            .collect();
        let at = |n: &[f64], i: usize| {
            let i = i % m;
            [c[i][0] + n[i] * nu[i][0], c[i][1] + n[i] * nu[i][1]]
        };
        // FISTA on f(n) = Σ ‖p_{i−1} − 2p_i + p_{i+1}‖² + w·Σ ‖p_{i+1} − p_i‖²; its Lipschitz
        // constant is at most 2·16 + w·2·4 (the second difference has norm ≤ 4, the first ≤ 2,
        // ν has norm 1).
        let step = 1.0 / (32.0 + 8.0 * w);
        let (mut n, mut y, mut prev) = (vec![0.0; m], vec![0.0; m], vec![0.0; m]);
        let mut grad = vec![0.0; m];
        let mut t = 1.0_f64;
        let mut r = vec![[0.0; 2]; m];
        for _ in 0..ITERATIONS {
            for (i, ri) in r.iter_mut().enumerate() {
                let (a, b, d) = (at(&y, i + m - 1), at(&y, i), at(&y, i + 1));
                *ri = [a[0] - 2.0 * b[0] + d[0], a[1] - 2.0 * b[1] + d[1]];
            }
            for i in 0..m {
                // p_i enters the residuals i − 1 (weight 1), i (−2) and i + 1 (1).
                let (ra, rb, rd) = (r[(i + m - 1) % m], r[i], r[(i + 1) % m]);
                let mut gp =
                    [2.0 * (ra[0] - 2.0 * rb[0] + rd[0]), 2.0 * (ra[1] - 2.0 * rb[1] + rd[1])];
                if w > 0.0 {
                    // p_i enters the segments i − 1 (as its end) and i (as its start):
                    // ∂/∂p_i = 2w (2p_i − p_{i−1} − p_{i+1}) = −2w times the residual r_i.
                    gp[0] -= 2.0 * w * rb[0];
                    gp[1] -= 2.0 * w * rb[1];
                }
                grad[i] = gp[0] * nu[i][0] + gp[1] * nu[i][1];
            }
            prev.copy_from_slice(&n);
            for i in 0..m {
                n[i] = (y[i] - step * grad[i]).clamp(bounds[i].0, bounds[i].1);
            }
            let t_next = 0.5 * (1.0 + (1.0 + 4.0 * t * t).sqrt());
            for i in 0..m {
                y[i] = n[i] + (t - 1.0) / t_next * (n[i] - prev[i]);
            }
            t = t_next;
        }
        let points: Vec<[f64; 2]> = (0..m).map(|i| at(&n, i)).collect();
        let heading = (0..m)
            .map(|i| {
                let (a, b) = (points[(i + m - 1) % m], points[(i + 1) % m]);
                (b[1] - a[1]).atan2(b[0] - a[0])
            })
            .collect();
        Self { points, heading, centre_len: k_len }
    }

    pub fn len(&self) -> usize {
        self.points.len()
    }

    pub fn is_empty(&self) -> bool {
        self.points.is_empty()
    }

    /// The line sample at or just before centre-line sample `i`.
    pub fn index_for(&self, i: usize) -> usize {
        // The largest j with j·K/m <= i, i.e. j·K < (i + 1)·m.
        (((i % self.centre_len) + 1) * self.len() - 1) / self.centre_len
    }

    /// Point and heading of line sample `j` (wrapping).
    pub fn sample(&self, j: usize) -> ([f64; 2], f64) {
        let j = j % self.len();
        (self.points[j], self.heading[j])
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn track(n: u8) -> Track {
        let text = match n {
            1 => include_str!("../../../tracks/paper-track1.csv"),
            2 => include_str!("../../../tracks/paper-track2.csv"),
            _ => include_str!("../../../tracks/paper-track3.csv"),
        };
        Track::from_csv_str("t", text, Track::DEFAULT_SPACING).expect("paper track")
    }

    /// Σ κ² ds of a closed polyline: κ the turning of the heading per metre at each vertex.
    fn bending(points: &[[f64; 2]]) -> f64 {
        let m = points.len();
        (0..m)
            .map(|i| {
                let (a, b, c) = (points[(i + m - 1) % m], points[i], points[(i + 1) % m]);
                let h1 = (b[1] - a[1]).atan2(b[0] - a[0]);
                let h2 = (c[1] - b[1]).atan2(c[0] - b[0]);
                let d = (h2 - h1 + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU)
                    - std::f64::consts::PI;
                let ds =
                    0.5 * ((b[0] - a[0]).hypot(b[1] - a[1]) + (c[0] - b[0]).hypot(c[1] - b[1]));
                d * d / ds
            })
            .sum()
    }

    #[test]
    fn the_line_stays_inside_and_bends_less_than_the_centre_line() {
        for n in 1..=3 {
            let t = track(n);
            let line = RacingLine::min_curvature(&t, 0.4, 5);
            assert_eq!(line.len(), t.len() / 5);
            for j in 0..line.len() {
                let (p, _) = line.sample(j);
                assert!(t.excess(p, None) <= -0.4 + 1e-6, "track {n} sample {j}: {p:?}");
                // Each line sample stands on the centre-line sample it is found from.
                let i = j * t.len() / line.len();
                assert_eq!(line.index_for(i), j);
            }
            let centre: Vec<[f64; 2]> =
                (0..line.len()).map(|j| t.point(j * t.len() / line.len())).collect();
            let (bc, bl) = (bending(&centre), bending(&line.points));
            // Measured: 0.83, 0.69 and 0.63 of the centre line's.
            assert!(bl < 0.9 * bc, "track {n}: {bl} vs centre {bc}");
        }
    }

    /// The objective of [`RacingLine::compromise`] at a closed polyline, and its length.
    fn objective(points: &[[f64; 2]], w: f64) -> (f64, f64) {
        let m = points.len();
        let (mut bend, mut len2, mut len) = (0.0, 0.0, 0.0);
        for i in 0..m {
            let (a, b, c) = (points[(i + m - 1) % m], points[i], points[(i + 1) % m]);
            bend += (a[0] - 2.0 * b[0] + c[0]).powi(2) + (a[1] - 2.0 * b[1] + c[1]).powi(2);
            len2 += (c[0] - b[0]).powi(2) + (c[1] - b[1]).powi(2);
            len += (c[0] - b[0]).hypot(c[1] - b[1]);
        }
        (bend + w * len2, len)
    }

    #[test]
    fn each_compromise_line_is_the_best_of_them_for_its_weight_and_shorter_as_it_grows() {
        let t = track(3);
        let ws = [0.0, 0.003, 0.03, 0.3, 3.0, 30.0];
        let lines: Vec<Vec<[f64; 2]>> = ws
            .iter()
            .map(|&w| {
                let l = RacingLine::compromise(&t, 0.24, 5, w);
                (0..l.len()).map(|j| l.sample(j).0).collect()
            })
            .collect();
        let base = RacingLine::min_curvature(&t, 0.24, 5);
        assert_eq!(lines[0], base.points, "w = 0 is the minimum-curvature line");
        for (a, &w) in ws.iter().enumerate() {
            // Every other line is feasible (the same bounds): none does better on this w's
            // objective (to the iterations' tolerance).
            let own = objective(&lines[a], w).0;
            for (b, other) in lines.iter().enumerate() {
                let theirs = objective(other, w).0;
                assert!(own <= theirs * (1.0 + 1e-6) + 1e-9, "w {w}: {own} vs line {b}'s {theirs}");
            }
            if a > 0 {
                let (shorter, longer) =
                    (objective(&lines[a], 0.0).1, objective(&lines[a - 1], 0.0).1);
                assert!(shorter < longer, "w {w}: {shorter} m vs {longer} m");
            }
        }
        // The heaviest weight is several metres shorter than minimum curvature (the limit lap's
        // line at λ = 0.3 1/m², w ≈ 0.075, is already 8 m shorter on this track: README).
        let (l0, l5) = (objective(&lines[0], 0.0).1, objective(&lines[5], 0.0).1);
        assert!(l5 < l0 - 3.0, "{l5} m vs {l0} m");
    }
}
