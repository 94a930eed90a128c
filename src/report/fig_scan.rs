//! One car's lidar scan at a chosen race time, as `pitwall report RUN_DIR --scan CAR --at T`
//! writes it: the scan drawn in the world (SVG) and its beams as a table (CSV). The scan is
//! recomputed from the run folder ([`RunScans`]), exactly as the race took it.
//!
//! The figure: the track around the car (surface, edges, obstacles), the other cars on the
//! track at that tick (their boxes), the car itself (its box, the lidar a black dot), every
//! beam as a faint ray, and each beam's return as a red dot (a beam that meets nothing within
//! the range has no dot). Equal metres per pixel on both axes, the window fitted to the rays.

use plotters::prelude::*;

use super::plot::{
    car_colour, clip_polygon, draw_track, equal_aspect, runs_in, span, svg, Drawn, FONT, TS_RED,
};
use crate::race::{RunRecord, RunScans};
use crate::sim::collide::Place;
use crate::sim::lidar::LidarSpec;
use crate::sim::Body;

const SIZE: (u32, u32) = (760, 760);

/// A scan as written: which tick it is, the figure and the table.
#[derive(Debug, Clone)]
pub struct ScanAt {
    pub car: String,
    /// The scan's tick and race time (s): the newest scan at or before the time asked for.
    pub tick: u64,
    pub t_s: f64,
    /// Beams that met something within the range, of all beams.
    pub returns: usize,
    pub beams: usize,
    pub svg: String,
    /// `beam,angle_rad,range_m,x_m,y_m`: the bearing from the car's heading (CCW positive),
    /// the range as the race read it (f32, shortest exact form), the end point in the world.
    pub csv: String,
}

/// Why a scan cannot be given; one line each, naming what is wrong.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ScanAtError {
    #[error("no car {car:?} in this race; its cars are {}", cars.join(", "))]
    UnknownCar { car: String, cars: Vec<String> },
    #[error(
        "car {car:?} carries no lidar in this race ({})",
        if with.is_empty() {
            "no car does: its scenario.toml has no [sensors.lidar]".to_owned()
        } else {
            format!("it says lidar = false; the cars with one are {}", with.join(", "))
        }
    )]
    NoLidar { car: String, with: Vec<String> },
    #[error("--at {t} s is outside the race: its telemetry runs from 0 to {end} s")]
    OutsideRace { t: f64, end: f64 },
    #[error("car {car:?} took no scan at or before {t} s (it was not on the track)")]
    NoScan { car: String, t: f64 },
}

/// Car `car`'s newest scan at or before race time `t_s` (s), drawn and tabulated.
pub fn scan_at(run: &RunRecord, car: &str, t_s: f64) -> Result<ScanAt, ScanAtError> {
    let cars: Vec<String> = run.cars.iter().map(|c| c.car.clone()).collect();
    let Some(i) = cars.iter().position(|c| c == car) else {
        return Err(ScanAtError::UnknownCar { car: car.to_owned(), cars });
    };
    let scans = RunScans::new(run);
    let Some(lidar) = scans.lidar(i).copied() else {
        let with = (0..cars.len()).filter(|&j| scans.lidar(j).is_some());
        let with = with.map(|j| cars[j].clone()).collect();
        return Err(ScanAtError::NoLidar { car: car.to_owned(), with });
    };
    let ts = run.setup.ts;
    let last = run.cars[i].tick.last().copied().unwrap_or(0);
    let end = (last as f64 * ts * 1e6).round() / 1e6;
    if !(t_s >= 0.0 && t_s <= end + 1e-9) {
        return Err(ScanAtError::OutsideRace { t: t_s, end });
    }
    // A hair over, so that a time printed from a tick (0.099 for tick 3) is that tick.
    let asked = ((t_s / ts + 1e-6).floor() as u64).min(last);
    let no_scan = || ScanAtError::NoScan { car: car.to_owned(), t: t_s };
    let tick = scans.newest(i, asked).ok_or_else(no_scan)?;
    let (mut others, mut ranges) = (Vec::new(), Vec::new());
    if !scans.scan(i, tick, &mut others, &mut ranges) {
        return Err(no_scan());
    }
    let me = scans.pose(i, tick).ok_or_else(no_scan)?;
    let ends = end_points(&lidar, &me, &ranges);
    let csv = table(&lidar, &ranges, &ends);
    let around: Vec<(usize, Place)> = (0..cars.len())
        .filter(|&j| j != i && scans.on_track(j, tick) == Some(true))
        .filter_map(|j| Some((j, scans.pose(j, tick)?)))
        .collect();
    let returns = ranges.iter().filter(|&&r| f64::from(r) < lidar.range_m).count();
    let t = tick as f64 * ts;
    let title =
        format!("{car}, tick {tick} (t = {t:.3} s): {returns} of {} beams return", ranges.len());
    let fig = Figure { run, lidar: &lidar, me, car: i, ranges: &ranges, ends: &ends };
    let svg = svg(SIZE, |root| fig.draw(root, &around, &title));
    Ok(ScanAt { car: car.to_owned(), tick, t_s: t, returns, beams: ranges.len(), svg, csv })
}

/// Where the lidar sits on a car at `me`.
fn origin(lidar: &LidarSpec, me: &Place) -> (f64, f64) {
    let (s, c) = me.phi.sin_cos();
    (me.x + lidar.mount_m * c, me.y + lidar.mount_m * s)
}

/// Each beam's end in the world: the lidar's position plus the range along the beam.
fn end_points(lidar: &LidarSpec, me: &Place, ranges: &[f32]) -> Vec<(f64, f64)> {
    let o = origin(lidar, me);
    let beam = |(i, &r): (usize, &f32)| {
        let a = me.phi + lidar.beam_angle(i);
        (o.0 + f64::from(r) * a.cos(), o.1 + f64::from(r) * a.sin())
    };
    ranges.iter().enumerate().map(beam).collect()
}

fn table(lidar: &LidarSpec, ranges: &[f32], ends: &[(f64, f64)]) -> String {
    use std::fmt::Write as _;
    let mut out = String::from("beam,angle_rad,range_m,x_m,y_m\n");
    for (i, (r, e)) in ranges.iter().zip(ends).enumerate() {
        let _ = writeln!(out, "{i},{:.6},{r},{:.4},{:.4}", lidar.beam_angle(i), e.0, e.1);
    }
    out
}

struct Figure<'a> {
    run: &'a RunRecord,
    lidar: &'a LidarSpec,
    me: Place,
    car: usize,
    ranges: &'a [f32],
    ends: &'a [(f64, f64)],
}

impl Figure<'_> {
    fn draw(&self, root: &super::plot::Area, around: &[(usize, Place)], title: &str) -> Drawn {
        let o = origin(self.lidar, &self.me);
        let xs = self.ends.iter().map(|e| e.0).chain([self.me.x - 1.0, self.me.x + 1.0]);
        let ys = self.ends.iter().map(|e| e.1).chain([self.me.y - 1.0, self.me.y + 1.0]);
        let (w, h) = root.dim_in_pixel();
        let (margin, xl, yl, top) = (12, 42, 56, 34);
        let px = (w - 2 * margin - yl, h - 2 * margin - xl - top);
        let (x, y) = equal_aspect(span(xs, 0.04), span(ys, 0.04), px);
        let mut chart = ChartBuilder::on(root)
            .margin(margin)
            .caption(title, (FONT, 17))
            .x_label_area_size(xl)
            .y_label_area_size(yl)
            .build_cartesian_2d(x.clone(), y.clone())?;
        chart
            .configure_mesh()
            .x_desc("x (m)")
            .y_desc("y (m)")
            .max_light_lines(0)
            .bold_line_style(RGBColor(235, 235, 235))
            .label_style((FONT, 13))
            .axis_desc_style((FONT, 15))
            .draw()?;
        let window = Some((x.clone(), y.clone()));
        draw_track(&mut chart, &self.run.track, &self.run.setup.obstacles, None, window)?;

        let colour = car_colour(self.car);
        let rays = self.ends.iter().map(|&e| PathElement::new(vec![o, e], colour.mix(0.18)));
        chart.draw_series(rays)?;
        // The cars' boxes, cut at the window as the track is (a car at its edge).
        let body = Body::default();
        let mut car = |p: &Place, fill: RGBAColor| -> Drawn {
            let corners = body.corners(p.x, p.y, p.phi).map(|c| (c[0], c[1]));
            let inside = clip_polygon(&corners, &x, &y);
            if !inside.is_empty() {
                chart.draw_series([Polygon::new(inside, fill.filled())])?;
            }
            let outline = runs_in(&corners, Some(&(x.clone(), y.clone())));
            chart.draw_series(outline.into_iter().map(|r| PathElement::new(r, BLACK)))?;
            Ok(())
        };
        for (j, p) in around {
            car(p, car_colour(*j).mix(0.8))?;
        }
        car(&self.me, colour.mix(1.0))?;
        let hits = self.ranges.iter().zip(self.ends);
        let hits = hits.filter(|(&r, _)| f64::from(r) < self.lidar.range_m);
        chart.draw_series(hits.map(|(_, &e)| Circle::new(e, 2, TS_RED.filled())))?;
        chart.draw_series([Circle::new(o, 3, BLACK.filled())])?;
        Ok(())
    }
}
