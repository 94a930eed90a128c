//! What the race loop does with each input from the network: commands to the desk (with the
//! sign of life they give and the rate-limited warning when they are dropped), `info` and
//! `standings` answered, joins decided by the roster, presence changes noted.

use std::sync::atomic::Ordering;
use std::time::Instant;

use super::publish;
use super::referee::Referee;
use super::roster::{Phase, Refused};
use super::wire::{Input, Payload, Presence};
use crate::net;
use crate::proto::{CarId, JoinOutcome, JoinReply, JoinRequest, Version};
use crate::sim::RaceStatus;

impl Referee<'_> {
    pub(super) async fn input(&mut self, input: Input) {
        match input {
            Input::Command { car: i, payload } => self.command(i, payload),
            Input::Info(q) => {
                let info = publish::race_info(&self.race, self.scenario, &self.csv, &self.roster);
                self.wire.reply(&q, &info).await;
            }
            Input::Standings(q) => {
                let s = publish::standings(self.session.world());
                self.wire.reply(&q, &s).await;
            }
            Input::Join { car, query } => {
                let outcome = match net::decode_query::<JoinRequest>(&query) {
                    Err(e) => Err(Refused::from(format!("the join request does not decode: {e}"))),
                    Ok(req) => {
                        let running = self.roster.index(&car).is_none_or(|i| {
                            self.session.observations().cars[i].status == RaceStatus::Running
                        });
                        self.roster.join(&car, &req, self.phase, running, Instant::now())
                    }
                };
                let outcome = match outcome {
                    Ok(session_key) => {
                        tracing::info!(car = %car, "join accepted");
                        if let Some(i) = self.roster.index(&car) {
                            self.wire.dropped.cars[i].claimed(&session_key);
                        }
                        JoinOutcome::Accepted { session_key }
                    }
                    Err(refused) => {
                        self.join_refused(&car, &refused);
                        JoinOutcome::Refused { reason: refused.reason }
                    }
                };
                self.wire.reply(&query, &JoinReply { v: Version, car, outcome }).await;
            }
        }
    }

    /// A sample on car `i`'s command key: to the desk (whose proof check records the sign of
    /// life, see `roster`); a rate-limited warning if it is dropped.
    fn command(&mut self, i: usize, payload: Payload) {
        let car = self.ids[i].clone();
        let current = self.session.observations().tick;
        let now = Instant::now();
        let outcome = match payload {
            Payload::TooLarge(len) => Err(self.desk.too_large(i, &car, len)),
            Payload::Bytes(bytes) => {
                self.desk.receive(i, &car, &bytes, &mut self.roster, current, now)
            }
        };
        let overflow = self.wire.dropped.cars[i].overflow.load(Ordering::Relaxed);
        let flooded = overflow - std::mem::replace(&mut self.overflow_seen[i], overflow);
        // Stale ticks are routine (a late realtime answer, a command sent twice after a
        // republished tick): debug only. Every other drop is worth a line, one per car per
        // second with the count of the rest; the exact counts are in wire.json.
        let (dropped, what) = match outcome {
            Ok(()) => (0, None),
            Err((kind, why)) if kind == "wrong_tick" => {
                tracing::debug!(car = %car, kind, "dropping a command: {why}");
                (0, None)
            }
            Err((kind, why)) => (1, Some(format!("{kind}: {why}"))),
        };
        if dropped + flooded == 0 {
            return;
        }
        let what = what.unwrap_or_else(|| format!("overflow: {flooded} while its queue was full"));
        if let Some(more) = self.warnings.note(i, dropped + flooded, now) {
            tracing::warn!(
                "car {car}: dropping commands ({what}); {more} more dropped since the last \
                 warning (counts by kind in wire.json)"
            );
        }
    }

    /// A refused join: counted against the car in `wire.json` (`join_rate_limited` if it was
    /// refused unread, else `join_refused`) and warned of at the rate limit (a join for a car
    /// the race does not have is only logged: it has no count to go to).
    fn join_refused(&mut self, car: &CarId, refused: &Refused) {
        let reason = &refused.reason;
        let Some(i) = self.roster.index(car) else {
            tracing::info!(car = %car, %reason, "join refused");
            return;
        };
        let count = self.desk.join_refused(i, refused.rate_limited);
        if let Some(more) = self.join_warnings.note(i, 1, Instant::now()) {
            tracing::warn!(
                "car {car}: join refused ({reason}); {more} more refused since the last warning \
                 ({count} in wire.json)"
            );
        }
    }

    pub(super) fn arrived_or_left(&mut self, p: Presence) {
        let Some(i) = self.roster.index(&p.car) else {
            return;
        };
        if self.roster.presence(i, p.alive, Instant::now()) {
            tracing::info!(car = %p.car, alive = p.alive, "agent presence changed");
            if p.alive && self.phase == Phase::Racing {
                self.republish = true;
            }
            // One line when a racing car's agent goes: operators (and the fault tests) see
            // the hold start, as they see the retirement that may follow it.
            let running = self.session.observations().cars[i].status == RaceStatus::Running;
            if !p.alive && self.phase == Phase::Racing && running && self.roster.is_taken(i) {
                let grace = self.opts.lost_grace.as_secs_f64();
                tracing::warn!(
                    "car {}: its agent's token is gone: held, and retired {grace} s after its \
                     last sign of life unless an agent comes back",
                    p.car
                );
            }
        }
    }
}
