//! [`BagWriter`]: an MCAP file in the ROS 2 form (docs/recording.md), written with a bounded loss on
//! a kill.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::{BufWriter, Seek, Write};
use std::path::{Path, PathBuf};

use mcap::records::MessageHeader;
use pendulum_msgs::RosMessage;

use crate::{BagError, LIBRARY, MESSAGE_ENCODING, PROFILE, QOS_METADATA_KEY, SCHEMA_ENCODING};

/// The id of a channel (one topic) in a recording.
pub type ChannelId = u16;

/// Longest stretch of log time a chunk stays open [ns]: a chunk is finished (written out
/// whole, with its index) at the first message at least this long after the last flush, so a
/// killed recorder loses at most about this much of what reached its sink (a spooled sink,
/// `spool`, also holds the finished chunks its writer thread has not written yet:
/// normally none, at most its queue when the disk stalls).
pub const FLUSH_PERIOD_NS: u64 = 100_000_000;

/// Where a recording goes: a byte sink that can be made durable. A [`BagWriter::new`] seeks
/// it back to patch each chunk's header; the spooled writer (`BagWriter::spooled`, feature
/// `cli`) only asks for its position. The recorder binary opens a file and hands it over;
/// tests use memory.
pub trait Sink: Write + Seek {
    /// Makes everything written so far durable (flush, then fsync for a file).
    fn sync(&mut self) -> std::io::Result<()>;
}

impl Sink for File {
    fn sync(&mut self) -> std::io::Result<()> {
        self.sync_all()
    }
}

impl Sink for BufWriter<File> {
    fn sync(&mut self) -> std::io::Result<()> {
        self.flush()?;
        self.get_ref().sync_all()
    }
}

impl Sink for std::io::Cursor<Vec<u8>> {
    fn sync(&mut self) -> std::io::Result<()> {
        Ok(())
    }
}

#[derive(Debug, Clone)]
struct ChannelInfo {
    topic: String,
    messages: u64,
}

/// Writes a recording: header profile `ros2`, one `ros2msg` schema per message type, one
/// `cdr` channel per topic with its `offered_qos_profiles`, messages in zstd chunks that are
/// closed every [`FLUSH_PERIOD_NS`] of log time, metadata records.
///
/// Topic definitions are flushed as soon as they are added, so they survive a kill too.
/// After an error the writer stops accepting writes ([`BagError::Finished`]); what was flushed
/// before stays readable and [`crate::recover()`] restores it.
pub struct BagWriter<W: Write + Seek> {
    inner: Option<mcap::Writer<W>>,
    path: PathBuf,
    schemas: BTreeMap<String, u16>,
    channels: BTreeMap<ChannelId, ChannelInfo>,
    last_flush_ns: Option<u64>,
    flush_period_ns: u64,
    /// Messages written since the last flush.
    unflushed: u64,
    failed: bool,
}

impl BagWriter<BufWriter<File>> {
    /// Creates the file `path` (never overwriting an existing one: [`BagError::Exists`]).
    pub fn create(path: &Path) -> Result<Self, BagError> {
        let file = crate::create_new(path)?;
        BagWriter::new(BufWriter::with_capacity(1 << 16, file), path)
    }
}

impl<W: Write + Seek> BagWriter<W> {
    /// Starts a recording on `out`; `path` names it in errors.
    pub fn new(out: W, path: &Path) -> Result<Self, BagError> {
        Self::with_seeking(out, path, true)
    }

    /// As [`Self::new`]; with `seeking` false each chunk is assembled in memory and written
    /// whole (the same bytes), so that `out` is only written forward.
    pub(crate) fn with_seeking(out: W, path: &Path, seeking: bool) -> Result<Self, BagError> {
        let inner = mcap::WriteOptions::new()
            .disable_seeking(!seeking)
            .profile(PROFILE)
            .library(LIBRARY)
            .compression(Some(mcap::Compression::Zstd))
            // Chunks of ~100 ms compress in well under a millisecond on one thread; zstd's
            // worker threads would only compete with the control loop.
            .compression_threads(0)
            .create(out)
            .map_err(|e| BagError::mcap(path, "cannot start the MCAP file", e))?;
        Ok(BagWriter {
            inner: Some(inner),
            path: path.to_path_buf(),
            schemas: BTreeMap::new(),
            channels: BTreeMap::new(),
            last_flush_ns: None,
            flush_period_ns: FLUSH_PERIOD_NS,
            unflushed: 0,
            failed: false,
        })
    }

    /// Sets the flush period [ns] (default [`FLUSH_PERIOD_NS`]).
    pub fn with_flush_period_ns(mut self, ns: u64) -> Self {
        self.flush_period_ns = ns;
        self
    }

    /// The file this writes (as given).
    pub fn path(&self) -> &Path {
        &self.path
    }

    fn writer(&mut self, what: &str) -> Result<&mut mcap::Writer<W>, BagError> {
        match (&mut self.inner, self.failed) {
            (Some(w), false) => Ok(w),
            _ => Err(BagError::Finished {
                path: self.path.clone(),
                what: what.to_string(),
            }),
        }
    }

    /// Runs `f` on the writer; an error marks the writer failed.
    fn with_writer<T>(
        &mut self,
        what: &str,
        f: impl FnOnce(&mut mcap::Writer<W>) -> mcap::McapResult<T>,
    ) -> Result<T, BagError> {
        let w = self.writer(what)?;
        match f(w) {
            Ok(v) => Ok(v),
            Err(e) => {
                self.failed = true;
                Err(BagError::mcap(&self.path, what, e))
            }
        }
    }

    /// Adds the channel `topic` of type `T`, with `qos_yaml` (the rosbag2
    /// `offered_qos_profiles` YAML, e.g. from `pendulum_runtime::Qos::offered_qos_yaml`) as its
    /// metadata, and flushes so that the definition is on disk. The schema of `T` is written
    /// once however many topics use it.
    pub fn add_topic<T: RosMessage>(
        &mut self,
        topic: &str,
        qos_yaml: &str,
    ) -> Result<ChannelId, BagError> {
        self.add_topic_raw(topic, &T::type_name(), &T::schema_text(), qos_yaml)
    }

    /// [`add_topic`](Self::add_topic) with the schema given by name (`pkg/msg/Type`) and
    /// `ros2msg` text.
    pub fn add_topic_raw(
        &mut self,
        topic: &str,
        schema_name: &str,
        schema_text: &str,
        qos_yaml: &str,
    ) -> Result<ChannelId, BagError> {
        let schema_id = match self.schemas.get(schema_name) {
            Some(&id) => id,
            None => {
                let id = self.with_writer(&format!("add schema {schema_name}"), |w| {
                    w.add_schema(schema_name, SCHEMA_ENCODING, schema_text.as_bytes())
                })?;
                self.schemas.insert(schema_name.to_string(), id);
                id
            }
        };
        let metadata = BTreeMap::from([(QOS_METADATA_KEY.to_string(), qos_yaml.to_string())]);
        let id = self.with_writer(&format!("add channel {topic}"), |w| {
            w.add_channel(schema_id, topic, MESSAGE_ENCODING, &metadata)
        })?;
        self.channels.entry(id).or_insert(ChannelInfo {
            topic: topic.to_string(),
            messages: 0,
        });
        self.flush()?;
        Ok(id)
    }

    /// Writes one message: `cdr` the CDR payload with its encapsulation header, `sequence` the
    /// publisher's sequence number, `log_time_ns` the receive time and `publish_time_ns` the
    /// header stamp (or the receive time) [ns]. Finishes the chunk when [`FLUSH_PERIOD_NS`] of
    /// log time has passed since the last flush.
    pub fn write(
        &mut self,
        channel: ChannelId,
        sequence: u32,
        log_time_ns: u64,
        publish_time_ns: u64,
        cdr: &[u8],
    ) -> Result<(), BagError> {
        if !self.channels.contains_key(&channel) {
            return Err(BagError::UnknownChannel {
                path: self.path.clone(),
                channel,
            });
        }
        let header = MessageHeader {
            channel_id: channel,
            sequence,
            log_time: log_time_ns,
            publish_time: publish_time_ns,
        };
        self.with_writer("write a message", |w| {
            w.write_to_known_channel(&header, cdr)
        })?;
        if let Some(c) = self.channels.get_mut(&channel) {
            c.messages += 1;
        }
        self.unflushed += 1;
        self.flush_if_due(log_time_ns)?;
        Ok(())
    }

    /// Encodes `msg` with [`pendulum_msgs::to_cdr`] and [`write`](Self::write)s it.
    pub fn write_message<T: RosMessage>(
        &mut self,
        channel: ChannelId,
        sequence: u32,
        log_time_ns: u64,
        publish_time_ns: u64,
        msg: &T,
    ) -> Result<(), BagError> {
        let cdr = pendulum_msgs::to_cdr(msg).map_err(|e| BagError::Encode {
            path: self.path.clone(),
            topic: self
                .channels
                .get(&channel)
                .map_or_else(|| format!("channel {channel}"), |c| c.topic.clone()),
            source: e,
        })?;
        self.write(channel, sequence, log_time_ns, publish_time_ns, &cdr)
    }

    /// Finishes the open chunk if [`FLUSH_PERIOD_NS`] has passed since the last flush at time
    /// `now_ns` (log time). Returns whether it flushed. Call it on idle periods too, so that
    /// the last messages before a pause reach the disk.
    pub fn flush_if_due(&mut self, now_ns: u64) -> Result<bool, BagError> {
        match self.last_flush_ns {
            None => {
                self.last_flush_ns = Some(now_ns);
                Ok(false)
            }
            Some(last) if now_ns.saturating_sub(last) >= self.flush_period_ns => {
                self.flush()?;
                self.last_flush_ns = Some(now_ns);
                Ok(true)
            }
            Some(_) => Ok(false),
        }
    }

    /// Finishes the open chunk (if any) and flushes the output.
    pub fn flush(&mut self) -> Result<(), BagError> {
        self.with_writer("flush", |w| w.flush())?;
        self.unflushed = 0;
        Ok(())
    }

    /// The flush period [ns].
    pub fn flush_period_ns(&self) -> u64 {
        self.flush_period_ns
    }

    /// Log time [ns] of the last flush by [`flush_if_due`](Self::flush_if_due) (the first
    /// call only starts the clock), if any.
    pub fn last_flush_ns(&self) -> Option<u64> {
        self.last_flush_ns
    }

    /// Messages written since the last flush (what a kill now would lose).
    pub fn unflushed_messages(&self) -> u64 {
        self.unflushed
    }

    /// Writes a metadata record `name` with `values` (this finishes the open chunk).
    pub fn write_metadata(
        &mut self,
        name: &str,
        values: &BTreeMap<String, String>,
    ) -> Result<(), BagError> {
        let m = mcap::records::Metadata {
            name: name.to_string(),
            metadata: values.clone(),
        };
        self.with_writer(&format!("write metadata {name}"), |w| {
            w.write_metadata(&m)?;
            w.flush()
        })?;
        self.unflushed = 0;
        Ok(())
    }

    /// Messages written to `channel` so far.
    pub fn message_count(&self, channel: ChannelId) -> u64 {
        self.channels.get(&channel).map_or(0, |c| c.messages)
    }

    /// Every channel: id, topic and messages written, by id.
    pub fn channels(&self) -> Vec<(ChannelId, String, u64)> {
        self.channels
            .iter()
            .map(|(&id, c)| (id, c.topic.clone(), c.messages))
            .collect()
    }

    /// Finishes the file (last chunk, summary section with indexes and statistics, footer)
    /// and returns the output, flushed.
    pub fn finish(mut self) -> Result<W, BagError> {
        self.with_writer("finish the file", |w| w.finish().map(|_| ()))?;
        let w = self.inner.take().expect("present while not failed");
        let mut out = w.into_inner();
        out.flush()
            .map_err(|e| BagError::io(&self.path, "flush at finish", e))?;
        Ok(out)
    }
}

impl<W: Write + Seek> Drop for BagWriter<W> {
    fn drop(&mut self) {
        // mcap's Writer finishes the file on drop; after a failure that would only fail
        // again, so leave the file as flushed.
        if self.failed {
            if let Some(w) = self.inner.take() {
                let _ = w.into_inner();
            }
        }
    }
}
