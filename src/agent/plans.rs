//! The other cars' plans, as one agent hears them on `car/*/plan`, and its own.
//!
//! A plan is untrusted network input like any other: the key names the car, and the payload
//! must say the same car and be one of the race's cars; it replaces a car's last plan only
//! when it is for a later tick, and no later than the tick after the newest one this agent
//! has seen (a plan "from the future" would otherwise shut the real ones out). What is kept
//! is bounded: the last [`KEPT`] plans per car of the race. More than one, because the other
//! agents may already have answered tick k, and published its plans, when this agent starts
//! on tick k, which must use the plans of tick k − 1. A plan is advice: a car's agent can still
//! publish a false future for its own car (the access-control config keeps everyone else
//! off its key), which costs the cars that believe it only lap time.
//! Whether a kept plan is used is decided per solve by
//! [`predict_from_plan`](crate::control::opponents::predict_from_plan): fresh, finite, and where the
//! car really is.
//!
//! Why a callback into a book and not a channel: the callback runs on Zenoh's receive path in
//! arrival order, so a plan published before the command that answers tick k (as every agent
//! does) is in the book before the server's tick k + 1 can arrive on the same link: in
//! lockstep every aware car sees its opponents' plans of the previous tick, exactly as the
//! in-process runner gives them.

use std::collections::{HashMap, VecDeque};
use std::sync::{Arc, Mutex};

use zenoh::sample::Sample;

use crate::control::opponents::MAX_PLAN_LEN;
use crate::net;
use crate::proto::{keys, CarId, Plan, RaceId};

/// A car's plan as kept: the tick it answered and its positions.
#[derive(Debug, Clone)]
pub struct Kept {
    pub tick: u64,
    pub positions: Arc<[[f64; 2]]>,
}

/// Plans kept per car: the newest, and the ones before it.
pub const KEPT: usize = 3;

/// The last plans of each car of one race, oldest first.
#[derive(Debug, Default)]
pub struct PlanBook {
    cars: HashMap<CarId, VecDeque<Kept>>,
    /// Plans dropped (wrong car, not in the race, malformed, too long, from the future): for
    /// the exit log.
    pub dropped: u64,
    /// The newest tick this agent has seen.
    pub now: u64,
}

/// The book shared between the subscriber's callback and the race loop.
pub type SharedBook = Arc<Mutex<PlanBook>>;

impl PlanBook {
    /// An empty book that will keep plans of the cars in `race_cars` only.
    pub fn new(race_cars: impl IntoIterator<Item = CarId>) -> Self {
        let cars = race_cars.into_iter().map(|c| (c, VecDeque::with_capacity(KEPT))).collect();
        Self { cars, dropped: 0, now: 0 }
    }

    /// Keeps `plan` as `from`'s (the car its key names), if it is acceptable and newer.
    pub fn offer(&mut self, from: &CarId, plan: Plan) -> bool {
        let ok = plan.car == *from
            && plan.tick <= self.now.saturating_add(1)
            && plan.positions.len() <= MAX_PLAN_LEN
            && plan.positions.iter().all(|p| p[0].is_finite() && p[1].is_finite());
        match self.cars.get_mut(from) {
            Some(kept) if ok => {
                if kept.back().is_none_or(|k| plan.tick > k.tick) {
                    if kept.len() == KEPT {
                        kept.pop_front();
                    }
                    kept.push_back(Kept { tick: plan.tick, positions: plan.positions.into() });
                }
                true
            }
            _ => {
                self.dropped += 1;
                false
            }
        }
    }

    /// The newest plan of `car` made before tick `tick`, if one is kept.
    pub fn before(&self, car: &CarId, tick: u64) -> Option<Kept> {
        self.cars.get(car)?.iter().rev().find(|k| k.tick < tick).cloned()
    }

    /// A sample from the `car/*/plan` subscriber of `race`.
    pub fn offer_sample(&mut self, race: &RaceId, sample: &Sample) {
        let Some(car) = keys::car_of(race, sample.key_expr().as_str()) else {
            self.dropped += 1;
            return;
        };
        match net::decode_sample::<Plan>(sample) {
            Ok(plan) => {
                self.offer(&car, plan);
            }
            Err(_) => self.dropped += 1,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::proto::Version;

    fn car(s: &str) -> CarId {
        CarId::new(s).unwrap()
    }

    fn plan(of: &str, tick: u64, x: f64) -> Plan {
        Plan { v: Version, car: car(of), tick, positions: vec![[x, 0.0], [x + 0.1, 0.0]] }
    }

    #[test]
    fn keeps_the_newest_plan_of_each_race_car_and_nothing_else() {
        let mut book = PlanBook::new([car("a"), car("b")]);
        book.now = 5;
        assert!(book.before(&car("a"), 9).is_none());
        assert!(book.offer(&car("a"), plan("a", 5, 1.0)));
        assert!(book.offer(&car("a"), plan("a", 4, 2.0)), "older: accepted but not kept");
        assert_eq!(book.before(&car("a"), 9).unwrap().tick, 5);
        assert_eq!(book.before(&car("a"), 9).unwrap().positions[0][0], 1.0);
        assert!(book.before(&car("a"), 5).is_none(), "only plans made before the tick");
        // The plan of the tick before stays while the next one is already in.
        assert!(book.offer(&car("a"), plan("a", 6, 1.5)));
        assert_eq!(book.before(&car("a"), 6).unwrap().tick, 5);
        assert_eq!(book.before(&car("a"), 7).unwrap().tick, 6);
        book.now = 100;
        for t in 7..20 {
            book.offer(&car("a"), plan("a", t, 0.0));
        }
        assert_eq!(book.cars[&car("a")].len(), KEPT);
        book.now = 5;
        // b's key with a's name in the payload: a lie.
        assert!(!book.offer(&car("b"), plan("a", 6, 3.0)));
        // Not a car of the race.
        assert!(!book.offer(&car("z"), plan("z", 6, 3.0)));
        let mut nan = plan("b", 6, 0.0);
        nan.positions[1][1] = f64::INFINITY;
        assert!(!book.offer(&car("b"), nan));
        let mut long = plan("b", 6, 0.0);
        long.positions = vec![[0.0, 0.0]; MAX_PLAN_LEN + 1];
        assert!(!book.offer(&car("b"), long));
        // From the future: would shut the real plans out.
        assert!(!book.offer(&car("b"), plan("b", 7, 0.0)));
        assert!(book.before(&car("b"), 99).is_none());
        assert_eq!(book.dropped, 5);
    }
}
