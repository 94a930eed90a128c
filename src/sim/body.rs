//! The car body: the 0.40 m × 0.25 m box every part of the race measures a car by (the
//! collisions, the track limits, the obstacle clearances, the live view).

use serde::Serialize;

use crate::track::Obstacle;

/// The car body, centred on the CoG: 0.40 m × 0.25 m.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Body {
    pub length: f64,
    pub width: f64,
}

impl Default for Body {
    fn default() -> Self {
        Self { length: 0.40, width: 0.25 }
    }
}

impl Body {
    /// The four corners at pose (x, y, phi).
    pub fn corners(&self, x: f64, y: f64, phi: f64) -> [[f64; 2]; 4] {
        let (s, c) = phi.sin_cos();
        let (hl, hw) = (0.5 * self.length, 0.5 * self.width);
        [(hl, hw), (hl, -hw), (-hl, -hw), (-hl, hw)]
            .map(|(a, b)| [x + a * c - b * s, y + a * s + b * c])
    }

    /// Distance from the body to a circle's edge (negative: penetration depth).
    pub fn clearance(&self, x: f64, y: f64, phi: f64, o: &Obstacle) -> f64 {
        let (s, c) = phi.sin_cos();
        let (dx, dy) = (o.x - x, o.y - y);
        // The obstacle centre in the body frame, then the nearest point of the box to it.
        let (lx, ly) = (dx * c + dy * s, -dx * s + dy * c);
        let (hl, hw) = (0.5 * self.length, 0.5 * self.width);
        let (qx, qy) = (lx.clamp(-hl, hl), ly.clamp(-hw, hw));
        let outside = ((lx - qx).powi(2) + (ly - qy).powi(2)).sqrt();
        let inside = if outside == 0.0 { -(hl - lx.abs()).min(hw - ly.abs()) } else { 0.0 };
        outside + inside - o.radius
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn body_corners_and_clearance() {
        let b = Body::default();
        let c = b.corners(1.0, 2.0, 0.0);
        assert_eq!(c[0], [1.2, 2.125]);
        let o = Obstacle { x: 2.0, y: 2.0, radius: 0.5 };
        assert!((b.clearance(1.0, 2.0, 0.0, &o) - 0.3).abs() < 1e-12);
        // Rotated a quarter turn the box is 0.125 long towards the obstacle.
        let r = b.clearance(1.0, 2.0, std::f64::consts::FRAC_PI_2, &o);
        assert!((r - 0.375).abs() < 1e-12, "{r}");
        let inside = Obstacle { x: 1.0, y: 2.0, radius: 0.1 };
        assert!(b.clearance(1.0, 2.0, 0.0, &inside) < -0.1);
    }
}
