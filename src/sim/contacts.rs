//! The contact phase of a step: which shapes touched during the tick, and the incidents that
//! follow from it — edge-triggered, one incident from the moment a contact begins to the
//! moment it ends, however many ticks that takes (see [`super::collide`] for the geometry).
//!
//! Track limits: the body is over the limits while any of its four corners is outside the
//! track ([`Track::excess`], the track's own definition, as `drive` uses it) or while it
//! touches an edge polyline (which also catches a body whose side, not a corner, is over the
//! inner edge of a tight bend, and — swept — a body that crossed an edge between two ticks).
//! The depth is how far the body reached outside: the largest corner excess, or parry's
//! penetration into the edge if that is larger.
//!
//! Pairs are pruned by bounding circles (body half-diagonal plus the tick's travel plus the
//! near-miss margin), edges by the CoG's clearance to them.

use parry2d::shape::Shape;

use crate::model::{OMEGA, PX, PY};

use super::collide::{check, clearance, Hit, Motion, Place};
use super::events::{EventKind, RaceEvent};
use super::fault::{judge, velocity, FaultKind, Party};
use super::record::{IncidentRecord, Judgement};
use super::results::{IncidentKind, SPIN_WINDOW_S};
use super::rules::{ContactPolicy, RetireReason};
use super::touches::Slot;
use super::world::{car_ids, World};

/// Extra reach (m) before edges are checked: covers the polyline's chord error and the
/// resampled widths' interpolation, both well under a centimetre.
const EDGE_MARGIN_M: f64 = 0.05;

fn dist(a: &Place, b: &Place) -> f64 {
    (a.x - b.x).hypot(a.y - b.y)
}

/// Earliest start, latest end and deepest of two contacts with the same car.
fn merge(a: Option<Hit>, b: Hit) -> Hit {
    let Some(a) = a else { return b };
    let last = match (a.last, b.last) {
        (Some(x), Some(y)) => Some(x.max(y)),
        _ => None,
    };
    let point = if b.first < a.first { b.point } else { a.point };
    Hit { first: a.first.min(b.first), last, depth: a.depth.max(b.depth), point }
}

impl World {
    pub(super) fn contacts(&mut self, t0: f64, events: &mut Vec<RaceEvent>) {
        let (n, m) = (self.cars.len(), self.obstacles.len());
        let margin = self.rules.near_miss_m;
        let r = self.shapes.car_radius;
        let threshold = match self.rules.contact {
            ContactPolicy::Ghost => f64::INFINITY,
            ContactPolicy::Retire { threshold_m } => threshold_m,
            ContactPolicy::Physical { .. } => f64::INFINITY,
        };
        for i in 0..n {
            for j in i + 1..n {
                let key = i * n + j;
                if !(self.moved[i] && self.moved[j]) {
                    continue;
                }
                let (mi, mj) = (self.motions[i], self.motions[j]);
                let reach = 2.0 * r + mi.travel() + mj.travel() + margin;
                if dist(&mi.a, &mj.a) > reach && self.open_pair[key].is_none() {
                    continue;
                }
                let car: &dyn Shape = &self.shapes.car;
                let gap = clearance(&mi.b, car, &mj.b, car, margin);
                let hit = check(&mi, car, &mj, car);
                self.near_miss(i, gap);
                self.near_miss(j, gap);
                let (vi, vj) = (velocity(&self.cars[i].prev), velocity(&self.cars[j].prev));
                let rel = (vi[0] - vj[0]).hypot(vi[1] - vj[1]);
                let depth = self.update(Slot::Pair(key), hit, (i, Some(j)), None, rel, t0, events);
                if depth > threshold {
                    (self.doomed[i], self.doomed[j]) = (true, true);
                }
            }
            if !self.moved[i] {
                continue;
            }
            let mi = self.motions[i];
            for k in 0..m {
                let o = self.obstacles[k];
                let at = Place { x: o.x, y: o.y, phi: 0.0 };
                let key = i * m + k;
                let reach = r + o.radius + mi.travel() + margin;
                if dist(&mi.a, &at) > reach && self.open_obstacle[key].is_none() {
                    continue;
                }
                let still = Motion { a: at, b: at, radius: 0.0 };
                let (car, ball): (&dyn Shape, &dyn Shape) =
                    (&self.shapes.car, &self.shapes.obstacles[k]);
                let gap = clearance(&mi.b, car, &at, ball, margin);
                let hit = check(&mi, car, &still, ball);
                self.near_miss(i, gap);
                let speed = velocity(&self.cars[i].prev);
                let speed = speed[0].hypot(speed[1]);
                let depth =
                    self.update(Slot::Obstacle(key), hit, (i, None), Some(k), speed, t0, events);
                if depth > threshold {
                    self.doomed[i] = true;
                }
            }
            self.limits(i, t0, events);
        }
        let t1 = self.time();
        for i in 0..n {
            if std::mem::take(&mut self.doomed[i]) {
                self.moved[i] = false;
                self.retire_at(i, RetireReason::Contact, t1, events);
            }
        }
    }

    fn near_miss(&mut self, i: usize, gap: Option<f64>) {
        if let Some(g) = gap {
            let c = &mut self.cars[i].min_clearance;
            *c = Some(c.map_or(g, |m| m.min(g)));
        }
    }

    /// Track limits for car `i` (see the module documentation).
    fn limits(&mut self, i: usize, t0: f64, events: &mut Vec<RaceEvent>) {
        let mi = self.motions[i];
        let hint = self.cars[i].hint;
        let reach = self.shapes.car_radius + mi.travel() + EDGE_MARGIN_M;
        let clear = -self.track.excess([mi.a.x, mi.a.y], Some(hint));
        let mut edge: Option<Hit> = None;
        if clear <= reach || self.open_limits[i].is_some() {
            let still = Motion::fixed();
            for e in &self.shapes.edges {
                if let Some(h) = check(&mi, &self.shapes.car, &still, e) {
                    edge = Some(merge(edge, h));
                }
            }
        }
        // Over an edge the projection's hint may be on the wrong side of a thin wall.
        let lost = edge.is_some();
        self.cars[i].lost |= lost;
        let centre = [mi.b.x, mi.b.y];
        let near = self.track.nearest_index(centre, (!lost).then_some(hint));
        let (mut excess, mut worst) = (f64::NEG_INFINITY, centre);
        for c in self.body.corners(mi.b.x, mi.b.y, mi.b.phi) {
            let e = self.track.excess(c, Some(near));
            if e > excess {
                (excess, worst) = (e, c);
            }
        }
        let out = excess > 0.0 || edge.is_some_and(|h| h.last.is_none());
        let hit = (out || edge.is_some()).then(|| Hit {
            first: edge.map_or(1.0, |h| h.first),
            last: if out { None } else { edge.and_then(|h| h.last) },
            depth: excess.max(edge.map_or(0.0, |h| h.depth)).max(0.0),
            point: edge.map_or(worst, |h| h.point),
        });
        let v = velocity(&self.cars[i].prev);
        self.update(Slot::Limits(i), hit, (i, None), None, v[0].hypot(v[1]), t0, events);
    }

    fn slot(&mut self, s: Slot) -> &mut Option<usize> {
        match s {
            Slot::Pair(k) => &mut self.open_pair[k],
            Slot::Obstacle(k) => &mut self.open_obstacle[k],
            Slot::Limits(k) => &mut self.open_limits[k],
        }
    }

    /// Opens, extends or closes the incident of `slot` from this tick's contact; returns the
    /// tick's depth (0 without contact).
    #[allow(clippy::too_many_arguments)]
    fn update(
        &mut self,
        slot: Slot,
        hit: Option<Hit>,
        (a, b): (usize, Option<usize>),
        obstacle: Option<usize>,
        speed: f64,
        t0: f64,
        events: &mut Vec<RaceEvent>,
    ) -> f64 {
        let ts = self.rules.ts;
        let open = *self.slot(slot);
        let push = self.pushes.iter().find(|p| p.slot == slot).copied();
        // An impulse at a gap under the response's margin is a contact the geometry, at a
        // zero margin, may not see: it holds the incident open (a car resting or sliding
        // against another, or a wall, is one incident until the impulses stop).
        let hit = hit
            .or_else(|| push.map(|p| Hit { first: p.t, last: None, depth: 0.0, point: p.point }));
        let Some(h) = hit else {
            if let Some(id) = open {
                // Touching at the last tick's end but not during this one: f32 disagreeing
                // with itself at the boundary. It ended at the tick's start.
                self.close(id, t0, events);
                *self.slot(slot) = None;
            }
            return 0.0;
        };
        let id = open.unwrap_or_else(|| {
            let kind = match (b, obstacle) {
                (Some(_), _) => IncidentKind::CarCar,
                (None, Some(_)) => IncidentKind::CarObstacle,
                (None, None) => IncidentKind::TrackLimits,
            };
            self.open(kind, (a, b), obstacle, t0 + h.first * ts, h.point, speed, events)
        });
        let inc = &mut self.incidents[id];
        inc.max_penetration_m = inc.max_penetration_m.max(h.depth);
        if let Some(p) = push {
            inc.impulse_ns = Some(inc.impulse_ns.unwrap_or(0.0) + p.impulse);
            inc.closing_speed_mps = Some(inc.closing_speed_mps.unwrap_or(0.0).max(p.closing));
            if inc.pushed_at_s.is_none() {
                inc.pushed_at_s = Some(t0 + p.t * ts);
                self.spinning.push(id);
            }
        }
        match h.last {
            Some(l) => {
                self.close(id, t0 + l * ts, events);
                *self.slot(slot) = None;
            }
            None => *self.slot(slot) = Some(id),
        }
        h.depth
    }

    #[allow(clippy::too_many_arguments)]
    fn open(
        &mut self,
        kind: IncidentKind,
        (a, b): (usize, Option<usize>),
        obstacle: Option<usize>,
        t: f64,
        point: [f64; 2],
        speed: f64,
        events: &mut Vec<RaceEvent>,
    ) -> usize {
        for i in [Some(a), b].into_iter().flatten() {
            self.cars[i].incidents += 1;
        }
        let id = self.incidents.len();
        let s_m = self.track.project(point, None).s;
        let judgement = b.map(|b| self.judge(a, b, point));
        let record = IncidentRecord {
            kind,
            cars: [a as u32, b.unwrap_or(a) as u32],
            two_cars: b.is_some(),
            obstacle: obstacle.map(|o| o as u32),
            t_start_s: t,
            t_end_s: None,
            point,
            s_m,
            max_penetration_m: 0.0,
            relative_speed_mps: speed,
            judgement,
            impulse_ns: None,
            closing_speed_mps: None,
            pushed_at_s: None,
            peak_yaw_rate_radps: None,
        };
        events.push(RaceEvent {
            t_s: t,
            kind: EventKind::IncidentStarted {
                incident: id,
                kind,
                cars: record.car_ids(&car_ids(&self.cars)),
                x: point[0],
                y: point[1],
                fault: judgement.map(|j| j.to_fault(&car_ids(&self.cars))),
            },
        });
        if let Some(Judgement { kind, at_fault: Some(c), penalty_s, .. }) = judgement {
            if penalty_s > 0.0 {
                let c = c as usize;
                self.cars[c].penalty_s += penalty_s;
                let car = self.cars[c].spec.id.clone();
                events.push(RaceEvent {
                    t_s: t,
                    kind: EventKind::Penalty { car, incident: id, kind, seconds: penalty_s },
                });
            }
        }
        self.incidents.push(record);
        id
    }

    /// The judgement of a contact between cars `a` and `b` that begins at `point` (see
    /// `fault`), with the penalty the rules set for it.
    fn judge(&self, a: usize, b: usize, point: [f64; 2]) -> Judgement {
        let party = |c: &super::world::Car, distance| Party {
            x: c.prev,
            distance,
            track_heading: self.track.project([c.prev[PX], c.prev[PY]], Some(c.hint)).heading,
        };
        let (ca, cb) = (&self.cars[a], &self.cars[b]);
        let (pa, pb) = (party(ca, 0.0), party(cb, self.track.progress_delta(ca.s, cb.s)));
        let (kind, a_behind) = judge(&pa, &pb, point, 0.5 * self.body.length);
        let (behind, ahead) = if a_behind { (a, b) } else { (b, a) };
        let (at_fault, penalty_s) = match kind {
            FaultKind::RearEnd => (Some(behind), self.rules.rear_end_penalty_s),
            FaultKind::Blocking => (Some(ahead), self.rules.blocking_penalty_s),
            FaultKind::RacingIncident => (None, 0.0),
        };
        Judgement { kind, behind: behind as u32, at_fault: at_fault.map(|c| c as u32), penalty_s }
    }

    /// The yaw rates at the tick's end (`t1`) into the incidents whose first impulse was at
    /// most [`SPIN_WINDOW_S`] ago; the others are no longer watched.
    pub(super) fn watch_spins(&mut self, t1: f64) {
        let (incidents, cars) = (&mut self.incidents, &self.cars);
        self.spinning.retain(|&id| {
            let inc = &mut incidents[id];
            let Some(at) = inc.pushed_at_s else { return false };
            if t1 > at + SPIN_WINDOW_S + 1e-9 {
                return false;
            }
            let r = inc.car_indices().iter().map(|&c| cars[c as usize].x[OMEGA].abs());
            let peak = r.fold(inc.peak_yaw_rate_radps.unwrap_or(0.0), f64::max);
            inc.peak_yaw_rate_radps = Some(peak);
            true
        });
    }

    fn close(&mut self, id: usize, t: f64, events: &mut Vec<RaceEvent>) {
        let inc = &mut self.incidents[id];
        let t = t.max(inc.t_start_s);
        inc.t_end_s = Some(t);
        let inc = &self.incidents[id];
        events.push(RaceEvent {
            t_s: t,
            kind: EventKind::IncidentEnded {
                incident: id,
                kind: inc.kind,
                cars: inc.car_ids(&car_ids(&self.cars)),
                duration_s: t - inc.t_start_s,
                max_penetration_m: inc.max_penetration_m,
            },
        });
    }

    /// Ends, at `at`, every open incident car `i` is part of: it no longer takes part.
    pub(super) fn leave_track(&mut self, i: usize, at: f64, events: &mut Vec<RaceEvent>) {
        let (n, m) = (self.cars.len(), self.obstacles.len());
        let slots = (0..n)
            .filter(|&j| j != i)
            .map(|j| Slot::Pair(i.min(j) * n + i.max(j)))
            .chain((0..m).map(|k| Slot::Obstacle(i * m + k)))
            .chain(std::iter::once(Slot::Limits(i)));
        let slots: Vec<Slot> = slots.collect();
        for s in slots {
            if let Some(id) = self.slot(s).take() {
                self.close(id, at, events);
            }
        }
    }
}
