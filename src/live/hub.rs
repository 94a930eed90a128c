//! Between the Zenoh side and the browsers: the latest state of the race, and the channels
//! each browser reads.
//!
//! The Zenoh callbacks write here and never wait: a lock held for a few microseconds, a
//! `broadcast` send (which never blocks: a receiver that falls behind loses the oldest
//! messages) and a `watch` update (which keeps only the latest value). So however slow or
//! hostile a browser is, it cannot hold up the Zenoh side or grow memory: ticks reach it as the
//! latest frame, at most one per [`TICK_EVERY`], and the other messages through a queue of
//! [`UPDATES`] that drops the oldest for it alone. A lidar car's newest scan rides on the
//! frames, at most one per [`SCAN_EVERY`] a car, once the tick it was taken at is here (its
//! pose then places it). A scan is untrusted network input, checked as the agent checks its
//! own (`agent::scans`): it must decode, name a car with a lidar, have the beams the race
//! info announced and be no further ahead of the newest tick than the lidar's period (a scan
//! "from the future" would otherwise hide the real ones); anything else is dropped, counted
//! and, the first time, logged as a warning. A browser that connects late gets the
//! picture so far first: the info, the latest standings, the last [`KEPT_EVENTS`] events and
//! the end if it came.

use std::collections::{HashMap, VecDeque};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex, MutexGuard};
use std::time::{Duration, Instant};

use tokio::sync::{broadcast, watch, OwnedSemaphorePermit, Semaphore};

use super::msg::{self, LiveScan};
use crate::proto::{CarId, LidarInfo, Plan, Scan, Tick};

/// At most one tick frame per this (about 30 Hz): a paced race publishes ticks every Ts =
/// 33 ms, an unpaced lockstep race some thousand a second, which no page can draw.
pub const TICK_EVERY: Duration = Duration::from_millis(33);
/// Messages other than ticks a browser may fall behind by before it skips the oldest.
pub const UPDATES: usize = 256;
/// Events a browser that connects mid-race is sent first.
pub const KEPT_EVENTS: usize = 200;
/// Browsers streaming at once; more are refused (HTTP 503).
pub const MAX_VIEWERS: usize = 32;
/// At most one scan per car per this (10 a second): a page cannot show more, and a lockstep
/// race scans far faster than that.
pub const SCAN_EVERY: Duration = Duration::from_millis(100);

pub type Msg = Arc<str>;

#[derive(Default)]
struct State {
    info: Option<Msg>,
    standings: Option<Msg>,
    events: VecDeque<Msg>,
    over: Option<Msg>,
    /// The latest tick and whether it has been framed yet.
    tick: Option<Tick>,
    fresh: bool,
    /// The latest plan of each car of the race (plans naming other cars are dropped, so a
    /// peer inventing car ids cannot grow this).
    plans: HashMap<CarId, Plan>,
    cars: Vec<CarId>,
    /// The cars with a lidar (as the race info describes it), and each one's newest scan
    /// (scans naming other cars are dropped, as plans are).
    lidars: HashMap<CarId, LidarInfo>,
    scans: HashMap<CarId, HeldScan>,
}

/// A car's newest scan, and whether (and when) a frame carried one.
struct HeldScan {
    scan: LiveScan,
    sent: bool,
    sent_at: Option<Instant>,
}

/// The shared state; `Arc` it.
pub struct Hub {
    state: Mutex<State>,
    updates: broadcast::Sender<Msg>,
    frames: watch::Sender<Option<Msg>>,
    /// True once the race is over (the view then lingers, then stops).
    over: watch::Sender<bool>,
    /// True when the view stops: every stream ends.
    stop: watch::Sender<bool>,
    viewers: Arc<Semaphore>,
    /// Scans dropped by [`Hub::scan`]'s checks.
    scans_dropped: AtomicU64,
}

/// One browser's stream: what it is owed first, then the live channels.
pub struct Viewer {
    backlog: VecDeque<Msg>,
    updates: broadcast::Receiver<Msg>,
    frames: watch::Receiver<Option<Msg>>,
    stop: watch::Receiver<bool>,
    _permit: OwnedSemaphorePermit,
}

impl Default for Hub {
    fn default() -> Self {
        Self {
            state: Mutex::default(),
            updates: broadcast::channel(UPDATES).0,
            frames: watch::channel(None).0,
            over: watch::channel(false).0,
            stop: watch::channel(false).0,
            viewers: Arc::new(Semaphore::new(MAX_VIEWERS)),
            scans_dropped: AtomicU64::new(0),
        }
    }
}

impl Hub {
    /// The lock, also after a panic elsewhere: the state is a cache of messages, never half
    /// updated in a way that matters.
    fn lock(&self) -> MutexGuard<'_, State> {
        self.state.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// Sends `m` to every viewer; under the lock, so that a viewer subscribing meanwhile gets
    /// it either in its backlog or from the channel, never both or neither.
    fn send(&self, _state: &MutexGuard<'_, State>, m: Msg) {
        let _ = self.updates.send(m);
    }

    /// The race's `info` message, its cars (in starting order) and those with a lidar.
    pub fn set_info(&self, info: String, cars: Vec<CarId>, lidars: Vec<(CarId, LidarInfo)>) {
        let mut s = self.lock();
        let m: Msg = info.into();
        s.info = Some(m.clone());
        s.cars = cars;
        s.lidars = lidars.into_iter().collect();
        self.send(&s, m);
    }

    pub fn standings(&self, m: String) {
        let mut s = self.lock();
        let m: Msg = m.into();
        s.standings = Some(m.clone());
        self.send(&s, m);
    }

    pub fn event(&self, m: String) {
        let mut s = self.lock();
        let m: Msg = m.into();
        if s.events.len() == KEPT_EVENTS {
            s.events.pop_front();
        }
        s.events.push_back(m.clone());
        self.send(&s, m);
    }

    /// The race is over (the first call counts): the viewers are told why.
    pub fn end(&self, t: Option<f64>, reason: &str) {
        let mut s = self.lock();
        if s.over.is_some() {
            return;
        }
        let m: Msg = msg::over(t, reason).into();
        s.over = Some(m.clone());
        self.send(&s, m);
        drop(s);
        self.frame();
        self.over.send_replace(true);
    }

    pub fn is_over(&self) -> bool {
        *self.over.borrow()
    }

    /// Resolves once [`Self::end`] was called.
    pub async fn ended(&self) {
        let mut rx = self.over.subscribe();
        let _ = rx.wait_for(|&over| over).await;
    }

    pub fn tick(&self, tick: Tick) {
        let mut s = self.lock();
        if s.tick.as_ref().is_some_and(|t| t.tick > tick.tick) {
            return; // a late copy of an old tick (lockstep republishes)
        }
        // A car's scan is published before the tick it was taken at: place it now.
        for c in &tick.cars {
            if let Some(h) = s.scans.get_mut(&c.id).filter(|h| h.scan.tick == tick.tick) {
                h.scan.set_pose(&c.state);
            }
        }
        s.tick = Some(tick);
        s.fresh = true;
    }

    /// The bytes of `car/<car>/scan` (`car`: none when the key names no car of the race):
    /// kept, thinned, as the car's newest scan if they pass the checks (see the module) and
    /// the scan is newer than the one held. One that fails them is counted
    /// ([`Self::scans_dropped`]; the first one is logged as a warning with its reason), an
    /// old copy ignored.
    pub fn scan(&self, car: Option<CarId>, bytes: &[u8]) {
        let scan = Scan::decode(bytes).map_err(|e| e.to_string());
        let mut s = self.lock();
        let now = s.tick.as_ref().map_or(0, |t| t.tick);
        let kept = scan.and_then(|scan| {
            let Some(car) = car else { return Err("the key names no car of this race".into()) };
            let Some(lidar) = s.lidars.get(&car) else {
                return Err(format!("car {car} has no lidar in this race"));
            };
            if scan.ranges.len() != lidar.beams as usize {
                let (got, beams) = (scan.ranges.len(), lidar.beams);
                return Err(format!("car {car}: {got} beams, the race info says {beams}"));
            }
            let ahead = now + u64::from(lidar.every.max(1));
            if scan.tick > ahead {
                let tick = scan.tick;
                return Err(format!(
                    "car {car}: tick {tick} is ahead of the race (at most {ahead})"
                ));
            }
            Ok((car, LiveScan::of(&scan)))
        });
        let (car, mut scan) = match kept {
            Ok(k) => k,
            Err(why) => {
                if self.scans_dropped.fetch_add(1, Ordering::Relaxed) == 0 {
                    tracing::warn!(%why, "dropped a scan (later ones are counted)");
                } else {
                    tracing::debug!(%why, "dropped a scan");
                }
                return;
            }
        };
        if let Some(t) = s.tick.as_ref().filter(|t| t.tick == scan.tick) {
            if let Some(c) = t.cars.iter().find(|c| c.id == car) {
                scan.set_pose(&c.state);
            }
        }
        match s.scans.get_mut(&car) {
            Some(h) if h.scan.tick >= scan.tick => {}
            Some(h) => (h.scan, h.sent) = (scan, false),
            None => {
                s.scans.insert(car, HeldScan { scan, sent: false, sent_at: None });
            }
        }
    }

    /// Scans dropped so far (see [`Self::scan`]).
    pub fn scans_dropped(&self) -> u64 {
        self.scans_dropped.load(Ordering::Relaxed)
    }

    pub fn plan(&self, plan: Plan) {
        let mut s = self.lock();
        if s.cars.contains(&plan.car) {
            s.plans.insert(plan.car.clone(), plan);
        }
    }

    /// Frames the latest tick for the viewers, if a new one came since the last frame.
    pub fn frame(&self) {
        self.frame_at(Instant::now());
    }

    /// [`Self::frame`] at `now`, with the scans due by then: placed, not framed yet, and
    /// [`SCAN_EVERY`] after the car's last one.
    fn frame_at(&self, now: Instant) {
        let mut s = self.lock();
        if !std::mem::take(&mut s.fresh) {
            return;
        }
        let due: Vec<CarId> = s
            .scans
            .iter_mut()
            .filter(|(_, h)| !h.sent && h.scan.pose.is_some())
            .filter(|(_, h)| h.sent_at.is_none_or(|at| now.duration_since(at) >= SCAN_EVERY))
            .map(|(car, h)| {
                (h.sent, h.sent_at) = (true, Some(now));
                car.clone()
            })
            .collect();
        let scans: Vec<(&CarId, &LiveScan)> =
            due.iter().filter_map(|c| Some((c, &s.scans.get(c)?.scan))).collect();
        if let Some(t) = &s.tick {
            let m: Msg = msg::tick(t, &s.plans, &scans).into();
            self.frames.send_replace(Some(m));
        }
    }

    /// Frames ticks every [`TICK_EVERY`] until the view stops.
    pub async fn frame_loop(self: Arc<Self>) {
        let mut every = tokio::time::interval(TICK_EVERY);
        every.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
        let mut stop = self.stop.subscribe();
        loop {
            tokio::select! {
                _ = every.tick() => self.frame(),
                _ = stop.wait_for(|&s| s) => return,
            }
        }
    }

    /// A new viewer, or `None` when [`MAX_VIEWERS`] are streaming already.
    pub fn viewer(&self) -> Option<Viewer> {
        let permit = self.viewers.clone().try_acquire_owned().ok()?;
        let s = self.lock();
        let mut backlog: VecDeque<Msg> = s.info.iter().cloned().collect();
        backlog.extend(s.events.iter().cloned());
        backlog.extend(s.standings.iter().cloned());
        backlog.extend(s.over.iter().cloned());
        let viewer = Viewer {
            backlog,
            updates: self.updates.subscribe(),
            frames: self.frames.subscribe(),
            stop: self.stop.subscribe(),
            _permit: permit,
        };
        drop(s);
        Some(viewer)
    }

    /// Ends every viewer's stream.
    pub fn stop(&self) {
        self.stop.send_replace(true);
    }

    /// Resolves once [`Self::stop`] was called.
    pub async fn stopped(&self) {
        let mut rx = self.stop.subscribe();
        let _ = rx.wait_for(|&s| s).await;
    }
}

impl Viewer {
    /// The next message for this browser; `None` when the view stops. A viewer that fell
    /// more than [`UPDATES`] messages behind skips the ones it lost.
    pub async fn next(&mut self) -> Option<Msg> {
        if let Some(m) = self.backlog.pop_front() {
            return Some(m);
        }
        loop {
            tokio::select! {
                biased;
                _ = self.stop.wait_for(|&s| s) => return None,
                m = self.updates.recv() => match m {
                    Ok(m) => return Some(m),
                    Err(broadcast::error::RecvError::Lagged(n)) => {
                        tracing::debug!(skipped = n, "a slow viewer skipped messages");
                    }
                    Err(broadcast::error::RecvError::Closed) => return None,
                },
                r = self.frames.changed() => match r {
                    Ok(()) => {
                        if let Some(m) = self.frames.borrow_and_update().clone() {
                            return Some(m);
                        }
                    }
                    Err(_) => return None,
                },
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::proto::{CarStatus, CarTick, Version};

    fn tick(k: u64) -> Tick {
        let car = CarTick {
            id: "a".parse().unwrap(),
            state: [k as f64, 0.0, 0.0, 1.0, 0.0, 0.0],
            status: CarStatus::Running,
            laps: 0,
        };
        Tick { v: Version, tick: k, t: k as f64 * 0.033, sent_ns: 0, cars: vec![car] }
    }

    #[tokio::test]
    async fn a_late_viewer_gets_the_picture_so_far_then_the_latest_tick_only() {
        let hub = Hub::default();
        hub.set_info(r#"{"type":"info"}"#.into(), vec!["a".parse().unwrap()], vec![]);
        let plan = |car: &str| Plan {
            v: Version,
            car: car.parse().unwrap(),
            tick: 99,
            positions: vec![[0.0, 0.0]],
        };
        hub.plan(plan("a"));
        hub.plan(plan("intruder"));
        hub.event(r#"{"type":"event"}"#.into());
        let mut v = hub.viewer().unwrap();
        for k in 0..100 {
            hub.tick(tick(k));
        }
        hub.tick(tick(3)); // an old copy: ignored
        hub.frame();
        assert_eq!(&*v.next().await.unwrap(), r#"{"type":"info"}"#);
        assert_eq!(&*v.next().await.unwrap(), r#"{"type":"event"}"#);
        let frame = v.next().await.unwrap();
        assert!(frame.contains(r#""tick":99"#), "{frame}");
        assert!(frame.contains(r#""plans":{"a":"#) && !frame.contains("intruder"), "{frame}");
        hub.stop();
        assert!(v.next().await.is_none());
    }

    fn scan_bytes(k: u64) -> Vec<u8> {
        scan_bytes_of(k, 1080)
    }

    fn scan_bytes_of(k: u64, beams: usize) -> Vec<u8> {
        let ranges = vec![2.5; beams];
        let (angle_min_rad, angle_step_rad) = (-2.35, 4.7 / 1079.0);
        Scan { tick: k, angle_min_rad, angle_step_rad, range_m: 10.0, mount_m: 0.2, ranges }
            .encode()
    }

    /// The scans of the frame that `frame_at(now)` sends, by car.
    fn framed(hub: &Hub, v: &mut Viewer, now: Instant) -> Option<serde_json::Value> {
        hub.frame_at(now);
        let m = v.frames.borrow_and_update().clone()?;
        let m: serde_json::Value = serde_json::from_str(&m).unwrap();
        m.get("scans").cloned()
    }

    #[tokio::test]
    async fn scans_ride_on_frames_placed_thinned_and_at_most_ten_a_second() {
        let hub = Hub::default();
        let a: CarId = "a".parse().unwrap();
        let lidar = LidarInfo {
            beams: 1080,
            fov_rad: 4.7,
            range_m: 10.0,
            sigma_m: 0.0,
            mount_m: 0.2,
            every: 1,
        };
        hub.set_info(r#"{"type":"info"}"#.into(), vec![a.clone()], vec![(a.clone(), lidar)]);
        let mut v = hub.viewer().unwrap();
        let t0 = Instant::now();
        // Published before its tick: framed once the tick places it.
        hub.scan(Some(a.clone()), &scan_bytes(0));
        hub.tick(tick(0));
        let scans = framed(&hub, &mut v, t0).expect("the scan of tick 0");
        assert_eq!(scans["a"]["tick"], 0);
        assert_eq!(scans["a"]["pose"][0], 0.0);
        assert_eq!(scans["a"]["r"].as_array().map(Vec::len), Some(msg::SCAN_BEAMS));
        assert_eq!(scans["a"]["r"][0], 250);
        // The next within 100 ms waits; a tick without a new scan carries none.
        hub.scan(Some(a.clone()), &scan_bytes(1));
        hub.tick(tick(1));
        assert_eq!(framed(&hub, &mut v, t0 + Duration::from_millis(40)), None);
        hub.tick(tick(2));
        let later = t0 + SCAN_EVERY;
        assert_eq!(framed(&hub, &mut v, later).expect("due now")["a"]["tick"], 1);
        hub.tick(tick(3));
        assert_eq!(framed(&hub, &mut v, later + SCAN_EVERY), None, "nothing new");
        // Bad bytes, a car without a lidar, a key of no car, beams other than the race
        // info's, a tick further ahead of the race (at 3) than the lidar's period: dropped
        // and counted; an old copy ignored.
        hub.scan(Some(a.clone()), &scan_bytes(4)[..40]);
        hub.scan(Some("b".parse().unwrap()), &scan_bytes(4));
        hub.scan(None, &scan_bytes(4));
        hub.scan(Some(a.clone()), &scan_bytes_of(4, 1079));
        hub.scan(Some(a.clone()), &scan_bytes(5));
        hub.scan(Some(a.clone()), &scan_bytes(1));
        assert_eq!(hub.scans_dropped(), 5);
        assert_eq!(hub.lock().scans[&a].scan.tick, 1);
        hub.scan(Some(a.clone()), &scan_bytes(4));
        assert_eq!((hub.scans_dropped(), hub.lock().scans[&a].scan.tick), (5, 4), "the next one");
    }

    #[tokio::test]
    async fn a_viewer_that_does_not_read_skips_instead_of_queueing() {
        let hub = Hub::default();
        let mut v = hub.viewer().unwrap();
        for i in 0..(UPDATES + 50) {
            hub.event(format!("{{\"n\":{i}}}"));
        }
        assert_eq!(&*v.next().await.unwrap(), "{\"n\":50}", "the oldest 50 are skipped");
        assert_eq!(hub.lock().events.len(), KEPT_EVENTS);
    }

    #[tokio::test]
    async fn viewers_are_bounded_and_the_end_is_told_once() {
        let hub = Hub::default();
        let held: Vec<Viewer> = (0..MAX_VIEWERS).map(|_| hub.viewer().unwrap()).collect();
        assert!(hub.viewer().is_none());
        drop(held);
        hub.end(Some(1.0), "time_limit");
        hub.end(Some(2.0), "server_gone");
        hub.ended().await;
        let mut v = hub.viewer().unwrap();
        let m = v.next().await.unwrap();
        assert!(m.contains("time_limit"), "{m}");
    }
}
