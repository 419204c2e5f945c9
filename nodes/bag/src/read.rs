//! Reading a recording: the recorder's reader ([`read_bag`] into a [`Bag`] in memory, also of
//! a cut-off file as far as it is readable), per-topic sequence gaps, and topics that a run may
//! or may not have recorded.

use pendulum_msgs::RosMessage;

/// The recorder's error of reading a recording (cannot open, not MCAP, no such topic, wrong
/// type, does not decode); inside a [`crate::BagError::Read`].
pub use pendulum_recorder::BagError as ReadError;
pub use pendulum_recorder::{
    read_bag, Bag, BagChannel, BagMessage, GapStats, GapTracker, ScanEnd, StopReason,
    RECORDING_METADATA, RUN_METADATA,
};

use crate::BagError;

/// Per-topic sequence gaps from the MCAP `sequence` field of every channel (one writer per
/// channel assumed: on a topic with several publishers, e.g. `/diagnostics`, their numbers
/// interleave and count as gaps). Every topic of the file is registered, with or without
/// messages.
pub fn sequence_gaps(bag: &Bag) -> GapTracker {
    let mut g = GapTracker::new();
    for c in &bag.channels {
        g.register(&c.topic);
        for m in &c.messages {
            g.observe(&c.topic, c.id as u128, m.sequence as u64);
        }
    }
    g
}

/// The messages of `topic` decoded as `T`, in log-time order, `None` if the recording has no
/// such topic (an error if it has one of another type or a message does not decode).
pub fn optional<T: RosMessage>(bag: &Bag, topic: &str) -> Result<Option<Vec<T>>, BagError> {
    if !bag.has_topic(topic) {
        return Ok(None);
    }
    Ok(Some(
        bag.messages::<T>(topic)?
            .into_iter()
            .map(|(_, m)| m)
            .collect(),
    ))
}
