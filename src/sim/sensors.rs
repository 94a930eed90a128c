//! What the cars' sensors report: the true state plus seeded Gaussian measurement noise, and,
//! for a car that carries one, a lidar ([`crate::sim::lidar`]).
//!
//! The noise of a sample is a pure function of the race seed, the tick, the car's index and the
//! state component ([`crate::stats::hash_normal`]), so a race with noise is as reproducible as
//! one without, networked or in process, and a recorder can say exactly what a car's agent was
//! told. All cars are seen through the same sensors: an agent sees its own car and the others
//! with the same noisy measurement (think of one motion-capture system over the track).
//!
//! Without a `[sensors]` table a scenario has no noise: the paper's simulation hands its
//! controller the true state, and the paper's scenarios keep doing so. `[sensors.lidar]` gives
//! every car a lidar (a car's `lidar = false` leaves it without); the race scans for those cars
//! only.

use serde::{Deserialize, Serialize};

use super::lidar::LidarSpec;
use crate::model::{State, NX, OMEGA, PHI, PX, PY, VX, VY};
use crate::stats::hash_normal;

/// The `[sensors]` table: standard deviations of the measurement noise, per state component,
/// and the lidar the cars carry.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Sensors {
    /// `px` and `py` (m).
    pub position_m: f64,
    /// `phi` (rad).
    pub heading_rad: f64,
    /// `vx` (m/s).
    pub vx: f64,
    /// `vy` (m/s).
    pub vy: f64,
    /// `omega` (rad/s).
    pub omega: f64,
    /// Constant offsets added to each measurement (`[sensors.bias]`: a miscalibrated wheel
    /// encoder, a gyro's bias).
    pub bias: Bias,
    /// The measured state is updated every this many ticks and held between (1: every tick).
    pub every: u32,
    /// Position and heading are dead-reckoned from the measured `vx`, `vy` and `omega`
    /// (wheel odometry and a gyro), from the true starting pose, instead of measured: they
    /// drift ([`super::odometry`]).
    pub odometry: bool,
    /// The lidar of every car (`[sensors.lidar]`), unless a car says `lidar = false`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub lidar: Option<LidarSpec>,
}

impl Default for Sensors {
    fn default() -> Self {
        Sensors::OFF
    }
}

impl Sensors {
    /// No noise: measurements are the true state.
    pub const OFF: Sensors = Sensors {
        position_m: 0.0,
        heading_rad: 0.0,
        vx: 0.0,
        vy: 0.0,
        omega: 0.0,
        bias: Bias::ZERO,
        every: 1,
        odometry: false,
        lidar: None,
    };

    /// A motion-capture system with a state estimator on a 1:10 car: 2 mm, 3 mrad, 1 cm/s,
    /// 5 mm/s, 10 mrad/s. What the system-identification scenario uses.
    pub const MOCAP: Sensors = Sensors {
        position_m: 0.002,
        heading_rad: 0.003,
        vx: 0.01,
        vy: 0.005,
        omega: 0.01,
        bias: Bias::ZERO,
        every: 1,
        odometry: false,
        lidar: None,
    };

    /// No noise and no bias on the states (whatever the lidar's).
    pub fn is_off(&self) -> bool {
        self.sigmas().iter().chain(&self.bias.offsets()).all(|&s| s == 0.0)
    }

    /// The told state is the measurement of every tick: no hold, no dead reckoning.
    pub fn is_direct(&self) -> bool {
        self.every == 1 && !self.odometry
    }

    /// Per state component, in state order.
    pub fn sigmas(&self) -> [f64; NX] {
        let mut s = [0.0; NX];
        (s[PX], s[PY], s[PHI]) = (self.position_m, self.position_m, self.heading_rad);
        (s[VX], s[VY], s[OMEGA]) = (self.vx, self.vy, self.omega);
        s
    }

    /// Every standard deviation finite and ≥ 0, the lidar's spec valid; names the first field
    /// that is not (the lidar's as `lidar.<field>`).
    pub fn validate(&self) -> Result<(), (Vec<&'static str>, String)> {
        let fields = [
            ("position_m", self.position_m),
            ("heading_rad", self.heading_rad),
            ("vx", self.vx),
            ("vy", self.vy),
            ("omega", self.omega),
        ];
        for (field, v) in fields {
            if !v.is_finite() || v < 0.0 {
                let msg = format!("must be a finite standard deviation >= 0 (got {v})");
                return Err((vec![field], msg));
            }
        }
        for (field, v) in self.bias.named() {
            if !v.is_finite() {
                return Err((vec!["bias", field], format!("must be a finite offset (got {v})")));
            }
        }
        if self.every == 0 {
            return Err((vec!["every"], "must be at least 1 (a measurement every tick)".into()));
        }
        match self.lidar.map(|l| l.validate()) {
            Some(Err((field, msg))) => Err((vec!["lidar", field], msg)),
            _ => Ok(()),
        }
    }

    /// What the sensors report at `tick` for car number `car` whose true state is `x`.
    pub fn measure(&self, seed: u64, tick: u64, car: usize, x: &State) -> State {
        if self.is_off() {
            return *x;
        }
        let (sigmas, bias) = (self.sigmas(), self.bias.offsets());
        std::array::from_fn(|i| {
            let key = (car as u64) * NX as u64 + i as u64;
            let m = x[i] + sigmas[i] * hash_normal(seed, tick, key);
            // Added only when set, so that an unbiased measurement is the old one to the bit.
            if bias[i] == 0.0 {
                m
            } else {
                m + bias[i]
            }
        })
    }
}

/// Constant measurement offsets, per state component (`[sensors.bias]`).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Bias {
    /// Both `px` and `py` (m).
    pub position_m: f64,
    /// `phi` (rad).
    pub heading_rad: f64,
    /// `vx` (m/s).
    pub vx: f64,
    /// `vy` (m/s).
    pub vy: f64,
    /// `omega` (rad/s).
    pub omega: f64,
}

impl Bias {
    pub const ZERO: Bias = Bias { position_m: 0.0, heading_rad: 0.0, vx: 0.0, vy: 0.0, omega: 0.0 };

    fn named(&self) -> [(&'static str, f64); 5] {
        [
            ("position_m", self.position_m),
            ("heading_rad", self.heading_rad),
            ("vx", self.vx),
            ("vy", self.vy),
            ("omega", self.omega),
        ]
    }

    /// Per state component, in state order.
    pub fn offsets(&self) -> [f64; NX] {
        let mut b = [0.0; NX];
        (b[PX], b[PY], b[PHI]) = (self.position_m, self.position_m, self.heading_rad);
        (b[VX], b[VY], b[OMEGA]) = (self.vx, self.vy, self.omega);
        b
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn off_is_the_truth_and_noise_has_its_sigma() {
        let x = [1.0, 2.0, 0.5, 3.0, 0.1, 0.2];
        assert_eq!(Sensors::OFF.measure(1, 7, 0, &x), x);
        let n = Sensors::MOCAP;
        let samples: Vec<State> = (0..4000).map(|k| n.measure(1, k, 2, &x)).collect();
        for (i, sigma) in n.sigmas().into_iter().enumerate() {
            let e: Vec<f64> = samples.iter().map(|m| m[i] - x[i]).collect();
            let rms = (e.iter().map(|v| v * v).sum::<f64>() / e.len() as f64).sqrt();
            assert!((rms / sigma - 1.0).abs() < 0.06, "component {i}: rms {rms} vs {sigma}");
        }
        // Pure: same key, same noise; another car or tick, another draw.
        assert_eq!(n.measure(1, 7, 2, &x), n.measure(1, 7, 2, &x));
        assert_ne!(n.measure(1, 7, 2, &x), n.measure(1, 7, 3, &x));
        assert_ne!(n.measure(1, 7, 2, &x), n.measure(1, 8, 2, &x));
    }

    #[test]
    fn validation_names_the_field() {
        let bad = Sensors { vy: -0.1, ..Sensors::OFF };
        assert_eq!(bad.validate().unwrap_err().0, ["vy"]);
        let lidar = Some(LidarSpec { every: 0, ..LidarSpec::default() });
        assert_eq!(Sensors { lidar, ..Sensors::OFF }.validate().unwrap_err().0, ["lidar", "every"]);
        assert!(Sensors { omega: f64::NAN, ..Sensors::OFF }.validate().is_err());
        assert!(Sensors::MOCAP.validate().is_ok());
    }
}
