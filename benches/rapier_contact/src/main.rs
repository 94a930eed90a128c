//! What contact costs a tick: pitwall's physical response (the world's step with
//! `contact = "physical"` and walls, less the same step under `ghost`) against rapier2d 0.36
//! doing the same job as the contact layer: the cars' poses and velocities copied into its
//! bodies, one pipeline step of Ts (continuous collision detection on, the track's edges as
//! fixed polylines, the same restitution and friction), and the velocities read back.
//!
//! The scenes are those of `cargo bench --bench race_throughput`'s "Server step alone"
//! table: pure-pursuit cars that do not see each other on the paper's track 1 with its
//! obstacles, from the grid, so that under physical contact they run into each other and
//! bounce. Each tick, rapier is set to the state the physical world steps from, so both
//! resolve the same contacts. Best of three runs of 900 ticks per field size.

use std::path::Path;
use std::sync::Arc;
use std::time::{Duration, Instant};

use pitwall::control::pure_pursuit::PurePursuitTuning;
use pitwall::control::view::step_car;
use pitwall::control::Controller;
use pitwall::model::{Plant, State, VehicleParams, OMEGA, PHI, PX, PY, VX, VY};
use pitwall::scenario::{embedded, parse_scenario};
use pitwall::sim::{Body, CarSpec, ContactPolicy, RaceRules, World};
use pitwall::track::Track;
use rapier2d::prelude::*;

const TICKS: usize = 900;
const RESTITUTION: f64 = 0.3;
const FRICTION: f64 = 0.5;

/// rapier's side: the cars as dynamic boxes, the edges and obstacles fixed.
struct Rapier {
    bodies: RigidBodySet,
    colliders: ColliderSet,
    cars: Vec<RigidBodyHandle>,
    pipeline: PhysicsPipeline,
    params: IntegrationParameters,
    islands: IslandManager,
    broad: BroadPhaseBvh,
    narrow: NarrowPhase,
    joints: ImpulseJointSet,
    multibody: MultibodyJointSet,
    soft: SoftBodySet,
    ccd: CCDSolver,
}

impl Rapier {
    fn new(track: &Track, obstacles: &[pitwall::track::Obstacle], n: usize, ts: f64) -> Self {
        let (mut bodies, mut colliders) = (RigidBodySet::new(), ColliderSet::new());
        let ground = bodies.insert(RigidBodyBuilder::fixed());
        let b = track.boundaries();
        for edge in [&b.left, &b.right] {
            let mut pts: Vec<Vector> =
                edge.iter().map(|p| Vector::new(p[0] as f32, p[1] as f32)).collect();
            pts.push(pts[0]);
            let wall = ColliderBuilder::polyline(pts, None)
                .restitution(RESTITUTION as f32)
                .friction(FRICTION as f32);
            colliders.insert_with_parent(wall, ground, &mut bodies);
        }
        for o in obstacles {
            let ball = ColliderBuilder::ball(o.radius as f32)
                .translation(Vector::new(o.x as f32, o.y as f32))
                .restitution(RESTITUTION as f32)
                .friction(FRICTION as f32);
            colliders.insert_with_parent(ball, ground, &mut bodies);
        }
        let (body, vehicle) = (Body::default(), VehicleParams::default());
        let (hl, hw) = (0.5 * body.length, 0.5 * body.width);
        let cars = (0..n)
            .map(|_| {
                let h = bodies.insert(RigidBodyBuilder::dynamic().ccd_enabled(true));
                let car = ColliderBuilder::cuboid(hl as f32, hw as f32)
                    .density((vehicle.m / (4.0 * hl * hw)) as f32)
                    .restitution(RESTITUTION as f32)
                    .friction(FRICTION as f32);
                colliders.insert_with_parent(car, h, &mut bodies);
                h
            })
            .collect();
        let params = IntegrationParameters { dt: ts as f32, ..IntegrationParameters::default() };
        Rapier {
            bodies,
            colliders,
            cars,
            pipeline: PhysicsPipeline::new(),
            params,
            islands: IslandManager::new(),
            broad: BroadPhaseBvh::new(),
            narrow: NarrowPhase::new(),
            joints: ImpulseJointSet::new(),
            multibody: MultibodyJointSet::new(),
            soft: SoftBodySet::new(),
            ccd: CCDSolver::new(),
        }
    }

    /// Copies the states in (velocities from the body frame to the world's), steps once, and
    /// reads the velocities back into `out`, as the plant would need them.
    fn step(&mut self, states: &[State], out: &mut [[f64; 3]]) {
        for (h, x) in self.cars.iter().zip(states) {
            let (s, c) = x[PHI].sin_cos();
            let body = &mut self.bodies[*h];
            body.set_translation(Vector::new(x[PX] as f32, x[PY] as f32), true);
            body.set_rotation(Rotation::new(x[PHI] as f32), true);
            let v = Vector::new((x[VX] * c - x[VY] * s) as f32, (x[VX] * s + x[VY] * c) as f32);
            body.set_linvel(v, true);
            body.set_angvel(x[OMEGA] as f32, true);
        }
        self.pipeline.step(
            Vector::ZERO,
            &self.params,
            &mut self.islands,
            &mut self.broad,
            &mut self.narrow,
            &mut self.bodies,
            &mut self.colliders,
            &mut self.joints,
            &mut self.multibody,
            &mut self.soft,
            &mut self.ccd,
            &(),
            &(),
        );
        for (h, o) in self.cars.iter().zip(out.iter_mut()) {
            let b = &self.bodies[*h];
            let v = b.linvel();
            *o = [v.x as f64, v.y as f64, b.angvel() as f64];
        }
    }
}

/// Best of three: µs per tick of the ghost step, the physical step, and rapier's step on
/// the physical world's states, `n` cars.
fn run(n: usize) -> (f64, f64, f64) {
    let path = Path::new("scenarios/paper-track1-obstacles.toml");
    let scenario = parse_scenario(path, &embedded::read(path).unwrap(), embedded::read).unwrap();
    let track: Arc<Track> = scenario.track.clone();
    let rules = |contact| RaceRules {
        laps: None,
        time_limit_s: 1e9,
        stuck_after_s: 1e9,
        contact,
        ..RaceRules::default()
    };
    let physical =
        ContactPolicy::Physical { restitution: RESTITUTION, friction: FRICTION, walls: true };
    let mut best = (f64::INFINITY, f64::INFINITY, f64::INFINITY);
    for _ in 0..3 {
        let world = |contact| {
            let cars =
                (0..n).map(|i| CarSpec { id: format!("c{i}"), profile: "pp".into() }).collect();
            let plant = Plant::new(VehicleParams::default());
            World::new(track.clone(), scenario.obstacles.clone(), plant, rules(contact), cars)
                .unwrap()
        };
        let (mut ghost, mut phys) = (world(ContactPolicy::Ghost), world(physical));
        let mut rapier = Rapier::new(&track, &scenario.obstacles, n, scenario.ts);
        let driver = || {
            Controller::pure_pursuit(
                PurePursuitTuning::default(),
                VehicleParams::default(),
                track.clone(),
            )
        };
        let (mut dg, mut dp): (Vec<Controller>, Vec<Controller>) =
            ((0..n).map(|_| driver()).collect(), (0..n).map(|_| driver()).collect());
        let (mut ug, mut up) = (vec![[0.0, 0.0]; n], vec![[0.0, 0.0]; n]);
        let mut vel = vec![[0.0; 3]; n];
        let (mut tg, mut tp, mut tr) = (Duration::ZERO, Duration::ZERO, Duration::ZERO);
        for _ in 0..TICKS {
            for (w, d, u) in [(&ghost, &mut dg, &mut ug), (&phys, &mut dp, &mut up)] {
                for (i, c) in d.iter_mut().enumerate() {
                    let me = ("", w.observation(i).unwrap(), u[i]);
                    u[i] = step_car(c, me, (0, w.time()), &[], &[], None).u;
                }
            }
            let states: Vec<State> = (0..n).map(|i| phys.observation(i).unwrap()).collect();
            let t0 = Instant::now();
            std::hint::black_box(ghost.step(&ug));
            let t1 = Instant::now();
            std::hint::black_box(phys.step(&up));
            let t2 = Instant::now();
            rapier.step(&states, &mut vel);
            let t3 = Instant::now();
            std::hint::black_box(&vel);
            (tg, tp, tr) = (tg + (t1 - t0), tp + (t2 - t1), tr + (t3 - t2));
        }
        let us = |d: Duration| d.as_secs_f64() * 1e6 / TICKS as f64;
        best = (best.0.min(us(tg)), best.1.min(us(tp)), best.2.min(us(tr)));
    }
    best
}

fn main() {
    std::env::set_current_dir(Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")).unwrap();
    println!(
        "Contact per tick: pitwall's physical response against rapier2d 0.36 as the contact layer"
    );
    println!(
        "(best of 3 x {TICKS} ticks; µs per tick; pitwall's response = physical step - ghost step)"
    );
    println!(
        "{:>5} {:>12} {:>12} {:>14} {:>12} {:>16}",
        "cars", "ghost", "physical", "pitwall resp.", "rapier", "rapier / resp."
    );
    for n in [1, 4, 16, 32] {
        let (g, p, r) = run(n);
        let resp = (p - g).max(1e-3);
        println!("{n:>5} {g:>12.1} {p:>12.1} {resp:>14.1} {r:>12.1} {:>15.1}x", r / resp);
    }
}
