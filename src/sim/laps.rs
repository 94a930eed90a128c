//! Laps: crossings of the start/finish line, progress, lap and sector times.
//!
//! A lap counts when the car's CoG crosses the start/finish line — the segment through
//! `track.point(0)` perpendicular to `track.heading(0)`, from `width_right(0)` on the right to
//! `width_left(0)` on the left — in the racing direction, having covered at least
//! [`LAP_FRACTION`] of the track's length since the last counted crossing. So:
//! - the first crossing from the grid is the reference, not a lap (the grid is behind the
//!   line);
//! - a short cut that skips more than a tenth of the track does not count;
//! - crossing backwards never counts, and driving back and forth over the line does not
//!   either: the progress since the reference is gone.
//!
//! Progress is the centre-line arc length gained, wrap-aware ([`Track::progress_delta`]), but
//! a tick's gain is only believed while it is within [`JUMP_RATIO`] × the distance the CoG
//! actually travelled (plus [`JUMP_SLACK_M`]). On the inner side of a bend the projection runs
//! ahead of the CoG by R / (R − offset) — up to 5× on the paper's tightest bend with the car on
//! the inner edge — but crossing the infield makes the projection jump by metres in one tick;
//! such a tick is credited with the distance travelled instead, so a cut gains what it drove.
//!
//! Crossing times are interpolated within the tick (linearly in the signed distance to the
//! line); sector times likewise in progress. The three sectors end at 1/3 and 2/3 of the
//! length (progress since the lap's start) and at the line.

use crate::track::Track;

/// Share of the length a lap must cover since the last counted crossing.
pub const LAP_FRACTION: f64 = 0.9;
/// Most a tick's projected progress may exceed the CoG's travel by, as a ratio.
pub const JUMP_RATIO: f64 = 6.0;
/// Plus this much (m), for a car at rest whose projection wobbles.
pub const JUMP_SLACK_M: f64 = 0.05;

/// The start/finish line.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StartLine {
    pub origin: [f64; 2],
    /// Unit vector of the racing direction at the line.
    pub dir: [f64; 2],
    pub width_left: f64,
    pub width_right: f64,
}

impl StartLine {
    pub fn of(track: &Track) -> Self {
        let (s, c) = track.heading(0).sin_cos();
        Self {
            origin: track.point(0),
            dir: [c, s],
            width_left: track.width_left(0),
            width_right: track.width_right(0),
        }
    }

    /// Signed distance of `p` ahead of the line (m).
    pub fn ahead(&self, p: [f64; 2]) -> f64 {
        (p[0] - self.origin[0]) * self.dir[0] + (p[1] - self.origin[1]) * self.dir[1]
    }

    /// Signed distance of `p` to the left of the line's origin (m).
    pub fn left(&self, p: [f64; 2]) -> f64 {
        -(p[0] - self.origin[0]) * self.dir[1] + (p[1] - self.origin[1]) * self.dir[0]
    }

    /// The fraction of the step `p0 → p1` at which it crosses the line forwards, if it does
    /// within the line's span.
    pub fn crossing(&self, p0: [f64; 2], p1: [f64; 2]) -> Option<f64> {
        let (d0, d1) = (self.ahead(p0), self.ahead(p1));
        if !(d0 < 0.0 && d1 >= 0.0) {
            return None;
        }
        let f = d0 / (d0 - d1);
        let p = [p0[0] + f * (p1[0] - p0[0]), p0[1] + f * (p1[1] - p0[1])];
        let l = self.left(p);
        (-self.width_right..=self.width_left).contains(&l).then_some(f)
    }
}

/// A completed lap.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Lap {
    /// 1-based.
    pub number: u32,
    /// Race time of the crossing that completed it (s).
    pub at_s: f64,
    pub time_s: f64,
    pub sectors_s: [f64; 3],
}

/// One car's lap bookkeeping.
#[derive(Debug, Clone, Default)]
pub struct LapTracker {
    /// Progress since the race start (m), as credited (see the module documentation).
    pub progress: f64,
    /// Progress and race time at the last counted crossing; None until the first crossing.
    reference: Option<(f64, f64)>,
    /// Sector times of the lap in progress so far, and the time the current sector began.
    sectors: [f64; 3],
    next_sector: usize,
    sector_start: f64,
    pub laps: Vec<Lap>,
}

impl LapTracker {
    /// The progress credited for a tick whose projection moved by `ds` while the CoG travelled
    /// `travel` (m).
    pub fn credit(ds: f64, travel: f64) -> f64 {
        if ds.abs() <= JUMP_RATIO * travel + JUMP_SLACK_M {
            ds
        } else {
            travel.copysign(ds)
        }
    }

    /// Whether the car has crossed the line since leaving the grid.
    pub fn started(&self) -> bool {
        self.reference.is_some()
    }

    /// Progress since the last counted crossing (m); 0 before the first.
    pub fn lap_progress(&self) -> f64 {
        self.reference.map_or(0.0, |(p, _)| self.progress - p)
    }

    /// Advances by one tick from `t0` of length `ts`: the CoG went `p0 → p1` and the progress
    /// credited is `gain`. Returns the lap completed in this tick, if any.
    pub fn step(
        &mut self,
        line: &StartLine,
        length: f64,
        (p0, p1): ([f64; 2], [f64; 2]),
        gain: f64,
        (t0, ts): (f64, f64),
    ) -> Option<Lap> {
        let before = self.progress;
        self.progress += gain;
        if let Some((p_ref, _)) = self.reference {
            while self.next_sector < 2 {
                let target = p_ref + (self.next_sector + 1) as f64 * length / 3.0;
                if self.progress < target || gain <= 0.0 {
                    break;
                }
                let t = t0 + ((target - before) / gain).clamp(0.0, 1.0) * ts;
                self.sectors[self.next_sector] = t - self.sector_start;
                self.sector_start = t;
                self.next_sector += 1;
            }
        }
        let f = line.crossing(p0, p1)?;
        let (t, at) = (t0 + f * ts, before + f * gain);
        let Some((p_ref, t_ref)) = self.reference else {
            self.restart(at, t);
            return None;
        };
        if at - p_ref < LAP_FRACTION * length {
            return None;
        }
        let time_s = t - t_ref;
        let mut sectors = self.sectors;
        // A sector split not reached (only with a lap fraction under 2/3) stays zero.
        sectors[2] = time_s - sectors[0] - sectors[1];
        let lap = Lap { number: self.laps.len() as u32 + 1, at_s: t, time_s, sectors_s: sectors };
        self.laps.push(lap);
        self.restart(at, t);
        Some(lap)
    }

    fn restart(&mut self, progress: f64, t: f64) {
        self.reference = Some((progress, t));
        self.sectors = [0.0; 3];
        self.next_sector = 0;
        self.sector_start = t;
    }

    pub fn best_lap(&self) -> Option<f64> {
        self.laps.iter().map(|l| l.time_s).min_by(f64::total_cmp)
    }
}
