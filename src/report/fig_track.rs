//! The figures on the map: each car's trajectory on the track coloured by speed (the paper's
//! Fig. 4), and the small map of where an incident happened.
//!
//! Decisions:
//! - One panel per car, with one speed scale for all cars of the race (0 to the fastest speed
//!   seen, rounded up to 0.5 m/s), so that colours compare across panels. Speed is the planar
//!   speed `hypot(vx, vy)`.
//! - The path is cut into runs of one colour (speed quantised into [`SPEED_LEVELS`] levels),
//!   each one SVG polyline: a few hundred elements for a race instead of one per tick.
//! - Equal metres per pixel on both axes: a track is a shape.
//! - Only rows while the car was running are drawn (a finished car's rows are frozen).

use std::ops::Range;

use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};

use super::plot::{
    car_colour, draw_track, equal_aspect, span, speed_colour, svg, track_box, Area, Drawn, FONT,
    TS_RED,
};
use crate::model::{PX, PY, VX, VY};
use crate::race::RunRecord;
use crate::sim::Incident;

pub(super) const TRAJECTORY_SIZE: (u32, u32) = (860, 440);
pub(super) const MAP_SIZE: (u32, u32) = (240, 240);
/// Colour levels of the speed scale.
const SPEED_LEVELS: f64 = 48.0;
/// Half the side of an incident map (m).
const MAP_HALF_M: f64 = 5.0;
/// The paths an incident map shows: this long before its start and after (s).
const MAP_BEFORE_S: f64 = 2.0;
const MAP_AFTER_S: f64 = 1.0;

/// Planar speed (m/s) of car `i`'s row `k`.
fn speed(run: &RunRecord, i: usize, k: usize) -> f64 {
    let x = &run.cars[i].x[k];
    x[VX].hypot(x[VY])
}

/// The top of the shared speed scale (m/s).
pub(super) fn speed_scale(run: &RunRecord) -> f64 {
    let top = (0..run.cars.len())
        .flat_map(|i| run.cars[i].running().map(move |k| (i, k)))
        .map(|(i, k)| speed(run, i, k))
        .filter(|v| v.is_finite())
        .fold(0.0_f64, f64::max);
    ((top / 0.5).ceil() * 0.5).max(0.5)
}

/// Fig. 4 for car `i`: its path coloured by speed on the track, the obstacles drawn.
pub(super) fn trajectory_svg(run: &RunRecord, i: usize, vmax: f64) -> String {
    svg(TRAJECTORY_SIZE, |root| {
        let (main, bar) = root.split_horizontally(TRAJECTORY_SIZE.0 - 95);
        trajectory_panel(&main, run, i, vmax)?;
        colour_bar(&bar, vmax)
    })
}

fn trajectory_panel(area: &Area, run: &RunRecord, i: usize, vmax: f64) -> Drawn {
    let c = &run.cars[i];
    let (tx, ty) = track_box(&run.track);
    let obstacles = &run.setup.obstacles;
    let xs = c.running().map(|k| c.x[k][PX]).chain([tx.start, tx.end]);
    let xs = xs.chain(obstacles.iter().flat_map(|o| [o.x - o.radius, o.x + o.radius]));
    let ys = c.running().map(|k| c.x[k][PY]).chain([ty.start, ty.end]);
    let ys = ys.chain(obstacles.iter().flat_map(|o| [o.y - o.radius, o.y + o.radius]));
    let (x, y) = (span(xs, 0.02), span(ys, 0.02));
    let (w, h) = area.dim_in_pixel();
    let (margin, xl, yl) = (10, 42, 56);
    let (x, y) = equal_aspect(x, y, (w - 2 * margin - yl, h - 2 * margin - xl));
    let mut chart = ChartBuilder::on(area)
        .margin(margin)
        .x_label_area_size(xl)
        .y_label_area_size(yl)
        .build_cartesian_2d(x, y)?;
    chart
        .configure_mesh()
        .x_desc("x (m)")
        .y_desc("y (m)")
        .max_light_lines(0)
        .bold_line_style(RGBColor(235, 235, 235))
        .label_style((FONT, 13))
        .axis_desc_style((FONT, 15))
        .draw()?;
    let gamma = run.setup.cars.get(i).and_then(|e| e.gamma_margin_m);
    draw_track(&mut chart, &run.track, obstacles, gamma, None)?;

    let level = |v: f64| (v / vmax * SPEED_LEVELS).floor().clamp(0.0, SPEED_LEVELS - 1.0);
    let mut runs: Vec<(f64, Vec<(f64, f64)>)> = Vec::new();
    for k in c.running() {
        let (p, l) = ((c.x[k][PX], c.x[k][PY]), level(speed(run, i, k)));
        match runs.last_mut() {
            Some((cur, pts)) if *cur == l => pts.push(p),
            Some((_, pts)) => {
                pts.push(p);
                runs.push((l, vec![p]));
            }
            None => runs.push((l, vec![p])),
        }
    }
    let colour = |l: f64| speed_colour((l + 0.5) / SPEED_LEVELS);
    chart.draw_series(
        runs.into_iter().map(|(l, pts)| PathElement::new(pts, colour(l).stroke_width(3))),
    )?;
    if let Some(k) = c.running().next() {
        let start = (c.x[k][PX], c.x[k][PY]);
        chart.draw_series([Circle::new(start, 5, car_colour(i).filled())])?;
    }
    Ok(())
}

/// The speed scale beside a trajectory.
fn colour_bar(area: &Area, vmax: f64) -> Drawn {
    let mut bar = ChartBuilder::on(area)
        .margin_top(18)
        .margin_bottom(10 + 42)
        .margin_right(10)
        .y_label_area_size(62)
        .build_cartesian_2d(0.0..1.0, 0.0..vmax)?;
    bar.configure_mesh()
        .disable_mesh()
        .disable_x_axis()
        .y_desc("speed (m/s)")
        .y_labels(6)
        .label_style((FONT, 13))
        .axis_desc_style((FONT, 15))
        .draw()?;
    let n = 64;
    bar.draw_series((0..n).map(|k| {
        let (a, b) = (vmax * k as f64 / n as f64, vmax * (k + 1) as f64 / n as f64);
        Rectangle::new([(0.0, a), (1.0, b)], speed_colour((k as f64 + 0.5) / n as f64).filled())
    }))?;
    Ok(())
}

/// A map `2 × MAP_HALF_M` wide around incident `inc`: the track, the obstacles, the paths of
/// the cars involved from [`MAP_BEFORE_S`] before to [`MAP_AFTER_S`] after it began (a dot
/// where each was at its start), the contact point ringed in red, a 2 m scale bar.
pub(super) fn incident_svg(run: &RunRecord, inc: &Incident) -> String {
    svg(MAP_SIZE, |root| {
        let r = |c: f64| (c - MAP_HALF_M)..(c + MAP_HALF_M);
        let (x, y): (Range<f64>, Range<f64>) = (r(inc.x), r(inc.y));
        let mut chart = ChartBuilder::on(root).build_cartesian_2d(x.clone(), y.clone())?;
        let window = Some((x.clone(), y.clone()));
        draw_track(&mut chart, &run.track, &run.setup.obstacles, None, window)?;
        for (i, c) in run.cars.iter().enumerate() {
            if !inc.cars.contains(&c.car) {
                continue;
            }
            let window = |k: &usize| {
                let t = c.t[*k];
                t >= inc.t_start_s - MAP_BEFORE_S && t <= inc.t_start_s + MAP_AFTER_S
            };
            let pts: Vec<(f64, f64)> =
                (0..c.len()).filter(window).map(|k| (c.x[k][PX], c.x[k][PY])).collect();
            chart.draw_series([PathElement::new(pts, car_colour(i).stroke_width(2))])?;
            let at = c.t.partition_point(|&t| t <= inc.t_start_s).saturating_sub(1);
            if at < c.len() {
                let p = (c.x[at][PX], c.x[at][PY]);
                chart.draw_series([Circle::new(p, 4, car_colour(i).filled())])?;
            }
        }
        chart.draw_series([Circle::new((inc.x, inc.y), 9, TS_RED.stroke_width(2))])?;
        // Scale bar: 2 m at the bottom left.
        let (x0, y0) = (x.start + 0.5, y.start + 0.5);
        chart.draw_series([PathElement::new(
            vec![(x0, y0), (x0 + 2.0, y0)],
            BLACK.stroke_width(3),
        )])?;
        let font =
            TextStyle::from((FONT, 12).into_font()).pos(Pos::new(HPos::Center, VPos::Bottom));
        chart.draw_series([Text::new("2 m", (x0 + 1.0, y0 + 0.2), font)])?;
        Ok(())
    })
}
