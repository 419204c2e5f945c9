//! Sequence-number gap tracking: per topic and publisher, the last sequence number seen, and
//! how many were missing or repeated.
//!
//! DDS numbers the samples of each writer 1, 2, 3, …; the recorder stores that number in the
//! MCAP `sequence` field. A jump of `k > 1` between consecutive samples of one writer is one
//! *gap* of `k − 1` *missing* samples; a number not above the last one is a *duplicate* (a
//! repeated or out-of-order sample). Several publishers on one topic (e.g. `/diagnostics`)
//! are told apart by a writer key; in a file, where the writer is not recorded, use one key
//! (0) and read the counts of multi-publisher topics with care.

use std::collections::BTreeMap;

/// Counts of one topic (summed over its writers).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct GapStats {
    /// Samples observed.
    pub messages: u64,
    /// Jumps of more than 1 in the sequence number.
    pub gaps: u64,
    /// Sequence numbers skipped by those jumps (samples lost).
    pub missing: u64,
    /// Samples whose number was not above the last one of their writer.
    pub duplicates: u64,
    /// Distinct writers seen.
    pub writers: u64,
}

/// Tracks the sequence numbers of every topic and writer.
#[derive(Debug, Clone, Default)]
pub struct GapTracker {
    /// (topic, writer) → last sequence number.
    last: BTreeMap<(String, u128), u64>,
    stats: BTreeMap<String, GapStats>,
}

impl GapTracker {
    /// An empty tracker.
    pub fn new() -> Self {
        Self::default()
    }

    /// Records sample `sequence` of `writer` (any key that tells publishers apart; 0 if
    /// unknown) on `topic`.
    pub fn observe(&mut self, topic: &str, writer: u128, sequence: u64) {
        let stats = match self.stats.get_mut(topic) {
            Some(s) => s,
            None => self.stats.entry(topic.to_string()).or_default(),
        };
        stats.messages += 1;
        match self.last.get_mut(&(topic.to_string(), writer)) {
            None => {
                stats.writers += 1;
                self.last.insert((topic.to_string(), writer), sequence);
            }
            Some(last) => {
                if sequence > *last {
                    if sequence > *last + 1 {
                        stats.gaps += 1;
                        stats.missing += sequence - *last - 1;
                    }
                    *last = sequence;
                } else {
                    stats.duplicates += 1;
                }
            }
        }
    }

    /// Makes `topic` appear in [`topics`](Self::topics) even with no samples.
    pub fn register(&mut self, topic: &str) {
        self.stats.entry(topic.to_string()).or_default();
    }

    /// The counts of `topic` (zeros if never seen).
    pub fn stats(&self, topic: &str) -> GapStats {
        self.stats.get(topic).copied().unwrap_or_default()
    }

    /// Every topic seen or registered, with its counts, sorted by topic.
    pub fn topics(&self) -> &BTreeMap<String, GapStats> {
        &self.stats
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn counts_gaps_missing_and_duplicates() {
        let mut g = GapTracker::new();
        for s in [1, 2, 3, 5, 6, 10, 10, 9, 11] {
            g.observe("/a", 0, s);
        }
        assert_eq!(
            g.stats("/a"),
            GapStats {
                messages: 9,
                gaps: 2,
                missing: 1 + 3,
                duplicates: 2,
                writers: 1,
            }
        );
        assert_eq!(g.stats("/none"), GapStats::default());
    }

    #[test]
    fn writers_are_tracked_apart() {
        let mut g = GapTracker::new();
        // Two publishers interleaved on one topic: no gaps per writer.
        for s in 1..=5 {
            g.observe("/diagnostics", 1, s);
            g.observe("/diagnostics", 2, s + 100);
        }
        g.observe("/diagnostics", 2, 108);
        let s = g.stats("/diagnostics");
        assert_eq!((s.messages, s.gaps, s.missing, s.writers), (11, 1, 2, 2));
        // The first sample of a writer is never a gap, whatever its number.
        g.observe("/late", 7, 1000);
        assert_eq!(g.stats("/late").gaps, 0);
        g.register("/empty");
        assert_eq!(
            g.topics().keys().collect::<Vec<_>>(),
            ["/diagnostics", "/empty", "/late"]
        );
    }
}
