//! Collision geometry with parry2d 0.31 (glam, f32): car bodies as oriented boxes, obstacles as
//! balls, track edges as closed polylines, and one continuous check between two moving shapes
//! over a tick.
//!
//! A tick moves each body from its pose at the tick's start to its pose at the end; in between
//! the CoG moves on the straight line and the heading turns the short way at a constant rate
//! ([`Motion::at`]). [`check`] answers, for two such motions: did the shapes touch during the
//! tick, from when, until when, and how deep.
//!
//! - **No tunnelling.** `query::cast_shapes` sweeps the shapes linearly over the whole tick
//!   (`max_time_of_impact` = 1, the tick). It does not rotate them, so they keep their starting
//!   heading and the cast asks for the time they come within `r·|Δφ|` of each other (`r` the
//!   body's half-diagonal, `Δφ` its turn over the tick): no point of the true, turning body is
//!   farther than that from the cast body, so a real contact can never be missed — the cast can
//!   only answer early. That first guess is then confirmed on the true motion with
//!   `query::contact` at poses a few millimetres apart and refined by bisection. Without
//!   rotation the cast's time of impact is taken as it is.
//! - **Depth.** `query::contact` at a few poses over the part of the tick in contact: parry's
//!   signed distance, negative inside, gives the penetration depth.
//! - **Near misses.** `query::contact` with a prediction margin returns the gap between shapes
//!   that are apart but within the margin ([`clearance`]).
//!
//! No Bvh across shapes: the world prunes pairs by bounding circles first (a race has a handful
//! of cars and obstacles); each polyline carries parry's own Bvh over its segments.

use parry2d::math::{Pose, Vector};
use parry2d::query::{self, ShapeCastOptions};
use parry2d::shape::{Ball, Cuboid, Polyline, Shape};

use crate::sim::Body;
use crate::track::Track;

/// Largest relative motion (m) between two confirmation poses: a contact shorter than this
/// along the path is finer than f32 geometry 50 m from the origin is worth arguing about.
const CONFIRM_STEP_M: f64 = 0.002;
/// Cap on confirmation poses per check (a 10 m/s closing speed over 0.1 s needs 500; more is
/// a broken input, not a race).
const MAX_CONFIRM: usize = 512;
/// Bisection rounds on the time of first contact: 2⁻¹² of a confirmation step.
const BISECT: usize = 12;
/// Poses sampled for the depth over the part of a tick in contact.
const DEPTH_SAMPLES: usize = 4;
/// Slack (m) on the cast's target distance for f32 rounding.
const F32_SLACK: f64 = 1e-5;
/// Relative translation (m) below which a pair is treated as not translating (a parked car,
/// an obstacle): a cast along a (near) zero velocity is ill-posed.
const STILL_M: f64 = 1e-6;

/// A planar pose in the world's f64: CoG position and heading.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Place {
    pub x: f64,
    pub y: f64,
    pub phi: f64,
}

impl Place {
    fn pose(&self) -> Pose {
        Pose::new(Vector::new(self.x as f32, self.y as f32), self.phi as f32)
    }
}

/// One body's motion over a tick, from `a` (start) to `b` (end).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Motion {
    pub a: Place,
    pub b: Place,
    /// Farthest point of the shape from its centre (m): what a turn of `Δφ` can move a point
    /// by `radius·|Δφ|`. Zero for a shape that does not turn or is round.
    pub radius: f64,
}

impl Motion {
    /// A shape that stays where it is (obstacles, edges).
    pub fn fixed() -> Self {
        let o = Place { x: 0.0, y: 0.0, phi: 0.0 };
        Self { a: o, b: o, radius: 0.0 }
    }

    /// The heading change over the tick, the short way round.
    pub fn turn(&self) -> f64 {
        wrap(self.b.phi - self.a.phi)
    }

    /// The pose at fraction `f` of the tick.
    pub fn at(&self, f: f64) -> Place {
        Place {
            x: self.a.x + f * (self.b.x - self.a.x),
            y: self.a.y + f * (self.b.y - self.a.y),
            phi: self.a.phi + f * self.turn(),
        }
    }

    /// Distance the centre travels over the tick (m).
    pub fn travel(&self) -> f64 {
        (self.b.x - self.a.x).hypot(self.b.y - self.a.y)
    }
}

/// Wraps an angle into (−π, π].
pub fn wrap(a: f64) -> f64 {
    let t = std::f64::consts::TAU;
    let r = a.rem_euclid(t);
    if r > std::f64::consts::PI {
        r - t
    } else {
        r
    }
}

/// A contact found over one tick. Fractions are of the tick, in [0, 1].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Hit {
    /// When the shapes first touched (0: already touching at the start).
    pub first: f64,
    /// When they last touched, or None while still touching at the end.
    pub last: Option<f64>,
    /// Deepest penetration seen (m), ≥ 0.
    pub depth: f64,
    /// Where they touched first (world frame): midway between parry's two witness points.
    pub point: [f64; 2],
}

/// The race's collision shapes, built once.
pub struct Shapes {
    pub car: Cuboid,
    /// Half-diagonal of the car body (m).
    pub car_radius: f64,
    pub obstacles: Vec<Ball>,
    /// Left and right edges; a side with no edge (every offset point folded) is absent.
    pub edges: Vec<Polyline>,
}

impl Shapes {
    /// Boxes from the body (half-extents 0.20 × 0.125 m for the default), balls from the
    /// obstacles, and each of [`Track::boundaries`] as a closed polyline (its last point joined
    /// to its first by an explicit index pair).
    pub fn new(body: &Body, obstacles: &[crate::track::Obstacle], track: &Track) -> Self {
        let (car, car_radius) = car_shape(body);
        let b = track.boundaries_ref();
        let edges = [&b.left, &b.right]
            .into_iter()
            .filter(|e| e.len() >= 2)
            .map(|e| {
                let vertices: Vec<Vector> =
                    e.iter().map(|p| Vector::new(p[0] as f32, p[1] as f32)).collect();
                let n = vertices.len() as u32;
                let indices = (0..n).map(|i| [i, (i + 1) % n]).collect();
                Polyline::new(vertices, Some(indices))
            })
            .collect();
        Self {
            car,
            car_radius,
            obstacles: obstacles.iter().map(|o| Ball::new(o.radius as f32)).collect(),
            edges,
        }
    }
}

/// A car body as a box (half-extents) and its half-diagonal (m).
pub fn car_shape(body: &Body) -> (Cuboid, f64) {
    let (hl, hw) = (0.5 * body.length, 0.5 * body.width);
    (Cuboid::new(Vector::new(hl as f32, hw as f32)), hl.hypot(hw))
}

/// Signed distance between two posed shapes if it is below `margin` (m): negative is
/// penetration depth. None when they are farther apart than the margin.
pub fn clearance(
    p1: &Place,
    g1: &dyn Shape,
    p2: &Place,
    g2: &dyn Shape,
    margin: f64,
) -> Option<f64> {
    contact_at(p1, g1, p2, g2, margin).map(|(d, _)| d)
}

/// Where two posed shapes touch, if their gap is below `margin` (m): the signed distance
/// (negative inside), the point midway between parry's witnesses, and the unit normal from
/// shape 1 towards shape 2 (world frame).
pub fn touch(
    p1: &Place,
    g1: &dyn Shape,
    p2: &Place,
    g2: &dyn Shape,
    margin: f64,
) -> Option<(f64, [f64; 2], [f64; 2])> {
    let c = query::contact(&p1.pose(), g1, &p2.pose(), g2, margin as f32).ok()??;
    let m = [0.5 * (c.point1.x + c.point2.x), 0.5 * (c.point1.y + c.point2.y)];
    let n = [f64::from(c.normal1.x), f64::from(c.normal1.y)];
    let len = n[0].hypot(n[1]);
    let n = if len > 0.0 { [n[0] / len, n[1] / len] } else { [1.0, 0.0] };
    Some((f64::from(c.dist), [f64::from(m[0]), f64::from(m[1])], n))
}

fn contact_at(
    p1: &Place,
    g1: &dyn Shape,
    p2: &Place,
    g2: &dyn Shape,
    margin: f64,
) -> Option<(f64, [f64; 2])> {
    // Every shape pair used here (box, ball, polyline) is supported: `Err` cannot happen.
    let c = query::contact(&p1.pose(), g1, &p2.pose(), g2, margin as f32).ok()??;
    let m = [0.5 * (c.point1.x + c.point2.x), 0.5 * (c.point1.y + c.point2.y)];
    Some((f64::from(c.dist), [f64::from(m[0]), f64::from(m[1])]))
}

fn touching(m1: &Motion, g1: &dyn Shape, m2: &Motion, g2: &dyn Shape, f: f64) -> bool {
    contact_at(&m1.at(f), g1, &m2.at(f), g2, 0.0).is_some_and(|(d, _)| d <= 0.0)
}

/// The first fraction in the interval from `from` to `to` (either way round: `to < from`
/// searches backwards in time, for when a contact ended) at which the shapes touch.
fn first_touch(
    m1: &Motion,
    g1: &dyn Shape,
    m2: &Motion,
    g2: &dyn Shape,
    from: f64,
    to: f64,
) -> Option<f64> {
    let span = to - from;
    if span.abs() < 1e-12 {
        return touching(m1, g1, m2, g2, from).then_some(from);
    }
    let (a1, a2, b1, b2) = (m1.at(from), m2.at(from), m1.at(to), m2.at(to));
    let v1 = Vector::new((b1.x - a1.x) as f32, (b1.y - a1.y) as f32);
    let v2 = Vector::new((b2.x - a2.x) as f32, (b2.y - a2.y) as f32);
    let allowance = (m1.radius * m1.turn().abs() + m2.radius * m2.turn().abs()) * span.abs();
    let rel = ((b1.x - a1.x) - (b2.x - a2.x)).hypot((b1.y - a1.y) - (b2.y - a2.y));
    if rel < STILL_M {
        // No relative translation: a cast along a zero velocity finds nothing, so ask for the
        // gap directly; the turn (and this much drift) is all that can close it.
        let gap = contact_at(&a1, g1, &a2, g2, allowance + rel + F32_SLACK)?.0;
        if gap <= 0.0 {
            return Some(from);
        }
        return confirm(m1, g1, m2, g2, from, to, rel + allowance);
    }
    let options = ShapeCastOptions {
        max_time_of_impact: 1.0,
        target_distance: (allowance + F32_SLACK) as f32,
        stop_at_penetration: true,
        compute_impact_geometry_on_penetration: false,
    };
    // Headings held at `from`: the allowance covers the turn (see the module documentation).
    let hit = query::cast_shapes(&a1.pose(), v1, g1, &a2.pose(), v2, g2, options).ok()??;
    let guess = from + f64::from(hit.time_of_impact).clamp(0.0, 1.0) * span;
    if allowance <= F32_SLACK {
        return Some(guess);
    }
    confirm(m1, g1, m2, g2, guess, to, (rel + allowance) * (to - guess).abs() / span.abs())
}

/// The first fraction from `guess` towards `to` at which the true motion touches, over which
/// the shapes move by at most `motion` (m) relative to each other.
fn confirm(
    m1: &Motion,
    g1: &dyn Shape,
    m2: &Motion,
    g2: &dyn Shape,
    guess: f64,
    to: f64,
    motion: f64,
) -> Option<f64> {
    if touching(m1, g1, m2, g2, guess) {
        return Some(guess);
    }
    let n = ((motion / CONFIRM_STEP_M).ceil() as usize).clamp(1, MAX_CONFIRM);
    let mut prev = guess;
    for k in 1..=n {
        let f = guess + (to - guess) * k as f64 / n as f64;
        if touching(m1, g1, m2, g2, f) {
            let (mut lo, mut hi) = (prev, f);
            for _ in 0..BISECT {
                let mid = 0.5 * (lo + hi);
                if touching(m1, g1, m2, g2, mid) {
                    hi = mid;
                } else {
                    lo = mid;
                }
            }
            return Some(hi);
        }
        prev = f;
    }
    None
}

/// Whether, when and how deep two moving shapes touched during one tick.
pub fn check(m1: &Motion, g1: &dyn Shape, m2: &Motion, g2: &dyn Shape) -> Option<Hit> {
    let first = first_touch(m1, g1, m2, g2, 0.0, 1.0)?;
    let end = contact_at(&m1.b, g1, &m2.b, g2, 0.0).filter(|(d, _)| *d <= 0.0);
    let last = match end {
        Some(_) => None,
        None => Some(first_touch(m1, g1, m2, g2, 1.0, first).unwrap_or(first)),
    };
    let until = last.unwrap_or(1.0);
    let mut depth = end.map_or(0.0, |(d, _)| -d);
    for k in 0..=DEPTH_SAMPLES {
        let f = first + (until - first) * k as f64 / DEPTH_SAMPLES as f64;
        if let Some((d, _)) = contact_at(&m1.at(f), g1, &m2.at(f), g2, 0.0) {
            depth = depth.max(-d);
        }
    }
    // At `first` the shapes just touch; a little margin makes parry answer despite f32.
    let point = contact_at(&m1.at(first), g1, &m2.at(first), g2, 0.01)
        .map_or([m1.at(first).x, m1.at(first).y], |(_, p)| p);
    Some(Hit { first, last, depth: depth.max(0.0), point })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn still(x: f64, y: f64, phi: f64, radius: f64) -> Motion {
        let p = Place { x, y, phi };
        Motion { a: p, b: p, radius }
    }

    #[test]
    fn overlapping_boxes_touch_all_tick_with_the_overlap_as_depth() {
        let car = Cuboid::new(Vector::new(0.2, 0.125));
        let r = 0.2f64.hypot(0.125);
        let h = check(&still(0.0, 0.0, 0.0, r), &car, &still(0.35, 0.0, 0.0, r), &car)
            .expect("overlap");
        assert_eq!(h.first, 0.0);
        assert_eq!(h.last, None);
        assert!((h.depth - 0.05).abs() < 1e-5, "{}", h.depth);
    }

    #[test]
    fn a_ball_touched_only_mid_tick_is_found_with_its_start_and_end() {
        // The box sweeps over a 1 cm ball (0.025 m inside its side) that neither end pose
        // touches: the tick's travel, 2 m, is longer than the box.
        let car = Cuboid::new(Vector::new(0.2, 0.125));
        let ball = Ball::new(0.005);
        let m = Motion {
            a: Place { x: -1.0, y: 0.0, phi: 0.0 },
            b: Place { x: 1.0, y: 0.0, phi: 0.0 },
            radius: 0.2f64.hypot(0.125),
        };
        let o = still(0.0, 0.10, 0.0, 0.0);
        assert!(clearance(&m.a, &car, &o.a, &ball, 0.0).is_none());
        assert!(clearance(&m.b, &car, &o.a, &ball, 0.0).is_none());
        let h = check(&m, &car, &o, &ball).expect("swept contact");
        // Front face reaches the ball at x = -0.005 - 0.2: f = (1 - 0.205) / 2.
        assert!((h.first - 0.3975).abs() < 1e-4, "{h:?}");
        assert!((h.last.expect("ends") - 0.6025).abs() < 1e-4, "{h:?}");
        // Deepest mid-tick: out through the near side, 0.025 + 0.005 m.
        assert!((h.depth - 0.03).abs() < 1e-4, "{h:?}");
    }

    #[test]
    fn a_turning_body_is_confirmed_on_its_true_motion() {
        // Spinning a quarter turn in place: the corner reaches a ball 0.22 m ahead-left, which
        // the straight cast with the allowance flags and the confirmation must place.
        let car = Cuboid::new(Vector::new(0.2, 0.125));
        let ball = Ball::new(0.01);
        let r = 0.2f64.hypot(0.125);
        let m = Motion {
            a: Place { x: 0.0, y: 0.0, phi: 0.0 },
            b: Place { x: 0.0, y: 0.0, phi: std::f64::consts::FRAC_PI_2 },
            radius: r,
        };
        let o = still(0.0, 0.225, 0.0, 0.0);
        let h = check(&m, &car, &o, &ball).expect("corner sweeps the ball");
        assert!(h.first > 0.0 && h.first < 1.0, "{h:?}");
        assert!(touching(&m, &car, &o, &ball, h.first));
        assert!(!touching(&m, &car, &o, &ball, h.first - 1e-3));
        // A ball just beyond the corner's circle is never touched.
        let far = still(0.0, r + 0.02, 0.0, 0.0);
        assert!(check(&m, &car, &far, &ball).is_none());
    }
}
