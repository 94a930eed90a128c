//! The vehicle model of the paper, eqs. (1)–(4): a dynamic bicycle with simplified Pacejka
//! lateral tyre forces and a drivetrain force applied at both axles.
//!
//! One set of equations, two uses:
//! - [`Plant`]: the simulated car. RK4 in substeps of about 1 ms, with a low-speed treatment
//!   so that races can start from standstill (see [`LowSpeed`]), and optionally the
//!   actuators' dead time and lags between command and tyres ([`Actuators`]).
//! - [`Prediction`]: the NMPC's model. Forward Euler at `Ts`, `vx` floored in the slip angles,
//!   with analytic Jacobians for the adjoint gradient.
//!
//! State `x = [px, py, phi, vx, vy, omega]`, input `u = [d, delta]` (PWM duty in [0, 1],
//! steering angle in rad).

use std::sync::Arc;

use serde::{Deserialize, Serialize};

mod actuator;
pub mod curve;
mod plant;
mod prediction;

pub use actuator::{ActuatorLags, Actuators};
pub use plant::{LowSpeed, Plant};
pub use prediction::Prediction;
pub(crate) use prediction::{fused, has_fma};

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
    Forces { sphi, cphi, sd, cd, alpha_f, alpha_r, ffy, fry, fx, dffy_dalpha, dfry_dalpha }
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
pub fn dynamics_jacobians(
    p: &VehicleParams,
    x: &State,
    u: &Input,
    vx_floor: f64,
) -> (State, JacX, JacU) {
    let (xdot, a, b, _) = linearise(p, x, u, vx_floor);
    (xdot, a, b)
}

/// `f_c`, its Jacobians and the tyre and drive forces they came from (the NMPC's slip term
/// needs the slip angles and their derivatives at the same point).
pub fn linearise(
    p: &VehicleParams,
    x: &State,
    u: &Input,
    vx_floor: f64,
) -> (State, JacX, JacU, Forces) {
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
fn jacobians_scaled(
    p: &VehicleParams,
    x: &State,
    f: &Forces,
    d: &SlipPartials,
    k: f64,
) -> (JacX, JacU) {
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

#[cfg(test)]
mod tests;
