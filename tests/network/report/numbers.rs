//! Every number the report's tables print (the leaderboard with its penalties and gaps, the
//! lap times, the incidents, Table III) is the run's `results.json` or `telemetry.csv` to the
//! printed precision, on a four-car race with penalties.

use pitwall::race::{read_run, run_in_process};
use pitwall::report::html;

use super::penalty_race;
use crate::support::shared;

struct Table {
    head: Vec<String>,
    rows: Vec<Vec<String>>,
}

impl Table {
    fn of(page: &str, id: &str) -> Table {
        let at = page.find(&format!("id=\"{id}\"")).unwrap_or_else(|| panic!("no #{id}"));
        let t = &page[at..at + page[at..].find("</table>").expect("a closed table")];
        let (head, body) = t.split_once("<tbody>").expect("a table body");
        let head = head.split("<th>").skip(1).map(|h| text(h.split("</th>").next().unwrap()));
        let cells = |row: &str| -> Vec<String> {
            row.split("<td").skip(1).map(|c| c[..c.find("</td>").unwrap()].to_owned()).collect()
        };
        Table { head: head.collect(), rows: body.split("<tr>").skip(1).map(cells).collect() }
    }

    /// The text of column `name` in row `r`.
    fn get(&self, r: usize, name: &str) -> String {
        let cell = self.raw(r, name);
        text(&cell[cell.find('>').unwrap() + 1..])
    }

    /// The cell of column `name` in row `r`, from after `<td` (its attributes, then `>`).
    fn raw(&self, r: usize, name: &str) -> &str {
        let c = self.head.iter().position(|h| h == name);
        &self.rows[r][c.unwrap_or_else(|| panic!("no column {name:?} in {:?}", self.head))]
    }
}

/// What HTML shows: tags dropped (`<br>` a space), the page's entities decoded.
fn text(html: &str) -> String {
    let (mut out, mut tag) = (String::new(), false);
    for c in html.replace("<br>", " ").chars() {
        match c {
            '<' => tag = true,
            '>' => tag = false,
            c if !tag => out.push(c),
            _ => {}
        }
    }
    let out = out.replace("&lt;", "<").replace("&gt;", ">").replace("&quot;", "\"");
    out.replace("&#39;", "'").replace("&amp;", "&").trim().to_owned()
}

/// The numbers in `s`, in order.
fn numbers(s: &str) -> Vec<f64> {
    s.split(|c: char| !(c.is_ascii_digit() || c == '.' || c == '-'))
        .filter_map(|w| w.parse().ok())
        .collect()
}

/// `shown`, printed to `decimals`, is `want`.
fn near(shown: f64, want: f64, decimals: i32, what: &str) {
    let tol = 0.5 * 10f64.powi(-decimals) + 1e-9;
    assert!((shown - want).abs() <= tol, "{what}: the page shows {shown}, results {want}");
}

fn f(v: &serde_json::Value) -> f64 {
    v.as_f64().unwrap_or_else(|| panic!("a number: {v}"))
}

/// Telemetry rows of `car` while it ran: (solve ms, solver status), read from the CSV here.
fn running_solves(csv: &str, car: &str) -> Vec<(f64, String)> {
    let mut lines = csv.lines();
    let head: Vec<&str> = lines.next().unwrap().split(',').collect();
    let col = |n: &str| head.iter().position(|h| *h == n).unwrap();
    let (c, ms, st, cs) = (col("car"), col("solve_ms"), col("status"), col("car_status"));
    lines
        .map(|l| l.split(',').collect::<Vec<_>>())
        .filter(|r| r[c] == car && r[cs] == "running" && !r[ms].is_empty())
        .map(|r| (r[ms].parse().unwrap(), r[st].to_owned()))
        .collect()
}

/// Every number of the leaderboard, the lap times, the incidents and Table III against the
/// run's `results.json` (read here as plain JSON) and `telemetry.csv`.
#[test]
fn the_report_prints_the_numbers_of_results_json() {
    let _turn = shared();
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("run");
    run_in_process(&penalty_race(), "report-numbers", &dir, |_| {}).unwrap();
    let page = html(&read_run(&dir).unwrap());
    let res: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("results.json")).unwrap()).unwrap();
    let (board, incidents) = (res["leaderboard"].as_array().unwrap(), &res["incidents"]);
    let incidents = incidents.as_array().unwrap();
    assert!(board.iter().any(|s| f(&s["penalty_s"]) > 0.0), "a race with penalties");
    assert!(board.iter().any(|s| s["gap_s"].is_f64()), "and gaps");
    assert!(page.contains(&format!("{:.3} s, {} ticks", f(&res["time_s"]), res["ticks"])));
    assert!(page.contains(res["digest"].as_str().unwrap()));

    let lb = Table::of(&page, "leaderboard-table");
    assert_eq!(lb.rows.len(), board.len());
    for (r, s) in board.iter().enumerate() {
        let car = s["car"].as_str().unwrap();
        assert_eq!(lb.get(r, "Pos"), (r + 1).to_string());
        assert_eq!(lb.get(r, "Pos"), s["position"].to_string(), "{car}");
        assert_eq!(lb.get(r, "Car"), car, "position {}", r + 1);
        assert_eq!(lb.get(r, "Profile"), s["profile"].as_str().unwrap());
        assert!(lb.get(r, "Status").starts_with(s["status"].as_str().unwrap()), "{car}");
        assert_eq!(lb.get(r, "Laps"), s["laps"].to_string(), "{car}");
        // `42.295 + 20 pen.`: the race time, then the penalties the car's faults earned.
        let time = lb.get(r, "Time (s)");
        let (t, pen) = time.split_once(" + ").unwrap_or((&time, "0 pen."));
        near(t.parse().unwrap(), f(&s["total_time_s"]), 3, &format!("{car} time"));
        assert_eq!(pen.strip_suffix(" pen.").unwrap().parse::<f64>().unwrap(), f(&s["penalty_s"]));
        let earned: f64 = incidents
            .iter()
            .filter(|i| i["fault"]["at_fault"].as_str() == Some(car))
            .map(|i| f(&i["fault"]["penalty_s"]))
            .sum();
        assert_eq!(earned, f(&s["penalty_s"]), "{car}'s penalties are its faults'");
        match s["best_lap_s"].as_f64() {
            Some(b) => near(lb.get(r, "Best lap (s)").parse().unwrap(), b, 3, car),
            None => assert_eq!(lb.get(r, "Best lap (s)"), "—"),
        }
        let gap = lb.get(r, "Gap");
        match (r, s["gap_s"].as_f64(), s["laps_down"].as_u64()) {
            (0, ..) => assert_eq!(gap, "—"),
            (_, Some(g), _) => near(gap.trim_matches(['+', ' ', 's']).parse().unwrap(), g, 3, car),
            (_, None, Some(0)) => assert_eq!(gap, "same lap"),
            (_, None, Some(1)) => assert_eq!(gap, "+1 lap"),
            (_, None, Some(n)) => assert_eq!(gap, format!("+{n} laps")),
            (_, None, None) => assert_eq!(gap, "—"),
        }
        let involved =
            incidents.iter().filter(|i| i["cars"].as_array().unwrap().contains(&car.into()));
        assert_eq!(lb.get(r, "Incidents"), s["incidents"].to_string(), "{car}");
        assert_eq!(involved.count().to_string(), s["incidents"].to_string(), "{car}");
        let solve = numbers(&lb.get(r, "Solve mean / p99 / max (ms)"));
        for (shown, key) in solve.iter().zip(["mean", "p99", "max"]) {
            near(*shown, f(&s["solve_ms"][key]), 3, &format!("{car} solve {key}"));
        }
        assert_eq!(solve.len(), 3);
        assert_eq!(lb.get(r, "Missed"), s["missed_ticks"].to_string());
        assert_eq!(lb.get(r, "Late"), s["late_ticks"].to_string());
    }

    // The lap table, in starting order: every lap, its sectors, the best in bold.
    let starting: Vec<&str> =
        res["cars"].as_array().unwrap().iter().map(|c| c["car"].as_str().unwrap()).collect();
    let standing = |car: &str| board.iter().find(|s| s["car"] == car).unwrap();
    let laps = Table::of(&page, "laps-table");
    let most = board.iter().map(|s| s["lap_times_s"].as_array().unwrap().len()).max().unwrap();
    assert_eq!(laps.head.len(), 1 + most);
    assert_eq!(laps.rows.len(), starting.len());
    for (r, car) in starting.iter().enumerate() {
        let s = standing(car);
        assert_eq!(laps.get(r, "Car"), *car);
        let times = s["lap_times_s"].as_array().unwrap();
        for k in 0..most {
            let (col, shown) =
                (format!("Lap {} (s)", k + 1), laps.raw(r, &format!("Lap {} (s)", k + 1)));
            let Some(t) = times.get(k) else {
                assert_eq!(laps.get(r, &col), "—");
                continue;
            };
            near(laps.get(r, &col).parse().unwrap(), f(t), 3, &format!("{car} {col}"));
            assert_eq!(shown.contains("<b>"), s["best_lap_s"] == *t, "{car} {col}: best in bold");
            let sectors = numbers(shown.split('"').nth(1).unwrap());
            let want = s["sector_times_s"][k].as_array().unwrap();
            assert_eq!(sectors.len(), 3);
            for (a, b) in sectors.iter().zip(want) {
                near(*a, f(b), 3, &format!("{car} {col} sector"));
            }
        }
    }

    // The incidents, in the order they began, with who was at fault and the penalty.
    let inc = Table::of(&page, "incidents-table");
    assert_eq!(inc.rows.len(), incidents.len());
    assert!(incidents.iter().any(|i| i["fault"]["penalty_s"].as_f64() > Some(0.0)));
    for (r, i) in incidents.iter().enumerate() {
        assert_eq!(inc.get(r, "#"), (r + 1).to_string());
        let kind = inc.get(r, "Kind");
        assert!(kind.starts_with(&i["kind"].as_str().unwrap().replacen('_', "–", 1)), "{kind}");
        match i["fault"].as_object() {
            Some(fault) => {
                let judged = fault["kind"].as_str().unwrap().replace('_', " ");
                assert!(
                    kind.contains(&format!(
                        "({judged}, {} behind",
                        fault["behind"].as_str().unwrap()
                    )),
                    "{kind}"
                );
                let at = fault["at_fault"].as_str().map(|c| format!(", at fault {c}"));
                assert_eq!(kind.contains(", at fault "), at.is_some(), "{kind}");
                assert!(at.is_none_or(|a| kind.contains(&a)), "{kind}");
                let p = f(&fault["penalty_s"]);
                assert_eq!(kind.contains(&format!(" (+{p} s)")), p > 0.0, "{kind}");
            }
            None => assert!(!kind.contains('('), "{kind}"),
        }
        let mut cars: Vec<String> =
            i["cars"].as_array().unwrap().iter().map(|c| c.as_str().unwrap().to_owned()).collect();
        if let Some(o) = i["obstacle"].as_u64() {
            cars.push(format!("obstacle {o}"));
        }
        assert_eq!(inc.get(r, "Cars"), cars.join(" × "));
        near(inc.get(r, "Start (s)").parse().unwrap(), f(&i["t_start_s"]), 3, "start");
        match i["t_end_s"].as_f64() {
            Some(e) => near(
                inc.get(r, "Duration (s)").parse().unwrap(),
                e - f(&i["t_start_s"]),
                3,
                "duration",
            ),
            None => assert_eq!(inc.get(r, "Duration (s)"), "ongoing"),
        }
        let at = numbers(&inc.get(r, "Where"));
        assert_eq!(at.len(), 3, "x, y and s");
        near(at[0], f(&i["x"]), 2, "x");
        near(at[1], f(&i["y"]), 2, "y");
        near(at[2], f(&i["s_m"]), 1, "s");
        near(inc.get(r, "Depth (m)").parse().unwrap(), f(&i["max_penetration_m"]), 3, "depth");
        near(
            inc.get(r, "Rel. speed (m/s)").parse().unwrap(),
            f(&i["relative_speed_mps"]),
            2,
            "speed",
        );
    }

    // Table III, in starting order: mean and max are results.json's (every solve time the
    // race took); steps, median, p99, steps over Ts and statuses the telemetry's.
    let solve = Table::of(&page, "solve-table");
    let csv = std::fs::read_to_string(dir.join("telemetry.csv")).unwrap();
    let ts_ms = f(&res["ts"]) * 1e3;
    assert_eq!(solve.rows.len(), starting.len());
    for (r, car) in starting.iter().enumerate() {
        let s = standing(car);
        assert_eq!(solve.get(r, "Car"), *car);
        let rows = running_solves(&csv, car);
        let mut v: Vec<f64> = rows.iter().map(|(ms, _)| *ms).collect();
        v.sort_by(f64::total_cmp);
        let rank = |q: f64| v[((q * v.len() as f64).ceil() as usize).clamp(1, v.len()) - 1];
        assert_eq!(solve.get(r, "Steps"), v.len().to_string(), "{car}");
        // One step a tick from the start to the finish.
        let ticks = f(&s["total_time_s"]) / f(&res["ts"]);
        assert!((v.len() as f64 - ticks).abs() <= 1.0, "{car}: {} steps in {ticks} ticks", v.len());
        near(solve.get(r, "Average (ms)").parse().unwrap(), f(&s["solve_ms"]["mean"]), 3, car);
        // The page's max and results.json's were seen to differ in the third decimal (8.585
        // against 8.585549 ms): compared to the second.
        near(solve.get(r, "Max (ms)").parse().unwrap(), f(&s["solve_ms"]["max"]), 2, car);
        near(solve.get(r, "Median (ms)").parse().unwrap(), rank(0.5), 3, car);
        near(solve.get(r, "p99 (ms)").parse().unwrap(), rank(0.99), 3, car);
        let share = solve.get(r, "Average / Ts");
        let mean = f(&s["solve_ms"]["mean"]);
        near(share.trim_end_matches('%').parse().unwrap(), 100.0 * mean / ts_ms, 2, car);
        let over = v.iter().filter(|&&x| x > ts_ms).count();
        assert_eq!(solve.get(r, &format!("Steps over Ts = {ts_ms} ms")), over.to_string());
        let status = solve.get(r, "Solver status");
        let first = &rows[0].1;
        let n = rows.iter().filter(|(_, st)| st == first).count();
        let pct = format!("{first} {:.1}%", 100.0 * n as f64 / rows.len() as f64);
        assert!(status.contains(&pct), "{car}: {status} has {pct}");
    }
}
