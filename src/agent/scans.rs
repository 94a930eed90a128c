//! A car's lidar scans, as its agent hears them on `car/<car>/scan`.
//!
//! Like plans (see [`super::plans`]), scans arrive by callback, on Zenoh's receive path in
//! arrival order: the server publishes a car's scan before the tick it was taken at, on the
//! same link and priority, so the scan is in its slot by the time the tick is read. A scan is
//! untrusted network input: it must decode ([`Scan::decode`]), have the beams the race info
//! announced, be newer than the one held and no further ahead of the newest tick seen than
//! the lidar's period (a scan "from the future" would otherwise shut the real ones out, and
//! stall a lockstep car); anything else is dropped and counted.

use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};

use zenoh::pubsub::Subscriber;
use zenoh::Session;

use crate::control::ScanView;
use crate::net::NetError;
use crate::proto::{keys, CarId, LidarInfo, RaceId, Scan};

/// The newest scan of one car.
#[derive(Debug)]
pub struct ScanSlot {
    pub lidar: LidarInfo,
    latest: Mutex<Option<Arc<Scan>>>,
    /// The newest tick the agent has seen.
    now: AtomicU64,
    /// Scans dropped: malformed, another beam count, or not newer than the one held.
    pub dropped: AtomicU64,
}

impl ScanSlot {
    pub fn new(lidar: LidarInfo) -> Self {
        Self { lidar, latest: Mutex::new(None), now: AtomicU64::new(0), dropped: AtomicU64::new(0) }
    }

    /// The agent has seen tick `tick`.
    pub fn saw(&self, tick: u64) {
        self.now.fetch_max(tick, Ordering::Relaxed);
    }

    /// Keeps `bytes` as the newest scan if they are one, of this lidar, newer than the last.
    pub fn offer(&self, bytes: &[u8]) -> Result<(), String> {
        let scan = Scan::decode(bytes).map_err(|e| e.to_string());
        let scan = scan.and_then(|s| match s.ranges.len() == self.lidar.beams as usize {
            true => Ok(s),
            false => {
                Err(format!("{} beams, the race info says {}", s.ranges.len(), self.lidar.beams))
            }
        });
        let ahead = self.now.load(Ordering::Relaxed) + u64::from(self.lidar.every.max(1));
        let scan = scan.and_then(|s| match s.tick <= ahead {
            true => Ok(s),
            false => Err(format!("tick {} is ahead of the race (at most {ahead})", s.tick)),
        });
        let mut latest = self.latest.lock().unwrap_or_else(|p| p.into_inner());
        let kept = scan.and_then(|s| match latest.as_ref().is_some_and(|l| l.tick >= s.tick) {
            true => Err(format!("tick {} is not newer than the scan held", s.tick)),
            false => {
                *latest = Some(Arc::new(s));
                Ok(())
            }
        });
        if kept.is_err() {
            self.dropped.fetch_add(1, Ordering::Relaxed);
        }
        kept
    }

    /// The newest scan held.
    pub fn latest(&self) -> Option<Arc<Scan>> {
        self.latest.lock().unwrap_or_else(|p| p.into_inner()).clone()
    }

    /// Whether a car with this lidar scans at `tick`.
    pub fn due(&self, tick: u64) -> bool {
        tick % u64::from(self.lidar.every.max(1)) == 0
    }
}

/// A scan as a controller reads it.
pub fn view(scan: &Scan) -> ScanView<'_> {
    ScanView {
        tick: scan.tick,
        angle_min_rad: scan.angle_min_rad,
        angle_step_rad: scan.angle_step_rad,
        range_m: scan.range_m,
        mount_m: scan.mount_m,
        ranges: &scan.ranges,
    }
}

/// Subscribes to car `car`'s scans into a new slot; the subscriber lives as long as it is held.
pub async fn subscribe(
    session: &Session,
    (race, car): (&RaceId, &CarId),
    lidar: LidarInfo,
) -> Result<(Subscriber<()>, Arc<ScanSlot>), NetError> {
    let slot = Arc::new(ScanSlot::new(lidar));
    let key = keys::scan(race, car);
    let s = slot.clone();
    let subscriber = session
        .declare_subscriber(&key)
        .callback(move |sample| {
            if let Err(why) = s.offer(&sample.payload().to_bytes()) {
                tracing::debug!(%why, "dropping a scan");
            }
        })
        .await
        .map_err(|source| NetError::Zenoh { what: format!("subscribing to {key}"), source })?;
    Ok((subscriber, slot))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn bytes(tick: u64, beams: usize) -> Vec<u8> {
        let ranges = vec![1.5; beams];
        let scan = Scan {
            tick,
            angle_min_rad: -1.0,
            angle_step_rad: 1.0,
            range_m: 10.0,
            mount_m: 0.2,
            ranges,
        };
        scan.encode()
    }

    #[test]
    fn a_slot_keeps_the_newest_scan_of_its_lidar_only() {
        let lidar = LidarInfo {
            beams: 3,
            fov_rad: 2.0,
            range_m: 10.0,
            sigma_m: 0.0,
            mount_m: 0.2,
            every: 2,
        };
        let slot = ScanSlot::new(lidar);
        assert!(slot.latest().is_none());
        assert!(slot.offer(&bytes(4, 3)).is_err(), "two periods ahead of tick 0, the newest seen");
        slot.saw(3);
        assert!(slot.offer(&bytes(4, 3)).is_ok());
        assert!(slot.offer(&bytes(4, 3)).is_err(), "a replay");
        assert!(slot.offer(&bytes(2, 3)).is_err(), "an older scan");
        assert!(slot.offer(&bytes(6, 5)).is_err(), "another lidar's");
        assert!(slot.offer(b"PWLS and then nonsense").is_err());
        assert_eq!(slot.latest().map(|s| s.tick), Some(4));
        slot.saw(4);
        assert!(slot.offer(&bytes(6, 3)).is_ok());
        assert_eq!(slot.latest().map(|s| s.tick), Some(6));
        assert!(slot.offer(&bytes(1_000_000, 3)).is_err(), "a scan from the future");
        assert_eq!(slot.dropped.load(Ordering::Relaxed), 6);
        assert!(slot.due(6) && !slot.due(7));
    }
}
