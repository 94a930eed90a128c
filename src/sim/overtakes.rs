//! Overtakes: changes of race order between two running cars.
//!
//! Race order is race distance: the arc length a car has covered from the start line, its
//! grid slot behind the line counted negative (`−GRID_SPACING_M · (slot + 1)`), plus the
//! progress credited since. A pair has a *clear* leader once one is ahead by more than
//! [`CLEAR_M`] (about a car length); an overtake is the clear leader changing. The hysteresis
//! keeps two cars side by side from counting a pass every tick, and only running cars are
//! compared, so a retirement never counts as one. Passing a car a lap down does not change
//! race order and is not an overtake.

use super::events::{EventKind, RaceEvent};

/// How far ahead (m of race distance) a car must be to lead a pair.
pub const CLEAR_M: f64 = 0.5;

/// One car as the tracker sees it at a tick.
#[derive(Debug, Clone, Copy)]
pub(super) struct PassView<'a> {
    /// Race distance (m).
    pub distance: f64,
    pub running: bool,
    pub id: &'a str,
    /// Laps completed.
    pub laps: u32,
}

/// Clear leaders of every pair, `leader[i * n + j]` for `i < j`: +1 `i`, −1 `j`, 0 neither yet.
#[derive(Debug, Clone, Default)]
pub(super) struct PassTracker {
    n: usize,
    leader: Vec<i8>,
}

impl PassTracker {
    /// From the race distances at the start (the grid).
    pub fn new(distances: &[f64]) -> Self {
        let n = distances.len();
        let mut t = Self { n, leader: vec![0; n * n] };
        for i in 0..n {
            for j in i + 1..n {
                t.leader[i * n + j] = clear(distances[i] - distances[j]);
            }
        }
        t
    }

    /// One tick: per car its race distance, whether it runs, its id (for the events) and the
    /// laps it has completed. Pushes an [`EventKind::Overtake`] per change of clear leader and
    /// adds, per car, the overtakes it made into `made`.
    pub fn update(
        &mut self,
        t_s: f64,
        cars: &[PassView<'_>],
        made: &mut [u32],
        events: &mut Vec<RaceEvent>,
    ) {
        let n = self.n;
        for i in 0..n {
            for j in i + 1..n {
                if !(cars[i].running && cars[j].running) {
                    continue;
                }
                let now = clear(cars[i].distance - cars[j].distance);
                let was = &mut self.leader[i * n + j];
                if now == 0 || now == *was {
                    continue;
                }
                if *was != 0 {
                    let (car, passed) = if now > 0 { (i, j) } else { (j, i) };
                    made[car] += 1;
                    events.push(RaceEvent {
                        t_s,
                        kind: EventKind::Overtake {
                            car: cars[car].id.to_owned(),
                            passed: cars[passed].id.to_owned(),
                            lap: cars[car].laps + 1,
                        },
                    });
                }
                *was = now;
            }
        }
    }
}

fn clear(gap: f64) -> i8 {
    if gap > CLEAR_M {
        1
    } else if gap < -CLEAR_M {
        -1
    } else {
        0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_pass_counts_once_and_side_by_side_does_not_flicker() {
        let mut t = PassTracker::new(&[0.0, -0.6, -1.2]);
        let view = |d: [f64; 3], running: [bool; 3]| -> Vec<PassView<'static>> {
            let ids = ["a", "b", "c"];
            (0..3)
                .map(|i| PassView { distance: d[i], running: running[i], id: ids[i], laps: 0 })
                .collect()
        };
        let mut made = [0; 3];
        let mut ev = Vec::new();
        // b draws alongside a, then dices within the margin: nothing yet.
        for gap in [0.3, -0.2, 0.4, -0.4] {
            t.update(1.0, &view([10.0, 10.0 + gap, 5.0], [true; 3]), &mut made, &mut ev);
        }
        assert!(ev.is_empty());
        // b clears a: one overtake.
        t.update(2.0, &view([10.0, 10.8, 5.0], [true; 3]), &mut made, &mut ev);
        t.update(2.1, &view([10.0, 11.0, 5.0], [true; 3]), &mut made, &mut ev);
        assert_eq!(made, [0, 1, 0]);
        assert!(
            matches!(&ev[0].kind, EventKind::Overtake { car, passed, lap: 1 } if car == "b" && passed == "a")
        );
        // c passes a while a is retired: not an overtake.
        t.update(3.0, &view([10.0, 12.0, 11.0], [false, true, true]), &mut made, &mut ev);
        assert_eq!(ev.len(), 1);
    }
}
