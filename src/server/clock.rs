//! The realtime clock's period, pure: the caller passes the instants, so the rule is a unit
//! test. Ticks keep a fixed schedule, one every Ts of wall time from the first; a server that
//! falls behind (a step, a publication or the machine took longer than what was left of the
//! period) does not catch up with a burst of ticks no agent could answer, but starts the next
//! period from now.

use std::time::{Duration, Instant};

/// When the tick after the one due at `last` is due, the server being done with that tick at
/// `now`: `last + ts` while that is still ahead, else `now + ts`.
pub fn next_deadline(last: Instant, now: Instant, ts: Duration) -> Instant {
    let due = last + ts;
    if due <= now {
        now + ts
    } else {
        due
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const TS: Duration = Duration::from_millis(50);

    fn ms(n: u64) -> Duration {
        Duration::from_millis(n)
    }

    #[test]
    fn on_time_the_schedule_is_every_ts_from_the_first_deadline() {
        let t0 = Instant::now();
        // Done 10 ms into each period: the next deadline is the schedule's, not now + Ts.
        let mut d = t0 + TS;
        for k in 1..=100u32 {
            d = next_deadline(d, d + ms(10), TS);
            assert_eq!(d, t0 + TS * (k + 1), "tick {k}");
        }
        // Done just before the next deadline: still on the schedule, however little is left.
        let last = t0 + TS;
        assert_eq!(next_deadline(last, last + TS - Duration::from_nanos(1), TS), last + TS);
    }

    #[test]
    fn behind_the_next_period_starts_from_now() {
        let t0 = Instant::now();
        let last = t0 + TS;
        // Done exactly at the next deadline: that deadline is gone, the period starts now.
        assert_eq!(next_deadline(last, last + TS, TS), last + TS + TS);
        // 7.3 periods late: one tick now + Ts, not seven ticks at once to catch up.
        let now = last + ms(365);
        assert_eq!(next_deadline(last, now, TS), now + TS);
        // And from there the schedule is every Ts again, from the new start.
        let next = next_deadline(now + TS, now + TS + ms(5), TS);
        assert_eq!(next, now + TS * 2);
    }
}
