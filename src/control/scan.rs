//! A lidar scan as a controller reads it: the beams' layout and their ranges, borrowed.
//!
//! The race computes scans (`crate::sim::lidar`) and sends them on `car/<car>/scan`
//! (docs/protocol.md); the controller only needs where each beam points and what it read.
//! Beam `i` points at `angle_min_rad + i · angle_step_rad` from the car's heading,
//! counter-clockwise positive (beam 0 is the rightmost), from a point `mount_m` ahead of the
//! car's centre of gravity on its axis.

/// One scan, borrowed from whoever holds it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ScanView<'a> {
    /// The tick the scan was taken at (a lidar may scan every k ticks: it can be older than
    /// the observation's tick).
    pub tick: u64,
    /// Bearing of beam 0 from the car's heading (rad).
    pub angle_min_rad: f64,
    /// Angle between neighbouring beams (rad).
    pub angle_step_rad: f64,
    /// The lidar's range (m): what a beam that meets nothing reads.
    pub range_m: f64,
    /// How far ahead of the centre of gravity the lidar sits (m).
    pub mount_m: f64,
    /// Range per beam (m).
    pub ranges: &'a [f32],
}

impl ScanView<'_> {
    /// The bearing of beam `i` from the car's heading (rad).
    pub fn angle(&self, i: usize) -> f64 {
        self.angle_min_rad + i as f64 * self.angle_step_rad
    }
}
