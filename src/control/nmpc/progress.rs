//! The progress-maximising cost: model predictive contouring control (MPCC) in the form of
//! Liniger, Domahidi and Morari, "Optimization-based autonomous racing of 1:43 scale RC cars"
//! (2015), in place of the paper's fixed target point p_d.
//!
//! A virtual arc length θ runs along a reference line beside the car: `θ_{k+1} = θ_k +
//! Ts·v_θk`, with one extra decision variable v_θk per stage, box-bounded to `[0, v_θ,max]`,
//! and θ_0 the arc length of the car's projection on the line. The line (the centre line or
//! the minimum-curvature line of [`super::progress_line`]) is linearised at θ_k around the warm
//! start's θ̄_k, as Liniger does: `X(θ) ≈ X̄_k + t̄_k (θ − θ̄_k)`, with t̄_k = (cos Φ̄_k, sin Φ̄_k)
//! its heading there. Against it the position p_k has
//!
//! - the contouring error `e_c = sin Φ̄ (x − X̄) − cos Φ̄ (y − Ȳ)` (across the line; θ cancels), and
//! - the lag error `e_l = −cos Φ̄ (x − X̄) − sin Φ̄ (y − Ȳ) + (θ_k − θ̄_k)` (along it: θ_k ahead of
//!   the car's own projection).
//!
//! The cost adds, over k = 1..N,
//! `q_c e_c² + q_l e_l² − q_v Ts v_θ,k−1 + q_dv (v_θ,k−1 − v_θ,k−2)²`, and `− q_t vx_N`
//! (v_θ,−1 is the previous step's v_θ,0). With q_l large the lag pins θ_k to the car's progress,
//! so the reward `q_v Σ Ts v_θ = q_v (θ_N − θ_0)` is the distance the plan covers along the
//! line; q_c says how closely to keep to it. The corridor, vx bounds, obstacles and other cars
//! of problem (7) are kept unchanged, and so are Q2 and the slip term. Every term is
//! linear-quadratic in (p_k, θ_k, vx_N), so its gradient is exact and cheap: state gradients
//! for the adjoint pass of [`super::ocp::Ocp::grad`], and the direct gradient in v_θ (a
//! reverse cumulative sum of the lag errors).

use crate::control::nmpc::tuning::ProgressWeights;
use crate::model::{State, PX, PY, VX};

/// At most this many line samples in one window (0.1 m apart at the least: 40 m).
const MAX_WINDOW: usize = 400;
/// The car's projection is looked for on this many segments from the window's start.
const FOOT_SEGMENTS: usize = 20;

/// The centre line at one stage's θ̄_k, and θ̄_k itself.
#[derive(Debug, Clone, Copy, Default)]
struct Tangent {
    theta: f64,
    x: f64,
    y: f64,
    sin: f64,
    cos: f64,
}

/// The progress terms of one solve: weights, θ_0, the centre line ahead of the car and its
/// linearisation per stage. Sized once; [`Progress::load`] allocates nothing.
#[derive(Debug, Clone)]
pub struct Progress {
    pub weights: ProgressWeights,
    n: usize,
    ts: f64,
    /// θ_0: the car's projection, in m from the window's first sample.
    theta0: f64,
    /// v_θ of the previous step's plan (the rate term's v_θ,−1).
    v_prev: f64,
    /// The line's samples from one at or behind the car: x, y and the unwrapped heading, and
    /// their arc lengths from the first.
    window: Vec<[f64; 3]>,
    arc: Vec<f64>,
    /// Per stage k = 1..N (index k − 1).
    lin: Vec<Tangent>,
}

impl Progress {
    pub fn new(weights: ProgressWeights, n: usize, ts: f64) -> Self {
        Self {
            weights,
            n,
            ts,
            theta0: 0.0,
            v_prev: 0.0,
            window: Vec::with_capacity(MAX_WINDOW),
            arc: Vec::with_capacity(MAX_WINDOW),
            lin: vec![Tangent::default(); n],
        }
    }

    /// How far ahead (m) the horizon's θ can reach: `N·Ts·v_θ,max`, and a metre for a car
    /// past the window's first sample.
    pub fn reach(&self) -> f64 {
        self.n as f64 * self.ts * self.weights.v_theta_max + 1.0
    }

    /// Loads one solve's data: the car's position `car`, the previous step's v_θ, the line
    /// ahead (`sample(j)` = point and heading of its j-th sample from a sample at or behind
    /// the car, as far as [`Progress::reach`] and one sample beyond) and the warm start's v_θ,
    /// which gives the linearisation points θ̄_k = θ_0 + Ts Σ_{j<k} v̄_θj. θ_0 is the car's
    /// projection on the line's first segments.
    pub fn load(
        &mut self,
        car: [f64; 2],
        v_prev: f64,
        sample: impl Fn(usize) -> ([f64; 2], f64),
        v_warm: &[f64],
    ) {
        // The window: x, y, unwrapped heading; and the arc length of each sample.
        self.window.clear();
        self.arc.clear();
        let reach = self.reach();
        let mut j = 0;
        loop {
            let (p, h) = sample(j);
            let (h, s) = match (self.window.last(), self.arc.last()) {
                (Some(a), Some(&s)) => {
                    (a[2] + wrap(h - a[2]), s + (p[0] - a[0]).hypot(p[1] - a[1]))
                }
                _ => (h, 0.0),
            };
            self.window.push([p[0], p[1], h]);
            self.arc.push(s);
            j += 1;
            if s > reach || j >= MAX_WINDOW {
                break;
            }
        }
        // θ_0: the nearest foot of the car on the first few segments.
        let mut best = (f64::INFINITY, 0.0);
        for i in 0..(self.window.len() - 1).min(FOOT_SEGMENTS) {
            let (a, b) = (self.window[i], self.window[i + 1]);
            let e = [b[0] - a[0], b[1] - a[1]];
            let len2 = (e[0] * e[0] + e[1] * e[1]).max(1e-12);
            let t = (((car[0] - a[0]) * e[0] + (car[1] - a[1]) * e[1]) / len2).clamp(0.0, 1.0);
            let d2 = (car[0] - a[0] - t * e[0]).powi(2) + (car[1] - a[1] - t * e[1]).powi(2);
            if d2 < best.0 {
                best = (d2, self.arc[i] + t * (self.arc[i + 1] - self.arc[i]));
            }
        }
        self.theta0 = best.1;
        self.v_prev = v_prev;
        let m = self.window.len();
        let end = self.arc[m - 1];
        let mut theta = self.theta0;
        let mut i = 0;
        for (k, l) in self.lin.iter_mut().enumerate() {
            theta += self.ts * v_warm[k];
            let th = theta.clamp(0.0, end);
            // θ̄ only grows (v_θ >= 0): the segment search moves forward.
            while i + 2 < m && self.arc[i + 1] < th {
                i += 1;
            }
            let (a, b) = (self.window[i], self.window[i + 1]);
            let t =
                ((th - self.arc[i]) / (self.arc[i + 1] - self.arc[i]).max(1e-12)).clamp(0.0, 1.0);
            let (sin, cos) = (a[2] + t * (b[2] - a[2])).sin_cos();
            *l = Tangent {
                theta: th,
                x: a[0] + t * (b[0] - a[0]),
                y: a[1] + t * (b[1] - a[1]),
                sin,
                cos,
            };
        }
    }

    /// θ_0 of the loaded solve.
    pub fn theta0(&self) -> f64 {
        self.theta0
    }

    /// Contouring and lag errors (e_c, e_l) of stage k = 1..N for the states `xs` = x_0..x_N
    /// and θ_k.
    #[inline]
    fn errors(&self, k: usize, x: &State, theta: f64) -> (f64, f64) {
        let l = &self.lin[k - 1];
        let (dx, dy) = (x[PX] - l.x, x[PY] - l.y);
        (l.sin * dx - l.cos * dy, -l.cos * dx - l.sin * dy + theta - l.theta)
    }

    /// The progress terms of the cost for the states `xs` = x_0..x_N and the v_θ's `v`.
    pub fn cost(&self, xs: &[State], v: &[f64]) -> f64 {
        let w = &self.weights;
        let mut cost = 0.0;
        let mut theta = self.theta0;
        let mut prev = self.v_prev;
        for (k, &vk) in v.iter().enumerate().take(self.n) {
            theta += self.ts * vk;
            let (ec, el) = self.errors(k + 1, &xs[k + 1], theta);
            let dv = vk - prev;
            cost += w.q_c * ec * ec + w.q_l * el * el - w.q_v * self.ts * vk + w.q_dv * dv * dv;
            prev = vk;
        }
        cost - w.q_t * xs[self.n][VX]
    }

    /// The gradient of [`Progress::cost`]: added into `gx` with respect to the states (for the
    /// adjoint pass), written into `gv` with respect to the v_θ's.
    pub fn add_gradient(&self, xs: &[State], v: &[f64], gx: &mut [State], gv: &mut [f64]) {
        let w = &self.weights;
        let ts = self.ts;
        let mut theta = self.theta0;
        // First pass: the state gradients, and ∂/∂θ_k = 2 q_l e_l,k kept in gv[k] for the
        // reverse sum below.
        for k in 0..self.n {
            theta += ts * v[k];
            let (ec, el) = self.errors(k + 1, &xs[k + 1], theta);
            let l = &self.lin[k];
            let (c2, l2) = (2.0 * w.q_c * ec, 2.0 * w.q_l * el);
            gx[k + 1][PX] += c2 * l.sin - l2 * l.cos;
            gx[k + 1][PY] += -c2 * l.cos - l2 * l.sin;
            gv[k] = l2;
        }
        gx[self.n][VX] -= w.q_t;
        // v_θj moves every θ_k with k > j by Ts: ∂/∂v_θj = Ts Σ_{k>j} ∂/∂θ_k, then the reward
        // and the rate term.
        let mut tail = 0.0;
        for j in (0..self.n).rev() {
            tail += gv[j];
            gv[j] = ts * tail - w.q_v * ts;
        }
        let mut prev = self.v_prev;
        for j in 0..self.n {
            let r = 2.0 * w.q_dv * (v[j] - prev);
            gv[j] += r;
            if j > 0 {
                gv[j - 1] -= r;
            }
            prev = v[j];
        }
    }
}

/// An angle in (−π, π].
fn wrap(a: f64) -> f64 {
    let t = std::f64::consts::TAU;
    let r = a.rem_euclid(t);
    if r > std::f64::consts::PI {
        r - t
    } else {
        r
    }
}

#[cfg(test)]
mod tests;
