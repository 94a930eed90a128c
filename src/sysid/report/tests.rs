//! Tests of `report.rs`.

use nalgebra::DMatrix;

use super::*;
use crate::model::Plant;
use crate::sysid::fit::Start;
use crate::sysid::identify::analyse;
use crate::sysid::{with_zeta, Sample, Segment};

/// A launch, a weave (fit) and a held-out weave of the plant with `params`.
fn dataset(params: &VehicleParams) -> Dataset {
    let plant = Plant::new(*params);
    let ts = 0.05;
    let seg = |name: &str, role| Segment { name: name.into(), role };
    let segments =
        vec![seg("launch-0.4", Role::Fit), seg("weave", Role::Fit), seg("held", Role::Validate)];
    let mut samples = Vec::new();
    let mut x = [0.0; 6];
    for (k, segment) in (0..240).map(|k| (k, k / 80)) {
        let t = k as f64 * ts;
        let u = match segment {
            0 => [0.4, 0.0],
            _ => [0.25 + 0.05 * segment as f64, 0.3 * (1.3 * t).sin()],
        };
        samples.push(Sample { t, segment, x, u });
        x = plant.advance(&x, &u, ts);
    }
    Dataset { ts, segments, samples }
}

/// A hand-made fit: ζ near `truth`, Cf and Df entangled in the identifiability.
fn fit(truth: &VehicleParams) -> Fit {
    let zeta = truth.zeta().map(|z| z * 1.01);
    let j = DMatrix::from_fn(30, NZ, |r, c| {
        let c = if c == 4 { 2 } else { c };
        100.0 * ((r * 7 + c * 3) % 11) as f64 + if c == 2 { 1e-4 * r as f64 } else { 0.0 }
    });
    let rows: Vec<usize> = (0..30).map(|r| r / 10).collect();
    let names = ["launch-0.4", "weave", "held"].map(String::from).to_vec();
    let start =
        |cost, converged| Start { from: truth.zeta(), zeta, cost, iterations: 12, converged };
    Fit {
        zeta,
        params: with_zeta(truth, &zeta),
        std_err: zeta.map(|z| 0.002 * z),
        at_bound: std::array::from_fn(|i| i == 7),
        rms: [1e-3, 2e-4, 3e-3],
        sigma: [1e-3, 1e-3, 3e-3],
        pairs: 150,
        starts: vec![start(140.0, true), start(1e4, false)],
        identifiability: analyse(&j, &rows, &names, &zeta),
        prior_sigma_log: Some(0.3),
    }
}

#[test]
fn figure_is_standalone_svg_with_three_channels() {
    let p = VehicleParams::default();
    let data = dataset(&p);
    let svg = figure_svg(&data, &with_zeta(&p, &p.zeta().map(|z| z * 1.05)), 0.005);
    assert!(svg.starts_with("<svg width=\"1000\" height=\"900\""), "{}", &svg[..80]);
    assert!(svg.contains("xmlns=\"http://www.w3.org/2000/svg\""));
    assert!(svg.trim_end().ends_with("</svg>"));
    for label in
        ["vx (m/s)", "vy (m/s)", "ω (rad/s)", "held out (validate", "sample index", "residual"]
    {
        assert!(svg.contains(label), "no {label}");
    }
    // Measured, predicted and residual lines per run: 3 runs, 3 channels.
    assert!(svg.matches("<polyline").count() >= 27, "{}", svg.matches("<polyline").count());
    assert_eq!(svg.matches("<text").count(), svg.matches("</text>").count());
    if let Ok(path) = std::env::var("PITWALL_FIG2_OUT") {
        std::fs::write(path, &svg).unwrap();
    }
}

#[test]
fn figure_of_an_empty_dataset_is_still_svg() {
    let data = Dataset { ts: 0.05, segments: vec![], samples: vec![] };
    let svg = figure_svg(&data, &VehicleParams::default(), 0.005);
    assert!(svg.starts_with("<svg") && svg.contains("vx (m/s)"), "{svg}");
}

fn report(truth: Option<&VehicleParams>) -> String {
    let p = VehicleParams::default();
    let (data, fit, bounds) = (dataset(&p), fit(&p), Bounds::default());
    let h = |horizon_s, e| HorizonError {
        horizon_s,
        windows: 40,
        rms: [e, e / 10.0, e * 2.0],
        position_rms_m: e,
    };
    let (validation, baseline) = ([h(1.0, 0.01), h(2.0, 0.03)], [h(1.0, 0.2), h(2.0, 0.5)]);
    markdown(&ReportInput {
        data_path: "runs/sysid/data.csv",
        data: &data,
        fit: &fit,
        bounds: &bounds,
        truth,
        validation: &validation,
        baseline_validation: Some(("paper", &baseline)),
        figure_file: "fig2.svg",
    })
}

#[test]
fn markdown_has_table_one_and_truth_only_when_given() {
    let p = VehicleParams::default();
    let (with, without) = (report(Some(&p)), report(None));
    for md in [&with, &without] {
        for label in ZETA_LABELS {
            assert_eq!(md.matches(&format!("\n| {label} | ")).count(), 1, "{label}:\n{md}");
        }
        assert!(md.contains("| weave | fit | 80 | 4.000 |"), "{md}");
        assert!(
            md.contains("| Cm2 | 6.997e-7 **on bound** | 1.4e-9 | 0.20 % | [0, 1.000] |"),
            "{md}"
        );
        assert!(md.contains("| 1.00 | paper | 40 | 0.200 | 0.0200 | 0.400 | 0.200 |"), "{md}");
        assert!(md.contains("![Fig. 2](fig2.svg)"));
    }
    assert!(with.contains("| bounds | true | error |"), "{with}");
    assert!(
        with.contains("| Bf | 9.335 | 0.019 | 0.20 % | [1.000, 40.00] | 9.242 | +1.0 % |"),
        "{with}"
    );
    assert!(!without.contains("true"), "{without}");
    println!("{with}");
}

#[test]
fn sig_keeps_four_digits() {
    assert_eq!(sig(9.2421, 4), "9.242");
    assert_eq!(sig(159.9198, 4), "159.9");
    assert_eq!(sig(0.085915, 4), "0.08592");
    assert_eq!(sig(6.9281e-7, 4), "6.928e-7");
    assert_eq!(sig(123456.0, 4), "1.235e5");
    assert_eq!((sig(0.0, 4), sig(f64::NAN, 4)), ("0".to_owned(), "–".to_owned()));
}
