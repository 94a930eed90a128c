//! How the world keeps its incidents while the race runs: by car index, without a string,
//! so that a long race's record costs a fixed ~100 bytes per incident and no allocation (a
//! 16-car soak of 20 minutes opens thousands). [`Incident`], with car ids, is built from it
//! for the results, by the world's `id` of a car index.

use super::fault::{Fault, FaultKind};
use super::results::{Incident, IncidentKind};

/// A car–car judgement by car index (see [`Fault`]).
#[derive(Debug, Clone, Copy)]
pub(super) struct Judgement {
    pub kind: FaultKind,
    pub behind: u32,
    pub at_fault: Option<u32>,
    pub penalty_s: f64,
}

/// One incident by car index (see [`Incident`] for the fields).
#[derive(Debug, Clone, Copy)]
pub(super) struct IncidentRecord {
    pub kind: IncidentKind,
    /// The cars involved: `cars[0]`, and `cars[1]` for a car–car contact.
    pub cars: [u32; 2],
    pub two_cars: bool,
    pub obstacle: Option<u32>,
    pub t_start_s: f64,
    pub t_end_s: Option<f64>,
    pub point: [f64; 2],
    pub s_m: f64,
    pub max_penetration_m: f64,
    pub relative_speed_mps: f64,
    pub judgement: Option<Judgement>,
    /// Under physical contact, once an impulse was applied: their sum and the largest
    /// normal closing speed (see [`Incident`]).
    pub impulse_ns: Option<f64>,
    pub closing_speed_mps: Option<f64>,
    /// When the first impulse was applied (s), and the cars' largest |yaw rate| since, up to
    /// [`super::results::SPIN_WINDOW_S`] after it.
    pub pushed_at_s: Option<f64>,
    pub peak_yaw_rate_radps: Option<f64>,
}

impl IncidentRecord {
    /// The indices of the cars involved.
    pub fn car_indices(&self) -> &[u32] {
        &self.cars[..if self.two_cars { 2 } else { 1 }]
    }

    /// The ids of the cars involved.
    pub fn car_ids(&self, id: &dyn Fn(u32) -> String) -> Vec<String> {
        self.car_indices().iter().map(|&i| id(i)).collect()
    }

    /// The incident with car ids.
    pub fn to_incident(self, id: &dyn Fn(u32) -> String) -> Incident {
        Incident {
            kind: self.kind,
            cars: self.car_ids(id),
            obstacle: self.obstacle.map(|o| o as usize),
            t_start_s: self.t_start_s,
            t_end_s: self.t_end_s,
            x: self.point[0],
            y: self.point[1],
            s_m: self.s_m,
            max_penetration_m: self.max_penetration_m,
            relative_speed_mps: self.relative_speed_mps,
            fault: self.judgement.map(|j| j.to_fault(id)),
            impulse_ns: self.impulse_ns,
            closing_speed_mps: self.closing_speed_mps,
            peak_yaw_rate_radps: self.peak_yaw_rate_radps,
        }
    }
}

impl Judgement {
    pub fn to_fault(self, id: &dyn Fn(u32) -> String) -> Fault {
        Fault {
            kind: self.kind,
            behind: id(self.behind),
            at_fault: self.at_fault.map(id),
            penalty_s: self.penalty_s,
        }
    }
}
