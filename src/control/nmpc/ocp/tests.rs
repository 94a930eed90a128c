use super::*;
use crate::model::VehicleParams;

/// A problem with every term active: a curved corridor the rollout leaves, an obstacle on the
/// path, rate limits, the slip term, nonzero multipliers.
fn problem(du: Option<[f64; 2]>) -> (Ocp, Vec<f64>, Vec<f64>) {
    let n = 30;
    let model = Prediction::new(VehicleParams::default(), 0.033);
    let set = CorridorSet { radius: vec![0.3; n], vx_min: 1.0, vx_max: 3.2, du_max: du };
    let w = Weights { q1: [10.0, 7.0], q2: [10.0, 3.0], slip: 1.0 };
    let mut ocp = Ocp::new(model, n, w, set, 2);
    ocp.x0 = [0.1, -0.2, 0.05, 3.0, 0.1, 0.3];
    ocp.u_prev = [0.4, 0.02];
    ocp.p_d = [6.0, 1.0];
    for j in 0..n {
        let s = 0.1 * (j + 1) as f64;
        ocp.centres[j] = [3.0 * s, 0.4 * s * s];
    }
    ocp.set_obstacle(0, [1.6, 0.2], 0.6 * 0.6);
    ocp.set_moving(1, |j| [2.5 + 0.01 * j as f64, 0.3], 0.8 * 0.8);
    ocp.invalidate();
    let u: Vec<f64> = (0..2 * n)
        .map(|i| {
            if i % 2 == 0 {
                0.6 + 0.3 * (i as f64 * 0.7).sin()
            } else {
                0.15 * (i as f64 * 0.3).cos()
            }
        })
        .collect();
    let s = ocp.set.stride();
    let mut xi = vec![4.0];
    xi.extend((0..s * n).map(|i| 0.3 * ((i as f64) * 1.3).sin()));
    (ocp, u, xi)
}

fn check_gradient(du: Option<[f64; 2]>) {
    let (mut ocp, u, xi) = problem(du);
    let mut g = vec![0.0; u.len()];
    ocp.grad(&u, &xi, &mut g).unwrap();
    // The obstacle and corridor terms must be active, or the test proves little.
    let v = ocp.violations(&u).unwrap();
    assert!(v.corridor_m > 0.0 && v.obstacle_m > 0.0 && v.vx_mps > 0.0, "{v:?}");
    let mut fd = vec![0.0; u.len()];
    for i in 0..u.len() {
        let h = 1e-6;
        let (mut up, mut um) = (u.clone(), u.clone());
        up[i] += h;
        um[i] -= h;
        fd[i] = (ocp.psi(&up, &xi).unwrap() - ocp.psi(&um, &xi).unwrap()) / (2.0 * h);
    }
    let err: f64 = g.iter().zip(&fd).map(|(a, b)| (a - b).powi(2)).sum::<f64>().sqrt();
    let norm: f64 = fd.iter().map(|v| v * v).sum::<f64>().sqrt();
    assert!(err / norm <= 1e-6, "relative gradient error {:e} (|g| = {norm})", err / norm);
    for i in 0..u.len() {
        assert!(
            (g[i] - fd[i]).abs() <= 1e-5 * (1.0 + fd[i].abs()),
            "component {i}: {} vs {}",
            g[i],
            fd[i]
        );
    }
}

#[test]
fn gradient_matches_finite_differences() {
    check_gradient(None);
}

#[test]
fn gradient_matches_finite_differences_with_rate_limits() {
    check_gradient(Some([0.05, 0.01]));
}

#[test]
fn cost_and_gradient_share_one_rollout() {
    let (mut ocp, u, xi) = problem(None);
    let before = ocp.rollouts;
    ocp.psi(&u, &xi).unwrap();
    let mut g = vec![0.0; u.len()];
    ocp.grad(&u, &xi, &mut g).unwrap();
    assert_eq!(ocp.rollouts, before + 1);
}

#[test]
fn zero_penalty_gives_the_plain_cost() {
    let (mut ocp, u, _) = problem(None);
    let c0 = ocp.psi(&u, &[0.0, 1.0, 2.0]).unwrap();
    assert_eq!(c0, ocp.psi(&u, &[]).unwrap());
}
