use super::*;

fn sample_points() -> Vec<(State, Input)> {
    vec![
        ([1.0, -2.0, 0.3, 3.0, 0.2, 0.5], [0.7, 0.2]),
        ([0.0, 0.0, -1.2, 4.5, -0.3, -1.5], [0.2, -0.4]),
        ([5.0, 1.0, 2.0, 1.2, 0.05, 0.1], [1.0, 0.05]),
        ([0.0, 0.0, 0.0, 0.2, 0.0, 0.0], [0.5, 0.3]), // below the vx floor
    ]
}

#[test]
fn jacobians_match_finite_differences() {
    let p = VehicleParams::default();
    let floor = 0.5;
    for (x, u) in sample_points() {
        let (f0, a, b) = dynamics_jacobians(&p, &x, &u, floor);
        assert_eq!(f0, dynamics(&p, &x, &u, floor));
        let h = 1e-6;
        for j in 0..NX {
            let mut xp = x;
            let mut xm = x;
            xp[j] += h;
            xm[j] -= h;
            let (fp, fm) = (dynamics(&p, &xp, &u, floor), dynamics(&p, &xm, &u, floor));
            for i in 0..NX {
                let fd = (fp[i] - fm[i]) / (2.0 * h);
                assert!(
                    (fd - a[i][j]).abs() <= 1e-5 * (1.0 + fd.abs()),
                    "A[{i}][{j}] at {x:?}: analytic {} vs fd {fd}",
                    a[i][j]
                );
            }
        }
        for j in 0..NU {
            let mut up = u;
            let mut um = u;
            up[j] += h;
            um[j] -= h;
            let (fp, fm) = (dynamics(&p, &x, &up, floor), dynamics(&p, &x, &um, floor));
            for i in 0..NX {
                let fd = (fp[i] - fm[i]) / (2.0 * h);
                assert!(
                    (fd - b[i][j]).abs() <= 1e-5 * (1.0 + fd.abs()),
                    "B[{i}][{j}]: analytic {} vs fd {fd}",
                    b[i][j]
                );
            }
        }
    }
}

#[test]
fn small_sin_cos_agrees_with_libm() {
    for i in -20000..=20000 {
        let x = f64::from(i) * (std::f64::consts::FRAC_PI_2 / 20000.0);
        let (s, c) = small_sin_cos(x);
        assert!((s - x.sin()).abs() <= 4.0 * f64::EPSILON * x.abs(), "sin {x}: {s} vs {}", x.sin());
        assert!((c - x.cos()).abs() <= 4.0 * f64::EPSILON, "cos {x}: {c} vs {}", x.cos());
    }
    assert_eq!(small_sin_cos(2.0), 2.0f64.sin_cos());
}

#[test]
fn heading_rotation_matches_sin_cos_along_a_rollout() {
    let pred = Prediction::new(VehicleParams::default(), 0.033);
    let mut x: State = [0.0, 0.0, 2.9, 3.0, 0.1, 2.5];
    let mut h = x[PHI].sin_cos();
    for k in 0..200 {
        let (xn, _, hn) = pred.rollout_heading(&x, &[0.6, 0.3], h);
        let plain = pred.step(&x, &[0.6, 0.3]);
        assert!(xn.iter().zip(&plain).all(|(a, b)| (a - b).abs() < 1e-12), "step {k}");
        let exact = xn[PHI].sin_cos();
        assert!((hn.0 - exact.0).abs() < 1e-13 && (hn.1 - exact.1).abs() < 1e-13, "step {k}");
        x = xn;
        h = hn;
    }
}

#[test]
fn the_fused_rollout_gives_the_bits_of_the_portable_one() {
    // `Prediction::rollout` runs with FMA instructions where the CPU has them; the same
    // code without them calls libm's fma. Both round once, so the bits must agree.
    let pred = Prediction::new(VehicleParams::default(), 0.033);
    let n = 60;
    let u: Vec<f64> = (0..n)
        .flat_map(|k| [0.6 + 0.3 * (k as f64 * 0.3).cos(), 0.4 * (k as f64 * 0.2).sin()])
        .collect();
    let (lo, hi) = ([-1.0, -1.0], [2.0, 1.0]);
    let x0 = [1.0, -2.0, 0.3, 2.5, 0.1, 0.4];
    let run = |fused: bool| {
        let (mut xs, mut f) = (vec![[0.0; NX]; n + 1], vec![Forces::default(); n]);
        let (mut a, mut b, mut d) =
            (vec![[[0.0; NX]; NX]; n], vec![[[0.0; NU]; NX]; n], vec![SlipPartials::default(); n]);
        if fused {
            pred.rollout(&x0, &u, &lo, &hi, &mut xs, &mut f);
            pred.jacobians_along(&xs, &u, &lo, &hi, &f, (&mut a, &mut b, &mut d));
        } else {
            pred.rollout_stages(&x0, &u, &lo, &hi, &mut xs, &mut f);
            pred.jacobians_stages(&xs, &u, &lo, &hi, &f, (&mut a, &mut b, &mut d));
        }
        (xs, a, b)
    };
    let (fused, portable) = (run(true), run(false));
    assert!(fused.0.iter().all(|x| x.iter().all(|v| v.is_finite())));
    assert_eq!(fused, portable);
}

#[test]
fn discrete_jacobians_are_euler_of_continuous() {
    let pred = Prediction::new(VehicleParams::default(), 0.033);
    let (x, u) = sample_points()[0];
    let (xn, ad, bd) = pred.step_jacobians(&x, &u);
    assert_eq!(xn, pred.step(&x, &u));
    // The exact model's Jacobians: the prediction's tabulated curves agree with their
    // formulas to a few ulps, their slopes to about 1e-13.
    let (_, a, b) = dynamics_jacobians(pred.params(), &x, &u, pred.vx_floor);
    for i in 0..NX {
        for j in 0..NX {
            let expect = f64::from(u8::from(i == j)) + 0.033 * a[i][j];
            assert!((ad[i][j] - expect).abs() < 1e-12 * (1.0 + expect.abs()), "A[{i}][{j}]");
        }
        for j in 0..NU {
            let expect = 0.033 * b[i][j];
            assert!((bd[i][j] - expect).abs() < 1e-12 * (1.0 + expect.abs()), "B[{i}][{j}]");
        }
    }
}

#[test]
fn standing_start_at_full_throttle_reaches_top_speed() {
    let plant = Plant::new(VehicleParams::default());
    let mut x = [0.0; NX];
    for _ in 0..(15.0 / 0.033) as usize {
        x = plant.advance(&x, &[1.0, 0.0], 0.033);
        assert!(x.iter().all(|v| v.is_finite()));
    }
    assert!((x[VX] - 4.9).abs() < 0.05, "top speed {}", x[VX]);
    assert!((x[VX] - plant.params.top_speed()).abs() < 1e-3);
    assert!(x[PY].abs() < 1e-9 && x[PHI].abs() < 1e-9, "drove straight: {x:?}");
}

#[test]
fn coast_down_stops_and_stays_stopped() {
    let plant = Plant::new(VehicleParams::default());
    let mut x = [0.0, 0.0, 0.0, 4.0, 0.0, 0.0];
    let mut stopped_at = None;
    for k in 0..(20.0 / 0.033) as usize {
        x = plant.advance(&x, &[0.0, 0.1], 0.033);
        assert!(x.iter().all(|v| v.is_finite()), "{x:?}");
        assert!(x[VX] >= 0.0, "reversed: {x:?}");
        if x[VX] < 1e-9 && stopped_at.is_none() {
            stopped_at = Some(k);
        }
    }
    let k = stopped_at.expect("car never stopped");
    assert!(k as f64 * 0.033 < 5.0, "took {} s to stop", k as f64 * 0.033);
    let parked = x;
    for _ in 0..100 {
        x = plant.advance(&x, &[0.0, 0.3], 0.033);
    }
    assert_eq!(x[VX], 0.0);
    assert!((x[PX] - parked[PX]).abs() < 1e-9 && (x[PY] - parked[PY]).abs() < 1e-9);
}

#[test]
fn low_throttle_from_standstill_never_reverses_or_nans() {
    let plant = Plant::new(VehicleParams::default());
    for d in [0.0, 0.05, 0.1, 0.2, 0.4] {
        let mut x = [0.0; NX];
        for _ in 0..300 {
            x = plant.advance(&x, &[d, 0.5], 0.033);
            assert!(x.iter().all(|v| v.is_finite()) && x[VX] >= 0.0, "d={d}: {x:?}");
        }
    }
}

/// The reverse gear: from rest, full reverse with the wheels turned backs the car along an
/// arc at no more than `REVERSE_MPS`, turning it the other way from forward; let off, it stops
/// and stays stopped; and any duty >= 0 gives the bits the plant gave before reverse existed
/// (the same substep, since no stage's duty is negative).
#[test]
fn reverse_backs_the_car_at_walking_pace_and_stops_when_let_off() {
    let plant = Plant::new(VehicleParams::default());
    let back = |x: &mut State, delta: f64, s: f64| {
        for _ in 0..(s / 0.033) as usize {
            *x = plant.advance(x, &[-1.0, delta], 0.033);
            assert!(x.iter().all(|v| v.is_finite()), "{x:?}");
            assert!(x[VX] >= -Plant::REVERSE_MPS && x[VX] <= 0.0, "{x:?}");
        }
    };
    let mut x = [0.0; NX];
    back(&mut x, 0.0, 3.0);
    assert!(x[PX] < -2.0 && x[PY].abs() < 1e-9 && x[PHI].abs() < 1e-9, "straight back: {x:?}");
    assert!(x[VX] < -0.9 * Plant::REVERSE_MPS, "at the reverse gear's speed: {x:?}");
    // Backing with the wheels turned left turns the nose right (clockwise).
    back(&mut x, 0.3, 0.5);
    assert!(x[PHI] < -0.1, "{x:?}");
    for _ in 0..(3.0 / 0.033) as usize {
        x = plant.advance(&x, &[0.0, 0.0], 0.033);
        assert!(x[VX] <= 0.0, "rolled forward: {x:?}");
    }
    assert_eq!(x[VX], 0.0, "stopped");
    let parked = x;
    for _ in 0..100 {
        x = plant.advance(&x, &[0.0, 0.3], 0.033);
    }
    assert_eq!(x, parked, "parked, it stays");
}

#[test]
fn reverse_from_speed_brakes_before_it_backs() {
    let plant = Plant::new(VehicleParams::default());
    let mut x = [0.0, 0.0, 0.0, 3.0, 0.0, 0.0];
    let mut speeds = Vec::new();
    for _ in 0..(4.0 / 0.033) as usize {
        x = plant.advance(&x, &[-1.0, 0.0], 0.033);
        assert!(x.iter().all(|v| v.is_finite()), "{x:?}");
        speeds.push(x[VX]);
    }
    assert!(speeds.windows(2).all(|w| w[1] <= w[0] + 1e-12), "slows monotonically");
    assert!(x[VX] < 0.0 && x[VX] >= -Plant::REVERSE_MPS, "{x:?}");
}

#[test]
fn prediction_is_finite_at_standstill() {
    let pred = Prediction::new(VehicleParams::default(), 0.033);
    let x = pred.step(&[0.0; NX], &[0.0, 0.5]);
    assert!(x.iter().all(|v| v.is_finite()));
}

mod lags;
