//! The replay's data: the track, the obstacles and every car's pose over the race, as compact
//! JSON that `assets/replay.js` animates (play, pause, scrub, speed).
//!
//! Decisions:
//! - At most [`MAX_FRAMES`] frames: every `step`-th tick, `step` the smallest that fits (a
//!   two-lap race of the paper's track at 30 Hz fits whole; a long race is thinned, and the
//!   page says by how much). The player interpolates between frames, so motion stays smooth.
//! - Positions to the centimetre, headings to the milliradian, speeds to the cm/s, the track's
//!   edges every other sample (0.2 m): the data of a two-lap, three-car race is ~150 kB.
//! - Frames go by tick: a car's pose at a frame is its row of that tick, or its last row before
//!   (a torn log may end one car's rows a tick early).

use serde::Serialize;

use super::plot::{car_colour, hex};
use super::replay_scans::{replay_scans, ReplayScans};
use crate::model::{PHI, PX, PY, VX, VY};
use crate::race::RunRecord;
use crate::sim::{EventKind, RaceStatus};

/// Most frames the replay carries.
pub const MAX_FRAMES: usize = 2400;

#[derive(Serialize)]
pub(super) struct Replay {
    /// Seconds between frames, and the tick step they were taken at.
    pub dt: f64,
    pub step: u64,
    pub ticks: u64,
    pub frames: usize,
    /// Laps to finish.
    pub laps: u32,
    /// `[x_min, y_min, x_max, y_max]` of the track's edges (m).
    pub bounds: [f64; 4],
    pub left: Vec<[f64; 2]>,
    pub right: Vec<[f64; 2]>,
    /// The start/finish line's two ends.
    pub start_line: [[f64; 2]; 2],
    /// `[x, y, r]` of each obstacle.
    pub obstacles: Vec<[f64; 3]>,
    pub cars: Vec<ReplayCar>,
    /// The lidar cars' scans (see `replay_scans`); absent in a race without lidar.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub scans: Vec<ReplayScans>,
}

#[derive(Serialize)]
pub(super) struct ReplayCar {
    pub id: String,
    pub colour: String,
    pub x: Vec<f64>,
    pub y: Vec<f64>,
    pub phi: Vec<f64>,
    pub v: Vec<f64>,
    /// One letter per frame: `r`unning, `f`inished, `x` retired.
    pub status: String,
    /// Race times of its completed laps (s).
    pub laps: Vec<f64>,
}

fn round(v: f64, scale: f64) -> f64 {
    if v.is_finite() {
        (v * scale).round() / scale
    } else {
        0.0
    }
}

pub(super) fn replay(run: &RunRecord) -> Replay {
    let ticks = run.cars.iter().filter_map(|c| c.tick.last()).max().map_or(0, |&k| k + 1);
    let step = (ticks as usize).div_ceil(MAX_FRAMES).max(1) as u64;
    let frames: Vec<u64> = (0..ticks).step_by(step as usize).collect();
    let b = run.track.boundaries_ref();
    let thin = |p: &Vec<[f64; 2]>| {
        p.iter().step_by(2).map(|q| [round(q[0], 100.0), round(q[1], 100.0)]).collect::<Vec<_>>()
    };
    let (tx, ty) = super::plot::track_box(&run.track);
    let (p, h) = (run.track.point(0), run.track.heading(0));
    let n = [-h.sin(), h.cos()];
    let (wl, wr) = (run.track.width_left(0), run.track.width_right(0));
    let cars = run
        .cars
        .iter()
        .enumerate()
        .map(|(i, c)| {
            let mut car = ReplayCar {
                id: c.car.clone(),
                colour: hex(car_colour(i)),
                x: Vec::with_capacity(frames.len()),
                y: Vec::with_capacity(frames.len()),
                phi: Vec::with_capacity(frames.len()),
                v: Vec::with_capacity(frames.len()),
                status: String::with_capacity(frames.len()),
                laps: run
                    .events
                    .iter()
                    .filter_map(|e| match &e.kind {
                        EventKind::LapCompleted { car, .. } if *car == c.car => {
                            Some(round(e.t_s, 1000.0))
                        }
                        _ => None,
                    })
                    .collect(),
            };
            for &f in &frames {
                let Some(k) = c.tick.partition_point(|&t| t <= f).checked_sub(1) else {
                    // No row yet (a car whose log starts late): where its first row is.
                    if let Some(x) = c.x.first() {
                        push(&mut car, x, RaceStatus::Running);
                    }
                    continue;
                };
                push(&mut car, &c.x[k], c.car_status[k]);
            }
            car
        })
        .collect();
    Replay {
        dt: step as f64 * run.setup.ts,
        step,
        ticks,
        frames: frames.len(),
        laps: run.setup.laps,
        bounds: [tx.start, ty.start, tx.end, ty.end].map(|v| round(v, 100.0)),
        left: thin(&b.left),
        right: thin(&b.right),
        start_line: [[p[0] - wr * n[0], p[1] - wr * n[1]], [p[0] + wl * n[0], p[1] + wl * n[1]]]
            .map(|q| q.map(|v| round(v, 100.0))),
        obstacles: run.setup.obstacles.iter().map(|o| [o.x, o.y, o.radius]).collect(),
        cars,
        scans: replay_scans(run),
    }
}

fn push(car: &mut ReplayCar, x: &crate::model::State, status: RaceStatus) {
    car.x.push(round(x[PX], 100.0));
    car.y.push(round(x[PY], 100.0));
    car.phi.push(round(x[PHI], 1000.0));
    car.v.push(round(x[VX].hypot(x[VY]), 100.0));
    car.status.push(match status {
        RaceStatus::Running => 'r',
        RaceStatus::Finished => 'f',
        RaceStatus::Retired => 'x',
    });
}

/// The replay as JSON safe inside `<script type="application/json">`: no `</` can close the
/// element early (car ids cannot hold one, but the rule costs nothing).
pub(super) fn replay_json(r: &Replay) -> String {
    serde_json::to_string(r).unwrap_or_else(|_| "null".into()).replace("</", "<\\/")
}
