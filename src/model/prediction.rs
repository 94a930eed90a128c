//! The NMPC's prediction model: eq. (4) by forward Euler at `Ts`, with its Jacobians.

use super::*;

/// The NMPC's prediction model: eq. (4) discretised by forward Euler at `ts`, as the paper did.
///
/// It evaluates the slip angles' `atan` and the tyre curves of eq. (1) from
/// [`curve::Curves`], tables of the same formulas to a few units in the last place, built
/// from `params` here: a rollout's stages wait on those curves one after another.
#[derive(Debug, Clone)]
pub struct Prediction {
    params: VehicleParams,
    pub ts: f64,
    /// Floor on `vx` in the slip angles (m/s): the prediction must stay finite from standstill.
    pub vx_floor: f64,
    curves: Arc<curve::Curves>,
    /// Whether the CPU fuses multiply-adds: the curves' polynomials then run in half the
    /// latency. Fused or not, `mul_add` rounds once, so both paths give the same bits.
    fma: bool,
}

impl Prediction {
    /// Default floor on `vx` in the slip angles (m/s).
    ///
    /// Forward Euler is only stable while `Ts` times the fastest lateral eigenvalue,
    /// about `(C_αf + C_αr) / (m vx)` with cornering stiffnesses `C_α = B C D` (≈ 107 and
    /// 379 N/rad), stays below 2: at Ts = 0.033 s that needs vx > 1.4 m/s. Below that the
    /// prediction's sensitivity to δ grows like 4^N at standstill, PANOC's Lipschitz
    /// estimate explodes and the solver stalls at the start line. 2 m/s keeps the factor
    /// per step near 0.4.
    pub const DEFAULT_VX_FLOOR: f64 = 2.0;

    pub fn new(params: VehicleParams, ts: f64) -> Self {
        let curves = Arc::new(curve::Curves::new(&params));
        Self { params, ts, vx_floor: Self::DEFAULT_VX_FLOOR, curves, fma: has_fma() }
    }

    /// Rolls `x0` out through the inputs `u` (`[d, δ]` per stage, each clamped to
    /// `[lo, hi]`): `xs[k + 1]` and `forces[k]` for stage k, `xs[0] = x0`. The heading's sine
    /// and cosine are carried from stage to stage (see [`Prediction::rollout_heading`]).
    pub fn rollout(
        &self,
        x0: &State,
        u: &[f64],
        lo: &Input,
        hi: &Input,
        xs: &mut [State],
        forces: &mut [Forces],
    ) {
        fused(self.fma, || self.rollout_stages(x0, u, lo, hi, xs, forces));
    }

    /// The discrete Jacobians of every stage of a rollout by [`Prediction::rollout`] through
    /// the same `u`, `lo`, `hi`: `a[k]`, `b[k]`, `partials[k]` at `(xs[k], u_k)`.
    pub fn jacobians_along(
        &self,
        xs: &[State],
        u: &[f64],
        lo: &Input,
        hi: &Input,
        forces: &[Forces],
        out: (&mut [JacX], &mut [JacU], &mut [SlipPartials]),
    ) {
        fused(self.fma, || self.jacobians_stages(xs, u, lo, hi, forces, out));
    }

    #[inline(always)]
    pub(super) fn jacobians_stages(
        &self,
        xs: &[State],
        u: &[f64],
        lo: &Input,
        hi: &Input,
        forces: &[Forces],
        (a, b, partials): (&mut [JacX], &mut [JacU], &mut [SlipPartials]),
    ) {
        let stages = u
            .chunks_exact(NU)
            .zip(xs)
            .zip(forces)
            .zip(a.iter_mut().zip(b.iter_mut()).zip(partials));
        for (((uk, x), f), ((a, b), d)) in stages {
            let uk = [uk[0].clamp(lo[0], hi[0]), uk[1].clamp(lo[1], hi[1])];
            (*a, *b, *d) = self.jacobians_at(x, &uk, f);
        }
    }

    #[inline(always)]
    pub(super) fn rollout_stages(
        &self,
        x0: &State,
        u: &[f64],
        lo: &Input,
        hi: &Input,
        xs: &mut [State],
        forces: &mut [Forces],
    ) {
        let mut x = *x0;
        let mut heading = x[PHI].sin_cos();
        xs[0] = x;
        let stages = u.chunks_exact(NU).zip(xs[1..].iter_mut()).zip(forces.iter_mut());
        for ((uk, x_next), f_k) in stages {
            let uk = [uk[0].clamp(lo[0], hi[0]), uk[1].clamp(lo[1], hi[1])];
            let (xn, f, next) = self.rollout_heading(&x, &uk, heading);
            *x_next = xn;
            *f_k = f;
            x = xn;
            heading = next;
        }
    }

    /// The vehicle parameters the model believes.
    pub fn params(&self) -> &VehicleParams {
        &self.params
    }

    /// The forces of eqs. (1)–(3) at `(x, u)` with the heading's `(sin, cos)` given, the tyre
    /// slopes left at zero (see [`Prediction::jacobians_at`]).
    #[inline(always)]
    fn forces(&self, x: &State, u: &Input, heading: (f64, f64)) -> Forces {
        let p = &self.params;
        let c = &*self.curves;
        let (vx, vy, om) = (x[VX], x[VY], x[OMEGA]);
        let (d, delta) = (u[0], u[1]);
        let vxf = if vx > self.vx_floor { vx } else { self.vx_floor };
        let alpha_f = delta - c.atan(om.mul_add(p.lf, vy) / vxf);
        let alpha_r = c.atan(om.mul_add(p.lr, -vy) / vxf);
        let fx = (p.cm1 - p.cm2 * vx) * d - p.cm3 - p.cm4 * vx * vx.abs();
        let (sd, cd) = small_sin_cos_with::<true>(delta);
        Forces {
            sphi: heading.0,
            cphi: heading.1,
            sd,
            cd,
            alpha_f,
            alpha_r,
            ffy: c.front(alpha_f),
            fry: c.rear(alpha_r),
            fx,
            dffy_dalpha: 0.0,
            dfry_dalpha: 0.0,
        }
    }

    /// `x_{k+1} = x_k + Ts f_c(x_k, u_k)` (one step; [`Prediction::rollout`] for a horizon).
    #[inline]
    pub fn step(&self, x: &State, u: &Input) -> State {
        self.step_forces(x, u).0
    }

    /// One Euler step of `h` seconds instead of Ts, `x + h f_c(x, u)` (`u` as given, not
    /// clamped): for predicting a state over a part of a period.
    pub fn step_for(&self, x: &State, u: &Input, h: f64) -> State {
        let f = self.forces(x, u, x[PHI].sin_cos());
        let xdot = rhs_with::<true>(&self.params, x, &f);
        std::array::from_fn(|i| h.mul_add(xdot[i], x[i]))
    }

    /// One Euler step with the discrete Jacobians `A_d = I + Ts A`, `B_d = Ts B`.
    #[inline]
    pub fn step_jacobians(&self, x: &State, u: &Input) -> (State, JacX, JacU) {
        let (xn, a, b, _) = self.step_linearised(x, u);
        (xn, a, b)
    }

    /// [`Prediction::step_jacobians`] plus the forces at `(x, u)`.
    #[inline]
    pub fn step_linearised(&self, x: &State, u: &Input) -> (State, JacX, JacU, Forces) {
        let (xn, f) = self.step_forces(x, u);
        let (a, b, _) = self.jacobians_at(x, u, &f);
        (xn, a, b, f)
    }

    /// One Euler step and the forces at `(x, u)`, from which [`Prediction::jacobians_at`]
    /// builds the step's Jacobians later if they are needed.
    #[inline]
    pub fn step_forces(&self, x: &State, u: &Input) -> (State, Forces) {
        let f = self.forces(x, u, x[PHI].sin_cos());
        let xdot = rhs_with::<true>(&self.params, x, &f);
        (std::array::from_fn(|i| self.ts.mul_add(xdot[i], x[i])), f)
    }

    /// [`Prediction::step_forces`] given the heading's `(sin, cos)`; also returns those of the
    /// next heading `phi + Ts omega`, by rotating through the small angle `Ts omega`.
    #[inline(always)]
    pub fn rollout_heading(
        &self,
        x: &State,
        u: &Input,
        heading: (f64, f64),
    ) -> (State, Forces, (f64, f64)) {
        let f = self.forces(x, u, heading);
        let xdot = rhs_with::<true>(&self.params, x, &f);
        let (sw, cw) = small_sin_cos_with::<true>(self.ts * x[OMEGA]);
        let next = (heading.0 * cw + heading.1 * sw, heading.1 * cw - heading.0 * sw);
        (std::array::from_fn(|i| self.ts.mul_add(xdot[i], x[i])), f, next)
    }

    /// `A_d = I + Ts A`, `B_d = Ts B` at the point `x` with forces `f` (the tyre slopes come
    /// from the model's curves here, whatever `f` holds).
    #[inline(always)]
    pub fn jacobians_at(&self, x: &State, u: &Input, f: &Forces) -> (JacX, JacU, SlipPartials) {
        let d = slip_partials(&self.params, x, u, self.vx_floor);
        let mut f = *f;
        (f.dffy_dalpha, f.dfry_dalpha) = self.curves.slopes(f.alpha_f, f.alpha_r);
        let (mut a, b) = jacobians_scaled(&self.params, x, &f, &d, self.ts);
        for (i, row) in a.iter_mut().enumerate() {
            row[i] += 1.0;
        }
        (a, b, d)
    }
}

/// Runs `f` compiled for the FMA instructions when `fma` says the CPU has them (what
/// [`has_fma`] found), so that its `mul_add`s are single instructions instead of libm calls.
#[inline(always)]
pub(crate) fn fused<R>(fma: bool, f: impl FnOnce() -> R) -> R {
    #[cfg(target_arch = "x86_64")]
    if fma {
        #[target_feature(enable = "fma")]
        fn with_fma<R>(f: impl FnOnce() -> R) -> R {
            f()
        }
        // SAFETY: the caller passes `fma` from `has_fma`.
        return unsafe { with_fma(f) };
    }
    let _ = fma;
    f()
}

/// Whether this CPU has fused multiply-add instructions (baseline on aarch64).
pub(crate) fn has_fma() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        std::is_x86_feature_detected!("fma")
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        true
    }
}
