//! Multi-step prediction errors on held-out segments: how far the identified model drifts
//! when it predicts open loop, which the one-step fit of eq. (5) does not show (the NMPC
//! predicts over a horizon, not one step).
//!
//! A window starts at every sample of a [`Role::Validate`] segment whose next `n = round(h /
//! ts)` samples are all one-step pairs (same segment, one sample time apart). From the
//! measured state at the start, [`one_step`] is chained with the measured inputs, and the
//! predicted state at the end of the horizon is compared with the measured one. Windows
//! overlap, so they are not independent; the RMS is a summary, not a noise estimate.

use serde::Serialize;

use super::{one_step, Dataset, Role};
use crate::model::{VehicleParams, OMEGA, PX, PY, VX, VY};

/// Open-loop prediction error over one horizon, over every window of held-out data.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct HorizonError {
    pub horizon_s: f64,
    pub windows: usize,
    /// RMS error at the end of the horizon, per channel (`vx`, `vy`, `ω`); NaN without windows.
    pub rms: [f64; 3],
    /// RMS position error at the end of the horizon (m); NaN without windows.
    pub position_rms_m: f64,
}

/// The prediction error of `params` at the end of each horizon in `horizons_s`, over the
/// validation segments of `data`, integrating with RK4 substeps of `substep_s`.
pub fn multi_step(
    data: &Dataset,
    params: &VehicleParams,
    horizons_s: &[f64],
    substep_s: f64,
) -> Vec<HorizonError> {
    let run = pair_runs(data);
    horizons_s.iter().map(|&h| horizon(data, params, &run, h, substep_s)).collect()
}

/// `run[k]`: how many consecutive validation pairs start at sample `k`.
fn pair_runs(data: &Dataset) -> Vec<usize> {
    let mut is_pair = vec![false; data.samples.len()];
    for k in data.pairs(Role::Validate) {
        is_pair[k] = true;
    }
    let mut run = vec![0; data.samples.len() + 1];
    for k in (0..data.samples.len()).rev() {
        run[k] = if is_pair[k] { run[k + 1] + 1 } else { 0 };
    }
    run
}

fn horizon(
    data: &Dataset,
    params: &VehicleParams,
    run: &[usize],
    horizon_s: f64,
    substep_s: f64,
) -> HorizonError {
    // A horizon or sample time that is not a positive number has no window.
    let steps = horizon_s / data.ts;
    let n =
        if steps.is_finite() && steps > 0.0 { steps.round().max(1.0) as usize } else { usize::MAX };
    let mut sum = [0.0; 4];
    let mut windows = 0;
    for k in (0..data.samples.len()).filter(|&k| run[k] >= n) {
        let mut x = data.samples[k].x;
        for s in &data.samples[k..k + n] {
            x = one_step(params, &x, &s.u, data.ts, substep_s);
        }
        let m = &data.samples[k + n].x;
        let e = [
            m[VX] - x[VX],
            m[VY] - x[VY],
            m[OMEGA] - x[OMEGA],
            (m[PX] - x[PX]).hypot(m[PY] - x[PY]),
        ];
        sum.iter_mut().zip(e).for_each(|(s, e)| *s += e * e);
        windows += 1;
    }
    let rms = sum.map(|s| if windows > 0 { (s / windows as f64).sqrt() } else { f64::NAN });
    HorizonError { horizon_s, windows, rms: [rms[0], rms[1], rms[2]], position_rms_m: rms[3] }
}
