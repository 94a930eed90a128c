//! The figures over time: each car's inputs `d` and `δ` against their bounds (the paper's
//! Fig. 5), the lap times, and the gaps between the cars over the race.
//!
//! The gap of a car to the winner (the leaderboard's first) at race time `t` is how long ago
//! the winner was where the car is now: `t − T_w(p(t))`, with `p` the car's distance along the
//! centre line from the start line and `T_w(p)` the first time the winner got that far. It is
//! the gap a timing screen shows at every point of the track, negative while the car is ahead;
//! a car's line ends when it stops running, or where the winner never got to.

use std::ops::Range;

use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};

use super::plot::{car_colour, span, svg, Area, Chart, Drawn, BOUND, FONT};
use crate::race::RunRecord;

pub(super) const INPUTS_SIZE: (u32, u32) = (860, 380);
pub(super) const SERIES_SIZE: (u32, u32) = (860, 340);

/// Tick labels with `decimals` decimals and no "-0.0".
fn ticks(v: f64, decimals: usize) -> String {
    let s = format!("{v:.decimals$}");
    let zero = s.trim_start_matches('-').chars().all(|c| c == '0' || c == '.');
    if zero {
        s.trim_start_matches('-').to_owned()
    } else {
        s
    }
}

/// Decimals for about ten ticks over `r`, as plotters places them (1, 2 or 5 × 10^k apart).
fn decimals(r: &Range<f64>) -> usize {
    let step = (r.end - r.start).abs() / 10.0;
    if !(step.is_finite() && step > 0.0) {
        return 1;
    }
    (-step.log10().floor()).clamp(0.0, 6.0) as usize
}

fn mesh(chart: &mut Chart, x_desc: Option<&str>, y_desc: &str) -> Drawn {
    let (xd, yd) = (decimals(&chart.x_range()), decimals(&chart.y_range()));
    let (xf, yf) = (move |v: &f64| ticks(*v, xd), move |v: &f64| ticks(*v, yd));
    let mut m = chart.configure_mesh();
    m.y_desc(y_desc)
        .x_label_formatter(&xf)
        .y_label_formatter(&yf)
        .max_light_lines(0)
        .bold_line_style(RGBColor(225, 225, 225))
        .label_style((FONT, 13))
        .axis_desc_style((FONT, 15));
    if let Some(d) = x_desc {
        m.x_desc(d);
    }
    m.draw()?;
    Ok(())
}

/// Fig. 5 for car `i`: `d` over time with its bounds `d̲`, `d̄` (dashed), and `δ` under it
/// with `δ̲`, `δ̄` and the rules' steering stop when it differs.
pub(super) fn inputs_svg(run: &RunRecord, i: usize) -> String {
    svg(INPUTS_SIZE, |root| {
        let c = &run.cars[i];
        let e = &run.setup.cars[i];
        let t_end = c.running().map(|k| c.t[k]).fold(run.setup.ts, f64::max);
        let x = 0.0..t_end;
        let (top, bottom) = root.split_vertically(INPUTS_SIZE.1 / 2 - 10);
        let colour = car_colour(i);
        for (panel, area, ch) in [(0, &top, 0usize), (1, &bottom, 1usize)] {
            let (lo, hi) = (e.u_min[ch], e.u_max[ch]);
            let mut bounds = vec![(lo, "min"), (hi, "max")];
            if ch == 1 && (run.setup.max_steer_rad - hi).abs() > 1e-9 {
                bounds.push((run.setup.max_steer_rad, "stop"));
                bounds.push((-run.setup.max_steer_rad, "stop"));
            }
            let values = c.running().map(|k| c.u[k][ch]).chain(bounds.iter().map(|b| b.0));
            let y = span(values, 0.08);
            let mut chart = ChartBuilder::on(area)
                .margin_top(8)
                .margin_right(48)
                .margin_left(8)
                .x_label_area_size(if panel == 1 { 42 } else { 22 })
                .y_label_area_size(62)
                .build_cartesian_2d(x.clone(), y)?;
            let (x_desc, y_desc) =
                if ch == 0 { (None, "d (duty, 1)") } else { (Some("time (s)"), "δ (rad)") };
            mesh(&mut chart, x_desc, y_desc)?;
            for (b, label) in &bounds {
                let line = vec![(x.start, *b), (x.end, *b)];
                chart.draw_series(DashedLineSeries::new(line, 6, 4, BOUND.stroke_width(1)))?;
                let font =
                    TextStyle::from((FONT, 13).into_font()).pos(Pos::new(HPos::Left, VPos::Center));
                // Backend pixels are the root's coordinates, not the panel's.
                let at = chart.backend_coord(&(x.end, *b));
                root.draw(&Text::new(label.to_string(), (at.0 + 4, at.1), font))?;
            }
            let pts = c.running().map(|k| (c.t[k], c.u[k][ch]));
            chart.draw_series(LineSeries::new(pts, colour.stroke_width(1)))?;
        }
        Ok(())
    })
}

/// Each car's lap times (s) over the lap number, one line per car.
pub(super) fn laps_svg(run: &RunRecord) -> String {
    let board = &run.results.results.leaderboard;
    if board.iter().all(|s| s.lap_times_s.is_empty()) {
        return super::plot::message_svg(SERIES_SIZE, "No lap was completed.");
    }
    svg(SERIES_SIZE, |root| {
        let laps = board.iter().map(|s| s.lap_times_s.len()).max().unwrap_or(0).max(1);
        let y = span(board.iter().flat_map(|s| s.lap_times_s.iter().copied()), 0.1);
        let mut chart = ChartBuilder::on(root)
            .margin(10)
            .margin_right(20)
            .x_label_area_size(42)
            .y_label_area_size(62)
            .build_cartesian_2d(0.5..laps as f64 + 0.5, y)?;
        chart
            .configure_mesh()
            .x_desc("lap")
            .y_desc("lap time (s)")
            .x_labels(laps.min(20) + 1)
            .x_label_formatter(&|v| {
                if v.fract().abs() < 1e-9 {
                    format!("{v:.0}")
                } else {
                    String::new()
                }
            })
            .max_light_lines(0)
            .bold_line_style(RGBColor(225, 225, 225))
            .label_style((FONT, 13))
            .axis_desc_style((FONT, 15))
            .draw()?;
        for (i, e) in run.setup.cars.iter().enumerate() {
            let Some(s) = board.iter().find(|s| s.car == e.info.car) else { continue };
            let colour = car_colour(i);
            let pts: Vec<(f64, f64)> =
                s.lap_times_s.iter().enumerate().map(|(k, &t)| ((k + 1) as f64, t)).collect();
            chart
                .draw_series(LineSeries::new(pts.clone(), colour.stroke_width(2)))?
                .label(e.info.car.clone())
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 20, y)], colour.stroke_width(2))
                });
            chart.draw_series(pts.into_iter().map(|p| Circle::new(p, 4, colour.filled())))?;
        }
        legend(&mut chart)
    })
}

fn legend<'a, 'b: 'a>(chart: &mut Chart<'a, 'b>) -> Drawn {
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperRight)
        .background_style(WHITE.mix(0.9))
        .border_style(RGBColor(180, 180, 180))
        .label_font((FONT, 13))
        .draw()?;
    Ok(())
}

/// The absolute distance along the centre line from the start line (m) of car `i`'s rows:
/// its progress plus where its first row was (behind the line on the grid: negative).
fn distance(run: &RunRecord, i: usize) -> Vec<f64> {
    let c = &run.cars[i];
    let Some(first) = c.x.first() else { return Vec::new() };
    let s0 = run.track.project([first[0], first[1]], None).s;
    let offset = run.track.progress_delta(0.0, s0);
    c.progress_m.iter().map(|p| p + offset).collect()
}

/// The gap to the winner over the race, one line per other car (see the module).
pub(super) fn gaps_svg(run: &RunRecord) -> String {
    let Some(winner) = run.results.results.leaderboard.first() else {
        return super::plot::message_svg(SERIES_SIZE, "no leaderboard");
    };
    let Some(w) = run.cars.iter().position(|c| c.car == winner.car) else {
        return super::plot::message_svg(SERIES_SIZE, "no telemetry of the leader");
    };
    // The winner's first time at each distance: running maximum of its distance, then
    // interpolated where it crossed `p`.
    let wd = distance(run, w);
    let wt = &run.cars[w].t;
    let mut reach: Vec<(f64, f64)> = Vec::with_capacity(wd.len());
    for (k, &d) in wd.iter().enumerate() {
        if reach.last().is_none_or(|&(best, _)| d > best) {
            reach.push((d, wt[k]));
        }
    }
    let time_at = |p: f64| -> Option<f64> {
        let j = reach.partition_point(|&(d, _)| d < p);
        if j == 0 || j >= reach.len() {
            return (j == 0 && !reach.is_empty()).then(|| reach[0].1);
        }
        let ((d0, t0), (d1, t1)) = (reach[j - 1], reach[j]);
        Some(t0 + (t1 - t0) * (p - d0) / (d1 - d0))
    };
    let step = 3; // every third tick: 10 points per second at 30 Hz
    let lines: Vec<(usize, Vec<(f64, f64)>)> = (0..run.cars.len())
        .filter(|&i| i != w)
        .map(|i| {
            let c = &run.cars[i];
            let d = distance(run, i);
            let pts = c
                .running()
                .step_by(step)
                .filter_map(|k| Some((c.t[k], c.t[k] - time_at(d[k])?)))
                .collect();
            (i, pts)
        })
        .collect();
    let t_end = run.cars.iter().flat_map(|c| c.t.last().copied()).fold(1.0, f64::max);
    let y: Range<f64> =
        span(lines.iter().flat_map(|(_, l)| l.iter().map(|p| p.1)).chain([0.0]), 0.08);
    svg(SERIES_SIZE, |root: &Area| {
        let mut chart = ChartBuilder::on(root)
            .margin(10)
            .margin_right(20)
            .x_label_area_size(42)
            .y_label_area_size(62)
            .build_cartesian_2d(0.0..t_end, y)?;
        mesh(&mut chart, Some("race time (s)"), &format!("gap to {} (s)", winner.car))?;
        chart
            .draw_series([PathElement::new(
                vec![(0.0, 0.0), (t_end, 0.0)],
                car_colour(w).stroke_width(1),
            )])?
            .label(format!("{} (leader)", winner.car))
            .legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 20, y)], car_colour(w).stroke_width(2))
            });
        for (i, pts) in lines {
            let colour = car_colour(i);
            chart
                .draw_series(LineSeries::new(pts, colour.stroke_width(2)))?
                .label(run.cars[i].car.clone())
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 20, y)], colour.stroke_width(2))
                });
        }
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::UpperLeft)
            .background_style(WHITE.mix(0.9))
            .border_style(RGBColor(180, 180, 180))
            .label_font((FONT, 13))
            .draw()?;
        Ok(())
    })
}
