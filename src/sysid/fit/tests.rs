//! Tests of the fit, the identifiability report and the multi-step validation, on synthetic
//! experiments played on the plant (see `fit_tests_data.rs`). The plant integrates with 1 ms
//! RK4 substeps and the fit with 5 ms: the noise-free tests show that is accurate enough.
//!
//! Tolerances: 1 % without noise, 5 % with the scenario's default noise. Measured (seed 7,
//! paper and perturbed plants): without noise every checked error below 0.03 %; with noise
//! Cf·Df and Cr·Dr within 0.6 % (standard errors 0.26 % and 1.1–1.4 %), Cm1, Cm3, Cm4
//! within 1.3 % (standard errors 0.7–1.1 %).

mod data;

use std::path::Path;
use std::sync::OnceLock;

use super::*;
use crate::sysid::identify::Combination;
use crate::sysid::validate::multi_step;
use crate::sysid::ZETA_LABELS;
use data::*;

const BF: usize = 0;
const BR: usize = 1;
const CF: usize = 2;
const CR: usize = 3;
const DF: usize = 4;
const DR: usize = 5;
const CM1: usize = 6;
const CM2: usize = 7;
const CM3: usize = 8;
const CM4: usize = 9;
const SEED: u64 = 7;

fn clean_full() -> &'static Dataset {
    static D: OnceLock<Dataset> = OnceLock::new();
    D.get_or_init(|| experiment(&VehicleParams::default(), &full_programme(), &NO_NOISE, SEED))
}

fn rel_err(got: f64, want: f64) -> f64 {
    (got / want - 1.0).abs()
}

/// The perturbed plant of the tracking tests.
fn perturbed() -> VehicleParams {
    let p = VehicleParams::default();
    VehicleParams {
        bf: p.bf * 1.15,
        df: p.df * 0.9,
        cm1: p.cm1 * 0.92,
        cm3: p.cm3 * 1.25,
        cm4: p.cm4 * 1.1,
        ..p
    }
}

/// Fits `data` with the default options, printing what the report says.
fn fit_and_show(label: &str, data: &Dataset, truth: &VehicleParams) -> Fit {
    let f = fit(data, &Bounds::default(), &FitOptions::default()).expect("fit");
    let t = truth.zeta();
    eprintln!("== {label}: {} pairs, rms {:?}, sigma {:?}", f.pairs, f.rms, f.sigma);
    for i in 0..NZ {
        let (e, s) = (100.0 * (f.zeta[i] / t[i] - 1.0), 100.0 * f.identifiability.rel_std_err[i]);
        eprintln!(
            "  {:4} {:+10.4} % (±{s:.3} %) determined {}",
            ZETA_LABELS[i], e, f.identifiability.determined[i]
        );
    }
    for c in &f.identifiability.combinations {
        let e = 100.0 * (c.of(&f.zeta) / c.of(&t) - 1.0);
        eprintln!("  {:24} {e:+.4} % (±{:.3} %)", c.label(), 100.0 * c.rel_std_err);
    }
    f.identifiability.summary().iter().for_each(|l| eprintln!("  | {l}"));
    f
}

/// Every determined parameter and every reported combination within `tol` of the truth,
/// Cm2 not determined.
fn assert_recovers(f: &Fit, truth: &VehicleParams, tol: f64) {
    let (t, id) = (truth.zeta(), &f.identifiability);
    for i in (0..NZ).filter(|&i| id.determined[i]) {
        let e = rel_err(f.zeta[i], t[i]);
        assert!(
            e < tol,
            "{}: fitted {} vs true {} ({:.3} %)",
            ZETA_LABELS[i],
            f.zeta[i],
            t[i],
            100.0 * e
        );
    }
    for c in &id.combinations {
        let e = rel_err(c.of(&f.zeta), c.of(&t));
        assert!(
            e < tol,
            "{}: fitted {} vs true {} ({:.3} %)",
            c.label(),
            c.value,
            c.of(&t),
            100.0 * e
        );
        assert!(rel_err(c.value, c.of(&f.zeta)) < 1e-12);
    }
    assert!(!id.determined[CM2], "Cm2 reported determined");
    assert!(f.zeta.iter().all(|z| z.is_finite()) && f.std_err.iter().all(|s| !s.is_nan()));
}

/// The combination whose exponents are 1 on `ones` and 0 elsewhere (within 0.05).
fn find_product<'a>(f: &'a Fit, ones: &[usize]) -> Option<&'a Combination> {
    let want = |i: usize| if ones.contains(&i) { 1.0 } else { 0.0 };
    f.identifiability
        .combinations
        .iter()
        .find(|c| (0..NZ).all(|i| (c.exponents[i] - want(i)).abs() < 0.05))
}

/// What the full programme must show: the drivetrain on its own, only C·D per tyre.
fn assert_full_structure(f: &Fit) {
    let id = &f.identifiability;
    for i in [CM1, CM3, CM4] {
        assert!(id.determined[i], "{} not determined", ZETA_LABELS[i]);
    }
    for i in [CF, DF, CR, DR] {
        assert!(!id.determined[i], "{} reported determined on its own", ZETA_LABELS[i]);
    }
    assert!(find_product(f, &[CF, DF]).is_some(), "no Cf·Df in {:?}", id.summary());
    assert!(find_product(f, &[CR, DR]).is_some(), "no Cr·Dr in {:?}", id.summary());
}

#[test]
fn recovers_the_plant_without_noise() {
    let truth = VehicleParams::default();
    let f = fit_and_show("clean", clean_full(), &truth);
    assert!(f.pairs > 1900, "{} pairs", f.pairs);
    // 5 ms against the plant's 1 ms substeps: one-step differences far below any sensor.
    assert!(f.rms.iter().all(|&r| r < 1e-6), "integrator mismatch {:?}", f.rms);
    assert_eq!(f.sigma, FitOptions::default().resolution);
    assert_recovers(&f, &truth, 0.01);
    assert_full_structure(&f);
    // Without noise the slaloms and reversals reach the bend of the front atan: Bf is
    // determined (±0.5 %); Br only just (±4 %), so it is not asserted.
    assert!(f.identifiability.determined[BF]);
    assert_eq!(f.starts.len(), 4);
    assert!(f.starts.windows(2).all(|w| w[0].cost <= w[1].cost));
    assert_eq!(f.starts.iter().filter(|s| s.from == truth.zeta()).count(), 1);
}

#[test]
fn recovers_the_plant_with_default_noise() {
    let truth = VehicleParams::default();
    let data = experiment(&truth, &full_programme(), &DEFAULT_NOISE, SEED);
    let f = fit_and_show("noisy", &data, &truth);
    // σ is the residual RMS: at least the measurement noise of the next sample.
    for (c, noise) in [(0, DEFAULT_NOISE[3]), (1, DEFAULT_NOISE[4]), (2, DEFAULT_NOISE[5])] {
        assert!(f.sigma[c] > noise && f.sigma[c] < 3.0 * noise, "σ {:?}", f.sigma);
    }
    assert_recovers(&f, &truth, 0.05);
    assert_full_structure(&f);
}

/// The perturbed plant is fitted from the paper's values: the fit must move to it.
fn assert_tracks(label: &str, noise: &[f64; 6], tol: f64) {
    let truth = perturbed();
    let data = experiment(&truth, &full_programme(), noise, SEED);
    let f = fit_and_show(label, &data, &truth);
    assert_recovers(&f, &truth, tol);
    assert_full_structure(&f);
    let base = VehicleParams::default().zeta();
    let moved = |got: f64, want: f64, from: f64| (got - want).abs() < 0.25 * (from - want).abs();
    for i in [CM1, CM3, CM4] {
        assert!(
            moved(f.zeta[i], truth.zeta()[i], base[i]),
            "{} stayed near the base",
            ZETA_LABELS[i]
        );
    }
    let cd = find_product(&f, &[CF, DF]).expect("Cf·Df");
    assert!(
        moved(cd.of(&f.zeta), cd.of(&truth.zeta()), cd.of(&base)),
        "Cf·Df stayed near the base"
    );
}

#[test]
fn tracks_a_perturbed_plant_without_noise() {
    assert_tracks("perturbed clean", &NO_NOISE, 0.01);
}

#[test]
fn tracks_a_perturbed_plant_with_default_noise() {
    assert_tracks("perturbed noisy", &DEFAULT_NOISE, 0.05);
}

#[test]
fn mild_driving_determines_only_the_cornering_stiffnesses() {
    let truth = VehicleParams::default();
    let data = experiment(&truth, &mild_programme(), &NO_NOISE, SEED);
    let f = fit_and_show("mild", &data, &truth);
    assert_recovers(&f, &truth, 0.01);
    let id = &f.identifiability;
    for tyre in [[BF, CF, DF], [BR, CR, DR]] {
        let g = id
            .groups
            .iter()
            .find(|g| tyre.iter().all(|i| g.members.contains(i)))
            .expect("tyre group");
        assert_eq!(g.combinations.len(), 1, "{:?}", id.summary());
        let bcd = find_product(&f, &tyre).expect("B·C·D");
        assert!(rel_err(bcd.of(&f.zeta), bcd.of(&truth.zeta())) < 0.01);
        let names = tyre.map(|i| ZETA_LABELS[i]);
        let line = format!(
            "{}, {} and {} are not separable by these data: only ",
            names[0], names[1], names[2]
        );
        assert!(id.summary().iter().any(|l| l.starts_with(&line)), "{:?}", id.summary());
        assert!(tyre.iter().all(|&i| !id.determined[i]));
    }
    assert!([CM1, CM3, CM4].iter().all(|&i| id.determined[i]));
}

#[test]
fn fitted_parameters_respect_the_bounds() {
    // The truth lies outside for Bf and Cm1: the fit must stop on those bounds.
    let mut bounds = Bounds::default();
    (bounds.lo[BF], bounds.hi[BF]) = (1.0, 8.0);
    (bounds.lo[CM1], bounds.hi[CM1]) = (21.0, 30.0);
    let f = fit(clean_full(), &bounds, &FitOptions::default()).expect("fit");
    assert!(bounds.contains(&f.zeta), "{:?}", f.zeta);
    assert!(f.starts.iter().all(|s| bounds.contains(&s.zeta) && bounds.contains(&s.from)));
    assert!(f.at_bound[BF] && f.zeta[BF] == 8.0, "Bf {}", f.zeta[BF]);
    assert!(f.at_bound[CM1] && f.zeta[CM1] == 21.0, "Cm1 {}", f.zeta[CM1]);
    assert!(!f.at_bound[CM3] && !f.at_bound[CM4]);
}

#[test]
fn default_bounds_hold_the_paper_values() {
    let (b, p) = (Bounds::default(), VehicleParams::default().zeta());
    assert!(b.check().is_ok());
    for i in 0..NZ {
        assert!(
            b.lo[i] < p[i] && p[i] < b.hi[i],
            "{}: {} not in [{}, {}]",
            ZETA_LABELS[i],
            p[i],
            b.lo[i],
            b.hi[i]
        );
    }
    let starts = start_points(&b, &FitOptions::default());
    assert_eq!(starts[0], p);
    assert!(starts.iter().all(|s| b.contains(s)) && starts[1] != starts[2]);
    // Df spans a factor of 60: spread log-uniformly, so small values are drawn as often.
    let many = start_points(&b, &FitOptions { starts: 400, ..FitOptions::default() });
    let below_geo_mean = many.iter().skip(1).filter(|s| s[DF] < (10.0f64 * 600.0).sqrt()).count();
    assert!(
        (150..250).contains(&below_geo_mean),
        "{below_geo_mean} of 399 below the geometric mean"
    );
}

#[test]
fn bounds_file_sets_keys_and_keeps_defaults() {
    let b = Bounds::from_toml(Path::new("b.toml"), "# narrow\nbf = [2, 30.5]\ncm2 = [0.0, 0.5]\n")
        .expect("valid");
    assert_eq!((b.lo[BF], b.hi[BF], b.lo[CM2], b.hi[CM2]), (2.0, 30.5, 0.0, 0.5));
    let d = Bounds::default();
    assert_eq!((b.lo[DF], b.hi[DF]), (d.lo[DF], d.hi[DF]));
}

#[test]
fn bounds_file_errors_name_file_line_and_key() {
    let cases = [
        ("bf = [2.0, 30.0]\n\nbx = [1, 2]\n", 3, "bx", "unknown parameter"),
        ("cf = [0.1]\n", 1, "cf", "two numbers"),
        ("bf = [1, 2]\ndf = [100, 50]\n", 2, "df", "below the upper"),
        ("dr = [nan, 5]\n", 1, "dr", "finite"),
        ("cm3 = [-1, 5]\n", 1, "cm3", ">= 0"),
        ("\nbr = { lo = 1 }\n", 2, "br", "two numbers"),
        ("cm4 = [0, \"5\"]\n", 1, "cm4", "two numbers"),
    ];
    for (text, line, key, what) in cases {
        let e = Bounds::from_toml(Path::new("sysid/bounds.toml"), text).expect_err(text);
        let msg = e.to_string();
        assert!(
            matches!(&e, BoundsError::Key { line: l, key: k, .. } if *l == line && k == key),
            "{text:?}: {e:?}"
        );
        assert!(
            msg.starts_with(&format!("sysid/bounds.toml:{line}: `{key}`: ")) && msg.contains(what),
            "{msg}"
        );
    }
    let e =
        Bounds::from_toml(Path::new("b.toml"), "bf = [1, 2]\ncf = [0.1,\n").expect_err("syntax");
    assert!(matches!(e, BoundsError::Syntax { line: 2 | 3, .. }), "{e:?}");
}

#[test]
fn too_few_pairs_is_a_clear_error() {
    let mut data = clean_full().clone();
    data.samples.truncate(30); // the first 1.5 s of the standing start: mostly below 0.5 m/s
    let e = fit(&data, &Bounds::default(), &FitOptions::default()).expect_err("30 samples");
    let FitError::TooFewPairs { usable, needed, fit_pairs, slow, .. } = e.clone() else {
        panic!("{e:?}")
    };
    assert_eq!((needed, fit_pairs, usable + slow), (50, 29, 29));
    assert!(
        slow > 0
            && e.to_string().contains("at least 50 needed")
            && e.to_string().contains("min_speed"),
        "{e}"
    );

    let mut held_out = clean_full().clone();
    held_out.segments.iter_mut().for_each(|s| s.role = Role::Validate);
    let e = fit(&held_out, &Bounds::default(), &FitOptions::default()).expect_err("no fit segment");
    assert!(matches!(e, FitError::TooFewPairs { usable: 0, fit_segments: 0, .. }), "{e:?}");
}

#[test]
fn non_finite_data_and_bad_bounds_are_errors() {
    let mut data = clean_full().clone();
    data.samples[300].x[4] = f64::NAN;
    let e = fit(&data, &Bounds::default(), &FitOptions::default()).expect_err("NaN");
    assert!(matches!(e, FitError::NonFiniteData { index: 300, .. }), "{e:?}");
    let mut bounds = Bounds::default();
    bounds.lo[CF] = 3.0;
    let e = fit(clean_full(), &bounds, &FitOptions::default()).expect_err("empty box");
    assert!(matches!(e, FitError::Bounds { name: "cf", .. }), "{e:?}");
}

#[test]
fn combination_labels_and_values() {
    let mut e = [0.0; NZ];
    (e[CF], e[DF]) = (1.0, 1.0);
    let c = Combination { exponents: e, value: 0.0, rel_std_err: 0.0 };
    let p = VehicleParams::default();
    assert_eq!(c.label(), "Cf·Df");
    assert!(rel_err(c.of(&p.zeta()), p.cf * p.df) < 1e-14);
    (e[BF], e[CF]) = (1.0, 0.98);
    assert_eq!(Combination { exponents: e, ..c }.label(), "Bf^1.00·Cf^0.98·Df^1.00");
}

#[test]
fn multi_step_error_is_the_integrator_with_the_true_parameters() {
    let data = clean_full();
    let truth = VehicleParams::default();
    let right = multi_step(data, &truth, &[1.0, 2.0, 100.0], 0.005);
    // Two held-out segments of 160 samples: 160 − n windows each.
    assert_eq!(right.iter().map(|h| h.windows).collect::<Vec<_>>(), vec![280, 240, 0]);
    assert!(right[2].rms[0].is_nan() && right[2].position_rms_m.is_nan());
    let wrong = multi_step(data, &VehicleParams { cm1: 18.0, df: 160.0, ..truth }, &[1.0], 0.005);
    eprintln!(
        "multi-step 1 s: true {:?} {} m, wrong {:?} {} m",
        right[0].rms, right[0].position_rms_m, wrong[0].rms, wrong[0].position_rms_m
    );
    assert!(
        right[0].rms.iter().all(|&e| e < 1e-5) && right[0].position_rms_m < 1e-5,
        "{:?}",
        right[0]
    );
    for c in 0..3 {
        assert!(
            wrong[0].rms[c] > 100.0 * right[0].rms[c],
            "channel {c}: {:?} vs {:?}",
            wrong[0],
            right[0]
        );
    }
    assert!(wrong[0].position_rms_m > 100.0 * right[0].position_rms_m);
    assert!(right[1].position_rms_m >= right[0].position_rms_m);
}
