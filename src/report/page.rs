//! The page: one HTML file with its CSS, its SVG figures, the replay's data and script inline.

use std::fmt::Write as _;

use super::fig_series::{gaps_svg, inputs_svg, laps_svg};
use super::fig_solve::histogram_svg;
use super::fig_track::{speed_scale, trajectory_svg};
use super::plot::{car_colour, escape, hex};
use super::replay::{replay, replay_json};
use super::tables;
use crate::race::RunRecord;

const CSS: &str = include_str!("assets/report.css");
const REPLAY_JS: &str = include_str!("assets/replay.js");
/// The replay's lidar layer: only on the page of a race with lidar.
const REPLAY_SCAN_JS: &str = include_str!("assets/replay_scan.js");

/// `report.html` of `run`.
pub fn html(run: &RunRecord) -> String {
    let s = &run.setup;
    let mut out = String::with_capacity(1 << 20);
    let title = format!("Race {} — {}", s.race_id, s.scenario);
    let _ = write!(
        out,
        "<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">\
         <meta name=\"viewport\" content=\"width=device-width, initial-scale=1\">\
         <title>{}</title><style>{CSS}</style></head><body>\n",
        escape(&title)
    );
    header(&mut out, run);

    section(&mut out, "leaderboard", "Leaderboard", "");
    out.push_str(&tables::leaderboard(run));
    out.push_str("</section>\n");

    let data = replay(run);
    let thinned = if data.step > 1 {
        format!(
            " The telemetry is thinned to every {}th tick ({} frames, {:.3} s apart) to keep the \
             page small; positions are interpolated between frames.",
            data.step, data.frames, data.dt
        )
    } else {
        format!(
            " Every tick of the telemetry ({} frames); positions are interpolated between them.",
            data.frames
        )
    };
    let (scan_select, scan_caption) = scan_control(&data, run);
    section(&mut out, "replay", "Replay", "");
    let _ = writeln!(
        out,
        "<figure class=\"fig replay\" data-kind=\"replay\"><div class=\"controls\">\
         <button id=\"replay-play\" type=\"button\">Play</button>\
         <input id=\"replay-scrub\" type=\"range\" min=\"0\" max=\"{}\" step=\"any\" value=\"0\" \
         aria-label=\"race time\">\
         <span id=\"replay-time\">0.0 s</span>\
         <label>speed <select id=\"replay-speed\"><option value=\"0.5\">½×</option>\
         <option value=\"1\" selected>1×</option><option value=\"2\">2×</option>\
         <option value=\"4\">4×</option><option value=\"8\">8×</option></select></label>{}</div>\
         <svg id=\"replay-svg\" xmlns=\"http://www.w3.org/2000/svg\" width=\"900\" height=\"480\"></svg>\
         <div id=\"replay-cars\" class=\"legend\"></div>\
         <figcaption>The race from its telemetry: cars at their true positions (markers drawn \
         1.6× their 0.40 × 0.25 m size so that they show), the last 2 s as a trail, obstacles \
         in brown, the start/finish line in black.{}{}</figcaption></figure>",
        (data.frames.max(1) - 1) as f64 * data.dt,
        scan_select,
        thinned,
        scan_caption
    );
    out.push_str("</section>\n");

    section(
        &mut out,
        "trajectories",
        "Trajectories (cf. the paper's Fig. 4)",
        "Each car's path on the track, coloured by its speed (one scale for all cars); obstacles \
         (radius R<sub>j</sub>) in brown, with a dashed ring at Γ<sub>j</sub> = R<sub>j</sub> + \
         margin for an NMPC car; the dot is where the car started.",
    );
    let vmax = speed_scale(run);
    for (i, e) in s.cars.iter().enumerate() {
        figure(
            &mut out,
            "trajectory",
            &e.info.car,
            i,
            &trajectory_svg(run, i, vmax),
            "trajectory coloured by speed",
        );
    }
    out.push_str("</section>\n");

    section(
        &mut out,
        "inputs",
        "Control inputs (cf. the paper's Fig. 5)",
        "The duty cycle d and the steering angle δ applied at each tick while the car ran, \
         against the bounds its controller keeps (dashed: d̲, d̄, δ̲, δ̄).",
    );
    for (i, e) in s.cars.iter().enumerate() {
        figure(
            &mut out,
            "inputs",
            &e.info.car,
            i,
            &inputs_svg(run, i),
            "inputs d and δ against their bounds",
        );
    }
    out.push_str("</section>\n");

    section(
        &mut out,
        "solve",
        "Solve time per step (cf. the paper's Fig. 6 and Table III)",
        "Histogram of each car's solve time per control step, as its agent reported it (wall \
         clock), on a logarithmic axis; the red bar is T<sub>s</sub>, the dashed line the mean.",
    );
    out.push_str("<div class=\"grid\">");
    for (i, e) in s.cars.iter().enumerate() {
        figure(
            &mut out,
            "solve-histogram",
            &e.info.car,
            i,
            &histogram_svg(run, i),
            "solve time per step",
        );
    }
    out.push_str("</div><h3>Average solve time per car (cf. Table III)</h3>\n");
    out.push_str(&tables::solve_table(run));
    out.push_str("</section>\n");

    section(&mut out, "laps", "Lap times", "");
    let _ = writeln!(
        out,
        "<figure class=\"fig\" data-kind=\"laps\">{}<figcaption>Lap times per car (lap 1 from \
         the standing start).</figcaption></figure>",
        laps_svg(run)
    );
    out.push_str(&tables::laps_table(run));
    out.push_str("<h3>Against the limit lap</h3>\n");
    out.push_str(&tables::limit_table(run));
    out.push_str("</section>\n");

    section(&mut out, "gaps", "Gaps over the race", "");
    let _ = writeln!(
        out,
        "<figure class=\"fig\" data-kind=\"gaps\">{}<figcaption>Gap to the leader at each \
         point of the track: how long before the leader was where the car is (s); negative \
         while the car is ahead.</figcaption></figure>",
        gaps_svg(run)
    );
    out.push_str("</section>\n");

    section(&mut out, "incidents", "Incidents", "");
    out.push_str(&tables::incidents(run));
    out.push_str("</section>\n");

    section(&mut out, "entries", "Entries", "");
    out.push_str(&tables::entries(run));
    out.push_str("</section>\n");

    notes(&mut out, run);
    let scan_js = if data.scans.is_empty() { "" } else { REPLAY_SCAN_JS };
    let _ = write!(
        out,
        "<script type=\"application/json\" id=\"replay-data\">{}</script>\n\
         <script>{scan_js}{REPLAY_JS}</script>\n</body></html>\n",
        replay_json(&data)
    );
    out
}

/// The replay's "scan" select (off, or one of the lidar cars) and what the caption says of
/// it; both empty in a race without lidar.
fn scan_control(data: &super::replay::Replay, run: &RunRecord) -> (String, String) {
    let Some(first) = data.scans.first() else { return (String::new(), String::new()) };
    let mut select = String::from(
        "<label>scan <select id=\"replay-scan\"><option value=\"\" selected>off</option>",
    );
    for (k, s) in data.scans.iter().enumerate() {
        let id = escape(&data.cars[s.car].id);
        let _ = write!(select, "<option value=\"{k}\">{id}</option>");
    }
    select.push_str("</select></label>");
    let beams = run.lidars.iter().flatten().next().map_or(0, |l| l.beams);
    let caption = format!(
        " With a scan chosen, that car's lidar scan at the replayed time, drawn where it was \
         taken: a red dot where a beam met something, {} of its {beams} beams, a scan every \
         {:.2} s (recomputed from the run folder as the race took it).",
        first.beams,
        first.step as f64 * run.setup.ts
    );
    (select, caption)
}

fn section(out: &mut String, id: &str, title: &str, intro: &str) {
    let _ = write!(out, "<section id=\"{id}\"><h2>{title}</h2>");
    if !intro.is_empty() {
        let _ = write!(out, "<p class=\"intro\">{intro}</p>");
    }
    out.push('\n');
}

fn figure(out: &mut String, kind: &str, car: &str, i: usize, svg: &str, what: &str) {
    let _ = writeln!(
        out,
        "<figure class=\"fig\" data-kind=\"{kind}\" data-car=\"{}\">{svg}<figcaption>\
         <span class=\"swatch\" style=\"background:{}\"></span><b>{}</b>: {what}</figcaption></figure>",
        escape(car),
        hex(car_colour(i)),
        escape(car)
    );
}

fn header(out: &mut String, run: &RunRecord) {
    let (s, r) = (&run.setup, &run.results);
    let status = match (r.aborted, run.recovered) {
        (false, false) => "<span class=\"badge ok\">finished</span>".to_owned(),
        (true, false) => "<span class=\"badge bad\">aborted</span>".to_owned(),
        (aborted, true) => format!(
            "<span class=\"badge bad\">{}</span> <span class=\"badge\">rebuilt from the logs: \
             no results.json</span>",
            if aborted { "aborted" } else { "over" }
        ),
    };
    let over = r.results.over.map_or("not over", |o| match o {
        crate::sim::OverReason::NoCarRunning => "no car running",
        crate::sim::OverReason::GraceExpired => "grace period after the leader's finish ran out",
        crate::sim::OverReason::TimeLimit => "time limit",
    });
    let _ = writeln!(
        out,
        "<header><h1>Race <code>{}</code> {status}</h1><p>{}</p><dl>\
         <dt>Scenario</dt><dd>{}</dd><dt>Track</dt><dd>{} ({:.1} m)</dd>\
         <dt>Laps</dt><dd>{}</dd><dt>T<sub>s</sub></dt><dd>{} s</dd>\
         <dt>Clock</dt><dd>{}</dd><dt>Seed</dt><dd>{}</dd><dt>Started</dt><dd>{}</dd>\
         <dt>Race time</dt><dd>{:.3} s, {} ticks ({over})</dd><dt>Digest</dt><dd><code>{}</code></dd>\
         </dl><nav>{}</nav></header>",
        escape(&s.race_id),
        escape(&s.description),
        escape(&s.scenario),
        escape(&s.track),
        run.track.length(),
        s.laps,
        s.ts,
        s.clock.name(),
        s.seed,
        utc(s.started_unix_ms),
        r.results.time_s,
        r.results.ticks,
        if r.results.digest.is_empty() { "—".into() } else { escape(&r.results.digest) },
        [
            ("leaderboard", "Leaderboard"),
            ("replay", "Replay"),
            ("trajectories", "Trajectories"),
            ("inputs", "Inputs"),
            ("solve", "Solve times"),
            ("laps", "Laps"),
            ("gaps", "Gaps"),
            ("incidents", "Incidents"),
            ("entries", "Entries"),
        ]
        .map(|(id, name)| format!("<a href=\"#{id}\">{name}</a>"))
        .join(" · ")
    );
}

fn notes(out: &mut String, run: &RunRecord) {
    out.push_str("<section id=\"notes\"><h2>Notes</h2><ul>");
    if run.recovered {
        out.push_str(
            "<li>The race left no results.json (it was stopped before it could write one): \
             laps, finishes, retirements and incidents come from events.jsonl, progress and \
             solve times from telemetry.csv; the digest and closest approaches are unknown.</li>",
        );
    }
    for d in &run.dropped {
        let _ = write!(out, "<li>Left out: {}</li>", escape(&d.to_string()));
    }
    out.push_str(
        "<li>Solve times are wall-clock measurements of the machine that ran the agents; \
         everything else follows from the scenario and its seed.</li></ul></section>\n",
    );
}

/// `YYYY-MM-DD HH:MM:SS UTC` of a Unix time in ms (the civil-from-days algorithm of
/// H. Hinnant's date library; no time-zone database needed).
fn utc(ms: u64) -> String {
    let secs = ms / 1000;
    let (days, rem) = ((secs / 86_400) as i64, secs % 86_400);
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z - era * 146_097;
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = doy - (153 * mp + 2) / 5 + 1;
    let m = if mp < 10 { mp + 3 } else { mp - 9 };
    let y = yoe + era * 400 + i64::from(m <= 2);
    format!("{y:04}-{m:02}-{d:02} {:02}:{:02}:{:02} UTC", rem / 3600, rem % 3600 / 60, rem % 60)
}

#[cfg(test)]
mod tests {
    #[test]
    fn utc_dates_are_civil_dates() {
        assert_eq!(super::utc(0), "1970-01-01 00:00:00 UTC");
        assert_eq!(super::utc(951_782_400_000), "2000-02-29 00:00:00 UTC");
        assert_eq!(super::utc(1_765_540_800_000 + 3_723_000), "2025-12-12 13:02:03 UTC");
    }
}
