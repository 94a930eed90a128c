//! Getting into a race: the race info (asked again until the server answers), the track built
//! from it, and the claim of each car.

use std::time::{Duration, Instant};

use zenoh::Session;

use super::AgentError;
use crate::net::{self, NetError};
use crate::proto::{
    keys, CarId, JoinOutcome, JoinReply, JoinRequest, RaceId, RaceInfo, Version,
    REFUSED_RATE_LIMITED, REFUSED_TAKEN,
};

/// How long one `info` or `join` query waits for its reply. Loopback answers in about a
/// millisecond; the slack is for a server still busy loading its scenario.
const QUERY_TIMEOUT: Duration = Duration::from_secs(2);
/// Pause between two `info` queries while the server's queryable is not up yet.
const RETRY_PAUSE: Duration = Duration::from_millis(100);

/// Waits until a queryable on `key` is known to this session (a querier's matching status:
/// Zenoh's own signal, no polling), or `deadline`.
pub async fn wait_for_queryable(
    session: &Session,
    key: &str,
    deadline: Instant,
) -> Result<(), NetError> {
    let zerr = |what: String| move |source| NetError::Zenoh { what, source };
    let querier = session
        .declare_querier(key)
        .await
        .map_err(zerr(format!("declaring a querier on {key}")))?;
    let listener = querier
        .matching_listener()
        .await
        .map_err(zerr(format!("declaring a matching listener on {key}")))?;
    let status = querier
        .matching_status()
        .await
        .map_err(zerr(format!("reading the matching status of {key}")))?;
    let what = format!("waiting for the server's queryable {key}");
    let left = deadline.saturating_duration_since(Instant::now());
    net::until_matching(&listener, status.matching(), what, left).await
}

/// The race info, once the server's `info` queryable is there (a session can be open, the
/// router up, before the server has declared its queryables). Asked again if a reply is
/// lost, until `deadline`.
pub async fn race_info(
    session: &Session,
    race: &RaceId,
    deadline: Instant,
) -> Result<RaceInfo, AgentError> {
    let key = keys::info(race);
    wait_for_queryable(session, &key, deadline)
        .await
        .map_err(|e| AgentError::NoServer { race: race.clone(), last: e.to_string() })?;
    loop {
        let left = deadline.saturating_duration_since(Instant::now());
        let timeout = QUERY_TIMEOUT.min(left).max(Duration::from_millis(100));
        match net::query_json::<RaceInfo>(session, &key, timeout).await {
            Ok(info) if &info.race == race => return Ok(info),
            Ok(info) => {
                return Err(AgentError::Protocol(format!(
                    "the server on {key} answered for race {:?}, not {race:?}",
                    info.race.as_str()
                )))
            }
            // A reply that does not decode will not decode next time either, and a rogue
            // queryable that answers beside the server will answer next time too.
            Err(e @ (NetError::Decode { .. } | NetError::TwoAnswers { .. })) => {
                return Err(e.into())
            }
            Err(e) => {
                if Instant::now() + RETRY_PAUSE >= deadline {
                    return Err(AgentError::NoServer { race: race.clone(), last: e.to_string() });
                }
                tracing::debug!(error = %e, "no race info yet, asking again");
                tokio::time::sleep(RETRY_PAUSE).await;
            }
        }
    }
}

/// Claims `car`: the session key to sign every command with, or the server's reason.
pub async fn claim(
    session: &Session,
    race: &RaceId,
    car: &CarId,
    credential: Option<&str>,
) -> Result<String, AgentError> {
    let request = JoinRequest {
        v: Version,
        car: car.clone(),
        credential: credential.unwrap_or_default().to_string(),
        agent: format!("pitwall {}", env!("CARGO_PKG_VERSION")),
    };
    let key = keys::join(race, car);
    let reply: JoinReply = net::query_json_with(session, &key, &request, QUERY_TIMEOUT).await?;
    if &reply.car != car {
        return Err(AgentError::Protocol(format!(
            "asked to join car {car}, the server answered about car {}",
            reply.car
        )));
    }
    match reply.outcome {
        JoinOutcome::Accepted { session_key } => Ok(session_key),
        JoinOutcome::Refused { reason } => Err(AgentError::Refused { car: car.clone(), reason }),
    }
}

/// [`claim`], asked again every [`RETRY_PAUSE`] while the server says the car is taken, or
/// that its budget of wrong credentials is spent, until `until`: an agent restarted after a
/// crash or a hang comes back while the server still sees its predecessor (a hung agent's
/// token only goes when its lease expires), and a guesser may have spent the budget just
/// before the agent asks (the server then refuses unread; the refusal names the wait). Any
/// other refusal, or the car still refused at `until`, is final.
pub async fn claim_retrying(
    session: &Session,
    race: &RaceId,
    car: &CarId,
    credential: Option<&str>,
    until: Instant,
) -> Result<String, AgentError> {
    loop {
        match claim(session, race, car, credential).await {
            Err(AgentError::Refused { reason, .. })
                if (reason.contains(REFUSED_TAKEN) || reason.contains(REFUSED_RATE_LIMITED))
                    && Instant::now() + RETRY_PAUSE < until =>
            {
                tracing::debug!(car = %car, %reason, "join refused for now; asking again");
                tokio::time::sleep(RETRY_PAUSE).await;
            }
            other => return other,
        }
    }
}
