//! A command's proof: HMAC-SHA256 under the session key over the command's own fields, so that
//! a proof read off the wire proves nothing for any other command (another tick, input, car,
//! race or key). The agent signs ([`seal`]), the server checks ([`verifies`]); both go through
//! [`signed_bytes`], the one byte layout of the protocol (`docs/protocol.md` §3.4):
//!
//! ```text
//! "pitwall-command-v2"  u8 len(race) race  u8 len(car) car  u64 tick  f64 d  f64 delta
//! u8 len(status) status  f64 solve_ms  u64 inner_iterations  u64 outer_iterations
//! ```
//!
//! Integers big-endian, floats as their IEEE-754 binary64 bits big-endian: the sender signs
//! the very values it writes into the JSON, which round-trip exactly, so the receiver
//! recomputes the same bytes from what it parsed. Pure: no I/O, no clock.

use hmac::{Hmac, Mac};
use sha2::Sha256;

use super::agent_to_server::Command;
use super::keys::RaceId;

/// What every signed input starts with: a proof of anything else of the protocol (should
/// another message be signed one day) can never pass for a command's.
pub const DOMAIN: &[u8] = b"pitwall-command-v2";

/// The length of a proof: 32 bytes of HMAC-SHA256 as lowercase hex.
pub const PROOF_LEN: usize = 64;

type HmacSha256 = Hmac<Sha256>;

/// The bytes a command's proof is the MAC of, for a command of race `race` (its `proof`
/// field is not part of them).
pub fn signed_bytes(race: &RaceId, cmd: &Command) -> Vec<u8> {
    let mut b = Vec::with_capacity(DOMAIN.len() + 160);
    b.extend_from_slice(DOMAIN);
    // Ids are at most 64 bytes (`keys::MAX_ID_LEN`) and status names a dozen: each length
    // fits its byte.
    let short = |b: &mut Vec<u8>, s: &str| {
        b.push(s.len() as u8);
        b.extend_from_slice(s.as_bytes());
    };
    short(&mut b, race.as_str());
    short(&mut b, cmd.car.as_str());
    b.extend_from_slice(&cmd.tick.to_be_bytes());
    b.extend_from_slice(&cmd.input[0].to_bits().to_be_bytes());
    b.extend_from_slice(&cmd.input[1].to_bits().to_be_bytes());
    short(&mut b, cmd.stats.status.as_str());
    b.extend_from_slice(&cmd.stats.solve_ms.to_bits().to_be_bytes());
    b.extend_from_slice(&cmd.stats.inner_iterations.to_be_bytes());
    b.extend_from_slice(&cmd.stats.outer_iterations.to_be_bytes());
    b
}

fn mac(key: &str, race: &RaceId, cmd: &Command) -> HmacSha256 {
    // HMAC takes a key of any length: this cannot fail.
    let mut m = HmacSha256::new_from_slice(key.as_bytes()).expect("HMAC accepts any key length");
    m.update(&signed_bytes(race, cmd));
    m
}

/// The proof of `cmd` under session key `key`: 64 lowercase hex characters.
pub fn sign(key: &str, race: &RaceId, cmd: &Command) -> String {
    const DIGITS: &[u8; 16] = b"0123456789abcdef";
    let tag = mac(key, race, cmd).finalize().into_bytes();
    let mut hex = String::with_capacity(PROOF_LEN);
    for byte in tag {
        hex.push(char::from(DIGITS[usize::from(byte >> 4)]));
        hex.push(char::from(DIGITS[usize::from(byte & 0xf)]));
    }
    hex
}

/// Sets `cmd.proof` to its proof under `key`: the last thing done to a command before it is
/// encoded.
pub fn seal(cmd: &mut Command, key: &str, race: &RaceId) {
    cmd.proof = sign(key, race, cmd);
}

/// Whether `cmd.proof` is the MAC of `cmd` under `key`. Compared in constant time, so that
/// the time of a refusal says nothing about how much of a forgery was right; a proof that is
/// not 64 lowercase hex characters is refused before any MAC is computed.
pub fn verifies(key: &str, race: &RaceId, cmd: &Command) -> bool {
    match unhex(&cmd.proof) {
        Some(tag) => mac(key, race, cmd).verify_slice(&tag).is_ok(),
        None => false,
    }
}

/// The 32 bytes of a proof, or None unless it is exactly 64 lowercase hex digits.
fn unhex(proof: &str) -> Option<[u8; 32]> {
    let digits = proof.as_bytes();
    if digits.len() != PROOF_LEN {
        return None;
    }
    let nibble = |c: u8| match c {
        b'0'..=b'9' => Some(c - b'0'),
        b'a'..=b'f' => Some(c - b'a' + 10),
        _ => None,
    };
    let mut out = [0u8; 32];
    for (o, pair) in out.iter_mut().zip(digits.chunks_exact(2)) {
        *o = nibble(pair[0])? << 4 | nibble(pair[1])?;
    }
    Some(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::proto::{CarId, SolveStats, SolveStatus, Version};

    const KEY: &str = "9f3c2a7be01d44c58a6e0b1f2d3c4e5a";
    const INPUT: &str = "70697477616c6c2d636f6d6d616e642d76321870617065722d747261636b312d6f627374\
                         61636c65732d31057061706572000000000000002a3fe6666666666666bfbeb851eb851e\
                         b80e6d61785f697465726174696f6e73400a00000000000000000000000000780000000000\
                         000001";
    const PROOF_42: &str = "881380c34d0109e804b4b863c5c1da1d7c8ad1d58bbec350e98677e3da9fb3cc";
    const PROOF_43: &str = "13692512f826fb7352385c3aacb5e906e109e073a174f95f5a93b26138bc5165";

    fn race() -> RaceId {
        RaceId::new("paper-track1-obstacles-1").unwrap()
    }

    /// The command of the protocol's test vector, unsigned.
    fn command() -> Command {
        Command {
            v: Version,
            car: CarId::new("paper").unwrap(),
            tick: 42,
            input: [0.7, -0.12],
            stats: SolveStats {
                status: SolveStatus::MaxIterations,
                solve_ms: 3.25,
                inner_iterations: 120,
                outer_iterations: 1,
            },
            proof: String::new(),
        }
    }

    fn hex(bytes: &[u8]) -> String {
        bytes.iter().map(|b| format!("{b:02x}")).collect()
    }

    #[test]
    fn the_test_vector_of_the_protocol_is_reproduced_exactly() {
        let mut cmd = command();
        assert_eq!(hex(&signed_bytes(&race(), &cmd)), INPUT);
        assert_eq!(sign(KEY, &race(), &cmd), PROOF_42);
        cmd.tick = 43;
        assert_eq!(sign(KEY, &race(), &cmd), PROOF_43);
        // Through the wire: the proof of the decoded command is the proof of the sent one.
        seal(&mut cmd, KEY, &race());
        let back: Command = crate::proto::decode(&crate::proto::encode(&cmd)).unwrap();
        assert!(verifies(KEY, &race(), &back));
    }

    /// A named change to a signed command.
    type Change = (&'static str, Box<dyn Fn(&mut Command)>);

    #[test]
    fn a_proof_for_one_command_proves_no_other() {
        let mut signed = command();
        seal(&mut signed, KEY, &race());
        assert!(verifies(KEY, &race(), &signed));
        let changed: Vec<Change> = vec![
            ("tick 43", Box::new(|c| c.tick = 43)),
            ("another d", Box::new(|c| c.input[0] = 0.0)),
            ("another delta", Box::new(|c| c.input[1] = 0.12)),
            ("another car", Box::new(|c| c.car = CarId::new("paper2").unwrap())),
            ("another status", Box::new(|c| c.stats.status = SolveStatus::Converged)),
            ("another solve time", Box::new(|c| c.stats.solve_ms = 3.5)),
            ("other iterations", Box::new(|c| c.stats.inner_iterations = 121)),
            ("other outer iterations", Box::new(|c| c.stats.outer_iterations = 2)),
        ];
        for (what, change) in changed {
            let mut c = signed.clone();
            change(&mut c);
            assert!(!verifies(KEY, &race(), &c), "{what}");
        }
        let other_race = RaceId::new("paper-track1-obstacles-2").unwrap();
        assert!(!verifies(KEY, &other_race, &signed), "another race");
        assert!(!verifies("9f3c2a7be01d44c58a6e0b1f2d3c4e5b", &race(), &signed), "another key");
        // The key itself, or anything that is not the MAC's 64 lowercase hex digits, fails.
        for proof in [KEY.to_owned(), PROOF_42.to_uppercase(), PROOF_42[..62].into(), "".into()] {
            let mut c = signed.clone();
            c.proof = proof;
            assert!(!verifies(KEY, &race(), &c), "{}", c.proof);
        }
    }
}
