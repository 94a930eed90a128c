//! A car's lidar scan in the world as it stands: the walls, the obstacles and the other
//! running cars (a finished or retired car has left the track, as it has for the collisions).
//!
//! [`scan_among`] is the one place the scene of a scan is put together: [`World::scan`] calls
//! it with the world's poses, and a run folder's scans are recomputed with it from the
//! telemetry (`crate::race::scans`), so that the two cannot drift apart.

use super::collide::{car_shape, Place};
use super::lidar::{Lidar, NoiseKey, Scene, Walls};
use super::{Body, World};
use crate::model::{PHI, PX, PY};
use crate::track::Obstacle;

impl World {
    /// The scan of car `car`'s lidar at this tick, from the true poses, into `out`; `walls`
    /// must be this world's track's ([`Walls::new`]). Noise, if the lidar has any, is keyed
    /// by `seed`, this tick and the car. `others` is scratch.
    pub fn scan(
        &self,
        car: usize,
        lidar: (&Lidar, &Walls),
        seed: u64,
        others: &mut Vec<Place>,
        out: &mut Vec<f32>,
    ) {
        let place = |x: &crate::model::State| Place { x: x[PX], y: x[PY], phi: x[PHI] };
        others.clear();
        let field = self.cars.iter().enumerate();
        others.extend(field.filter(|(j, c)| *j != car && c.running()).map(|(_, c)| place(&c.x)));
        let me = self.cars.get(car).map_or(Place { x: 0.0, y: 0.0, phi: 0.0 }, |c| place(&c.x));
        let key = NoiseKey { seed, tick: self.tick, car };
        scan_among(lidar, (&self.obstacles, &self.body), &me, others, key, out);
    }
}

/// One scan from the car at `me` (its lidar, the track's walls), among the `obstacles` and the
/// other cars on the track at `others` (boxes of `body`), into `out`; see [`Lidar::scan`].
pub fn scan_among(
    (lidar, walls): (&Lidar, &Walls),
    (obstacles, body): (&[Obstacle], &Body),
    me: &Place,
    others: &[Place],
    key: NoiseKey,
    out: &mut Vec<f32>,
) {
    let (shape, body_radius) = car_shape(body);
    let scene = Scene { walls, obstacles, body: &shape, body_radius, others };
    lidar.scan(&scene, me, key, out);
}
