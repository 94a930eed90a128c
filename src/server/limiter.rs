//! Rate-limited warnings: at most one line per car per period, saying how many more were
//! suppressed since the last one. A flood of bad commands costs the log one line a second per
//! car instead of one per message; the exact counts are in `wire.json`. Pure: the caller
//! passes the time.

use std::time::{Duration, Instant};

/// One warning per car per this long.
pub const WARN_EVERY: Duration = Duration::from_secs(1);

#[derive(Debug, Default, Clone, Copy)]
struct Slot {
    last: Option<Instant>,
    suppressed: u64,
}

/// The warning budget of each car, in starting order.
#[derive(Debug)]
pub struct Limiter {
    every: Duration,
    slots: Vec<Slot>,
}

impl Limiter {
    pub fn new(cars: usize, every: Duration) -> Self {
        Self { every, slots: vec![Slot::default(); cars] }
    }

    /// Car `i` has `n` more things to warn about at `now`: `Some(suppressed)` if a line may be
    /// written now (with how many were suppressed before these since the last line), `None` if
    /// they are counted as suppressed.
    pub fn note(&mut self, i: usize, n: u64, now: Instant) -> Option<u64> {
        let s = &mut self.slots[i];
        if s.last.is_some_and(|t| now.duration_since(t) < self.every) {
            s.suppressed += n;
            return None;
        }
        s.last = Some(now);
        Some(std::mem::take(&mut s.suppressed) + n.saturating_sub(1))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn one_line_per_car_per_period_with_the_count_of_the_rest() {
        let (mut l, t0) = (Limiter::new(2, WARN_EVERY), Instant::now());
        assert_eq!(l.note(0, 1, t0), Some(0));
        for k in 1..=1000u64 {
            assert_eq!(l.note(0, 1, t0 + Duration::from_micros(k)), None);
        }
        // Another car has its own budget.
        assert_eq!(l.note(1, 1, t0), Some(0));
        assert_eq!(l.note(0, 1, t0 + WARN_EVERY), Some(1000));
        assert_eq!(l.note(0, 5, t0 + 2 * WARN_EVERY), Some(4));
    }
}
