//! The live standings and the final results, built from the world's state at any tick: the
//! server publishes them while the race runs, and writes them when it is over.

use super::results::{rank, RaceStatus, Results, SolveMs, Standing};
use super::world::{car_ids, Status, World};

impl World {
    /// The results as they stand now (final once [`World::is_over`]).
    pub fn results(&self) -> Results {
        Results {
            track: self.track.name().to_string(),
            ts: self.rules.ts,
            laps: self.rules.laps,
            time_s: self.time(),
            ticks: self.tick,
            over: self.over,
            leaderboard: self.leaderboard(),
            incidents: self.incidents.iter().map(|i| i.to_incident(&car_ids(&self.cars))).collect(),
            digest: self.digest.hex(),
        }
    }

    /// The leaderboard as it stands now, ranked: what the live standings publish, without
    /// copying every incident of the race as [`World::results`] does.
    pub fn leaderboard(&self) -> Vec<Standing> {
        let now = self.time();
        let mut board: Vec<Standing> = self
            .cars
            .iter()
            .map(|c| {
                let (status, reason, total) = match c.status {
                    Status::Running => (RaceStatus::Running, None, now),
                    Status::Finished { at } => (RaceStatus::Finished, None, at),
                    Status::Retired { reason, at } => (RaceStatus::Retired, Some(reason), at),
                };
                Standing {
                    position: 0,
                    car: c.spec.id.clone(),
                    profile: c.spec.profile.clone(),
                    status,
                    reason,
                    laps: c.laps.laps.len() as u32,
                    progress_m: c.laps.progress,
                    total_time_s: total,
                    penalty_s: c.penalty_s,
                    best_lap_s: c.laps.best_lap(),
                    lap_times_s: c.laps.laps.iter().map(|l| l.time_s).collect(),
                    sector_times_s: c.laps.laps.iter().map(|l| l.sectors_s).collect(),
                    gap_s: None,
                    laps_down: None,
                    incidents: c.incidents,
                    overtakes: c.overtakes,
                    solve_ms: SolveMs::from(c.solve_ms.summary()),
                    missed_ticks: c.missed,
                    late_ticks: c.late,
                    min_clearance_m: c.min_clearance,
                }
            })
            .collect();
        rank(&mut board);
        board
    }
}
