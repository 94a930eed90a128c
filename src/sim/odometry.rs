//! What a car's agent is told of the states, tick by tick, when the sensors are more than a
//! noisy snapshot: measurements at a rate (`[sensors] every = k`: updated every k ticks, held
//! between) and odometry (`odometry = true`: position and heading dead-reckoned from the
//! measured `vx`, `vy` and `omega`, as wheel encoders and a gyro give them, from the true
//! starting pose). Dead reckoning integrates the noise and the bias, so the told pose drifts
//! away from the truth, as a real car's does without a localisation.
//!
//! Pure and deterministic: the measurements are [`Sensors::measure`]'s, keyed by the seed, the
//! tick and the car, and the integration is a fixed sum, so a lockstep race repeats.

use super::sensors::Sensors;
use crate::model::{State, OMEGA, PHI, PX, PY, VX, VY};

/// One car's told state, kept from tick to tick.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Told {
    /// What the agent was told last.
    pub state: State,
    /// The tick of the last measurement.
    measured_at: u64,
}

impl Told {
    /// At the start (tick 0): the measurement, and for odometry the true pose (the car is
    /// put on its grid slot, and knows where).
    pub fn start(sensors: &Sensors, seed: u64, car: usize, x: &State) -> Told {
        let mut state = sensors.measure(seed, 0, car, x);
        if sensors.odometry {
            (state[PX], state[PY], state[PHI]) = (x[PX], x[PY], x[PHI]);
        }
        Told { state, measured_at: 0 }
    }

    /// The told state at `tick` (ticks of `ts` seconds) for true state `x`: unchanged between
    /// measurements; at a measurement the new one, its pose dead-reckoned for odometry over
    /// the time since the last, by the velocities measured then (forward Euler in the car's
    /// frame at the last heading, then the heading).
    pub fn next(
        &mut self,
        sensors: &Sensors,
        (seed, tick, car): (u64, u64, usize),
        x: &State,
        ts: f64,
    ) -> State {
        if sensors.is_direct() {
            self.state = sensors.measure(seed, tick, car, x);
            self.measured_at = tick;
            return self.state;
        }
        if tick % u64::from(sensors.every) != 0 {
            return self.state;
        }
        let m = sensors.measure(seed, tick, car, x);
        if sensors.odometry {
            let dt = (tick - self.measured_at) as f64 * ts;
            let old = self.state;
            let (s, c) = old[PHI].sin_cos();
            let (vx, vy) = (old[VX], old[VY]);
            self.state = [
                old[PX] + dt * (vx * c - vy * s),
                old[PY] + dt * (vx * s + vy * c),
                old[PHI] + dt * old[OMEGA],
                m[VX],
                m[VY],
                m[OMEGA],
            ];
        } else {
            self.state = m;
        }
        self.measured_at = tick;
        self.state
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sim::sensors::Bias;

    /// A car on a circle: radius 2 m at 1 m/s, so omega = 0.5 rad/s.
    fn circle(t: f64) -> State {
        let a = 0.5 * t;
        [2.0 * a.sin(), 2.0 * (1.0 - a.cos()), a, 1.0, 0.0, 0.5]
    }

    #[test]
    fn a_rate_holds_the_measurement_between_updates() {
        let s = Sensors { every: 3, ..Sensors::OFF };
        let mut told = Told::start(&s, 1, 0, &circle(0.0));
        let got: Vec<f64> =
            (1..7).map(|k| told.next(&s, (1, k, 0), &circle(k as f64 * 0.1), 0.1)[PX]).collect();
        assert_eq!(got[0], 0.0);
        assert_eq!(got[1], 0.0);
        assert_eq!(got[2], circle(3.0 * 0.1)[PX]);
        assert_eq!(got[3], got[2]);
        assert_eq!(got[5], circle(6.0 * 0.1)[PX]);
    }

    #[test]
    fn odometry_drifts_with_the_gyro_s_bias_and_tracks_without_it() {
        let ts = 0.01;
        let run = |s: &Sensors| {
            let mut told = Told::start(s, 1, 0, &circle(0.0));
            for k in 1..=1000 {
                told.next(s, (1, k, 0), &circle(k as f64 * ts), ts);
            }
            told.state
        };
        let truth = circle(10.0);
        // Unbiased: the dead-reckoned pose follows the circle within Euler's error.
        let exact = run(&Sensors { odometry: true, ..Sensors::OFF });
        assert!((exact[PX] - truth[PX]).hypot(exact[PY] - truth[PY]) < 0.01, "{exact:?}");
        assert!((exact[PHI] - truth[PHI]).abs() < 1e-9);
        // A gyro bias of 0.01 rad/s: the heading is off by 0.1 rad after 10 s, and the
        // position by 0.23 m (the integral of the rotated velocity error; 6 mm unbiased).
        let bias = Bias { omega: 0.01, ..Bias::ZERO };
        let drift = run(&Sensors { odometry: true, bias, ..Sensors::OFF });
        assert!((drift[PHI] - truth[PHI] - 0.1).abs() < 1e-9, "{}", drift[PHI] - truth[PHI]);
        let off = (drift[PX] - truth[PX]).hypot(drift[PY] - truth[PY]);
        assert!((off - 0.2336).abs() < 0.002, "{off}");
        // The velocities themselves are measured, not integrated: bias and all.
        assert!((drift[OMEGA] - 0.51).abs() < 1e-12);
    }

    #[test]
    fn direct_sensors_are_the_pure_measurement() {
        let s = Sensors::MOCAP;
        let mut told = Told::start(&s, 5, 2, &circle(0.0));
        for k in 1..5 {
            let x = circle(k as f64 * 0.033);
            assert_eq!(told.next(&s, (5, k, 2), &x, 0.033), s.measure(5, k, 2, &x));
        }
    }
}
