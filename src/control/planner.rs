//! The reference generator of the paper, eq. (6): project the car onto the centre line, take
//! the sample P ahead as the NMPC's target p_d, and give every stage of the horizon the centre
//! of its track corridor p'_k (the projection of the previous plan's position p_k), for the
//! corridor constraint ‖p_k − p'_k‖² ≤ (R_g − R_c)² of problem (7).
//!
//! Each call is O(N × window): the nearest-sample searches are windowed around the last index
//! (the car's, then the previous stage's) with the track's global fallback. [`Reference`] is
//! sized on the first call and reused: nothing is allocated after that.

use crate::track::Track;

/// What the NMPC needs from the reference generator at one control step.
#[derive(Debug, Clone, Default)]
pub struct Reference {
    /// Nearest centre-line sample to the car (eq. 6).
    pub i_star: usize,
    /// The car's projection p' = p^c_{i*}.
    pub p_prime: [f64; 2],
    /// The target p_d = p^c_{i* + P}.
    pub p_d: [f64; 2],
    /// Corridor centres p'_k, one per stage k = 1..N.
    pub centres: Vec<[f64; 2]>,
    /// Corridor half-widths R_g at the centres (the narrower side); the NMPC subtracts R_c.
    pub radii: Vec<f64>,
}

/// Eq. (6) with memory of the last index, for the windowed search.
#[derive(Debug, Clone)]
pub struct ReferenceGenerator {
    lookahead: usize,
    horizon: usize,
    last: Option<usize>,
}

impl ReferenceGenerator {
    /// `lookahead` is the paper's P in samples (90 at 0.1 m: 9 m), `horizon` its N.
    pub fn new(lookahead: usize, horizon: usize) -> Self {
        Self { lookahead, horizon, last: None }
    }

    pub fn lookahead(&self) -> usize {
        self.lookahead
    }

    pub fn horizon(&self) -> usize {
        self.horizon
    }

    /// The car's last nearest sample, the hint of the next search.
    pub fn last_index(&self) -> Option<usize> {
        self.last
    }

    /// Forgets the last index: the next search is global (a new race, a teleported car).
    pub fn reset(&mut self) {
        self.last = None;
    }

    /// Fills `out` for the car at `p`, given the previous plan's predicted positions
    /// `plan` = p_1..p_N.
    ///
    /// A plan shorter than N (empty on the first call) is completed with the last stage's
    /// corridor centre (i* itself when empty): a corridor that does not move is the cautious
    /// guess for stages nothing is known about yet.
    ///
    /// The stage indices only move forward along the lap: a projection that falls behind the
    /// previous stage's (a plan that slows down, jitter across a sample) keeps the previous
    /// one. That only shifts the centre along the line by a fraction of a sample, and the
    /// distance to it is never smaller than to the line, so the corridor stays conservative.
    pub fn update(&mut self, track: &Track, p: [f64; 2], plan: &[[f64; 2]], out: &mut Reference) {
        let k_len = track.len();
        let i_star = track.nearest_index(p, self.last);
        self.last = Some(i_star);
        out.i_star = i_star;
        out.p_prime = track.point(i_star);
        out.p_d = track.point(i_star + self.lookahead);

        // Sized once; `resize` to the same length neither allocates nor shrinks capacity.
        out.centres.resize(self.horizon, [0.0; 2]);
        out.radii.resize(self.horizon, 0.0);

        let mut prev = i_star;
        for k in 0..self.horizon {
            if let Some(&pk) = plan.get(k) {
                let i = track.nearest_index_near(pk, prev);
                // Wrap-aware step in samples, in (−K/2, K/2].
                let step = (i + k_len - prev) % k_len;
                if step <= k_len / 2 {
                    prev = i;
                }
            }
            out.centres[k] = track.point(prev);
            out.radii[k] = track.width_left(prev).min(track.width_right(prev));
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn track(text: &str) -> Track {
        Track::from_csv_str("t", text, Track::DEFAULT_SPACING).expect("paper track loads")
    }

    fn tracks() -> [Track; 3] {
        [
            track(include_str!("../../tracks/paper-track1.csv")),
            track(include_str!("../../tracks/paper-track2.csv")),
            track(include_str!("../../tracks/paper-track3.csv")),
        ]
    }

    fn dist(a: [f64; 2], b: [f64; 2]) -> f64 {
        (a[0] - b[0]).hypot(a[1] - b[1])
    }

    /// A plan along the centre line, 3 samples (0.3 m) per stage from sample `i0`, offset
    /// sideways by `lateral`.
    fn plan_along(t: &Track, i0: usize, n: usize, lateral: f64) -> Vec<[f64; 2]> {
        (1..=n)
            .map(|k| {
                let i = i0 + 3 * k;
                let (p, (s, c)) = (t.point(i), t.heading(i).sin_cos());
                [p[0] - lateral * s, p[1] + lateral * c]
            })
            .collect()
    }

    #[test]
    fn target_is_p_samples_ahead() {
        for t in tracks() {
            let mut g = ReferenceGenerator::new(90, 50);
            let mut r = Reference::default();
            for i in [0, 200, 517, t.len() - 1] {
                let (p, (s, c)) = (t.point(i), t.heading(i).sin_cos());
                g.update(&t, [p[0] - 0.5 * s, p[1] + 0.5 * c], &[], &mut r);
                assert_eq!(r.i_star, i);
                assert_eq!(r.p_prime, p);
                let ahead = t.progress_delta(t.s(r.i_star), t.s(r.i_star + 90));
                assert!((ahead - 9.0).abs() < 0.01, "{}: {ahead}", t.name());
                assert_eq!(r.p_d, t.point(i + 90));
                // The straight-line distance is at most the arc.
                assert!(dist(r.p_d, r.p_prime) <= 90.0 * t.spacing() + 1e-9);
            }
        }
    }

    #[test]
    fn corridor_centres_of_a_plan_on_the_line_are_the_plan() {
        for t in tracks() {
            let mut g = ReferenceGenerator::new(90, 50);
            let mut r = Reference::default();
            for i0 in (0..t.len()).step_by(97) {
                let plan = plan_along(&t, i0, 50, 0.0);
                g.update(&t, t.point(i0), &plan, &mut r);
                for (k, (c, p)) in r.centres.iter().zip(&plan).enumerate() {
                    assert!(dist(*c, *p) < 0.05, "{} i0={i0} k={k}", t.name());
                }
                assert!(r.radii.iter().all(|&w| w == 2.0));
                // Off the line by 1 m, the centres are the plan's feet on the line.
                let plan = plan_along(&t, i0, 50, 1.0);
                g.update(&t, t.point(i0), &plan, &mut r);
                for (k, c) in r.centres.iter().enumerate() {
                    assert!(
                        dist(*c, t.point(i0 + 3 * (k + 1))) < 0.05,
                        "{} i0={i0} k={k}",
                        t.name()
                    );
                }
            }
        }
    }

    #[test]
    fn wraps_around_the_end_of_the_lap() {
        let [t, ..] = tracks();
        let k = t.len();
        let mut g = ReferenceGenerator::new(90, 50);
        let mut r = Reference::default();
        let i0 = k - 40;
        let plan = plan_along(&t, i0, 50, 0.3);
        g.update(&t, t.point(i0), &plan, &mut r);
        assert_eq!(r.i_star, i0);
        assert_eq!(r.p_d, t.point(50));
        for (j, c) in r.centres.iter().enumerate() {
            assert!(dist(*c, t.point(i0 + 3 * (j + 1))) < 0.05, "stage {j}");
        }
        // The stages cross the start line (index 0) without going backwards.
        assert_eq!(r.centres[13], t.point(2));
        assert!(r.centres[12][0] < 0.0 && r.centres[14][0] > r.centres[13][0]);
    }

    #[test]
    fn short_or_empty_plans_hold_the_last_centre() {
        let [_, t, _] = tracks();
        let mut g = ReferenceGenerator::new(90, 50);
        let mut r = Reference::default();
        g.update(&t, t.point(300), &[], &mut r);
        assert_eq!(r.centres.len(), 50);
        assert!(r.centres.iter().all(|&c| c == t.point(300)));
        let plan = plan_along(&t, 300, 10, 0.0);
        g.update(&t, t.point(300), &plan, &mut r);
        assert!(dist(r.centres[9], plan[9]) < 0.05);
        assert!(r.centres[10..].iter().all(|&c| c == r.centres[9]));
    }

    #[test]
    fn a_plan_that_stands_still_or_backs_up_keeps_its_index() {
        let [t, ..] = tracks();
        let mut g = ReferenceGenerator::new(90, 5);
        let mut r = Reference::default();
        let back = [t.point(500), t.point(499), t.point(498), t.point(505), t.point(505)];
        g.update(&t, t.point(500), &back, &mut r);
        assert_eq!(
            r.centres,
            [t.point(500), t.point(500), t.point(500), t.point(505), t.point(505)]
        );
    }

    #[test]
    fn no_allocation_after_the_first_call() {
        let [_, _, t] = tracks();
        let mut g = ReferenceGenerator::new(90, 50);
        let mut r = Reference::default();
        g.update(&t, t.point(0), &[], &mut r);
        let caps = (r.centres.capacity(), r.radii.capacity());
        let ptrs = (r.centres.as_ptr(), r.radii.as_ptr());
        for i in (0..2 * t.len()).step_by(7) {
            let plan = plan_along(&t, i, 50, 0.2);
            g.update(&t, t.point(i), &plan[..(i % 51)], &mut r);
            assert_eq!((r.centres.capacity(), r.radii.capacity()), caps);
            assert_eq!((r.centres.as_ptr(), r.radii.as_ptr()), ptrs);
            assert_eq!((r.centres.len(), r.radii.len()), (50, 50));
        }
    }

    #[test]
    fn reset_forgets_the_last_index() {
        let [t, ..] = tracks();
        let mut g = ReferenceGenerator::new(90, 50);
        let mut r = Reference::default();
        g.update(&t, t.point(100), &[], &mut r);
        assert_eq!(g.last_index(), Some(100));
        g.reset();
        assert_eq!(g.last_index(), None);
        // Far from the old hint: found by the global search either way.
        g.update(&t, t.point(700), &[], &mut r);
        assert_eq!(r.i_star, 700);
    }
}
