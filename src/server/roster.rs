//! Who drives which car: claims (`join/<car>`), presence (liveliness tokens `agents/<car>`),
//! and the hold a car is in when its agent's token disappears. Pure: the caller passes the
//! time and the car's race status, so every rule here is a unit test.
//!
//! A car is retired `agent_lost` the grace after its agent's last sign of life, and the signs
//! of life are only what a hostile peer cannot make: the accepted join, and every command
//! whose proof is its MAC under the session key (see [`crate::proto::proof`]) for a tick
//! newer than any such command before it — late or out of range, it still comes from the key's
//! holder, while a replay of a captured command is never newer (see [`Roster::check_proof`]).
//! The race start resets them, since agents send nothing while the grid fills, and so does a
//! tick the server starts waiting on after the car answered the last one (see
//! [`Roster::heard`]).
//! The token is a hint only: anyone who reaches the router can declare `agents/<car>`, so it
//! keeps no car alive. Its end puts the car in a hold (lockstep waits for a held car instead
//! of counting misses), its return ends the hold (a takeover's agent is in), but neither
//! moves the deadline. A killed agent's token goes within milliseconds, a hung (SIGSTOPped)
//! one's only when the Zenoh lease expires; either way the car goes the grace after its last
//! command, so a dead agent stalls a lockstep race for at most the grace.

use std::time::{Duration, Instant};

use super::join_limit::{self, Budget};
use crate::proto::{
    proof, CarId, Command, JoinRequest, RaceId, REFUSED_RATE_LIMITED, REFUSED_TAKEN,
};
use crate::scenario::Scenario;

/// One car's seat.
#[derive(Debug)]
struct Seat {
    car: CarId,
    /// The scenario's credential for the car, if it has one.
    credential: Option<String>,
    /// The session key of the accepted join: every command's proof is a MAC under it.
    claim: Option<String>,
    /// The agent's liveliness token is alive.
    present: bool,
    /// When the car's token was seen to go, for a claimed car whose token was once alive: a
    /// new agent may take the car over from then on.
    lost_at: Option<Instant>,
    /// The agent's last sign of life (see the module documentation).
    heard: Option<Instant>,
    /// The newest tick of a command of this claim whose proof verified.
    newest: Option<u64>,
    /// Wrong credentials the car still takes (see `join_limit`).
    guesses: Budget,
}

/// A join the roster refused: the reason the querier is told, and whether it was refused
/// unread because the car's budget of wrong credentials was spent (`join_rate_limited` in
/// `wire.json`, not `join_refused`).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Refused {
    pub reason: String,
    pub rate_limited: bool,
}

impl From<String> for Refused {
    fn from(reason: String) -> Self {
        Self { reason, rate_limited: false }
    }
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
                newest: None,
                guesses: Budget::default(),
            })
            .collect();
        Self { race, seats }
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

    /// When the car is retired `agent_lost` unless its agent shows a sign of life first: the
    /// grace after the last one, token or no token. None for a car without a claim or before
    /// the race starts.
    pub fn lost_after(&self, i: usize, grace: Duration) -> Option<Instant> {
        let s = &self.seats[i];
        s.claim.as_ref()?;
        s.heard.map(|t| t + grace)
    }

    /// When the car's hold ends, for a car in a hold (claimed, its token seen to go and not
    /// back): [`Self::lost_after`]. None for a car that is not held.
    pub fn hold_ends(&self, i: usize, grace: Duration) -> Option<Instant> {
        let s = &self.seats[i];
        if s.present || s.lost_at.is_none() {
            return None;
        }
        self.lost_after(i, grace)
    }

    /// How long car `i`'s agent may stay silent before its car is retired `agent_lost`: the
    /// grace while the car is held (its token seen to go), else `allowance` (lockstep: the
    /// grace or the tick timeout, whichever is longer; realtime: the grace).
    pub fn allowed_silence(&self, i: usize, grace: Duration, allowance: Duration) -> Duration {
        if self.hold_ends(i, grace).is_some() {
            grace
        } else {
            allowance
        }
    }

    /// When car `i` is retired `agent_lost` if its agent stays silent: the allowed silence
    /// after the last sign of life, never after the token's end (which for a hung agent is
    /// the lease later). None for a car without a claim or before the race starts.
    pub fn retire_at(&self, i: usize, grace: Duration, allowance: Duration) -> Option<Instant> {
        self.lost_after(i, self.allowed_silence(i, grace, allowance))
    }

    /// Until when lockstep waits for car `i`'s command of a tick whose own wait ends at
    /// `tick_deadline` (the tick timeout): a held car until its hold ends (no misses meanwhile),
    /// a present one until the tick deadline or its retirement, whichever is first.
    pub fn wait_until(
        &self,
        i: usize,
        grace: Duration,
        allowance: Duration,
        tick_deadline: Instant,
    ) -> Instant {
        match self.hold_ends(i, grace) {
            Some(end) => end,
            None => {
                self.retire_at(i, grace, allowance).map_or(tick_deadline, |t| t.min(tick_deadline))
            }
        }
    }

    /// Whether `cmd`'s proof is its MAC under the session key of the car's current claim, in
    /// this race (compared in constant time: see [`proof::verifies`]). A verified command for
    /// a tick newer than any before it is the agent's sign of life at `now`, accepted or not:
    /// only the key's holder can sign a new tick, and a replay is never newer.
    pub fn check_proof(&mut self, i: usize, cmd: &Command, now: Instant) -> bool {
        let s = &mut self.seats[i];
        let Some(key) = &s.claim else {
            return false;
        };
        if !proof::verifies(key, &self.race, cmd) {
            return false;
        }
        if s.newest.is_none_or(|t| cmd.tick > t) {
            (s.newest, s.heard) = (Some(cmd.tick), Some(now));
        }
        true
    }

    /// Decides a join for the car of the key `key_car`: the session key, or why not.
    /// `running` is the car's race status (a finished or retired car takes no new agent).
    /// A car with a credential checks it only while its budget of wrong ones lasts.
    pub fn join(
        &mut self,
        key_car: &CarId,
        request: &JoinRequest,
        phase: Phase,
        running: bool,
        now: Instant,
    ) -> Result<String, Refused> {
        let Some(i) = self.index(key_car) else {
            let cars: Vec<&str> = self.seats.iter().map(|s| s.car.as_str()).collect();
            return Err(format!(
                "no car {key_car} in race {}: its cars are {}",
                self.race,
                cars.join(", ")
            )
            .into());
        };
        if &request.car != key_car {
            return Err(format!(
                "the request names car {} but was sent on the join key of car {key_car}",
                request.car
            )
            .into());
        }
        if phase == Phase::Over {
            return Err(format!("race {} is over", self.race).into());
        }
        if !running {
            return Err(format!("car {key_car} is out of the race (finished or retired)").into());
        }
        let seat = &mut self.seats[i];
        if let Some(expected) = &seat.credential {
            if let Err(wait) = seat.guesses.check(now) {
                let reason = format!(
                    "car {key_car}: {REFUSED_RATE_LIMITED} ({} at once, {} a second); retry in \
                     {} ms",
                    join_limit::BURST,
                    join_limit::PER_SECOND,
                    wait.as_millis().max(1)
                );
                return Err(Refused { reason, rate_limited: true });
            }
            if request.credential.is_empty() {
                seat.guesses.spend(now);
                return Err(format!(
                    "car {key_car} needs a credential: give the agent --credential {key_car}=SECRET"
                )
                .into());
            }
            if !constant_time_eq(expected.as_bytes(), request.credential.as_bytes()) {
                seat.guesses.spend(now);
                return Err(format!("wrong credential for car {key_car}").into());
            }
        }
        let seat = &self.seats[i];
        // A claimed car is taken until its agent's token is seen to go: then (during the
        // hold) a new agent may take over, and the old session key stops proving anything.
        if seat.claim.is_some() && (seat.present || seat.lost_at.is_none()) {
            return Err(
                format!("car {key_car} {REFUSED_TAKEN}: another agent has joined for it").into()
            );
        }
        let key = session_key().map_err(Refused::from)?;
        let seat = &mut self.seats[i];
        (seat.claim, seat.lost_at, seat.heard, seat.newest) =
            (Some(key.clone()), None, Some(now), None);
        Ok(key)
    }

    /// The server starts waiting on car `i` at `now`, in the tick after one the car answered:
    /// the time the server itself took is no silence of the agent's.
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
    /// changed. A hint, not a sign of life: it starts or ends a hold but moves no deadline
    /// (see the module documentation), and presence alone drives no car.
    pub fn presence(&mut self, i: usize, alive: bool, now: Instant) -> bool {
        let s = &mut self.seats[i];
        match (alive, s.present) {
            (true, false) => {
                (s.present, s.lost_at) = (true, None);
                true
            }
            (false, true) => {
                s.present = false;
                if s.claim.is_some() {
                    s.lost_at = Some(now);
                }
                true
            }
            _ => false,
        }
    }
}

/// 128 bits from the OS's generator, as 32 lowercase hex digits: the key of the commands'
/// MACs, unguessable to a peer that cannot read the join reply (which goes to the querier
/// only, and travels once).
fn session_key() -> Result<String, String> {
    let mut bytes = [0u8; 16];
    getrandom::getrandom(&mut bytes)
        .map_err(|e| format!("the server could not draw a session key: {e}"))?;
    Ok(bytes.iter().map(|b| format!("{b:02x}")).collect())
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
    use crate::proto::{SolveStats, SolveStatus, Version};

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

    /// A command of car `id` for tick 3 signed with `key` in race `r`.
    fn signed(id: &str, key: &str) -> Command {
        signed_for(id, 3, key)
    }

    /// A command of car `id` for tick `tick` signed with `key` in race `r`.
    fn signed_for(id: &str, tick: u64, key: &str) -> Command {
        let stats = SolveStats {
            status: SolveStatus::Converged,
            solve_ms: 1.0,
            inner_iterations: 0,
            outer_iterations: 0,
        };
        let mut c =
            Command { v: Version, car: car(id), tick, input: [0.5, 0.0], stats, proof: "".into() };
        proof::seal(&mut c, key, &RaceId::new("r").unwrap());
        c
    }

    #[test]
    fn unknown_cars_and_second_claims_are_refused_with_their_reasons() {
        let (mut r, t0) = (roster(), Instant::now());
        let err = r
            .join(&car("ghost"), &ask("ghost", ""), Phase::Gathering, true, t0)
            .unwrap_err()
            .reason;
        assert!(err.contains("no car ghost") && err.contains("a, b"), "{err}");
        let key = r.join(&car("a"), &ask("a", ""), Phase::Gathering, true, t0).unwrap();
        assert_eq!(key.len(), 32);
        assert!(r.check_proof(0, &signed("a", &key), t0));
        assert!(!r.check_proof(0, &signed("a", "x"), t0));
        assert!(!r.check_proof(1, &signed("b", &key), t0), "car b has no claim");
        let mut bare = signed("a", &key);
        bare.proof = key.clone();
        assert!(!r.check_proof(0, &bare, t0), "the key itself is no proof");
        let err = r.join(&car("a"), &ask("a", ""), Phase::Gathering, true, t0).unwrap_err().reason;
        assert!(err.contains("taken"), "{err}");
    }

    #[test]
    fn a_guesser_gets_five_wrong_credentials_at_once_and_then_waits() {
        let (mut r, t0) = (roster(), Instant::now());
        for _ in 0..5 {
            let err = r.join(&car("b"), &ask("b", "guess"), Phase::Gathering, true, t0);
            assert_eq!(err.unwrap_err(), Refused::from("wrong credential for car b".to_owned()));
        }
        // Refused unread: even the right credential waits for the budget.
        let err = r.join(&car("b"), &ask("b", "s3cret"), Phase::Gathering, true, t0).unwrap_err();
        assert!(err.rate_limited, "{err:?}");
        assert!(err.reason.contains(REFUSED_RATE_LIMITED), "{}", err.reason);
        assert!(err.reason.contains("retry in 200 ms"), "{}", err.reason);
        // A car without a credential has nothing to guess, and no budget.
        assert!(r.join(&car("a"), &ask("a", "x"), Phase::Gathering, true, t0).is_ok());
        for _ in 0..10 {
            let err = r.join(&car("a"), &ask("a", "x"), Phase::Gathering, true, t0).unwrap_err();
            assert!(!err.rate_limited && err.reason.contains(REFUSED_TAKEN), "{err:?}");
        }
        let t1 = t0 + Duration::from_millis(200);
        assert!(r.join(&car("b"), &ask("b", "s3cret"), Phase::Gathering, true, t1).is_ok());
    }

    #[test]
    fn credentials_are_checked_and_payloads_must_match_their_key() {
        let (mut r, t0) = (roster(), Instant::now());
        let err =
            r.join(&car("b"), &ask("b", "guess"), Phase::Gathering, true, t0).unwrap_err().reason;
        assert!(err.contains("wrong credential"), "{err}");
        let err =
            r.join(&car("b"), &ask("a", "s3cret"), Phase::Gathering, true, t0).unwrap_err().reason;
        assert!(err.contains("names car a"), "{err}");
        assert!(r.join(&car("b"), &ask("b", "s3cret"), Phase::Gathering, true, t0).is_ok());
    }

    #[test]
    fn a_lost_agent_s_car_is_held_and_may_be_taken_over() {
        let (mut r, t0) = (roster(), Instant::now());
        let grace = Duration::from_secs(2);
        let first = r.join(&car("a"), &ask("a", ""), Phase::Racing, true, t0).unwrap();
        assert!(!r.is_ready(0));
        assert!(r.presence(0, true, t0) && r.is_ready(0));
        assert_eq!(r.hold_ends(0, grace), None);
        assert!(r.presence(0, false, t0));
        assert_eq!(r.hold_ends(0, grace), Some(t0 + grace));
        let t1 = t0 + Duration::from_secs(1);
        let second = r.join(&car("a"), &ask("a", ""), Phase::Racing, true, t1).unwrap();
        assert_ne!(first, second);
        assert!(!r.check_proof(0, &signed("a", &first), t1));
        assert!(r.check_proof(0, &signed("a", &second), t1));
        assert_eq!(r.hold_ends(0, grace), None);
        // The join is a sign of life: the new agent has the whole grace.
        assert_eq!(r.lost_after(0, grace), Some(t1 + grace));
    }

    #[test]
    fn the_deadline_counts_from_the_last_sign_of_life_and_the_token_never_moves_it() {
        let (mut r, t0) = (roster(), Instant::now());
        let s = Duration::from_secs;
        let grace = s(2);
        r.join(&car("a"), &ask("a", ""), Phase::Gathering, true, t0).unwrap();
        r.presence(0, true, t0);
        r.start(t0 + s(5));
        r.heard(0, t0 + s(6));
        assert_eq!(r.lost_after(0, grace), Some(t0 + s(8)));
        // A hung agent: its token goes only when the lease (here 1 s) expires.
        r.presence(0, false, t0 + s(7));
        assert_eq!(r.hold_ends(0, grace), Some(t0 + s(8)));
        // A token again (a network blip, or anyone declaring it): no hold, but the same
        // deadline: only a command moves it.
        r.presence(0, true, t0 + s(9));
        assert_eq!(r.hold_ends(0, grace), None);
        assert_eq!(r.lost_after(0, grace), Some(t0 + s(8)));
        r.heard(0, t0 + s(10));
        r.presence(0, false, t0 + s(11));
        assert_eq!(r.hold_ends(0, grace), Some(t0 + s(12)));
        assert_eq!(r.lost_after(1, grace), None, "car b has no claim");
    }

    /// The lost-agent rule as the race loop applies it (`retire_at`, `wait_until`): last sign
    /// of life at t0, lease L, grace G. A hung agent's token goes only at t0 + L; its car is
    /// retired at t0 + G all the same, not at t0 + L + G, and lockstep waits for it no longer.
    #[test]
    fn a_hung_agent_is_retired_the_grace_after_its_last_command_not_after_its_lease() {
        let (mut r, t0) = (roster(), Instant::now());
        let (ms, eps) = (Duration::from_millis, Duration::from_millis(1));
        let (lease, grace) = (ms(1000), ms(1500));
        // A lockstep tick timeout shorter than the grace, and one longer.
        let (short, long) = (ms(500), ms(2500));
        let key = r.join(&car("a"), &ask("a", ""), Phase::Gathering, true, t0).unwrap();
        r.presence(0, true, t0);
        r.start(t0);
        // The last sign of life: a signed command for tick 7, 300 ms into the race.
        let last = t0 + ms(300);
        assert!(r.check_proof(0, &signed_for("a", 7, &key), last));
        let lost = |r: &Roster, allowance, now| r.retire_at(0, grace, allowance).unwrap() <= now;
        // The token stands (the lease has not expired): the allowance counts, from `last`.
        assert!(!lost(&r, grace, last + grace - eps) && lost(&r, grace, last + grace + eps));
        assert!(!lost(&r, long, last + long - eps) && lost(&r, long, last + long + eps));
        // Lockstep waits for the tick's own deadline, or the retirement if that comes first.
        let tick_deadline = last + short;
        assert_eq!(r.wait_until(0, grace, grace, tick_deadline), tick_deadline);
        let late_tick = last + grace + ms(200);
        assert_eq!(r.wait_until(0, grace, grace, late_tick), last + grace);
        // The lease expires: the token goes at last + L and the car is held, until last + G.
        r.presence(0, false, last + lease);
        for allowance in [grace, long] {
            assert_eq!(r.retire_at(0, grace, allowance), Some(last + grace), "{allowance:?}");
            assert!(!lost(&r, allowance, last + grace - eps));
            assert!(lost(&r, allowance, last + grace + eps));
            // Held: lockstep waits past the tick timeout, to the hold's end and no longer.
            let w = r.wait_until(0, grace, allowance, last + lease + short);
            assert_eq!(w, last + grace, "{allowance:?}");
            assert!(w < last + lease + grace);
        }
        assert_eq!(r.allowed_silence(0, grace, long), grace);
        // A replayed command is no sign of life: the deadline stays.
        assert!(r.check_proof(0, &signed_for("a", 7, &key), last + ms(1400)));
        assert_eq!(r.retire_at(0, grace, grace), Some(last + grace));
    }

    #[test]
    fn a_verified_proof_for_a_newer_tick_is_a_sign_of_life_and_a_replay_is_not() {
        let (mut r, t0) = (roster(), Instant::now());
        let s = Duration::from_secs;
        let grace = s(2);
        let key = r.join(&car("a"), &ask("a", ""), Phase::Gathering, true, t0).unwrap();
        r.start(t0);
        assert!(r.check_proof(0, &signed_for("a", 5, &key), t0 + s(1)));
        assert_eq!(r.lost_after(0, grace), Some(t0 + s(3)));
        // The same command again, or an older one (a bystander's replays): verified, no sign.
        assert!(r.check_proof(0, &signed_for("a", 5, &key), t0 + s(2)));
        assert!(r.check_proof(0, &signed_for("a", 4, &key), t0 + s(2)));
        assert_eq!(r.lost_after(0, grace), Some(t0 + s(3)));
        // A forged proof for a newer tick: no sign either.
        assert!(!r.check_proof(0, &signed_for("a", 9, "guess"), t0 + s(2)));
        assert_eq!(r.lost_after(0, grace), Some(t0 + s(3)));
        // A newer tick from the key's holder (late for its tick, maybe): a sign of life.
        assert!(r.check_proof(0, &signed_for("a", 6, &key), t0 + s(2)));
        assert_eq!(r.lost_after(0, grace), Some(t0 + s(4)));
        // A takeover's agent starts from no tick: its first command is a sign of life.
        r.presence(0, true, t0);
        r.presence(0, false, t0 + s(3));
        let next = r.join(&car("a"), &ask("a", ""), Phase::Racing, true, t0 + s(3)).unwrap();
        assert!(r.check_proof(0, &signed_for("a", 0, &next), t0 + s(4)));
        assert_eq!(r.lost_after(0, grace), Some(t0 + s(6)));
    }

    #[test]
    fn no_joins_for_cars_out_of_the_race_or_after_it() {
        let (mut r, t0) = (roster(), Instant::now());
        let err = r.join(&car("a"), &ask("a", ""), Phase::Racing, false, t0).unwrap_err().reason;
        assert!(err.contains("out of the race"), "{err}");
        let err = r.join(&car("a"), &ask("a", ""), Phase::Over, true, t0).unwrap_err().reason;
        assert!(err.contains("over"), "{err}");
    }
}
