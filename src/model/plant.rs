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
    /// The actuators' dead time and lags; none by default. [`Plant::advance`] ignores them
    /// (it holds its input): a caller that keeps [`Actuators`] per car, as the race world
    /// does, steps through [`Plant::advance_lagged`].
    pub lags: ActuatorLags,
}

impl Plant {
    /// Below this speed (m/s) a car whose drive force does not exceed `Cm3` is at rest.
    pub const V_REST: f64 = 1e-3;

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
        let u = [u[0].clamp(0.0, 1.0), u[1]];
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
        let [u0, um, u1] = us;
        let k1 = self.derivative(x, u0);
        let k2 = self.derivative(&axpy(x, 0.5 * h, &k1), um);
        let k3 = self.derivative(&axpy(x, 0.5 * h, &k2), um);
        let k4 = self.derivative(&axpy(x, h, &k3), u1);
        let mut x = *x;
        for i in 0..NX {
            x[i] += h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
        }
        x[VX] = x[VX].max(0.0);
        // Static friction: a car at (near) rest whose drive cannot beat rolling
        // resistance stays at rest, exactly.
        let drive = (self.params.cm1 - self.params.cm2 * x[VX]) * u1[0];
        if x[VX] < Self::V_REST && drive <= self.params.cm3 {
            x[VX] = 0.0;
            x[VY] = 0.0;
            x[OMEGA] = 0.0;
        }
        x
    }
}

#[inline]
fn axpy(x: &State, a: f64, y: &State) -> State {
    std::array::from_fn(|i| x[i] + a * y[i])
}
