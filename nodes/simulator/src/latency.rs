//! Loop-latency statistics: sample published → command received back [µs].

/// Collected latencies, with percentiles on demand.
#[derive(Debug, Clone, Default)]
pub struct LatencyStats {
    us: Vec<u32>,
}

/// Percentiles of a set of latencies [µs].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Percentiles {
    /// Number of samples.
    pub count: usize,
    /// Median [µs].
    pub p50: u32,
    /// 99th percentile [µs].
    pub p99: u32,
    /// Maximum [µs].
    pub max: u32,
}

impl LatencyStats {
    /// Empty.
    pub fn new() -> Self {
        Self::default()
    }

    /// Adds one latency [µs].
    pub fn record(&mut self, us: u32) {
        self.us.push(us);
    }

    /// Number recorded.
    pub fn len(&self) -> usize {
        self.us.len()
    }

    /// Whether none were recorded.
    pub fn is_empty(&self) -> bool {
        self.us.is_empty()
    }

    /// Writes every latency [µs], one per line, in the order recorded.
    pub fn write_lines(&self, path: &std::path::Path) -> std::io::Result<()> {
        let mut s = String::with_capacity(self.us.len() * 5);
        for v in &self.us {
            s.push_str(&v.to_string());
            s.push('\n');
        }
        std::fs::write(path, s)
    }

    /// Nearest-rank percentiles, `None` when empty.
    pub fn percentiles(&self) -> Option<Percentiles> {
        if self.us.is_empty() {
            return None;
        }
        let mut v = self.us.clone();
        v.sort_unstable();
        let rank = |p: f64| v[((p * v.len() as f64).ceil() as usize).clamp(1, v.len()) - 1];
        Some(Percentiles {
            count: v.len(),
            p50: rank(0.50),
            p99: rank(0.99),
            max: *v.last().unwrap(),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nearest_rank_percentiles() {
        let mut s = LatencyStats::new();
        assert!(s.percentiles().is_none());
        for us in (1..=100).rev() {
            s.record(us);
        }
        let p = s.percentiles().unwrap();
        assert_eq!((p.count, p.p50, p.p99, p.max), (100, 50, 99, 100));
    }
}
