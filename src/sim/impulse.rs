//! The collision response of `contact = "physical"`: one impulse at one contact point between
//! two rigid bodies in the plane, with restitution and Coulomb friction, and the conversion
//! between a car's bicycle state (body-frame `vx`, `vy`, yaw rate) and a rigid body's
//! world-frame velocity. Pure arithmetic; the world decides where and when (see `physical`).
//!
//! The impulse is the textbook one (Mirtich's, without the integration along the
//! compression): with `n` the contact normal from body `a` to body `b`, `rₐ`, `r_b` the
//! contact point from each centre of gravity and `v_n` the normal relative speed at the point
//! (negative while closing),
//!
//! ```text
//! j_n = −(1 + e) v_n / (1/mₐ + 1/m_b + (rₐ×n)²/Iₐ + (r_b×n)²/I_b)
//! ```
//!
//! then a tangential impulse that would stop the sliding at the point, from the velocities
//! after `j_n`, clamped to the Coulomb cone `|j_t| ≤ μ j_n`.
//!
//! **No energy is gained.** An impulse `j` along a direction `d` whose effective inverse mass
//! at the point is `k` changes the kinetic energy by `j v_d + j² k / 2`, where `v_d` is the
//! relative speed along `d` before it. The normal impulse has `j = −(1 + e) v_n / k`, which
//! gives `ΔE = (e² − 1) v_n² / (2k) ≤ 0` for `e ≤ 1`; the tangential one is a fraction
//! `λ ∈ [0, 1]` of the impulse that stops the sliding, `ΔE = (λ²/2 − λ) v_t² / k_t ≤ 0`.
//! A fixed body (an obstacle, a wall) has zero inverse mass and inertia.

use crate::model::{State, VehicleParams, OMEGA, PHI, VX, VY};

/// A rigid body at the moment of a contact: inverse mass and yaw inertia (0: fixed), the
/// centre of gravity, the world-frame velocity and the yaw rate.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Rigid {
    pub inv_m: f64,
    pub inv_i: f64,
    pub p: [f64; 2],
    pub v: [f64; 2],
    pub w: f64,
}

/// Restitution `e` in [0, 1] and the Coulomb friction coefficient `μ` ≥ 0 at a contact.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Material {
    pub restitution: f64,
    pub friction: f64,
}

/// What one [`resolve`] did: the normal and tangential impulses (N·s) and the normal
/// closing speed it met (m/s, > 0).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Kick {
    pub normal: f64,
    pub tangent: f64,
    pub closing: f64,
}

impl Kick {
    /// The impulse's magnitude (N·s).
    pub fn magnitude(&self) -> f64 {
        self.normal.hypot(self.tangent)
    }
}

fn cross(a: [f64; 2], b: [f64; 2]) -> f64 {
    a[0] * b[1] - a[1] * b[0]
}

fn dot(a: [f64; 2], b: [f64; 2]) -> f64 {
    a[0] * b[0] + a[1] * b[1]
}

impl Rigid {
    /// A body that nothing moves: an obstacle, a wall.
    pub fn fixed(p: [f64; 2]) -> Self {
        Self { inv_m: 0.0, inv_i: 0.0, p, v: [0.0; 2], w: 0.0 }
    }

    /// A car from its plant state: the body-frame velocity turned into the world frame.
    pub fn car(x: &State, params: &VehicleParams) -> Self {
        let (s, c) = x[PHI].sin_cos();
        Self {
            inv_m: 1.0 / params.m,
            inv_i: 1.0 / params.iz,
            p: [x[0], x[1]],
            v: [c * x[VX] - s * x[VY], s * x[VX] + c * x[VY]],
            w: x[OMEGA],
        }
    }

    /// Writes the body's velocity back into a plant state: `vx`, `vy` in the body frame at
    /// the state's heading, and the yaw rate. The pose is left alone.
    pub fn write(&self, x: &mut State) {
        let (s, c) = x[PHI].sin_cos();
        x[VX] = c * self.v[0] + s * self.v[1];
        x[VY] = -s * self.v[0] + c * self.v[1];
        x[OMEGA] = self.w;
    }

    /// Velocity of the body's point `q` (world frame): `v + ω × r`.
    pub fn velocity_at(&self, q: [f64; 2]) -> [f64; 2] {
        let r = [q[0] - self.p[0], q[1] - self.p[1]];
        [self.v[0] - self.w * r[1], self.v[1] + self.w * r[0]]
    }

    /// Kinetic energy (J), translational and rotational.
    pub fn energy(&self) -> f64 {
        let lin = if self.inv_m > 0.0 { 0.5 * dot(self.v, self.v) / self.inv_m } else { 0.0 };
        let rot = if self.inv_i > 0.0 { 0.5 * self.w * self.w / self.inv_i } else { 0.0 };
        lin + rot
    }

    /// Inverse effective mass along `d` at arm `r`.
    fn k(&self, r: [f64; 2], d: [f64; 2]) -> f64 {
        let rd = cross(r, d);
        self.inv_m + rd * rd * self.inv_i
    }

    fn apply(&mut self, r: [f64; 2], j: [f64; 2]) {
        self.v[0] += j[0] * self.inv_m;
        self.v[1] += j[1] * self.inv_m;
        self.w += cross(r, j) * self.inv_i;
    }
}

/// Resolves a contact at `point` with unit normal `n` pointing from `a` to `b`: applies the
/// impulse to both bodies and returns it, or None when they are not closing (separating, or
/// at rest against each other: a resting contact takes no impulse) or both are fixed.
pub fn resolve(
    a: &mut Rigid,
    b: &mut Rigid,
    point: [f64; 2],
    n: [f64; 2],
    m: Material,
) -> Option<Kick> {
    let ra = [point[0] - a.p[0], point[1] - a.p[1]];
    let rb = [point[0] - b.p[0], point[1] - b.p[1]];
    let rel = |a: &Rigid, b: &Rigid| {
        let (va, vb) = (a.velocity_at(point), b.velocity_at(point));
        [vb[0] - va[0], vb[1] - va[1]]
    };
    let vn = dot(rel(a, b), n);
    let kn = a.k(ra, n) + b.k(rb, n);
    if vn >= 0.0 || kn <= 0.0 {
        return None;
    }
    let jn = -(1.0 + m.restitution) * vn / kn;
    a.apply(ra, [-jn * n[0], -jn * n[1]]);
    b.apply(rb, [jn * n[0], jn * n[1]]);
    // Friction from the sliding left after the normal impulse.
    let t = [-n[1], n[0]];
    let vt = dot(rel(a, b), t);
    let kt = a.k(ra, t) + b.k(rb, t);
    let limit = m.friction * jn;
    let jt = if kt > 0.0 { (-vt / kt).clamp(-limit, limit) } else { 0.0 };
    a.apply(ra, [-jt * t[0], -jt * t[1]]);
    b.apply(rb, [jt * t[0], jt * t[1]]);
    Some(Kick { normal: jn, tangent: jt, closing: -vn })
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    const FRICTIONLESS: Material = Material { restitution: 1.0, friction: 0.0 };

    fn body(m: f64, i: f64, p: [f64; 2], v: [f64; 2], w: f64) -> Rigid {
        Rigid { inv_m: 1.0 / m, inv_i: 1.0 / i, p, v, w }
    }

    fn momentum(b: &[Rigid]) -> [f64; 2] {
        let m = |r: &Rigid| 1.0 / r.inv_m;
        [b.iter().map(|r| m(r) * r.v[0]).sum(), b.iter().map(|r| m(r) * r.v[1]).sum()]
    }

    /// About the origin: the spin plus the moment of the linear momentum.
    fn angular(b: &[Rigid]) -> f64 {
        b.iter().map(|r| r.w / r.inv_i + cross(r.p, r.v) / r.inv_m).sum()
    }

    fn normal_speed(a: &Rigid, b: &Rigid, q: [f64; 2], n: [f64; 2]) -> f64 {
        let (va, vb) = (a.velocity_at(q), b.velocity_at(q));
        dot([vb[0] - va[0], vb[1] - va[1]], n)
    }

    /// An off-centre impact with spin and friction: momentum and angular momentum about a
    /// point are kept (the impulses are equal and opposite, at one point).
    #[test]
    fn two_bodies_keep_linear_and_angular_momentum() {
        let mut a = body(5.7, 0.2, [0.0, 0.0], [3.0, 0.5], 0.7);
        let mut b = body(4.0, 0.15, [0.4, 0.2], [-1.0, 0.0], -0.3);
        let (p0, l0) = (momentum(&[a, b]), angular(&[a, b]));
        let m = Material { restitution: 0.3, friction: 0.5 };
        let k = resolve(&mut a, &mut b, [0.2, 0.15], [1.0, 0.0], m).expect("closing");
        assert!(k.normal > 0.0 && k.tangent != 0.0, "{k:?}");
        let (p1, l1) = (momentum(&[a, b]), angular(&[a, b]));
        assert!((p1[0] - p0[0]).abs() < 1e-12 && (p1[1] - p0[1]).abs() < 1e-12);
        assert!((l1 - l0).abs() < 1e-12, "{l0} -> {l1}");
        // And the bodies now spin: an off-centre hit turns into yaw.
        assert!((a.w - 0.7).abs() > 0.1 && (b.w + 0.3).abs() > 0.1);
    }

    /// Restitution sets the normal relative speed after: −e times the one before.
    #[test]
    fn restitution_sets_the_rebound() {
        for e in [0.0, 0.3, 1.0] {
            let mut a = body(5.7, 0.2, [0.0, 0.0], [2.0, 0.0], 0.0);
            let mut b = body(5.7, 0.2, [0.4, 0.1], [0.0, 0.0], 0.5);
            let (q, n) = ([0.2, 0.05], [1.0, 0.0]);
            let before = normal_speed(&a, &b, q, n);
            let m = Material { restitution: e, friction: 0.0 };
            resolve(&mut a, &mut b, q, n, m).expect("closing");
            let after = normal_speed(&a, &b, q, n);
            assert!((after + e * before).abs() < 1e-12, "e {e}: {before} -> {after}");
        }
    }

    /// e = 1, no friction, central: the energy is kept; the equal masses swap speeds.
    #[test]
    fn an_elastic_central_impact_keeps_the_energy() {
        let mut a = body(5.7, 0.2, [0.0, 0.0], [2.0, 0.0], 0.0);
        let mut b = body(5.7, 0.2, [0.4, 0.0], [-1.0, 0.0], 0.0);
        let e0 = a.energy() + b.energy();
        resolve(&mut a, &mut b, [0.2, 0.0], [1.0, 0.0], FRICTIONLESS).expect("closing");
        assert!(((a.energy() + b.energy()) - e0).abs() < 1e-12 * e0);
        assert!((a.v[0] + 1.0).abs() < 1e-12 && (b.v[0] - 2.0).abs() < 1e-12);
    }

    /// A fixed body takes nothing and gives back `e` of the closing speed; a resting or
    /// separating contact takes no impulse.
    #[test]
    fn a_wall_is_fixed_and_a_resting_contact_takes_nothing() {
        let mut car = body(5.7, 0.2, [0.0, 0.0], [10.0, 0.0], 0.0);
        let mut wall = Rigid::fixed([0.2, 0.0]);
        let m = Material { restitution: 0.3, friction: 0.5 };
        let k = resolve(&mut car, &mut wall, [0.2, 0.0], [1.0, 0.0], m).expect("closing");
        assert_eq!(wall, Rigid::fixed([0.2, 0.0]));
        assert!((car.v[0] + 3.0).abs() < 1e-12 && (k.closing - 10.0).abs() < 1e-12);
        let mut rest = body(5.7, 0.2, [0.0, 0.0], [0.0, 0.0], 0.0);
        assert_eq!(resolve(&mut rest, &mut wall, [0.2, 0.0], [1.0, 0.0], m), None);
        assert_eq!(rest.v, [0.0, 0.0]);
    }

    /// The body-frame state and the world-frame rigid body agree, both ways.
    #[test]
    fn a_car_state_round_trips_through_the_rigid_body() {
        let p = VehicleParams::default();
        let x = [1.0, 2.0, 0.8, 3.0, -0.4, 1.1];
        let r = Rigid::car(&x, &p);
        let speed = r.v[0].hypot(r.v[1]);
        assert!((speed - 3.0f64.hypot(0.4)).abs() < 1e-12);
        let mut y = x;
        y[3..].fill(0.0);
        r.write(&mut y);
        for k in 0..6 {
            assert!((x[k] - y[k]).abs() < 1e-12, "{x:?} {y:?}");
        }
        let e = 0.5 * p.m * (3.0f64 * 3.0 + 0.16) + 0.5 * p.iz * 1.21;
        assert!((r.energy() - e).abs() < 1e-12);
    }

    fn v2() -> impl Strategy<Value = [f64; 2]> {
        (-10.0..10.0f64, -10.0..10.0f64).prop_map(|(x, y)| [x, y])
    }

    proptest! {
        /// Whatever the bodies, the point, the normal, e ∈ [0, 1] and μ ≥ 0: no energy is
        /// gained, and momentum is kept.
        #[test]
        fn no_impact_gains_energy(
            (ma, mb, ia, ib) in (0.5..10.0f64, 0.5..10.0f64, 0.01..1.0f64, 0.01..1.0f64),
            (va, vb, pb, q) in (v2(), v2(), v2(), v2()),
            (wa, wb, angle) in (-10.0..10.0f64, -10.0..10.0f64, 0.0..std::f64::consts::TAU),
            (e, mu, b_fixed) in (0.0..=1.0f64, 0.0..3.0f64, any::<bool>()),
        ) {
            let mut a = body(ma, ia, [0.0, 0.0], va, wa);
            let mut b = if b_fixed { Rigid::fixed(pb) } else { body(mb, ib, pb, vb, wb) };
            let e0 = a.energy() + b.energy();
            let n = [angle.cos(), angle.sin()];
            let p0 = momentum(&[a]);
            let kick = resolve(&mut a, &mut b, q, n, Material { restitution: e, friction: mu });
            let e1 = a.energy() + b.energy();
            prop_assert!(e1 <= e0 * (1.0 + 1e-12) + 1e-12, "{e0} -> {e1}");
            if let (Some(k), false) = (kick, b_fixed) {
                let p1 = momentum(&[a, b]);
                let pb0 = [vb[0] * mb, vb[1] * mb];
                prop_assert!((p1[0] - p0[0] - pb0[0]).abs() < 1e-9 * (1.0 + k.magnitude()));
                prop_assert!((p1[1] - p0[1] - pb0[1]).abs() < 1e-9 * (1.0 + k.magnitude()));
            }
        }
    }
}
