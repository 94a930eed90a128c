//! The race keys of a scenario: the clock (`clock`), the `[rules]` table and the cars'
//! credentials, checked into the values `sim::RaceRules` and the race session take.
//!
//! Every key is optional, so that the paper's six scenarios (written before races existed) run
//! as they are: lockstep, contacts recorded but never retiring a car, and the world's defaults
//! for the grace period, missed ticks and stuck cars.

use std::fmt;

use super::error::{ConfigError, Doc};
use super::locate::keys;
use super::raw::{ContactMode, RawRules};
use super::Scenario;
use crate::sim::rules::{DEFAULT_FRICTION, DEFAULT_RESTITUTION};
use crate::sim::{ContactPolicy, RaceRules};

/// The scenario's `[rules]`, checked.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RulesConfig {
    pub contact: ContactPolicy,
    /// After the leader finishes, the others have this long to finish (s).
    pub grace_s: f64,
    /// A car with more missed ticks than this in a row is retired.
    pub max_missed_ticks: u32,
    /// A car that gains less than half a metre of progress in this long (s) is retired.
    pub stuck_after_s: f64,
    /// Lockstep only: how long (ms of wall-clock time) the server waits for a car's command
    /// before it holds the last one and counts a miss.
    pub tick_timeout_ms: u64,
    /// Time penalties for the car at fault in a car–car contact (s; 0: none).
    pub rear_end_penalty_s: f64,
    pub blocking_penalty_s: f64,
}

/// The longest lockstep wait allowed (ms): ten minutes is already a stalled race, and a bound
/// keeps the value convertible into any timer.
const MAX_TICK_TIMEOUT_MS: u64 = 600_000;

/// The key that says who may drive a car (issue 7 checks it at `join/<car>`). Its `Debug`
/// does not print it, so that logging a scenario does not leak it.
#[derive(Clone, PartialEq, Eq)]
pub struct Credential(String);

impl Credential {
    pub fn as_str(&self) -> &str {
        &self.0
    }
}

impl fmt::Debug for Credential {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str("Credential(<redacted>)")
    }
}

pub(super) fn rules(doc: &Doc<'_>, raw: &RawRules) -> Result<RulesConfig, ConfigError> {
    let contact = contact(doc, raw)?;
    for (key, v) in [("grace_s", raw.grace_s), ("stuck_after_s", raw.stuck_after_s)] {
        let ok = v.is_finite() && if key == "grace_s" { v >= 0.0 } else { v > 0.0 };
        if !ok {
            let bound = if key == "grace_s" { ">= 0" } else { "> 0" };
            let msg = format!("must be a finite number of seconds {bound} (got {v})");
            return Err(doc.invalid(&keys!["rules", key], msg));
        }
    }
    for (key, v) in [
        ("rear_end_penalty_s", raw.rear_end_penalty_s),
        ("blocking_penalty_s", raw.blocking_penalty_s),
    ] {
        if !(v.is_finite() && v >= 0.0) {
            let msg =
                format!("must be a finite number of seconds >= 0 (got {v}); 0 gives no penalty");
            return Err(doc.invalid(&keys!["rules", key], msg));
        }
    }
    let timeout = raw.tick_timeout_ms;
    if !(1..=MAX_TICK_TIMEOUT_MS).contains(&timeout) {
        let msg = format!(
            "must be between 1 and {MAX_TICK_TIMEOUT_MS} ms (got {timeout}); the default, \
             2000, lets a slow agent stall a lockstep race for 2 s before a miss is counted"
        );
        return Err(doc.invalid(&keys!["rules", "tick_timeout_ms"], msg));
    }
    Ok(RulesConfig {
        contact,
        grace_s: raw.grace_s,
        max_missed_ticks: raw.max_missed_ticks,
        stuck_after_s: raw.stuck_after_s,
        tick_timeout_ms: timeout,
        rear_end_penalty_s: raw.rear_end_penalty_s,
        blocking_penalty_s: raw.blocking_penalty_s,
    })
}

/// The contact policy: its mode and the keys that go with it, each refused under a mode that
/// does not read it (surely a mistake) or outside its range.
fn contact(doc: &Doc<'_>, raw: &RawRules) -> Result<ContactPolicy, ConfigError> {
    let mode = match raw.contact {
        ContactMode::Ghost => "\"ghost\" (the default)",
        ContactMode::Retire => "\"retire\"",
        ContactMode::Physical => "\"physical\"",
    };
    let misplaced = |key: &str, wanted: &str| {
        let msg = format!(
            "{key} is only read with contact = \"{wanted}\", and these rules say contact = \
             {mode}: remove it or set contact = \"{wanted}\""
        );
        doc.invalid(&keys!["rules", key], msg)
    };
    if raw.contact != ContactMode::Retire && raw.contact_threshold_m.is_some() {
        // As worded since the threshold was the only such key.
        let msg = format!(
            "a contact threshold is only read with contact = \"retire\", and these rules say \
             contact = {mode}: remove it or set contact = \"retire\""
        );
        return Err(doc.invalid(&keys!["rules", "contact_threshold_m"], msg));
    }
    if raw.contact != ContactMode::Physical {
        for (key, set) in [
            ("restitution", raw.restitution.is_some()),
            ("friction", raw.friction.is_some()),
            ("walls", raw.walls.is_some()),
        ] {
            if set {
                return Err(misplaced(key, "physical"));
            }
        }
    }
    Ok(match raw.contact {
        ContactMode::Ghost => ContactPolicy::Ghost,
        ContactMode::Retire => {
            let threshold_m = raw.contact_threshold_m.unwrap_or(DEFAULT_CONTACT_THRESHOLD_M);
            if !(threshold_m.is_finite() && threshold_m >= 0.0) {
                let msg = format!(
                    "must be a finite penetration depth in metres >= 0 (got {threshold_m}); \
                     0 retires a car at the first touch"
                );
                return Err(doc.invalid(&keys!["rules", "contact_threshold_m"], msg));
            }
            ContactPolicy::Retire { threshold_m }
        }
        ContactMode::Physical => {
            let restitution = raw.restitution.unwrap_or(DEFAULT_RESTITUTION);
            if !(0.0..=1.0).contains(&restitution) {
                let msg = format!(
                    "must be a coefficient of restitution in [0, 1] (got {restitution}); 0 \
                     gives no rebound, 1 an elastic one"
                );
                return Err(doc.invalid(&keys!["rules", "restitution"], msg));
            }
            let friction = raw.friction.unwrap_or(DEFAULT_FRICTION);
            if !(friction.is_finite() && friction >= 0.0) {
                let msg = format!(
                    "must be a finite Coulomb friction coefficient >= 0 (got {friction}); 0 \
                     is a frictionless contact"
                );
                return Err(doc.invalid(&keys!["rules", "friction"], msg));
            }
            ContactPolicy::Physical { restitution, friction, walls: raw.walls.unwrap_or(false) }
        }
    })
}

/// Penetration (m) beyond which contact retires a car under `contact = "retire"`, when the
/// scenario does not say: 2 cm, deeper than the collision geometry's numerical noise, shallow
/// enough that any real touch counts.
pub const DEFAULT_CONTACT_THRESHOLD_M: f64 = 0.02;

/// A credential as written: refused when empty or padded, which is surely a typo that would
/// lock the car's own agent out.
pub(super) fn credential(
    doc: &Doc<'_>,
    car: usize,
    written: Option<&str>,
) -> Result<Option<Credential>, ConfigError> {
    let Some(c) = written else { return Ok(None) };
    if c.is_empty() || c.trim() != c || c.chars().any(char::is_control) {
        let msg = "must be a non-empty string without surrounding spaces or control \
                   characters (or leave it out for a car anyone may drive)";
        return Err(doc.invalid(&keys!["cars", car, "credential"], msg));
    }
    Ok(Some(Credential(c.to_owned())))
}

impl Scenario {
    /// The same race with another seed: `seed` set and written into the source text (the
    /// scenario as run), so that the run folder records the seed the race ran with.
    pub fn with_seed(mut self, seed: u64) -> Scenario {
        if let Ok(mut doc) = self.source.parse::<toml_edit::DocumentMut>() {
            doc["seed"] = toml_edit::value(seed as i64);
            self.source = doc.to_string();
        }
        self.seed = seed;
        self
    }

    /// The source text with every `cars[].credential` replaced by `"<redacted>"`, comments and
    /// layout kept: the scenario as run, fit for a run folder that others will read.
    pub fn redacted_source(&self) -> String {
        if self.cars.iter().all(|c| c.credential.is_none()) {
            return self.source.clone();
        }
        let Ok(mut doc) = self.source.parse::<toml_edit::DocumentMut>() else {
            // It parsed when it was loaded; if it somehow does not now, leak nothing.
            return "# scenario text withheld: it holds credentials\n".to_owned();
        };
        let redact = |t: &mut dyn toml_edit::TableLike| {
            if let Some(v) = t.get_mut("credential") {
                let decor = v.as_value().map(|v| v.decor().clone());
                *v = toml_edit::value("<redacted>");
                if let (Some(d), Some(v)) = (decor, v.as_value_mut()) {
                    *v.decor_mut() = d;
                }
            }
        };
        match doc.get_mut("cars") {
            Some(toml_edit::Item::ArrayOfTables(a)) => a.iter_mut().for_each(|t| redact(t)),
            Some(toml_edit::Item::Value(toml_edit::Value::Array(a))) => {
                for v in a.iter_mut() {
                    if let Some(t) = v.as_inline_table_mut() {
                        redact(t);
                    }
                }
            }
            _ => {}
        }
        doc.to_string()
    }

    /// The world's rules for this scenario: its length, time limit and `[rules]`; the rest
    /// (stuck progress, steering stop, near-miss margin) at the world's defaults.
    pub fn race_rules(&self) -> RaceRules {
        RaceRules {
            ts: self.ts,
            laps: Some(self.laps),
            time_limit_s: self.time_limit_s,
            grace_s: self.rules.grace_s,
            contact: self.rules.contact,
            max_missed_ticks: self.rules.max_missed_ticks,
            stuck_after_s: self.rules.stuck_after_s,
            rear_end_penalty_s: self.rules.rear_end_penalty_s,
            blocking_penalty_s: self.rules.blocking_penalty_s,
            ..RaceRules::default()
        }
    }
}
