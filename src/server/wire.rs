//! The server's side of Zenoh: the router session, its publishers, and the queryables and
//! subscribers whose callbacks turn samples and queries into [`Input`]s for the race loop.
//!
//! Callbacks run on Zenoh's own threads and must never block them: they only filter by key
//! and hand over, with `try_send` on a bounded channel (a flood of commands or queries is
//! dropped and counted, not queued without bound). Presence changes go on their own unbounded
//! channel, because losing one would leave a car held or running forever; only the scenario's
//! cars pass the filter, so it is bounded by what those few tokens do.

use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;

use tokio::sync::mpsc;
use zenoh::pubsub::{Publisher, Subscriber};
use zenoh::query::{Query, Queryable};
use zenoh::sample::{Sample, SampleKind};
use zenoh::Session;

use crate::net::{self, NetError};
use crate::proto::{keys, CarId, Message, RaceId};

/// Commands and queries waiting for the race loop. At 64 cars and 30 Hz that is two seconds
/// of commands: more means the loop is stuck, and dropping is what a real-time system does.
const INPUT_CAPACITY: usize = 4096;

/// Something the network brought, for the race loop.
pub enum Input {
    /// Bytes on `car/<car>/cmd`; the car comes from the key (checked against the payload by
    /// the desk).
    Command {
        car: CarId,
        bytes: Vec<u8>,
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

/// Counted in the callbacks, read at the end.
#[derive(Debug, Default)]
pub struct Dropped {
    /// Inputs dropped because the race loop's queue was full.
    pub overflow: AtomicU64,
    /// Samples and queries on keys of this race that name no car of it.
    pub unknown_car: AtomicU64,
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
    ) -> Result<
        (
            Wire,
            mpsc::Receiver<Input>,
            mpsc::UnboundedReceiver<Presence>,
        ),
        NetError,
    > {
        let (tx, inputs) = mpsc::channel(INPUT_CAPACITY);
        let (ptx, presence) = mpsc::unbounded_channel();
        let dropped = Arc::new(Dropped::default());
        let cars = Arc::new(cars);

        let hand = {
            let (tx, dropped) = (tx.clone(), dropped.clone());
            move |input: Input| {
                if tx.try_send(input).is_err() {
                    dropped.overflow.fetch_add(1, Ordering::Relaxed);
                }
            }
        };

        let key = keys::cmd_all(race);
        let (r, c, h, d) = (race.clone(), cars.clone(), hand.clone(), dropped.clone());
        let commands = session
            .declare_subscriber(&key)
            .callback(
                move |sample: Sample| match known(&r, &c, sample.key_expr().as_str()) {
                    Some(car) => {
                        let bytes = sample.payload().to_bytes();
                        // Size-checked here too, so an oversized payload is not copied into the
                        // queue (the desk's decode would refuse it anyway).
                        if bytes.len() <= crate::proto::Command::MAX_BYTES {
                            h(Input::Command {
                                car,
                                bytes: bytes.into_owned(),
                            });
                        } else {
                            h(Input::Command {
                                car,
                                bytes: Vec::new(),
                            });
                        }
                    }
                    None => {
                        d.unknown_car.fetch_add(1, Ordering::Relaxed);
                    }
                },
            )
            .await
            .map_err(zerr(format!("subscribing to {key}")))?;

        let key = keys::agents_all(race);
        let (r, c, d) = (race.clone(), cars.clone(), dropped.clone());
        let tokens = session
            .liveliness()
            .declare_subscriber(&key)
            .history(true)
            .callback(
                move |sample: Sample| match known(&r, &c, sample.key_expr().as_str()) {
                    Some(car) => {
                        let alive = sample.kind() == SampleKind::Put;
                        let _ = ptx.send(Presence { car, alive });
                    }
                    None => {
                        d.unknown_car.fetch_add(1, Ordering::Relaxed);
                    }
                },
            )
            .await
            .map_err(zerr(format!("subscribing to the liveliness of {key}")))?;

        let mut queryables = Vec::new();
        let key = keys::info(race);
        let h = hand.clone();
        queryables.push(
            session
                .declare_queryable(&key)
                .callback(move |q: Query| h(Input::Info(q)))
                .await
                .map_err(zerr(format!("declaring the queryable {key}")))?,
        );
        let key = keys::standings(race);
        let h = hand.clone();
        queryables.push(
            session
                .declare_queryable(&key)
                .callback(move |q: Query| h(Input::Standings(q)))
                .await
                .map_err(zerr(format!("declaring the queryable {key}")))?,
        );
        let key = keys::join_all(race);
        let (r, h, d) = (race.clone(), hand.clone(), dropped.clone());
        queryables.push(
            session
                .declare_queryable(&key)
                .callback(
                    move |q: Query| match keys::car_of(&r, q.key_expr().as_str()) {
                        // Unknown cars of this race still get an answer (the refusal's reason).
                        Some(car) => h(Input::Join { car, query: q }),
                        None => {
                            d.unknown_car.fetch_add(1, Ordering::Relaxed);
                        }
                    },
                )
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
