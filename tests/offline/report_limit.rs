//! The report's "Against the limit lap" table (release mode: it races the NMPC): each car's
//! row agrees with its best lap in `results.json` and with the limit lap computed directly
//! from the scenario's car on its track. The race is `scenarios/four-cars.toml` cut to one lap,
//! with a plant other than the paper's (a weaker motor), so that a table of the wrong car fails.

use std::fs;
use std::path::Path;

use pitwall::limit::{LimitCar, LimitLap};
use pitwall::race::{read_run, run_in_process};
use pitwall::report::html;
use pitwall::scenario::parse_scenario;
use serde_json::Value;

/// The cells of the table with `id` in `page`, row by row.
fn table_rows(page: &str, id: &str) -> Vec<Vec<String>> {
    let start = page.find(&format!("id=\"{id}\"")).unwrap_or_else(|| panic!("no #{id}"));
    let body = &page[start..];
    let body =
        &body[body.find("<tbody>").expect("a body") + 7..body.find("</tbody>").expect("end")];
    body.split("<tr>")
        .filter(|r| r.contains("<td>"))
        .map(|r| {
            r.split("<td>")
                .skip(1)
                .map(|c| {
                    let c = &c[..c.find("</td>").expect("a cell ends")];
                    // The car's cell begins with its colour swatch: the text after the tags.
                    c.rsplit('>').next().unwrap_or(c).to_owned()
                })
                .collect()
        })
        .collect()
}

#[test]
fn the_limit_table_agrees_with_the_limit_lap_and_each_best_lap() {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("scenarios/four-cars.toml");
    let text = fs::read_to_string(&path).expect("the scenario is shipped");
    assert!(text.contains("\nlaps = 3\n") && !text.contains("[plant.vehicle]"));
    let text = text.replace("\nlaps = 3\n", "\nlaps = 1\n") + "\n[plant.vehicle]\ncm1 = 18.5\n";
    let s = parse_scenario(&path, &text, |p: &Path| fs::read_to_string(p))
        .unwrap_or_else(|e| panic!("{e}"));
    let tmp = tempfile::tempdir().expect("a temporary folder");
    let dir = tmp.path().join("run");
    run_in_process(&s, "limit-table-test", &dir, |_| ()).unwrap_or_else(|e| panic!("{e}"));

    let car = LimitCar::new(s.plant.vehicle, s.race_rules().max_steer_rad);
    let limit = LimitLap::of_track(&s.track, &car).expect("a limit lap").time_s;
    let paper = LimitCar::new(Default::default(), car.max_steer_rad);
    let paper_limit = LimitLap::of_track(&s.track, &paper).expect("a limit lap").time_s;
    assert!(limit > paper_limit + 0.1, "the weaker motor is slower: {limit} vs {paper_limit}");

    let results: Value =
        serde_json::from_str(&fs::read_to_string(dir.join("results.json")).expect("results"))
            .expect("results.json is JSON");
    let board = results["leaderboard"].as_array().expect("a leaderboard");
    let page = html(&read_run(&dir).unwrap_or_else(|e| panic!("{e}")));
    assert!(page.contains(&format!("<b>{limit:.3} s</b>")), "the limit lap's time is stated");
    let rows = table_rows(&page, "limit-table");
    assert_eq!(rows.len(), s.cars.len(), "a row per car: {rows:?}");
    let mut timed = 0;
    for (entry, row) in s.cars.iter().zip(&rows) {
        assert_eq!(row[0], entry.id, "{row:?}");
        assert_eq!(row[2], format!("{limit:.3}"), "{row:?}");
        let standing = board.iter().find(|x| x["car"] == entry.id.as_str()).expect("a standing");
        match standing["best_lap_s"].as_f64() {
            Some(best) => {
                timed += 1;
                assert_eq!(row[1], format!("{best:.3}"), "{row:?}");
                assert_eq!(row[3], format!("{:+.3}", best - limit), "{row:?}");
                assert_eq!(row[4], format!("{:+.1}", 100.0 * (best / limit - 1.0)), "{row:?}");
            }
            None => assert_eq!(row[1], "—", "{row:?}"),
        }
    }
    assert!(timed >= 2, "at least two cars set a lap: {rows:?}");
}
