//! The results of a race that never wrote `results.json` (killed, crashed), rebuilt from what
//! its logs hold: laps, finishes, retirements and incidents from `events.jsonl`, progress,
//! solve times and missed/late ticks from `telemetry.csv`; ranked as the world ranks
//! ([`crate::sim::rank`]).
//!
//! What the logs cannot give back is left empty rather than guessed: the digest (`""`), the
//! closest approach (`min_clearance_m: None`), the obstacle index of a contact (the obstacle
//! nearest the contact point is taken), an incident's penetration while it had not ended (0).
//! The race counts as aborted unless the log has its `race_over` event (killed after the end,
//! before the results were written).

use std::collections::BTreeMap;

use super::results::RaceResults;
use super::setup::RaceSetup;
use super::trace::CarTrace;
use crate::model::{VX, VY};
use crate::sim::{
    rank, EventKind, Incident, IncidentKind, RaceEvent, RaceStatus, Results, SolveMs, Standing,
};
use crate::stats::Summary;
use crate::track::Track;

pub(super) fn rebuild(
    setup: &RaceSetup,
    track: &Track,
    events: &[RaceEvent],
    cars: &[CarTrace],
) -> RaceResults {
    let ticks = cars.iter().filter_map(|c| c.tick.last()).max().map_or(0, |&k| k + 1);
    let time_s = ticks as f64 * setup.ts;
    let over = events.iter().find_map(|e| match e.kind {
        EventKind::RaceOver { reason } => Some(reason),
        _ => None,
    });
    let incidents = incidents(setup, track, events, cars);
    let mut board: Vec<Standing> = setup
        .cars
        .iter()
        .zip(cars)
        .map(|(entry, trace)| {
            standing(&entry.info.car, &entry.info.profile, events, trace, &incidents, time_s)
        })
        .collect();
    rank(&mut board);
    RaceResults {
        race_id: setup.race_id.clone(),
        scenario: setup.scenario.clone(),
        clock: setup.clock,
        seed: setup.seed,
        aborted: over.is_none(),
        cars: setup.cars.iter().map(|c| c.info.clone()).collect(),
        results: Results {
            track: setup.track.clone(),
            ts: setup.ts,
            laps: Some(setup.laps),
            time_s,
            ticks,
            over,
            leaderboard: board,
            incidents,
            digest: String::new(),
        },
    }
}

fn standing(
    car: &str,
    profile: &str,
    events: &[RaceEvent],
    trace: &CarTrace,
    incidents: &[Incident],
    now: f64,
) -> Standing {
    let (mut laps, mut sectors) = (Vec::new(), Vec::new());
    let (mut status, mut reason, mut total) = (RaceStatus::Running, None, now);
    for e in events {
        match &e.kind {
            EventKind::LapCompleted { car: c, lap_time_s, sectors_s, .. } if c == car => {
                laps.push(*lap_time_s);
                sectors.push(*sectors_s);
            }
            EventKind::Finished { car: c, total_time_s, .. } if c == car => {
                (status, total) = (RaceStatus::Finished, *total_time_s);
            }
            EventKind::Retired { car: c, reason: r } if c == car => {
                (status, reason, total) = (RaceStatus::Retired, Some(*r), e.t_s);
            }
            _ => {}
        }
    }
    Standing {
        position: 0,
        car: car.to_owned(),
        profile: profile.to_owned(),
        status,
        reason,
        laps: laps.len() as u32,
        progress_m: trace.progress_m.last().copied().unwrap_or(0.0),
        total_time_s: total,
        penalty_s: events
            .iter()
            .filter_map(|e| match &e.kind {
                EventKind::Penalty { car: c, seconds, .. } if c == car => Some(*seconds),
                _ => None,
            })
            .sum(),
        best_lap_s: laps.iter().copied().min_by(f64::total_cmp),
        lap_times_s: laps,
        sector_times_s: sectors,
        gap_s: None,
        laps_down: None,
        incidents: incidents.iter().filter(|i| i.cars.iter().any(|c| c == car)).count(),
        overtakes: events
            .iter()
            .filter(|e| matches!(&e.kind, EventKind::Overtake { car: c, .. } if c == car))
            .count() as u32,
        solve_ms: SolveMs::from(Summary::of(&trace.solve_ms)),
        missed_ticks: trace.missed,
        late_ticks: trace.late,
        min_clearance_m: None,
    }
}

/// The incidents of the log, in the order they began, completed by their end events.
fn incidents(
    setup: &RaceSetup,
    track: &Track,
    events: &[RaceEvent],
    cars: &[CarTrace],
) -> Vec<Incident> {
    let mut by_index: BTreeMap<usize, Incident> = BTreeMap::new();
    for e in events {
        match &e.kind {
            EventKind::IncidentStarted { incident, kind, cars: who, x, y, fault } => {
                let obstacle = (*kind == IncidentKind::CarObstacle)
                    .then(|| nearest_obstacle(setup, *x, *y))
                    .flatten();
                let velocity = |car: &str| {
                    let c = cars.iter().find(|c| c.car == car)?;
                    let k = c.t.partition_point(|&t| t <= e.t_s).checked_sub(1)?;
                    let (phi, vx, vy) = (c.x[k][2], c.x[k][VX], c.x[k][VY]);
                    let (s, co) = phi.sin_cos();
                    Some([vx * co - vy * s, vx * s + vy * co])
                };
                let v: Vec<[f64; 2]> = who.iter().filter_map(|c| velocity(c)).collect();
                let relative_speed_mps = match v.as_slice() {
                    [a, b] => (a[0] - b[0]).hypot(a[1] - b[1]),
                    [a] => a[0].hypot(a[1]),
                    _ => 0.0,
                };
                by_index.insert(
                    *incident,
                    Incident {
                        kind: *kind,
                        cars: who.clone(),
                        obstacle,
                        t_start_s: e.t_s,
                        t_end_s: None,
                        x: *x,
                        y: *y,
                        s_m: track.project([*x, *y], None).s,
                        max_penetration_m: 0.0,
                        relative_speed_mps,
                        fault: fault.clone(),
                        // The events do not carry the impulses or the yaw rates after
                        // them: a recovered record has none.
                        impulse_ns: None,
                        closing_speed_mps: None,
                        peak_yaw_rate_radps: None,
                    },
                );
            }
            EventKind::IncidentEnded { incident, duration_s, max_penetration_m, .. } => {
                if let Some(i) = by_index.get_mut(incident) {
                    i.t_end_s = Some(i.t_start_s + duration_s);
                    i.max_penetration_m = *max_penetration_m;
                }
            }
            _ => {}
        }
    }
    by_index.into_values().collect()
}

fn nearest_obstacle(setup: &RaceSetup, x: f64, y: f64) -> Option<usize> {
    let gap = |o: &crate::track::Obstacle| (o.x - x).hypot(o.y - y) - o.radius;
    (0..setup.obstacles.len())
        .min_by(|&a, &b| gap(&setup.obstacles[a]).total_cmp(&gap(&setup.obstacles[b])))
}
