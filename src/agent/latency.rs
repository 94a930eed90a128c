//! What an agent knows of its link to the server, and the realtime compensation built on it.
//!
//! Two measurements, no extra message on the wire:
//! - every tick carries the server's clock when it was published (`Tick::sent_ns`): the tick's
//!   *apparent* delay `a = received − sent` (agent clock minus server clock) is the one-way
//!   delay down plus the clocks' offset θ;
//! - a round trip: the agent queries `standings` (a queryable every race has) every
//!   [`PROBE_EVERY`] and times the answer on its own clock.
//!
//! As NTP does, the link is taken to be symmetric: the one-way delay is half the shortest round
//! trip, and θ = min(a) − min(rtt) / 2 (the minima are the samples least queued).
//!
//! In realtime the server steps the world every Ts with the newest command that has arrived
//! (`server::referee`): a command for tick k that reaches the server `lag` after the tick left
//! it drives the steps from k + ⌊lag / Ts⌋ on, and the commands before it drive the car until
//! then. `lag` = this tick's delay down (a − θ) + the solve + the way up (half the median round
//! trip). The [`Predictor`] takes the measured state forward over those ⌊lag / Ts⌋ ticks
//! through the commands already sent, with the controller's own model, before the solve; a
//! command that makes it in the same period (lag < Ts) needs nothing. Lockstep never uses it:
//! there every command drives exactly the step after its tick.

use std::collections::VecDeque;
use std::time::Duration;

use crate::model::{Input, Prediction, State};

/// How often the agent times a round trip to the server.
pub const PROBE_EVERY: Duration = Duration::from_millis(500);
/// Samples kept of each kind: the minima follow a link whose delay changes within a few
/// seconds.
const WINDOW: usize = 32;
/// The most ticks a prediction looks ahead (1 s at the paper's Ts): beyond it the link is no
/// longer something to compensate.
pub const MAX_LAG_TICKS: usize = 30;

/// The link's measurements and estimates.
#[derive(Debug, Clone, Default)]
pub struct Latency {
    /// Apparent delays of the last ticks (ns, agent clock minus server clock: may be < 0).
    apparent: VecDeque<i64>,
    /// The last round trips (s).
    rtt: VecDeque<f64>,
}

/// What [`Latency::estimate`] makes of the samples.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Estimate {
    /// One-way delay (s): half the shortest round trip.
    pub one_way_s: f64,
    /// The median round trip (s).
    pub rtt_s: f64,
    /// The agent's clock minus the server's (s).
    pub offset_s: f64,
}

fn push<T>(q: &mut VecDeque<T>, x: T) {
    if q.len() == WINDOW {
        q.pop_front();
    }
    q.push_back(x);
}

impl Latency {
    /// A tick sent at `sent_ns` (server clock) received at `received_ns` (agent clock): its
    /// apparent delay (ns).
    pub fn tick(&mut self, sent_ns: u64, received_ns: u64) -> i64 {
        let a = received_ns as i64 - sent_ns as i64;
        push(&mut self.apparent, a);
        a
    }

    /// A round trip timed on the agent's clock.
    pub fn round_trip(&mut self, rtt: Duration) {
        push(&mut self.rtt, rtt.as_secs_f64());
    }

    /// The estimates, once there are a tick and a round trip.
    pub fn estimate(&self) -> Option<Estimate> {
        let min_a = *self.apparent.iter().min()? as f64 * 1e-9;
        let mut rtt: Vec<f64> = self.rtt.iter().copied().collect();
        rtt.sort_by(f64::total_cmp);
        let (shortest, median) = (*rtt.first()?, rtt[rtt.len() / 2]);
        Some(Estimate {
            one_way_s: shortest / 2.0,
            rtt_s: median,
            offset_s: min_a - shortest / 2.0,
        })
    }

    /// The ticks by which a command for the tick whose apparent delay was `apparent_ns`, after
    /// a solve of `solve_s`, will miss its own step (0 without estimates yet).
    pub fn lag_ticks(&self, apparent_ns: i64, solve_s: f64, ts: f64) -> usize {
        let Some(e) = self.estimate() else { return 0 };
        let down = (apparent_ns as f64 * 1e-9 - e.offset_s).max(0.0);
        let lag = down + solve_s + e.rtt_s / 2.0;
        ((lag / ts).floor() as usize).min(MAX_LAG_TICKS)
    }
}

/// The car's state predicted forward over the ticks its command will lag, through the
/// commands sent before it, with the controller's model (forward Euler at Ts, as the NMPC's
/// own prediction).
#[derive(Debug, Clone)]
pub struct Predictor {
    model: Prediction,
    /// The last commands sent, oldest first.
    sent: VecDeque<Input>,
}

impl Predictor {
    pub fn new(model: Prediction) -> Self {
        Self { model, sent: VecDeque::new() }
    }

    /// `x`, measured at its tick, `lag` ticks ahead: the newest `lag` commands drive it, the
    /// oldest of them first; `u_prev` stands in for commands before the first one sent.
    pub fn predict(&self, x: &State, lag: usize, u_prev: &Input) -> State {
        let have = self.sent.len().min(lag);
        let pad = std::iter::repeat_n(u_prev, lag - have);
        let mut x = *x;
        for u in pad.chain(self.sent.iter().skip(self.sent.len() - have)) {
            x = self.model.step_for(&x, u, self.model.ts);
        }
        x
    }

    /// Remembers the command just sent.
    pub fn sent(&mut self, u: Input) {
        if self.sent.len() == MAX_LAG_TICKS {
            self.sent.pop_front();
        }
        self.sent.push_back(u);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::{Plant, VehicleParams, PX, PY};

    const MS: u64 = 1_000_000;

    /// A link of 30 ms down and 50 ms up (rtt 80 ms, one way taken as 40 ms), the agent's clock
    /// 2 s ahead: the offset is found up to the asymmetry's half (10 ms), the round trip
    /// exactly, and the lag in ticks from the true down + solve + up.
    #[test]
    fn offsets_and_lags_from_ticks_and_round_trips() {
        let mut l = Latency::default();
        assert_eq!(l.estimate(), None);
        assert_eq!(l.lag_ticks(0, 0.0, 0.033), 0, "no estimate, no lag");
        let (server, ahead) = (1_000_000_000_000u64, 2_000 * MS);
        for k in 0..10u64 {
            let queued = (k % 3) * 4 * MS;
            l.tick(server + k * 33 * MS, server + k * 33 * MS + ahead + 30 * MS + queued);
            l.round_trip(Duration::from_millis(80 + (k % 3) * 4));
        }
        let e = l.estimate().unwrap();
        assert!((e.one_way_s - 0.040).abs() < 1e-9 && (e.rtt_s - 0.084).abs() < 1e-9, "{e:?}");
        assert!((e.offset_s - (2.0 - 0.010)).abs() < 1e-6, "{e:?}");
        // This tick came down in 30 ms (as measured: 40 ms less the offset's error), solves in
        // 5 ms, goes up in 42: 0.077 s lag is 2 periods of 33 ms.
        let a = l.tick(server, server + ahead + 30 * MS);
        assert_eq!(l.lag_ticks(a, 0.005, 0.033), 2);
        // A tick held up 60 ms more on the way down lags four periods.
        let a = l.tick(server, server + ahead + 90 * MS);
        assert_eq!(l.lag_ticks(a, 0.005, 0.033), 4);
        assert_eq!(l.lag_ticks(i64::MAX / 2, 0.0, 0.033), MAX_LAG_TICKS);
    }

    /// A car driven by a weave with its commands applied 3 ticks late, as a realtime server
    /// applies them over a slow link: the prediction over the 3 ticks, through the commands
    /// in flight, lands far nearer the car's true state when its next command applies than
    /// the measured state does.
    #[test]
    fn the_prediction_is_where_the_car_is_when_the_command_applies() {
        let (ts, lag) = (0.033, 3);
        let vehicle = VehicleParams::default();
        let plant = Plant::new(vehicle);
        let mut p = Predictor::new(Prediction::new(vehicle, ts));
        let mut x = [0.0, 0.0, 0.0, 3.0, 0.0, 0.0];
        let u = |i: usize| [0.45, 0.25 * (i as f64 * 0.2).sin()];
        let (mut with, mut without) = (0.0, 0.0);
        for i in 0..120 {
            let predicted = p.predict(&x, lag, &u(0));
            // The truth: the plant driven on by the commands already in flight.
            let mut truth = x;
            for j in 0..lag {
                truth = plant.advance(&truth, &u((i + j).saturating_sub(lag)), ts);
            }
            if i >= 10 {
                with += (predicted[PX] - truth[PX]).hypot(predicted[PY] - truth[PY]);
                without += (x[PX] - truth[PX]).hypot(x[PY] - truth[PY]);
            }
            p.sent(u(i));
            x = plant.advance(&x, &u(i.saturating_sub(lag)), ts);
        }
        assert!(with * 20.0 < without, "predicted {with:.3} m, measured {without:.3} m");
    }
}
