use super::*;
use crate::model::{dynamics, OMEGA, VX, VY};
use std::f64::consts::{FRAC_PI_6, TAU};

fn paper_car() -> LimitCar {
    LimitCar::new(VehicleParams::default(), FRAC_PI_6)
}

/// A regular polygon of `n` vertices on a circle of radius `r`, anticlockwise.
fn circle(r: f64, n: usize) -> Vec<[f64; 2]> {
    (0..n).map(|i| (TAU * i as f64 / n as f64).sin_cos()).map(|(s, c)| [r * c, r * s]).collect()
}

#[test]
fn a_steady_state_is_a_rest_point_of_eq4() {
    let env = Envelope::new(VehicleParams::default(), FRAC_PI_6);
    for (v, kappa) in [(1.0, 1.2), (2.0, -0.9), (3.0, 0.3), (4.5, -0.1), (0.5, 1.6)] {
        let c = env.steady(v, kappa).expect("a steady state");
        let x = [0.0, 0.0, 0.0, c.vx, c.vy, c.omega];
        let xdot = dynamics(&env.p, &x, &[c.d, c.delta], 0.0);
        for k in [VX, VY, OMEGA] {
            assert!(xdot[k].abs() < 1e-9, "v {v} kappa {kappa}: d/dt x[{k}] = {}", xdot[k]);
        }
        assert!((c.vx.hypot(c.vy) - v).abs() < 1e-12);
        assert!((c.omega - kappa * v).abs() < 1e-12);
        assert_eq!(c.delta.signum(), kappa.signum(), "steers into the bend");
    }
}

/// Rear tyre peaking at D_r for α_r = 0.01 (C = 2, B = 100), a front too strong to bind, no
/// lock to speak of and a drivetrain that holds 32 m/s: the rear's grip sets the limit.
fn rear_limited() -> LimitCar {
    let p = VehicleParams {
        br: 100.0,
        cr: 2.0,
        bf: 100.0,
        cf: 2.0,
        df: 1e4,
        cm1: 1000.0,
        ..VehicleParams::default()
    };
    LimitCar::new(p, 1.4)
}

#[test]
fn a_circle_at_the_grip_limit_is_driven_at_the_rear_tyres_peak() {
    let car = rear_limited();
    let p = car.vehicle;
    let (r, n) = (20.0, 2000);
    let lap = LimitLap::closed(&circle(r, n), &car).expect("a limit lap");
    // Closed form: the rear carries m vx ω lf / L = D_r with α_r at the peak, 0.01 rad;
    // tan α_r = (κ lr − sin β)/cos β gives β, and vx = V cos β, ω = V κ.
    let (kappa, l, t) = (1.0 / r, p.lf + p.lr, 0.01_f64.tan());
    let beta = (kappa * p.lr / (1.0 + t * t).sqrt()).asin() - t.atan();
    let v = (p.dr * l / (p.m * kappa * p.lf * beta.cos())).sqrt();
    for i in 0..n {
        assert_eq!(lap.binding[i], Binding::Grip, "sample {i}");
        assert!((lap.v[i] / v - 1.0).abs() < 1e-9, "sample {i}: {} against {v}", lap.v[i]);
    }
    // a_lat = v²/R is the axle's: D_r over its share of the mass, lf / L.
    let a_lat = p.dr * l / (p.m * p.lf);
    assert!((v * v / r / a_lat - 1.0).abs() < 1e-4);
    let closed = TAU * r / v;
    assert!((lap.time_s / closed - 1.0).abs() < 1e-6, "{} s against {closed} s", lap.time_s);
}

#[test]
fn a_long_straight_reaches_the_top_speed_as_the_drivetrain_ode_does() {
    let car = paper_car();
    let p = car.vehicle;
    let (ds, n) = (0.05, 4001);
    let points: Vec<[f64; 2]> = (0..n).map(|i| [ds * i as f64, 0.0]).collect();
    let run = LimitLap::standing_start(&points, &car).expect("a profile");
    let top = p.top_speed();
    assert!((top - 4.90).abs() < 0.005, "top speed {top}");
    assert!((run.v[n - 1] / top - 1.0).abs() < 1e-6, "{} at 200 m", run.v[n - 1]);
    // Times at each sample from the profile.
    let mut at = vec![0.0; n];
    for i in 1..n {
        at[i] = at[i - 1] + 2.0 * ds / (run.v[i - 1] + run.v[i]);
    }
    // Eq. (4) at d = 1 straight ahead from rest, RK4 in time.
    let f = |x: &[f64; 6]| dynamics(&p, x, &[1.0, 0.0], 0.1);
    let (mut x, mut time, dt) = ([0.0; 6], 0.0, 1e-4);
    for target in [1.0, 5.0, 10.0, 20.0, 50.0, 100.0] {
        while x[0] < target {
            let k1 = f(&x);
            let k2 = f(&std::array::from_fn(|k| x[k] + 0.5 * dt * k1[k]));
            let k3 = f(&std::array::from_fn(|k| x[k] + 0.5 * dt * k2[k]));
            let k4 = f(&std::array::from_fn(|k| x[k] + dt * k3[k]));
            x = std::array::from_fn(|k| {
                x[k] + dt / 6.0 * (k1[k] + 2.0 * k2[k] + 2.0 * k3[k] + k4[k])
            });
            time += dt;
        }
        let i = (target / ds).round() as usize;
        assert!((at[i] - time).abs() < 1e-3, "{target} m: {} s against the ODE's {time} s", at[i]);
        assert!((run.v[i] - x[VX]).abs() < 1e-3, "{target} m: {} against {}", run.v[i], x[VX]);
    }
}

#[test]
fn a_circle_tighter_than_the_lock_is_limited_by_the_lock() {
    let car = paper_car();
    let env = Envelope::new(car.vehicle, car.max_steer_rad);
    let (p, k_lock) = (car.vehicle, env.kappa_lock());
    // Closed form of the kinematic bicycle at walking pace: tan δ = κ L / √(1 − κ² lr²).
    let l = p.lf + p.lr;
    for kappa in [0.5, 1.0, 0.99 * k_lock] {
        let c = env.steady(1e-3, kappa).expect("walking pace");
        let kinematic = (kappa * l / (1.0 - kappa * kappa * p.lr * p.lr).sqrt()).atan();
        assert!((c.delta - kinematic).abs() < 1e-6, "kappa {kappa}: {} vs {kinematic}", c.delta);
    }
    // Just inside the lock: a crawl, at full lock; just beyond it: no lap.
    let r = 1.02 / k_lock;
    let lap = LimitLap::closed(&circle(r, 400), &car).expect("a limit lap");
    let v = lap.v[0];
    assert!(v > 0.0 && v < 1.0, "{v} m/s on a {r:.3} m circle");
    assert!(lap.binding.iter().all(|&b| b == Binding::Lock));
    let c = env.steady(v, 1.0 / r).expect("the limit's steady state");
    assert!((c.delta - car.max_steer_rad).abs() < 1e-6, "delta {}", c.delta);
    let err = LimitLap::closed(&circle(0.98 / k_lock, 400), &car).unwrap_err();
    assert!(matches!(err, LimitError::TooTight { sample: 0, .. }), "{err}");
    // A wider lock lets the same circle go faster.
    let wider = LimitCar { max_steer_rad: 0.6, ..car };
    assert!(LimitLap::closed(&circle(r, 400), &wider).unwrap().v[0] > 1.5 * v);
}

fn paper_track(n: u8) -> Track {
    let text = match n {
        1 => include_str!("../../tracks/paper-track1.csv"),
        2 => include_str!("../../tracks/paper-track2.csv"),
        _ => include_str!("../../tracks/paper-track3.csv"),
    };
    Track::from_csv_str("t", text, Track::DEFAULT_SPACING).expect("paper track")
}

#[test]
fn the_limit_lap_is_periodic_and_within_the_limits() {
    let car = paper_car();
    let lap = LimitLap::of_track(&paper_track(1), &car).expect("a limit lap");
    let n = lap.points.len();
    for i in 0..n {
        assert!(lap.v[i] <= lap.v_limit[i], "sample {i}");
    }
    let (lo, _) = lap.speed_range();
    let lowest = lap.v_limit.iter().copied().fold(f64::INFINITY, f64::min);
    assert_eq!(lo, lowest);
    // The same line from another sample: the same lap.
    let mut turned = lap.points.clone();
    turned.rotate_left(n / 3);
    let again = LimitLap::closed(&turned, &car).unwrap();
    assert!((again.time_s / lap.time_s - 1.0).abs() < 1e-9, "{} vs {}", again.time_s, lap.time_s);
}

#[test]
fn the_limit_lap_is_the_fastest_line_of_the_grid_and_beats_minimum_curvature() {
    let car = paper_car();
    for n in 1..=3 {
        let t = paper_track(n);
        let lap = LimitLap::of_track(&t, &car).expect("a limit lap");
        let lambda = lap.line_lambda.expect("a track's line");
        let laps: Vec<(f64, f64)> = LINE_LAMBDAS
            .iter()
            .filter_map(|&l| LimitLap::of_line(&t, &car, l).ok().map(|x| (l, x.time_s)))
            .collect();
        assert!(laps.iter().all(|&(_, x)| lap.time_s <= x), "track {n}: {laps:?}");
        assert!(laps.contains(&(lambda, lap.time_s)), "track {n}: {lambda} {laps:?}");
        // This car is drivetrain-limited: a shorter line than minimum curvature wins (measured
        // 1-2 s a lap on the paper's tracks).
        let mc = LimitLap::of_min_curvature_line(&t, &car).expect("a lap").time_s;
        assert!(lambda > 0.0 && lap.time_s < mc - 0.5, "track {n}: {} vs {mc}", lap.time_s);
        assert!(lap.length_m < LimitLap::of_min_curvature_line(&t, &car).unwrap().length_m);
    }
}
