//! A car's lidar scan in the world as it stands: the walls, the obstacles and the other
//! running cars (a finished or retired car has left the track, as it has for the collisions).

use super::collide::Place;
use super::lidar::{Lidar, NoiseKey, Scene, Walls};
use super::World;
use crate::model::{PHI, PX, PY};

impl World {
    /// The scan of car `car`'s lidar at this tick, from the true poses, into `out`; `walls`
    /// must be this world's track's ([`Walls::new`]). Noise, if the lidar has any, is keyed
    /// by `seed`, this tick and the car. `others` is scratch.
    pub fn scan(
        &self,
        car: usize,
        (lidar, walls): (&Lidar, &Walls),
        seed: u64,
        others: &mut Vec<Place>,
        out: &mut Vec<f32>,
    ) {
        let place = |x: &crate::model::State| Place { x: x[PX], y: x[PY], phi: x[PHI] };
        others.clear();
        let field = self.cars.iter().enumerate();
        others.extend(field.filter(|(j, c)| *j != car && c.running()).map(|(_, c)| place(&c.x)));
        let scene = Scene {
            walls,
            obstacles: &self.obstacles,
            body: &self.shapes.car,
            body_radius: self.shapes.car_radius,
            others,
        };
        let me = self.cars.get(car).map_or(Place { x: 0.0, y: 0.0, phi: 0.0 }, |c| place(&c.x));
        lidar.scan(&scene, &me, NoiseKey { seed, tick: self.tick, car }, out);
    }
}
