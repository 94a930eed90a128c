//! Recording a race: one transaction that replaces the run folder's rows; and finding the run
//! folders that were never recorded (a race killed before it could record itself).

use std::path::{Path, PathBuf};

use rusqlite::{params, Transaction};

use super::{run_dir_key, Db, DbError};
use crate::race::{RaceSetup, RunRecord};
use crate::sim::RaceStatus;
use crate::stats::Summary;

/// What [`Db::record`] wrote.
#[derive(Debug, Clone, PartialEq)]
pub struct Recorded {
    /// The race's row id.
    pub id: i64,
    /// `finished` or `aborted`.
    pub status: &'static str,
    /// The folder was recorded before: its rows were replaced.
    pub replaced: bool,
}

impl Db {
    /// Records `run` (replacing any earlier record of its folder) in one transaction; `sweep`
    /// labels the race as part of a sweep.
    pub fn record(&mut self, run: &RunRecord, sweep: Option<&str>) -> Result<Recorded, DbError> {
        let path = self.path.clone();
        let sql = |what| super::sql_err(&path, what);
        let tx = self
            .conn
            .transaction_with_behavior(rusqlite::TransactionBehavior::Immediate)
            .map_err(sql("start recording a race"))?;
        let key = run_dir_key(&run.dir);
        let replaced = tx
            .execute("DELETE FROM races WHERE run_dir = ?1", [&key])
            .map_err(sql("replace the race's earlier record"))?
            > 0;
        let id = insert(&tx, run, &key, sweep).map_err(sql("record the race"))?;
        tx.commit().map_err(sql("commit the race's record"))?;
        let status = if run.results.aborted { "aborted" } else { "finished" };
        Ok(Recorded { id, status, replaced })
    }

    /// Whether the run folder `dir` is recorded.
    pub fn is_recorded(&self, dir: &Path) -> Result<bool, DbError> {
        self.conn
            .query_row("SELECT COUNT(*) FROM races WHERE run_dir = ?1", [run_dir_key(dir)], |r| {
                r.get::<_, i64>(0)
            })
            .map(|n| n > 0)
            .map_err(self.err("look up a run folder"))
    }

    /// The run folders directly under `root` (those holding a `race.json`) that are not
    /// recorded and whose race is not running ([`is_running`]), in name order.
    pub fn unrecorded(&self, root: &Path) -> Result<Vec<PathBuf>, DbError> {
        let Ok(entries) = std::fs::read_dir(root) else { return Ok(Vec::new()) };
        let mut dirs: Vec<PathBuf> = entries
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| p.join("race.json").is_file())
            .collect();
        dirs.sort();
        let mut out = Vec::new();
        for d in dirs {
            if !self.is_recorded(&d)? && !is_running(&d) {
                out.push(d);
            }
        }
        Ok(out)
    }
}

/// Whether the race of run folder `dir` is still being run: it has no `results.json` and the
/// process named in its `race.json` is alive. Linux only (`/proc`); elsewhere a race without
/// results counts as stopped, and a live one recorded as aborted is recorded again, whole,
/// when it finishes. A pid reused by another process makes a killed race look alive until
/// that process ends.
pub fn is_running(dir: &Path) -> bool {
    if dir.join("results.json").exists() {
        return false;
    }
    let Ok(text) = std::fs::read_to_string(dir.join("race.json")) else { return false };
    let Ok(setup) = serde_json::from_str::<RaceSetup>(&text) else { return false };
    cfg!(target_os = "linux") && Path::new(&format!("/proc/{}", setup.pid)).exists()
}

/// FNV-1a of a profile's tuning: its JSON without `name` and `description`, keys sorted.
fn tuning_hash(profile: &serde_json::Value) -> String {
    let mut v = profile.clone();
    if let Some(map) = v.as_object_mut() {
        map.remove("name");
        map.remove("description");
    }
    let text = serde_json::to_string(&v).unwrap_or_default();
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for b in text.bytes() {
        h ^= u64::from(b);
        h = h.wrapping_mul(0x0100_0000_01b3);
    }
    format!("{:08x}", h >> 32)
}

fn status_name(s: RaceStatus) -> &'static str {
    match s {
        RaceStatus::Finished => "finished",
        RaceStatus::Running => "running",
        RaceStatus::Retired => "retired",
    }
}

fn insert(
    tx: &Transaction,
    run: &RunRecord,
    key: &str,
    sweep: Option<&str>,
) -> rusqlite::Result<i64> {
    let (s, r) = (&run.setup, &run.results);
    let res = &r.results;
    let now_ms = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_millis() as i64);
    let over = res
        .over
        .and_then(|o| serde_json::to_value(o).ok())
        .and_then(|v| v.as_str().map(str::to_owned));
    tx.execute(
        "INSERT INTO races (run_dir, race_id, scenario, description, track, clock, seed, ts_s, laps,
             status, over_reason, recovered, time_s, ticks, digest, started_unix_ms,
             recorded_unix_ms, dropped_lines, sweep)
         VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7, ?8, ?9, ?10, ?11, ?12, ?13, ?14, ?15, ?16, ?17, ?18, ?19)",
        params![
            key,
            r.race_id,
            r.scenario,
            s.description,
            res.track,
            r.clock.name(),
            s.seed as i64,
            res.ts,
            res.laps,
            if r.aborted { "aborted" } else { "finished" },
            over,
            run.recovered,
            res.time_s,
            res.ticks as i64,
            (!res.digest.is_empty()).then_some(&res.digest),
            s.started_unix_ms as i64,
            now_ms,
            run.dropped.len() as i64,
            sweep,
        ],
    )?;
    let id = tx.last_insert_rowid();
    let ts_ms = res.ts * 1e3;
    for (slot, e) in s.cars.iter().enumerate() {
        let car = &e.info.car;
        let Some(st) = res.leaderboard.iter().find(|x| &x.car == car) else { continue };
        tx.execute(
            "INSERT INTO entries (race, car, slot, profile, controller, preset, tuning, tuning_hash,
                 d_min, d_max, delta_min, delta_max, position, status, reason, laps, progress_m,
                 total_time_s, best_lap_s, gap_s, laps_down, incidents, missed_ticks, late_ticks,
                 min_clearance_m)
             VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7, ?8, ?9, ?10, ?11, ?12, ?13, ?14, ?15, ?16, ?17,
                 ?18, ?19, ?20, ?21, ?22, ?23, ?24, ?25)",
            params![
                id,
                car,
                slot as i64,
                e.info.profile,
                e.info.controller,
                e.info.preset,
                serde_json::to_string(&e.tuning).unwrap_or_default(),
                tuning_hash(&e.tuning),
                e.u_min[0],
                e.u_max[0],
                e.u_min[1],
                e.u_max[1],
                st.position,
                status_name(st.status),
                st.reason.map(|r| r.name()),
                st.laps,
                st.progress_m,
                st.total_time_s,
                st.best_lap_s,
                st.gap_s,
                st.laps_down,
                st.incidents as i64,
                st.missed_ticks,
                st.late_ticks,
                st.min_clearance_m,
            ],
        )?;
        for (k, t) in st.lap_times_s.iter().enumerate() {
            let q = st.sector_times_s.get(k);
            tx.execute(
                "INSERT INTO laps (race, car, lap, time_s, s1_s, s2_s, s3_s) VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7)",
                params![id, car, k as i64 + 1, t, q.map(|q| q[0]), q.map(|q| q[1]), q.map(|q| q[2])],
            )?;
        }
        if let Some(trace) = run.cars.iter().find(|c| &c.car == car) {
            let v = trace.solve_times();
            let m = Summary::of(&v);
            let over_ts = v.iter().filter(|&&x| x > ts_ms).count() as i64;
            tx.execute(
                "INSERT INTO solve_stats (race, car, steps, mean_ms, p50_ms, p99_ms, max_ms, over_ts)
                 VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7, ?8)",
                params![id, car, v.len() as i64, m.mean, m.p50, m.p99, m.max, over_ts],
            )?;
        }
    }
    for (k, inc) in res.incidents.iter().enumerate() {
        tx.execute(
            "INSERT INTO incidents (race, idx, kind, obstacle, t_start_s, t_end_s, x, y, s_m,
                 max_penetration_m, relative_speed_mps, impulse_ns, closing_speed_mps,
                 peak_yaw_rate_radps)
             VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7, ?8, ?9, ?10, ?11, ?12, ?13, ?14)",
            params![
                id,
                k as i64,
                inc.kind.name(),
                inc.obstacle.map(|o| o as i64),
                inc.t_start_s,
                inc.t_end_s,
                inc.x,
                inc.y,
                inc.s_m,
                inc.max_penetration_m,
                inc.relative_speed_mps,
                inc.impulse_ns,
                inc.closing_speed_mps,
                inc.peak_yaw_rate_radps
            ],
        )?;
        for car in &inc.cars {
            tx.execute(
                "INSERT OR IGNORE INTO incident_cars (race, idx, car) VALUES (?1, ?2, ?3)",
                params![id, k as i64, car],
            )?;
        }
    }
    Ok(id)
}
