//! Who drives which car: claims (`join/<car>`), presence (liveliness tokens `agents/<car>`),
//! and the hold a car is in when its agent's token disappears. Pure: the caller passes the
//! time and the car's race status, so every rule here is a unit test.
//!
//! The hold counts from the agent's last sign of life, not from the moment its token is seen
//! to go: a killed agent's token goes within milliseconds, but a hung (SIGSTOPped) one's only
//! when the Zenoh lease expires, and counting the grace from there would stall a lockstep race
//! for lease + grace. Signs of life are the accepted join, the token appearing, and every
//! command carrying the car's session key (see [`Roster::heard`]); the race start resets them,
//! since agents send nothing while the grid fills. The bound on a stall is then the grace,
//! provided the grace is at least the lease (else the lease: the token is all that says an
//! agent is gone).

use std::collections::hash_map::RandomState;
use std::hash::BuildHasher;
use std::time::{Duration, Instant};

use crate::proto::{CarId, JoinRequest, RaceId, REFUSED_TAKEN};
use crate::scenario::Scenario;

/// One car's seat.
#[derive(Debug)]
struct Seat {
    car: CarId,
    /// The scenario's credential for the car, if it has one.
    credential: Option<String>,
    /// The session key of the accepted join: every command must carry it as its proof.
    claim: Option<String>,
    /// The agent's liveliness token is alive.
    present: bool,
    /// When the car's agent was last heard from, for a claimed car whose token was once alive
    /// and is gone: the start of the hold.
    lost_at: Option<Instant>,
    /// The agent's last sign of life (see the module documentation).
    heard: Option<Instant>,
}

/// Where the race is, for the join rules.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Phase {
    /// Before the first tick: cars are being claimed.
    Gathering,
    Racing,
    Over,
}

/// Every car's seat, in starting order (the session's car indices).
#[derive(Debug)]
pub struct Roster {
    race: RaceId,
    seats: Vec<Seat>,
    /// Seeded from the OS once per server: session keys no other process can predict.
    keys: RandomState,
    issued: u64,
}

impl Roster {
    pub fn new(race: RaceId, cars: Vec<(CarId, Option<String>)>) -> Self {
        let seats = cars
            .into_iter()
            .map(|(car, credential)| Seat {
                car,
                credential,
                claim: None,
                present: false,
                lost_at: None,
                heard: None,
            })
            .collect();
        Self { race, seats, keys: RandomState::new(), issued: 0 }
    }

    /// The roster of a scenario's cars. Car ids were checked by the scenario with the wire's
    /// grammar, so a failure here is a bug the caller reports.
    pub fn of(race: RaceId, scenario: &Scenario) -> Result<Self, crate::proto::KeyError> {
        let cars = scenario
            .cars
            .iter()
            .map(|c| {
                Ok((
                    CarId::new(c.id.clone())?,
                    c.credential.as_ref().map(|k| k.as_str().to_owned()),
                ))
            })
            .collect::<Result<_, crate::proto::KeyError>>()?;
        Ok(Self::new(race, cars))
    }

    pub fn len(&self) -> usize {
        self.seats.len()
    }

    pub fn index(&self, car: &CarId) -> Option<usize> {
        self.seats.iter().position(|s| &s.car == car)
    }

    pub fn car(&self, i: usize) -> &CarId {
        &self.seats[i].car
    }

    /// Claimed, for the `taken` flag of the race info.
    pub fn is_taken(&self, i: usize) -> bool {
        self.seats[i].claim.is_some()
    }

    /// Claimed and its token alive: the car's agent is in the race.
    pub fn is_ready(&self, i: usize) -> bool {
        self.seats[i].claim.is_some() && self.seats[i].present
    }

    pub fn all_ready(&self) -> bool {
        (0..self.seats.len()).all(|i| self.is_ready(i))
    }

    /// When the car's hold ends: its agent's token is gone, the agent was last heard from at
    /// `lost_at`, and after `grace` without it coming back the car is retired. None for a car
    /// that is not held.
    pub fn hold_ends(&self, i: usize, grace: Duration) -> Option<Instant> {
        let s = &self.seats[i];
        if s.present {
            return None;
        }
        s.lost_at.map(|t| t + grace)
    }

    /// Whether `proof` is the session key of the car's current claim. Compared in constant
    /// time, so that the time of a refusal says nothing about how much of a guess was right.
    pub fn proves(&self, i: usize, proof: &str) -> bool {
        match &self.seats[i].claim {
            Some(key) => constant_time_eq(key.as_bytes(), proof.as_bytes()),
            None => false,
        }
    }

    /// Decides a join for the car of the key `key_car`: the session key, or why not.
    /// `running` is the car's race status (a finished or retired car takes no new agent).
    pub fn join(
        &mut self,
        key_car: &CarId,
        request: &JoinRequest,
        phase: Phase,
        running: bool,
    ) -> Result<String, String> {
        let Some(i) = self.index(key_car) else {
            let cars: Vec<&str> = self.seats.iter().map(|s| s.car.as_str()).collect();
            return Err(format!(
                "no car {key_car} in race {}: its cars are {}",
                self.race,
                cars.join(", ")
            ));
        };
        if &request.car != key_car {
            return Err(format!(
                "the request names car {} but was sent on the join key of car {key_car}",
                request.car
            ));
        }
        if phase == Phase::Over {
            return Err(format!("race {} is over", self.race));
        }
        if !running {
            return Err(format!("car {key_car} is out of the race (finished or retired)"));
        }
        let seat = &self.seats[i];
        if let Some(expected) = &seat.credential {
            if request.credential.is_empty() {
                return Err(format!(
                    "car {key_car} needs a credential: give the agent --credential {key_car}=SECRET"
                ));
            }
            if !constant_time_eq(expected.as_bytes(), request.credential.as_bytes()) {
                return Err(format!("wrong credential for car {key_car}"));
            }
        }
        // A claimed car is taken until its agent's token is seen to go: then (during the
        // hold) a new agent may take over, and the old session key stops proving anything.
        if seat.claim.is_some() && (seat.present || seat.lost_at.is_none()) {
            return Err(format!("car {key_car} {REFUSED_TAKEN}: another agent has joined for it"));
        }
        self.issued += 1;
        let key = self.session_key(i);
        let seat = &mut self.seats[i];
        (seat.claim, seat.lost_at) = (Some(key.clone()), None);
        Ok(key)
    }

    /// Car `i`'s agent showed a sign of life at `now` (a command with its session key).
    pub fn heard(&mut self, i: usize, now: Instant) {
        self.seats[i].heard = Some(now);
    }

    /// The race starts at `now`: every agent counts as just heard from.
    pub fn start(&mut self, now: Instant) {
        for s in &mut self.seats {
            s.heard = Some(now);
        }
    }

    /// The car's token appeared (`alive`) or disappeared at `now`. Returns whether anything
    /// changed. A token without a claim is only noted: presence alone drives no car.
    pub fn presence(&mut self, i: usize, alive: bool, now: Instant) -> bool {
        let s = &mut self.seats[i];
        match (alive, s.present) {
            (true, false) => {
                (s.present, s.lost_at, s.heard) = (true, None, Some(now));
                true
            }
            (false, true) => {
                s.present = false;
                if s.claim.is_some() {
                    s.lost_at = Some(s.heard.map_or(now, |h| h.min(now)));
                }
                true
            }
            _ => false,
        }
    }

    /// 128 bits from two SipHash outputs under the roster's random key: unguessable to a peer
    /// that cannot read the join reply. Not a MAC: the proof travels as sent (see
    /// [`crate::proto::Command::proof`]); TLS on the Zenoh link is what protects it in transit.
    fn session_key(&self, i: usize) -> String {
        let car = self.seats[i].car.as_str();
        let a = self.keys.hash_one((car, self.issued, 0u8));
        let b = self.keys.hash_one((car, self.issued, 1u8));
        format!("{a:016x}{b:016x}")
    }
}

fn constant_time_eq(a: &[u8], b: &[u8]) -> bool {
    if a.len() != b.len() {
        return false;
    }
    a.iter().zip(b).fold(0u8, |acc, (x, y)| acc | (x ^ y)) == 0
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::proto::Version;

    fn car(id: &str) -> CarId {
        CarId::new(id).unwrap()
    }

    fn roster() -> Roster {
        let race = RaceId::new("r").unwrap();
        Roster::new(race, vec![(car("a"), None), (car("b"), Some("s3cret".into()))])
    }

    fn ask(id: &str, credential: &str) -> JoinRequest {
        JoinRequest { v: Version, car: car(id), credential: credential.into(), agent: "t".into() }
    }

    #[test]
    fn unknown_cars_and_second_claims_are_refused_with_their_reasons() {
        let mut r = roster();
        let err = r.join(&car("ghost"), &ask("ghost", ""), Phase::Gathering, true).unwrap_err();
        assert!(err.contains("no car ghost") && err.contains("a, b"), "{err}");
        let key = r.join(&car("a"), &ask("a", ""), Phase::Gathering, true).unwrap();
        assert_eq!(key.len(), 32);
        assert!(r.proves(0, &key) && !r.proves(0, "x") && !r.proves(1, &key));
        let err = r.join(&car("a"), &ask("a", ""), Phase::Gathering, true).unwrap_err();
        assert!(err.contains("taken"), "{err}");
    }

    #[test]
    fn credentials_are_checked_and_payloads_must_match_their_key() {
        let mut r = roster();
        let err = r.join(&car("b"), &ask("b", "guess"), Phase::Gathering, true).unwrap_err();
        assert!(err.contains("wrong credential"), "{err}");
        let err = r.join(&car("b"), &ask("a", "s3cret"), Phase::Gathering, true).unwrap_err();
        assert!(err.contains("names car a"), "{err}");
        assert!(r.join(&car("b"), &ask("b", "s3cret"), Phase::Gathering, true).is_ok());
    }

    #[test]
    fn a_lost_agent_s_car_is_held_and_may_be_taken_over() {
        let (mut r, t0) = (roster(), Instant::now());
        let first = r.join(&car("a"), &ask("a", ""), Phase::Racing, true).unwrap();
        assert!(!r.is_ready(0));
        assert!(r.presence(0, true, t0) && r.is_ready(0));
        assert_eq!(r.hold_ends(0, Duration::from_secs(2)), None);
        assert!(r.presence(0, false, t0));
        assert_eq!(r.hold_ends(0, Duration::from_secs(2)), Some(t0 + Duration::from_secs(2)));
        let second = r.join(&car("a"), &ask("a", ""), Phase::Racing, true).unwrap();
        assert_ne!(first, second);
        assert!(!r.proves(0, &first) && r.proves(0, &second));
        assert_eq!(r.hold_ends(0, Duration::from_secs(2)), None);
    }

    #[test]
    fn the_hold_counts_from_the_last_sign_of_life_not_from_the_token_s_end() {
        let (mut r, t0) = (roster(), Instant::now());
        let grace = Duration::from_secs(2);
        r.join(&car("a"), &ask("a", ""), Phase::Gathering, true).unwrap();
        r.presence(0, true, t0);
        r.start(t0 + Duration::from_secs(5));
        r.heard(0, t0 + Duration::from_secs(6));
        // A hung agent: its token goes only when the lease (here 1 s) expires.
        r.presence(0, false, t0 + Duration::from_secs(7));
        assert_eq!(r.hold_ends(0, grace), Some(t0 + Duration::from_secs(8)));
        // Back (a network blip): no hold; a later loss counts from the return.
        r.presence(0, true, t0 + Duration::from_secs(9));
        assert_eq!(r.hold_ends(0, grace), None);
        r.presence(0, false, t0 + Duration::from_secs(10));
        assert_eq!(r.hold_ends(0, grace), Some(t0 + Duration::from_secs(11)));
    }

    #[test]
    fn no_joins_for_cars_out_of_the_race_or_after_it() {
        let mut r = roster();
        let err = r.join(&car("a"), &ask("a", ""), Phase::Racing, false).unwrap_err();
        assert!(err.contains("out of the race"), "{err}");
        let err = r.join(&car("a"), &ask("a", ""), Phase::Over, true).unwrap_err();
        assert!(err.contains("over"), "{err}");
    }
}
