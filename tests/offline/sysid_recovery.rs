//! The recovery claims, end to end through the race world: the experiment of
//! `scenarios/sysid-pad*.toml` recorded (in process: the same world as the server's, see
//! `tests/network/sysid_cli.rs` for the networked one giving the same bytes), fitted from a
//! start that is not the truth, and every parameter or combination the report calls
//! determined compared with the plant's: within 1 % without measurement noise, within 5 % with
//! the scenario's.

use std::path::Path;

use pitwall::model::VehicleParams;
use pitwall::race::run_in_process;
use pitwall::scenario::load_scenario;
use pitwall::sim::Sensors;
use pitwall::sysid::fit::{fit, Bounds, Fit, FitOptions};
use pitwall::sysid::record::{dataset_from_run, experiment_car};
use pitwall::sysid::{with_zeta, Dataset, ZETA_LABELS};

/// The experiment of `scenario`, with its sensors or without noise.
fn experiment(scenario: &str, noise: bool) -> (Dataset, VehicleParams) {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join(scenario);
    let mut s = load_scenario(&path).unwrap_or_else(|e| panic!("{e}"));
    assert!(!s.sensors.is_off(), "{scenario} has measurement noise by default");
    if !noise {
        s.sensors = Sensors::OFF;
    }
    let (car, programme) = experiment_car(&s, None).unwrap();
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("run");
    run_in_process(&s, "sysid-test", &dir, |_| {}).unwrap();
    (dataset_from_run(&s, car, programme, &dir).unwrap(), s.plant.vehicle)
}

/// The fit from a start 20-30 % off the paper's values in every parameter.
fn fit_from_afar(data: &Dataset) -> Fit {
    let paper = VehicleParams::default();
    let off = [1.3, 0.75, 1.25, 0.8, 0.7, 1.2, 1.2, 1.0, 0.75, 1.3];
    let start: [f64; 10] = std::array::from_fn(|i| paper.zeta()[i] * off[i]);
    let opts = FitOptions { base: with_zeta(&paper, &start), ..FitOptions::default() };
    fit(data, &Bounds::default(), &opts).unwrap_or_else(|e| panic!("{e}"))
}

/// Index of a parameter by its label.
fn at(label: &str) -> usize {
    ZETA_LABELS.iter().position(|l| *l == label).unwrap()
}

fn check(fit: &Fit, truth: &VehicleParams, tol: f64, case: &str) {
    let id = &fit.identifiability;
    let (z, t) = (fit.zeta, truth.zeta());
    // What the physics says these data must and must not determine (so that the checks
    // below cannot pass by calling everything undetermined).
    for p in ["Cm1", "Cm3", "Cm4"] {
        assert!(id.determined[at(p)], "{case}: {p} should be determined: {:?}", id.summary());
    }
    // B is pinned at large slip; depending on where along the weak C–D direction the fit
    // ends, the report gives it alone or in combinations with its tyre's C and D.
    for (b, tyre) in [("Bf", ["Cf", "Df"]), ("Br", ["Cr", "Dr"])] {
        let combined = id.combinations.iter().any(|c| {
            c.exponents[at(b)] != 0.0
                && (0..10).all(|i| {
                    c.exponents[i] == 0.0 || ZETA_LABELS[i] == b || tyre.contains(&ZETA_LABELS[i])
                })
        });
        assert!(
            id.determined[at(b)] || combined,
            "{case}: {b} neither determined nor combined: {:?}",
            id.summary()
        );
    }
    for p in ["Cf", "Df", "Cr", "Dr", "Cm2"] {
        assert!(
            !id.determined[at(p)],
            "{case}: {p} cannot be determined on its own: {:?}",
            id.summary()
        );
    }
    for pair in [["Cf", "Df"], ["Cr", "Dr"]] {
        let found = id.combinations.iter().any(|c| pair.iter().all(|p| c.exponents[at(p)] != 0.0));
        assert!(found, "{case}: no combination of {pair:?} reported: {:?}", id.summary());
    }
    assert!(
        id.combinations.iter().all(|c| c.exponents[at("Cm2")] == 0.0),
        "{case}: Cm2 is in a combination"
    );
    for i in (0..10).filter(|&i| id.determined[i]) {
        let err = z[i] / t[i] - 1.0;
        assert!(
            err.abs() < tol,
            "{case}: {} = {} vs true {} ({:+.2} %)",
            ZETA_LABELS[i],
            z[i],
            t[i],
            100.0 * err
        );
    }
    for c in &id.combinations {
        let err = c.of(&z) / c.of(&t) - 1.0;
        assert!(
            err.abs() < tol,
            "{case}: {} = {} vs true {} ({:+.2} %)",
            c.label(),
            c.of(&z),
            c.of(&t),
            100.0 * err
        );
    }
}

#[test]
fn without_noise_every_determined_combination_is_within_one_percent() {
    let (data, truth) = experiment("scenarios/sysid-pad.toml", false);
    check(&fit_from_afar(&data), &truth, 0.01, "sysid-pad, noise off");
}

#[test]
fn with_the_scenario_s_noise_within_five_percent() {
    let (data, truth) = experiment("scenarios/sysid-pad.toml", true);
    check(&fit_from_afar(&data), &truth, 0.05, "sysid-pad, default noise");
}

#[test]
fn identification_tracks_a_perturbed_plant() {
    let (data, truth) = experiment("scenarios/sysid-pad-perturbed.toml", true);
    assert_ne!(truth, VehicleParams::default());
    let fit = fit_from_afar(&data);
    check(&fit, &truth, 0.05, "sysid-pad-perturbed, default noise");
    // Closer to the perturbed car than to the paper's, parameter by parameter where moved.
    let paper = VehicleParams::default().zeta();
    for p in ["Bf", "Cm1", "Cm3", "Cm4"] {
        let i = at(p);
        assert!(
            (fit.zeta[i] - truth.zeta()[i]).abs() < 0.25 * (paper[i] - truth.zeta()[i]).abs(),
            "{p}: fitted {} is not near the perturbed {} (paper {})",
            fit.zeta[i],
            truth.zeta()[i],
            paper[i]
        );
    }
    let (data, _) = experiment("scenarios/sysid-pad-perturbed.toml", false);
    check(&fit_from_afar(&data), &truth, 0.01, "sysid-pad-perturbed, noise off");
}
