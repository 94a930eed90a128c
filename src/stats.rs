//! Small summary statistics for results (solve times, speeds).

use serde::Serialize;

/// Mean, median, 99th percentile and maximum of a sample, in the sample's unit.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct Summary {
    pub mean: f64,
    pub p50: f64,
    pub p99: f64,
    pub max: f64,
}

impl Summary {
    /// Summarises `values` (NaNs are ignored); all zero for an empty sample.
    pub fn of(values: &[f64]) -> Self {
        let mut v: Vec<f64> = values.iter().copied().filter(|x| !x.is_nan()).collect();
        if v.is_empty() {
            return Self::default();
        }
        v.sort_by(f64::total_cmp);
        let mean = v.iter().sum::<f64>() / v.len() as f64;
        Self { mean, p50: quantile(&v, 0.5), p99: quantile(&v, 0.99), max: v[v.len() - 1] }
    }
}

/// Nearest-rank quantile of a sorted, non-empty sample.
pub fn quantile(sorted: &[f64], q: f64) -> f64 {
    let rank = (q * sorted.len() as f64).ceil() as usize;
    sorted[rank.clamp(1, sorted.len()) - 1]
}

/// A summary that takes values one at a time in constant memory: exact count, mean, minimum
/// and maximum; quantiles to within [`LogHistogram::RATIO`] (1 %) of the true value, from
/// log-spaced buckets over [`LogHistogram::LOW`, `LogHistogram::HIGH`). What a race keeps of
/// every car's solve time per tick: a 20-minute race of 16 cars would otherwise hold half a
/// million values (the telemetry on disk still has each one).
#[derive(Debug, Clone, Default)]
pub struct LogHistogram {
    counts: Vec<u32>,
    n: u64,
    sum: f64,
    min: f64,
    max: f64,
}

impl LogHistogram {
    /// Smallest value with a bucket of its own; anything below counts as the minimum.
    pub const LOW: f64 = 1e-3;
    /// Largest bucket edge; anything above counts as the maximum.
    pub const HIGH: f64 = 1e6;
    /// Ratio between bucket edges.
    pub const RATIO: f64 = 1.01;

    fn buckets() -> usize {
        ((Self::HIGH / Self::LOW).ln() / Self::RATIO.ln()).ceil() as usize + 2
    }

    /// Bucket 0 is below LOW, the last one at or above HIGH.
    fn bucket(v: f64) -> usize {
        if v < Self::LOW {
            return 0;
        }
        let k = ((v / Self::LOW).ln() / Self::RATIO.ln()).floor() as usize + 1;
        k.min(Self::buckets() - 1)
    }

    /// Adds `v`; NaN is ignored.
    pub fn add(&mut self, v: f64) {
        if v.is_nan() {
            return;
        }
        if self.counts.is_empty() {
            self.counts = vec![0; Self::buckets()];
            (self.min, self.max) = (v, v);
        }
        self.counts[Self::bucket(v)] += 1;
        self.n += 1;
        self.sum += v;
        (self.min, self.max) = (self.min.min(v), self.max.max(v));
    }

    pub fn count(&self) -> u64 {
        self.n
    }

    /// Nearest-rank quantile: the geometric middle of the bucket that holds it, kept within
    /// the minimum and maximum seen.
    pub fn quantile(&self, q: f64) -> f64 {
        if self.n == 0 {
            return 0.0;
        }
        let rank = ((q * self.n as f64).ceil() as u64).clamp(1, self.n);
        let mut seen = 0u64;
        for (k, &c) in self.counts.iter().enumerate() {
            seen += u64::from(c);
            if seen >= rank {
                if k == 0 {
                    return self.min;
                }
                if k == self.counts.len() - 1 {
                    return self.max;
                }
                let lo = Self::LOW * Self::RATIO.powi(k as i32 - 1);
                return (lo * Self::RATIO.sqrt()).clamp(self.min, self.max);
            }
        }
        self.max
    }

    pub fn summary(&self) -> Summary {
        if self.n == 0 {
            return Summary::default();
        }
        Summary {
            mean: self.sum / self.n as f64,
            p50: self.quantile(0.5),
            p99: self.quantile(0.99),
            max: self.max,
        }
    }
}

/// FNV-1a over 64-bit words: a digest of a trajectory, for determinism checks.
#[derive(Debug, Clone, Copy)]
pub struct Digest(u64);

impl Default for Digest {
    fn default() -> Self {
        Digest(0xcbf2_9ce4_8422_2325)
    }
}

impl Digest {
    pub fn add_f64(&mut self, v: f64) {
        for b in v.to_bits().to_le_bytes() {
            self.0 ^= u64::from(b);
            self.0 = self.0.wrapping_mul(0x0100_0000_01b3);
        }
    }

    pub fn hex(&self) -> String {
        format!("{:016x}", self.0)
    }
}

/// SplitMix64: a stateless hash from a 64-bit key to well-mixed bits. Everything random in
/// pitwall is a pure function of a seed and an index through this, so a race or a fit is the
/// same wherever and in whatever order it is computed.
pub fn splitmix64(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9e37_79b9_7f4a_7c15);
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

/// A uniform number in (0, 1) from the key `(seed, a, b)`.
pub fn hash_uniform(seed: u64, a: u64, b: u64) -> f64 {
    let h = splitmix64(splitmix64(splitmix64(seed) ^ a) ^ b);
    // 53 random bits, shifted off 0.
    ((h >> 11) as f64 + 0.5) / (1u64 << 53) as f64
}

/// A standard normal number from the key `(seed, a, b)` (Box–Muller on two hashed uniforms).
pub fn hash_normal(seed: u64, a: u64, b: u64) -> f64 {
    let u1 = hash_uniform(seed, a, b.wrapping_mul(2));
    let u2 = hash_uniform(seed, a, b.wrapping_mul(2).wrapping_add(1));
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_histogram_agrees_with_the_exact_summary_to_its_resolution() {
        let values: Vec<f64> = (0..10_000)
            .map(|i| 0.05 + (i as f64 * 0.618_034).fract() * (1.0 + (i % 97) as f64))
            .collect();
        let mut h = LogHistogram::default();
        values.iter().for_each(|&v| h.add(v));
        h.add(f64::NAN);
        let (exact, approx) = (Summary::of(&values), h.summary());
        assert_eq!(h.count(), 10_000);
        assert!((exact.mean - approx.mean).abs() < 1e-9 * exact.mean);
        assert_eq!(exact.max, approx.max);
        for (e, a) in [(exact.p50, approx.p50), (exact.p99, approx.p99)] {
            assert!((a / e - 1.0).abs() <= LogHistogram::RATIO - 1.0, "{e} vs {a}");
        }
        let mut tiny = LogHistogram::default();
        [0.0, 0.0, 2e7].iter().for_each(|&v| tiny.add(v));
        assert_eq!((tiny.quantile(0.5), tiny.quantile(1.0)), (0.0, 2e7));
        assert_eq!(LogHistogram::default().summary(), Summary::default());
    }

    #[test]
    fn summary_of_known_sample() {
        let v: Vec<f64> = (1..=100).map(f64::from).collect();
        let s = Summary::of(&v);
        assert_eq!((s.mean, s.p50, s.p99, s.max), (50.5, 50.0, 99.0, 100.0));
        assert_eq!(Summary::of(&[]), Summary::default());
    }

    #[test]
    fn digest_sees_one_bit() {
        let (mut a, mut b) = (Digest::default(), Digest::default());
        a.add_f64(1.0);
        b.add_f64(f64::from_bits(1.0f64.to_bits() + 1));
        assert_ne!(a.hex(), b.hex());
    }

    #[test]
    fn hashed_normals_have_unit_moments_and_are_pure() {
        let n = 20_000u64;
        let v: Vec<f64> = (0..n).map(|i| hash_normal(7, i, 3)).collect();
        let mean = v.iter().sum::<f64>() / n as f64;
        let var = v.iter().map(|x| (x - mean) * (x - mean)).sum::<f64>() / n as f64;
        assert!(mean.abs() < 0.03, "mean {mean}");
        assert!((var - 1.0).abs() < 0.04, "variance {var}");
        assert_eq!(hash_normal(7, 5, 3), hash_normal(7, 5, 3));
        assert_ne!(hash_normal(7, 5, 3), hash_normal(8, 5, 3));
        assert!((0..1000).all(|i| (0.0..1.0).contains(&hash_uniform(1, i, 0))));
    }
}
