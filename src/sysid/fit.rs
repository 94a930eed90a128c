//! The bounded least squares of eq. (5): ζ that minimises the one-step prediction errors of
//! `vx`, `vy`, `ω` over the pairs of the fit segments, within the box of [`Bounds`].
//!
//! Decisions, in the order the fit takes them:
//! - Pairs: [`Dataset::pairs`] of [`Role::Fit`] segments whose measured `vx` at `k` is at least
//!   [`FitOptions::min_speed`], by default the plant's 0.8 m/s (below it the plant's
//!   low-speed treatment blends eq. (4) into the kinematic bicycle: an artefact of the
//!   simulator that a real car's data would not share). At least [`MIN_PAIRS_PER_PARAMETER`] × 10 are required.
//! - Weights: eq. (5) sums the three channels unweighted, which lets the channel with the
//!   largest numbers dominate. Each channel is divided by its noise `σ_c` instead, estimated
//!   from the data: first the residual RMS at the first start; after the starts, the residual
//!   RMS at the best, floored at [`FitOptions::resolution`], and the best is refitted from
//!   where it ended, until `σ` moves by less than 10 % (at most [`MAX_REWEIGHTS`] times). The
//!   cost is then a χ², and `σ` the noise model the standard errors and the identifiability
//!   report rest on. With noise-free data the floor stands in for the sensor resolution.
//! - Solver: projected Levenberg–Marquardt in normalised coordinates (`fit_lm.rs`), the
//!   Jacobian by forward differences, in parallel over the pairs. It stops when a step gains
//!   less than [`CHI2_TOL`]: along the weak directions the cost is so flat that LM would
//!   otherwise crawl for hundreds of iterations through what the data cannot see.
//! - Starts: start 0 is [`FitOptions::base`]'s ζ clamped into the box; the others are seeded
//!   points spread over it (log-uniformly for a parameter whose bounds span more than a
//!   factor of 10, a zero lower bound read as `hi / 1000`). Every start runs on a thinned
//!   problem (every n-th pair, about [`COARSE_PAIRS`]), which is enough to find a basin at a
//!   fifth of the cost; the start with the lowest cost on all pairs is polished on all pairs.
//! - Prior: along a weak direction (the C–D split of a tyre) the cost is flat to within the
//!   noise over a range of C from 0.1 to 0.8, and B trades with C there: where a plain fit of
//!   eq. (5) ends depends on the start (measured: from a start 25 % off the paper's values the
//!   rear tyre went to Cr 0.76, Dr 33, Br 15.3, χ² 5 lower than near the truth, and its
//!   linearised "determined" combination was 6.5 % off the truth's). A weak prior fixes the
//!   split: one residual `(ln ζ_j − ln ζ_base_j) / σ_p` per parameter with `ζ_base_j > 0`,
//!   `σ_p` = [`DEFAULT_PRIOR_SIGMA_LOG`]. Its information, `1 / σ_p² ≈ 11`, is nothing next to
//!   what the data give a determined parameter (≥ 400 at the 5 % threshold; ~4000 for Br) and
//!   everything along a weak direction (~0.01), so the fit keeps the base's split there and the
//!   data's answer everywhere else. The standard errors and the identifiability report are the
//!   data's alone (the prior's rows left out), so they still say what the data cannot see.
//! - Standard errors: the covariance of `z` is `(JᵀJ)⁻¹` of the weighted residuals, through
//!   the SVD with singular values floored at `1e-10` of the largest: a parameter the data do
//!   not see gets a huge standard error instead of a NaN. They are linearised: along a weak
//!   direction they say "undetermined", not how far the parameter could really go.
//!
//! Cost: about 0.8 s (noisy) to 2 s (noise-free, where far starts take longer) for 2000 pairs
//! and 4 starts on 2 cores, release build.
//!
//! Caveat (errors in variables): each pair starts from the *measured* state, so sensor noise
//! on `vy` and `ω` enters the regressor as well as the target and biases the tyre stiffness
//! upwards when the lateral excitation is small compared with that noise (measured: +4.5 % on
//! Bf·Cf·Df with 0.02 rad steering and the default noise, 3.6 standard errors).

use nalgebra::DMatrix;
use serde::Serialize;

use super::identify::{analyse, Identifiability};
use super::{with_zeta, Dataset, Role, NZ};
use crate::model::{VehicleParams, OMEGA, VX, VY};
use crate::stats::hash_uniform;
use lm::{minimise, Outcome, Pair, Problem};

mod bounds;
mod lm;
pub use bounds::{BoundsError, BoundsProblem};

/// Pairs needed per identified parameter.
pub const MIN_PAIRS_PER_PARAMETER: usize = 5;
/// Times the noise weights are re-estimated after the starts, at most.
pub const MAX_REWEIGHTS: usize = 3;
/// Convergence tolerance on the weighted cost (a χ²) of the fit on all pairs: a step that
/// gains less ends the minimisation, about a tenth of a standard error from the optimum along
/// the well-determined directions.
pub const CHI2_TOL: f64 = 1e-2;
/// The prior's default width: a factor of about 1.35 either way of the base.
pub const DEFAULT_PRIOR_SIGMA_LOG: f64 = 0.3;
/// The starts run on about this many pairs (every n-th), the best is then polished on all.
pub const COARSE_PAIRS: usize = 400;
const COARSE_CHI2_TOL: f64 = 1e-1;

/// Box bounds on ζ, in [`super::ZETA_NAMES`] order.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Bounds {
    pub lo: [f64; NZ],
    pub hi: [f64; NZ],
}

/// How to fit.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct FitOptions {
    /// Mass, geometry and inertia (kept), and the first start's ζ.
    pub base: VehicleParams,
    /// Number of starts: the base's ζ, then seeded points spread over the box.
    pub starts: usize,
    pub seed: u64,
    /// RK4 substep of the one-step model (s).
    pub substep_s: f64,
    /// Pairs whose measured `vx` at `k` is below this (m/s) are left out.
    pub min_speed: f64,
    /// Floor on each channel's noise estimate (`vx` m/s, `vy` m/s, `ω` rad/s).
    pub resolution: [f64; 3],
    /// Levenberg–Marquardt iterations per start, at most.
    pub max_iterations: usize,
    /// Standard deviation (in `ln ζ`, ~relative) of a weak prior toward the base's ζ; `None`
    /// fits eq. (5) alone. See the module notes.
    pub prior_sigma_log: Option<f64>,
}

impl Default for FitOptions {
    fn default() -> Self {
        Self {
            base: VehicleParams::default(),
            starts: 4,
            seed: 1,
            substep_s: 0.005,
            min_speed: 0.8,
            resolution: [1e-3; 3],
            max_iterations: 100,
            prior_sigma_log: Some(DEFAULT_PRIOR_SIGMA_LOG),
        }
    }
}

/// One start of the fit and where it ended: for the winner (listed first), the polished
/// optimum; for the others, where their run on the thinned problem ended.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Start {
    pub from: [f64; NZ],
    pub zeta: [f64; NZ],
    /// Sum of squared weighted residuals on all pairs (with the final `σ`) where it ended;
    /// infinite when the predictions at `from` were not finite.
    pub cost: f64,
    /// Levenberg–Marquardt iterations (thinned and full problem).
    pub iterations: usize,
    pub converged: bool,
}

/// The fitted ζ and what the data say about it.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Fit {
    pub zeta: [f64; NZ],
    /// `base` with the fitted ζ.
    pub params: VehicleParams,
    /// One standard deviation of each parameter, from the Jacobian at the optimum.
    pub std_err: [f64; NZ],
    /// Whether the parameter ended on its bound.
    pub at_bound: [bool; NZ],
    /// One-step residual RMS per channel (`vx`, `vy`, `ω`) at the optimum.
    pub rms: [f64; 3],
    /// Noise per channel used as the residual weights (the RMS, floored at the resolution).
    pub sigma: [f64; 3],
    /// One-step pairs fitted on.
    pub pairs: usize,
    /// Every start: the winner first, then the others by cost.
    pub starts: Vec<Start>,
    pub identifiability: Identifiability,
    /// The width of the prior toward the base the fit used, if any.
    pub prior_sigma_log: Option<f64>,
}

/// Why a fit could not be made.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum FitError {
    #[error(
        "too few one-step pairs to fit 10 parameters: {usable} usable, at least {needed} needed \
         ({fit_pairs} pairs in {fit_segments} segment(s) with role fit, {slow} of them below \
         min_speed = {min_speed} m/s)"
    )]
    TooFewPairs {
        usable: usize,
        needed: usize,
        fit_pairs: usize,
        fit_segments: usize,
        slow: usize,
        min_speed: f64,
    },
    #[error("sample {index} (t = {t} s) has a non-finite measured state or input")]
    NonFiniteData { index: usize, t: f64 },
    #[error("the one-step predictions at the first start (ζ = {zeta:?}) are not finite")]
    NonFiniteStart { zeta: [f64; NZ] },
    #[error("bounds of `{name}`: {problem}")]
    Bounds { name: &'static str, problem: BoundsProblem },
    #[error("invalid fit options: {0}")]
    Options(String),
}

/// Fits ζ to the one-step pairs of `data`'s fit segments within `bounds`.
pub fn fit(data: &Dataset, bounds: &Bounds, opts: &FitOptions) -> Result<Fit, FitError> {
    check_inputs(data, bounds, opts)?;
    let threads = std::thread::available_parallelism().map_or(1, |n| n.get());
    let pairs = usable_pairs(data, opts)?;
    let prior = opts
        .prior_sigma_log
        .map(|sigma| lm::Prior { centre: opts.base.zeta().map(f64::ln), sigma });
    let mut problem = Problem {
        base: opts.base,
        bounds,
        ts: data.ts,
        substep: opts.substep_s,
        pairs,
        sigma: [1.0; 3],
        threads,
        prior,
    };
    let first = bounds.clamp(&opts.base.zeta());
    let e0 = problem.errors(&first);
    if e0.iter().flatten().any(|v| !v.is_finite()) {
        return Err(FitError::NonFiniteStart { zeta: first });
    }
    problem.sigma = floored(rms(&e0), &opts.resolution);

    let froms = start_points(bounds, opts);
    let mut ends = coarse_starts(&problem, &froms, opts.max_iterations);
    let best = best_start(&problem, &ends).ok_or(FitError::NonFiniteStart { zeta: first })?;
    let winner = ends[best].take().ok_or(FitError::NonFiniteStart { zeta: first })?;
    let polished = reweighted(&mut problem, winner, opts)?;
    let mut starts = restarts(&problem, &froms, &ends, best);
    starts.sort_by(|a, b| a.cost.total_cmp(&b.cost));
    starts.insert(0, start_of(&problem, froms[best], &polished));
    Ok(assemble(&problem, data, polished, starts))
}

/// Every start minimised on a thinned problem (about [`COARSE_PAIRS`] pairs): the starts
/// only have to find the basin, the full problem is solved once, from the best of them.
fn coarse_starts(
    p: &Problem<'_>,
    froms: &[[f64; NZ]],
    max_iterations: usize,
) -> Vec<Option<Outcome>> {
    let coarse = p.thinned(p.pairs.len().div_ceil(COARSE_PAIRS));
    froms
        .iter()
        .map(|from| minimise(&coarse, coarse.z_of(from), max_iterations, COARSE_CHI2_TOL))
        .collect()
}

/// The start whose end has the lowest cost on all pairs.
fn best_start(p: &Problem<'_>, ends: &[Option<Outcome>]) -> Option<usize> {
    let cost: Vec<f64> = ends
        .iter()
        .map(|o| o.as_ref().map_or(f64::INFINITY, |o| p.residuals(&o.z).norm_squared()))
        .collect();
    (0..ends.len()).filter(|&i| cost[i].is_finite()).min_by(|&a, &b| cost[a].total_cmp(&cost[b]))
}

/// `from` polished on all pairs, then re-weighted with the residual RMS (floored) and
/// polished again until the weights settle.
fn reweighted(p: &mut Problem<'_>, from: Outcome, opts: &FitOptions) -> Result<Outcome, FitError> {
    let mut at = polish(p, from, opts.max_iterations)?;
    for _ in 0..MAX_REWEIGHTS {
        let sigma = floored(rms(&p.errors(&p.zeta(&at.z))), &opts.resolution);
        if (0..3).all(|c| (sigma[c] / p.sigma[c] - 1.0).abs() < 0.1) {
            break;
        }
        p.sigma = sigma;
        at = polish(p, at, opts.max_iterations)?;
    }
    Ok(at)
}

fn check_inputs(data: &Dataset, bounds: &Bounds, opts: &FitOptions) -> Result<(), FitError> {
    bounds.check().map_err(|(name, problem)| FitError::Bounds { name, problem })?;
    let positive = |v: f64| v.is_finite() && v > 0.0;
    if !positive(data.ts)
        || !positive(opts.substep_s)
        || opts.starts == 0
        || opts.max_iterations == 0
    {
        return Err(FitError::Options(format!(
            "need ts > 0 (got {}), substep_s > 0 (got {}), starts >= 1 (got {}), max_iterations >= 1 (got {})",
            data.ts, opts.substep_s, opts.starts, opts.max_iterations
        )));
    }
    if let Some(s) = opts.prior_sigma_log.filter(|&s| !positive(s)) {
        return Err(FitError::Options(format!("the prior's sigma must be > 0 (got {s})")));
    }
    if !opts.resolution.iter().all(|&r| positive(r)) {
        return Err(FitError::Options(format!(
            "resolution must be > 0 (got {:?})",
            opts.resolution
        )));
    }
    Ok(())
}

/// The fit pairs fast enough for eq. (4), with a clear error when too few remain.
fn usable_pairs(data: &Dataset, opts: &FitOptions) -> Result<Vec<Pair>, FitError> {
    let all: Vec<usize> = data.pairs(Role::Fit).collect();
    let mut pairs = Vec::with_capacity(all.len());
    for &k in &all {
        let (a, b) = (&data.samples[k], &data.samples[k + 1]);
        for (index, s) in [(k, a), (k + 1, b)] {
            if !s.x.iter().chain(&s.u).all(|v| v.is_finite()) {
                return Err(FitError::NonFiniteData { index, t: s.t });
            }
        }
        if a.x[VX] >= opts.min_speed {
            let x = [0.0, 0.0, 0.0, a.x[VX], a.x[VY], a.x[OMEGA]];
            pairs.push(Pair {
                x,
                u: a.u,
                next: [b.x[VX], b.x[VY], b.x[OMEGA]],
                segment: a.segment,
            });
        }
    }
    let needed = MIN_PAIRS_PER_PARAMETER * NZ;
    if pairs.len() < needed {
        let fit_segments = data.segments.iter().filter(|s| s.role == Role::Fit).count();
        let (usable, slow) = (pairs.len(), all.len() - pairs.len());
        let min_speed = opts.min_speed;
        return Err(FitError::TooFewPairs {
            usable,
            needed,
            fit_pairs: all.len(),
            fit_segments,
            slow,
            min_speed,
        });
    }
    Ok(pairs)
}

/// Start 0 is the base clamped into the box; start `s > 0` draws each parameter from
/// `hash_uniform(seed, s, i)`, log-uniformly when its bounds span more than a factor of 10.
pub fn start_points(bounds: &Bounds, opts: &FitOptions) -> Vec<[f64; NZ]> {
    let first = bounds.clamp(&opts.base.zeta());
    let spread = |s: usize| -> [f64; NZ] {
        std::array::from_fn(|i| {
            let (lo, hi) = (bounds.lo[i], bounds.hi[i]);
            let u = hash_uniform(opts.seed, s as u64, i as u64);
            let lo_log = lo.max(hi * 1e-3);
            if hi / lo_log > 10.0 {
                (lo_log * (hi / lo_log).powf(u)).clamp(lo, hi)
            } else {
                lo + u * (hi - lo)
            }
        })
    };
    std::iter::once(first).chain((1..opts.starts).map(spread)).collect()
}

/// `from` minimised on the full problem, its iterations added to those that led to it.
fn polish(p: &Problem<'_>, from: Outcome, max_iterations: usize) -> Result<Outcome, FitError> {
    let done = from.iterations;
    let mut o = minimise(p, from.z, max_iterations, CHI2_TOL)
        .ok_or(FitError::NonFiniteStart { zeta: p.zeta(&from.z) })?;
    o.iterations += done;
    Ok(o)
}

/// The record of every start but the winner, its cost re-evaluated on all pairs with the
/// final weights.
fn restarts(
    p: &Problem<'_>,
    froms: &[[f64; NZ]],
    ends: &[Option<Outcome>],
    winner: usize,
) -> Vec<Start> {
    froms
        .iter()
        .zip(ends)
        .enumerate()
        .filter(|(i, _)| *i != winner)
        .map(|(_, (from, end))| match end {
            Some(o) => Start {
                from: *from,
                zeta: p.zeta(&o.z),
                cost: p.residuals(&o.z).norm_squared(),
                iterations: o.iterations,
                converged: o.converged,
            },
            None => Start {
                from: *from,
                zeta: *from,
                cost: f64::INFINITY,
                iterations: 0,
                converged: false,
            },
        })
        .collect()
}

fn start_of(p: &Problem<'_>, from: [f64; NZ], o: &Outcome) -> Start {
    Start {
        from,
        zeta: p.zeta(&o.z),
        cost: o.cost,
        iterations: o.iterations,
        converged: o.converged,
    }
}

fn assemble(p: &Problem<'_>, data: &Dataset, best: Outcome, starts: Vec<Start>) -> Fit {
    let zeta = p.zeta(&best.z);
    let span: [f64; NZ] = std::array::from_fn(|i| p.bounds.hi[i] - p.bounds.lo[i]);
    // The data's rows only: what the data say, without the prior.
    let j_data = best.j.rows(0, 3 * p.pairs.len()).into_owned();
    let std_z = std_errors(&j_data);
    let rows: Vec<usize> = p.pairs.iter().flat_map(|q| [q.segment; 3]).collect();
    // Sensitivity to a relative change: d r / d ln ζ_j = d r / d z_j · ζ_j / (hi_j − lo_j).
    let j_log = DMatrix::from_fn(j_data.nrows(), NZ, |r, i| j_data[(r, i)] * zeta[i] / span[i]);
    let names: Vec<String> = data.segments.iter().map(|s| s.name.clone()).collect();
    Fit {
        zeta,
        params: with_zeta(&p.base, &zeta),
        std_err: std::array::from_fn(|i| std_z[i] * span[i]),
        at_bound: std::array::from_fn(|i| best.z[i] <= 0.0 || best.z[i] >= 1.0),
        rms: rms(&p.errors(&zeta)),
        sigma: p.sigma,
        pairs: p.pairs.len(),
        starts,
        identifiability: analyse(&j_log, &rows, &names, &zeta),
        prior_sigma_log: p.prior.map(|p| p.sigma),
    }
}

/// Standard deviations from `(JᵀJ)⁻¹` through the SVD of `J`, singular values floored.
fn std_errors(j: &DMatrix<f64>) -> [f64; NZ] {
    let svd = j.clone().svd(false, true);
    let Some(v_t) = svd.v_t else { return [f64::INFINITY; NZ] };
    let floor = 1e-10 * svd.singular_values.max().max(f64::MIN_POSITIVE);
    std::array::from_fn(|i| {
        let var: f64 = (0..svd.singular_values.len())
            .map(|k| (v_t[(k, i)] / svd.singular_values[k].max(floor)).powi(2))
            .sum();
        var.sqrt()
    })
}

/// Per-channel RMS of errors.
fn rms(e: &[[f64; 3]]) -> [f64; 3] {
    let n = e.len().max(1) as f64;
    std::array::from_fn(|c| (e.iter().map(|v| v[c] * v[c]).sum::<f64>() / n).sqrt())
}

fn floored(sigma: [f64; 3], floor: &[f64; 3]) -> [f64; 3] {
    std::array::from_fn(|c| sigma[c].max(floor[c]))
}

#[cfg(test)]
mod tests;
