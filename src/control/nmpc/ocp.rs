//! Problem (7) of the paper in single shooting over the 2N inputs, written for OpEn's
//! augmented-Lagrangian/penalty method:
//!
//! `ψ(u; c, y) = f(u) + c/2 · dist²(F1(u) + y/c, C) + c/2 · ‖F2(u)‖²`
//!
//! - `f(u)`: terminal cost `‖p_N − p_d‖²_Q1` (7a) + input rate `Σ ‖u_k − u_{k−1}‖²_Q2` (7a)
//!   + the authors' slip-balance term `w Σ (α_f − α_r)²`.
//! - `F1`, `C` (ALM): per stage j = 0..N−1, `p_{j+1} − p'_j` in the ball of radius
//!   `R_g − R_c` (7e), `vx_{j+1}` in `[vx_min, vx_max]` (7g) and, when rate limits are on,
//!   `u_j − u_{j−1}` in the box `±du_max`. See [`CorridorSet`].
//! - `F2` (penalty): `max(0, Γ_o² − ‖p_{j+1} − p_o(j)‖²)` per stage and obstacle slot (7d).
//!   A slot's centre may move with the stage: a static obstacle has the same centre at every
//!   stage, another car its predicted position at `t_{i+j+1}` (the paper's "dynamic
//!   obstacles", its future work).
//!
//! With a [`Progress`] cost (the MPCC variant) the decision vector is `z = (u, v_θ)`: the 2N
//! inputs then the N virtual speeds; its terms join f(u) and the adjoint pass, and F1, F2 and
//! the rollout read only the inputs. Without it `z = u`.
//!
//! The gradient is hand-derived: one forward rollout (states and discrete Jacobians cached),
//! then one adjoint pass. PANOC evaluates the gradient at the point whose cost it has just
//! evaluated, so the rollout is cached by input vector. Nothing here allocates after
//! [`Ocp::new`].

use optimization_engine::constraints::Constraint;
use optimization_engine::{FunctionCallResult, SolverError};

use super::progress::Progress;
use crate::model::{
    Forces, Input, JacU, JacX, Prediction, SlipPartials, State, NU, NX, OMEGA, PHI, PX, PY, VX, VY,
};

/// The ALM set C: a product over the N stages of (2-D ball) × (interval) × (optional box).
#[derive(Debug, Clone)]
pub struct CorridorSet {
    /// Corridor radius `R_g − R_c` per stage.
    pub radius: Vec<f64>,
    pub vx_min: f64,
    pub vx_max: f64,
    pub du_max: Option<[f64; 2]>,
}

impl CorridorSet {
    /// Entries of F1 per stage: 3, or 5 with rate limits.
    pub fn stride(&self) -> usize {
        if self.du_max.is_some() {
            5
        } else {
            3
        }
    }

    /// Projects one stage's block in place.
    #[inline(always)]
    pub fn project_stage(&self, j: usize, t: &mut [f64]) {
        let r = self.radius[j];
        let n2 = t[0] * t[0] + t[1] * t[1];
        if n2 > r * r {
            let k = r / n2.sqrt();
            t[0] *= k;
            t[1] *= k;
        }
        t[2] = t[2].clamp(self.vx_min, self.vx_max);
        if let Some(du) = self.du_max {
            t[3] = t[3].clamp(-du[0], du[0]);
            t[4] = t[4].clamp(-du[1], du[1]);
        }
    }
}

impl Constraint for CorridorSet {
    fn project(&self, x: &mut [f64]) -> FunctionCallResult {
        let s = self.stride();
        for (j, block) in x.chunks_exact_mut(s).enumerate() {
            self.project_stage(j, block);
        }
        Ok(())
    }

    fn is_convex(&self) -> bool {
        true
    }
}

/// Weights of the cost `f(u)`.
#[derive(Debug, Clone, Copy)]
pub struct Weights {
    pub q1: [f64; 2],
    pub q2: [f64; 2],
    pub slip: f64,
}

/// The optimal control problem at one time step, with its rollout cache.
#[derive(Debug, Clone)]
pub struct Ocp {
    pub model: Prediction,
    pub n: usize,
    pub weights: Weights,
    pub set: CorridorSet,
    /// x(t_i), eq. (7c).
    pub x0: State,
    /// u(t_{i−1}), eq. (7b).
    pub u_prev: Input,
    /// p_d of eq. (6).
    pub p_d: [f64; 2],
    /// Corridor centres p'_j for the predicted positions p_{j+1}.
    pub centres: Vec<[f64; 2]>,
    /// Obstacle slots' Γ² (0 marks an empty slot); set with [`Ocp::set_obstacle`] or
    /// [`Ocp::set_moving`].
    pub gamma2: Vec<f64>,
    /// Centre of slot `o` at stage `j` (for `p_{j+1}`): `paths[j * slots + o]`.
    pub paths: Vec<[f64; 2]>,
    /// How many slots, from the first, hold an obstacle (the rest are empty and skipped by ψ
    /// and its gradient; F2 is zero there).
    pub active_obstacles: usize,
    /// Where the model clamps its inputs. PANOC evaluates the cost at unprojected line-search
    /// candidates far outside the input box (7f) (d = 20, δ = 1.5 seen), where the Euler
    /// rollout runs away; [`crate::control::nmpc::Nmpc`] sets this a box-width outside the box.
    pub u_min: Input,
    pub u_max: Input,
    cached_u: Vec<f64>,
    cache_valid: bool,
    /// Whether `a`, `b` belong to the cached rollout (built on the first gradient there).
    jac_valid: bool,
    xs: Vec<State>,
    a: Vec<JacX>,
    b: Vec<JacU>,
    forces: Vec<Forces>,
    partials: Vec<SlipPartials>,
    gx: Vec<State>,
    /// Residuals of the last [`Ocp::penalties`]: `t − Π_C(t)` per stage, F2 per stage and
    /// slot, for the rollout numbered `res_rollout` and the multipliers `res_xi`.
    res: Vec<[f64; 5]>,
    zs: Vec<f64>,
    res_rollout: u64,
    res_xi: Vec<f64>,
    res_cost: f64,
    /// Number of forward rollouts since construction (a cost/gradient evaluation counter).
    pub rollouts: u64,
    /// Number of gradient evaluations since construction.
    pub gradients: u64,
    /// The progress cost (MPCC) and its N extra decision variables; none: the paper's cost.
    pub progress: Option<Progress>,
}

impl Ocp {
    pub fn new(
        model: Prediction,
        n: usize,
        weights: Weights,
        set: CorridorSet,
        slots: usize,
    ) -> Self {
        assert_eq!(set.radius.len(), n, "one corridor radius per stage");
        Self {
            model,
            n,
            weights,
            set,
            x0: [0.0; NX],
            u_prev: [0.0; NU],
            p_d: [0.0; 2],
            centres: vec![[0.0; 2]; n],
            gamma2: vec![0.0; slots.max(1)],
            paths: vec![[0.0; 2]; n * slots.max(1)],
            active_obstacles: slots.max(1),
            u_min: [f64::NEG_INFINITY; NU],
            u_max: [f64::INFINITY; NU],
            cached_u: vec![f64::NAN; NU * n],
            cache_valid: false,
            jac_valid: false,
            xs: vec![[0.0; NX]; n + 1],
            a: vec![[[0.0; NX]; NX]; n],
            b: vec![[[0.0; NU]; NX]; n],
            forces: vec![Forces::default(); n],
            partials: vec![SlipPartials::default(); n],
            gx: vec![[0.0; NX]; n + 1],
            res: vec![[0.0; 5]; n],
            zs: vec![0.0; n * slots.max(1)],
            res_rollout: u64::MAX,
            res_xi: Vec::with_capacity(5 * n + 1),
            res_cost: 0.0,
            rollouts: 0,
            gradients: 0,
            progress: None,
        }
    }

    /// Length of the decision vector: 2N inputs, and N virtual speeds with a progress cost.
    pub fn n_vars(&self) -> usize {
        NU * self.n + if self.progress.is_some() { self.n } else { 0 }
    }

    /// Dimension of F1.
    pub fn n1(&self) -> usize {
        self.set.stride() * self.n
    }

    /// Dimension of F2.
    pub fn n2(&self) -> usize {
        self.gamma2.len() * self.n
    }

    /// Number of obstacle slots.
    pub fn slots(&self) -> usize {
        self.gamma2.len()
    }

    /// A static obstacle in `slot`: the same centre at every stage.
    pub fn set_obstacle(&mut self, slot: usize, centre: [f64; 2], gamma2: f64) {
        self.set_moving(slot, |_| centre, gamma2);
    }

    /// A moving obstacle in `slot`: its centre at stage `j` is `path(j)`.
    pub fn set_moving(&mut self, slot: usize, path: impl Fn(usize) -> [f64; 2], gamma2: f64) {
        let m = self.gamma2.len();
        self.gamma2[slot] = gamma2;
        for j in 0..self.n {
            self.paths[j * m + slot] = path(j);
        }
    }

    /// Call after changing `x0`, `u_prev`, `p_d`, `centres`, `obstacles` or the set.
    pub fn invalidate(&mut self) {
        self.cache_valid = false;
        self.res_rollout = u64::MAX;
    }

    /// The predicted states x_0..x_N of the last rollout.
    pub fn states(&self) -> &[State] {
        &self.xs
    }

    /// Forward rollout of eq. (7c)–(7d), unless `u` is the cached point. The forces of every
    /// stage are kept so that [`Ocp::jacobians`] needs no transcendental call.
    pub fn rollout(&mut self, u: &[f64]) -> FunctionCallResult {
        if self.cache_valid && self.cached_u.as_slice() == u {
            return Ok(());
        }
        self.rollouts += 1;
        self.jac_valid = false;
        self.model.rollout(&self.x0, u, &self.u_min, &self.u_max, &mut self.xs, &mut self.forces);
        if !self.xs[self.n].iter().all(|v| v.is_finite()) {
            self.cache_valid = false;
            return Err(SolverError::NotFiniteComputation(
                "NMPC rollout produced a non-finite state",
            ));
        }
        self.cached_u.copy_from_slice(u);
        self.cache_valid = true;
        Ok(())
    }

    /// Whether component i of u_k lies outside the box (the model's sensitivity is zero).
    #[inline]
    fn clamped(&self, u: &[f64], k: usize, i: usize) -> bool {
        let v = u[NU * k + i];
        v < self.u_min[i] || v > self.u_max[i]
    }

    /// The discrete Jacobians along the cached rollout (once per rollout; cost-only
    /// evaluations, as PANOC's half steps are, never need them).
    fn jacobians(&mut self) {
        if self.jac_valid {
            return;
        }
        let out = (&mut self.a[..], &mut self.b[..], &mut self.partials[..]);
        self.model.jacobians_along(
            &self.xs,
            &self.cached_u,
            &self.u_min,
            &self.u_max,
            &self.forces,
            out,
        );
        self.jac_valid = true;
    }

    #[inline]
    fn input(&self, u: &[f64], k: isize) -> Input {
        if k < 0 {
            self.u_prev
        } else {
            [u[2 * k as usize], u[2 * k as usize + 1]]
        }
    }

    /// F1 block of stage j (before projection), from the cached rollout.
    #[inline]
    fn f1_stage(&self, u: &[f64], j: usize, out: &mut [f64; 5]) {
        let x = &self.xs[j + 1];
        let c = self.centres[j];
        out[0] = x[PX] - c[0];
        out[1] = x[PY] - c[1];
        out[2] = x[VX];
        if self.set.du_max.is_some() {
            let (uj, um) = (self.input(u, j as isize), self.input(u, j as isize - 1));
            out[3] = uj[0] - um[0];
            out[4] = uj[1] - um[1];
        }
    }

    /// F1(u): the ALM mapping.
    pub fn f1(&mut self, z: &[f64], out: &mut [f64]) -> FunctionCallResult {
        let u = &z[..NU * self.n];
        self.rollout(u)?;
        let s = self.set.stride();
        let mut t = [0.0; 5];
        for j in 0..self.n {
            self.f1_stage(u, j, &mut t);
            out[j * s..(j + 1) * s].copy_from_slice(&t[..s]);
        }
        Ok(())
    }

    /// F2(u): the penalty mapping.
    pub fn f2(&mut self, z: &[f64], out: &mut [f64]) -> FunctionCallResult {
        self.rollout(&z[..NU * self.n])?;
        let m = self.gamma2.len();
        for j in 0..self.n {
            let x = &self.xs[j + 1];
            for (o, &g2) in self.gamma2.iter().enumerate() {
                let po = self.paths[j * m + o];
                let (dx, dy) = (x[PX] - po[0], x[PY] - po[1]);
                out[j * m + o] = (g2 - dx * dx - dy * dy).max(0.0);
            }
        }
        Ok(())
    }

    /// The cost f(u) of (7a) plus the slip term, from the cached rollout.
    fn cost_f(&self, u: &[f64]) -> f64 {
        let w = &self.weights;
        let xn = &self.xs[self.n];
        let (ex, ey) = (xn[PX] - self.p_d[0], xn[PY] - self.p_d[1]);
        let mut cost = w.q1[0] * ex * ex + w.q1[1] * ey * ey;
        let mut prev = self.u_prev;
        for (uk, f) in u.chunks_exact(NU).zip(&self.forces) {
            let (dd, ddelta) = (uk[0] - prev[0], uk[1] - prev[1]);
            cost += w.q2[0] * dd * dd + w.q2[1] * ddelta * ddelta;
            let s = f.alpha_f - f.alpha_r;
            cost += w.slip * s * s;
            prev = [uk[0], uk[1]];
        }
        cost
    }

    /// ψ(z; ξ) with ξ = (c, y).
    pub fn psi(&mut self, z: &[f64], xi: &[f64]) -> Result<f64, SolverError> {
        let (u, v) = z.split_at(NU * self.n);
        self.rollout(u)?;
        let mut cost = self.cost_f(u) + self.penalties(u, xi);
        if let Some(p) = &self.progress {
            cost += p.cost(&self.xs, v);
        }
        if cost.is_finite() {
            Ok(cost)
        } else {
            Err(SolverError::NotFiniteComputation("NMPC cost is not finite"))
        }
    }

    /// The ALM and penalty terms of ψ at the cached rollout, keeping the residuals
    /// `t − Π_C(t)` and `F2` for the gradient: PANOC asks for the gradient at the point whose
    /// cost it has just evaluated, with the same ξ.
    fn penalties(&mut self, u: &[f64], xi: &[f64]) -> f64 {
        let c = xi.first().copied().unwrap_or(0.0);
        if c <= 0.0 {
            return 0.0;
        }
        if self.res_rollout == self.rollouts && self.res_xi.as_slice() == xi {
            return self.res_cost;
        }
        let s = self.set.stride();
        let y = &xi[1..];
        let inv_c = 1.0 / c;
        let mut sum = 0.0;
        let mut prev = self.u_prev;
        for j in 0..self.n {
            let x = &self.xs[j + 1];
            let (cj, yj) = (self.centres[j], &y[j * s..(j + 1) * s]);
            let uj = [u[NU * j], u[NU * j + 1]];
            let mut t = [x[PX] - cj[0], x[PY] - cj[1], x[VX], uj[0] - prev[0], uj[1] - prev[1]];
            prev = uj;
            for (ti, yi) in t.iter_mut().zip(yj) {
                *ti += yi * inv_c;
            }
            let mut p = t;
            self.set.project_stage(j, &mut p);
            let r = &mut self.res[j];
            for i in 0..s {
                r[i] = t[i] - p[i];
                sum += r[i] * r[i];
            }
        }
        let m = self.gamma2.len();
        let active = &self.gamma2[..self.active_obstacles.min(m)];
        for j in 0..self.n {
            let x = &self.xs[j + 1];
            for (o, &g2) in active.iter().enumerate() {
                let po = self.paths[j * m + o];
                let (dx, dy) = (x[PX] - po[0], x[PY] - po[1]);
                let z = (g2 - dx * dx - dy * dy).max(0.0);
                self.zs[j * m + o] = z;
                sum += z * z;
            }
        }
        self.res_rollout = self.rollouts;
        self.res_xi.clear();
        self.res_xi.extend_from_slice(xi);
        self.res_cost = 0.5 * c * sum;
        self.res_cost
    }

    /// ∇ψ(u; ξ): state-gradient accumulation, then one adjoint pass through the cached
    /// Jacobians: `λ_N = ∂ψ/∂x_N`, `λ_k = ∂ψ/∂x_k + A_kᵀ λ_{k+1}`,
    /// `∂ψ/∂u_k = ∂ψ/∂u_k|direct + B_kᵀ λ_{k+1}`.
    pub fn grad(&mut self, z: &[f64], xi: &[f64], g: &mut [f64]) -> FunctionCallResult {
        let (u, v) = z.split_at(NU * self.n);
        self.rollout(u)?;
        self.gradients += 1;
        self.jacobians();
        let n = self.n;
        let w = self.weights;
        for gx in self.gx.iter_mut() {
            *gx = [0.0; NX];
        }
        g.iter_mut().for_each(|v| *v = 0.0);

        // Terminal cost.
        let xn = self.xs[n];
        self.gx[n][PX] += 2.0 * w.q1[0] * (xn[PX] - self.p_d[0]);
        self.gx[n][PY] += 2.0 * w.q1[1] * (xn[PY] - self.p_d[1]);

        // Input rate: d/du_k of Σ ‖u_k − u_{k−1}‖²_Q2.
        let mut prev = self.u_prev;
        for k in 0..n {
            for i in 0..NU {
                let r = 2.0 * w.q2[i] * (u[NU * k + i] - prev[i]);
                g[NU * k + i] += r;
                if k > 0 {
                    g[NU * (k - 1) + i] -= r;
                }
            }
            prev = [u[NU * k], u[NU * k + 1]];
        }

        // Slip balance: α_f(x_k, u_k) − α_r(x_k); x_0 is fixed, so only k >= 1 feeds λ.
        if w.slip > 0.0 {
            for k in 0..n {
                let (f, d) = (&self.forces[k], &self.partials[k]);
                let s2 = 2.0 * w.slip * (f.alpha_f - f.alpha_r);
                if !self.clamped(u, k, 1) {
                    g[2 * k + 1] += s2 * d.dalpha_f[3];
                }
                for i in 0..3 {
                    self.gx[k][VX + i] += s2 * (d.dalpha_f[i] - d.dalpha_r[i]);
                }
            }
        }

        let c = xi.first().copied().unwrap_or(0.0);
        if c > 0.0 {
            self.penalties(u, xi);
            let s = self.set.stride();
            for j in 0..n {
                let r = self.res[j];
                let gx = &mut self.gx[j + 1];
                gx[PX] += c * r[0];
                gx[PY] += c * r[1];
                gx[VX] += c * r[2];
                if s == 5 {
                    for i in 0..NU {
                        g[2 * j + i] += c * r[3 + i];
                        if j > 0 {
                            g[2 * (j - 1) + i] -= c * r[3 + i];
                        }
                    }
                }
            }
            let m = self.gamma2.len();
            let active = self.active_obstacles.min(m);
            for j in 0..n {
                let x = self.xs[j + 1];
                for o in 0..active {
                    let po = self.paths[j * m + o];
                    let z = self.zs[j * m + o];
                    if z > 0.0 {
                        self.gx[j + 1][PX] -= 2.0 * c * z * (x[PX] - po[0]);
                        self.gx[j + 1][PY] -= 2.0 * c * z * (x[PY] - po[1]);
                    }
                }
            }
        }

        // The progress cost: its state gradients join the adjoint pass; its v_θ gradient is
        // direct.
        if let Some(p) = &self.progress {
            let (_, gv) = g.split_at_mut(NU * n);
            p.add_gradient(&self.xs, v, &mut self.gx, gv);
        }

        // Adjoint pass, using the structure of eq. (4): the kinematic rows (px, py, phi) of
        // A_d are the identity plus Ts times entries in columns phi, vx, vy (omega for phi),
        // and B has entries only in the dynamic rows (vx, vy, omega).
        let mut lambda = self.gx[n];
        for k in (0..n).rev() {
            let (a, b) = (&self.a[k], &self.b[k]);
            for i in 0..NU {
                if self.clamped(u, k, i) {
                    continue;
                }
                g[2 * k + i] +=
                    b[VX][i] * lambda[VX] + b[VY][i] * lambda[VY] + b[OMEGA][i] * lambda[OMEGA];
            }
            if k > 0 {
                let l = lambda;
                let mut next = self.gx[k];
                next[PX] += l[PX];
                next[PY] += l[PY];
                next[PHI] += l[PHI] + a[PX][PHI] * l[PX] + a[PY][PHI] * l[PY];
                for col in [VX, VY, OMEGA] {
                    next[col] += a[PX][col] * l[PX]
                        + a[PY][col] * l[PY]
                        + a[PHI][col] * l[PHI]
                        + a[VX][col] * l[VX]
                        + a[VY][col] * l[VY]
                        + a[OMEGA][col] * l[OMEGA];
                }
                lambda = next;
            }
        }
        if g.iter().all(|v| v.is_finite()) {
            Ok(())
        } else {
            Err(SolverError::NotFiniteComputation("NMPC gradient is not finite"))
        }
    }

    /// Worst violation of each constraint family at the cached rollout of `u`, in their own
    /// units (m for the corridor and obstacles, m/s for vx, input units for the rates).
    pub fn violations(&mut self, z: &[f64]) -> Result<Violations, SolverError> {
        let u = &z[..NU * self.n];
        self.rollout(u)?;
        let mut v = Violations::default();
        let mut t = [0.0; 5];
        for j in 0..self.n {
            self.f1_stage(u, j, &mut t);
            let d = (t[0] * t[0] + t[1] * t[1]).sqrt();
            v.corridor_m = v.corridor_m.max(d - self.set.radius[j]);
            v.vx_mps = v.vx_mps.max(self.set.vx_min - t[2]).max(t[2] - self.set.vx_max);
            if let Some(du) = self.set.du_max {
                v.rate = v.rate.max(t[3].abs() - du[0]).max(t[4].abs() - du[1]);
            }
            let x = &self.xs[j + 1];
            let m = self.gamma2.len();
            for (o, &g2) in self.gamma2.iter().enumerate() {
                let po = self.paths[j * m + o];
                if g2 > 0.0 {
                    let d = ((x[PX] - po[0]).powi(2) + (x[PY] - po[1]).powi(2)).sqrt();
                    v.obstacle_m = v.obstacle_m.max(g2.sqrt() - d);
                }
            }
        }
        Ok(v)
    }
}

/// Worst constraint violations of a plan (0 when satisfied).
#[derive(Debug, Clone, Copy, Default, PartialEq, serde::Serialize)]
pub struct Violations {
    pub corridor_m: f64,
    pub obstacle_m: f64,
    pub vx_mps: f64,
    pub rate: f64,
}

impl Violations {
    /// The largest of the four.
    pub fn max(&self) -> f64 {
        self.corridor_m.max(self.obstacle_m).max(self.vx_mps).max(self.rate).max(0.0)
    }
}

#[cfg(test)]
mod tests;
