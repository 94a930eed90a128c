//! The histogram of solve time per control step with `Ts` marked (the paper's Fig. 6), and the
//! numbers of its Table III.
//!
//! Decisions:
//! - The solve time is what each car's agent reported with its command (wall clock, ms), over
//!   the ticks it was running; ticks without a report (missed) are not in it.
//! - A logarithmic time axis: the paper's NMPC solves in about 1 ms against Ts = 33 ms, and
//!   pure pursuit in microseconds, so on a linear axis every bar would sit in the first pixel
//!   left of a lone red line. Bins are equal on that axis ([`BINS`] of them, from the fastest
//!   solve to past `Ts` or the slowest), heights in % of the car's control steps as the paper
//!   has them. `Ts` is the red bar; the mean is dashed.

use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};

use super::plot::{car_colour, svg, FONT, TS_RED};
use crate::race::{CarTrace, RunRecord};
use crate::stats::Summary;

pub(super) const HIST_SIZE: (u32, u32) = (560, 330);
const BINS: usize = 36;

/// Table III's row for one car.
pub(super) struct SolveRow {
    pub steps: usize,
    pub summary: Summary,
    /// Steps whose solve took longer than Ts.
    pub over_ts: usize,
}

pub(super) fn solve_row(c: &CarTrace, ts_ms: f64) -> SolveRow {
    let v = c.solve_times();
    SolveRow {
        steps: v.len(),
        summary: Summary::of(&v),
        over_ts: v.iter().filter(|&&x| x > ts_ms).count(),
    }
}

/// Fig. 6 for car `i`.
pub(super) fn histogram_svg(run: &RunRecord, i: usize) -> String {
    let v = run.cars[i].solve_times();
    let ts_ms = run.setup.ts * 1e3;
    if v.is_empty() {
        return super::plot::message_svg(HIST_SIZE, "no solve times reported");
    }
    let fastest = v.iter().copied().fold(f64::INFINITY, f64::min).max(1e-4);
    let slowest = v.iter().copied().fold(0.0, f64::max);
    let lo = 10f64.powf((fastest * 0.8).log10().floor());
    let hi = 10f64.powf((ts_ms.max(slowest) * 1.5).log10().ceil());
    let (llo, lhi) = (lo.log10(), hi.log10());
    let edge = |b: usize| 10f64.powf(llo + (lhi - llo) * b as f64 / BINS as f64);
    let mut counts = [0usize; BINS];
    for &x in &v {
        let b = ((x.max(lo).log10() - llo) / (lhi - llo) * BINS as f64).floor() as usize;
        counts[b.min(BINS - 1)] += 1;
    }
    let pct: Vec<f64> = counts.iter().map(|&n| 100.0 * n as f64 / v.len() as f64).collect();
    let top = pct.iter().copied().fold(0.0, f64::max) * 1.15;
    let mean = Summary::of(&v).mean;
    let colour = car_colour(i);
    svg(HIST_SIZE, |root| {
        let mut chart = ChartBuilder::on(root)
            .margin(10)
            .margin_right(20)
            .x_label_area_size(42)
            .y_label_area_size(56)
            .build_cartesian_2d((lo..hi).log_scale(), 0.0..top.max(1.0))?;
        chart
            .configure_mesh()
            .x_desc("solve time per step (ms, log scale)")
            .y_desc("% control steps")
            .x_label_formatter(&|v| trim(*v))
            .max_light_lines(0)
            .bold_line_style(RGBColor(225, 225, 225))
            .label_style((FONT, 13))
            .axis_desc_style((FONT, 15))
            .draw()?;
        chart.draw_series((0..BINS).filter(|&b| counts[b] > 0).map(|b| {
            Rectangle::new([(edge(b), 0.0), (edge(b + 1), pct[b])], colour.mix(0.8).filled())
        }))?;
        let font = TextStyle::from((FONT, 13).into_font()).pos(Pos::new(HPos::Right, VPos::Top));
        let y_top = top.max(1.0);
        chart.draw_series([PathElement::new(
            vec![(ts_ms, 0.0), (ts_ms, y_top)],
            TS_RED.stroke_width(3),
        )])?;
        chart.draw_series([Text::new(
            format!("Ts = {} ms ", trim(ts_ms)),
            (ts_ms, y_top * 0.97),
            font.color(&TS_RED),
        )])?;
        let dashed =
            DashedLineSeries::new(vec![(mean, 0.0), (mean, y_top)], 5, 4, BLACK.stroke_width(1));
        chart.draw_series(dashed)?;
        let font = TextStyle::from((FONT, 13).into_font()).pos(Pos::new(HPos::Left, VPos::Top));
        chart.draw_series([Text::new(
            format!(" mean {} ms", sig3(mean)),
            (mean, y_top * 0.97),
            font,
        )])?;
        Ok(())
    })
}

/// Three significant digits: 0.257, 1.23, 0.00123.
pub(super) fn sig3(v: f64) -> String {
    if !(v.is_finite() && v > 0.0) {
        return format!("{v}");
    }
    let d = (2.0 - v.log10().floor()).clamp(0.0, 9.0) as usize;
    format!("{v:.d$}")
}

/// A number as short as it reads: 0.01, 1, 33.
fn trim(v: f64) -> String {
    let s = format!("{v:.4}");
    let s = s.trim_end_matches('0').trim_end_matches('.');
    s.to_owned()
}
