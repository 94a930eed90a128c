//! NMPC tuning: the numbers of the paper's Table II and the solver settings, with two presets.
//!
//! - [`Preset::Paper`]: what the authors ran (their released code): one ALM outer iteration at
//!   penalty 1, tolerance 1e-4, `|Δd| <= 0.5` and `|Δδ| <= 0.025` per step, `vx ∈ [1, 5]`, and
//!   a slip-balance term `(α_f − α_r)²` of weight 1. The constraints stay soft.
//! - [`Preset::Strict`]: problem (7) as the paper writes it, with its constraints enforced:
//!   up to 6 outer iterations of at most 50 PANOC iterations, initial penalty 100 (×10 per
//!   outer iteration, so at most 1e7), constraint tolerance 1e-3, `vx ∈ [0, 5]`, no rate limits (Q2 still
//!   weighs the rates), multipliers warm-started. The 50-iteration cap keeps the worst steps
//!   short: the slow ones are those where a large penalty makes PANOC crawl, and the next
//!   outer iteration (with updated multipliers) does better than more inner ones. With 10
//!   outer iterations the penalty reached 1e11 on hard steps and the ill-conditioned solves
//!   sent a car from an offset grid slot into track 3's second obstacle.

use serde::{Deserialize, Serialize};

use crate::model::Prediction;

/// Which preset a tuning starts from; named in every result.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Preset {
    Paper,
    Strict,
}

impl Preset {
    pub fn name(self) -> &'static str {
        match self {
            Preset::Paper => "paper",
            Preset::Strict => "strict",
        }
    }
}

/// Every number the NMPC uses besides the vehicle model and `Ts` (which the race clock owns).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct NmpcTuning {
    pub preset: Preset,
    /// Prediction horizon N (steps).
    pub n: usize,
    /// Look-ahead P of the reference generator (centre-line samples).
    pub lookahead: usize,
    /// Q1: weight of the terminal position error `‖p_N − p_d‖²`.
    pub q1: [f64; 2],
    /// Q2: weight of the input rate `‖u_k − u_{k−1}‖²` (d, δ).
    pub q2: [f64; 2],
    /// Weight of the slip-balance term `Σ (α_f − α_r)²` (0 disables it).
    pub slip_weight: f64,
    /// R_c: the car's radius; the corridor radius is the track half-width minus R_c.
    pub r_c: f64,
    /// Γ_j = R_j + gamma_margin: the clearance kept from obstacle j's centre.
    pub gamma_margin: f64,
    /// Input box μ: `[d_min, δ_min]`, `[d_max, δ_max]`.
    pub u_min: [f64; 2],
    pub u_max: [f64; 2],
    /// Per-step input-rate limits `|u_k − u_{k−1}| <= du_max` (none if absent).
    pub du_max: Option<[f64; 2]>,
    /// State bounds γ on vx.
    pub vx_min: f64,
    pub vx_max: f64,
    /// Floor on vx in the prediction model's slip angles (m/s); see
    /// [`Prediction::DEFAULT_VX_FLOOR`] for why it is 2 m/s.
    pub vx_floor: f64,
    /// How many obstacles (the nearest to the predicted path) enter one solve.
    pub max_obstacles: usize,
    /// How many other cars (the nearest along the track, ahead or just behind) enter one
    /// solve as moving obstacles; 0 (the presets': the paper's controller knows only static
    /// obstacles) turns opponent awareness off.
    pub max_opponents: usize,
    /// Clearance between the two cars' circles R_c (m): Γ = 2·R_c + opponent_margin.
    pub opponent_margin: f64,
    /// ALM/penalty settings of OpEn.
    pub max_outer_iterations: usize,
    pub max_inner_iterations: usize,
    pub initial_penalty: f64,
    pub penalty_update_factor: f64,
    /// ε: inner (PANOC) tolerance at the last outer iteration.
    pub tolerance: f64,
    /// Initial inner tolerance (the inner tolerance shrinks towards `tolerance`).
    pub initial_tolerance: f64,
    /// δ: constraint tolerance of the outer loop.
    pub constraint_tolerance: f64,
    pub lbfgs_memory: usize,
    /// Start each solve from the previous solve's multipliers, shifted by one stage (the
    /// authors started from zero).
    pub warm_start_multipliers: bool,
    /// Wall-clock budget of one solve (s). Absent by default: in lockstep nothing that decides a
    /// command may depend on the wall clock, so the iteration limits above bound the solve.
    pub time_budget_s: Option<f64>,
}

impl NmpcTuning {
    pub fn preset(preset: Preset) -> Self {
        let paper = Self {
            preset,
            n: 50,
            lookahead: 90,
            q1: [10.0, 10.0],
            q2: [10.0, 10.0],
            slip_weight: 1.0,
            r_c: 0.24,
            gamma_margin: 0.5,
            u_min: [0.0, -std::f64::consts::FRAC_PI_6],
            u_max: [1.0, std::f64::consts::FRAC_PI_6],
            du_max: Some([0.5, 0.025]),
            vx_min: 1.0,
            vx_max: 5.0,
            vx_floor: Prediction::DEFAULT_VX_FLOOR,
            max_obstacles: 4,
            max_opponents: 0,
            opponent_margin: 0.15,
            max_outer_iterations: 1,
            max_inner_iterations: 500,
            initial_penalty: 1.0,
            penalty_update_factor: 5.0,
            tolerance: 1e-4,
            initial_tolerance: 1e-4,
            constraint_tolerance: 1e-4,
            lbfgs_memory: 10,
            warm_start_multipliers: false,
            time_budget_s: None,
        };
        match preset {
            Preset::Paper => paper,
            Preset::Strict => Self {
                preset,
                vx_min: 0.0,
                max_outer_iterations: 6,
                max_inner_iterations: 50,
                initial_penalty: 100.0,
                penalty_update_factor: 10.0,
                tolerance: 1e-4,
                initial_tolerance: 1e-2,
                constraint_tolerance: 1e-3,
                warm_start_multipliers: true,
                // Problem (7) has no rate limits; they were in the authors' code only, and
                // with them the obstacle swerve is nearly infeasible at speed.
                du_max: None,
                ..paper
            },
        }
    }

    /// Checks the tuning against `ts`; on failure names the field (as written in a profile's
    /// `[nmpc]` table) and what is wrong.
    pub fn validate(&self, ts: f64) -> Result<(), (&'static str, String)> {
        let pos = |name: &'static str, v: f64| {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err((name, format!("must be a finite number > 0 (got {v})")))
            }
        };
        let nonneg = |name: &'static str, v: f64| {
            if v.is_finite() && v >= 0.0 {
                Ok(())
            } else {
                Err((name, format!("must be a finite number >= 0 (got {v})")))
            }
        };
        if self.n == 0 || self.n > 500 {
            return Err(("n", format!("horizon N must be in 1..=500 (got {})", self.n)));
        }
        if self.lookahead == 0 {
            return Err(("lookahead", "look-ahead P must be at least 1".into()));
        }
        for (name, w) in [("q1", self.q1), ("q2", self.q2)] {
            nonneg(name, w[0])?;
            nonneg(name, w[1])?;
        }
        nonneg("slip_weight", self.slip_weight)?;
        nonneg("r_c", self.r_c)?;
        nonneg("gamma_margin", self.gamma_margin)?;
        nonneg("opponent_margin", self.opponent_margin)?;
        if self.max_opponents > 8 {
            return Err(("max_opponents", format!("at most 8 cars per solve (got {})", self.max_opponents)));
        }
        for i in 0..2 {
            if !(self.u_min[i].is_finite() && self.u_max[i].is_finite())
                || self.u_min[i] >= self.u_max[i]
            {
                return Err(("u_min", format!("u_min must be below u_max (input {i})")));
            }
        }
        if self.u_min[0] < 0.0 || self.u_max[0] > 1.0 {
            return Err(("u_max", "the duty cycle d must stay within [0, 1]".into()));
        }
        if let Some(du) = self.du_max {
            pos("du_max", du[0])?;
            pos("du_max", du[1])?;
        }
        nonneg("vx_min", self.vx_min)?;
        pos("vx_max", self.vx_max)?;
        if self.vx_min >= self.vx_max {
            return Err(("vx_min", "vx_min must be below vx_max".into()));
        }
        pos("vx_floor", self.vx_floor)?;
        if self.max_outer_iterations == 0 {
            return Err(("max_outer_iterations", "must be at least 1".into()));
        }
        if self.max_inner_iterations == 0 {
            return Err(("max_inner_iterations", "must be at least 1".into()));
        }
        if !(self.initial_penalty.is_finite() && self.initial_penalty > f64::EPSILON) {
            return Err(("initial_penalty", "must be a finite number > 0".into()));
        }
        if !(self.penalty_update_factor.is_finite() && self.penalty_update_factor > 1.0) {
            return Err(("penalty_update_factor", "must be a finite number > 1".into()));
        }
        pos("tolerance", self.tolerance)?;
        pos("initial_tolerance", self.initial_tolerance)?;
        pos("constraint_tolerance", self.constraint_tolerance)?;
        if self.lbfgs_memory == 0 {
            return Err(("lbfgs_memory", "must be at least 1".into()));
        }
        if let Some(b) = self.time_budget_s {
            pos("time_budget_s", b)?;
            if b >= ts {
                return Err((
                    "time_budget_s",
                    format!("the solve budget ({b} s) must be below the control period Ts ({ts} s)"),
                ));
            }
        }
        Ok(())
    }
}

/// A profile's `[nmpc]` table: a preset and any field of [`NmpcTuning`] to override.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TuningOverrides {
    pub preset: Option<Preset>,
    pub n: Option<usize>,
    pub lookahead: Option<usize>,
    pub q1: Option<[f64; 2]>,
    pub q2: Option<[f64; 2]>,
    pub slip_weight: Option<f64>,
    pub r_c: Option<f64>,
    pub gamma_margin: Option<f64>,
    pub u_min: Option<[f64; 2]>,
    pub u_max: Option<[f64; 2]>,
    /// `du_max = [0.5, 0.025]` sets the rate limits; `du_max = false` removes them.
    pub du_max: Option<RateLimit>,
    pub vx_min: Option<f64>,
    pub vx_max: Option<f64>,
    pub vx_floor: Option<f64>,
    pub max_obstacles: Option<usize>,
    pub max_opponents: Option<usize>,
    pub opponent_margin: Option<f64>,
    pub max_outer_iterations: Option<usize>,
    pub max_inner_iterations: Option<usize>,
    pub initial_penalty: Option<f64>,
    pub penalty_update_factor: Option<f64>,
    pub tolerance: Option<f64>,
    pub initial_tolerance: Option<f64>,
    pub constraint_tolerance: Option<f64>,
    pub lbfgs_memory: Option<usize>,
    pub warm_start_multipliers: Option<bool>,
    pub time_budget_s: Option<f64>,
}

/// Either the two limits or `false` for none.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum RateLimit {
    Limits([f64; 2]),
    Off(bool),
}

impl TuningOverrides {
    /// The preset named (default `paper`) with every given field replaced.
    pub fn resolve(&self) -> NmpcTuning {
        let mut t = NmpcTuning::preset(self.preset.unwrap_or(Preset::Paper));
        macro_rules! take {
            ($($f:ident),*) => { $( if let Some(v) = self.$f { t.$f = v; } )* };
        }
        take!(
            n, lookahead, q1, q2, slip_weight, r_c, gamma_margin, u_min, u_max, vx_min, vx_max,
            vx_floor, max_obstacles, max_opponents, opponent_margin, max_outer_iterations, max_inner_iterations, initial_penalty,
            penalty_update_factor, tolerance, initial_tolerance, constraint_tolerance,
            lbfgs_memory, warm_start_multipliers
        );
        match self.du_max {
            Some(RateLimit::Limits(l)) => t.du_max = Some(l),
            Some(RateLimit::Off(_)) => t.du_max = None,
            None => {}
        }
        if self.time_budget_s.is_some() {
            t.time_budget_s = self.time_budget_s;
        }
        t
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn presets_validate_at_the_papers_ts() {
        NmpcTuning::preset(Preset::Paper).validate(0.033).unwrap();
        NmpcTuning::preset(Preset::Strict).validate(0.033).unwrap();
    }

    #[test]
    fn overrides_replace_only_what_they_name() {
        let o: TuningOverrides = toml::from_str("preset = 'strict'\nn = 30\ndu_max = false").unwrap();
        let t = o.resolve();
        assert_eq!(t.preset, Preset::Strict);
        assert_eq!(t.n, 30);
        assert_eq!(t.du_max, None);
        assert_eq!(t.max_outer_iterations, NmpcTuning::preset(Preset::Strict).max_outer_iterations);
    }

    #[test]
    fn zero_horizon_and_budget_above_ts_are_named() {
        let mut t = NmpcTuning::preset(Preset::Paper);
        t.n = 0;
        assert_eq!(t.validate(0.033).unwrap_err().0, "n");
        t.n = 50;
        t.time_budget_s = Some(0.05);
        assert_eq!(t.validate(0.033).unwrap_err().0, "time_budget_s");
    }
}
