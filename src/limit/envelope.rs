//! What the car can do at one point of a line: the steady-state cornering of eq. (4) on a
//! circle, and from it the speed limit and the longitudinal accelerations there.
//!
//! Steady state on a circle of curvature κ at speed V: constant sideslip β (`vx = V cos β`,
//! `vy = V sin β`), yaw rate `ω = κ V`, and `vx`, `vy`, `ω` constant in eq. (4):
//!
//! - lateral and yaw balance: the rear tyre carries `Fry = m vx ω lf / L` and the front axle
//!   `Ffy cos δ + Fx sin δ = m vx ω lr / L` (L = lf + lr);
//! - longitudinal balance: `Fx (1 + cos δ) − Ffy sin δ = −m vy ω` (the drive force acts at
//!   both axles, as in eq. (4)), and `Fx` of eq. (3) gives the duty `d` that holds V.
//!
//! The rear slip `α_r = atan((κ lr − sin β)/cos β)` depends on β alone, so the rear balance
//! fixes β (searched from the kinematic `sin β = κ lr` outwards, up to the tyre curve's peak);
//! then the front balance fixes δ. A speed is within the car's limit when that steady state
//! exists (the grip), `|δ| ≤` the steering lock, and `d ≤ 1` (the drivetrain).
//!
//! The paper's tyres have no friction ellipse: the lateral forces of eq. (1) do not depend on
//! the drive force, so longitudinal and lateral grip do not share a budget. What couples them
//! is the steady state itself: the duty it needs (drag, rolling resistance, and the front
//! tyre's force along the car, `Ffy sin δ`) is spent before any is left to accelerate, and at
//! `d = 0` that same need is the deceleration. The path acceleration is taken as `v̇x` of
//! eq. (4) with the duty moved from the steady state's to 1 (or 0), other states held.

use crate::model::VehicleParams;

/// The constraint that sets the speed limit at a point.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Binding {
    /// No slip angle of a tyre gives the lateral force the corner needs.
    Grip,
    /// The steering angle the corner needs is beyond the lock.
    Lock,
    /// Holding the speed needs a duty above 1: the drivetrain's top speed in that corner.
    Drive,
}

impl Binding {
    pub fn name(self) -> &'static str {
        match self {
            Binding::Grip => "grip",
            Binding::Lock => "lock",
            Binding::Drive => "drivetrain",
        }
    }
}

/// A steady state of eq. (4) on a circle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Corner {
    /// Sideslip (rad): `vx = V cos β`, `vy = V sin β`.
    pub beta: f64,
    /// Steering angle (rad).
    pub delta: f64,
    /// The duty that holds the speed.
    pub d: f64,
    pub vx: f64,
    pub vy: f64,
    pub omega: f64,
}

/// The car's limits: its vehicle parameters and its steering lock.
#[derive(Debug, Clone, Copy)]
pub struct Envelope {
    pub p: VehicleParams,
    /// The steering lock (rad).
    pub max_steer: f64,
}

/// Bisection steps of the inner solves (the bracket shrinks below 1e-15 rad).
const BISECT: usize = 60;
/// Step of the outward search for the rear balance's bracket (rad of sideslip).
const BETA_STEP: f64 = 0.01;

/// Eq. (1): `D sin(C atan(B α))`.
fn pacejka(b: f64, c: f64, d: f64, alpha: f64) -> f64 {
    d * (c * (b * alpha).atan()).sin()
}

/// The slip angle at the tyre curve's peak (π/2, the end of the range, when it has none).
fn peak_slip(b: f64, c: f64) -> f64 {
    if c > 1.0 {
        (std::f64::consts::FRAC_PI_2 / c).tan() / b
    } else {
        std::f64::consts::FRAC_PI_2
    }
}

/// A root of `f` in `[lo, hi]` where `f(lo)` and `f(hi)` differ in sign.
fn bisect(f: impl Fn(f64) -> f64, mut lo: f64, mut hi: f64) -> f64 {
    let neg_lo = f(lo) < 0.0;
    for _ in 0..BISECT {
        let mid = 0.5 * (lo + hi);
        if (f(mid) < 0.0) == neg_lo {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    0.5 * (lo + hi)
}

impl Envelope {
    pub fn new(p: VehicleParams, max_steer: f64) -> Self {
        Self { p, max_steer }
    }

    /// The largest curvature the lock allows at walking pace: the kinematic bicycle's
    /// (no slip), measured at the centre of gravity, `tan δ / √(L² + lr² tan² δ)`.
    pub fn kappa_lock(&self) -> f64 {
        let (l, t) = (self.p.lf + self.p.lr, self.max_steer.tan());
        t / (l * l + self.p.lr * self.p.lr * t * t).sqrt()
    }

    /// The steady state at speed `v > 0` on a circle of curvature `kappa` (either sign), or
    /// none when no slip angle within the tyre curves' peaks balances it.
    pub fn steady(&self, v: f64, kappa: f64) -> Option<Corner> {
        let p = &self.p;
        let (k, sign) = (kappa.abs(), if kappa < 0.0 { -1.0 } else { 1.0 });
        let l = p.lf + p.lr;
        if k * p.lr >= 1.0 {
            return None;
        }
        let omega = k * v;
        // Rear balance in β, from the kinematic sideslip (α_r = 0) outwards.
        let alpha_r = |beta: f64| ((k * p.lr - beta.sin()) / beta.cos()).atan();
        let g = |beta: f64| {
            pacejka(p.br, p.cr, p.dr, alpha_r(beta)) - p.m * v * beta.cos() * omega * p.lf / l
        };
        let peak_r = peak_slip(p.br, p.cr);
        let beta0 = (k * p.lr).asin();
        let mut hi = beta0;
        let mut lo = beta0;
        loop {
            if g(lo) >= 0.0 {
                break;
            }
            hi = lo;
            lo -= BETA_STEP;
            if lo <= -std::f64::consts::FRAC_PI_2 + BETA_STEP || alpha_r(hi) > peak_r {
                return None;
            }
        }
        let beta = if lo == beta0 { beta0 } else { bisect(g, lo, hi) };
        if alpha_r(beta) > peak_r {
            return None;
        }
        let (vx, vy) = (v * beta.cos(), v * beta.sin());
        // Front balance in δ: the axle's lateral force, with the drive force the longitudinal
        // balance asks for at that δ.
        let front = p.m * vx * omega * p.lr / l;
        let theta = (omega * p.lf + vy).atan2(vx);
        let fx_at =
            |delta: f64, ffy: f64| (ffy * delta.sin() - p.m * vy * omega) / (1.0 + delta.cos());
        let h = |delta: f64| {
            let ffy = pacejka(p.bf, p.cf, p.df, delta - theta);
            ffy * delta.cos() + fx_at(delta, ffy) * delta.sin() - front
        };
        let peak_f = peak_slip(p.bf, p.cf);
        let edge = std::f64::consts::FRAC_PI_2 - 1e-6;
        let (dlo, dhi) = ((theta - peak_f).max(-edge), (theta + peak_f).min(edge));
        if h(dhi) < 0.0 || h(dlo) > 0.0 {
            return None;
        }
        let delta = bisect(h, dlo, dhi);
        let ffy = pacejka(p.bf, p.cf, p.df, delta - theta);
        let fx = fx_at(delta, ffy);
        let d = (fx + p.cm3 + p.cm4 * vx * vx) / (p.cm1 - p.cm2 * vx);
        Some(Corner {
            beta: sign * beta,
            delta: sign * delta,
            d,
            vx,
            vy: sign * vy,
            omega: sign * omega,
        })
    }

    /// Why speed `v` on curvature `kappa` is beyond the car, or none if it is within.
    pub fn beyond(&self, v: f64, kappa: f64) -> Option<Binding> {
        match self.steady(v, kappa) {
            None => Some(Binding::Grip),
            Some(c) if c.delta.abs() > self.max_steer => Some(Binding::Lock),
            Some(c) if c.d > 1.0 => Some(Binding::Drive),
            Some(_) => None,
        }
    }

    /// The speed limit on curvature `kappa` and what sets it; 0 when even walking pace is
    /// beyond the lock (or the grip).
    pub fn v_max(&self, kappa: f64) -> (f64, Binding) {
        let top = self.p.top_speed();
        if kappa.abs() < 1e-12 {
            return (top, Binding::Drive);
        }
        let mut lo = 1e-6 * top;
        if let Some(b) = self.beyond(lo, kappa) {
            return (0.0, b);
        }
        let mut hi = top;
        let mut why = self.beyond(hi, kappa).unwrap_or(Binding::Drive);
        // Bisection on the speed to a relative 1e-12 of the top speed.
        while hi - lo > 1e-12 * top {
            let mid = 0.5 * (lo + hi);
            match self.beyond(mid, kappa) {
                None => lo = mid,
                Some(b) => {
                    hi = mid;
                    why = b;
                }
            }
        }
        (lo, why)
    }

    /// The duty's lever on `v̇x` at a steady state: `(Cm1 − Cm2 vx)(1 + cos δ)/m`.
    fn lever(&self, c: &Corner) -> f64 {
        (self.p.cm1 - self.p.cm2 * c.vx) * (1.0 + c.delta.cos()) / self.p.m
    }

    /// The acceleration at `d = 1` at speed `v` on curvature `kappa` (0 past the limit).
    pub fn accel(&self, v: f64, kappa: f64) -> f64 {
        match self.steady(v.max(1e-9), kappa) {
            Some(c) if c.d < 1.0 => self.lever(&c) * (1.0 - c.d),
            _ => 0.0,
        }
    }

    /// The deceleration at `d = 0` (coasting: the paper's duty is in [0, 1]) at speed `v` on
    /// curvature `kappa`; past the limit, the straight line's (drag and rolling resistance).
    pub fn brake(&self, v: f64, kappa: f64) -> f64 {
        let p = &self.p;
        match self.steady(v.max(1e-9), kappa) {
            Some(c) => self.lever(&c) * c.d.max(0.0),
            None => 2.0 * (p.cm3 + p.cm4 * v * v) / p.m,
        }
    }
}
