//! Closing the loop at the start/finish seam.
//!
//! A centre line recorded by driving a lap does not end exactly where it began. The paper's
//! files show both ways it goes wrong: the last row lies 5–7 cm *past* the first (tracks 1 and
//! 3), so the implicit closing segment runs backwards, and the lap ends 2–8 cm to the side of
//! the start. Read literally, that is a Z-shaped kink on the start line: a heading at sample 0
//! of 14° (track 1) and 66° (track 3) instead of +x, and a spurious "radius" under 2 m there (the 1 m-chord
//! minimum radii of about 2.1 m and 1.7 m quoted for tracks 1 and 3 are this kink; away from it
//! every paper track bends no tighter than about 2.5 m). So, before resampling:
//! 1. trailing rows within [`OVERLAP_M`] of the first row that lie ahead of it along the start
//!    direction are dropped (the lap overlaps its own beginning);
//! 2. the remaining sideways mismatch (across the bisector of the last and the first segment,
//!    along which a smooth curve's closing chord would lie) is blended out over the last
//!    [`BLEND_M`] of the lap with a smoothstep ramp.
//!
//! Both are no-ops on a loop that already closes cleanly.

use super::parse::{dist, Row};

/// How close (m) to the first row a trailing row must be to count as overlapping it.
pub const OVERLAP_M: f64 = 0.5;

/// Length (m) of the lap's end over which the sideways seam mismatch is blended out: over 5 m
/// the paper's worst mismatch (8.4 cm) tilts the line by under 1.5° and changes its curvature
/// by at most 0.02 1/m (6 × mismatch / length², the smoothstep's peak).
pub const BLEND_M: f64 = 5.0;

/// What closing the seam did to the rows of a file.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct SeamFix {
    /// Trailing rows dropped because they ran past the start.
    pub dropped_rows: usize,
    /// Sideways shift (m) applied to the last row, ramped to zero [`BLEND_M`] before it.
    pub lateral_shift_m: f64,
}

/// Closes the seam in place (see the module documentation). Keeps at least 4 rows. Only a
/// closing gap within [`OVERLAP_M`] is touched: a coarser file closes with an ordinary segment.
pub(super) fn close(rows: &mut Vec<Row>) -> SeamFix {
    let mut fix = SeamFix::default();
    let p0 = rows[0].p;
    let t0 = unit(p0, rows[1].p);
    let ahead = |p: [f64; 2]| (p[0] - p0[0]) * t0[0] + (p[1] - p0[1]) * t0[1];
    while rows.len() > 4 && {
        let last = rows[rows.len() - 1].p;
        ahead(last) > 0.0 && dist(last, p0) <= OVERLAP_M
    } {
        rows.pop();
        fix.dropped_rows += 1;
    }

    let n = rows.len();
    let last = rows[n - 1].p;
    if dist(last, p0) > OVERLAP_M {
        return fix;
    }
    // On a smooth curve the closing chord lies along the bisector of the last and the first
    // segment; what is left of the gap perpendicular to that bisector is the mismatch.
    let (u_last, u_first) = (unit(rows[n - 2].p, last), t0);
    let bis = [u_last[0] + u_first[0], u_last[1] + u_first[1]];
    let nb = bis[0].hypot(bis[1]);
    if nb < 1.0 {
        return fix; // The line turns by more than 120° across the seam: no direction to keep.
    }
    let tm = [bis[0] / nb, bis[1] / nb];
    let gap = [p0[0] - last[0], p0[1] - last[1]];
    let along = gap[0] * tm[0] + gap[1] * tm[1];
    let side = [gap[0] - along * tm[0], gap[1] - along * tm[1]];
    fix.lateral_shift_m = side[0].hypot(side[1]);
    if fix.lateral_shift_m < 1e-9 {
        return fix;
    }
    // Ramp from 0 at BLEND_M before the last row to 1 at it, measured back along the line.
    let mut back = 0.0;
    for j in (1..n).rev() {
        if back >= BLEND_M {
            break;
        }
        let u = 1.0 - back / BLEND_M;
        let w = u * u * (3.0 - 2.0 * u);
        back += dist(rows[j].p, rows[j - 1].p);
        rows[j].p = [rows[j].p[0] + w * side[0], rows[j].p[1] + w * side[1]];
    }
    fix
}

fn unit(a: [f64; 2], b: [f64; 2]) -> [f64; 2] {
    let d = dist(a, b);
    [(b[0] - a[0]) / d, (b[1] - a[1]) / d]
}
