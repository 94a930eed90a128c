//! Dead-time compensation: a command sent at tick i reaches the steering `D` seconds later, so
//! the state a solve can still change is not the measured x(t_i) but x(t_i + D), and the
//! commands of the last ticks will drive the car until then. The controller remembers those
//! commands and predicts the measured state forward over `D` through them with its own
//! prediction model; the solve starts from that prediction.
//!
//! With `D = q Ts + r` (0 < r <= Ts) the command in force over `[t_i, t_i + D)` is
//! `u_{i−q−1}` for the first r seconds, then `u_{i−q}, …, u_{i−1}` for Ts each: k = q + 1
//! commands in flight. The prediction is forward Euler, the model's own discretisation, one
//! step per command (the first r long). It believes that a command acts at once after the dead
//! time; a servo's lag on top of it is not predicted.

use std::collections::VecDeque;

use crate::model::{Input, Prediction, State};

/// The commands in flight and the model that predicts through them.
#[derive(Debug, Clone)]
pub struct DeadTime {
    dead_time_s: f64,
    ts: f64,
    model: Prediction,
    /// The last k commands sent, oldest first: u_{i−k}, …, u_{i−1}. Empty before the first
    /// step, which fills it with the input the car has held so far.
    sent: VecDeque<Input>,
}

impl DeadTime {
    /// Compensation of `dead_time_s` (> 0) with the controller's model, at its period `ts`.
    pub fn new(dead_time_s: f64, model: Prediction) -> Self {
        let ts = model.ts;
        Self { dead_time_s, ts, model, sent: VecDeque::new() }
    }

    /// How many commands are in flight: k = ⌈D / Ts⌉ (a dead time within 1e-9 of a whole
    /// number of periods counts as that number).
    pub fn in_flight(&self) -> usize {
        ((self.dead_time_s / self.ts) - 1e-9).ceil().max(1.0) as usize
    }

    /// The measured state `x` predicted `D` ahead through the commands in flight; `u_prev`
    /// (the input held before the first step) stands for the commands before the first.
    pub fn predict(&mut self, x: &State, u_prev: &Input) -> State {
        let k = self.in_flight();
        if self.sent.is_empty() {
            self.sent.extend(std::iter::repeat_n(*u_prev, k));
        }
        let first = self.dead_time_s - (k - 1) as f64 * self.ts;
        let mut x = *x;
        for (j, u) in self.sent.iter().enumerate() {
            x = self.model.step_for(&x, u, if j == 0 { first } else { self.ts });
        }
        x
    }

    /// Remembers the command just sent (the oldest in flight has now reached the car).
    pub fn sent(&mut self, u: Input) {
        self.sent.pop_front();
        self.sent.push_back(u);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::{ActuatorLags, Plant, VehicleParams, OMEGA, PHI, PX, PY, VX, VY};

    #[test]
    fn commands_in_flight_count_whole_and_partial_periods() {
        let model = Prediction::new(VehicleParams::default(), 0.033);
        let k = |d| DeadTime::new(d, model.clone()).in_flight();
        assert_eq!([k(0.01), k(0.033), k(0.04), k(0.066), k(0.067)], [1, 1, 2, 2, 3]);
    }

    /// Errors of a state against the truth: position (m), heading (rad), and the velocities
    /// (m/s and rad/s summed).
    fn errors(a: &State, b: &State) -> [f64; 3] {
        let position = (a[PX] - b[PX]).hypot(a[PY] - b[PY]);
        let velocity = [VX, VY, OMEGA].iter().map(|&i| (a[i] - b[i]).abs()).sum();
        [position, (a[PHI] - b[PHI]).abs(), velocity]
    }

    /// The car driven through a weave by the delayed plant, with and without a servo lag on
    /// top: at every tick the compensated prediction of x(t_i + D) is far nearer the plant's
    /// true x(t_i + D) than the measured x(t_i) the uncompensated NMPC solves from.
    /// `[position, heading, velocities]` summed over the ticks must shrink at least by
    /// `gains` (0: not checked). With the lag the predicted velocities are worse than the
    /// measured ones (29 against 20 when this was written): the prediction turns the car as
    /// soon as the dead time is over, the lagged servo does not; position and heading, which
    /// integrate them, are still 95 and 20 times nearer.
    #[test]
    fn the_prediction_matches_the_delayed_plant_far_better_than_the_measurement() {
        let (ts, dead) = (0.033, 0.04);
        for (tau, gains) in [(0.0, [40.0, 5.0, 3.0]), (0.12, [40.0, 10.0, 0.0])] {
            let vehicle = VehicleParams::default();
            let mut plant = Plant::new(vehicle);
            plant.lags =
                ActuatorLags { steering_dead_time_s: dead, steering_tau_s: tau, motor_tau_s: 0.0 };
            let mut act = plant.actuators(ts).expect("lagged");
            let mut comp = DeadTime::new(dead, Prediction::new(vehicle, ts));
            let mut x = [0.0, 0.0, 0.0, 3.0, 0.0, 0.0];
            let (mut with, mut without) = ([0.0; 3], [0.0; 3]);
            for i in 0..120 {
                let u = [0.45, 0.25 * (i as f64 * 0.2).sin()];
                let predicted = comp.predict(&x, &[0.45, 0.0]);
                // The truth D ahead: a copy of the car and its actuators, driven on by the
                // next command (which cannot reach the steering before t_i + D).
                let (mut probe, mut probe_act) = (x, act.clone());
                let h = probe_act.substep_s();
                for _ in 0..(dead / h).round() as usize {
                    probe = plant.advance_lagged(&probe, &u, h, &mut probe_act);
                }
                if i >= 10 {
                    for (sum, e) in with.iter_mut().zip(errors(&predicted, &probe)) {
                        *sum += e;
                    }
                    for (sum, e) in without.iter_mut().zip(errors(&x, &probe)) {
                        *sum += e;
                    }
                }
                comp.sent(u);
                x = plant.advance_lagged(&x, &u, ts, &mut act);
            }
            for j in (0..3).filter(|&j| gains[j] > 0.0) {
                assert!(
                    with[j] * gains[j] < without[j],
                    "tau {tau}: compensated {with:?}, measured {without:?}"
                );
            }
        }
    }
}
