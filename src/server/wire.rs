//! The server's side of Zenoh: the router session, its publishers, and the queryables and
//! subscribers whose callbacks turn samples and queries into [`Input`]s for the race loop.
//!
//! Callbacks run on Zenoh's own threads and must never block them: they only filter by key
//! and hand over, with `try_send` on a bounded channel. Admission is per car: each car may
//! have at most [`PER_CAR_QUEUE`] commands waiting for the loop, and all queries together
//! [`QUERY_QUEUE`]; the channel holds exactly what admission allows, so a flood on one car's
//! key (or of queries) is dropped and counted against that car (or as `overflow`) and can
//! never crowd another car's commands out of the queue. A payload larger than a command may
//! be is not copied: only its size goes to the loop, to be counted and logged there.
//! Presence changes go on their own unbounded channel, because losing one would leave a car
//! held or running forever; only the scenario's cars pass the filter, so it is bounded by
//! what those few tokens do.

use std::sync::atomic::{AtomicU64, AtomicUsize, Ordering};
use std::sync::Arc;

use tokio::sync::mpsc;
use zenoh::pubsub::{Publisher, Subscriber};
use zenoh::query::{Query, Queryable};
use zenoh::sample::{Sample, SampleKind};
use zenoh::Session;

use crate::net::{self, NetError};
use crate::proto::{keys, CarId, Message, RaceId};

/// Commands of one car waiting for the race loop. A well-behaved agent has one or two in
/// flight (lockstep: one per tick, plus a repeat after a republished tick); 64 is seconds of
/// realtime commands at 30 Hz, so more means a flood or a stuck loop, and dropping is what a
/// real-time system does.
pub const PER_CAR_QUEUE: usize = 64;
/// `info`, `standings` and `join` queries waiting for the race loop, all together.
pub const QUERY_QUEUE: usize = 256;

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
    /// Commands dropped because the car already had [`PER_CAR_QUEUE`] waiting.
    pub overflow: AtomicU64,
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
        cars: Vec<CarId>,
    ) -> Result<(Wire, mpsc::Receiver<Input>, mpsc::UnboundedReceiver<Presence>), NetError> {
        // Exactly what admission lets in: `try_send` cannot fail while the loop runs.
        let (tx, inputs) = mpsc::channel(cars.len() * PER_CAR_QUEUE + QUERY_QUEUE);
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
                if !Dropped::admit(&gate.queued, PER_CAR_QUEUE) {
                    gate.overflow.fetch_add(1, Ordering::Relaxed);
                    return;
                }
                // Size-checked before the copy, so an oversized payload is never copied.
                let len = sample.payload().len();
                let payload = if len > crate::proto::Command::MAX_BYTES {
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
        let wire = Wire {
            session,
            tick,
            events,
            standings,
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

    /// Replies to a query, logging a failure (the querier may be gone already).
    pub async fn reply<T: Message>(&self, query: &Query, msg: &T) {
        if let Err(e) = net::reply_json(query, msg).await {
            tracing::debug!(error = %e, "reply failed");
        }
    }
}
