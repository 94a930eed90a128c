//! The response phase of a step under `contact = "physical"`, between the plant and the
//! contact phase: cars that ran into each other, into an obstacle or (with walls) into an
//! edge during the tick are stopped where they first touched, and the contacts at their poses
//! then take impulses (see [`super::impulse`]) that set the plant's next `vx`, `vy` and yaw
//! rate.
//!
//! - **Continuous: stop at the time of impact.** [`check`] gives the first touch over the
//!   tick's motion; the car's pose becomes the pose it had then, and it does not advance the
//!   rest of the tick (its state goes on from the impulse at the next tick). Re-advancing the
//!   plant for the remainder would need a partial step through the actuators' lags, and
//!   loses nothing a tick (at most 33 ms at the paper's 30 Hz) of standing still does not.
//!   Impacts are taken earliest first, since a car stopped early can be run into by another
//!   that was not yet near it; a car that stopped stays where it stopped for the rest of the
//!   tick in the later checks. No shape, however thin (an edge polyline), is ever crossed.
//! - **Contacts at the poses.** Every candidate pair within [`MARGIN_M`] at the tick's end is a
//!   contact: parry's normal and point. The impulses go round the contacts [`PASSES`] times
//!   (a car between two others), each one only while the bodies still close: a resting
//!   contact takes none, so a car at rest against a wall or another car stays at rest.
//! - **Penetration** left by f32 geometry or by a car that touched in its last millimetre is
//!   pushed out along the normal beyond [`SLOP_M`], by moving the poses only: the correction
//!   never changes a velocity, so it cannot inject energy or make a resting contact jitter.
//! - A car touching at the start of the tick slides: its motion goes on, and the
//!   penetration at the end is pushed out (poses only). Only a motion that deepens the contact
//!   by more than [`SLIDE_M`] over the tick (a car driven on into what it touches) is an
//!   impact at the start, and the car stays where it was.
//!
//! Why parry and not rapier2d: the plant (the dynamic bicycle with Pacejka tyres) must own
//! the cars' motion, and rapier's pipeline integrates its bodies itself; only its contact
//! solver would be of use, behind a copy of every car in and out of its sets each tick, for
//! what one closed-form impulse per contact does here (docs/contact.md has the measurement
//! and the rest of the reasoning).

use parry2d::shape::Shape;

use crate::model::{PHI, PX, PY};

use super::collide::{check, touch, Motion, Place};
use super::impulse::{resolve, Material, Rigid};
use super::touches::{Other, Push, Slot, Touch};
use super::world::World;

/// Gap (m) within which two shapes at the tick's end are in contact.
const MARGIN_M: f64 = 1e-3;
/// Penetration (m) left alone: f32 geometry disagrees with itself by less.
const SLOP_M: f64 = 2e-3;
/// A contact at a motion's start deepened by less than this over the tick (m) does not stop
/// the car: it slides, and [`World::separate`] pushes it back out. Deeper (a car driven
/// straight on into what it touches) stops it where it was. A car pressed on by its drive
/// goes about `a·Ts²` ≈ 5 mm a tick deeper; one sliding at 10 m/s along a wall it touches,
/// next to nothing.
const SLIDE_M: f64 = 0.02;
/// A first touch with less of the motion left after it (m) is not worth stopping for: the
/// contact at the end pose takes it.
const MIN_TRAVEL_M: f64 = 1e-3;
/// Corners this close to the contact plane (m) are on it: the contact's patch.
const PATCH_M: f64 = 3e-3;
/// Rounds of impulses over the tick's contacts.
const PASSES: usize = 4;
/// Extra reach (m) for edges: as in the contact phase.
const EDGE_MARGIN_M: f64 = 0.05;

/// parry's contact is one point, and between two flat faces it is one end of the face: an
/// impulse there would spin a car pushed square into a wall. The point used is the middle of
/// the patch instead: the stretch along the contact plane where the corners of both boxes
/// (`b` None: a wall, as long as need be) are within [`PATCH_M`] of it. A corner on a face, or
/// a face on a corner, is a patch of one point; round obstacles keep parry's point.
fn patch(point: [f64; 2], n: [f64; 2], a: &[[f64; 2]; 4], b: Option<&[[f64; 2]; 4]>) -> [f64; 2] {
    let t = [-n[1], n[0]];
    let span = |corners: &[[f64; 2]; 4], side: f64| {
        corners
            .iter()
            .map(|c| [c[0] - point[0], c[1] - point[1]])
            .filter(|d| side * (d[0] * n[0] + d[1] * n[1]) >= -PATCH_M)
            .map(|d| d[0] * t[0] + d[1] * t[1])
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), s| (lo.min(s), hi.max(s)))
    };
    let (mut lo, mut hi) = span(a, 1.0);
    if let Some(b) = b {
        let (l, h) = span(b, -1.0);
        (lo, hi) = (lo.max(l), hi.min(h));
    }
    if lo > hi {
        return point;
    }
    let mid = 0.5 * (lo + hi);
    [point[0] + mid * t[0], point[1] + mid * t[1]]
}

/// The motion from fraction `f0` to `f1` of `m`, as a motion of its own.
fn part(m: &Motion, f0: f64, f1: f64) -> Motion {
    Motion { a: m.at(f0), b: m.at(f1), radius: m.radius }
}

/// When (fraction of the two motions) shape 1 runs into shape 2: the first touch if they were
/// apart and the motion goes on past it, the start if they touch there and the motion
/// deepens the contact; None otherwise.
fn impact(m1: &Motion, g1: &dyn Shape, m2: &Motion, g2: &dyn Shape) -> Option<f64> {
    let h = check(m1, g1, m2, g2)?;
    let d = |m: &Motion| ((m.b.x - m.a.x), (m.b.y - m.a.y), m.radius * m.turn().abs());
    let ((x1, y1, t1), (x2, y2, t2)) = (d(m1), d(m2));
    let rel = (x1 - x2).hypot(y1 - y2) + t1 + t2;
    if h.first > 0.0 {
        return ((1.0 - h.first) * rel > MIN_TRAVEL_M).then_some(h.first);
    }
    let reach = rel + 1.0;
    let d0 = touch(&m1.a, g1, &m2.a, g2, reach)?.0;
    let d1 = touch(&m1.b, g1, &m2.b, g2, reach).map_or(f64::INFINITY, |c| c.0);
    // A contact deepened by less than SLIDE_M over the tick is a car sliding along (or
    // pressed against) what it touches: it moves, and is pushed back out at the end.
    let deepening = d0 - d1;
    (deepening > SLIDE_M).then_some(0.0)
}

impl World {
    /// The response phase (see the module documentation); fills `self.pushes`.
    pub(super) fn respond(&mut self, material: Material, walls: bool) {
        self.pushes.clear();
        let mut cands = std::mem::take(&mut self.candidates);
        self.find_candidates(walls, &mut cands);
        if !cands.is_empty() {
            let mut cut = std::mem::take(&mut self.cut);
            cut.clear();
            cut.resize(self.cars.len(), 1.0);
            self.stop_at_impacts(&cands, &mut cut);
            let mut touches = std::mem::take(&mut self.touches);
            touches.clear();
            for &(i, other) in &cands {
                let (pose, shape) = self.other_shape(other);
                let car: &dyn Shape = &self.shapes.car;
                if let Some((dist, point, normal)) =
                    touch(&self.motions[i].b, car, &pose, shape, MARGIN_M)
                {
                    let corners = |p: &Place| self.body.corners(p.x, p.y, p.phi);
                    let a = corners(&self.motions[i].b);
                    let point = match other {
                        Other::Car(_) => patch(point, normal, &a, Some(&corners(&pose))),
                        Other::Edge(_) => patch(point, normal, &a, None),
                        Other::Obstacle(_) => point,
                    };
                    touches.push(Touch { i, other, dist, point, normal });
                }
            }
            self.impulses(&touches, material, &cut);
            self.separate(&touches);
            self.cut = cut;
            self.touches = touches;
        }
        self.candidates = cands;
    }

    /// Every (car, other) pair that the tick's motions could bring into contact, pruned by
    /// bounding circles (cars, obstacles) and the CoG's clearance to the edges; a car pair
    /// once, lower index first.
    fn find_candidates(&self, walls: bool, out: &mut Vec<(usize, Other)>) {
        out.clear();
        let r = self.shapes.car_radius;
        let n = self.cars.len();
        for i in (0..n).filter(|&i| self.moved[i]) {
            let mi = &self.motions[i];
            for j in (i + 1..n).filter(|&j| self.moved[j]) {
                let mj = &self.motions[j];
                let reach = 2.0 * r + mi.travel() + mj.travel() + MARGIN_M;
                if (mi.a.x - mj.a.x).hypot(mi.a.y - mj.a.y) <= reach {
                    out.push((i, Other::Car(j)));
                }
            }
            for (k, o) in self.obstacles.iter().enumerate() {
                let reach = r + o.radius + mi.travel() + MARGIN_M;
                if (mi.a.x - o.x).hypot(mi.a.y - o.y) <= reach {
                    out.push((i, Other::Obstacle(k)));
                }
            }
            if walls {
                let clear = -self.track.excess([mi.a.x, mi.a.y], Some(self.cars[i].hint));
                if clear <= r + mi.travel() + EDGE_MARGIN_M || self.cars[i].lost {
                    out.extend((0..self.shapes.edges.len()).map(|e| (i, Other::Edge(e))));
                }
            }
        }
    }

    /// The pose and shape of what a car may run into (an edge's pose is the origin).
    fn other_shape(&self, other: Other) -> (Place, &dyn Shape) {
        let origin = Place { x: 0.0, y: 0.0, phi: 0.0 };
        match other {
            Other::Car(j) => (self.motions[j].b, &self.shapes.car),
            Other::Obstacle(k) => {
                let o = &self.obstacles[k];
                (Place { x: o.x, y: o.y, phi: 0.0 }, &self.shapes.obstacles[k])
            }
            Other::Edge(e) => (origin, &self.shapes.edges[e]),
        }
    }

    /// The earliest impact of car `i` with `other` under the cuts so far (tick fractions:
    /// a car stands still after its cut), or None.
    fn impact_time(&self, i: usize, other: Other, cut: &[f64]) -> Option<f64> {
        let car: &dyn Shape = &self.shapes.car;
        let mi = &self.motions[i];
        let Other::Car(j) = other else {
            if cut[i] <= 0.0 {
                return None;
            }
            let (pose, shape) = self.other_shape(other);
            let still = Motion { a: pose, b: pose, radius: 0.0 };
            return impact(&part(mi, 0.0, cut[i]), car, &still, shape).map(|f| f * cut[i]);
        };
        let mj = &self.motions[j];
        let c = cut[i].min(cut[j]);
        if c > 0.0 {
            if let Some(f) = impact(&part(mi, 0.0, c), car, &part(mj, 0.0, c), car) {
                return Some(f * c);
            }
        }
        // After the first one stops, the other goes on alone.
        let (s, k) = if cut[i] < cut[j] { (i, j) } else { (j, i) };
        let ck = cut[k];
        if ck <= c {
            return None;
        }
        let p = self.motions[s].at(c);
        let still = Motion { a: p, b: p, radius: 0.0 };
        impact(&part(&self.motions[k], c, ck), car, &still, car).map(|f| c + f * (ck - c))
    }

    /// Stops cars at their impacts, earliest first, and moves them to the poses they had then.
    fn stop_at_impacts(&mut self, cands: &[(usize, Other)], cut: &mut [f64]) {
        // Every impact lowers a cut or pins a car where it started: bounded, with room.
        for _ in 0..4 * cands.len() + 4 {
            let mut best: Option<(f64, usize)> = None;
            for (k, &(i, other)) in cands.iter().enumerate() {
                if let Some(t) = self.impact_time(i, other, cut) {
                    if best.is_none_or(|(b, _)| t < b) {
                        best = Some((t, k));
                    }
                }
            }
            let Some((t, k)) = best else { break };
            let (i, other) = cands[k];
            cut[i] = cut[i].min(t);
            if let Other::Car(j) = other {
                cut[j] = cut[j].min(t);
            }
        }
        for (i, &f) in cut.iter().enumerate() {
            if f < 1.0 {
                let p = self.motions[i].at(f);
                let x = &mut self.cars[i].x;
                (x[PX], x[PY], x[PHI]) = (p.x, p.y, p.phi);
                self.motions[i].b = p;
            }
        }
    }

    fn slot_of(&self, i: usize, other: Other) -> Slot {
        let (n, m) = (self.cars.len(), self.obstacles.len());
        match other {
            Other::Car(j) => Slot::Pair(i * n + j),
            Other::Obstacle(k) => Slot::Obstacle(i * m + k),
            Other::Edge(_) => Slot::Limits(i),
        }
    }

    /// Rounds of impulses over the contacts; the cars that took one get their new velocity.
    fn impulses(&mut self, touches: &[Touch], material: Material, cut: &[f64]) {
        let params = self.plant.params;
        let mut bodies: Vec<Option<Rigid>> = vec![None; self.cars.len()];
        let mut kicked = vec![false; self.cars.len()];
        for _ in 0..PASSES {
            for t in touches {
                let a0 = *bodies[t.i].get_or_insert_with(|| Rigid::car(&self.cars[t.i].x, &params));
                let (mut a, mut b) = match t.other {
                    Other::Car(j) => {
                        let b =
                            *bodies[j].get_or_insert_with(|| Rigid::car(&self.cars[j].x, &params));
                        (a0, b)
                    }
                    _ => (a0, Rigid::fixed(t.point)),
                };
                let Some(kick) = resolve(&mut a, &mut b, t.point, t.normal, material) else {
                    continue;
                };
                (bodies[t.i], kicked[t.i]) = (Some(a), true);
                if let Other::Car(j) = t.other {
                    (bodies[j], kicked[j]) = (Some(b), true);
                }
                let slot = self.slot_of(t.i, t.other);
                match self.pushes.iter_mut().find(|p| p.slot == slot) {
                    Some(p) => {
                        p.impulse += kick.magnitude();
                        p.closing = p.closing.max(kick.closing);
                    }
                    None => self.pushes.push(Push {
                        slot,
                        t: cut[t.i],
                        point: t.point,
                        impulse: kick.magnitude(),
                        closing: kick.closing,
                    }),
                }
            }
        }
        // Only the cars that took an impulse: the others keep their state to the bit.
        for (i, b) in bodies.iter().enumerate() {
            if let (Some(b), true) = (b, kicked[i]) {
                b.write(&mut self.cars[i].x);
            }
        }
    }

    /// Pushes overlapping shapes apart beyond the slop, by their inverse masses (every car has
    /// the race's one plant: half each between cars); poses only.
    fn separate(&mut self, touches: &[Touch]) {
        for t in touches {
            let excess = -t.dist - SLOP_M;
            if excess <= 0.0 {
                continue;
            }
            let (share_i, other) = match t.other {
                Other::Car(j) => (0.5, Some(j)),
                _ => (1.0, None),
            };
            let mut shift = |c: usize, by: f64| {
                let x = &mut self.cars[c].x;
                x[PX] += by * t.normal[0];
                x[PY] += by * t.normal[1];
                self.motions[c].b.x = x[PX];
                self.motions[c].b.y = x[PY];
            };
            shift(t.i, -share_i * excess);
            if let Some(j) = other {
                shift(j, (1.0 - share_i) * excess);
            }
        }
    }
}
