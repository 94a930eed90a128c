//! The command desk: every byte that arrives on `car/<car>/cmd` is checked here before it can
//! reach the race, and each car's latest good command waits here for its tick.
//!
//! A command is dropped, and counted against its car, when it is larger than a command may be
//! (`oversize`, counted without being read), does not decode (malformed JSON, unknown fields,
//! wrong types, numbers JSON cannot hold such as `NaN` or `1e999`, trailing bytes; or another
//! protocol version), names another car
//! than its key, carries a proof that is not its MAC under the car's session key (a proof
//! lifted from another command, a replay for another tick, an old key), has inputs outside the
//! protocol's box (see [`Command::validate`]: rejected, not clamped), or answers a tick it
//! cannot answer (lockstep: any but the tick being waited for; realtime: a future tick, or one
//! older than a command already taken). Nothing here panics on any input.

use std::time::Instant;

use serde::Serialize;

use super::roster::Roster;
use crate::proto::{decode, CarId, Command, DecodeError, Message};
use crate::race::CarCommand;
use crate::scenario::Clock;

/// What the desk did with one car's commands, as written to `wire.json`.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct WireCounts {
    /// Passed every check and kept for a tick.
    pub accepted: u64,
    /// Did not decode as a command, or named another car than its key.
    pub malformed: u64,
    /// Spoke another protocol version.
    pub wrong_version: u64,
    /// Proof was not the command's MAC under the car's session key (or the car is not claimed).
    pub bad_proof: u64,
    /// Inputs or solve time outside the protocol's ranges.
    pub out_of_range: u64,
    /// For a tick that cannot be answered any more, or not yet.
    pub wrong_tick: u64,
    /// Larger than [`Command::MAX_BYTES`]: refused unread.
    pub oversize: u64,
    /// Dropped before the desk because the car already had a full queue (a flood); filled in
    /// from the wire's gates for `wire.json`.
    pub overflow: u64,
    /// Joins for the car that were refused (no or a wrong credential, the car taken, the race
    /// over): not commands, so not in [`WireCounts::rejected`]; security events all the same.
    pub join_refused: u64,
    /// Joins refused unread because the car's budget of wrong credentials was spent (a
    /// guesser; see `join_limit`). Not in `join_refused`.
    pub join_rate_limited: u64,
}

impl WireCounts {
    /// Every command of the car that was not kept.
    pub fn rejected(&self) -> u64 {
        self.malformed
            + self.wrong_version
            + self.bad_proof
            + self.out_of_range
            + self.wrong_tick
            + self.oversize
            + self.overflow
    }
}

/// A good command, waiting for its tick.
#[derive(Debug, Clone, PartialEq)]
struct Received {
    tick: u64,
    input: [f64; 2],
    solve_ms: f64,
    status: &'static str,
}

#[derive(Debug, Default)]
struct Slot {
    pending: Option<Received>,
    /// The tick of the last command applied (realtime: older ones are stale).
    applied: Option<u64>,
    counts: WireCounts,
}

/// The desk of one race: a slot per car, in starting order.
#[derive(Debug)]
pub struct Desk {
    clock: Clock,
    slots: Vec<Slot>,
}

/// Why a command was dropped (the counter it went to), for the log.
pub type Dropped = (&'static str, String);

impl Desk {
    pub fn new(clock: Clock, cars: usize) -> Self {
        Self { clock, slots: (0..cars).map(|_| Slot::default()).collect() }
    }

    pub fn counts(&self, i: usize) -> WireCounts {
        self.slots[i].counts
    }

    /// Counts a refused join for car `i`, and says which count it went to.
    pub fn join_refused(&mut self, i: usize, rate_limited: bool) -> &'static str {
        let c = &mut self.slots[i].counts;
        if rate_limited {
            c.join_rate_limited += 1;
            "join_rate_limited"
        } else {
            c.join_refused += 1;
            "join_refused"
        }
    }

    /// Counts a payload of `len` bytes on car `i`'s key that was too large to read.
    pub fn too_large(&mut self, i: usize, key_car: &CarId, len: usize) -> Dropped {
        self.slots[i].counts.oversize += 1;
        let why = format!(
            "car {key_car}: a {len}-byte payload, more than the {} a command may have",
            Command::MAX_BYTES
        );
        ("oversize", why)
    }

    /// Checks the bytes received at `now` on car `i`'s command key (`key_car`) while tick
    /// `current` is the one published; keeps the command or says why it was dropped. A
    /// verified proof is recorded in the roster as a sign of life ([`Roster::check_proof`]).
    pub fn receive(
        &mut self,
        i: usize,
        key_car: &CarId,
        bytes: &[u8],
        roster: &mut Roster,
        current: u64,
        now: Instant,
    ) -> Result<(), Dropped> {
        let clock = self.clock;
        let slot = &mut self.slots[i];
        let c = &mut slot.counts;
        let cmd = match decode::<Command>(bytes) {
            Ok(cmd) => cmd,
            Err(e @ DecodeError::Version { .. }) => {
                c.wrong_version += 1;
                return Err(("wrong_version", e.to_string()));
            }
            Err(e) => {
                c.malformed += 1;
                return Err(("malformed", e.to_string()));
            }
        };
        if &cmd.car != key_car {
            c.malformed += 1;
            return Err((
                "malformed",
                format!("a command for car {} on the key of {key_car}", cmd.car),
            ));
        }
        if !roster.check_proof(i, &cmd, now) {
            c.bad_proof += 1;
            return Err((
                "bad_proof",
                format!(
                    "car {key_car}: the proof of the command for tick {} is not its MAC under \
                     the session key",
                    cmd.tick
                ),
            ));
        }
        if let Err(e) = cmd.validate() {
            c.out_of_range += 1;
            return Err(("out_of_range", e.to_string()));
        }
        let answerable = match clock {
            Clock::Lockstep => cmd.tick == current,
            Clock::Realtime => {
                let newer = |t: Option<u64>| t.is_none_or(|t| cmd.tick > t);
                cmd.tick <= current
                    && newer(slot.applied)
                    && newer(slot.pending.as_ref().map(|p| p.tick))
            }
        };
        if !answerable {
            c.wrong_tick += 1;
            return Err((
                "wrong_tick",
                format!(
                    "car {key_car}: a command for tick {} while tick {current} is on",
                    cmd.tick
                ),
            ));
        }
        c.accepted += 1;
        slot.pending = Some(Received {
            tick: cmd.tick,
            input: cmd.input,
            solve_ms: cmd.stats.solve_ms,
            status: cmd.stats.status.as_str(),
        });
        Ok(())
    }

    /// Whether car `i`'s command for tick `k` is in (lockstep's wait).
    pub fn has(&self, i: usize, k: u64) -> bool {
        self.slots[i].pending.as_ref().is_some_and(|p| p.tick == k)
    }

    /// What car `i` gets for tick `k`: its command if one came (in realtime, marked late if
    /// it was computed for an earlier tick), else nothing, counted as a miss if `count_miss`.
    pub fn take(&mut self, i: usize, k: u64, count_miss: bool) -> CarCommand {
        let slot = &mut self.slots[i];
        let usable = match self.clock {
            Clock::Lockstep => slot.pending.take().filter(|p| p.tick == k),
            Clock::Realtime => slot.pending.take(),
        };
        match usable {
            Some(p) => {
                slot.applied = Some(p.tick);
                CarCommand {
                    input: Some(p.input),
                    solve_ms: Some(p.solve_ms),
                    status: Some(p.status.to_owned()),
                    missed: false,
                    late: p.tick < k,
                }
            }
            None => CarCommand { missed: count_miss, ..CarCommand::default() },
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::proto::{encode, proof, RaceId, SolveStats, SolveStatus, Version};

    fn setup(clock: Clock) -> (Desk, Roster, CarId, String) {
        let car = CarId::new("a").unwrap();
        let mut roster = Roster::new(RaceId::new("r").unwrap(), vec![(car.clone(), None)]);
        let ask = crate::proto::JoinRequest {
            v: Version,
            car: car.clone(),
            credential: String::new(),
            agent: "t".into(),
        };
        let now = std::time::Instant::now();
        let key = roster.join(&car, &ask, super::super::roster::Phase::Racing, true, now).unwrap();
        (Desk::new(clock, 1), roster, car, key)
    }

    /// A command of race `r` for `[d, delta]`, signed with `key`.
    fn signed(car: &CarId, tick: u64, key: &str, [d, delta]: [f64; 2]) -> Vec<u8> {
        let stats = SolveStats {
            status: SolveStatus::Converged,
            solve_ms: 1.5,
            inner_iterations: 3,
            outer_iterations: 1,
        };
        let mut c = Command {
            v: Version,
            car: car.clone(),
            tick,
            input: [d, delta],
            stats,
            proof: "".into(),
        };
        proof::seal(&mut c, key, &RaceId::new("r").unwrap());
        encode(&c)
    }

    fn cmd(car: &CarId, tick: u64, key: &str, d: f64) -> Vec<u8> {
        signed(car, tick, key, [d, 0.1])
    }

    #[test]
    fn bad_commands_are_dropped_and_counted_by_kind() {
        let (mut desk, mut roster, car, key) = setup(Clock::Lockstep);
        let other = CarId::new("b").unwrap();
        let bad: Vec<(Vec<u8>, &str)> = vec![
            (b"{not json".to_vec(), "malformed"),
            (Vec::new(), "malformed"),
            (br#"{"v":99,"car":"a"}"#.to_vec(), "wrong_version"),
            (cmd(&other, 0, &key, 0.5), "malformed"),
            (cmd(&car, 0, "guess", 0.5), "bad_proof"),
            (cmd(&car, 0, &key, 7.0), "out_of_range"),
            (cmd(&car, 0, &key, f64::NAN), "malformed"),
            (cmd(&car, 1, &key, 0.5), "wrong_tick"),
        ];
        for (bytes, kind) in &bad {
            let err = desk.receive(0, &car, bytes, &mut roster, 0, Instant::now()).unwrap_err();
            assert_eq!(err.0, *kind, "{}", err.1);
        }
        let c = desk.counts(0);
        assert_eq!(
            (c.malformed, c.wrong_version, c.bad_proof, c.out_of_range, c.wrong_tick),
            (4, 1, 1, 1, 1)
        );
        assert!(!desk.has(0, 0));
        assert!(desk.take(0, 0, true).missed);
        desk.receive(0, &car, &cmd(&car, 0, &key, 0.5), &mut roster, 0, Instant::now()).unwrap();
        assert!(desk.has(0, 0));
        let got = desk.take(0, 0, true);
        assert_eq!((got.input, got.missed, got.late), (Some([0.5, 0.1]), false, false));
        assert_eq!(got.status.as_deref(), Some("converged"));
    }

    #[test]
    fn oversized_payloads_are_counted_unread() {
        let (mut desk, _, car, _) = setup(Clock::Lockstep);
        let (kind, why) = desk.too_large(0, &car, 1 << 20);
        assert_eq!(kind, "oversize");
        assert!(why.contains("1048576-byte"), "{why}");
        assert_eq!((desk.counts(0).oversize, desk.counts(0).rejected()), (1, 1));
    }

    /// One hostile message on a car's key: bytes as they are, or a command signed with the
    /// car's own key (known only once the roster has drawn it).
    #[derive(Debug, Clone)]
    enum Hostile {
        Bytes(Vec<u8>),
        Signed(u64, [f64; 2]),
    }

    /// Hostile input on one car's key, in any order: random bytes, valid commands with a
    /// byte changed or cut short, and commands signed with the car's own key for any tick
    /// and any inputs.
    fn hostile() -> impl proptest::strategy::Strategy<Value = Hostile> {
        use proptest::prelude::*;
        let a1 = CarId::new("a").unwrap();
        prop_oneof![
            proptest::collection::vec(any::<u8>(), 0..300).prop_map(Hostile::Bytes),
            (
                any::<u64>(),
                any::<f64>(),
                any::<proptest::sample::Index>(),
                any::<u8>(),
                any::<bool>()
            )
                .prop_map(move |(tick, d, at, byte, cut)| {
                    let mut b = cmd(&a1, tick % 4, "guess", d);
                    let i = at.index(b.len());
                    if cut {
                        b.truncate(i);
                    } else {
                        b[i] = byte;
                    }
                    Hostile::Bytes(b)
                }),
            (0u64..4, any::<f64>(), any::<f64>())
                .prop_map(|(tick, d, delta)| Hostile::Signed(tick, [d, delta])),
        ]
    }

    proptest::proptest! {
        /// The command path as the loop drives it: nothing panics, every message is counted
        /// once, only an in-range command of the car's own key for the tick on can be kept,
        /// and the other car is untouched.
        #[test]
        fn hostile_commands_are_counted_and_never_reach_another_car(
            msgs in proptest::collection::vec(hostile(), 1..60),
        ) {
            let (a, b) = (CarId::new("a").unwrap(), CarId::new("b").unwrap());
            let mut roster = Roster::new(RaceId::new("r").unwrap(), vec![(a.clone(), None), (b.clone(), None)]);
            let ask = |car: &CarId| crate::proto::JoinRequest {
                v: Version, car: car.clone(), credential: String::new(), agent: "t".into(),
            };
            let (phase, now) = (super::super::roster::Phase::Racing, std::time::Instant::now());
            let ka = roster.join(&a, &ask(&a), phase, true, now).unwrap();
            let kb = roster.join(&b, &ask(&b), phase, true, now).unwrap();
            let mut desk = Desk::new(Clock::Lockstep, 2);
            desk.receive(1, &b, &cmd(&b, 2, &kb, 0.25), &mut roster, 2, Instant::now()).unwrap();
            for m in &msgs {
                let m = match m {
                    Hostile::Bytes(b) => b.clone(),
                    Hostile::Signed(tick, input) => signed(&a, *tick, &ka, *input),
                };
                let _ = desk.receive(0, &a, &m, &mut roster, 2, Instant::now());
            }
            let c = desk.counts(0);
            proptest::prop_assert_eq!(c.accepted + c.rejected(), msgs.len() as u64);
            if let Some(p) = &desk.slots[0].pending {
                proptest::prop_assert_eq!(p.tick, 2);
                proptest::prop_assert!((-1.0..=1.0).contains(&p.input[0]));
                proptest::prop_assert!(p.input[1].abs() <= std::f64::consts::FRAC_PI_2);
            }
            proptest::prop_assert_eq!(desk.counts(1), WireCounts { accepted: 1, ..WireCounts::default() });
            let got = desk.take(1, 2, true);
            proptest::prop_assert_eq!(got.input, Some([0.25, 0.1]));
        }
    }

    #[test]
    fn realtime_applies_a_late_command_at_the_next_tick_and_refuses_stale_ones() {
        let (mut desk, mut roster, car, key) = setup(Clock::Realtime);
        assert!(desk.take(0, 0, true).missed);
        desk.receive(0, &car, &cmd(&car, 0, &key, 0.5), &mut roster, 1, Instant::now()).unwrap();
        let got = desk.take(0, 1, true);
        assert!(got.late && !got.missed && got.input.is_some());
        // Tick 0 was applied: another answer to it is stale; a future tick is refused too.
        assert_eq!(
            desk.receive(0, &car, &cmd(&car, 0, &key, 0.4), &mut roster, 2, Instant::now())
                .unwrap_err()
                .0,
            "wrong_tick"
        );
        assert_eq!(
            desk.receive(0, &car, &cmd(&car, 3, &key, 0.4), &mut roster, 2, Instant::now())
                .unwrap_err()
                .0,
            "wrong_tick"
        );
        desk.receive(0, &car, &cmd(&car, 2, &key, 0.4), &mut roster, 2, Instant::now()).unwrap();
        let got = desk.take(0, 2, true);
        assert!(!got.late && !got.missed);
        assert!(!desk.take(0, 3, false).missed);
    }
}
