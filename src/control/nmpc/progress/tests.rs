use super::*;
use crate::control::nmpc::ocp::{CorridorSet, Ocp, Weights};
use crate::model::{Prediction, VehicleParams, NU};

/// A centre line on a circle of radius 6 m (a bend, so that the linearisation points differ
/// in heading), one sample every 0.1 m.
fn circle(j: usize) -> ([f64; 2], f64) {
    let (r, a) = (6.0, 0.1 * j as f64 / 6.0);
    ([r * a.sin(), r * (1.0 - a.cos())], a)
}

/// The problem of the OCP's own gradient test (corridor left, obstacle and moving car hit,
/// vx bound crossed, nonzero multipliers) with the progress cost on top.
fn problem() -> (Ocp, Vec<f64>, Vec<f64>) {
    let n = 30;
    let ts = 0.033;
    let model = Prediction::new(VehicleParams::default(), ts);
    let set = CorridorSet { radius: vec![0.3; n], vx_min: 1.0, vx_max: 3.2, du_max: None };
    let w = Weights { q1: [0.0, 0.0], q2: [10.0, 3.0], slip: 1.0 };
    let mut ocp = Ocp::new(model, n, w, set, 2);
    ocp.x0 = [0.1, -0.2, 0.05, 3.0, 0.1, 0.3];
    ocp.u_prev = [0.4, 0.02];
    for j in 0..n {
        let s = 0.1 * (j + 1) as f64;
        ocp.centres[j] = [3.0 * s, 0.4 * s * s];
    }
    ocp.set_obstacle(0, [1.6, 0.2], 0.6 * 0.6);
    ocp.set_moving(1, |j| [2.5 + 0.01 * j as f64, 0.3], 0.8 * 0.8);
    let weights = ProgressWeights {
        q_c: 0.7,
        q_l: 40.0,
        q_v: 9.0,
        q_dv: 2.0,
        q_t: 3.0,
        ..Default::default()
    };
    let mut p = Progress::new(weights, n, ts);
    let v_warm: Vec<f64> = (0..n).map(|k| 2.0 + 0.05 * k as f64).collect();
    p.load([0.04, 0.0], 2.7, circle, &v_warm);
    assert!((p.theta0() - 0.04).abs() < 1e-3, "{}", p.theta0());
    ocp.progress = Some(p);
    ocp.invalidate();
    let mut z: Vec<f64> = (0..NU * n)
        .map(|i| {
            if i % 2 == 0 {
                0.6 + 0.3 * (i as f64 * 0.7).sin()
            } else {
                0.15 * (i as f64 * 0.3).cos()
            }
        })
        .collect();
    z.extend((0..n).map(|k| 2.5 + 0.8 * (k as f64 * 0.9).sin()));
    let s = ocp.set.stride();
    let mut xi = vec![4.0];
    xi.extend((0..s * n).map(|i| 0.3 * ((i as f64) * 1.3).sin()));
    (ocp, z, xi)
}

#[test]
fn progress_gradient_matches_finite_differences() {
    let (mut ocp, z, xi) = problem();
    assert_eq!(z.len(), ocp.n_vars());
    let v = ocp.violations(&z).unwrap();
    assert!(v.corridor_m > 0.0 && v.obstacle_m > 0.0 && v.vx_mps > 0.0, "{v:?}");
    let mut g = vec![0.0; z.len()];
    ocp.grad(&z, &xi, &mut g).unwrap();
    let mut fd = vec![0.0; z.len()];
    for i in 0..z.len() {
        let h = 1e-6;
        let (mut zp, mut zm) = (z.clone(), z.clone());
        zp[i] += h;
        zm[i] -= h;
        fd[i] = (ocp.psi(&zp, &xi).unwrap() - ocp.psi(&zm, &xi).unwrap()) / (2.0 * h);
    }
    let err: f64 = g.iter().zip(&fd).map(|(a, b)| (a - b).powi(2)).sum::<f64>().sqrt();
    let norm: f64 = fd.iter().map(|v| v * v).sum::<f64>().sqrt();
    assert!(err / norm <= 1e-6, "relative gradient error {:e} (|g| = {norm})", err / norm);
    for i in 0..z.len() {
        assert!(
            (g[i] - fd[i]).abs() <= 1e-5 * (1.0 + fd[i].abs()),
            "component {i}: {} vs {}",
            g[i],
            fd[i]
        );
    }
    // The v_θ part is not trivially zero: the lag and reward terms are both in it.
    assert!(g[NU * ocp.n..].iter().all(|v| v.abs() > 1e-9));
}

#[test]
fn errors_vanish_on_the_line_at_the_linearisation_point() {
    let n = 3;
    let mut p = Progress::new(ProgressWeights::default(), n, 0.1);
    // A straight line along +x: θ̄_k = 0.2 k at v̄ = 2 m/s.
    p.load([0.0, 0.0], 2.0, |j| ([0.1 * j as f64, 0.0], 0.0), &[2.0; 3]);
    let xs: Vec<State> = (0..=n).map(|k| [0.2 * k as f64, 0.0, 0.0, 2.0, 0.0, 0.0]).collect();
    for (k, x) in xs.iter().enumerate().skip(1) {
        let (ec, el) = p.errors(k, x, 0.2 * k as f64);
        assert!(ec.abs() < 1e-12 && el.abs() < 1e-12, "stage {k}: {ec} {el}");
    }
    // 0.1 m left of the line is a contouring error of −0.1 (Liniger's sign), none of lag; a
    // θ 0.1 m ahead of the car is a lag error of 0.1.
    let (ec, el) = p.errors(1, &[0.2, 0.1, 0.0, 2.0, 0.0, 0.0], 0.3);
    assert!((ec + 0.1).abs() < 1e-12 && (el - 0.1).abs() < 1e-12, "{ec} {el}");
}
