//! Reading the database back: the leaderboard of variants across races, and the list of races.
//!
//! The leaderboard groups entries by variant (profile name and tuning hash) over the races the
//! filter keeps, finished and aborted alike (an aborted race's completed laps were driven), and
//! ranks by one key, the others breaking ties in the order best lap, mean lap, finishes,
//! incidents per lap, solve time:
//! - best lap: the fastest lap of any of its entries; mean lap: over every completed lap
//!   (lap 1 from the standing start included);
//! - finishes: entries that finished; incidents per lap: incidents its cars were in over laps
//!   completed (a car–car incident counts for both cars);
//! - solve time: the mean over every reported step (ms), and the worst p99 of any entry.

use rusqlite::{params, Row};
use serde::Serialize;

use super::{Db, DbError};

/// Which races and entries a query keeps; `None` keeps all.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Filter {
    pub scenario: Option<String>,
    pub track: Option<String>,
    pub profile: Option<String>,
    pub sweep: Option<String>,
}

/// The leaderboard's ranking key.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, clap::ValueEnum)]
pub enum RankBy {
    /// Fastest lap first.
    #[default]
    BestLap,
    /// Lowest mean lap time first.
    MeanLap,
    /// Most finishes first.
    Finishes,
    /// Fewest incidents per lap first.
    Incidents,
    /// Fastest mean solve time first.
    Solve,
}

/// One variant of the leaderboard.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct VariantRow {
    /// 1-based, in the ranking.
    pub rank: usize,
    pub profile: String,
    pub tuning_hash: String,
    pub controller: String,
    pub preset: Option<String>,
    pub races: i64,
    pub entries: i64,
    pub finishes: i64,
    pub laps: i64,
    pub best_lap_s: Option<f64>,
    pub mean_lap_s: Option<f64>,
    pub incidents: i64,
    pub incidents_per_lap: Option<f64>,
    pub mean_solve_ms: Option<f64>,
    pub worst_p99_solve_ms: Option<f64>,
}

/// One race of `pitwall runs`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RunRow {
    pub race_id: String,
    pub run_dir: String,
    pub scenario: String,
    pub track: String,
    pub status: String,
    pub recovered: bool,
    pub started_unix_ms: i64,
    pub time_s: f64,
    pub cars: i64,
    pub winner: Option<String>,
    pub best_lap_s: Option<f64>,
    pub incidents: i64,
    pub sweep: Option<String>,
}

const FILTER: &str = "(?1 IS NULL OR r.scenario = ?1) AND (?2 IS NULL OR r.track = ?2)
     AND (?3 IS NULL OR r.sweep = ?3)";

impl Db {
    /// The variants over the races `filter` keeps, ranked by `by` (see the module).
    pub fn leaderboard(&self, filter: &Filter, by: RankBy) -> Result<Vec<VariantRow>, DbError> {
        let sql = format!(
            "SELECT e.profile, e.tuning_hash, MIN(e.controller), MIN(e.preset),
                 COUNT(DISTINCT e.race), COUNT(*), SUM(e.status = 'finished'), SUM(e.laps),
                 MIN(e.best_lap_s), SUM(l.total) / NULLIF(SUM(l.n), 0), SUM(e.incidents),
                 SUM(e.incidents) * 1.0 / NULLIF(SUM(e.laps), 0),
                 SUM(s.mean_ms * s.steps) / NULLIF(SUM(s.steps), 0), MAX(s.p99_ms)
             FROM entries e
             JOIN races r ON r.id = e.race
             LEFT JOIN (SELECT race, car, SUM(time_s) AS total, COUNT(*) AS n FROM laps
                        GROUP BY race, car) l ON l.race = e.race AND l.car = e.car
             LEFT JOIN solve_stats s ON s.race = e.race AND s.car = e.car
             WHERE {FILTER} AND (?4 IS NULL OR e.profile = ?4)
             GROUP BY e.profile, e.tuning_hash"
        );
        let mut stmt = self.conn.prepare(&sql).map_err(self.err("query the leaderboard"))?;
        let f = filter;
        let rows = stmt
            .query_map(params![f.scenario, f.track, f.sweep, f.profile], variant)
            .and_then(|rows| rows.collect::<rusqlite::Result<Vec<_>>>())
            .map_err(self.err("query the leaderboard"))?;
        Ok(rank(rows, by))
    }

    /// The races `filter` keeps (its `profile`: races with an entry of that profile), newest
    /// first, at most `limit`.
    pub fn runs(&self, filter: &Filter, limit: usize) -> Result<Vec<RunRow>, DbError> {
        let sql = format!(
            "SELECT r.race_id, r.run_dir, r.scenario, r.track, r.status, r.recovered,
                 r.started_unix_ms, r.time_s,
                 (SELECT COUNT(*) FROM entries e WHERE e.race = r.id),
                 (SELECT e.car FROM entries e WHERE e.race = r.id AND e.position = 1),
                 (SELECT MIN(e.best_lap_s) FROM entries e WHERE e.race = r.id),
                 (SELECT COUNT(*) FROM incidents i WHERE i.race = r.id),
                 r.sweep
             FROM races r
             WHERE {FILTER} AND (?4 IS NULL OR EXISTS
                 (SELECT 1 FROM entries e WHERE e.race = r.id AND e.profile = ?4))
             ORDER BY r.started_unix_ms DESC, r.id DESC
             LIMIT ?5"
        );
        let mut stmt = self.conn.prepare(&sql).map_err(self.err("list the races"))?;
        let f = filter;
        let limit = i64::try_from(limit).unwrap_or(i64::MAX);
        stmt.query_map(params![f.scenario, f.track, f.sweep, f.profile, limit], |r| {
            Ok(RunRow {
                race_id: r.get(0)?,
                run_dir: r.get(1)?,
                scenario: r.get(2)?,
                track: r.get(3)?,
                status: r.get(4)?,
                recovered: r.get(5)?,
                started_unix_ms: r.get(6)?,
                time_s: r.get(7)?,
                cars: r.get(8)?,
                winner: r.get(9)?,
                best_lap_s: r.get(10)?,
                incidents: r.get(11)?,
                sweep: r.get(12)?,
            })
        })
        .and_then(|rows| rows.collect())
        .map_err(self.err("list the races"))
    }
}

fn variant(r: &Row) -> rusqlite::Result<VariantRow> {
    Ok(VariantRow {
        rank: 0,
        profile: r.get(0)?,
        tuning_hash: r.get(1)?,
        controller: r.get(2)?,
        preset: r.get(3)?,
        races: r.get(4)?,
        entries: r.get(5)?,
        finishes: r.get(6)?,
        laps: r.get(7)?,
        best_lap_s: r.get(8)?,
        mean_lap_s: r.get(9)?,
        incidents: r.get(10)?,
        incidents_per_lap: r.get(11)?,
        mean_solve_ms: r.get(12)?,
        worst_p99_solve_ms: r.get(13)?,
    })
}

/// Sorts by `by` then the other keys (see the module); missing values last.
fn rank(mut rows: Vec<VariantRow>, by: RankBy) -> Vec<VariantRow> {
    use std::cmp::Ordering;
    let asc = |a: Option<f64>, b: Option<f64>| match (a, b) {
        (Some(a), Some(b)) => a.total_cmp(&b),
        (Some(_), None) => Ordering::Less,
        (None, Some(_)) => Ordering::Greater,
        (None, None) => Ordering::Equal,
    };
    let key = |k: RankBy, a: &VariantRow, b: &VariantRow| match k {
        RankBy::BestLap => asc(a.best_lap_s, b.best_lap_s),
        RankBy::MeanLap => asc(a.mean_lap_s, b.mean_lap_s),
        RankBy::Finishes => b.finishes.cmp(&a.finishes),
        RankBy::Incidents => asc(a.incidents_per_lap, b.incidents_per_lap),
        RankBy::Solve => asc(a.mean_solve_ms, b.mean_solve_ms),
    };
    let order =
        [RankBy::BestLap, RankBy::MeanLap, RankBy::Finishes, RankBy::Incidents, RankBy::Solve];
    rows.sort_by(|a, b| {
        order
            .iter()
            .fold(key(by, a, b), |o, &k| o.then_with(|| key(k, a, b)))
            .then_with(|| a.profile.cmp(&b.profile))
    });
    for (i, r) in rows.iter_mut().enumerate() {
        r.rank = i + 1;
    }
    rows
}
