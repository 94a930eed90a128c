//! The Fig. 2-like SVG and the Markdown report with a Table I.
//!
//! The figure is the paper's Fig. 2 for the one-step model of eq. (5): for every one-step
//! pair of the dataset (fit and held-out), the measured `vx`, `vy`, `ω` at `k + 1` against
//! the prediction from the measured state and input at `k`, over the sample index `k + 1`,
//! each channel with a residual panel (measured − predicted) under it, one legend for all
//! under the title. Held-out (validate) samples are on a grey band. Lines break where pairs
//! are not consecutive (a segment boundary, a dropped sample, a prediction that is not
//! finite, which is left out), so no line joins two experiments.
//!
//! Decisions:
//! - plotters with only `svg_backend` and `line_series`: without `ttf` or `ab_glyph` plotters
//!   uses its "naive" font module, which estimates text extents (0.7 em a byte) and lets the
//!   SVG backend write `<text>` elements that the viewer renders: no font file, no system
//!   library. Labels may be placed a few pixels off where the estimate errs.
//! - The figure is written to a `String` and is standalone SVG (`<svg xmlns=...>`); a
//!   drawing error, which the string backend has no way to produce, would give a small SVG
//!   that says so instead of a panic.
//! - Numbers in the report have 4 significant digits ([`sig`]), relative errors 2.

use std::error::Error;
use std::ops::Range;

use plotters::coord::types::RangedCoordf64;
use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};

use super::fit::{Bounds, Fit};
use super::validate::HorizonError;
use super::{one_step, Dataset, Role, NZ, ZETA_LABELS};
use crate::model::{VehicleParams, OMEGA, VX, VY};

/// Size of the figure (px).
pub const FIGURE_SIZE: (u32, u32) = (1000, 900);

/// The channels as the figure and the report label them.
const CHANNELS: [(&str, &str); 3] = [("vx", "m/s"), ("vy", "m/s"), ("ω", "rad/s")];

const MEASURED: RGBColor = RGBColor(31, 90, 200);
const PREDICTED: RGBColor = RGBColor(214, 39, 40);
const RESIDUAL: RGBColor = RGBColor(40, 130, 60);
const HELD_OUT: RGBAColor = RGBAColor(120, 120, 120, 0.18);
const FONT: &str = "sans-serif";

type Area<'a> = DrawingArea<SVGBackend<'a>, Shift>;
type Drawn = Result<(), Box<dyn Error>>;

/// One one-step pair as the figure draws it.
struct Point {
    /// Sample index of the measurement, `k + 1`.
    index: f64,
    role: Role,
    measured: [f64; 3],
    predicted: [f64; 3],
}

/// The Fig. 2-like SVG of `params`' one-step predictions over every pair of `data`.
pub fn figure_svg(data: &Dataset, params: &VehicleParams, substep_s: f64) -> String {
    let points = one_step_points(data, params, substep_s);
    let mut svg = String::new();
    match draw(&mut svg, &points) {
        Ok(()) => svg,
        Err(e) => error_svg(&e.to_string()),
    }
}

fn one_step_points(data: &Dataset, params: &VehicleParams, substep_s: f64) -> Vec<Point> {
    let fit = data.pairs(Role::Fit).map(|k| (k, Role::Fit));
    let mut ks: Vec<(usize, Role)> =
        fit.chain(data.pairs(Role::Validate).map(|k| (k, Role::Validate))).collect();
    ks.sort_by_key(|&(k, _)| k);
    let velocities = |x: &[f64; 6]| [x[VX], x[VY], x[OMEGA]];
    ks.into_iter()
        .map(|(k, role)| {
            let (a, b) = (&data.samples[k], &data.samples[k + 1]);
            let p = one_step(params, &a.x, &a.u, data.ts, substep_s);
            Point {
                index: (k + 1) as f64,
                role,
                measured: velocities(&b.x),
                predicted: velocities(&p),
            }
        })
        .filter(|p| p.measured.iter().chain(&p.predicted).all(|v| v.is_finite()))
        .collect()
}

/// Runs of consecutive pairs: one line each, and one role each (a run is in one segment).
fn runs(points: &[Point]) -> Vec<&[Point]> {
    points.chunk_by(|a, b| b.index - a.index == 1.0).collect()
}

fn draw(svg: &mut String, points: &[Point]) -> Drawn {
    let root = SVGBackend::with_string(svg, FIGURE_SIZE).into_drawing_area();
    root.fill(&WHITE)?;
    let title = "One-step prediction of eq. (5): measured at k+1 against the model from k \
                 (cf. the paper's Fig. 2)";
    let (key, mut rest) = root.titled(title, (FONT, 20))?.split_vertically(26);
    legend_strip(&key, points.iter().any(|p| p.role == Role::Validate))?;
    let x = x_range(points);
    // Three rows of a value panel (2 units) over a residual panel (1 unit); the last
    // residual panel also holds the x axis description.
    let unit = (rest.dim_in_pixel().1 - 18) / 9;
    for c in 0..3 {
        let (top, below) = rest.split_vertically(2 * unit);
        let (middle, below) =
            if c < 2 { below.split_vertically(unit) } else { (below.clone(), below) };
        value_panel(&top, points, c, x.clone())?;
        residual_panel(&middle, points, c, x.clone(), c == 2)?;
        rest = below;
    }
    root.present()?;
    Ok(())
}

/// One legend for all panels, in a strip under the title.
fn legend_strip(area: &Area, held_out: bool) -> Drawn {
    let font = TextStyle::from((FONT, 15).into_font()).pos(Pos::new(HPos::Left, VPos::Center));
    let y = 13;
    let mut x = 80;
    for (label, colour) in [
        ("measured", MEASURED),
        ("predicted (one step)", PREDICTED),
        ("residual: measured − predicted", RESIDUAL),
    ] {
        area.draw(&PathElement::new(vec![(x, y), (x + 28, y)], colour.stroke_width(2)))?;
        area.draw(&Text::new(label, (x + 34, y), font.clone()))?;
        x += 34 + 7 * label.chars().count() as i32 + 40;
    }
    if held_out {
        area.draw(&Rectangle::new([(x, y - 7), (x + 28, y + 7)], HELD_OUT.filled()))?;
        area.draw(&Text::new("held out (validate segments)", (x + 34, y), font))?;
    }
    Ok(())
}

fn value_panel(area: &Area, points: &[Point], c: usize, x: Range<f64>) -> Drawn {
    let (name, unit) = CHANNELS[c];
    let y = y_range(points.iter().flat_map(|p| [p.measured[c], p.predicted[c]]));
    let mut chart = panel(area, x, y.clone(), 18)?;
    mesh(&mut chart, &y, format!("{name} ({unit})"), 5, None)?;
    shade(&mut chart, points, &y)?;
    for run in runs(points) {
        let measured = run.iter().map(|p| (p.index, p.measured[c]));
        chart.draw_series(LineSeries::new(measured, MEASURED.stroke_width(2)))?;
        let predicted = run.iter().map(|p| (p.index, p.predicted[c]));
        chart.draw_series(LineSeries::new(predicted, PREDICTED.stroke_width(1)))?;
    }
    Ok(())
}

fn residual_panel(area: &Area, points: &[Point], c: usize, x: Range<f64>, last: bool) -> Drawn {
    let (name, unit) = CHANNELS[c];
    let residual = |p: &Point| p.measured[c] - p.predicted[c];
    let y = y_range(points.iter().map(residual).chain([0.0]));
    let mut chart = panel(area, x.clone(), y.clone(), if last { 36 } else { 18 })?;
    let x_desc = last.then_some("sample index k+1");
    mesh(&mut chart, &y, format!("{name} resid. ({unit})"), 3, x_desc)?;
    shade(&mut chart, points, &y)?;
    chart.draw_series(LineSeries::new([(x.start, 0.0), (x.end, 0.0)], BLACK.stroke_width(1)))?;
    for run in runs(points) {
        let r = run.iter().map(|p| (p.index, residual(p)));
        chart.draw_series(LineSeries::new(r, RESIDUAL.stroke_width(1)))?;
    }
    Ok(())
}

type Chart<'a, 'b> = ChartContext<'a, SVGBackend<'b>, Cartesian2d<RangedCoordf64, RangedCoordf64>>;

fn panel<'a, 'b>(
    area: &'a Area<'b>,
    x: Range<f64>,
    y: Range<f64>,
    x_labels_px: u32,
) -> Result<Chart<'a, 'b>, Box<dyn Error>> {
    let chart = ChartBuilder::on(area)
        .margin_top(5)
        .margin_right(20)
        .x_label_area_size(x_labels_px)
        .y_label_area_size(78)
        .build_cartesian_2d(x, y)?;
    Ok(chart)
}

fn mesh(
    chart: &mut Chart,
    y: &Range<f64>,
    y_desc: String,
    y_labels: usize,
    x_desc: Option<&str>,
) -> Drawn {
    let decimals = tick_decimals(y, y_labels);
    let y_format =
        move |v: &f64| format!("{:.*}", decimals, if v.abs() < 1e-12 { 0.0 } else { *v });
    let mut mesh = chart.configure_mesh();
    mesh.y_desc(y_desc)
        .x_labels(12)
        .y_labels(y_labels)
        .x_label_formatter(&|v| format!("{v:.0}"))
        .y_label_formatter(&y_format)
        .label_style((FONT, 13))
        .axis_desc_style((FONT, 15));
    if let Some(d) = x_desc {
        mesh.x_desc(d);
    }
    mesh.draw()?;
    Ok(())
}

/// Decimals for ticks about `span / n` apart, rounded up to 1, 2 or 5 times a power of 10
/// as plotters places them.
fn tick_decimals(y: &Range<f64>, n: usize) -> usize {
    let step = (y.end - y.start) / n.max(1) as f64;
    let e = step.log10().floor();
    let e = if step / 10f64.powf(e) > 5.0 { e + 1.0 } else { e };
    (-e).clamp(0.0, 9.0) as usize
}

/// The grey band over the held-out runs.
fn shade(chart: &mut Chart, points: &[Point], y: &Range<f64>) -> Drawn {
    let bands = runs(points)
        .into_iter()
        .filter(|r| r[0].role == Role::Validate)
        .map(|r| (r[0].index - 0.5, r[r.len() - 1].index + 0.5))
        .map(|(a, b)| Rectangle::new([(a, y.start), (b, y.end)], HELD_OUT.filled()));
    chart.draw_series(bands)?;
    Ok(())
}

fn x_range(points: &[Point]) -> Range<f64> {
    let last = points.last().map_or(1.0, |p| p.index);
    let first = points.first().map_or(0.0, |p| p.index);
    (first - 1.0).max(0.0)..(last + 1.0)
}

/// The span of the finite `values`, padded by 8 %, never empty.
fn y_range(values: impl Iterator<Item = f64>) -> Range<f64> {
    let (lo, hi) = values
        .filter(|v| v.is_finite())
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| (lo.min(v), hi.max(v)));
    if lo > hi {
        return -1.0..1.0;
    }
    let pad = ((hi - lo) * 0.08).max(1e-3 * hi.abs().max(lo.abs())).max(1e-6);
    (lo - pad)..(hi + pad)
}

fn error_svg(message: &str) -> String {
    let text = message.replace('&', "&amp;").replace('<', "&lt;").replace('>', "&gt;");
    let (w, h) = FIGURE_SIZE;
    format!(
        "<svg width=\"{w}\" height=\"{h}\" viewBox=\"0 0 {w} {h}\" \
         xmlns=\"http://www.w3.org/2000/svg\">\n<text x=\"20\" y=\"40\" \
         font-family=\"{FONT}\">figure not drawn: {text}</text>\n</svg>\n"
    )
}

/// What the report is about.
pub struct ReportInput<'a> {
    /// The dataset's path as the user named it.
    pub data_path: &'a str,
    pub data: &'a Dataset,
    pub fit: &'a Fit,
    pub bounds: &'a Bounds,
    /// The true parameters when the data are simulated: a column of Table I and of the
    /// combinations.
    pub truth: Option<&'a VehicleParams>,
    /// Multi-step errors of the fitted model on the held-out segments.
    pub validation: &'a [HorizonError],
    /// A label and the same errors with other parameters (e.g. the paper's), side by side.
    pub baseline_validation: Option<(&'a str, &'a [HorizonError])>,
    /// The figure's file name, relative to the report.
    pub figure_file: &'a str,
}

/// The Markdown report: data, Table I, identifiability, starts, residuals, validation and
/// the figure.
pub fn markdown(input: &ReportInput) -> String {
    let sections = [
        "# System identification of ζ (paper section II-B)\n".to_owned(),
        data_section(input),
        parameter_table(input),
        identifiability_section(input),
        starts_section(input.fit),
        residual_section(input.fit),
        validation_section(input),
        format!("## Figure\n\n![Fig. 2]({})\n", input.figure_file),
    ];
    sections.join("\n")
}

fn data_section(input: &ReportInput) -> String {
    let d = input.data;
    let (fit, val) = (d.pairs(Role::Fit).count(), d.pairs(Role::Validate).count());
    let mut s = format!(
        "## Data\n\n`{}`: {} samples at ts = {} s; {} one-step pairs ({fit} fit, {val} held out), \
         {} fitted on (above the fit's minimum speed).\n\n\
         | segment | role | samples | duration (s) |\n|---|---|---:|---:|\n",
        input.data_path,
        d.samples.len(),
        d.ts,
        fit + val,
        input.fit.pairs
    );
    for (i, seg) in d.segments.iter().enumerate() {
        let n = d.samples.iter().filter(|x| x.segment == i).count();
        s += &format!(
            "| {} | {} | {n} | {} |\n",
            seg.name,
            seg.role.name(),
            sig(n as f64 * d.ts, 4)
        );
    }
    s
}

fn parameter_table(input: &ReportInput) -> String {
    let (f, b) = (input.fit, input.bounds);
    let truth = input.truth.map(|t| t.zeta());
    let mut s = String::from(
        "## Parameters (cf. Table I)\n\n| parameter | fitted | ± std err | rel. | bounds |",
    );
    s += if truth.is_some() {
        " true | error |\n|---|---:|---:|---:|---|---:|---:|\n"
    } else {
        "\n|---|---:|---:|---:|---|\n"
    };
    for i in 0..NZ {
        let flag = if f.at_bound[i] { " **on bound**" } else { "" };
        s += &format!(
            "| {} | {}{flag} | {} | {} | [{}, {}] |",
            ZETA_LABELS[i],
            sig(f.zeta[i], 4),
            sig(f.std_err[i], 2),
            percent(f.std_err[i] / f.zeta[i].abs()),
            sig(b.lo[i], 4),
            sig(b.hi[i], 4)
        );
        if let Some(t) = truth {
            s += &format!(" {} | {} |", sig(t[i], 4), signed_percent(f.zeta[i] / t[i] - 1.0));
        }
        s.push('\n');
    }
    let p = &f.params;
    s + &format!(
        "\nKept, not identified (weighed and measured): m = {} kg, lf = {} m, lr = {} m, \
         Jz = {} kg m².\n",
        sig(p.m, 4),
        sig(p.lf, 4),
        sig(p.lr, 4),
        sig(p.iz, 4)
    )
}

fn identifiability_section(input: &ReportInput) -> String {
    let id = &input.fit.identifiability;
    let mut s = String::from("## Identifiability\n\n");
    for line in id.summary() {
        s += &format!("- {line}\n");
    }
    let names = |pick: bool| -> Vec<&str> {
        (0..NZ).filter(|&i| id.determined[i] == pick).map(|i| ZETA_LABELS[i]).collect()
    };
    s += &format!("\nDetermined one by one: {}.", list(&names(true)));
    s += &format!(" Not on their own: {}.\n", list(&names(false)));
    if let Some(sigma) = input.fit.prior_sigma_log {
        s += &format!(
            "\nAlong the weak directions the fit keeps the base profile's values: a prior of σ = {:.0} % \
             in ln ζ toward them fixes the split the data leave open, and is nothing next to what the \
             data give a determined parameter. The standard errors above are the data's alone.\n",
            100.0 * sigma
        );
    }
    if id.combinations.is_empty() {
        return s;
    }
    let truth = input.truth.map(|t| t.zeta());
    s += "\n| combination | value | rel. err |";
    s += if truth.is_some() {
        " true | error |\n|---|---:|---:|---:|---:|\n"
    } else {
        "\n|---|---:|---:|\n"
    };
    for c in &id.combinations {
        s += &format!("| {} | {} | {} |", c.label(), sig(c.value, 4), percent(c.rel_std_err));
        if let Some(t) = &truth {
            let v = c.of(t);
            s += &format!(" {} | {} |", sig(v, 4), signed_percent(c.value / v - 1.0));
        }
        s.push('\n');
    }
    s
}

fn starts_section(fit: &Fit) -> String {
    let mut s = String::from(
        "## Starts (best first)\n\n\
         | # | cost | iterations | converged | from ζ |\n|---:|---:|---:|---|---|\n",
    );
    for (i, st) in fit.starts.iter().enumerate() {
        let from: Vec<String> = st.from.iter().map(|v| sig(*v, 3)).collect();
        let ok = if st.converged { "yes" } else { "no" };
        s += &format!(
            "| {} | {} | {} | {ok} | {} |\n",
            i + 1,
            sig(st.cost, 4),
            st.iterations,
            from.join(", ")
        );
    }
    s
}

fn residual_section(fit: &Fit) -> String {
    let mut s = format!(
        "## One-step residuals\n\nOver the {} fitted pairs; σ, the noise the fit weighs the \
         channels by, is the RMS floored at the resolution.\n\n\
         | channel | RMS | σ |\n|---|---:|---:|\n",
        fit.pairs
    );
    for (c, (name, unit)) in CHANNELS.iter().enumerate() {
        s += &format!("| {name} ({unit}) | {} | {} |\n", sig(fit.rms[c], 4), sig(fit.sigma[c], 4));
    }
    s
}

fn validation_section(input: &ReportInput) -> String {
    let mut s = String::from(
        "## Validation on held-out segments\n\nOpen-loop prediction from the measured state \
         with the measured inputs; RMS error at the end of the horizon.\n\n\
         | horizon (s) | parameters | windows | vx RMS (m/s) | vy RMS (m/s) | ω RMS (rad/s) \
         | position RMS (m) |\n|---:|---|---:|---:|---:|---:|---:|\n",
    );
    let row = |who: &str, h: &HorizonError| {
        let [vx, vy, w] = h.rms.map(|v| sig(v, 3));
        format!(
            "| {} | {who} | {} | {vx} | {vy} | {w} | {} |\n",
            sig(h.horizon_s, 3),
            h.windows,
            sig(h.position_rms_m, 3)
        )
    };
    let baseline = input.baseline_validation.unwrap_or(("", &[]));
    let mut used = vec![false; baseline.1.len()];
    for h in input.validation {
        s += &row("fitted", h);
        for (j, b) in baseline.1.iter().enumerate() {
            if !used[j] && (b.horizon_s - h.horizon_s).abs() < 1e-9 {
                used[j] = true;
                s += &row(baseline.0, b);
            }
        }
    }
    for (b, _) in baseline.1.iter().zip(&used).filter(|(_, used)| !**used) {
        s += &row(baseline.0, b);
    }
    if input.validation.is_empty() && baseline.1.is_empty() {
        s += "| – | no held-out windows | 0 | | | | |\n";
    }
    s
}

/// `x` with `n` significant digits: plain between 1e-3 and 1e5, scientific outside.
pub fn sig(x: f64, n: usize) -> String {
    if !x.is_finite() {
        return if x.is_nan() { "–".into() } else { "∞".into() };
    }
    if x == 0.0 {
        return "0".into();
    }
    let e = x.abs().log10().floor() as i32;
    if (-3..5).contains(&e) {
        format!("{:.*}", (n as i32 - 1 - e).max(0) as usize, x)
    } else {
        format!("{:.*e}", n.saturating_sub(1), x)
    }
}

fn percent(rel: f64) -> String {
    format!("{} %", sig(100.0 * rel, 2))
}

fn signed_percent(rel: f64) -> String {
    let p = 100.0 * rel;
    format!("{}{} %", if p > 0.0 { "+" } else { "" }, sig(p, 2))
}

fn list(names: &[&str]) -> String {
    if names.is_empty() {
        "none".into()
    } else {
        names.join(", ")
    }
}

#[cfg(test)]
mod tests;
