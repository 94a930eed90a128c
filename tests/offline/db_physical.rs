//! The results database keeps what a physical contact records, and takes a database of the
//! schema before it (version 1) forward without losing a row.

use std::path::Path;

use pitwall::db::{Db, SCHEMA_VERSION};
use pitwall::race::{read_run, run_in_process};
use pitwall::scenario::parse_scenario;

/// A pure-pursuit car and an `nmpc-paper` car blind to each other from the grid of track 1,
/// physical contact and walls: they touch in the first seconds.
const PHYSICAL: &str = r#"name = "physical-db"
track = "../tracks/paper-track1.csv"
laps = 1
time_limit_s = 60
seed = 7
[rules]
contact = "physical"
walls = true

[[cars]]
id = "pp"
profile = "../agents/pure-pursuit.toml"

[[cars]]
id = "nmpc"
profile = "../agents/nmpc-paper.toml"
"#;

#[test]
fn a_physical_race_s_impulses_and_yaw_rates_are_recorded() {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("scenarios/physical-db.toml");
    let scenario = parse_scenario(&path, PHYSICAL, |p: &Path| std::fs::read_to_string(p))
        .unwrap_or_else(|e| panic!("{e}"));
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("run");
    let r = run_in_process(&scenario, "physical-db", &dir, |_| {}).unwrap();
    let pushed: Vec<_> = r.results.incidents.iter().filter(|i| i.impulse_ns.is_some()).collect();
    assert!(!pushed.is_empty(), "the cars touched: {:?}", r.results.incidents);

    let db_path = tmp.path().join("results.sqlite");
    Db::open(&db_path).unwrap().record(&read_run(&dir).unwrap(), None).unwrap();
    let conn = rusqlite::Connection::open(&db_path).unwrap();
    let mut q = conn
        .prepare(
            "SELECT idx, impulse_ns, closing_speed_mps, peak_yaw_rate_radps FROM incidents
             ORDER BY idx",
        )
        .unwrap();
    type Row = (i64, Option<f64>, Option<f64>, Option<f64>);
    let rows: Vec<Row> = q
        .query_map([], |r| Ok((r.get(0)?, r.get(1)?, r.get(2)?, r.get(3)?)))
        .unwrap()
        .map(Result::unwrap)
        .collect();
    assert_eq!(rows.len(), r.results.incidents.len());
    for (row, inc) in rows.iter().zip(&r.results.incidents) {
        let want = (inc.impulse_ns, inc.closing_speed_mps, inc.peak_yaw_rate_radps);
        assert_eq!((row.1, row.2, row.3), want, "incident {}", row.0);
    }
}

#[test]
fn a_version_1_database_is_migrated_and_keeps_its_incidents() {
    let tmp = tempfile::tempdir().unwrap();
    let db_path = tmp.path().join("old.sqlite");
    {
        // The version-1 incidents table, with a row, as an older pitwall left it.
        let conn = rusqlite::Connection::open(&db_path).unwrap();
        conn.execute_batch(
            "CREATE TABLE schema_version (version INTEGER NOT NULL);
             INSERT INTO schema_version VALUES (1);
             CREATE TABLE incidents (race INTEGER NOT NULL, idx INTEGER NOT NULL,
                 kind TEXT NOT NULL, obstacle INTEGER, t_start_s REAL NOT NULL, t_end_s REAL,
                 x REAL NOT NULL, y REAL NOT NULL, s_m REAL NOT NULL,
                 max_penetration_m REAL NOT NULL, relative_speed_mps REAL NOT NULL,
                 PRIMARY KEY (race, idx));
             INSERT INTO incidents VALUES (1, 0, 'car_car', NULL, 1.5, 1.6, 2.0, 3.0, 4.0,
                 0.01, 2.5);",
        )
        .unwrap();
    }
    let db = Db::open(&db_path).unwrap();
    assert_eq!((db.schema_version().unwrap(), SCHEMA_VERSION), (2, 2));
    drop(db);
    let conn = rusqlite::Connection::open(&db_path).unwrap();
    let row: (String, f64, Option<f64>, Option<f64>) = conn
        .query_row(
            "SELECT kind, relative_speed_mps, impulse_ns, peak_yaw_rate_radps FROM incidents",
            [],
            |r| Ok((r.get(0)?, r.get(1)?, r.get(2)?, r.get(3)?)),
        )
        .unwrap();
    assert_eq!(row, ("car_car".to_owned(), 2.5, None, None));
}
