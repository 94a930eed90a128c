//! The numerical core of the fit: weighted one-step residuals of eq. (5), their
//! finite-difference Jacobian, and a projected Levenberg–Marquardt on the box.
//!
//! - Coordinates: the solver works in `z = (ζ − lo) / (hi − lo) ∈ [0, 1]^10`, so one finite
//!   difference step and one step tolerance suit parameters from Cm2 ≈ 1e-7 to Df ≈ 100.
//! - Residuals: for pair `k`, measured `(vx, vy, ω)` at `k + 1` minus [`one_step`] from the
//!   measured state at `k`, each channel divided by its noise `σ_c`. The velocity dynamics of
//!   eq. (4) do not depend on position or heading, so each pair starts at the origin heading
//!   along x (the heading's sine and cosine are then nearly free).
//! - Parallelism: the cost is the ~2000 pairs × (ts / substep) RK4 steps of one evaluation;
//!   the pairs are split into one contiguous chunk per thread (`std::thread::scope`), for the
//!   residuals and for the Jacobian alike (each thread computes the ten perturbed predictions
//!   of its pairs, which balances better than one column per thread on 2–8 cores).
//! - Jacobian: forward differences in `z` with step [`FD_STEP`], taken inwards at a bound.
//! - Step: `(JᵀJ + λ·diag(JᵀJ)) δ = −Jᵀr` on the free parameters, the diagonal floored so a
//!   column that vanishes (a parameter the data do not see) cannot make it singular. A
//!   parameter on its bound whose gradient pushes outward is frozen for the iteration; the
//!   trial point is projected onto the box and accepted only if it lowers the cost.

use std::ops::Range;

use nalgebra::{DMatrix, DVector};

use crate::model::{Input, State, VehicleParams, OMEGA, VX, VY};
use crate::sysid::fit::Bounds;
use crate::sysid::{one_step, with_zeta, NZ};

/// Forward-difference step in `z`.
const FD_STEP: f64 = 1e-7;
/// Stop when an accepted step lowers the cost by less than this fraction (the cost is also
/// compared with an absolute tolerance in χ² units, see [`minimise`]).
const FTOL: f64 = 1e-12;
/// Stop when the projected step moves no coordinate of `z` by more than this.
const XTOL: f64 = 1e-11;
/// Give up on descent when the damping exceeds this.
const LAMBDA_MAX: f64 = 1e12;
const LAMBDA_MIN: f64 = 1e-12;
/// Floor on the damping's diagonal, relative to its largest entry.
const DIAG_FLOOR: f64 = 1e-12;

/// One one-step pair of eq. (5): measured state and input at `k`, measured velocities at
/// `k + 1`, and the segment the pair lies in.
#[derive(Debug, Clone, Copy)]
pub(super) struct Pair {
    pub x: State,
    pub u: Input,
    pub next: [f64; 3],
    pub segment: usize,
}

/// The least-squares problem: what eq. (5) needs to evaluate residuals at any `z`.
pub(super) struct Problem<'a> {
    pub base: VehicleParams,
    pub bounds: &'a Bounds,
    pub ts: f64,
    pub substep: f64,
    pub pairs: Vec<Pair>,
    /// Residual weights: the noise of `vx`, `vy`, `ω`.
    pub sigma: [f64; 3],
    pub threads: usize,
    /// The weak prior toward the base (rows after the pairs' in residuals and Jacobian).
    pub prior: Option<Prior>,
}

/// A Gaussian prior on `ln ζ`: one residual `(ln ζ_j − centre_j) / sigma` per parameter
/// whose centre is finite (a base value of 0, Cm2's lower bound, has none).
#[derive(Debug, Clone, Copy)]
pub(super) struct Prior {
    pub centre: [f64; NZ],
    pub sigma: f64,
}

impl Prior {
    fn residuals(&self, zeta: &[f64; NZ]) -> [f64; NZ] {
        std::array::from_fn(|j| match self.centre[j].is_finite() && zeta[j] > 0.0 {
            true => (zeta[j].ln() - self.centre[j]) / self.sigma,
            false => 0.0,
        })
    }
}

/// Where one minimisation ended: the point, its weighted residuals and Jacobian.
pub(super) struct Outcome {
    pub z: [f64; NZ],
    pub r: DVector<f64>,
    pub j: DMatrix<f64>,
    pub cost: f64,
    pub iterations: usize,
    pub converged: bool,
}

impl<'a> Problem<'a> {
    /// The same problem on every `every`-th pair only.
    pub fn thinned(&self, every: usize) -> Problem<'a> {
        let pairs = self.pairs.iter().step_by(every.max(1)).copied().collect();
        Problem { pairs, ..*self }
    }

    pub fn zeta(&self, z: &[f64; NZ]) -> [f64; NZ] {
        let (lo, hi) = (&self.bounds.lo, &self.bounds.hi);
        std::array::from_fn(|i| lo[i] + z[i].clamp(0.0, 1.0) * (hi[i] - lo[i]))
    }

    pub fn z_of(&self, zeta: &[f64; NZ]) -> [f64; NZ] {
        let (lo, hi) = (&self.bounds.lo, &self.bounds.hi);
        std::array::from_fn(|i| ((zeta[i] - lo[i]) / (hi[i] - lo[i])).clamp(0.0, 1.0))
    }

    /// Measured minus predicted `(vx, vy, ω)` at `k + 1`, unweighted.
    fn error(&self, params: &VehicleParams, pair: &Pair) -> [f64; 3] {
        let x = one_step(params, &pair.x, &pair.u, self.ts, self.substep);
        [pair.next[0] - x[VX], pair.next[1] - x[VY], pair.next[2] - x[OMEGA]]
    }

    /// Unweighted errors of every pair at `zeta`.
    pub fn errors(&self, zeta: &[f64; NZ]) -> Vec<[f64; 3]> {
        let params = with_zeta(&self.base, zeta);
        parallel(self.pairs.len(), self.threads, |range| {
            self.pairs[range].iter().map(|p| self.error(&params, p)).collect()
        })
    }

    /// Weighted residuals at `z`, three per pair, then the prior's.
    pub fn residuals(&self, z: &[f64; NZ]) -> DVector<f64> {
        let zeta = self.zeta(z);
        let e = self.errors(&zeta);
        let prior = self.prior.map(|p| p.residuals(&zeta));
        let n = 3 * e.len() + prior.map_or(0, |_| NZ);
        DVector::from_iterator(
            n,
            e.iter().flat_map(|e| self.weigh(e)).chain(prior.into_iter().flatten()),
        )
    }

    fn weigh(&self, e: &[f64; 3]) -> [f64; 3] {
        std::array::from_fn(|c| e[c] / self.sigma[c])
    }

    /// Forward-difference Jacobian of the weighted residuals in `z`, given those at `z`.
    pub fn jacobian(&self, z: &[f64; NZ], r: &DVector<f64>) -> DMatrix<f64> {
        let steps: [f64; NZ] =
            std::array::from_fn(|i| if z[i] + FD_STEP > 1.0 { -FD_STEP } else { FD_STEP });
        let perturbed: Vec<VehicleParams> = (0..NZ)
            .map(|i| {
                let mut zi = *z;
                zi[i] += steps[i];
                with_zeta(&self.base, &self.zeta(&zi))
            })
            .collect();
        let rows = parallel(self.pairs.len(), self.threads, |range: Range<usize>| {
            range
                .map(|k| -> [[f64; 3]; NZ] {
                    std::array::from_fn(|i| {
                        let e = self.weigh(&self.error(&perturbed[i], &self.pairs[k]));
                        std::array::from_fn(|c| (e[c] - r[3 * k + c]) / steps[i])
                    })
                })
                .collect()
        });
        let data = 3 * rows.len();
        let mut j =
            DMatrix::from_fn(
                r.len(),
                NZ,
                |row, i| if row < data { rows[row / 3][i][row % 3] } else { 0.0 },
            );
        if let Some(prior) = &self.prior {
            // d/dz_i of (ln ζ_i − c_i)/σ = (hi_i − lo_i) / (ζ_i σ).
            let zeta = self.zeta(z);
            for i in (0..NZ).filter(|&i| prior.centre[i].is_finite() && zeta[i] > 0.0) {
                j[(data + i, i)] =
                    (self.bounds.hi[i] - self.bounds.lo[i]) / (zeta[i] * prior.sigma);
            }
        }
        j
    }
}

/// `f` over `0..n` in one contiguous chunk per thread, results in order.
pub(super) fn parallel<T: Send>(
    n: usize,
    threads: usize,
    f: impl Fn(Range<usize>) -> Vec<T> + Sync,
) -> Vec<T> {
    let chunk = n.div_ceil(threads.max(1)).max(1);
    if threads <= 1 || n <= chunk {
        return f(0..n);
    }
    std::thread::scope(|s| {
        let f = &f;
        let handles: Vec<_> =
            (0..n).step_by(chunk).map(|a| s.spawn(move || f(a..(a + chunk).min(n)))).collect();
        handles
            .into_iter()
            .flat_map(|h| h.join().unwrap_or_else(|e| std::panic::resume_unwind(e)))
            .collect()
    })
}

/// Projected Levenberg–Marquardt from `z0`; `None` when the residuals at `z0` are not finite.
///
/// The residuals are noise-weighted, so the cost is a χ²: an accepted step that lowers it by
/// less than `chi2_tol` stops the iteration (with linear convergence the optimum is then
/// about `sqrt(chi2_tol)` standard errors away), as does a relative decrease below [`FTOL`].
pub(super) fn minimise(
    p: &Problem<'_>,
    z0: [f64; NZ],
    max_iterations: usize,
    chi2_tol: f64,
) -> Option<Outcome> {
    let r = p.residuals(&z0);
    let cost = r.norm_squared();
    if !cost.is_finite() {
        return None;
    }
    let j = p.jacobian(&z0, &r);
    let mut at = Outcome { z: z0, r, j, cost, iterations: 0, converged: false };
    let mut lambda = 1e-3;
    while at.iterations < max_iterations && !at.converged {
        at.iterations += 1;
        at.converged = iterate(p, &mut at, &mut lambda, chi2_tol);
    }
    Some(at)
}

/// One outer iteration: damped steps until one lowers the cost (then relinearise). Returns
/// whether the minimisation has converged.
fn iterate(p: &Problem<'_>, at: &mut Outcome, lambda: &mut f64, chi2_tol: f64) -> bool {
    let g = at.j.tr_mul(&at.r);
    let h = at.j.tr_mul(&at.j);
    let free: Vec<usize> = (0..NZ).filter(|&i| !pushes_out(at.z[i], g[i])).collect();
    if free.is_empty() {
        return true;
    }
    while *lambda < LAMBDA_MAX {
        let Some(step) = damped_step(&h, &g, &free, *lambda) else {
            *lambda *= 10.0;
            continue;
        };
        let trial: [f64; NZ] = std::array::from_fn(|i| (at.z[i] + step[i]).clamp(0.0, 1.0));
        if (0..NZ).all(|i| (trial[i] - at.z[i]).abs() <= XTOL) {
            return true;
        }
        let r = p.residuals(&trial);
        let cost = r.norm_squared();
        if cost.is_finite() && cost < at.cost {
            let small = at.cost - cost <= chi2_tol.max(FTOL * at.cost);
            at.j = p.jacobian(&trial, &r);
            (at.z, at.r, at.cost) = (trial, r, cost);
            *lambda = (*lambda / 3.0).max(LAMBDA_MIN);
            return small;
        }
        *lambda *= 4.0;
    }
    // No damping finds descent: stationary to the precision of the Jacobian.
    true
}

/// Whether parameter `z` sits on a bound that the descent direction `−g` pushes it through.
fn pushes_out(z: f64, g: f64) -> bool {
    (z <= 0.0 && g > 0.0) || (z >= 1.0 && g < 0.0)
}

/// The LM step on the free parameters (zero on the frozen ones), `None` if the damped
/// system is not numerically positive definite.
fn damped_step(
    h: &DMatrix<f64>,
    g: &DVector<f64>,
    free: &[usize],
    lambda: f64,
) -> Option<[f64; NZ]> {
    let n = free.len();
    let floor = DIAG_FLOOR * free.iter().map(|&i| h[(i, i)]).fold(f64::MIN_POSITIVE, f64::max);
    let a = DMatrix::from_fn(n, n, |r, c| {
        let v = h[(free[r], free[c])];
        if r == c {
            v + lambda * v.max(floor)
        } else {
            v
        }
    });
    let b = DVector::from_fn(n, |r, _| -g[free[r]]);
    let d = a.cholesky()?.solve(&b);
    let mut step = [0.0; NZ];
    for (r, &i) in free.iter().enumerate() {
        step[i] = d[r];
    }
    step.iter().all(|s| s.is_finite()).then_some(step)
}
