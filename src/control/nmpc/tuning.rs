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
//!
//! Either preset takes the paper's cost (a target point p_d on the centre line) or, with
//! `cost = "progress"` and the weights of [`ProgressWeights`], the progress-maximising cost of
//! [`super::progress`] (MPCC); the constraints are the same.

use serde::{Deserialize, Serialize};

use crate::model::{ActuatorLags, Prediction};

/// Longest dead time a profile may compensate (s): the plant's own bound.
const MAX_DEAD_TIME_S: f64 = ActuatorLags::MAX_DEAD_TIME_S;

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

/// Which cost problem (7) minimises; the constraints are the same for both.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum CostKind {
    /// The paper's: reach the target point p_d (Q1), smooth inputs (Q2), slip balance.
    #[default]
    Target,
    /// Progress along the track with contouring and lag errors (MPCC, [`super::progress`]).
    Progress,
}

/// The line the progress cost contours against and measures progress along.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ProgressLine {
    /// The track's centre line (Liniger's choice).
    Centre,
    /// The minimum-curvature line through the track, computed once per controller
    /// ([`super::progress_line`]).
    #[default]
    MinCurvature,
}

/// Weights and bound of the progress cost (`cost = "progress"`): see [`super::progress`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ProgressWeights {
    /// q_c: contouring error, across the centre line (1/m²); small, so the car may use the
    /// track's width.
    pub q_c: f64,
    /// q_l: lag error, between θ_k and the car's progress (1/m²); large, so that θ follows
    /// the car.
    pub q_l: f64,
    /// q_v: reward per metre of progress over the horizon.
    pub q_v: f64,
    /// Weight of the virtual speed's rate `(v_θk − v_θ,k−1)²`.
    pub q_dv: f64,
    /// q_t: reward per m/s of the terminal speed vx_N, the value of the speed the plan
    /// carries beyond the horizon (progress alone is myopic: it cuts a corner and pays later).
    pub q_t: f64,
    /// Upper bound of v_θ (m/s); the lower is 0.
    pub v_theta_max: f64,
    /// Which line e_c, e_l and θ refer to.
    pub line: ProgressLine,
    /// How far the minimum-curvature line keeps the car's centre inside the track's edges (m).
    pub line_margin: f64,
}

impl Default for ProgressWeights {
    fn default() -> Self {
        Self {
            q_c: 0.1,
            q_l: 100.0,
            q_v: 20.0,
            q_dv: 1.0,
            q_t: 0.0,
            v_theta_max: 6.0,
            line: ProgressLine::MinCurvature,
            line_margin: 0.4,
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
    /// The progress cost's weights with `cost = "progress"`; none: the paper's cost.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub progress: Option<ProgressWeights>,
    /// The steering dead time the controller believes the car has (s): each solve starts
    /// from the measured state predicted this far ahead through the commands already sent
    /// ([`super::dead_time`]). 0 (the presets'): solve from the measured state. Left out
    /// of a tuning's record when 0, so that the tunings recorded before it stay the same.
    #[serde(default, skip_serializing_if = "is_zero")]
    pub dead_time_s: f64,
}

fn is_zero(v: &f64) -> bool {
    *v == 0.0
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
            progress: None,
            dead_time_s: 0.0,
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
                // The inner tolerance is 1e-4 from the first outer iteration: OpEn's ALM
                // takes two outer iterations at least, and a schedule from 1e-2 makes it take
                // more, slower and with no fewer violations.
                tolerance: 1e-4,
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
            return Err((
                "max_opponents",
                format!("at most 8 cars per solve (got {})", self.max_opponents),
            ));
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
        if let Some(w) = &self.progress {
            nonneg("q_c", w.q_c)?;
            nonneg("q_l", w.q_l)?;
            nonneg("q_v", w.q_v)?;
            nonneg("q_dv", w.q_dv)?;
            nonneg("q_t", w.q_t)?;
            nonneg("line_margin", w.line_margin)?;
            if w.line_margin > 1.5 {
                return Err((
                    "line_margin",
                    format!("must be at most 1.5 m (got {})", w.line_margin),
                ));
            }
            pos("v_theta_max", w.v_theta_max)?;
            if w.v_theta_max > 20.0 {
                return Err((
                    "v_theta_max",
                    format!("must be at most 20 m/s (got {})", w.v_theta_max),
                ));
            }
        }
        nonneg("dead_time_s", self.dead_time_s)?;
        if self.dead_time_s > MAX_DEAD_TIME_S {
            return Err((
                "dead_time_s",
                format!("must be at most {MAX_DEAD_TIME_S} s (got {})", self.dead_time_s),
            ));
        }
        if let Some(b) = self.time_budget_s {
            pos("time_budget_s", b)?;
            if b >= ts {
                return Err((
                    "time_budget_s",
                    format!(
                        "the solve budget ({b} s) must be below the control period Ts ({ts} s)"
                    ),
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
    pub dead_time_s: Option<f64>,
    /// `"target"` (the paper's, the default) or `"progress"`; the next eight keys are the
    /// progress cost's and are read only with `cost = "progress"`.
    pub cost: Option<CostKind>,
    pub q_c: Option<f64>,
    pub q_l: Option<f64>,
    pub q_v: Option<f64>,
    pub q_dv: Option<f64>,
    pub q_t: Option<f64>,
    pub v_theta_max: Option<f64>,
    pub line: Option<ProgressLine>,
    pub line_margin: Option<f64>,
}

/// Either the two limits or `false` for none.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum RateLimit {
    Limits([f64; 2]),
    Off(bool),
}

impl TuningOverrides {
    /// Names a progress weight given without `cost = "progress"`: it would be silently
    /// ignored.
    pub fn check(&self) -> Result<(), (&'static str, String)> {
        if self.cost == Some(CostKind::Progress) {
            return Ok(());
        }
        let given = [
            ("q_c", self.q_c),
            ("q_l", self.q_l),
            ("q_v", self.q_v),
            ("q_dv", self.q_dv),
            ("q_t", self.q_t),
            ("v_theta_max", self.v_theta_max),
        ];
        let line = self.line.is_some().then_some(0.0);
        let given =
            [given.as_slice(), &[("line", line), ("line_margin", self.line_margin)]].concat();
        match given.iter().find(|(_, v)| v.is_some()) {
            Some((name, _)) => Err((
                name,
                "is a weight of the progress cost, read only with cost = \"progress\": \
                 add that key or remove this one"
                    .into(),
            )),
            None => Ok(()),
        }
    }

    /// The preset named (default `paper`) with every given field replaced.
    pub fn resolve(&self) -> NmpcTuning {
        let mut t = NmpcTuning::preset(self.preset.unwrap_or(Preset::Paper));
        macro_rules! take {
            ($($f:ident),*) => { $( if let Some(v) = self.$f { t.$f = v; } )* };
        }
        take!(
            n,
            lookahead,
            q1,
            q2,
            slip_weight,
            r_c,
            gamma_margin,
            u_min,
            u_max,
            vx_min,
            vx_max,
            vx_floor,
            max_obstacles,
            max_opponents,
            opponent_margin,
            max_outer_iterations,
            max_inner_iterations,
            initial_penalty,
            penalty_update_factor,
            tolerance,
            initial_tolerance,
            constraint_tolerance,
            lbfgs_memory,
            warm_start_multipliers,
            dead_time_s
        );
        match self.du_max {
            Some(RateLimit::Limits(l)) => t.du_max = Some(l),
            Some(RateLimit::Off(_)) => t.du_max = None,
            None => {}
        }
        if self.time_budget_s.is_some() {
            t.time_budget_s = self.time_budget_s;
        }
        if self.cost == Some(CostKind::Progress) {
            let mut w = ProgressWeights::default();
            macro_rules! weight {
                ($($f:ident),*) => { $( if let Some(v) = self.$f { w.$f = v; } )* };
            }
            weight!(q_c, q_l, q_v, q_dv, q_t, v_theta_max, line, line_margin);
            t.progress = Some(w);
            // The progress reward replaces the target point; q1 may still add a pull to p_d.
            if self.q1.is_none() {
                t.q1 = [0.0, 0.0];
            }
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
        let o: TuningOverrides =
            toml::from_str("preset = 'strict'\nn = 30\ndu_max = false").unwrap();
        let t = o.resolve();
        assert_eq!(t.preset, Preset::Strict);
        assert_eq!(t.n, 30);
        assert_eq!(t.du_max, None);
        assert_eq!(t.max_outer_iterations, NmpcTuning::preset(Preset::Strict).max_outer_iterations);
    }

    #[test]
    fn progress_cost_takes_its_weights_and_drops_the_target() {
        let o: TuningOverrides =
            toml::from_str("preset = 'strict'\ncost = 'progress'\nq_v = 5.0").unwrap();
        o.check().unwrap();
        let t = o.resolve();
        let w = t.progress.expect("progress weights");
        assert_eq!((w.q_v, w.q_l), (5.0, ProgressWeights::default().q_l));
        assert_eq!(t.q1, [0.0, 0.0]);
        t.validate(0.033).unwrap();
        // Without the cost key a weight would be ignored: named instead.
        let o: TuningOverrides = toml::from_str("preset = 'strict'\nq_l = 5.0").unwrap();
        assert_eq!(o.check().unwrap_err().0, "q_l");
        let mut t = o.resolve();
        assert!(t.progress.is_none());
        t.progress = Some(ProgressWeights { v_theta_max: 0.0, ..Default::default() });
        assert_eq!(t.validate(0.033).unwrap_err().0, "v_theta_max");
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
