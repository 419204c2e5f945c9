//! Bounded-memory statistics for real-time loops: a log-linear histogram of durations in µs
//! (HdrHistogram's layout with 5 significant bits: exact below 64 µs, then 32 buckets per
//! power of two, i.e. within 3.2 % — a fixed 1 088-bucket array, whatever the run length).

/// Sub-buckets per power of two (2^5).
const SUB_BITS: u32 = 5;
const SUB: usize = 1 << SUB_BITS;
/// Values up to 2^37 µs (38 h) are bucketed; larger ones land in the last bucket.
const TOP_BIT: u32 = 37;
const BUCKETS: usize = SUB * 2 + (TOP_BIT - SUB_BITS) as usize * SUB;

/// Percentiles of recorded values [µs].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Percentiles {
    /// Number of values.
    pub count: u64,
    /// Median (bucket lower edge: within 3.2 % below 2^37 µs).
    pub p50: u64,
    /// 99th percentile.
    pub p99: u64,
    /// 99.9th percentile.
    pub p999: u64,
    /// Largest value (exact).
    pub max: u64,
}

/// A histogram of durations [µs] in fixed memory; recording is O(1) and allocation-free.
#[derive(Clone)]
pub struct Histogram {
    counts: Box<[u64; BUCKETS]>,
    count: u64,
    max: u64,
    sum: u128,
}

impl Default for Histogram {
    fn default() -> Self {
        Self::new()
    }
}

impl std::fmt::Debug for Histogram {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Histogram")
            .field("count", &self.count)
            .field("percentiles", &self.percentiles())
            .finish()
    }
}

fn bucket(v: u64) -> usize {
    if v < (2 * SUB) as u64 {
        return v as usize;
    }
    let top = 63 - v.leading_zeros(); // ≥ SUB_BITS + 1
    if top > TOP_BIT {
        return BUCKETS - 1;
    }
    let shift = top - SUB_BITS;
    let sub = ((v >> shift) as usize) - SUB; // 0..SUB
    2 * SUB + (top - SUB_BITS - 1) as usize * SUB + sub
}

fn lower_edge(b: usize) -> u64 {
    if b < 2 * SUB {
        return b as u64;
    }
    let k = b - 2 * SUB;
    let top = (k / SUB) as u32 + SUB_BITS + 1;
    let sub = (k % SUB) as u64 + SUB as u64;
    sub << (top - SUB_BITS)
}

impl Histogram {
    /// Empty.
    pub fn new() -> Self {
        Histogram {
            counts: Box::new([0; BUCKETS]),
            count: 0,
            max: 0,
            sum: 0,
        }
    }

    /// Records one value [µs].
    pub fn record(&mut self, us: u64) {
        self.counts[bucket(us)] += 1;
        self.count += 1;
        self.max = self.max.max(us);
        self.sum += us as u128;
    }

    /// Number of values.
    pub fn count(&self) -> u64 {
        self.count
    }

    /// Mean [µs], if any.
    pub fn mean(&self) -> Option<f64> {
        (self.count > 0).then(|| self.sum as f64 / self.count as f64)
    }

    /// Values above `us` (by bucket: exact below 64 µs).
    pub fn count_above(&self, us: u64) -> u64 {
        let b = bucket(us);
        self.counts[b + 1..].iter().sum()
    }

    /// The nearest-rank `p`-quantile (0 < p ≤ 1) as its bucket's lower edge, if any values.
    pub fn quantile(&self, p: f64) -> Option<u64> {
        if self.count == 0 {
            return None;
        }
        let rank = ((p * self.count as f64).ceil() as u64).clamp(1, self.count);
        let mut seen = 0;
        for (b, &c) in self.counts.iter().enumerate() {
            seen += c;
            if seen >= rank {
                return Some(lower_edge(b).min(self.max));
            }
        }
        Some(self.max)
    }

    /// p50, p99, p99.9 and max, if any values.
    pub fn percentiles(&self) -> Option<Percentiles> {
        Some(Percentiles {
            count: self.count,
            p50: self.quantile(0.5)?,
            p99: self.quantile(0.99)?,
            p999: self.quantile(0.999)?,
            max: self.max,
        })
    }

    /// Adds another histogram's values.
    pub fn merge(&mut self, other: &Histogram) {
        for (a, b) in self.counts.iter_mut().zip(other.counts.iter()) {
            *a += b;
        }
        self.count += other.count;
        self.max = self.max.max(other.max);
        self.sum += other.sum;
    }

    /// Forgets every value.
    pub fn clear(&mut self) {
        self.counts.fill(0);
        self.count = 0;
        self.max = 0;
        self.sum = 0;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn buckets_are_monotone_and_within_their_resolution() {
        let mut last = 0;
        for v in (0..200_000u64).chain([1 << 30, (1 << 37) - 1]) {
            let b = bucket(v);
            assert!(b >= last, "{v}");
            last = b;
            let lo = lower_edge(b);
            assert!(lo <= v, "{v}: edge {lo}");
            // Exact below 64, within 1/32 above.
            if v < 64 {
                assert_eq!(lo, v);
            } else {
                assert!((v - lo) as f64 <= v as f64 / 32.0, "{v}: edge {lo}");
            }
        }
        assert_eq!(bucket(u64::MAX), BUCKETS - 1);
    }

    #[test]
    fn quantiles_match_a_sorted_copy_within_the_resolution() {
        let mut h = Histogram::new();
        let mut v: Vec<u64> = (0..10_000u64).map(|i| (i * 7919) % 5003 + 10).collect();
        for &x in &v {
            h.record(x);
        }
        v.sort_unstable();
        for p in [0.5, 0.9, 0.99, 0.999] {
            let exact = v[((p * v.len() as f64).ceil() as usize) - 1];
            let q = h.quantile(p).unwrap();
            assert!(
                q <= exact && (exact - q) as f64 <= exact as f64 / 32.0,
                "{p}: {q} vs {exact}"
            );
        }
        let p = h.percentiles().unwrap();
        assert_eq!(p.max, *v.last().unwrap());
        assert_eq!(p.count, 10_000);
        assert_eq!(h.count_above(5012), 0);
        assert!(Histogram::new().percentiles().is_none());
    }
}
