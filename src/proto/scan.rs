//! `car/<car>/scan`: a lidar scan, binary (docs/protocol.md §10): a fixed 56-byte header,
//! then the ranges as little-endian f32. JSON would spend five times the bytes on 1080 numbers
//! at 30 Hz per car, and the ranges are f32 already.
//!
//! ```text
//! offset  size  field
//!  0      4     magic "PWLS"
//!  4      2     version (u16, 1)
//!  6      2     header length in bytes (u16, 56): the ranges start here
//!  8      8     tick (u64)
//! 16      8     angle_min_rad (f64): bearing of beam 0 from the heading, CCW positive
//! 24      8     angle_step_rad (f64): between neighbouring beams
//! 32      8     range_m (f64): the farthest return, what "no return" reads
//! 40      8     mount_m (f64): the lidar ahead of the centre of gravity
//! 48      4     beams (u32)
//! 52      4     reserved (0)
//! 56      4·n   ranges (f32 each)
//! ```
//! All little-endian. A decoder refuses a wrong magic, another version, a length that does not
//! match the beam count, non-finite header values and ranges outside `[0, range_m]`.

use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

/// The four bytes a scan starts with.
pub const MAGIC: [u8; 4] = *b"PWLS";
/// The scan encoding's version (its own: the JSON messages' `v` is [`super::PROTOCOL_VERSION`]).
pub const SCAN_VERSION: u16 = 1;
/// Header bytes before the ranges.
pub const HEADER_BYTES: usize = 56;
/// Most beams a scan may have (as a scenario's lidar).
pub const MAX_BEAMS: usize = 10_000;

/// A car's lidar as the race info describes it (`cars[].lidar`), so that an agent knows what
/// its scans hold and when they come before the first one arrives.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct LidarInfo {
    /// Beams per scan.
    pub beams: u32,
    /// Angle from the first beam to the last (rad); beam 0 at −fov/2, the rightmost.
    pub fov_rad: f64,
    /// Farthest return (m); also what a beam that meets nothing reads.
    pub range_m: f64,
    /// Standard deviation of the range noise (m).
    pub sigma_m: f64,
    /// How far ahead of the centre of gravity the lidar sits (m).
    pub mount_m: f64,
    /// One scan every this many ticks, at the ticks divisible by it.
    pub every: u32,
}

/// One scan.
#[derive(Debug, Clone, PartialEq)]
pub struct Scan {
    pub tick: u64,
    pub angle_min_rad: f64,
    pub angle_step_rad: f64,
    pub range_m: f64,
    pub mount_m: f64,
    pub ranges: Vec<f32>,
}

/// Why bytes are not a scan.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ScanError {
    #[error("decoding scan: {len} bytes, fewer than the {HEADER_BYTES}-byte header")]
    Short { len: usize },
    #[error("decoding scan: the payload does not start with \"PWLS\"")]
    Magic,
    #[error("decoding scan: encoding version {got}, this build reads {SCAN_VERSION}")]
    Version { got: u16 },
    #[error("decoding scan: header length {got}, expected at least {HEADER_BYTES}")]
    Header { got: u16 },
    #[error("decoding scan: {beams} beams (at most {MAX_BEAMS})")]
    Beams { beams: u32 },
    #[error(
        "decoding scan: {len} bytes, but {beams} beams after a {header}-byte header are {want}"
    )]
    Length { len: usize, beams: u32, header: usize, want: usize },
    #[error("decoding scan: {field} is {value}, not a finite number in range")]
    Field { field: &'static str, value: f64 },
    #[error("decoding scan: beam {beam} reads {value}, outside [0, {range}] m")]
    Range { beam: usize, value: f32, range: f64 },
}

impl Scan {
    /// The bytes of `car/<car>/scan`.
    pub fn encode(&self) -> Vec<u8> {
        let mut out = Vec::with_capacity(HEADER_BYTES + 4 * self.ranges.len());
        out.extend_from_slice(&MAGIC);
        out.extend_from_slice(&SCAN_VERSION.to_le_bytes());
        out.extend_from_slice(&(HEADER_BYTES as u16).to_le_bytes());
        out.extend_from_slice(&self.tick.to_le_bytes());
        for v in [self.angle_min_rad, self.angle_step_rad, self.range_m, self.mount_m] {
            out.extend_from_slice(&v.to_le_bytes());
        }
        out.extend_from_slice(&(self.ranges.len() as u32).to_le_bytes());
        out.extend_from_slice(&0u32.to_le_bytes());
        for r in &self.ranges {
            out.extend_from_slice(&r.to_le_bytes());
        }
        out
    }

    /// A scan from the bytes of `car/<car>/scan`, every field checked.
    pub fn decode(bytes: &[u8]) -> Result<Scan, ScanError> {
        if bytes.len() < HEADER_BYTES {
            return Err(ScanError::Short { len: bytes.len() });
        }
        let u16_at = |o: usize| u16::from_le_bytes([bytes[o], bytes[o + 1]]);
        let u32_at = |o: usize| u32::from_le_bytes(bytes[o..o + 4].try_into().expect("4 bytes"));
        let u64_at = |o: usize| u64::from_le_bytes(bytes[o..o + 8].try_into().expect("8 bytes"));
        let f64_at = |o: usize| f64::from_bits(u64_at(o));
        if bytes[..4] != MAGIC {
            return Err(ScanError::Magic);
        }
        if u16_at(4) != SCAN_VERSION {
            return Err(ScanError::Version { got: u16_at(4) });
        }
        let header = u16_at(6);
        if usize::from(header) < HEADER_BYTES {
            return Err(ScanError::Header { got: header });
        }
        let beams = u32_at(48);
        if beams as usize > MAX_BEAMS {
            return Err(ScanError::Beams { beams });
        }
        let header = usize::from(header);
        let want = header + 4 * beams as usize;
        if bytes.len() != want {
            return Err(ScanError::Length { len: bytes.len(), beams, header, want });
        }
        let field = |field, value: f64, ok: bool| match value.is_finite() && ok {
            true => Ok(value),
            false => Err(ScanError::Field { field, value }),
        };
        let range_m = field("range_m", f64_at(32), f64_at(32) > 0.0)?;
        let scan = Scan {
            tick: u64_at(8),
            angle_min_rad: field("angle_min_rad", f64_at(16), true)?,
            angle_step_rad: field("angle_step_rad", f64_at(24), f64_at(24) > 0.0)?,
            range_m,
            mount_m: field("mount_m", f64_at(40), true)?,
            ranges: bytes[header..]
                .chunks_exact(4)
                .map(|c| f32::from_le_bytes(c.try_into().expect("4 bytes")))
                .collect(),
        };
        for (beam, &value) in scan.ranges.iter().enumerate() {
            if !(value >= 0.0 && f64::from(value) <= range_m) {
                return Err(ScanError::Range { beam, value, range: range_m });
            }
        }
        Ok(scan)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scan() -> Scan {
        Scan {
            tick: 42,
            angle_min_rad: -2.35,
            angle_step_rad: 4.7 / 1079.0,
            range_m: 10.0,
            mount_m: 0.2,
            ranges: (0..1080).map(|i| (i % 100) as f32 * 0.1).collect(),
        }
    }

    #[test]
    fn a_scan_survives_the_wire_bit_for_bit() {
        let s = scan();
        let bytes = s.encode();
        assert_eq!(bytes.len(), HEADER_BYTES + 4 * 1080);
        assert_eq!(&bytes[..4], b"PWLS");
        assert_eq!(bytes[8], 42);
        assert_eq!(Scan::decode(&bytes), Ok(s));
    }

    #[test]
    fn broken_bytes_are_refused_with_what_is_wrong() {
        let good = scan().encode();
        let with = |f: &dyn Fn(&mut Vec<u8>)| {
            let mut b = good.clone();
            f(&mut b);
            Scan::decode(&b)
        };
        assert_eq!(Scan::decode(&good[..10]), Err(ScanError::Short { len: 10 }));
        assert_eq!(with(&|b| b[0] = b'X'), Err(ScanError::Magic));
        assert_eq!(with(&|b| b[4] = 2), Err(ScanError::Version { got: 2 }));
        assert_eq!(with(&|b| b[6] = 8), Err(ScanError::Header { got: 8 }));
        assert!(matches!(with(&|b| b.truncate(b.len() - 1)), Err(ScanError::Length { .. })));
        assert!(matches!(
            with(&|b| b[48..52].copy_from_slice(&20_000u32.to_le_bytes())),
            Err(ScanError::Beams { beams: 20_000 })
        ));
        let nan = f64::NAN.to_le_bytes();
        assert!(matches!(
            with(&|b| b[24..32].copy_from_slice(&nan)),
            Err(ScanError::Field { field: "angle_step_rad", .. })
        ));
        let far = 11.0f32.to_le_bytes();
        assert!(matches!(
            with(&|b| b[56 + 8..56 + 12].copy_from_slice(&far)),
            Err(ScanError::Range { beam: 2, .. })
        ));
        let below = (-0.5f32).to_le_bytes();
        assert!(with(&|b| b[56..60].copy_from_slice(&below)).is_err());
        // A longer header (a later version's extra fields) is skipped, not misread.
        let mut longer = good[..HEADER_BYTES].to_vec();
        longer[6] = 60;
        longer.extend_from_slice(&[0; 4]);
        longer.extend_from_slice(&good[HEADER_BYTES..]);
        assert_eq!(Scan::decode(&longer), Ok(scan()));
    }
}
