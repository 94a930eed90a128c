//! The excitation programme: what a car does during a system-identification experiment.
//!
//! A programme is data, a list of segments in an agent profile (`controller = "excitation"`,
//! `[[excitation.segment]]`), played one after the other from the start signal. Each segment
//! sets
//! - the duty: a constant `duty` (a launch from standstill, a coast-down at 0), or a `speed` to
//!   hold (feed-forward of the steady-state duty plus a proportional term on `vx`);
//! - the steering: a base (`follow`: pure pursuit on the centre line, so that the car stays
//!   on the test pad; `straight`: 0) plus a step `steer_offset` and a sine of
//!   `steer_amplitude` whose frequency sweeps linearly from `steer_hz` to `steer_hz_end`
//!   (a chirp; equal ends give a slalom).
//!
//! Whether a segment's samples are fitted on or held out is its `role`.
//! After the last segment the car coasts (duty 0) on the centre line.

use std::f64::consts::TAU;
use std::sync::Arc;

use serde::{Deserialize, Serialize};

use crate::control::pure_pursuit::{PurePursuit, PurePursuitTuning};
use crate::model::{Input, State, VehicleParams, VX};
use crate::track::Track;

/// Whether a segment's samples are fitted on or held out for validation.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Role {
    #[default]
    Fit,
    Validate,
}

impl Role {
    pub fn name(self) -> &'static str {
        match self {
            Role::Fit => "fit",
            Role::Validate => "validate",
        }
    }
}

/// Steering stop the programme stays inside (rad): the rules' default, π/6.
pub const MAX_STEER_RAD: f64 = std::f64::consts::FRAC_PI_6;

/// The steering a segment starts from.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum SteerBase {
    /// Pure pursuit on the centre line.
    #[default]
    Follow,
    /// Zero.
    Straight,
}

/// One segment as written.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Segment {
    pub name: String,
    pub duration_s: f64,
    /// Constant duty in [0, 1]; exclusive with `speed`.
    #[serde(default)]
    pub duty: Option<f64>,
    /// Speed to hold (m/s); exclusive with `duty`.
    #[serde(default)]
    pub speed: Option<f64>,
    #[serde(default)]
    pub steer: SteerBase,
    /// Added to the base steering for the whole segment (rad): a step at its start.
    #[serde(default)]
    pub steer_offset: f64,
    /// Amplitude of the steering sine (rad).
    #[serde(default)]
    pub steer_amplitude: f64,
    /// Sine frequency at the segment's start (Hz).
    #[serde(default)]
    pub steer_hz: f64,
    /// Sine frequency at its end (Hz); default `steer_hz`.
    #[serde(default)]
    pub steer_hz_end: Option<f64>,
    #[serde(default)]
    pub role: Role,
}

/// The `[excitation]` table of a profile.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Programme {
    /// Proportional gain of the speed hold (duty per m/s).
    #[serde(default = "default_speed_gain")]
    pub speed_gain: f64,
    #[serde(default)]
    pub segment: Vec<Segment>,
}

fn default_speed_gain() -> f64 {
    0.5
}

impl Programme {
    /// Total duration (s).
    pub fn duration_s(&self) -> f64 {
        self.segment.iter().map(|s| s.duration_s).sum()
    }

    /// The segment playing at time `t` of the experiment, and the time into it.
    pub fn at(&self, t: f64) -> Option<(usize, f64)> {
        let mut start = 0.0;
        for (i, s) in self.segment.iter().enumerate() {
            if t < start + s.duration_s - 1e-9 {
                return Some((i, (t - start).max(0.0)));
            }
            start += s.duration_s;
        }
        None
    }

    /// Checks every segment; the error names the segment (`None`: the table itself), the
    /// field and why.
    pub fn validate(&self) -> Result<(), (Option<usize>, &'static str, String)> {
        let fail = |i: usize, f: &'static str, m: String| Err((Some(i), f, m));
        if !(self.speed_gain.is_finite() && self.speed_gain >= 0.0) {
            return Err((
                None,
                "speed_gain",
                format!("must be finite and >= 0 (got {})", self.speed_gain),
            ));
        }
        if self.segment.is_empty() {
            return Err((None, "segment", "the programme has no [[excitation.segment]]".into()));
        }
        for (i, s) in self.segment.iter().enumerate() {
            let ok = |c: char| c.is_ascii_alphanumeric() || matches!(c, '-' | '_' | '.');
            if s.name.is_empty() || !s.name.chars().all(ok) {
                let msg = format!(
                    "{:?}: use letters, digits, `-`, `_` and `.` (it becomes a CSV field)",
                    s.name
                );
                return fail(i, "name", msg);
            }
            if self.segment[..i].iter().any(|o| o.name == s.name) {
                return fail(i, "name", format!("`{}` is used by an earlier segment", s.name));
            }
            if !(s.duration_s.is_finite() && s.duration_s > 0.0) {
                return fail(
                    i,
                    "duration_s",
                    format!("must be a finite number of seconds > 0 (got {})", s.duration_s),
                );
            }
            match (s.duty, s.speed) {
                (Some(_), Some(_)) | (None, None) => {
                    return fail(
                        i,
                        "duty",
                        "give exactly one of `duty` (constant) and `speed` (hold)".into(),
                    )
                }
                (Some(d), None) if !(0.0..=1.0).contains(&d) => {
                    return fail(
                        i,
                        "duty",
                        format!("must be in [0, 1] (got {d}); the plant has no brake or reverse"),
                    )
                }
                (None, Some(v)) if !(v.is_finite() && v > 0.0 && v <= 5.0) => {
                    return fail(i, "speed", format!("must be in (0, 5] m/s (got {v})"))
                }
                _ => {}
            }
            let steer = s.steer_offset.abs() + s.steer_amplitude;
            if !(s.steer_amplitude >= 0.0 && steer.is_finite() && steer <= MAX_STEER_RAD) {
                return fail(i, "steer_amplitude", format!(
                    "|steer_offset| + steer_amplitude must be in [0, {MAX_STEER_RAD:.4}] rad (got {steer})"
                ));
            }
            let hz = [("steer_hz", Some(s.steer_hz)), ("steer_hz_end", s.steer_hz_end)];
            for (f, hz) in hz {
                if let Some(hz) = hz.filter(|hz| !(hz.is_finite() && (0.0..=20.0).contains(hz))) {
                    return fail(i, f, format!("must be in [0, 20] Hz (got {hz})"));
                }
            }
        }
        Ok(())
    }
}

/// The driver that plays a programme: a controller like the others, one input per tick.
pub struct Excitation {
    programme: Programme,
    pursuit: PurePursuit,
}

impl Excitation {
    pub fn new(programme: Programme, vehicle: VehicleParams, track: Arc<Track>) -> Self {
        let pursuit = PurePursuit::new(PurePursuitTuning::default(), vehicle, track);
        Self { programme, pursuit }
    }

    pub fn programme(&self) -> &Programme {
        &self.programme
    }

    /// The input at experiment time `t` with measured state `x`.
    pub fn step(&mut self, t: f64, x: &State) -> Input {
        let follow = self.pursuit.step(x)[1];
        let Some((i, tau)) = self.programme.at(t) else { return [0.0, follow] };
        let s = &self.programme.segment[i];
        let d = match (s.duty, s.speed) {
            (Some(d), _) => d,
            (None, Some(v)) => {
                let ff = self.pursuit.steady_duty(v);
                (ff + self.programme.speed_gain * (v - x[VX])).clamp(0.0, 1.0)
            }
            (None, None) => 0.0,
        };
        let base = match s.steer {
            SteerBase::Follow => follow,
            SteerBase::Straight => 0.0,
        };
        let f1 = s.steer_hz_end.unwrap_or(s.steer_hz);
        let phase = s.steer_hz * tau + (f1 - s.steer_hz) * tau * tau / (2.0 * s.duration_s);
        let delta = base + s.steer_offset + s.steer_amplitude * (TAU * phase).sin();
        [d, delta.clamp(-MAX_STEER_RAD, MAX_STEER_RAD)]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn seg(name: &str, duration_s: f64) -> Segment {
        Segment {
            name: name.into(),
            duration_s,
            duty: Some(0.3),
            speed: None,
            steer: SteerBase::Follow,
            steer_offset: 0.0,
            steer_amplitude: 0.0,
            steer_hz: 0.0,
            steer_hz_end: None,
            role: Role::Fit,
        }
    }

    #[test]
    fn segments_play_in_order() {
        let p = Programme { speed_gain: 0.5, segment: vec![seg("a", 2.0), seg("b", 3.0)] };
        assert_eq!(p.duration_s(), 5.0);
        assert_eq!(p.at(0.0), Some((0, 0.0)));
        assert_eq!(p.at(2.5).map(|(i, _)| i), Some(1));
        assert!((p.at(2.5).unwrap().1 - 0.5).abs() < 1e-12);
        assert_eq!(p.at(5.0), None);
    }

    #[test]
    fn steering_is_base_plus_step_plus_chirp() {
        let pad = include_str!("../../tracks/sysid-pad.csv");
        let track =
            Arc::new(Track::from_csv_str("sysid-pad", pad, Track::DEFAULT_SPACING).expect("pad"));
        let mut s = seg("sine", 4.0);
        (s.steer, s.steer_offset, s.steer_amplitude, s.steer_hz) =
            (SteerBase::Straight, 0.05, 0.2, 1.0);
        let mut e = Excitation::new(
            Programme { speed_gain: 0.5, segment: vec![s] },
            VehicleParams::default(),
            track,
        );
        let x = [10.0, 0.0, 0.0, 2.0, 0.0, 0.0];
        let u = e.step(0.25, &x);
        assert_eq!(u[0], 0.3);
        assert!((u[1] - 0.25).abs() < 1e-12, "{u:?}");
        // After the programme: coast, following the line.
        assert_eq!(e.step(4.5, &x)[0], 0.0);
    }

    #[test]
    fn validation_names_segment_and_field() {
        let mut p = Programme { speed_gain: 0.5, segment: vec![seg("a,b", 2.0)] };
        assert_eq!(p.validate().map_err(|(i, f, _)| (i, f)).unwrap_err(), (Some(0), "name"));
        p.segment = vec![seg("a", 2.0), seg("a", 1.0)];
        let field = |p: &Programme| p.validate().map_err(|(i, f, _)| (i, f)).unwrap_err();
        assert_eq!(field(&p), (Some(1), "name"));
        p.segment[1].name = "b".into();
        p.segment[1].speed = Some(2.0);
        assert_eq!(field(&p), (Some(1), "duty"));
        p.segment[1].duty = None;
        p.segment[1].steer_amplitude = 0.6;
        assert_eq!(field(&p), (Some(1), "steer_amplitude"));
        p.segment[1].steer_amplitude = 0.2;
        p.segment[0].duration_s = 0.0;
        assert_eq!(field(&p), (Some(0), "duration_s"));
        p.segment[0].duration_s = 1.0;
        assert!(p.validate().is_ok());
    }
}
