//! Tracks: an F1TENTH centre line resampled at a fixed arc length, its widths, boundaries, the
//! projection of a point onto it, and lap progress.
//!
//! The track is the set of points whose distance to the centre-line polyline is within the
//! width on their side (a union of discs along the line, not a normal offset): that stays well
//! defined where the line's radius drops below the half-width and a normal offset folds over
//! itself on the inner side (F1TENTH hairpins; on the paper's tracks only the unclosed start
//! line did, see [`seam`]). [`Track::excess`] and [`Track::boundaries`] both use it.
//!
//! No I/O here: the caller reads the file and passes its text to [`Track::from_csv_str`].
//!
//! - [`parse`]: the CSV and its errors ([`TrackError`]), a centre line that crosses itself
//!   and one of absurd length included.
//! - [`seam`]: closing the loop cleanly at the start/finish line.
//! - `resample`: fixed-spacing samples, heading, curvature.
//! - `project`: nearest sample, projection, excess.
//! - `boundary`: the boundary polylines, folds removed.

mod boundary;
pub mod parse;
mod project;
mod resample;
pub mod seam;

use std::sync::OnceLock;

use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

pub use boundary::Folds;
pub use parse::TrackError;
use resample::lerp;
pub use seam::SeamFix;

/// A static circular obstacle (the paper's parked cars): centre and physical radius R_j.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Obstacle {
    pub x: f64,
    pub y: f64,
    pub radius: f64,
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Projection {
    /// Nearest centre-line sample.
    pub index: usize,
    /// Arc length of the projection onto the centre-line polyline, in [0, length).
    pub s: f64,
    /// Signed lateral offset, positive to the left of the racing direction.
    pub lateral: f64,
    /// The projected point on the centre line.
    pub point: [f64; 2],
    /// Heading of the centre line there (rad).
    pub heading: f64,
}

/// The track's edges, each a closed polyline (the last point connects to the first), in the
/// racing direction.
#[derive(Debug, Clone, PartialEq)]
pub struct Boundaries {
    pub left: Vec<[f64; 2]>,
    pub right: Vec<[f64; 2]>,
}

/// A closed centre line sampled every [`Track::spacing`] metres along its arc length.
#[derive(Debug, Clone)]
pub struct Track {
    name: String,
    points: Vec<[f64; 2]>,
    heading: Vec<f64>,
    curvature: Vec<f64>,
    width_left: Vec<f64>,
    width_right: Vec<f64>,
    length: f64,
    spacing: f64,
    max_half_width: f64,
    /// Half-size of the windowed nearest-sample search, in samples.
    window: usize,
    seam: SeamFix,
    /// Built on first use: an O(K²) pass that most users of a track never need.
    boundaries: OnceLock<(Boundaries, Folds)>,
}

impl Track {
    /// The paper's sampling d_s (m): with P = 90 the reference point is 9 m ahead.
    pub const DEFAULT_SPACING: f64 = 0.1;
    /// Half-size (m) of the windowed nearest-sample search. Non-adjacent parts of the paper's
    /// tracks are at least 5 m apart, and a car moves well under 1 m per control period.
    pub const SEARCH_WINDOW_M: f64 = 5.0;

    /// Builds a track from the text of an F1TENTH centre-line CSV (see [`parse`]), with the
    /// start/finish seam closed (see [`seam`]), resampled at `spacing` metres (actual spacing
    /// `L / round(L / spacing)`, so the loop closes evenly).
    pub fn from_csv_str(name: &str, text: &str, spacing: f64) -> Result<Track, TrackError> {
        if !spacing.is_finite() || spacing <= 0.0 {
            return Err(TrackError::BadSpacing { value: spacing });
        }
        let mut rows = parse::parse_rows(text)?;
        let seam = seam::close(&mut rows);
        parse::check_simple(&rows)?;
        let r = resample::resample(&rows, spacing)?;
        let k = r.points.len();
        let max_half_width =
            r.width_left.iter().chain(&r.width_right).fold(0.0_f64, |a, &b| a.max(b));
        let window = ((Self::SEARCH_WINDOW_M / r.spacing).ceil() as usize).clamp(1, (k - 1) / 2);
        Ok(Track {
            name: name.to_string(),
            points: r.points,
            heading: r.heading,
            curvature: r.curvature,
            width_left: r.width_left,
            width_right: r.width_right,
            length: r.length,
            spacing: r.spacing,
            max_half_width,
            window,
            seam,
            boundaries: OnceLock::new(),
        })
    }

    pub fn name(&self) -> &str {
        &self.name
    }
    /// Number of samples K.
    pub fn len(&self) -> usize {
        self.points.len()
    }
    pub fn is_empty(&self) -> bool {
        self.points.is_empty()
    }
    /// Length of the closed centre line L (m).
    pub fn length(&self) -> f64 {
        self.length
    }
    /// Actual sample spacing L / K (m).
    pub fn spacing(&self) -> f64 {
        self.spacing
    }
    /// Half-size of the windowed nearest-sample search, in samples.
    pub fn search_window(&self) -> usize {
        self.window
    }
    /// What was done to the file's rows to close the loop at the start line.
    pub fn seam_fix(&self) -> SeamFix {
        self.seam
    }
    /// The largest width on either side (m).
    pub fn max_half_width(&self) -> f64 {
        self.max_half_width
    }

    // Per-sample accessors: the index wraps (modulo K), so `i + P` needs no care at the finish.
    pub fn point(&self, i: usize) -> [f64; 2] {
        self.points[i % self.len()]
    }
    pub fn s(&self, i: usize) -> f64 {
        (i % self.len()) as f64 * self.spacing
    }
    pub fn heading(&self, i: usize) -> f64 {
        self.heading[i % self.len()]
    }
    /// Signed curvature (1/m), positive turning left, measured over a 1 m base.
    pub fn curvature(&self, i: usize) -> f64 {
        self.curvature[i % self.len()]
    }
    pub fn width_left(&self, i: usize) -> f64 {
        self.width_left[i % self.len()]
    }
    pub fn width_right(&self, i: usize) -> f64 {
        self.width_right[i % self.len()]
    }

    /// The sample index at or just before arc length `s` (any real `s`, wrapped).
    pub fn index_at(&self, s: f64) -> usize {
        let u = s.rem_euclid(self.length) / self.spacing;
        (u.floor() as usize) % self.len()
    }

    /// The point of the centre-line polyline at arc length `s` (wrapped).
    pub fn point_at(&self, s: f64) -> [f64; 2] {
        let u = s.rem_euclid(self.length) / self.spacing;
        let i = (u.floor() as usize) % self.len();
        let t = (u - u.floor()).clamp(0.0, 1.0);
        let (a, b) = (self.point(i), self.point(i + 1));
        [lerp(a[0], b[0], t), lerp(a[1], b[1], t)]
    }

    /// The left and right edges, folds removed (see `boundary`). Cached after the first call.
    pub fn boundaries(&self) -> Boundaries {
        self.boundaries_ref().clone()
    }

    /// [`Track::boundaries`] without the copy.
    pub fn boundaries_ref(&self) -> &Boundaries {
        &self.boundaries.get_or_init(|| boundary::build(self)).0
    }

    /// How many offset points the boundaries dropped as folded (see `boundary`).
    pub fn folds(&self) -> Folds {
        self.boundaries.get_or_init(|| boundary::build(self)).1
    }

    /// Wrap-aware progress from `s_from` to `s_to` along the loop, in (−L/2, L/2].
    pub fn progress_delta(&self, s_from: f64, s_to: f64) -> f64 {
        let d = (s_to - s_from).rem_euclid(self.length);
        if d > 0.5 * self.length {
            d - self.length
        } else {
            d
        }
    }

    /// Smallest radius of the centre line, 1 / max |κ| (m).
    pub fn min_radius(&self) -> f64 {
        1.0 / self.curvature.iter().fold(0.0_f64, |a, &c| a.max(c.abs()))
    }

    /// Samples whose radius is below the width on the inner side of their bend: there a normal
    /// offset of the centre line folds over itself.
    pub fn tight_spots(&self) -> Vec<usize> {
        (0..self.len())
            .filter(|&i| {
                let c = self.curvature[i];
                let inner = if c > 0.0 { self.width_left[i] } else { self.width_right[i] };
                c.abs() * inner > 1.0
            })
            .collect()
    }

    /// Signed area enclosed by the centre line (m²): positive for an anticlockwise loop.
    pub fn signed_area(&self) -> f64 {
        let k = self.len();
        0.5 * (0..k)
            .map(|i| {
                let (a, b) = (self.points[i], self.points[(i + 1) % k]);
                a[0] * b[1] - b[0] * a[1]
            })
            .sum::<f64>()
    }
}

#[cfg(test)]
mod tests;
