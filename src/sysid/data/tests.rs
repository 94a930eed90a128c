//! Tests of `data.rs`.

use super::*;

const HEAD: &str =
    "# pitwall sysid data\n# ts_s = 0.05\nt,segment,role,px,py,phi,vx,vy,omega,d,delta\n";

fn read(text: &str) -> Result<Dataset, DataError> {
    read_csv(Path::new("runs/x.csv"), text)
}

fn err(text: &str) -> String {
    match read(text) {
        Ok(_) => panic!("accepted:\n{text}"),
        Err(e) => e.to_string(),
    }
}

fn sample(t: f64, segment: usize, vx: f64, u: [f64; 2]) -> Sample {
    Sample { t, segment, x: [0.1 * t, -0.2, 1.0 / 3.0, vx, 1e-17, -0.3], u }
}

fn dataset() -> Dataset {
    let seg = |name: &str, role| Segment { name: name.into(), role };
    let mut samples: Vec<Sample> =
        (0..20).map(|k| sample(0.05 * k as f64, 0, 0.1 * k as f64, [0.3, 0.0])).collect();
    samples.extend((20..30).map(|k| sample(0.05 * k as f64, 1, 1.0, [0.0, 0.2 + 1e-3 * k as f64])));
    samples.extend((31..40).map(|k| sample(0.05 * k as f64, 2, 1.5, [0.5, -0.1])));
    let segments =
        vec![seg("launch-0.3", Role::Fit), seg("weave", Role::Fit), seg("held", Role::Validate)];
    Dataset { ts: 0.05, segments, samples }
}

#[test]
fn round_trip_is_exact() {
    let data = dataset();
    let text = write_csv(&data);
    assert!(text.starts_with(HEAD), "{text}");
    assert_eq!(read(&text).unwrap(), data);
}

#[test]
fn columns_in_any_order_extra_ignored_ts_inferred() {
    let text = "# a recording\ntrue_vx,delta,d,omega,vy,vx,phi,py,px,role,segment,t\n\
                9,0,0.3,0,0,1,0,0,0,fit,a,0.1\n\n9,0,0.3,0,0,1.1,0,0,0,fit,a,0.2\n\
                9,0.1,0.3,0,0,1.2,0,0,0,validate,b,0.4\n";
    let data = read(text).unwrap();
    assert!((data.ts - 0.1).abs() < 1e-12);
    assert_eq!(data.segments.len(), 2);
    assert_eq!((data.segments[1].name.as_str(), data.segments[1].role), ("b", Role::Validate));
    assert_eq!(data.samples[1].x[3], 1.1);
    assert_eq!(data.samples[2].u, [0.3, 0.1]);
}

#[test]
fn missing_columns_are_all_named() {
    let e = err("# c\nt,segment,px,py,phi,vx,omega,d\n");
    assert_eq!(
        e,
        "runs/x.csv:2:1: missing column(s) role, vy, delta; the header needs \
                   t,segment,role,px,py,phi,vx,vy,omega,d,delta"
    );
}

#[test]
fn field_count_not_a_number_and_nan_name_line_and_column() {
    let e = err(&format!("{HEAD}0,a,fit,0,0,0,0,0,0,0.3\n"));
    assert_eq!(e, "runs/x.csv:4:1: expected 11 comma-separated fields as in the header, found 10");
    let e = err(&format!("{HEAD}0,a,fit,0,0,0,0,0,0,0.3,0\n0.05,a,fit,0,0,0,1.0x,0,0,0.3,0\n"));
    assert_eq!(e, "runs/x.csv:5:18: vx: `1.0x` is not a number");
    let e = err(&format!("{HEAD}0,a,fit,0,0,0,0, NaN,0,0.3,0\n"));
    assert_eq!(
        e,
        "runs/x.csv:4:18: vy: `NaN` is not a finite number (rows with NaN or inf \
                   are not skipped: fix or cut the recording)"
    );
    let e = err(&format!("{HEAD}0,a,fit,0,0,0,0,0,inf,0.3,0\n"));
    assert!(e.starts_with("runs/x.csv:4:19: omega: `inf` is not a finite number"), "{e}");
}

#[test]
fn roles_are_checked() {
    let e = err(&format!("{HEAD}0,a,train,0,0,0,0,0,0,0.3,0\n"));
    assert_eq!(e, "runs/x.csv:4:5: role: `train` is not a role; use `fit` or `validate`");
    let e = err(&format!("{HEAD}0,a,fit,0,0,0,0,0,0,0.3,0\n0.05,a,validate,0,0,0,0,0,0,0.3,0\n"));
    assert_eq!(
        e,
        "runs/x.csv:5:8: role: segment `a` is `validate` here but `fit` on line 4; \
                   a segment has one role"
    );
}

#[test]
fn time_and_sample_time_are_checked() {
    let row = |t: &str, s: &str| format!("{t},{s},fit,0,0,0,0,0,0,0.3,0\n");
    let e = err(&format!("{HEAD}{}{}", row("0.1", "a"), row("0.1", "b")));
    assert_eq!(e, "runs/x.csv:5:1: t: time 0.1 s does not increase (line 4 has 0.1 s)");
    let e = err(&format!("{HEAD}{}{}", row("0", "a"), row("0.033", "a")));
    assert_eq!(
        e,
        "runs/x.csv:5:1: t: step 0.033 s from line 4 is not a multiple of the \
                   sample time 0.05 s (`# ts_s` on line 2)"
    );
    let text = format!(
        "t,segment,role,px,py,phi,vx,vy,omega,d,delta\n{}{}{}",
        row("0", "a"),
        row("0.1", "a"),
        row("0.25", "a")
    );
    let e = err(&text);
    assert_eq!(
        e,
        "runs/x.csv:4:1: t: step 0.15 s from line 3 is not a multiple \
                   of the sample time 0.1 s (inferred from lines 2 and 3)"
    );
    // A dropped sample inside a segment, and any step between segments, are fine.
    assert!(
        read(&format!("{HEAD}{}{}{}", row("0", "a"), row("0.1", "a"), row("0.17", "b"))).is_ok()
    );
}

#[test]
fn bad_ts_comment_and_empty_files() {
    assert_eq!(err("# ts_s = fast\n"), "runs/x.csv:1:10: ts_s: `fast` is not a number");
    assert_eq!(err("#ts_s=-1\n"), "runs/x.csv:1:7: ts_s: the sample time must be > 0 s (got `-1`)");
    assert_eq!(err(""), "runs/x.csv: the file is empty: no header line and no data rows");
    assert_eq!(err(HEAD), "runs/x.csv: the file has a header but no data rows");
    let one = "t,segment,role,px,py,phi,vx,vy,omega,d,delta\n0,a,fit,0,0,0,0,0,0,0.3,0\n";
    assert_eq!(
        err(one),
        "runs/x.csv: no sample time: no `# ts_s = ...` comment and no two \
                          consecutive rows of one segment to infer it from"
    );
}

#[test]
fn load_names_the_missing_file() {
    let e = load_csv(Path::new("/nonexistent/d.csv")).unwrap_err().to_string();
    assert!(e.starts_with("/nonexistent/d.csv: cannot read the file: "), "{e}");
}

#[test]
fn check_for_fit_accepts_a_varied_dataset() {
    // Fit pairs: 19 in `launch-0.3`, 9 in `weave`.
    check_for_fit(Path::new("d.csv"), &dataset(), 28).unwrap();
    let e = check_for_fit(Path::new("d.csv"), &dataset(), 29).unwrap_err().to_string();
    assert_eq!(
        e,
        "d.csv: too few samples to fit: 28 one-step pair(s) in `fit` segments, 29 \
                   needed; record longer or more fit segments"
    );
}

#[test]
fn check_for_fit_refuses_constant_inputs_and_a_crawl() {
    let mut data = dataset();
    data.samples.iter_mut().for_each(|s| s.u[0] = 0.25);
    let e = check_for_fit(Path::new("d.csv"), &data, 1).unwrap_err().to_string();
    assert_eq!(
        e,
        "d.csv: d: constant at 0.25 over every fit sample, so the drivetrain's Cm1, \
                   Cm2 cannot be separated from Cm3, Cm4; add fit segments that vary the duty \
                   cycle d (launches at several d, coasting at d = 0)"
    );
    let mut data = dataset();
    // Held-out samples do not count: delta varies only in `held` and `weave`.
    data.samples.iter_mut().filter(|s| s.segment == 1).for_each(|s| s.u[1] = 0.0);
    let e = check_for_fit(Path::new("d.csv"), &data, 1).unwrap_err().to_string();
    assert_eq!(
        e,
        "d.csv: delta: constant at 0 over every fit sample, so the tyres are not \
                   excited laterally (Bf, Br, Cf, Cr, Df, Dr are not informed); add fit \
                   segments that vary the steering delta (steps, sweeps or weaving at several \
                   angles)"
    );
    let mut data = dataset();
    data.samples.iter_mut().for_each(|s| s.x[3] = s.x[3].min(0.4));
    let e = check_for_fit(Path::new("d.csv"), &data, 1).unwrap_err().to_string();
    assert_eq!(
        e,
        "d.csv: vx: the car never exceeds 0.5 m/s in the fit segments (max 0.4 \
                   m/s): nothing to fit; add segments that drive faster"
    );
}
