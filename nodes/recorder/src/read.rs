//! Reading a recording into memory: channels, messages, metadata.
//!
//! [`read_bag`] reads linearly with [`crate::scan`], so it also reads a cut-off file as far as
//! it is readable ([`Bag::end`] says where and why it stopped). It holds every message in
//! memory: about 1 MB per second of a 1 kHz run.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use mcap::records::Record;
use pendulum_msgs::RosMessage;

use crate::scan::{ScanEnd, Scanner};
use crate::BagError;

/// One message as stored.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct BagMessage {
    /// Receive time [ns since the Unix epoch].
    pub log_time_ns: u64,
    /// Header stamp, or the receive time for unstamped types [ns].
    pub publish_time_ns: u64,
    /// The publisher's sequence number (DDS writer sequence, 32 bits).
    pub sequence: u32,
    /// CDR payload with its encapsulation header.
    pub data: Vec<u8>,
}

/// One channel (topic) and its messages, in file order.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct BagChannel {
    /// MCAP channel id.
    pub id: u16,
    /// Topic, e.g. `/cart_pendulum/joint_states`.
    pub topic: String,
    /// Schema name, e.g. `sensor_msgs/msg/JointState` (empty if the channel has no schema).
    pub schema_name: String,
    /// Schema encoding (`ros2msg`).
    pub schema_encoding: String,
    /// Schema text.
    pub schema_text: String,
    /// Message encoding (`cdr`).
    pub message_encoding: String,
    /// Channel metadata (`offered_qos_profiles`).
    pub metadata: BTreeMap<String, String>,
    /// The messages.
    pub messages: Vec<BagMessage>,
}

/// A recording read into memory.
#[derive(Debug, Clone)]
pub struct Bag {
    /// The file.
    pub path: PathBuf,
    /// Header profile (`ros2`).
    pub profile: String,
    /// Header library string.
    pub library: String,
    /// Channels by id.
    pub channels: Vec<BagChannel>,
    /// Metadata records (name, key/values), in file order.
    pub metadata: Vec<(String, BTreeMap<String, String>)>,
    /// Messages whose channel record was never seen (lost in a damaged file).
    pub orphan_messages: u64,
    /// Where and why reading stopped ([`crate::StopReason::Complete`] for a finished file).
    pub end: ScanEnd,
}

/// Reads the recording at `path`. A damaged or cut-off file is read as far as it is readable
/// (see [`Bag::end`]); errors are for files that cannot be opened or are not MCAP.
pub fn read_bag(path: &Path) -> Result<Bag, BagError> {
    let scanner = Scanner::open(path)?;
    let header = scanner.header().clone();
    let mut schemas: BTreeMap<u16, (String, String, String)> = BTreeMap::new();
    let mut channels: BTreeMap<u16, BagChannel> = BTreeMap::new();
    let mut metadata = Vec::new();
    let mut orphans = 0u64;
    let end = scanner.run(|r| {
        match r {
            Record::Schema { header, data } => {
                schemas.entry(header.id).or_insert((
                    header.name,
                    header.encoding,
                    String::from_utf8_lossy(&data).into_owned(),
                ));
            }
            Record::Channel(c) => {
                if let std::collections::btree_map::Entry::Vacant(slot) = channels.entry(c.id) {
                    let (name, enc, text) = schemas.get(&c.schema_id).cloned().unwrap_or_default();
                    slot.insert(BagChannel {
                        id: c.id,
                        topic: c.topic,
                        schema_name: name,
                        schema_encoding: enc,
                        schema_text: text,
                        message_encoding: c.message_encoding,
                        metadata: c.metadata,
                        messages: Vec::new(),
                    });
                }
            }
            Record::Message { header, data } => match channels.get_mut(&header.channel_id) {
                Some(c) => c.messages.push(BagMessage {
                    log_time_ns: header.log_time,
                    publish_time_ns: header.publish_time,
                    sequence: header.sequence,
                    data: data.into_owned(),
                }),
                None => orphans += 1,
            },
            Record::Metadata(m) => metadata.push((m.name, m.metadata)),
            _ => {}
        }
        Ok(())
    })?;
    Ok(Bag {
        path: path.to_path_buf(),
        profile: header.profile,
        library: header.library,
        channels: channels.into_values().collect(),
        metadata,
        orphan_messages: orphans,
        end,
    })
}

impl Bag {
    /// Whether the file was finished (its data end record was reached).
    pub fn is_complete(&self) -> bool {
        self.end.reason.is_complete()
    }

    /// The channels of `topic` (usually one).
    pub fn channels_of<'a>(&'a self, topic: &'a str) -> impl Iterator<Item = &'a BagChannel> {
        self.channels.iter().filter(move |c| c.topic == topic)
    }

    /// Whether `topic` has a channel.
    pub fn has_topic(&self, topic: &str) -> bool {
        self.channels_of(topic).next().is_some()
    }

    /// Topics, sorted, each once.
    pub fn topics(&self) -> Vec<&str> {
        let mut t: Vec<&str> = self.channels.iter().map(|c| c.topic.as_str()).collect();
        t.sort();
        t.dedup();
        t
    }

    /// The messages of `topic` over all its channels, by log time (stable), as stored.
    pub fn raw_messages(&self, topic: &str) -> Vec<&BagMessage> {
        let mut v: Vec<&BagMessage> = Vec::new();
        let mut n = 0;
        for c in self.channels.iter().filter(|c| c.topic == topic) {
            v.extend(c.messages.iter());
            n += 1;
        }
        if n > 1 {
            v.sort_by_key(|m| m.log_time_ns);
        }
        v
    }

    /// The messages of `topic` decoded as `T`, with their log times [ns]. Errors if the topic
    /// is absent ([`BagError::NoTopic`]), has another type ([`BagError::WrongType`]) or a
    /// message does not decode ([`BagError::Decode`]).
    pub fn messages<T: RosMessage>(&self, topic: &str) -> Result<Vec<(u64, T)>, BagError> {
        let mut any = false;
        for c in self.channels_of(topic) {
            any = true;
            if c.schema_name != T::type_name() {
                return Err(BagError::WrongType {
                    path: self.path.clone(),
                    topic: topic.to_string(),
                    expected: T::type_name(),
                    found: c.schema_name.clone(),
                });
            }
        }
        if !any {
            return Err(BagError::NoTopic {
                path: self.path.clone(),
                topic: topic.to_string(),
            });
        }
        self.raw_messages(topic)
            .into_iter()
            .enumerate()
            .map(|(i, m)| {
                pendulum_msgs::from_cdr::<T>(&m.data)
                    .map(|v| (m.log_time_ns, v))
                    .map_err(|e| BagError::Decode {
                        path: self.path.clone(),
                        topic: topic.to_string(),
                        index: i,
                        source: e,
                    })
            })
            .collect()
    }

    /// The last metadata record called `name`.
    pub fn metadata(&self, name: &str) -> Option<&BTreeMap<String, String>> {
        self.metadata
            .iter()
            .rev()
            .find(|(n, _)| n == name)
            .map(|(_, m)| m)
    }

    /// First and last log time over all messages [ns], if there are any.
    pub fn log_time_span(&self) -> Option<(u64, u64)> {
        let times = self
            .channels
            .iter()
            .flat_map(|c| c.messages.iter().map(|m| m.log_time_ns));
        times.fold(None, |acc, t| match acc {
            None => Some((t, t)),
            Some((a, b)) => Some((a.min(t), b.max(t))),
        })
    }

    /// Total number of messages.
    pub fn message_count(&self) -> usize {
        self.channels.iter().map(|c| c.messages.len()).sum()
    }
}
