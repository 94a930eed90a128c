//! Markdown tables of a race's results, for the run folder and the terminal. Pure: a string in,
//! nothing written.

use std::fmt::Write;

use super::results::{IncidentKind, RaceStatus, Results, SPIN_WINDOW_S, SPIN_YAW_RATE_RADPS};

fn secs(v: Option<f64>) -> String {
    v.map_or_else(|| "—".into(), |t| format!("{t:.3}"))
}

/// The leaderboard as a Markdown table.
pub fn leaderboard_md(r: &Results) -> String {
    let mut out = String::new();
    let laps = r.laps.map_or_else(|| "timed".into(), |n| format!("{n} laps"));
    let _ = writeln!(out, "## Leaderboard — {} ({laps}, {:.3} s)\n", r.track, r.time_s);
    out.push_str(
        "| Pos | Car | Profile | Status | Laps | Time (s) | Best lap (s) | Gap | Incidents \
         | Overtakes | Solve mean / p99 / max (ms) | Missed | Late |\n",
    );
    out.push_str("|---:|---|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|\n");
    for s in &r.leaderboard {
        let status = match (s.status, s.reason) {
            (RaceStatus::Retired, Some(reason)) => format!("retired ({})", reason.name()),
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
        let m = s.solve_ms;
        let _ = writeln!(
            out,
            "| {} | {} | {} | {status} | {} | {} | {} | {gap} | {} | {} | {:.2} / {:.2} / {:.2} | {} | {} |",
            s.position,
            s.car,
            s.profile,
            s.laps,
            s.time_text(),
            secs(s.best_lap_s),
            s.incidents,
            s.overtakes,
            m.mean,
            m.p99,
            m.max,
            s.missed_ticks,
            s.late_ticks,
        );
    }
    out
}

/// The incidents as a Markdown table, in the order they began. Under physical contact (any
/// incident with an impulse) two more columns, the impulse and the peak yaw rate after it,
/// and a count of the contacts that spun a car.
pub fn collisions_md(r: &Results) -> String {
    let mut out = String::from("## Incidents\n\n");
    if r.incidents.is_empty() {
        out.push_str("No incidents.\n");
        return out;
    }
    let count = |k: IncidentKind| r.incidents.iter().filter(|c| c.kind == k).count();
    let _ = write!(
        out,
        "{} {}: {} car–car, {} car–obstacle, {} track limits",
        r.incidents.len(),
        if r.incidents.len() == 1 { "incident" } else { "incidents" },
        count(IncidentKind::CarCar),
        count(IncidentKind::CarObstacle),
        count(IncidentKind::TrackLimits),
    );
    let physical = r.incidents.iter().any(|c| c.impulse_ns.is_some());
    if physical {
        let spins = r.incidents.iter().filter(|c| c.spun()).count();
        let _ = write!(
            out,
            "; {spins} {} (a contact after whose first impulse a car's |yaw rate| passed \
             {SPIN_YAW_RATE_RADPS} rad/s within {SPIN_WINDOW_S} s)",
            if spins == 1 { "spin" } else { "spins" }
        );
    }
    out.push_str(".\n\n");
    out.push_str(
        "| # | Kind | Cars | Start (s) | End (s) | Duration (s) | x (m) | y (m) | s (m) \
         | Max depth (m) | Rel. speed (m/s) |",
    );
    out.push_str(if physical { " Impulse (N·s) | Peak yaw rate (rad/s) |\n" } else { "\n" });
    out.push_str("|---:|---|---|---:|---:|---:|---:|---:|---:|---:|---:|");
    out.push_str(if physical { "---:|---:|\n" } else { "\n" });
    for (i, c) in r.incidents.iter().enumerate() {
        let mut cars = c.cars.join(" × ");
        if let Some(o) = c.obstacle {
            let _ = write!(cars, " × obstacle {o}");
        }
        let _ = write!(
            out,
            "| {} | {} | {cars} | {:.3} | {} | {} | {:.2} | {:.2} | {:.1} | {:.3} | {:.2} |",
            i + 1,
            c.kind_text(),
            c.t_start_s,
            secs(c.t_end_s),
            c.duration_s().map_or_else(|| "ongoing".into(), |d| format!("{d:.3}")),
            c.x,
            c.y,
            c.s_m,
            c.max_penetration_m,
            c.relative_speed_mps,
        );
        if physical {
            let num =
                |v: Option<f64>, p: usize| v.map_or_else(|| "—".into(), |v| format!("{v:.p$}"));
            let spun = if c.spun() { " (spin)" } else { "" };
            let _ = write!(
                out,
                " {} | {}{spun} |",
                num(c.impulse_ns, 2),
                num(c.peak_yaw_rate_radps, 2)
            );
        }
        out.push('\n');
    }
    out
}
