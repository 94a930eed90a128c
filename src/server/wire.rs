//! The server's side of Zenoh: the router session, its publishers, and the queryables and
//! subscribers whose callbacks turn samples and queries into [`Input`]s for the race loop.
//!
//! Callbacks run on Zenoh's own threads and must never block them: they only filter by key
//! and hand over, with `try_send` on a bounded channel. Admission is per car: each car may
//! have at most [`PER_CAR_QUEUE`] commands waiting for the loop, and all queries together
//! [`QUERY_QUEUE`]; the channel holds exactly what admission allows, so a flood on one car's
//! key (or of queries) is dropped and counted against that car (or as `overflow`) and can
//! never crowd another car's commands out of the queue. Nor can it crowd out the car's own
//! agent: past a full queue, a command whose proof verifies under the car's session key, for
//! a tick newer than any let in that way before, still gets one of [`PROVEN_HEADROOM`] more
//! places (a flood of forgeries fails the proof, and a flood of replays is never newer). Only
//! a flooded car pays for that check, one decode and one MAC per message past its full queue.
//! A payload larger than a command may be is not copied: only its size goes to the loop, to
//! be counted and logged there.
//! Presence changes go on their own unbounded channel, because losing one would leave a car
//! held or running forever; only the scenario's cars pass the filter, so it is bounded by
//! what those few tokens do.

use std::sync::atomic::{AtomicU64, AtomicUsize, Ordering};
use std::sync::{Arc, RwLock};

use tokio::sync::mpsc;
use zenoh::pubsub::{Publisher, Subscriber};
use zenoh::query::{Query, Queryable};
use zenoh::sample::{Sample, SampleKind};
use zenoh::Session;

use crate::net::{self, NetError};
use crate::proto::{decode, keys, proof, CarId, Command, Message, RaceId};

/// Commands of one car waiting for the race loop. A well-behaved agent has one or two in
/// flight (lockstep: one per tick, plus a repeat after a republished tick); 64 is seconds of
/// realtime commands at 30 Hz, so more means a flood or a stuck loop, and dropping is what a
/// real-time system does.
pub const PER_CAR_QUEUE: usize = 64;
/// `info`, `standings` and `join` queries waiting for the race loop, all together.
pub const QUERY_QUEUE: usize = 256;
/// Places past a car's full queue for its agent's own commands (see the module
/// documentation): a tick's answer and a few more while the loop works through a flood.
pub const PROVEN_HEADROOM: usize = 8;

/// What arrived on a car's command key.
pub enum Payload {
    Bytes(Vec<u8>),
    /// More than [`crate::proto::Command::MAX_BYTES`]: only the size is passed on.
    TooLarge(usize),
}

/// Something the network brought, for the race loop.
pub enum Input {
    /// A sample on `car/<car>/cmd`; `car` is the index of the car of the key (checked against
    /// the payload by the desk).
    Command {
        car: usize,
        payload: Payload,
    },
    Info(Query),
    Join {
        car: CarId,
        query: Query,
    },
    Standings(Query),
}

/// An agent's token appeared or disappeared.
pub struct Presence {
    pub car: CarId,
    pub alive: bool,
}

/// One car's admission to the loop's queue.
#[derive(Debug, Default)]
pub struct Gate {
    queued: AtomicUsize,
    /// Commands dropped because the car already had [`PER_CAR_QUEUE`] waiting (and were not
    /// its agent's own new ones).
    pub overflow: AtomicU64,
    /// The session key of the car's claim, set by the loop at each accepted join.
    key: RwLock<Option<String>>,
    /// One more than the newest tick let in past the full queue (0: none yet).
    proven_after: AtomicU64,
}

impl Gate {
    /// The loop accepted a join for the car: its commands are proven under `key` from now on.
    pub fn claimed(&self, key: &str) {
        *self.key.write().unwrap_or_else(|p| p.into_inner()) = Some(key.to_owned());
        self.proven_after.store(0, Ordering::Release);
    }

    /// Whether `bytes`, arriving while the car's queue is full, are a command of the car's
    /// agent for a tick newer than any let in this way before (and mark that tick).
    fn proven_new(&self, race: &RaceId, bytes: &[u8]) -> bool {
        let Ok(cmd) = decode::<Command>(bytes) else {
            return false;
        };
        let key = self.key.read().unwrap_or_else(|p| p.into_inner());
        let Some(key) = key.as_deref() else {
            return false;
        };
        let next = cmd.tick.saturating_add(1);
        proof::verifies(key, race, &cmd)
            && self.proven_after.fetch_max(next, Ordering::AcqRel) < next
    }
}

/// Counted in the callbacks, read by the loop and at the end.
#[derive(Debug, Default)]
pub struct Dropped {
    /// Queries dropped because [`QUERY_QUEUE`] were waiting.
    pub overflow: AtomicU64,
    /// Samples and queries on keys of this race that name no car of it.
    pub unknown_car: AtomicU64,
    /// Per car, in starting order.
    pub cars: Vec<Gate>,
    queries: AtomicUsize,
}

impl Dropped {
    /// Takes one place in `queued` if fewer than `limit` are taken.
    fn admit(queued: &AtomicUsize, limit: usize) -> bool {
        queued
            .fetch_update(Ordering::AcqRel, Ordering::Acquire, |n| (n < limit).then_some(n + 1))
            .is_ok()
    }

    /// The loop took `input` off the queue: its place is free again.
    pub fn release(&self, input: &Input) {
        let queued = match input {
            Input::Command { car, .. } => &self.cars[*car].queued,
            _ => &self.queries,
        };
        queued.fetch_sub(1, Ordering::AcqRel);
    }
}

/// The declared Zenoh entities: alive as long as this value.
pub struct Wire {
    pub session: Session,
    pub tick: Publisher<'static>,
    pub events: Publisher<'static>,
    pub standings: Publisher<'static>,
    /// `car/<car>/scan`, per car in starting order, for the cars that carry a lidar.
    pub scans: Vec<Option<Publisher<'static>>>,
    pub dropped: Arc<Dropped>,
    _subscribers: (Subscriber<()>, Subscriber<()>),
    _queryables: Vec<Queryable<()>>,
}

fn zerr(what: String) -> impl FnOnce(zenoh::Error) -> NetError {
    move |source| NetError::Zenoh { what, source }
}

/// The car of a per-car key, if it is one of `cars`.
fn known(race: &RaceId, cars: &[CarId], key: &str) -> Option<CarId> {
    keys::car_of(race, key).filter(|c| cars.contains(c))
}

impl Wire {
    /// Declares everything on `session`. Subscribers and queryables first, publishers last:
    /// by the time an agent can see the server, it can already be heard.
    pub async fn declare(
        session: Session,
        race: &RaceId,
        (cars, lidars): (Vec<CarId>, &[bool]),
    ) -> Result<(Wire, mpsc::Receiver<Input>, mpsc::UnboundedReceiver<Presence>), NetError> {
        // Exactly what admission lets in: `try_send` cannot fail while the loop runs.
        let (tx, inputs) =
            mpsc::channel(cars.len() * (PER_CAR_QUEUE + PROVEN_HEADROOM) + QUERY_QUEUE);
        let (ptx, presence) = mpsc::unbounded_channel();
        let dropped = Arc::new(Dropped {
            cars: cars.iter().map(|_| Gate::default()).collect(),
            ..Dropped::default()
        });
        let cars = Arc::new(cars);

        let query = {
            let (tx, dropped) = (tx.clone(), dropped.clone());
            move |input: Input| {
                if !Dropped::admit(&dropped.queries, QUERY_QUEUE) {
                    dropped.overflow.fetch_add(1, Ordering::Relaxed);
                } else if tx.try_send(input).is_err() {
                    dropped.queries.fetch_sub(1, Ordering::AcqRel);
                    dropped.overflow.fetch_add(1, Ordering::Relaxed);
                }
            }
        };

        let key = keys::cmd_all(race);
        let (r, c, d) = (race.clone(), cars.clone(), dropped.clone());
        let commands = session
            .declare_subscriber(&key)
            .callback(move |sample: Sample| {
                let Some(i) = keys::car_of(&r, sample.key_expr().as_str())
                    .and_then(|car| c.iter().position(|k| *k == car))
                else {
                    d.unknown_car.fetch_add(1, Ordering::Relaxed);
                    return;
                };
                let gate = &d.cars[i];
                let len = sample.payload().len();
                let admitted = Dropped::admit(&gate.queued, PER_CAR_QUEUE)
                    || len <= Command::MAX_BYTES
                        && gate.proven_new(&r, &sample.payload().to_bytes())
                        && Dropped::admit(&gate.queued, PER_CAR_QUEUE + PROVEN_HEADROOM);
                if !admitted {
                    gate.overflow.fetch_add(1, Ordering::Relaxed);
                    return;
                }
                // Size-checked before the copy, so an oversized payload is never copied.
                let payload = if len > Command::MAX_BYTES {
                    Payload::TooLarge(len)
                } else {
                    Payload::Bytes(sample.payload().to_bytes().into_owned())
                };
                if tx.try_send(Input::Command { car: i, payload }).is_err() {
                    gate.queued.fetch_sub(1, Ordering::AcqRel);
                    gate.overflow.fetch_add(1, Ordering::Relaxed);
                }
            })
            .await
            .map_err(zerr(format!("subscribing to {key}")))?;

        let key = keys::agents_all(race);
        let (r, c, d) = (race.clone(), cars.clone(), dropped.clone());
        let tokens = session
            .liveliness()
            .declare_subscriber(&key)
            .history(true)
            .callback(move |sample: Sample| match known(&r, &c, sample.key_expr().as_str()) {
                Some(car) => {
                    let alive = sample.kind() == SampleKind::Put;
                    let _ = ptx.send(Presence { car, alive });
                }
                None => {
                    d.unknown_car.fetch_add(1, Ordering::Relaxed);
                }
            })
            .await
            .map_err(zerr(format!("subscribing to the liveliness of {key}")))?;

        let mut queryables = Vec::new();
        let key = keys::info(race);
        let h = query.clone();
        queryables.push(
            session
                .declare_queryable(&key)
                .callback(move |q: Query| h(Input::Info(q)))
                .await
                .map_err(zerr(format!("declaring the queryable {key}")))?,
        );
        let key = keys::standings(race);
        let h = query.clone();
        queryables.push(
            session
                .declare_queryable(&key)
                .callback(move |q: Query| h(Input::Standings(q)))
                .await
                .map_err(zerr(format!("declaring the queryable {key}")))?,
        );
        let key = keys::join_all(race);
        let (r, h, d) = (race.clone(), query, dropped.clone());
        queryables.push(
            session
                .declare_queryable(&key)
                .callback(move |q: Query| match keys::car_of(&r, q.key_expr().as_str()) {
                    // Unknown cars of this race still get an answer (the refusal's reason).
                    Some(car) => h(Input::Join { car, query: q }),
                    None => {
                        d.unknown_car.fetch_add(1, Ordering::Relaxed);
                    }
                })
                .await
                .map_err(zerr(format!("declaring the queryable {key}")))?,
        );

        let tick = net::control_publisher(&session, keys::tick(race)).await?;
        let events = net::events_publisher(&session, keys::events(race)).await?;
        let standings = net::events_publisher(&session, keys::standings(race)).await?;
        let mut scans = Vec::new();
        for (car, &lidar) in cars.iter().zip(lidars) {
            scans.push(match lidar {
                true => Some(net::scan_publisher(&session, keys::scan(race, car)).await?),
                false => None,
            });
        }
        let wire = Wire {
            session,
            tick,
            events,
            standings,
            scans,
            dropped,
            _subscribers: (commands, tokens),
            _queryables: queryables,
        };
        Ok((wire, inputs, presence))
    }

    /// Publishes, logging rather than failing: a publication that cannot be sent (the
    /// session closing under us) must not take the race and its results down with it.
    pub async fn put<T: Message>(&self, publisher: &Publisher<'_>, msg: &T) {
        if let Err(e) = net::put_json(publisher, msg).await {
            tracing::warn!(error = %e, "publication failed");
        }
    }

    /// Publishes car `i`'s scan, if it has a lidar, logging a failure as [`Wire::put`] does.
    pub async fn put_scan(&self, i: usize, scan: &crate::proto::Scan) {
        let Some(publisher) = self.scans.get(i).and_then(Option::as_ref) else { return };
        if let Err(e) = net::put_scan(publisher, scan).await {
            tracing::warn!(error = %e, "publication failed");
        }
    }

    /// Replies to a query, logging a failure (the querier may be gone already).
    pub async fn reply<T: Message>(&self, query: &Query, msg: &T) {
        if let Err(e) = net::reply_json(query, msg).await {
            tracing::debug!(error = %e, "reply failed");
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::proto::{encode, SolveStats, SolveStatus, Version};

    fn command(race: &RaceId, tick: u64, key: &str) -> Vec<u8> {
        let stats = SolveStats {
            status: SolveStatus::Converged,
            solve_ms: 1.0,
            inner_iterations: 0,
            outer_iterations: 0,
        };
        let car = CarId::new("a").unwrap();
        let mut c = Command { v: Version, car, tick, input: [0.5, 0.0], stats, proof: "".into() };
        proof::seal(&mut c, key, race);
        encode(&c)
    }

    #[test]
    fn past_a_full_queue_only_the_agent_s_new_commands_pass() {
        let (race, gate) = (RaceId::new("r").unwrap(), Gate::default());
        assert!(!gate.proven_new(&race, &command(&race, 3, "k1")), "no claim yet");
        gate.claimed("k1");
        assert!(!gate.proven_new(&race, &command(&race, 3, "guess")), "a forgery");
        assert!(!gate.proven_new(&race, b"{not a command"));
        assert!(gate.proven_new(&race, &command(&race, 3, "k1")));
        assert!(!gate.proven_new(&race, &command(&race, 3, "k1")), "a replay of tick 3");
        assert!(!gate.proven_new(&race, &command(&race, 2, "k1")), "an older tick");
        assert!(gate.proven_new(&race, &command(&race, 4, "k1")));
        // A takeover's key: the old one proves nothing, and the ticks start over.
        gate.claimed("k2");
        assert!(!gate.proven_new(&race, &command(&race, 5, "k1")));
        assert!(gate.proven_new(&race, &command(&race, 0, "k2")));
    }
}
