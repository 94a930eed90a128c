//! A race's lidar scans recomputed from its run folder, bit for bit as the race took them: no
//! file holds them, and none needs to.
//!
//! A scan is a pure function of the lidar (`scenario.toml`), the track's walls (`track.csv`),
//! the obstacles and the seed (`race.json`), the tick, the car's index in starting order, and
//! the true poses of the cars on the track at that tick (`telemetry.csv`, full precision):
//! [`crate::sim::scan::scan_among`], the very function the race calls.
//!
//! Who was on the track when tick `k`'s scans were taken (they come after the step that
//! reached `k`): a car whose row of tick `k` says `running`, and also one that the caller
//! retired between that step and the next ([`RetireReason::between_steps`]: its agent lost,
//! withdrawn, too many missed ticks), whose row of tick `k` says `retired` already. The events
//! tell the two kinds of retirement apart. A car scans only at the ticks its lidar's `every`
//! divides, and only while it is on the track.
//!
//! Exact as long as `track.csv` is the track file the race read (see [`super::setup`]); the
//! last tick of a race, after its last telemetry row, has no poses and so no scan here.

use super::read::RunRecord;
use crate::model::{PHI, PX, PY};
use crate::sim::collide::Place;
use crate::sim::lidar::{Lidar, LidarSpec, NoiseKey, Walls};
use crate::sim::scan::scan_among;
use crate::sim::{Body, EventKind, RaceStatus};

/// The scans of one run folder: built once, then any car at any tick.
pub struct RunScans<'a> {
    run: &'a RunRecord,
    lidars: Vec<Option<Lidar>>,
    walls: Walls,
    /// Per car: the tick the caller retired it at, if it did (see the module).
    retired_between: Vec<Option<u64>>,
}

impl<'a> RunScans<'a> {
    pub fn new(run: &'a RunRecord) -> RunScans<'a> {
        let ts = run.setup.ts;
        let retired_between = run
            .cars
            .iter()
            .map(|c| {
                run.events.iter().find_map(|e| match &e.kind {
                    EventKind::Retired { car, reason }
                        if *car == c.car && reason.between_steps() =>
                    {
                        Some((e.t_s / ts).round() as u64)
                    }
                    _ => None,
                })
            })
            .collect();
        RunScans {
            run,
            lidars: run.lidars.iter().map(|l| l.map(Lidar::new)).collect(),
            walls: Walls::new(&run.track),
            retired_between,
        }
    }

    /// Whether any car carried a lidar.
    pub fn any(&self) -> bool {
        self.lidars.iter().any(Option::is_some)
    }

    /// The lidar car `car` (index in starting order) carried, if any.
    pub fn lidar(&self, car: usize) -> Option<&LidarSpec> {
        self.lidars.get(car)?.as_ref().map(|l| &l.spec)
    }

    /// Car `car`'s row of tick `tick`, if the telemetry has it.
    fn row(&self, car: usize, tick: u64) -> Option<usize> {
        self.run.cars.get(car)?.tick.binary_search(&tick).ok()
    }

    /// Car `car`'s true pose at tick `tick`, from its row of that tick.
    pub fn pose(&self, car: usize, tick: u64) -> Option<Place> {
        let x = &self.run.cars.get(car)?.x[self.row(car, tick)?];
        Some(Place { x: x[PX], y: x[PY], phi: x[PHI] })
    }

    /// Whether car `car` was on the track when the scans of tick `tick` were taken; none
    /// without its row of that tick.
    pub fn on_track(&self, car: usize, tick: u64) -> Option<bool> {
        let k = self.row(car, tick)?;
        Some(
            self.run.cars[car].car_status[k] == RaceStatus::Running
                || self.retired_between[car] == Some(tick),
        )
    }

    /// Whether car `car` took a scan at tick `tick`: it has a lidar that scans then, and was
    /// on the track (none without the telemetry of that tick).
    pub fn scanned_at(&self, car: usize, tick: u64) -> Option<bool> {
        let Some(lidar) = self.lidar(car) else { return Some(false) };
        Some(lidar.scans_at(tick) && self.on_track(car, tick)?)
    }

    /// The tick of car `car`'s newest scan at or before tick `tick`, among the ticks the
    /// telemetry has.
    pub fn newest(&self, car: usize, tick: u64) -> Option<u64> {
        let every = u64::from(self.lidar(car)?.every);
        let ticks = &self.run.cars.get(car)?.tick;
        let last = *ticks.get(ticks.partition_point(|&t| t <= tick).checked_sub(1)?)?;
        let mut k = last - last % every;
        loop {
            if self.scanned_at(car, k) == Some(true) {
                return Some(k);
            }
            k = k.checked_sub(every)?;
        }
    }

    /// Car `car`'s scan at tick `tick` into `out` (range per beam, m, beam 0 the rightmost),
    /// as the race took it; false (and `out` untouched) when the car took no scan then or the
    /// telemetry lacks a row of that tick. `others` is scratch.
    pub fn scan(&self, car: usize, tick: u64, others: &mut Vec<Place>, out: &mut Vec<f32>) -> bool {
        let Some(lidar) = self.lidars.get(car).and_then(Option::as_ref) else { return false };
        if self.scanned_at(car, tick) != Some(true) {
            return false;
        }
        others.clear();
        for j in (0..self.run.cars.len()).filter(|&j| j != car) {
            match (self.on_track(j, tick), self.pose(j, tick)) {
                (Some(true), Some(p)) => others.push(p),
                (Some(false), _) => {}
                _ => return false,
            }
        }
        let Some(me) = self.pose(car, tick) else { return false };
        let key = NoiseKey { seed: self.run.setup.seed, tick, car };
        let scene = (&self.run.setup.obstacles[..], &Body::default());
        scan_among((lidar, &self.walls), scene, &me, others, key, out);
        true
    }
}
