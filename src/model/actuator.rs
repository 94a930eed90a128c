//! The car's actuators between the command and the tyres: a steering servo with dead time and
//! a first-order lag, and a motor whose duty follows its command through a first-order lag.
//!
//! A real 1:10 car's servo starts to move some 40 ms after a command and then approaches it
//! with a time constant of about 0.12 s. The plant ([`super::Plant::advance_lagged`]) asks
//! [`Actuators::substep`] for the applied input at each RK4 stage of a substep:
//! - dead time: the steering command enters a delay line of whole substeps (the dead time
//!   rounded to the substep, about 1 ms), so it need not be a multiple of Ts;
//! - lag: the applied value follows the (delayed) command held over the substep exactly,
//!   `y(t + θh) = c + (y(t) − c) e^{−θh/τ}`, so a step reaches 63.2 % after τ whatever h is.
//!
//! With every setting zero the world does not build actuators at all and the plant holds the
//! command over the tick as before, bit for bit.

use std::collections::VecDeque;

use super::Input;

/// How the actuators lag the commands (s); all zero (the default): they do not.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct ActuatorLags {
    /// Time from a steering command to the servo's first response.
    pub steering_dead_time_s: f64,
    /// Time constant of the servo's first-order response to the delayed command.
    pub steering_tau_s: f64,
    /// Time constant of the duty's first-order response to its command.
    pub motor_tau_s: f64,
}

impl ActuatorLags {
    /// Longest dead time accepted (s): beyond it no controller at 30 Hz is meant to cope.
    pub const MAX_DEAD_TIME_S: f64 = 0.5;
    /// Longest time constant accepted (s).
    pub const MAX_TAU_S: f64 = 2.0;

    /// Whether every setting is zero: the commands reach the tyres at once.
    pub fn is_none(&self) -> bool {
        self.steering_dead_time_s == 0.0 && self.steering_tau_s == 0.0 && self.motor_tau_s == 0.0
    }

    /// Checks every setting: finite, >= 0, within its bound; names the first that is not.
    pub fn validate(&self) -> Result<(), (&'static str, String)> {
        for (name, v, max) in [
            ("steering_dead_time_s", self.steering_dead_time_s, Self::MAX_DEAD_TIME_S),
            ("steering_tau_s", self.steering_tau_s, Self::MAX_TAU_S),
            ("motor_tau_s", self.motor_tau_s, Self::MAX_TAU_S),
        ] {
            if !(v.is_finite() && (0.0..=max).contains(&v)) {
                return Err((
                    name,
                    format!("must be a finite number of seconds in [0, {max}] (got {v})"),
                ));
            }
        }
        Ok(())
    }
}

/// One car's actuator state: the steering commands still in the delay line and the applied
/// `[d, δ]`. Starts at rest: applied input zero, the delay line full of zero commands.
#[derive(Debug, Clone, PartialEq)]
pub struct Actuators {
    lags: ActuatorLags,
    /// The substep the delay line counts in (s).
    h: f64,
    /// Steering commands of the last `len` substeps, oldest first.
    line: VecDeque<f64>,
    /// The applied `[d, δ]` at the end of the last substep.
    applied: Input,
}

impl Actuators {
    /// Actuators that count the dead time in substeps of `h` seconds.
    pub fn new(lags: ActuatorLags, h: f64) -> Self {
        let len = (lags.steering_dead_time_s / h).round() as usize;
        Self { lags, h, line: std::iter::repeat_n(0.0, len).collect(), applied: [0.0, 0.0] }
    }

    pub fn lags(&self) -> &ActuatorLags {
        &self.lags
    }

    /// The substep length the dead time is counted in (s).
    pub fn substep_s(&self) -> f64 {
        self.h
    }

    /// The dead time as applied: whole substeps (s).
    pub fn dead_time_applied_s(&self) -> f64 {
        self.line.len() as f64 * self.h
    }

    /// The `[d, δ]` the tyres see now.
    pub fn applied(&self) -> Input {
        self.applied
    }

    /// One substep of `h` seconds under the command `u` (duty already in [0, 1]): the applied
    /// input at the substep's start, middle and end (the RK4 stages' times); the state moves
    /// to the end.
    pub fn substep(&mut self, u: &Input, h: f64) -> [Input; 3] {
        let delta_cmd = match self.line.pop_front() {
            Some(old) => {
                self.line.push_back(u[1]);
                old
            }
            None => u[1],
        };
        let d = follow(self.applied[0], u[0], self.lags.motor_tau_s, h);
        let delta = follow(self.applied[1], delta_cmd, self.lags.steering_tau_s, h);
        let stages = [0, 1, 2].map(|i| [d[i], delta[i]]);
        self.applied = stages[2];
        stages
    }
}

/// A first-order lag from `y0` towards `c` held over `h`, at `θ = 0, 1/2, 1` of it; with
/// `tau = 0` the command itself.
fn follow(y0: f64, c: f64, tau: f64, h: f64) -> [f64; 3] {
    if tau == 0.0 {
        return [c; 3];
    }
    let half = (-0.5 * h / tau).exp();
    [y0, c + (y0 - c) * half, c + (y0 - c) * half * half]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn zero_lags_are_none_and_bounds_name_the_field() {
        assert!(ActuatorLags::default().is_none());
        let lags = ActuatorLags { steering_tau_s: 0.12, ..Default::default() };
        assert!(!lags.is_none());
        lags.validate().unwrap();
        for (lags, field) in [
            (ActuatorLags { steering_dead_time_s: 0.6, ..lags }, "steering_dead_time_s"),
            (ActuatorLags { steering_tau_s: -0.1, ..lags }, "steering_tau_s"),
            (ActuatorLags { motor_tau_s: f64::NAN, ..lags }, "motor_tau_s"),
            (ActuatorLags { motor_tau_s: 2.5, ..lags }, "motor_tau_s"),
        ] {
            assert_eq!(lags.validate().unwrap_err().0, field);
        }
    }

    #[test]
    fn the_lag_follows_the_exact_exponential_at_every_stage() {
        let lags = ActuatorLags { steering_tau_s: 0.1, motor_tau_s: 0.2, ..Default::default() };
        let mut a = Actuators::new(lags, 1e-3);
        let s = a.substep(&[1.0, 0.5], 1e-3);
        assert_eq!(s[0], [0.0, 0.0]);
        assert!((s[1][1] - 0.5 * (1.0 - (-0.005f64).exp())).abs() < 1e-15);
        assert!((s[2][0] - (1.0 - (-0.005f64).exp())).abs() < 1e-15);
        assert_eq!(a.applied(), s[2]);
    }
}
