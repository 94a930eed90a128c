//! The report's HTML tables: the leaderboard, Table III (solve times), the laps, the
//! gap of each car's best lap to the limit lap, the incidents (each with its small map), and
//! the entries with their tunings.

use std::fmt::Write as _;

use super::fig_solve::solve_row;
use super::fig_track::incident_svg;
use super::plot::{car_colour, escape, hex};
use crate::limit::{LimitCar, LimitLap};
use crate::race::RunRecord;
use crate::sim::RaceStatus;

/// Incidents that get a map; the table lists every one.
pub const MAX_INCIDENT_MAPS: usize = 60;

fn secs(v: Option<f64>) -> String {
    v.map_or_else(|| "—".into(), |t| format!("{t:.3}"))
}

fn swatch(i: usize) -> String {
    format!("<span class=\"swatch\" style=\"background:{}\"></span>", hex(car_colour(i)))
}

fn car_index(run: &RunRecord, car: &str) -> usize {
    run.setup.cars.iter().position(|e| e.info.car == car).unwrap_or(0)
}

pub(super) fn leaderboard(run: &RunRecord) -> String {
    let mut out = String::from(
        "<table class=\"data\" id=\"leaderboard-table\"><thead><tr><th>Pos</th><th>Car</th>\
         <th>Profile</th><th>Controller</th><th>Status</th><th>Laps</th><th>Time (s)</th>\
         <th>Best lap (s)</th><th>Gap</th><th>Incidents</th><th>Solve mean / p99 / max (ms)</th>\
         <th>Missed</th><th>Late</th></tr></thead><tbody>\n",
    );
    for s in &run.results.results.leaderboard {
        let i = car_index(run, &s.car);
        let e = &run.setup.cars[i];
        let status = match (s.status, s.reason) {
            (RaceStatus::Retired, Some(r)) => format!("retired ({})", r.name()),
            (RaceStatus::Retired, None) => "retired".into(),
            (RaceStatus::Finished, _) => "finished".into(),
            (RaceStatus::Running, _) => "running".into(),
        };
        let gap = match (s.gap_s, s.laps_down) {
            _ if s.position == 1 => "—".into(),
            (Some(g), _) => format!("+{g:.3} s"),
            (None, Some(0)) => "same lap".into(),
            (None, Some(1)) => "+1 lap".into(),
            (None, Some(n)) => format!("+{n} laps"),
            (None, None) => "—".into(),
        };
        let controller = match &e.info.preset {
            Some(p) => format!("{} ({p})", e.info.controller),
            None => e.info.controller.clone(),
        };
        let m = s.solve_ms;
        let _ = writeln!(
            out,
            "<tr><td>{}</td><td>{}{}</td><td>{}</td><td>{}</td><td>{status}</td><td>{}</td>\
             <td>{}</td><td>{}</td><td>{gap}</td><td>{}</td><td>{:.3} / {:.3} / {:.3}</td>\
             <td>{}</td><td>{}</td></tr>",
            s.position,
            swatch(i),
            escape(&s.car),
            escape(&s.profile),
            escape(&controller),
            s.laps,
            s.time_text(),
            secs(s.best_lap_s),
            s.incidents,
            m.mean,
            m.p99,
            m.max,
            s.missed_ticks,
            s.late_ticks
        );
    }
    out.push_str("</tbody></table>\n");
    out
}

/// Table III: the average solve time per car, with its spread and how often Ts was exceeded.
pub(super) fn solve_table(run: &RunRecord) -> String {
    let ts_ms = run.setup.ts * 1e3;
    let mut out = format!(
        "<table class=\"data\" id=\"solve-table\"><thead><tr><th>Car</th><th>Controller</th>\
         <th>Steps</th><th>Average (ms)</th><th>Median (ms)</th><th>p99 (ms)</th><th>Max (ms)</th>\
         <th>Average / Ts</th><th>Steps over Ts = {} ms</th><th>Solver status</th></tr></thead><tbody>\n",
        ts_ms
    );
    for (i, (c, e)) in run.cars.iter().zip(&run.setup.cars).enumerate() {
        let r = solve_row(c, ts_ms);
        let total: usize = c.solver_status.values().sum();
        let statuses: Vec<String> = c
            .solver_status
            .iter()
            .map(|(k, n)| format!("{} {:.1}%", escape(k), 100.0 * *n as f64 / total.max(1) as f64))
            .collect();
        let controller = e
            .info
            .preset
            .as_ref()
            .map_or(e.info.controller.clone(), |p| format!("{} ({p})", e.info.controller));
        let s = r.summary;
        let _ = writeln!(
            out,
            "<tr><td>{}{}</td><td>{}</td><td>{}</td><td><b>{:.3}</b></td><td>{:.3}</td><td>{:.3}</td>\
             <td>{:.3}</td><td>{:.2}%</td><td>{}</td><td>{}</td></tr>",
            swatch(i),
            escape(&c.car),
            escape(&controller),
            r.steps,
            s.mean,
            s.p50,
            s.p99,
            s.max,
            100.0 * s.mean / ts_ms,
            r.over_ts,
            statuses.join(", ")
        );
    }
    out.push_str("</tbody></table>\n");
    out
}

/// Every car's lap and sector times; the car's best lap in bold.
pub(super) fn laps_table(run: &RunRecord) -> String {
    let board = &run.results.results.leaderboard;
    let n = board.iter().map(|s| s.lap_times_s.len()).max().unwrap_or(0);
    if n == 0 {
        return "<p>No lap was completed.</p>\n".into();
    }
    let mut out = String::from("<table class=\"data\" id=\"laps-table\"><thead><tr><th>Car</th>");
    for k in 1..=n {
        let _ = write!(out, "<th>Lap {k} (s)</th>");
    }
    out.push_str("</tr></thead><tbody>\n");
    for e in &run.setup.cars {
        let Some(s) = board.iter().find(|s| s.car == e.info.car) else { continue };
        let _ = write!(out, "<tr><td>{}{}</td>", swatch(car_index(run, &s.car)), escape(&s.car));
        for k in 0..n {
            match (s.lap_times_s.get(k), s.sector_times_s.get(k)) {
                (Some(t), sectors) => {
                    let best = s.best_lap_s == Some(*t);
                    let title = sectors.map_or(String::new(), |q| {
                        format!(" title=\"sectors {:.3} / {:.3} / {:.3} s\"", q[0], q[1], q[2])
                    });
                    let (a, b) = if best { ("<b>", "</b>") } else { ("", "") };
                    let _ = write!(out, "<td{title}>{a}{t:.3}{b}</td>");
                }
                (None, _) => out.push_str("<td>—</td>"),
            }
        }
        out.push_str("</tr>\n");
    }
    out.push_str("</tbody></table>\n");
    out
}

/// Each car's best lap against the limit lap of the race's car (its plant) on the track.
pub(super) fn limit_table(run: &RunRecord) -> String {
    let car = LimitCar::new(run.plant, run.setup.max_steer_rad);
    let lap = match LimitLap::of_track(&run.track, &car) {
        Ok(lap) => lap,
        Err(e) => {
            return format!("<p id=\"limit-lap\">No limit lap: {}.</p>\n", escape(&e.to_string()))
        }
    };
    let limit = lap.time_s;
    let min_curv = match LimitLap::of_min_curvature_line(&run.track, &car) {
        Ok(mc) => {
            format!("{:.3} s on the minimum-curvature line ({:.1} m)", mc.time_s, mc.length_m)
        }
        Err(e) => format!("none on the minimum-curvature line ({})", escape(&e.to_string())),
    };
    let mut out = format!(
        "<p id=\"limit-lap\">The limit lap of this car on this track: <b>{limit:.3} s</b> \
         (quasi-steady-state speed profile within the tyres' grip, the steering lock of {:.3} \
         rad and the drivetrain, on the fastest line between minimum curvature and the shortest \
         path: λ = {} 1/m², {:.1} m; {min_curv}; <code>pitwall validate</code> prints it). \
         Not a bound: the transients it leaves out can beat it.</p>\n\
         <table class=\"data\" id=\"limit-table\"><thead><tr><th>Car</th>\
         <th>Best lap (s)</th><th>Limit lap (s)</th><th>Gap (s)</th><th>Gap (%)</th></tr>\
         </thead><tbody>\n",
        car.max_steer_rad,
        lap.line_lambda.unwrap_or(0.0),
        lap.length_m
    );
    for e in &run.setup.cars {
        let board = &run.results.results.leaderboard;
        let Some(s) = board.iter().find(|s| s.car == e.info.car) else { continue };
        let _ = write!(out, "<tr><td>{}{}</td>", swatch(car_index(run, &s.car)), escape(&s.car));
        match s.best_lap_s {
            Some(best) => {
                let _ = writeln!(
                    out,
                    "<td>{best:.3}</td><td>{limit:.3}</td><td>{:+.3}</td><td>{:+.1}</td></tr>",
                    best - limit,
                    100.0 * (best / limit - 1.0)
                );
            }
            None => {
                let _ = writeln!(out, "<td>—</td><td>{limit:.3}</td><td>—</td><td>—</td></tr>");
            }
        }
    }
    out.push_str("</tbody></table>\n");
    out
}

/// The incidents in the order they began, each with a map of where it happened.
pub(super) fn incidents(run: &RunRecord) -> String {
    let list = &run.results.results.incidents;
    if list.is_empty() {
        return "<p>No incidents.</p>\n".into();
    }
    let mut out = String::from(
        "<table class=\"data incidents\" id=\"incidents-table\"><thead><tr><th>#</th><th>Kind</th>\
         <th>Cars</th><th>Start (s)</th><th>Duration (s)</th><th>Where</th><th>Depth (m)</th>\
         <th>Rel. speed (m/s)</th><th>Map</th></tr></thead><tbody>\n",
    );
    for (k, inc) in list.iter().enumerate() {
        let mut cars: Vec<String> = inc
            .cars
            .iter()
            .map(|c| format!("{}{}", swatch(car_index(run, c)), escape(c)))
            .collect();
        if let Some(o) = inc.obstacle {
            cars.push(format!("obstacle {o}"));
        }
        let map = if k < MAX_INCIDENT_MAPS {
            format!(
                "<figure class=\"fig map\" data-kind=\"incident-map\">{}</figure>",
                incident_svg(run, inc)
            )
        } else {
            "(map left out)".into()
        };
        let _ = writeln!(
            out,
            "<tr><td>{}</td><td>{}</td><td>{}</td><td>{:.3}</td><td>{}</td>\
             <td>x {:.2}, y {:.2} m<br>s = {:.1} m</td><td>{:.3}</td><td>{:.2}</td><td>{map}</td></tr>",
            k + 1,
            escape(&inc.kind_text().replacen('_', "–", 1)),
            cars.join(" × "),
            inc.t_start_s,
            inc.duration_s().map_or_else(|| "ongoing".into(), |d| format!("{d:.3}")),
            inc.x,
            inc.y,
            inc.s_m,
            inc.max_penetration_m,
            inc.relative_speed_mps,
        );
    }
    out.push_str("</tbody></table>\n");
    if list.len() > MAX_INCIDENT_MAPS {
        let _ = writeln!(out, "<p class=\"note\">Maps are drawn for the first {MAX_INCIDENT_MAPS} incidents only.</p>");
    }
    out
}

/// What each car ran: profile, controller, input bounds, and the resolved profile as JSON.
pub(super) fn entries(run: &RunRecord) -> String {
    let mut out = String::from(
        "<table class=\"data\" id=\"entries-table\"><thead><tr><th>Car</th><th>Profile</th>\
         <th>Controller</th><th>d bounds</th><th>δ bounds (rad)</th><th>Obstacle margin (m)</th>\
         <th>Profile as run</th></tr></thead><tbody>\n",
    );
    for (i, e) in run.setup.cars.iter().enumerate() {
        let json = serde_json::to_string_pretty(&e.tuning).unwrap_or_default();
        let controller = e
            .info
            .preset
            .as_ref()
            .map_or(e.info.controller.clone(), |p| format!("{} ({p})", e.info.controller));
        let _ = writeln!(
            out,
            "<tr><td>{}{}</td><td>{}</td><td>{}</td><td>[{}, {}]</td><td>[{:.4}, {:.4}]</td><td>{}</td>\
             <td><details><summary>tuning</summary><pre>{}</pre></details></td></tr>",
            swatch(i),
            escape(&e.info.car),
            escape(&e.info.profile),
            escape(&controller),
            e.u_min[0],
            e.u_max[0],
            e.u_min[1],
            e.u_max[1],
            e.gamma_margin_m.map_or("—".into(), |g| format!("{g}")),
            escape(&json)
        );
    }
    out.push_str("</tbody></table>\n");
    out
}
