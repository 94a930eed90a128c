//! The cost of one lidar scan (`src/sim/lidar.rs`): 1080 beams over 4.7 rad, 10 m, from the
//! front of a car on the centre line of each paper track, heading along it: the walls only,
//! and the walls with three other cars 1 m, 2 m and 3 m ahead. Each iteration scans from 16
//! places spread over the lap (criterion's throughput is scans per second). The baseline in
//! the same run: the same 1080 beams as parry2d ray casts against the walls as one polyline,
//! through parry's BVH.
//!
//! Run: `cargo bench --bench lidar_scan`.

use std::hint::black_box;

use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use parry2d::math::Vector;
use parry2d::query::{Ray, RayCast};
use parry2d::shape::{Cuboid, Polyline};
use pitwall::sim::collide::Place;
use pitwall::sim::lidar::{Lidar, LidarSpec, NoiseKey, Scene, Walls};
use pitwall::track::Track;

const PLACES: usize = 16;

fn bench(c: &mut Criterion) {
    let spec = LidarSpec::default();
    let lidar = Lidar::new(spec);
    let body = Cuboid::new(Vector::new(0.2, 0.125));
    let key = NoiseKey { seed: 1, tick: 0, car: 0 };
    let mut group = c.benchmark_group("scan_1080");
    group.throughput(Throughput::Elements(PLACES as u64));
    for name in ["paper-track1", "paper-track2", "paper-track3"] {
        let path = format!("{}/tracks/{name}.csv", env!("CARGO_MANIFEST_DIR"));
        let text = std::fs::read_to_string(&path).unwrap();
        let track = Track::from_csv_str(name, &text, Track::DEFAULT_SPACING).unwrap();
        let walls = Walls::new(&track);
        let place = |s: f64| {
            let i = track.index_at(s.rem_euclid(track.length()));
            let [x, y] = track.point(i);
            Place { x, y, phi: track.heading(i) }
        };
        let places: Vec<(Place, Vec<Place>)> = (0..PLACES)
            .map(|k| {
                let s = k as f64 * track.length() / PLACES as f64;
                (place(s), (1..=3).map(|d| place(s + d as f64)).collect())
            })
            .collect();
        let mut out = Vec::with_capacity(spec.beams);
        for (label, with_cars) in [("walls", false), ("walls_and_3_cars", true)] {
            group.bench_function(format!("{name}/{label}"), |b| {
                b.iter(|| {
                    for (me, others) in &places {
                        let others: &[Place] = if with_cars { others } else { &[] };
                        let scene = Scene {
                            walls: &walls,
                            obstacles: &[],
                            body: &body,
                            body_radius: 0.236,
                            others,
                        };
                        lidar.scan(&scene, black_box(me), key, &mut out);
                        black_box(&out);
                    }
                })
            });
        }
        let edges = track.boundaries();
        let (mut vertices, mut indices) = (Vec::new(), Vec::new());
        for edge in [&edges.left, &edges.right] {
            let (start, n) = (vertices.len() as u32, edge.len() as u32);
            vertices.extend(edge.iter().map(|p| Vector::new(p[0] as f32, p[1] as f32)));
            indices.extend((0..n).map(|i| [start + i, start + (i + 1) % n]));
        }
        let polyline = Polyline::new(vertices, Some(indices));
        group.bench_function(format!("{name}/parry_polyline_baseline"), |b| {
            b.iter(|| {
                for (me, _) in &places {
                    let (s, c) = me.phi.sin_cos();
                    let o = Vector::new((me.x + 0.2 * c) as f32, (me.y + 0.2 * s) as f32);
                    out.clear();
                    for i in 0..spec.beams {
                        let a = me.phi + spec.beam_angle(i);
                        let ray = Ray::new(o, Vector::new(a.cos() as f32, a.sin() as f32));
                        let t = polyline.cast_local_ray(&ray, spec.range_m as f32, true);
                        out.push(t.unwrap_or(spec.range_m as f32));
                    }
                    black_box(&out);
                }
            })
        });
    }
    group.finish();
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(20).measurement_time(std::time::Duration::from_secs(3));
    targets = bench
}
criterion_main!(benches);
