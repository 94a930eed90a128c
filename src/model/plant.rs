//! The simulated car: eq. (4) by RK4 in substeps, safe at standstill.

use serde::{Deserialize, Serialize};

use super::actuator::{ActuatorLags, Actuators};
use super::*;

/// How the plant behaves near standstill, where eq. (2) is singular and eq. (3) would drive a
/// stopped car backwards.
///
/// - Below `v_kinematic` the lateral dynamics blend (smoothstep over `[v_kinematic,
///   v_dynamic]`) into the kinematic bicycle: `vy` and `omega` relax with time constant `tau`
///   to `omega = vx tan(delta)/(lf+lr)`, `vy = lr omega`, and the tyre forces fade out.
/// - The rolling resistance `Cm3` ramps in linearly over `[0, v_rolling]`, so it never pushes
///   a stopped car.
/// - `vx >= 0` after every substep while the duty is `d >= 0`, the range of eq. (3).
/// - A reverse gear beyond the paper's model, for getting a car out of a wall (see
///   [`Plant::REVERSE_MPS`]): a substep whose duty is negative is the kinematic bicycle below
///   `v_kinematic` (forward or backward), with the drive `(Cm1 − Cm2 |vx|) d`, rolling
///   resistance and drag opposing the motion either way, and `vx >= −REVERSE_MPS`. The
///   paper's controllers never command it; every substep with `d >= 0` is as before, bit for
///   bit.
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
    /// The actuators' dead time and lags; none by default. [`Plant::advance`] ignores them
    /// (it holds its input): a caller that keeps [`Actuators`] per car, as the race world
    /// does, steps through [`Plant::advance_lagged`].
    pub lags: ActuatorLags,
}

impl Plant {
    /// Below this speed (m/s) a car whose drive force does not exceed `Cm3` is at rest.
    pub const V_REST: f64 = 1e-3;
    /// The reverse gear's top speed (m/s): a walking pace, enough to back out of a wall.
    pub const REVERSE_MPS: f64 = 1.0;

    pub fn new(params: VehicleParams) -> Self {
        Self {
            params,
            substep: 1e-3,
            low_speed: LowSpeed::default(),
            lags: ActuatorLags::default(),
        }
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
        let omega_kin = vx * u[1].tan() / (p.lf + p.lr);
        let kinematic = self.kinematic(x, omega_kin, f.fx, (f.sphi, f.cphi, f.cd));
        std::array::from_fn(|i| w * dynamic[i] + (1.0 - w) * kinematic[i])
    }

    /// Advances the state by `dt` seconds holding `u`, in RK4 substeps no longer than
    /// `self.substep`. Inputs are clamped to their physical range first.
    pub fn advance(&self, x: &State, u: &Input, dt: f64) -> State {
        let u = [u[0].clamp(-1.0, 1.0), u[1]];
        let (n, h) = self.substeps(dt);
        let mut x = *x;
        for _ in 0..n {
            x = self.substep_with(&x, &[u, u, u], h);
        }
        x
    }

    /// The substeps of an advance by `dt`: how many, and how long (s).
    pub fn substeps(&self, dt: f64) -> (usize, f64) {
        let n = (dt / self.substep).ceil().max(1.0) as usize;
        (n, dt / n as f64)
    }

    /// Fresh actuators for a car advanced by `dt` at a time, or none when [`Plant::lags`] are
    /// all zero (then [`Plant::advance`] is the whole story).
    pub fn actuators(&self, dt: f64) -> Option<Actuators> {
        (!self.lags.is_none()).then(|| Actuators::new(self.lags, self.substeps(dt).1))
    }

    /// [`Plant::advance`] with the command `u` passing through the car's actuators first:
    /// their dead time and lags decide the input of every RK4 stage. `dt` is a whole number
    /// of the actuators' substeps (the `dt` they were made for, or one substep).
    pub fn advance_lagged(&self, x: &State, u: &Input, dt: f64, act: &mut Actuators) -> State {
        let u = [u[0].clamp(-1.0, 1.0), u[1]];
        let n = (dt / act.substep_s()).round().max(1.0) as usize;
        let h = dt / n as f64;
        let mut x = *x;
        for _ in 0..n {
            x = self.substep_with(&x, &act.substep(&u, h), h);
        }
        x
    }

    /// One RK4 substep of `h` with the inputs at its start, middle and end (`us`), then the
    /// plant's floor on `vx` and its static friction (judged at the end's input).
    #[inline]
    fn substep_with(&self, x: &State, us: &[Input; 3], h: f64) -> State {
        if us.iter().any(|u| u[0] < 0.0) {
            return self.reverse_substep(x, us, h);
        }
        let mut x = rk4(x, us, h, |x, u| self.derivative(x, u));
        x[VX] = x[VX].max(0.0);
        self.settle(&mut x, us[2][0]);
        x
    }

    /// Static friction: a car at (near) rest, either way, whose drive `(Cm1 − Cm2 |vx|) d`
    /// cannot beat rolling resistance stays at rest, exactly.
    #[inline]
    fn settle(&self, x: &mut State, d: f64) {
        let p = &self.params;
        let drive = ((p.cm1 - p.cm2 * x[VX].abs()) * d).abs();
        if x[VX].abs() < Self::V_REST && drive <= p.cm3 {
            x[VX] = 0.0;
            x[VY] = 0.0;
            x[OMEGA] = 0.0;
        }
    }

    /// The kinematic bicycle's derivative at `x`, yaw rate `omega_kin` (`vx tan δ / (lf +
    /// lr)`), drive `fx` and `(sin φ, cos φ, cos δ)`: `vy` and `ω` relax in `tau` to their
    /// kinematic values, the drive acts at both axles.
    #[inline]
    fn kinematic(
        &self,
        x: &State,
        omega_kin: f64,
        fx: f64,
        (sphi, cphi, cd): (f64, f64, f64),
    ) -> State {
        let (p, ls) = (&self.params, &self.low_speed);
        [
            x[VX] * cphi - x[VY] * sphi,
            x[VX] * sphi + x[VY] * cphi,
            x[OMEGA],
            (fx * (1.0 + cd)) / p.m,
            (p.lr * omega_kin - x[VY]) / ls.tau,
            (omega_kin - x[OMEGA]) / ls.tau,
        ]
    }
}

impl Plant {
    /// [`Plant::substep_with`] for a substep with a negative duty in it: RK4 on
    /// [`Plant::reverse_derivative`], `vx >= −REVERSE_MPS`, and static friction either way.
    fn reverse_substep(&self, x: &State, us: &[Input; 3], h: f64) -> State {
        let mut x = rk4(x, us, h, |x, u| self.reverse_derivative(x, u));
        x[VX] = x[VX].max(-Self::REVERSE_MPS);
        self.settle(&mut x, us[2][0]);
        x
    }

    /// The derivative of a reverse substep: [`Plant::derivative`] above `v_kinematic`
    /// (braking from speed: eq. (3) with `d < 0`), the kinematic bicycle below it, its drive,
    /// rolling resistance (ramped in over `v_rolling`) and drag opposing the motion.
    fn reverse_derivative(&self, x: &State, u: &Input) -> State {
        let (p, ls) = (&self.params, &self.low_speed);
        let vx = x[VX];
        if vx > ls.v_kinematic {
            return self.derivative(x, u);
        }
        let rolling = p.cm3 * (vx.abs() / ls.v_rolling).min(1.0) * vx.signum();
        let fx = (p.cm1 - p.cm2 * vx.abs()) * u[0] - rolling - p.cm4 * vx * vx.abs();
        let (sphi, cphi) = x[PHI].sin_cos();
        let (_, cd) = small_sin_cos(u[1]);
        let omega_kin = vx * u[1].tan() / (p.lf + p.lr);
        self.kinematic(x, omega_kin, fx, (sphi, cphi, cd))
    }
}

/// One classical RK4 step of `h` for the derivative `f`, with the inputs at the step's start,
/// middle and end (`us`).
#[inline(always)]
fn rk4(x: &State, us: &[Input; 3], h: f64, f: impl Fn(&State, &Input) -> State) -> State {
    let [u0, um, u1] = us;
    let k1 = f(x, u0);
    let k2 = f(&axpy(x, 0.5 * h, &k1), um);
    let k3 = f(&axpy(x, 0.5 * h, &k2), um);
    let k4 = f(&axpy(x, h, &k3), u1);
    let mut x = *x;
    for i in 0..NX {
        x[i] += h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
    }
    x
}

#[inline]
fn axpy(x: &State, a: f64, y: &State) -> State {
    std::array::from_fn(|i| x[i] + a * y[i])
}
