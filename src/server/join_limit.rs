//! The budget of wrong credentials of one car: a guesser of the car's credential gets
//! [`BURST`] guesses at once and [`PER_SECOND`] after that, and a join beyond the budget is
//! refused before its credential is read, with the time after which one will be. A token
//! bucket: pure, the caller passes the time.
//!
//! The budget is the car's, not the guesser's (a default race knows nothing of who sent a
//! query), so a guesser who keeps it empty keeps the car's own agent out while it guesses,
//! as a flood of queries would; what it cannot do is test credentials faster than
//! [`PER_SECOND`]. Only wrong or missing credentials spend it: the car's agent retrying a
//! "taken" refusal with the right one never does.

use std::time::{Duration, Instant};

/// Wrong credentials a car takes at once.
pub const BURST: f64 = 5.0;
/// Wrong credentials a car takes per second, after the burst.
pub const PER_SECOND: f64 = 5.0;

/// One car's budget.
#[derive(Debug, Clone, Copy)]
pub struct Budget {
    /// Guesses left at `at`.
    left: f64,
    at: Option<Instant>,
}

impl Default for Budget {
    fn default() -> Self {
        Self { left: BURST, at: None }
    }
}

impl Budget {
    fn refill(&mut self, now: Instant) {
        if let Some(at) = self.at {
            let grown = now.saturating_duration_since(at).as_secs_f64() * PER_SECOND;
            self.left = (self.left + grown).min(BURST);
        }
        self.at = Some(now);
    }

    /// Whether a credential may be checked at `now`: `Err` with how long until one may.
    pub fn check(&mut self, now: Instant) -> Result<(), Duration> {
        self.refill(now);
        if self.left >= 1.0 {
            return Ok(());
        }
        Err(Duration::from_secs_f64((1.0 - self.left) / PER_SECOND))
    }

    /// A credential checked at `now` was wrong (or missing): one guess spent.
    pub fn spend(&mut self, now: Instant) {
        self.refill(now);
        self.left = (self.left - 1.0).max(0.0);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn five_guesses_at_once_then_five_a_second() {
        let (mut b, t0) = (Budget::default(), Instant::now());
        for _ in 0..5 {
            assert_eq!(b.check(t0), Ok(()));
            b.spend(t0);
        }
        let wait = b.check(t0).unwrap_err();
        assert_eq!(wait, Duration::from_millis(200));
        // A hammering guesser gets nothing more before the wait is over...
        assert!(b.check(t0 + Duration::from_millis(199)).is_err());
        // ...and one guess each fifth of a second after it.
        let t1 = t0 + Duration::from_millis(200);
        assert_eq!(b.check(t1), Ok(()));
        b.spend(t1);
        assert!(b.check(t1 + Duration::from_millis(100)).is_err());
        // An idle second refills the burst, and no more.
        let t2 = t1 + Duration::from_secs(10);
        for _ in 0..5 {
            assert_eq!(b.check(t2), Ok(()));
            b.spend(t2);
        }
        assert!(b.check(t2).is_err());
    }
}
