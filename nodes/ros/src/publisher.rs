//! The publish path of every node: a publish never ends or stalls the node's loop.
//!
//! A reliable RustDDS writer keeps every sample until all matched reliable readers have
//! acknowledged it, up to its send window (`ResourceLimits::max_samples`, 8192 by default);
//! then `write` blocks or fails. A reader whose process died never acknowledges again, and it
//! stays matched until discovery drops its participant: RustDDS 0.15 announces a participant
//! lease of 50 s (5 × its 10 s SPDP period, not configurable) and checks leases every 2 s, so
//! a killed reader holds the window for up to 52 s. With the default window a 1 kHz stream
//! fills it about 8 s after the kill, and a writer that treated the failed write as fatal
//! ended its node (docs/reliability.md).
//!
//! Hence, for every writer the nodes create:
//! - the send window is [`WRITER_WINDOW`](crate::qos::WRITER_WINDOW) samples, which covers
//!   that lease at up to 2.5 kHz, so live readers keep receiving everything until a dead one
//!   is released (memory: about 250 B per retained sample, only while a reader lags);
//! - the loop's streams do not wait when the window is full ([`crate::qos::stream`]): the
//!   sample is dropped, counted ([`Publisher::dropped`]) and reported in the log at most once
//!   per [`DROP_LOG_EVERY`] drops, and the loop goes on.

use std::sync::atomic::{AtomicU64, Ordering};

use pendulum_msgs::RosMessage;
use ros2_client::WriteError;

use crate::RosNode;

/// A drop is logged for the 1st, then every this many drops.
pub const DROP_LOG_EVERY: u64 = 1000;

/// A typed publisher whose `publish` never fails the caller: a sample DDS cannot take is
/// dropped and counted.
pub struct Publisher<T: RosMessage> {
    inner: ros2_client::Publisher<T>,
    topic: String,
    published: AtomicU64,
    dropped: AtomicU64,
}

impl<T: RosMessage> Publisher<T> {
    pub(crate) fn new(inner: ros2_client::Publisher<T>, topic: &str) -> Self {
        Publisher {
            inner,
            topic: topic.to_string(),
            published: AtomicU64::new(0),
            dropped: AtomicU64::new(0),
        }
    }

    /// Waits until every matched reliable reader has acknowledged everything published, or
    /// `max_wait` passes (a dead reader never does); `true` when all did. A node's last
    /// samples are thus delivered before its participant goes: a reader that lags (a starved
    /// recorder) cannot get them repaired once the writer is gone.
    pub fn wait_for_acknowledgments(&self, max_wait: std::time::Duration) -> bool {
        self.inner
            .wait_for_acknowledgments(max_wait)
            .unwrap_or(false)
    }

    /// Hands `msg` to DDS. Returns `false` if it was dropped (full send window, or DDS
    /// refused it); the drop is counted and logged at a bounded rate.
    pub fn publish(&self, msg: T) -> bool {
        match self.inner.publish(msg) {
            Ok(()) => {
                self.published.fetch_add(1, Ordering::Relaxed);
                true
            }
            Err(e) => {
                let n = self.dropped.fetch_add(1, Ordering::Relaxed) + 1;
                if n == 1 || n.is_multiple_of(DROP_LOG_EVERY) {
                    let why = match e {
                        WriteError::WouldBlock { .. } => {
                            "send window full (a matched reader stopped acknowledging)".to_string()
                        }
                        other => other.to_string(),
                    };
                    log::warn!("{}: {} dropped so far: {why}", self.topic, n);
                }
                false
            }
        }
    }

    /// Samples handed to DDS.
    pub fn published(&self) -> u64 {
        self.published.load(Ordering::Relaxed)
    }

    /// Samples dropped because DDS could not take them.
    pub fn dropped(&self) -> u64 {
        self.dropped.load(Ordering::Relaxed)
    }

    /// The topic name.
    pub fn topic(&self) -> &str {
        &self.topic
    }

    /// Matched subscriptions (the spinner of `node`, which made this publisher, must run).
    pub fn subscription_count(&self, node: &RosNode) -> usize {
        self.inner.get_subscription_count(node.node())
    }
}
