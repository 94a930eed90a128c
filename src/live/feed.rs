//! The Zenoh side of the view: a client session, the race info (asked until the server
//! answers), and subscribers on `tick`, `events`, `standings`, `car/*/plan` and, when the
//! info says a car has a lidar, `car/*/scan`, whose callbacks decode and hand over to the
//! [`Hub`] without waiting (see `hub`).
//!
//! The view publishes nothing and claims no car: the race does not know it is watched.

use std::sync::Arc;
use std::time::{Duration, Instant};

use zenoh::handlers::FifoChannelHandler;
use zenoh::matching::{MatchingListener, MatchingStatus};
use zenoh::pubsub::Subscriber;
use zenoh::query::Querier;
use zenoh::sample::Sample;
use zenoh::Session;

use super::hub::Hub;
use super::{msg, LiveError};
use crate::net::{self, Mode, NetArgs, NetError};
use crate::proto::{
    keys, CarId, Event, LidarInfo, Message, Plan, RaceId, RaceInfo, Standings, Tick,
};

/// How long one `info` or `standings` query waits for its reply.
const QUERY_TIMEOUT: Duration = Duration::from_secs(2);
/// Pause between two `info` queries whose replies were lost.
const RETRY_PAUSE: Duration = Duration::from_millis(100);

/// A connected view: what must stay alive for the callbacks to keep coming.
pub struct Feed {
    session: Session,
    _subscribers: Vec<Subscriber<()>>,
    /// Matches while the server's `info` queryable is there: its end says the server is gone.
    _info: Querier<'static>,
    server: MatchingListener<FifoChannelHandler<MatchingStatus>>,
}

fn zerr(what: String) -> impl FnOnce(zenoh::Error) -> NetError {
    move |source| NetError::Zenoh { what, source }
}

/// Where the view looks for the race, for error messages: its connect endpoints, else its
/// listen endpoints (a server connects to it), else scouting.
pub fn endpoints(net: &NetArgs) -> String {
    match (&net.connect[..], &net.listen[..]) {
        ([], []) => "the routers scouting finds".to_owned(),
        ([], listen) => format!("{} (listening)", listen.join(", ")),
        (connect, _) => connect.join(", "),
    }
}

/// Opens the view's session (client mode unless `--mode` says otherwise), retrying until
/// `deadline` while the router is not up.
pub async fn open(race: &RaceId, net: &NetArgs, deadline: Instant) -> Result<Session, LiveError> {
    let config = net.config(Mode::Client)?;
    net::open_with_retry(config, deadline)
        .await
        .map_err(|source| LiveError::Open { race: race.clone(), source })
}

/// Waits on `session` for race `race`'s info until `deadline`, hands it to `hub`, and
/// subscribes to the race's streams.
pub async fn connect(
    session: Session,
    race: &RaceId,
    net: &NetArgs,
    deadline: Instant,
    hub: Arc<Hub>,
) -> Result<Feed, LiveError> {
    let no_race =
        |last: String| LiveError::NoRace { race: race.clone(), endpoints: endpoints(net), last };

    let key = keys::info(race);
    let querier = session
        .declare_querier(key.clone())
        .await
        .map_err(zerr(format!("declaring a querier on {key}")))?;
    let server = querier
        .matching_listener()
        .await
        .map_err(zerr(format!("declaring a matching listener on {key}")))?;
    let status = querier
        .matching_status()
        .await
        .map_err(zerr(format!("reading the matching status of {key}")))?;
    let left = deadline.saturating_duration_since(Instant::now());
    let what = format!("waiting for the server's queryable {key}");
    net::until_matching(&server, status.matching(), what, left)
        .await
        .map_err(|e| no_race(e.to_string()))?;
    // Subscribed before the info is asked for: its reply comes back over the link the
    // declarations went out on, so once the info is here (and on the page), so is every
    // message of the race from then on.
    let subscribers = vec![
        subscribe::<Tick>(&session, keys::tick(race), hub.clone(), |hub, t| hub.tick(t)).await?,
        subscribe::<Plan>(&session, keys::plan_all(race), hub.clone(), |hub, p| hub.plan(p))
            .await?,
        subscribe::<Standings>(&session, keys::standings(race), hub.clone(), standings).await?,
        subscribe::<Event>(&session, keys::events(race), hub.clone(), event).await?,
    ];
    let info = race_info(&session, race, &key, deadline).await.map_err(|e| match e {
        e @ (NetError::Decode { .. } | NetError::Reply { .. }) => LiveError::Net(e),
        e => no_race(e.to_string()),
    })?;
    if &info.race != race {
        return Err(LiveError::Protocol(format!(
            "the server on {key} answered for race {}",
            info.race
        )));
    }
    let page_info = msg::info(&info)
        .map_err(|e| LiveError::Protocol(format!("the race's track does not build: {e}")))?;
    let lidars: Vec<(CarId, LidarInfo)> =
        info.cars.iter().filter_map(|c| Some((c.id.clone(), c.lidar?))).collect();
    let any_lidar = !lidars.is_empty();
    hub.set_info(page_info, info.cars.iter().map(|c| c.id.clone()).collect(), lidars);
    // After the info, so that the hub knows the lidars of the first scans.
    let mut subscribers = subscribers;
    if any_lidar {
        subscribers.push(subscribe_scans(&session, race, hub.clone()).await?);
    }

    // Standings of the race so far, for a view started mid-race (or after its end).
    match net::query_json::<Standings>(&session, &keys::standings(race), QUERY_TIMEOUT).await {
        Ok(s) => standings(&hub, s),
        Err(e) => tracing::debug!(error = %e, "no standings yet"),
    }
    Ok(Feed { session, _subscribers: subscribers, _info: querier, server })
}

fn standings(hub: &Hub, s: Standings) {
    hub.standings(msg::standings(&s));
    if let Some(why) = msg::standings_over(&s) {
        hub.end(Some(s.t), &why);
    }
}

fn event(hub: &Hub, e: Event) {
    hub.event(msg::event(&e));
    if let Some(reason) = msg::race_over_reason(&e) {
        hub.end(Some(e.t), &reason);
    }
}

/// A subscriber whose callback decodes each sample as a `T` and hands it to `f`; samples that
/// do not decode are logged and dropped.
async fn subscribe<T: Message + 'static>(
    session: &Session,
    key: String,
    hub: Arc<Hub>,
    f: fn(&Hub, T),
) -> Result<Subscriber<()>, LiveError> {
    let what = format!("subscribing to {key}");
    let sub = session
        .declare_subscriber(key)
        .callback(move |sample: Sample| match net::decode_sample::<T>(&sample) {
            Ok(m) => f(&hub, m),
            Err(e) => tracing::debug!(key = %sample.key_expr(), error = %e, "dropped a sample"),
        })
        .await
        .map_err(zerr(what))?;
    Ok(sub)
}

/// `car/*/scan`, for a race with lidar cars: binary, not a JSON [`Message`], so its own
/// callback, which learns the car from the key and hands the bytes to the hub.
async fn subscribe_scans(
    session: &Session,
    race: &RaceId,
    hub: Arc<Hub>,
) -> Result<Subscriber<()>, LiveError> {
    let key = keys::scan_all(race);
    let what = format!("subscribing to {key}");
    let race = race.clone();
    let sub = session
        .declare_subscriber(key)
        .callback(move |sample: Sample| {
            let car = keys::car_of(&race, sample.key_expr().as_str());
            hub.scan(car, &sample.payload().to_bytes());
        })
        .await
        .map_err(zerr(what))?;
    Ok(sub)
}

/// The race info, asked again while replies are lost, until `deadline`.
async fn race_info(
    session: &Session,
    race: &RaceId,
    key: &str,
    deadline: Instant,
) -> Result<RaceInfo, NetError> {
    loop {
        let left = deadline.saturating_duration_since(Instant::now());
        let timeout = QUERY_TIMEOUT.min(left).max(Duration::from_millis(100));
        match net::query_json::<RaceInfo>(session, key, timeout).await {
            Ok(info) => return Ok(info),
            Err(
                e
                @ (NetError::Decode { .. } | NetError::Reply { .. } | NetError::TwoAnswers { .. }),
            ) => return Err(e),
            Err(e) if Instant::now() + RETRY_PAUSE >= deadline => return Err(e),
            Err(e) => {
                tracing::debug!(race = %race, error = %e, "no race info yet, asking again");
                tokio::time::sleep(RETRY_PAUSE).await;
            }
        }
    }
}

impl Feed {
    /// Resolves when the server's `info` queryable is gone: the server stopped or is
    /// unreachable.
    pub async fn server_gone(&self) {
        loop {
            match self.server.recv_async().await {
                Ok(s) if s.matching() => continue,
                _ => return,
            }
        }
    }

    pub async fn close(self) {
        if let Err(e) = self.session.close().await {
            tracing::debug!(error = %e, "closing the view's session");
        }
    }
}
