//! The replay's lidar scans: for each car that carried a lidar, its scans recomputed from the
//! run folder ([`RunScans`]), thinned and packed so that the page stays small, for
//! `assets/replay.js` to draw the scan of the car chosen at the replayed time.
//!
//! Decisions:
//! - At most [`MAX_BEAMS`] beams a scan (every `k`-th, `k` the smallest that fits: 120 of the
//!   default 1080), a scan about every [`SCAN_EVERY_S`] of race time (a multiple of the lidar's
//!   `every`), and at most [`MAX_SCANS`] scans a car (a longer race is thinned further).
//! - Ranges in centimetres, as little-endian u16 in base64 (2.7 characters a beam, against 4
//!   for the numbers in JSON); the pose the scan was taken from to the centimetre and the
//!   milliradian. A two-lap race of the paper's track with one lidar car adds 182 kB (a
//!   page of 637 kB; `tests/network/report_browser.rs` prints it).
//! - A scan is drawn where it was taken, in the world: its points lie on what the beams met.
//! - No lidar, no data: the page of a race without one is as it was.

use serde::Serialize;

use crate::race::{RunRecord, RunScans};

/// Most beams kept a scan.
pub const MAX_BEAMS: usize = 120;
/// About this long between two scans kept (s).
pub const SCAN_EVERY_S: f64 = 0.1;
/// Most scans kept a car.
pub const MAX_SCANS: usize = 1200;

/// One lidar car's scans, as the page reads them.
#[derive(Serialize)]
pub(super) struct ReplayScans {
    /// The car's index in the replay's cars (starting order).
    pub car: usize,
    /// Ticks between two scans kept: scan `j` is tick `j · step`.
    pub step: u64,
    /// Beams kept a scan, the bearing of the first from the heading and between two (rad).
    pub beams: usize,
    pub a0: f64,
    pub da: f64,
    /// The lidar ahead of the centre of gravity (m).
    pub mount: f64,
    /// A range of this many centimetres or more met nothing.
    pub max_cm: u32,
    /// Per scan kept: the pose it was taken from (m, m, rad).
    pub x: Vec<f64>,
    pub y: Vec<f64>,
    pub phi: Vec<f64>,
    /// Per scan kept: the ranges (base64 of little-endian u16 centimetres); empty where the
    /// car took no scan (it had left the track).
    pub r: Vec<String>,
}

fn round(v: f64, scale: f64) -> f64 {
    (v * scale).round() / scale
}

/// The scans of every lidar car of `run`; none in a race without lidar.
pub(super) fn replay_scans(run: &RunRecord) -> Vec<ReplayScans> {
    let scans = RunScans::new(run);
    if !scans.any() {
        return Vec::new();
    }
    let ticks = run.cars.iter().filter_map(|c| c.tick.last()).max().map_or(0, |&k| k + 1);
    let (mut others, mut ranges) = (Vec::new(), Vec::new());
    let mut out = Vec::new();
    for car in 0..run.cars.len() {
        let Some(lidar) = scans.lidar(car).copied() else { continue };
        let every = u64::from(lidar.every);
        let wanted = ((SCAN_EVERY_S / run.setup.ts).round() as u64).max(1);
        let wanted = wanted.max(ticks.div_ceil(MAX_SCANS as u64));
        let step = wanted.div_ceil(every) * every;
        let stride = lidar.beams.div_ceil(MAX_BEAMS);
        let max_cm = (lidar.range_m * 100.0).round() as u32;
        let mut s = ReplayScans {
            car,
            step,
            beams: lidar.beams.div_ceil(stride),
            a0: lidar.angle_min(),
            da: lidar.angle_step() * stride as f64,
            mount: lidar.mount_m,
            max_cm,
            x: Vec::new(),
            y: Vec::new(),
            phi: Vec::new(),
            r: Vec::new(),
        };
        for tick in (0..ticks).step_by(step as usize) {
            let pose = scans.pose(car, tick);
            let taken = scans.scan(car, tick, &mut others, &mut ranges);
            let (Some(p), true) = (pose, taken) else {
                s.x.push(0.0);
                s.y.push(0.0);
                s.phi.push(0.0);
                s.r.push(String::new());
                continue;
            };
            s.x.push(round(p.x, 100.0));
            s.y.push(round(p.y, 100.0));
            s.phi.push(round(p.phi, 1000.0));
            // Ranges are within [0, range_m], range_m ≤ 100 m: at most 10 000 cm.
            let cm = ranges.iter().step_by(stride).map(|&r| (f64::from(r) * 100.0).round() as u16);
            let bytes: Vec<u8> = cm.flat_map(u16::to_le_bytes).collect();
            s.r.push(base64(&bytes));
        }
        out.push(s);
    }
    out
}

/// Standard base64 with padding, as the page's `atob` reads it.
fn base64(bytes: &[u8]) -> String {
    const ABC: &[u8; 64] = b"ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
    let mut out = String::with_capacity(bytes.len().div_ceil(3) * 4);
    for chunk in bytes.chunks(3) {
        let b = [chunk[0], *chunk.get(1).unwrap_or(&0), *chunk.get(2).unwrap_or(&0)];
        let n = (u32::from(b[0]) << 16) | (u32::from(b[1]) << 8) | u32::from(b[2]);
        for i in 0..4 {
            out.push(if i <= chunk.len() {
                ABC[(n >> (18 - 6 * i) & 63) as usize] as char
            } else {
                '='
            });
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::base64;

    #[test]
    fn base64_is_the_standard_one() {
        assert_eq!(base64(b""), "");
        assert_eq!(base64(b"f"), "Zg==");
        assert_eq!(base64(b"fo"), "Zm8=");
        assert_eq!(base64(b"foo"), "Zm9v");
        assert_eq!(base64(&[0xe8, 0x03, 0xff]), "6AP/");
    }
}
