//! The plant's actuators: the steering lag's step response, the dead time's delay to the
//! substep, and zero settings that leave the plant exactly as it was.

use super::*;

const TS: f64 = 0.033;

fn lagged(lags: ActuatorLags) -> (Plant, Actuators) {
    let mut plant = Plant::new(VehicleParams::default());
    plant.lags = lags;
    let act = plant.actuators(TS).expect("lags give actuators");
    (plant, act)
}

/// Straight ahead at 3 m/s, the duty that about holds it.
const CRUISE: State = [0.0, 0.0, 0.0, 3.0, 0.0, 0.0];

#[test]
fn a_steering_step_through_the_lag_reaches_63_percent_after_tau() {
    let tau = 0.12;
    let (plant, mut act) = lagged(ActuatorLags { steering_tau_s: tau, ..Default::default() });
    let h = act.substep_s();
    assert_eq!(h, TS / 33.0);
    let (step, mut x) = (0.2, CRUISE);
    let mut crossed = None;
    for j in 1..=400 {
        x = plant.advance_lagged(&x, &[0.4, step], h, &mut act);
        if crossed.is_none() && act.applied()[1] >= (1.0 - (-1.0f64).exp()) * step {
            crossed = Some(j as f64 * h);
        }
    }
    let at = crossed.expect("the lag reaches 63 %");
    assert!((at - tau).abs() <= h + 1e-12, "63 % at {at} s, tau {tau} s");
    // After 400 ms (3.3 τ) the servo is within 4 % of the command, and the car turns.
    assert!((act.applied()[1] - step).abs() < 0.04 * step && x[OMEGA] > 0.5, "{x:?}");
}

#[test]
fn the_motor_lag_holds_the_duty_back_the_same_way() {
    let tau = 0.05;
    let (plant, mut act) = lagged(ActuatorLags { motor_tau_s: tau, ..Default::default() });
    let (h, mut x) = (act.substep_s(), [0.0; NX]);
    let mut free = [0.0; NX];
    for _ in 0..50 {
        x = plant.advance_lagged(&x, &[1.0, 0.0], h, &mut act);
        free = plant.advance(&free, &[1.0, 0.0], h);
    }
    let expect = 1.0 - (-50.0 * h / tau).exp();
    assert!((act.applied()[0] - expect).abs() < 1e-12, "{:?}", act.applied());
    assert!(x[VX] > 0.0 && x[VX] < 0.75 * free[VX], "lagged {} vs free {}", x[VX], free[VX]);
}

#[test]
fn the_dead_time_delays_a_steering_step_by_exactly_the_dead_time() {
    // 40 ms: not a whole number of periods (Ts = 33 ms), 40 substeps of 1 ms.
    let dead = 0.04;
    let (plant, mut act) =
        lagged(ActuatorLags { steering_dead_time_s: dead, ..Default::default() });
    let h = act.substep_s();
    assert!((act.dead_time_applied_s() - dead).abs() < 1e-12);
    let u = [0.4, 0.2];
    let mut x = CRUISE;
    for j in 0..40 {
        x = plant.advance_lagged(&x, &u, h, &mut act);
        // Nothing of the step has reached the car: it still drives straight, exactly.
        assert_eq!((act.applied()[1], x[VY], x[OMEGA], x[PHI]), (0.0, 0.0, 0.0, 0.0), "{j}");
    }
    // From the dead time on, the lagged car is the undelayed car that got the step then.
    let mut free = x;
    for j in 0..200 {
        x = plant.advance_lagged(&x, &u, h, &mut act);
        free = plant.advance(&free, &u, h);
        assert_eq!(x, free, "substep {j} after the dead time");
    }
    assert!(x[OMEGA] > 0.5, "{x:?}");

    // Tick by tick (as the world steps): a step at tick 0 has not arrived after one period,
    // and has acted for 26 of the second period's 33 substeps.
    let (plant, mut act) =
        lagged(ActuatorLags { steering_dead_time_s: dead, ..Default::default() });
    let x1 = plant.advance_lagged(&CRUISE, &u, TS, &mut act);
    assert_eq!((x1[OMEGA], act.applied()[1]), (0.0, 0.0));
    let x2 = plant.advance_lagged(&x1, &u, TS, &mut act);
    let mut y = x1;
    for j in 0..33 {
        y = plant.advance(&y, &[u[0], if j < 7 { 0.0 } else { u[1] }], h);
    }
    assert_eq!(x2, y);
    assert!(x2[OMEGA] > 0.0);
}

#[test]
fn zero_lags_reproduce_the_plant_bit_for_bit() {
    let plant = Plant::new(VehicleParams::default());
    assert!(plant.actuators(TS).is_none(), "no lags: the world keeps no actuators");
    // The lagged path itself with every setting zero gives the old plant's bits.
    let mut act = Actuators::new(ActuatorLags::default(), plant.substeps(TS).1);
    let (mut x, mut y) = ([0.0; NX], [0.0; NX]);
    for k in 0..600 {
        let t = k as f64 * TS;
        // Out-of-range duties too: both clamp them.
        let u = [1.3 * (0.5 + 0.5 * (0.7 * t).sin()), 0.4 * (1.3 * t).sin()];
        x = plant.advance(&x, &u, TS);
        y = plant.advance_lagged(&y, &u, TS, &mut act);
        assert_eq!(x, y, "tick {k}");
    }
    assert!(x[VX] > 1.0, "the car drove: {x:?}");
}
