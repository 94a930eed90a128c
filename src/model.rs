//! The vehicle model of the paper, eqs. (1)–(4): a dynamic bicycle with simplified Pacejka
//! lateral tyre forces and a drivetrain force applied at both axles.
//!
//! One set of equations, two uses:
//! - [`Plant`]: the simulated car. RK4 in substeps of about 1 ms, with a low-speed treatment
//!   so that races can start from standstill (see [`LowSpeed`]).
//! - [`Prediction`]: the NMPC's model. Forward Euler at `Ts`, `vx` floored in the slip angles,
//!   with analytic Jacobians for the adjoint gradient.
//!
//! State `x = [px, py, phi, vx, vy, omega]`, input `u = [d, delta]` (PWM duty in [0, 1],
//! steering angle in rad).

use std::sync::Arc;

use serde::{Deserialize, Serialize};

pub mod curve;

/// Number of states.
pub const NX: usize = 6;
/// Number of inputs.
pub const NU: usize = 2;
/// `[px, py, phi, vx, vy, omega]`.
pub type State = [f64; NX];
/// `[d, delta]`.
pub type Input = [f64; NU];

/// State indices.
pub const PX: usize = 0;
pub const PY: usize = 1;
pub const PHI: usize = 2;
pub const VX: usize = 3;
pub const VY: usize = 4;
pub const OMEGA: usize = 5;

/// The parameters of eqs. (1)–(4). Defaults are the authors' released values at full precision
/// (the paper's Table I truncates them).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct VehicleParams {
    /// Mass (kg).
    pub m: f64,
    /// CoG to front axle (m).
    pub lf: f64,
    /// CoG to rear axle (m).
    pub lr: f64,
    /// Yaw inertia J_z (kg m²).
    pub iz: f64,
    /// Pacejka stiffness, shape and peak factors, front and rear.
    pub bf: f64,
    pub br: f64,
    pub cf: f64,
    pub cr: f64,
    pub df: f64,
    pub dr: f64,
    /// Drivetrain, eq. (3): `Fx = (Cm1 - Cm2 vx) d - Cm3 - Cm4 vx²`.
    pub cm1: f64,
    pub cm2: f64,
    pub cm3: f64,
    pub cm4: f64,
}

impl Default for VehicleParams {
    fn default() -> Self {
        Self {
            m: 5.6922,
            lf: 0.178,
            lr: 0.147,
            iz: 0.204,
            bf: 9.2421,
            br: 17.7164,
            cf: 0.085915,
            cr: 0.13364,
            df: 134.585,
            dr: 159.9198,
            cm1: 20.0,
            cm2: 6.9281e-7,
            cm3: 3.9901,
            cm4: 0.66633,
        }
    }
}

impl VehicleParams {
    /// The identifiable tyre and drivetrain parameters ζ of the paper's section II-B, in order
    /// `[Bf, Br, Cf, Cr, Df, Dr, Cm1, Cm2, Cm3, Cm4]`.
    pub fn zeta(&self) -> [f64; 10] {
        [
            self.bf, self.br, self.cf, self.cr, self.df, self.dr, self.cm1, self.cm2, self.cm3,
            self.cm4,
        ]
    }

    /// Checks that every parameter is finite and physically meaningful; names the first that is
    /// not.
    pub fn validate(&self) -> Result<(), String> {
        let positive = [
            ("m", self.m),
            ("lf", self.lf),
            ("lr", self.lr),
            ("iz", self.iz),
            ("bf", self.bf),
            ("br", self.br),
            ("cf", self.cf),
            ("cr", self.cr),
            ("df", self.df),
            ("dr", self.dr),
            ("cm1", self.cm1),
        ];
        for (name, v) in positive {
            if !v.is_finite() || v <= 0.0 {
                return Err(format!("vehicle.{name} must be a finite number > 0 (got {v})"));
            }
        }
        for (name, v) in [("cm2", self.cm2), ("cm3", self.cm3), ("cm4", self.cm4)] {
            if !v.is_finite() || v < 0.0 {
                return Err(format!("vehicle.{name} must be a finite number >= 0 (got {v})"));
            }
        }
        Ok(())
    }

    /// Steady-state top speed at `d = 1` on a straight: both axles' drive forces balance
    /// rolling resistance and drag.
    pub fn top_speed(&self) -> f64 {
        // (Cm1 - Cm2 v) - Cm3 - Cm4 v² = 0, positive root.
        let (a, b, c) = (self.cm4, self.cm2, self.cm3 - self.cm1);
        (-b + (b * b - 4.0 * a * c).sqrt()) / (2.0 * a)
    }
}

/// Intermediate quantities of eqs. (1)–(3) at one point: what eq. (4) needs, plus the tyre
/// curves' slopes (which come almost free with the sine). The rest of the derivatives are in
/// [`SlipPartials`], built only when a Jacobian is.
#[derive(Debug, Clone, Copy, Default)]
pub struct Forces {
    pub alpha_f: f64,
    pub alpha_r: f64,
    pub ffy: f64,
    pub fry: f64,
    pub fx: f64,
    /// dFfy / d alpha_f, dFry / d alpha_r.
    pub dffy_dalpha: f64,
    pub dfry_dalpha: f64,
    /// sin and cos of phi and delta, shared by eq. (4) and its Jacobians.
    pub sphi: f64,
    pub cphi: f64,
    pub sd: f64,
    pub cd: f64,
}

/// Slip angles (eq. 2), lateral forces (eq. 1) and drive force (eq. 3) with their derivatives.
/// `vx` is floored at `vx_floor` inside the slip angles only, where eq. (2) divides by it.
#[inline]
pub fn forces(p: &VehicleParams, x: &State, u: &Input, vx_floor: f64) -> Forces {
    let (vx, vy, om) = (x[VX], x[VY], x[OMEGA]);
    let (d, delta) = (u[0], u[1]);
    let vxf = if vx > vx_floor { vx } else { vx_floor };
    let alpha_f = delta - ((om * p.lf + vy) / vxf).atan();
    let alpha_r = ((om * p.lr - vy) / vxf).atan();

    let (ffy, dffy_dalpha) = pacejka(p.bf, p.cf, p.df, alpha_f);
    let (fry, dfry_dalpha) = pacejka(p.br, p.cr, p.dr, alpha_r);

    // Drag as Cm4·vx·|vx|: eq. (3) for vx >= 0, and it still opposes the motion if a
    // prediction strays below zero (where Cm4·vx² would run away).
    let fx = (p.cm1 - p.cm2 * vx) * d - p.cm3 - p.cm4 * vx * vx.abs();
    let (sphi, cphi) = x[PHI].sin_cos();
    let (sd, cd) = small_sin_cos(delta);
    Forces {
        sphi,
        cphi,
        sd,
        cd,
        alpha_f,
        alpha_r,
        ffy,
        fry,
        fx,
        dffy_dalpha,
        dfry_dalpha,
    }
}

/// Partial derivatives of the slip angles (eq. 2) and the drive force (eq. 3).
#[derive(Debug, Clone, Copy, Default)]
pub struct SlipPartials {
    /// d alpha_f / d [vx, vy, omega, delta].
    pub dalpha_f: [f64; 4],
    /// d alpha_r / d [vx, vy, omega].
    pub dalpha_r: [f64; 3],
    /// dFx / d vx, dFx / d d.
    pub dfx_dvx: f64,
    pub dfx_dd: f64,
}

/// [`SlipPartials`] at `(x, u)`, `vx` floored as in [`forces`].
#[inline(always)]
pub fn slip_partials(p: &VehicleParams, x: &State, u: &Input, vx_floor: f64) -> SlipPartials {
    let (vx, vy, om) = (x[VX], x[VY], x[OMEGA]);
    let (vxf, dvxf) = if vx > vx_floor { (vx, 1.0) } else { (vx_floor, 0.0) };
    let a = om * p.lf + vy;
    let ia = 1.0 / (vxf * vxf + a * a);
    let b = om * p.lr - vy;
    let ib = 1.0 / (vxf * vxf + b * b);
    SlipPartials {
        dalpha_f: [a * ia * dvxf, -vxf * ia, -p.lf * vxf * ia, 1.0],
        dalpha_r: [-b * ib * dvxf, -vxf * ib, p.lr * vxf * ib],
        dfx_dvx: -p.cm2 * u[0] - 2.0 * p.cm4 * vx.abs(),
        dfx_dd: p.cm1 - p.cm2 * vx,
    }
}

/// Simplified Pacejka magic formula, eq. (1): `D sin(C atan(B alpha))` and its derivative.
#[inline]
fn pacejka(b: f64, c: f64, d: f64, alpha: f64) -> (f64, f64) {
    let ba = b * alpha;
    let arg = c * ba.atan();
    let (s, co) = small_sin_cos(arg);
    (d * s, d * co * c * b / (1.0 + ba * ba))
}

/// Taylor coefficients of sin, `(−1)^k / (2k+1)!` (to x²¹), and of cos, `(−1)^k / (2k)!`
/// (to x²²), as polynomials in x².
const SIN_C: [f64; 11] = taylor(1);
const COS_C: [f64; 12] = taylor(0);

const fn taylor<const K: usize>(first: usize) -> [f64; K] {
    let mut c = [0.0; K];
    let mut term = 1.0;
    let mut n = 1;
    while n <= first {
        term /= n as f64;
        n += 1;
    }
    let mut k = 0;
    while k < K {
        c[k] = if k % 2 == 0 { term } else { -term };
        term /= (n * (n + 1)) as f64;
        n += 2;
        k += 1;
    }
    c
}

/// `sin_cos` without range reduction for `|x| <= π/2`, by Taylor series to x²¹ and x²² (the
/// first term left out is below 2e-18 there; below 0.3, to x¹³ and x¹⁴ leave out less than
/// 1e-20), libm's beyond. The prediction's angles (the steering angle, a heading increment
/// `Ts ω`) lie in that range, and libm's range reduction was a fifth of the NMPC's time.
#[inline(always)]
pub fn small_sin_cos(x: f64) -> (f64, f64) {
    small_sin_cos_with::<false>(x)
}

/// [`small_sin_cos`], its multiply-adds fused or not (see [`madd`]).
#[inline(always)]
fn small_sin_cos_with<const FUSED: bool>(x: f64) -> (f64, f64) {
    let ax = x.abs();
    if ax > std::f64::consts::FRAC_PI_2 {
        return x.sin_cos();
    }
    let m = madd::<FUSED>;
    let x2 = x * x;
    let (mut s, mut c) = (SIN_C[6], COS_C[7]);
    if ax >= 0.3 {
        s = SIN_C[10];
        for &k in SIN_C[6..10].iter().rev() {
            s = m(s, x2, k);
        }
        c = COS_C[11];
        for &k in COS_C[7..11].iter().rev() {
            c = m(c, x2, k);
        }
    }
    for &k in SIN_C[..6].iter().rev() {
        s = m(s, x2, k);
    }
    for &k in COS_C[..7].iter().rev() {
        c = m(c, x2, k);
    }
    (x * s, c)
}

/// Right-hand side of eq. (4) given the forces. The reciprocals of `m` and `Iz` do not
/// depend on the state, so a chain of steps multiplies instead of waiting on a division.
#[inline(always)]
fn rhs(p: &VehicleParams, x: &State, f: &Forces) -> State {
    rhs_with::<false>(p, x, f)
}

/// `a b + c`: fused (one rounding, one instruction where the caller is compiled for FMA) in
/// the prediction model's chain of stages, plain elsewhere.
#[inline(always)]
fn madd<const FUSED: bool>(a: f64, b: f64, c: f64) -> f64 {
    if FUSED {
        a.mul_add(b, c)
    } else {
        a * b + c
    }
}

/// [`rhs`], its multiply-adds fused or not.
#[inline(always)]
fn rhs_with<const FUSED: bool>(p: &VehicleParams, x: &State, f: &Forces) -> State {
    let (sphi, cphi, sd, cd) = (f.sphi, f.cphi, f.sd, f.cd);
    let (vx, vy, om) = (x[VX], x[VY], x[OMEGA]);
    let (inv_m, inv_iz) = (1.0 / p.m, 1.0 / p.iz);
    let fx = f.fx;
    let m = madd::<FUSED>;
    [
        m(vx, cphi, -vy * sphi),
        m(vx, sphi, vy * cphi),
        om,
        m(m(-f.ffy, sd, m(fx, cd, fx)), inv_m, vy * om),
        m(m(f.ffy, cd, m(fx, sd, f.fry)), inv_m, -vx * om),
        m(p.lf, m(f.ffy, cd, fx * sd), -p.lr * f.fry) * inv_iz,
    ]
}

/// Continuous-time dynamics `f_c(x, u)` of eq. (4) with `vx` floored in the slip angles.
#[inline]
pub fn dynamics(p: &VehicleParams, x: &State, u: &Input, vx_floor: f64) -> State {
    rhs(p, x, &forces(p, x, u, vx_floor))
}

/// Row-major `df/dx` (6×6).
pub type JacX = [[f64; NX]; NX];
/// Row-major `df/du` (6×2).
pub type JacU = [[f64; NU]; NX];

/// `f_c(x, u)` with its Jacobians `A = df/dx` (row-major 6×6) and `B = df/du` (6×2).
pub fn dynamics_jacobians(p: &VehicleParams, x: &State, u: &Input, vx_floor: f64) -> (State, JacX, JacU) {
    let (xdot, a, b, _) = linearise(p, x, u, vx_floor);
    (xdot, a, b)
}

/// `f_c`, its Jacobians and the tyre and drive forces they came from (the NMPC's slip term
/// needs the slip angles and their derivatives at the same point).
pub fn linearise(p: &VehicleParams, x: &State, u: &Input, vx_floor: f64) -> (State, JacX, JacU, Forces) {
    let f = forces(p, x, u, vx_floor);
    let (a, b) = jacobians(p, x, &f, &slip_partials(p, x, u, vx_floor));
    (rhs(p, x, &f), a, b, f)
}

/// The Jacobians of eq. (4) at the point whose [`Forces`] are given: arithmetic only, so the
/// NMPC can build them after a cost-only rollout without another transcendental call.
#[inline(always)]
pub fn jacobians(p: &VehicleParams, x: &State, f: &Forces, d: &SlipPartials) -> (JacX, JacU) {
    jacobians_scaled(p, x, f, d, 1.0)
}

/// `k A` and `k B` of [`jacobians`]: with `k = Ts` the Euler step's, without a pass over the
/// 48 entries afterwards.
#[inline(always)]
fn jacobians_scaled(p: &VehicleParams, x: &State, f: &Forces, d: &SlipPartials, k: f64) -> (JacX, JacU) {
    let (sphi, cphi, sd, cd) = (f.sphi, f.cphi, f.sd, f.cd);
    let (vx, vy, om) = (x[VX], x[VY], x[OMEGA]);

    // Partial derivatives of the tyre forces with respect to vx, vy, omega (and delta).
    let ffy_v = [
        f.dffy_dalpha * d.dalpha_f[0],
        f.dffy_dalpha * d.dalpha_f[1],
        f.dffy_dalpha * d.dalpha_f[2],
    ];
    let ffy_delta = f.dffy_dalpha * d.dalpha_f[3];
    let fry_v = [
        f.dfry_dalpha * d.dalpha_r[0],
        f.dfry_dalpha * d.dalpha_r[1],
        f.dfry_dalpha * d.dalpha_r[2],
    ];
    let fx_v = [d.dfx_dvx, 0.0, 0.0];

    let (inv_m, inv_iz) = (k / p.m, k / p.iz);
    let (ks, kc) = (k * sphi, k * cphi);
    let mut a = [[0.0; NX]; NX];
    a[PX][PHI] = -vx * ks - vy * kc;
    a[PX][VX] = kc;
    a[PX][VY] = -ks;
    a[PY][PHI] = vx * kc - vy * ks;
    a[PY][VX] = ks;
    a[PY][VY] = kc;
    a[PHI][OMEGA] = k;
    for j in 0..3 {
        let col = VX + j;
        a[VX][col] = (fx_v[j] * (1.0 + cd) - ffy_v[j] * sd) * inv_m;
        a[VY][col] = (fry_v[j] + ffy_v[j] * cd + fx_v[j] * sd) * inv_m;
        a[OMEGA][col] = (p.lf * ffy_v[j] * cd + p.lf * fx_v[j] * sd - p.lr * fry_v[j]) * inv_iz;
    }
    a[VX][VY] += k * om;
    a[VX][OMEGA] += k * vy;
    a[VY][VX] -= k * om;
    a[VY][OMEGA] -= k * vx;

    let mut b = [[0.0; NU]; NX];
    let dfx_dd = d.dfx_dd;
    b[VX][0] = dfx_dd * (1.0 + cd) * inv_m;
    b[VX][1] = (-ffy_delta * sd - f.ffy * cd - f.fx * sd) * inv_m;
    b[VY][0] = dfx_dd * sd * inv_m;
    b[VY][1] = (ffy_delta * cd - f.ffy * sd + f.fx * cd) * inv_m;
    b[OMEGA][0] = p.lf * dfx_dd * sd * inv_iz;
    b[OMEGA][1] = p.lf * (ffy_delta * cd - f.ffy * sd + f.fx * cd) * inv_iz;
    (a, b)
}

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
    pub fn rollout(&self, x0: &State, u: &[f64], lo: &Input, hi: &Input, xs: &mut [State], forces: &mut [Forces]) {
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
    fn jacobians_stages(
        &self,
        xs: &[State],
        u: &[f64],
        lo: &Input,
        hi: &Input,
        forces: &[Forces],
        (a, b, partials): (&mut [JacX], &mut [JacU], &mut [SlipPartials]),
    ) {
        let stages = u.chunks_exact(NU).zip(xs).zip(forces).zip(a.iter_mut().zip(b.iter_mut()).zip(partials));
        for (((uk, x), f), ((a, b), d)) in stages {
            let uk = [uk[0].clamp(lo[0], hi[0]), uk[1].clamp(lo[1], hi[1])];
            (*a, *b, *d) = self.jacobians_at(x, &uk, f);
        }
    }

    #[inline(always)]
    fn rollout_stages(&self, x0: &State, u: &[f64], lo: &Input, hi: &Input, xs: &mut [State], forces: &mut [Forces]) {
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
    pub fn rollout_heading(&self, x: &State, u: &Input, heading: (f64, f64)) -> (State, Forces, (f64, f64)) {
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
fn fused<R>(fma: bool, f: impl FnOnce() -> R) -> R {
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
fn has_fma() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        std::is_x86_feature_detected!("fma")
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        true
    }
}

/// How the plant behaves near standstill, where eq. (2) is singular and eq. (3) would drive a
/// stopped car backwards.
///
/// - Below `v_kinematic` the lateral dynamics blend (smoothstep over `[v_kinematic,
///   v_dynamic]`) into the kinematic bicycle: `vy` and `omega` relax with time constant `tau`
///   to `omega = vx tan(delta)/(lf+lr)`, `vy = lr omega`, and the tyre forces fade out.
/// - The rolling resistance `Cm3` ramps in linearly over `[0, v_rolling]`, so it never pushes
///   a stopped car.
/// - `vx >= 0` after every substep: the drivetrain of eq. (3) has no reverse (`d >= 0`).
/// - Static friction: below [`Plant::V_REST`], a car whose drive `(Cm1 − Cm2 vx) d` does not
///   exceed `Cm3` comes to rest exactly (`vx = vy = omega = 0`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LowSpeed {
    pub v_kinematic: f64,
    pub v_dynamic: f64,
    pub tau: f64,
    pub v_rolling: f64,
    /// Floor on `vx` in the slip angles, for the (faded) dynamic part.
    pub vx_floor: f64,
}

impl Default for LowSpeed {
    fn default() -> Self {
        Self { v_kinematic: 0.3, v_dynamic: 0.8, tau: 0.02, v_rolling: 0.05, vx_floor: 0.1 }
    }
}

/// The simulated car: eq. (4) integrated by RK4 in substeps, with [`LowSpeed`].
#[derive(Debug, Clone, Copy)]
pub struct Plant {
    pub params: VehicleParams,
    /// Largest RK4 substep (s).
    pub substep: f64,
    pub low_speed: LowSpeed,
}

impl Plant {
    /// Below this speed (m/s) a car whose drive force does not exceed `Cm3` is at rest.
    pub const V_REST: f64 = 1e-3;

    pub fn new(params: VehicleParams) -> Self {
        Self { params, substep: 1e-3, low_speed: LowSpeed::default() }
    }

    /// Time derivative used by the plant: eq. (4) blended with the kinematic bicycle at low
    /// speed, rolling resistance that cannot reverse the car.
    pub fn derivative(&self, x: &State, u: &Input) -> State {
        let p = &self.params;
        let ls = &self.low_speed;
        let vx = x[VX].max(0.0);
        let mut f = forces(p, x, u, ls.vx_floor);
        // Rolling resistance ramps in from standstill instead of pushing the car backwards.
        f.fx += p.cm3 * (1.0 - (vx / ls.v_rolling).min(1.0));
        let dynamic = rhs(p, x, &f);
        let t = ((vx - ls.v_kinematic) / (ls.v_dynamic - ls.v_kinematic)).clamp(0.0, 1.0);
        let w = t * t * (3.0 - 2.0 * t);
        if w >= 1.0 {
            return dynamic;
        }
        let (sphi, cphi, cd) = (f.sphi, f.cphi, f.cd);
        let omega_kin = vx * u[1].tan() / (p.lf + p.lr);
        let kinematic = [
            x[VX] * cphi - x[VY] * sphi,
            x[VX] * sphi + x[VY] * cphi,
            x[OMEGA],
            (f.fx * (1.0 + cd)) / p.m,
            (p.lr * omega_kin - x[VY]) / ls.tau,
            (omega_kin - x[OMEGA]) / ls.tau,
        ];
        std::array::from_fn(|i| w * dynamic[i] + (1.0 - w) * kinematic[i])
    }

    /// Advances the state by `dt` seconds holding `u`, in RK4 substeps no longer than
    /// `self.substep`. Inputs are clamped to their physical range first.
    pub fn advance(&self, x: &State, u: &Input, dt: f64) -> State {
        let u = [u[0].clamp(0.0, 1.0), u[1]];
        let n = (dt / self.substep).ceil().max(1.0) as usize;
        let h = dt / n as f64;
        let mut x = *x;
        for _ in 0..n {
            let k1 = self.derivative(&x, &u);
            let k2 = self.derivative(&axpy(&x, 0.5 * h, &k1), &u);
            let k3 = self.derivative(&axpy(&x, 0.5 * h, &k2), &u);
            let k4 = self.derivative(&axpy(&x, h, &k3), &u);
            for i in 0..NX {
                x[i] += h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
            }
            x[VX] = x[VX].max(0.0);
            // Static friction: a car at (near) rest whose drive cannot beat rolling
            // resistance stays at rest, exactly.
            let drive = (self.params.cm1 - self.params.cm2 * x[VX]) * u[0];
            if x[VX] < Self::V_REST && drive <= self.params.cm3 {
                x[VX] = 0.0;
                x[VY] = 0.0;
                x[OMEGA] = 0.0;
            }
        }
        x
    }
}

#[inline]
fn axpy(x: &State, a: f64, y: &State) -> State {
    std::array::from_fn(|i| x[i] + a * y[i])
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample_points() -> Vec<(State, Input)> {
        vec![
            ([1.0, -2.0, 0.3, 3.0, 0.2, 0.5], [0.7, 0.2]),
            ([0.0, 0.0, -1.2, 4.5, -0.3, -1.5], [0.2, -0.4]),
            ([5.0, 1.0, 2.0, 1.2, 0.05, 0.1], [1.0, 0.05]),
            ([0.0, 0.0, 0.0, 0.2, 0.0, 0.0], [0.5, 0.3]), // below the vx floor
        ]
    }

    #[test]
    fn jacobians_match_finite_differences() {
        let p = VehicleParams::default();
        let floor = 0.5;
        for (x, u) in sample_points() {
            let (f0, a, b) = dynamics_jacobians(&p, &x, &u, floor);
            assert_eq!(f0, dynamics(&p, &x, &u, floor));
            let h = 1e-6;
            for j in 0..NX {
                let mut xp = x;
                let mut xm = x;
                xp[j] += h;
                xm[j] -= h;
                let (fp, fm) = (dynamics(&p, &xp, &u, floor), dynamics(&p, &xm, &u, floor));
                for i in 0..NX {
                    let fd = (fp[i] - fm[i]) / (2.0 * h);
                    assert!(
                        (fd - a[i][j]).abs() <= 1e-5 * (1.0 + fd.abs()),
                        "A[{i}][{j}] at {x:?}: analytic {} vs fd {fd}",
                        a[i][j]
                    );
                }
            }
            for j in 0..NU {
                let mut up = u;
                let mut um = u;
                up[j] += h;
                um[j] -= h;
                let (fp, fm) = (dynamics(&p, &x, &up, floor), dynamics(&p, &x, &um, floor));
                for i in 0..NX {
                    let fd = (fp[i] - fm[i]) / (2.0 * h);
                    assert!(
                        (fd - b[i][j]).abs() <= 1e-5 * (1.0 + fd.abs()),
                        "B[{i}][{j}]: analytic {} vs fd {fd}",
                        b[i][j]
                    );
                }
            }
        }
    }

    #[test]
    fn small_sin_cos_agrees_with_libm() {
        for i in -20000..=20000 {
            let x = f64::from(i) * (std::f64::consts::FRAC_PI_2 / 20000.0);
            let (s, c) = small_sin_cos(x);
            assert!((s - x.sin()).abs() <= 4.0 * f64::EPSILON * x.abs(), "sin {x}: {s} vs {}", x.sin());
            assert!((c - x.cos()).abs() <= 4.0 * f64::EPSILON, "cos {x}: {c} vs {}", x.cos());
        }
        assert_eq!(small_sin_cos(2.0), 2.0f64.sin_cos());
    }

    #[test]
    fn heading_rotation_matches_sin_cos_along_a_rollout() {
        let pred = Prediction::new(VehicleParams::default(), 0.033);
        let mut x: State = [0.0, 0.0, 2.9, 3.0, 0.1, 2.5];
        let mut h = x[PHI].sin_cos();
        for k in 0..200 {
            let (xn, _, hn) = pred.rollout_heading(&x, &[0.6, 0.3], h);
            let plain = pred.step(&x, &[0.6, 0.3]);
            assert!(xn.iter().zip(&plain).all(|(a, b)| (a - b).abs() < 1e-12), "step {k}");
            let exact = xn[PHI].sin_cos();
            assert!((hn.0 - exact.0).abs() < 1e-13 && (hn.1 - exact.1).abs() < 1e-13, "step {k}");
            x = xn;
            h = hn;
        }
    }

    #[test]
    fn the_fused_rollout_gives_the_bits_of_the_portable_one() {
        // `Prediction::rollout` runs with FMA instructions where the CPU has them; the same
        // code without them calls libm's fma. Both round once, so the bits must agree.
        let pred = Prediction::new(VehicleParams::default(), 0.033);
        let n = 60;
        let u: Vec<f64> = (0..n).flat_map(|k| [0.6 + 0.3 * (k as f64 * 0.3).cos(), 0.4 * (k as f64 * 0.2).sin()]).collect();
        let (lo, hi) = ([-1.0, -1.0], [2.0, 1.0]);
        let x0 = [1.0, -2.0, 0.3, 2.5, 0.1, 0.4];
        let run = |fused: bool| {
            let (mut xs, mut f) = (vec![[0.0; NX]; n + 1], vec![Forces::default(); n]);
            let (mut a, mut b, mut d) = (vec![[[0.0; NX]; NX]; n], vec![[[0.0; NU]; NX]; n], vec![SlipPartials::default(); n]);
            if fused {
                pred.rollout(&x0, &u, &lo, &hi, &mut xs, &mut f);
                pred.jacobians_along(&xs, &u, &lo, &hi, &f, (&mut a, &mut b, &mut d));
            } else {
                pred.rollout_stages(&x0, &u, &lo, &hi, &mut xs, &mut f);
                pred.jacobians_stages(&xs, &u, &lo, &hi, &f, (&mut a, &mut b, &mut d));
            }
            (xs, a, b)
        };
        let (fused, portable) = (run(true), run(false));
        assert!(fused.0.iter().all(|x| x.iter().all(|v| v.is_finite())));
        assert_eq!(fused, portable);
    }

    #[test]
    fn discrete_jacobians_are_euler_of_continuous() {
        let pred = Prediction::new(VehicleParams::default(), 0.033);
        let (x, u) = sample_points()[0];
        let (xn, ad, bd) = pred.step_jacobians(&x, &u);
        assert_eq!(xn, pred.step(&x, &u));
        // The exact model's Jacobians: the prediction's tabulated curves agree with their
        // formulas to a few ulps, their slopes to about 1e-13.
        let (_, a, b) = dynamics_jacobians(pred.params(), &x, &u, pred.vx_floor);
        for i in 0..NX {
            for j in 0..NX {
                let expect = f64::from(u8::from(i == j)) + 0.033 * a[i][j];
                assert!((ad[i][j] - expect).abs() < 1e-12 * (1.0 + expect.abs()), "A[{i}][{j}]");
            }
            for j in 0..NU {
                let expect = 0.033 * b[i][j];
                assert!((bd[i][j] - expect).abs() < 1e-12 * (1.0 + expect.abs()), "B[{i}][{j}]");
            }
        }
    }

    #[test]
    fn standing_start_at_full_throttle_reaches_top_speed() {
        let plant = Plant::new(VehicleParams::default());
        let mut x = [0.0; NX];
        for _ in 0..(15.0 / 0.033) as usize {
            x = plant.advance(&x, &[1.0, 0.0], 0.033);
            assert!(x.iter().all(|v| v.is_finite()));
        }
        assert!((x[VX] - 4.9).abs() < 0.05, "top speed {}", x[VX]);
        assert!((x[VX] - plant.params.top_speed()).abs() < 1e-3);
        assert!(x[PY].abs() < 1e-9 && x[PHI].abs() < 1e-9, "drove straight: {x:?}");
    }

    #[test]
    fn coast_down_stops_and_stays_stopped() {
        let plant = Plant::new(VehicleParams::default());
        let mut x = [0.0, 0.0, 0.0, 4.0, 0.0, 0.0];
        let mut stopped_at = None;
        for k in 0..(20.0 / 0.033) as usize {
            x = plant.advance(&x, &[0.0, 0.1], 0.033);
            assert!(x.iter().all(|v| v.is_finite()), "{x:?}");
            assert!(x[VX] >= 0.0, "reversed: {x:?}");
            if x[VX] < 1e-9 && stopped_at.is_none() {
                stopped_at = Some(k);
            }
        }
        let k = stopped_at.expect("car never stopped");
        assert!(k as f64 * 0.033 < 5.0, "took {} s to stop", k as f64 * 0.033);
        let parked = x;
        for _ in 0..100 {
            x = plant.advance(&x, &[0.0, 0.3], 0.033);
        }
        assert_eq!(x[VX], 0.0);
        assert!((x[PX] - parked[PX]).abs() < 1e-9 && (x[PY] - parked[PY]).abs() < 1e-9);
    }

    #[test]
    fn low_throttle_from_standstill_never_reverses_or_nans() {
        let plant = Plant::new(VehicleParams::default());
        for d in [0.0, 0.05, 0.1, 0.2, 0.4] {
            let mut x = [0.0; NX];
            for _ in 0..300 {
                x = plant.advance(&x, &[d, 0.5], 0.033);
                assert!(x.iter().all(|v| v.is_finite()) && x[VX] >= 0.0, "d={d}: {x:?}");
            }
        }
    }

    #[test]
    fn prediction_is_finite_at_standstill() {
        let pred = Prediction::new(VehicleParams::default(), 0.033);
        let x = pred.step(&[0.0; NX], &[0.0, 0.5]);
        assert!(x.iter().all(|v| v.is_finite()));
    }
}
