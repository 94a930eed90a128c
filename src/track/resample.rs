//! Resampling a closed centre line at a fixed arc length, as the paper's reference generator
//! assumes (eq. 6: K samples with constant spacing d_s, so that "P samples ahead" is a distance),
//! and the local geometry of the samples: heading and curvature.

use super::parse::{dist, Row, TrackError};
use std::f64::consts::PI;

/// Half-width (m) of the arc over which curvature is measured: the heading change across
/// ±0.5 m, i.e. the "1 m chord" of the track table. A shorter base would turn the 5 significant
/// digits of the authors' files into curvature noise.
pub(super) const CURVATURE_HALF_BASE_M: f64 = 0.5;

/// The resampled centre line.
#[derive(Debug, Clone)]
pub(super) struct Samples {
    pub points: Vec<[f64; 2]>,
    pub width_left: Vec<f64>,
    pub width_right: Vec<f64>,
    pub heading: Vec<f64>,
    pub curvature: Vec<f64>,
    /// Length of the input polyline, closing segment included (m).
    pub length: f64,
    /// Actual spacing `length / K` (m).
    pub spacing: f64,
}

/// Resamples the closed polyline through `rows` at `K = round(L / spacing)` evenly spaced arc
/// lengths, so that the loop closes with the same step as everywhere else; positions and widths
/// are interpolated linearly along each input segment.
pub(super) fn resample(rows: &[Row], spacing: f64) -> Result<Samples, TrackError> {
    if !spacing.is_finite() || spacing <= 0.0 {
        return Err(TrackError::BadSpacing { value: spacing });
    }
    let n = rows.len();
    // cum[j]: arc length at row j; cum[n] = L (the implicit closing segment included).
    let mut cum = Vec::with_capacity(n + 1);
    cum.push(0.0);
    for j in 0..n {
        let next = rows[(j + 1) % n].p;
        cum.push(cum[j] + dist(rows[j].p, next));
    }
    let length = cum[n];
    let k_float = (length / spacing).round();
    if k_float < 4.0 {
        return Err(TrackError::SpacingTooCoarse { spacing, length });
    }
    let k = k_float as usize;
    let ds = length / k as f64;

    let mut points = Vec::with_capacity(k);
    let mut width_left = Vec::with_capacity(k);
    let mut width_right = Vec::with_capacity(k);
    let mut seg = 0;
    for i in 0..k {
        let s = i as f64 * ds;
        while seg + 1 < n && cum[seg + 1] <= s {
            seg += 1;
        }
        let (a, b) = (rows[seg], rows[(seg + 1) % n]);
        let t = ((s - cum[seg]) / (cum[seg + 1] - cum[seg])).clamp(0.0, 1.0);
        points.push([lerp(a.p[0], b.p[0], t), lerp(a.p[1], b.p[1], t)]);
        width_left.push(lerp(a.w_left, b.w_left, t));
        width_right.push(lerp(a.w_right, b.w_right, t));
    }

    // Heading by central differences: the chord from i-1 to i+1 is parallel to the tangent at
    // i up to O(ds²) on a smooth curve.
    let heading: Vec<f64> = (0..k)
        .map(|i| {
            let (a, b) = (points[(i + k - 1) % k], points[(i + 1) % k]);
            (b[1] - a[1]).atan2(b[0] - a[0])
        })
        .collect();

    // Curvature = dθ/ds, from the heading change across ±m samples (signed, > 0 turning left).
    let m = ((CURVATURE_HALF_BASE_M / ds).round() as usize).clamp(1, (k - 1) / 2);
    let curvature: Vec<f64> = (0..k)
        .map(|i| wrap_angle(heading[(i + m) % k] - heading[(i + k - m) % k]) / (2 * m) as f64 / ds)
        .collect();

    Ok(Samples { points, width_left, width_right, heading, curvature, length, spacing: ds })
}

#[inline]
pub(super) fn lerp(a: f64, b: f64, t: f64) -> f64 {
    a + t * (b - a)
}

/// Wraps an angle into (−π, π].
#[inline]
pub(super) fn wrap_angle(a: f64) -> f64 {
    let w = (a + PI).rem_euclid(2.0 * PI) - PI;
    if w <= -PI {
        w + 2.0 * PI
    } else {
        w
    }
}
