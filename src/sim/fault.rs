//! Who was at fault in a car–car contact: judged once, when the contact begins, from the two
//! cars' states at the start of that tick and the first contact point.
//!
//! - The car **behind** is the one further back along the track where they touch (the arc
//!   lengths of their projections, wrap-aware: a leader lapping a backmarker is behind it
//!   when it runs into it, whatever the race order).
//! - **Rear end**: the contact point is in the front quarter of the car behind and the rear
//!   quarter of the car ahead (body frame, along the car's axis): the car behind drove into
//!   the other; at fault, the car behind.
//! - **Blocking**: otherwise (the cars side by side, or overlapping in length), when the car
//!   ahead was moving sideways (across the track, at the track's heading) towards the car
//!   behind at more than [`BLOCK_LATERAL_MPS`], and faster than that car was moving towards it:
//!   the car ahead closed the door; at fault, the car ahead.
//! - Anything else is a **racing incident**: side by side, both or neither moving in; no fault.
//!
//! A penalty (`[rules] rear_end_penalty_s`, `blocking_penalty_s`; 0, the default, is none)
//! adds seconds to the at-fault car's race time in the ranking.

use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

use crate::model::{State, PHI, PX, PY, VX, VY};

/// Sideways speed (m/s, across the track) above which the car ahead moving towards the car
/// behind counts as blocking: well above the drift of a car holding its line in a bend.
pub const BLOCK_LATERAL_MPS: f64 = 0.3;

/// The kind of a car–car contact, as judged.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum FaultKind {
    RearEnd,
    Blocking,
    RacingIncident,
}

impl FaultKind {
    pub fn name(&self) -> &'static str {
        match self {
            Self::RearEnd => "rear_end",
            Self::Blocking => "blocking",
            Self::RacingIncident => "racing_incident",
        }
    }
}

/// The judgement of a car–car incident.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct Fault {
    pub kind: FaultKind,
    /// The car behind in race order when the contact began.
    pub behind: String,
    /// The car at fault, if any.
    pub at_fault: Option<String>,
    /// The time penalty given to it (s; 0 when penalties are off or there is no fault).
    pub penalty_s: f64,
}

impl Fault {
    /// For tables: `rear end, b behind, at fault b (+5 s)`.
    pub fn describe(&self) -> String {
        let mut out = format!("{}, {} behind", self.kind.name().replace('_', " "), self.behind);
        if let Some(c) = &self.at_fault {
            out += &format!(", at fault {c}");
        }
        if self.penalty_s > 0.0 {
            out += &format!(" (+{} s)", self.penalty_s);
        }
        out
    }
}

/// One car of the pair as the judge sees it.
#[derive(Debug, Clone, Copy)]
pub struct Party {
    /// State at the start of the tick.
    pub x: State,
    /// Position along the track (m), relative to the other car of the pair.
    pub distance: f64,
    /// The centre line's heading at the car (rad).
    pub track_heading: f64,
}

/// The point in the body frame of a car at `x`: (along its axis, to its left).
fn body_frame(x: &State, p: [f64; 2]) -> [f64; 2] {
    let (s, c) = x[PHI].sin_cos();
    let (dx, dy) = (p[0] - x[PX], p[1] - x[PY]);
    [c * dx + s * dy, -s * dx + c * dy]
}

/// World-frame velocity of a state (the contacts' relative speeds use it too).
pub(super) fn velocity(x: &State) -> [f64; 2] {
    let (s, c) = x[PHI].sin_cos();
    [x[VX] * c - x[VY] * s, x[VX] * s + x[VY] * c]
}

/// Judges a contact between `a` and `b` that began at `point`; returns the kind and whether
/// `a` is the car behind. `half_length` is half the body's length (m).
pub fn judge(a: &Party, b: &Party, point: [f64; 2], half_length: f64) -> (FaultKind, bool) {
    let a_behind = a.distance <= b.distance;
    let (behind, ahead) = if a_behind { (a, b) } else { (b, a) };
    let quarter = 0.5 * half_length;
    let front_of_behind = body_frame(&behind.x, point)[0] > quarter;
    let rear_of_ahead = body_frame(&ahead.x, point)[0] < -quarter;
    if front_of_behind && rear_of_ahead {
        return (FaultKind::RearEnd, a_behind);
    }
    // Across the track at the car ahead, towards the car behind.
    let (s, c) = ahead.track_heading.sin_cos();
    let normal = [-s, c];
    let offset =
        (behind.x[PX] - ahead.x[PX]) * normal[0] + (behind.x[PY] - ahead.x[PY]) * normal[1];
    let towards = offset.signum();
    let lateral = |x: &State| {
        let v = velocity(x);
        v[0] * normal[0] + v[1] * normal[1]
    };
    let ahead_in = lateral(&ahead.x) * towards;
    let behind_in = -lateral(&behind.x) * towards;
    if ahead_in > BLOCK_LATERAL_MPS && ahead_in > behind_in {
        return (FaultKind::Blocking, a_behind);
    }
    (FaultKind::RacingIncident, a_behind)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A car at (x, y) heading along +x at `v` m/s with sideways speed `vy` (body frame).
    fn party(x: f64, y: f64, v: f64, vy: f64) -> Party {
        Party { x: [x, y, 0.0, v, vy, 0.0], distance: x, track_heading: 0.0 }
    }

    #[test]
    fn nose_into_tail_is_a_rear_end_of_the_car_behind() {
        let (behind, ahead) = (party(0.0, 0.0, 3.0, 0.0), party(0.4, 0.05, 2.0, 0.0));
        assert_eq!(judge(&behind, &ahead, [0.2, 0.02], 0.2), (FaultKind::RearEnd, true));
        assert_eq!(judge(&ahead, &behind, [0.2, 0.02], 0.2), (FaultKind::RearEnd, false));
    }

    #[test]
    fn the_car_ahead_moving_across_into_the_other_is_blocking() {
        // Side by side, the car ahead (by 0.1 m) left of the other and moving right at 0.5 m/s.
        let behind = party(0.0, 0.0, 3.0, 0.0);
        let ahead = party(0.1, 0.26, 3.0, -0.5);
        assert_eq!(judge(&behind, &ahead, [0.05, 0.13], 0.2), (FaultKind::Blocking, true));
        // The car behind moving in instead: nobody is blamed for blocking.
        let ahead_straight = party(0.1, 0.26, 3.0, 0.0);
        let behind_in = party(0.0, 0.0, 3.0, 0.5);
        assert_eq!(
            judge(&behind_in, &ahead_straight, [0.05, 0.13], 0.2),
            (FaultKind::RacingIncident, true)
        );
        // A slow drift is not blocking.
        let drifting = party(0.1, 0.26, 3.0, -0.1);
        assert_eq!(judge(&behind, &drifting, [0.05, 0.13], 0.2), (FaultKind::RacingIncident, true));
    }
}
