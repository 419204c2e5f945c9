//! Recovery of a cut-off or damaged recording into a finished, indexed one.

use std::collections::BTreeMap;
use std::fmt;
use std::io::{BufWriter, Read, Seek, Write};
use std::path::{Path, PathBuf};

use mcap::records::Record;

use crate::scan::{ScanEnd, Scanner};
use crate::{BagError, LIBRARY};

/// What [`recover`] read and wrote.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RecoverReport {
    /// The damaged file.
    pub input: PathBuf,
    /// The recovered file.
    pub output: PathBuf,
    /// Where the readable part of the input ended, and why.
    pub end: ScanEnd,
    /// Schemas copied.
    pub schemas: usize,
    /// Channels copied.
    pub channels: usize,
    /// Metadata records copied.
    pub metadata_records: usize,
    /// Attachments copied.
    pub attachments: usize,
    /// Messages copied, per topic (every channel of the input is listed, even with none).
    pub messages: BTreeMap<String, u64>,
    /// Messages dropped because their channel record was lost.
    pub orphan_messages: u64,
}

impl RecoverReport {
    /// Messages copied in all.
    pub fn total_messages(&self) -> u64 {
        self.messages.values().sum()
    }
}

impl fmt::Display for RecoverReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(
            f,
            "recovered {} -> {}",
            self.input.display(),
            self.output.display()
        )?;
        writeln!(
            f,
            "  readable: {} of {} bytes, {} complete chunks; stopped: {}",
            self.end.readable_bytes, self.end.file_bytes, self.end.chunks, self.end.reason
        )?;
        writeln!(
            f,
            "  {} schemas, {} channels, {} metadata records, {} attachments, {} messages",
            self.schemas,
            self.channels,
            self.metadata_records,
            self.attachments,
            self.total_messages()
        )?;
        for (topic, n) in &self.messages {
            writeln!(f, "    {topic}: {n}")?;
        }
        for c in &self.end.skipped {
            if c.framing {
                writeln!(
                    f,
                    "  LOST: bytes {}..{} ({} bytes), where the record framing is broken: {}",
                    c.offset,
                    c.offset + c.bytes,
                    c.bytes,
                    c.detail
                )?;
            } else {
                writeln!(
                    f,
                    "  LOST: the chunk at byte {} ({} bytes) is damaged and was skipped: {}",
                    c.offset, c.bytes, c.detail
                )?;
            }
        }
        if self.orphan_messages > 0 {
            writeln!(
                f,
                "  {} messages dropped: their channel record was lost",
                self.orphan_messages
            )?;
        }
        Ok(())
    }
}

/// Reads as much of the MCAP file `input` as is readable (linearly from the start, stopping
/// cleanly at the first truncated or corrupt record: see [`crate::scan`]) and writes it to
/// `output` (created; never overwritten) as a finished, indexed MCAP with the same header
/// profile, schema and channel ids, channel metadata, metadata records, attachments and
/// messages (log time, publish time, sequence and data unchanged).
///
/// Errors name the problem for a missing input, an empty file, a file that is not MCAP and a
/// file cut inside its header; on any error the output is removed.
pub fn recover(input: &Path, output: &Path) -> Result<RecoverReport, BagError> {
    let scanner = Scanner::open(input)?;
    let file = crate::create_new(output)?;
    let result = recover_to(
        scanner,
        BufWriter::with_capacity(1 << 16, file),
        input,
        output,
    )
    .map(|(report, _)| report);
    if result.is_err() {
        let _ = std::fs::remove_file(output);
    }
    result
}

/// [`recover`] from an opened scanner to any output; returns the output too.
pub(crate) fn recover_to<R: Read + Seek, W: Write + Seek>(
    scanner: Scanner<R>,
    out: W,
    input: &Path,
    output: &Path,
) -> Result<(RecoverReport, W), BagError> {
    let profile = scanner.header().profile.clone();
    let mut w = mcap::WriteOptions::new()
        .profile(profile)
        .library(LIBRARY)
        .compression(Some(mcap::Compression::Zstd))
        .compression_threads(0)
        .create(out)
        .map_err(|e| BagError::mcap(output, "cannot start the MCAP file", e))?;
    let mut schema_ids: std::collections::BTreeSet<u16> = Default::default();
    let mut topics: BTreeMap<u16, String> = BTreeMap::new();
    let mut messages: BTreeMap<String, u64> = BTreeMap::new();
    let mut metadata_records = 0usize;
    let mut attachments = 0usize;
    let mut orphans = 0u64;
    let err = |what: String| move |e| BagError::mcap(output, what, e);
    let end = scanner.run(|r| {
        match r {
            Record::Schema { header, data } => {
                if header.id == 0 {
                    return Ok(()); // invalid; a channel naming it gets no schema
                }
                w.add_schema_with_id(header.id, &header.name, &header.encoding, &data)
                    .map_err(err(format!("schema {}", header.name)))?;
                schema_ids.insert(header.id);
            }
            Record::Channel(c) => {
                if topics.contains_key(&c.id) {
                    return Ok(());
                }
                // A channel whose schema record was lost keeps its data, without a schema.
                let schema_id = if schema_ids.contains(&c.schema_id) {
                    c.schema_id
                } else {
                    0
                };
                w.add_channel_with_id(c.id, schema_id, &c.topic, &c.message_encoding, &c.metadata)
                    .map_err(err(format!("channel {}", c.topic)))?;
                messages.entry(c.topic.clone()).or_insert(0);
                topics.insert(c.id, c.topic);
            }
            Record::Message { header, data } => match topics.get(&header.channel_id) {
                Some(topic) => {
                    w.write_to_known_channel(&header, &data)
                        .map_err(err(format!("message on {topic}")))?;
                    *messages.entry(topic.clone()).or_insert(0) += 1;
                }
                None => orphans += 1,
            },
            Record::Metadata(m) => {
                w.write_metadata(&m)
                    .map_err(err(format!("metadata {}", m.name)))?;
                metadata_records += 1;
            }
            Record::Attachment { header, data, .. } => {
                w.attach(&mcap::Attachment {
                    log_time: header.log_time,
                    create_time: header.create_time,
                    name: header.name.clone(),
                    media_type: header.media_type,
                    data,
                })
                .map_err(err(format!("attachment {}", header.name)))?;
                attachments += 1;
            }
            _ => {}
        }
        Ok(())
    })?;
    w.finish()
        .map_err(|e| BagError::mcap(output, "finish the file", e))?;
    let mut out = w.into_inner();
    out.flush()
        .map_err(|e| BagError::io(output, "flush the file", e))?;
    let report = RecoverReport {
        input: input.to_path_buf(),
        output: output.to_path_buf(),
        end,
        schemas: schema_ids.len(),
        channels: topics.len(),
        metadata_records,
        attachments,
        messages,
        orphan_messages: orphans,
    };
    Ok((report, out))
}

#[cfg(test)]
mod tests {
    use std::cell::RefCell;
    use std::io::{Cursor, SeekFrom};
    use std::rc::Rc;

    use pendulum_msgs::{Clock, Header, JointState, RcpSample, Time};

    use super::*;
    use crate::{BagWriter, StopReason};

    /// A `Write + Seek` whose bytes the test can look at while the writer holds it.
    #[derive(Clone, Default)]
    struct Shared(Rc<RefCell<Cursor<Vec<u8>>>>);

    impl Write for Shared {
        fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
            self.0.borrow_mut().write(buf)
        }
        fn flush(&mut self) -> std::io::Result<()> {
            Ok(())
        }
    }

    impl Seek for Shared {
        fn seek(&mut self, pos: SeekFrom) -> std::io::Result<u64> {
            self.0.borrow_mut().seek(pos)
        }
    }

    impl Shared {
        fn len(&self) -> u64 {
            self.0.borrow().get_ref().len() as u64
        }
        fn bytes(&self) -> Vec<u8> {
            self.0.borrow().get_ref().clone()
        }
    }

    /// (topic, sequence, log time, data) of a message.
    type Msg = (String, u32, u64, Vec<u8>);

    /// A bag of three topics with a manual flush every 40 messages. Returns the bytes, the
    /// messages in write order and, after each flush, (file length, messages written).
    fn synthetic_bag() -> (Vec<u8>, Vec<Msg>, Vec<(u64, usize)>) {
        let out = Shared::default();
        let path = Path::new("synthetic.mcap");
        let mut w = BagWriter::new(out.clone(), path)
            .unwrap()
            .with_flush_period_ns(u64::MAX);
        w.write_metadata(
            "run",
            &BTreeMap::from([("scenario".to_string(), "test".to_string())]),
        )
        .unwrap();
        let qos = "- history: 1\n";
        let sample = w.add_topic::<RcpSample>("/p/rcp/sample", qos).unwrap();
        let js = w.add_topic::<JointState>("/p/joint_states", qos).unwrap();
        let truth = w.add_topic::<JointState>("/p/sim/true_state", qos).unwrap();
        let clock = w.add_topic::<Clock>("/clock", qos).unwrap();
        let mut checkpoints = vec![(out.len(), 0)];
        let mut msgs = Vec::new();
        for i in 0..300u32 {
            let t = 1_000_000_000 + i as u64 * 1_000_000;
            let stamp = Time::from_nanos(t as i64);
            let header = Header {
                stamp,
                frame_id: "p".into(),
            };
            let s = RcpSample {
                header: header.clone(),
                sequence: i + 1,
                encoder: [i as i32; 8],
                ..Default::default()
            };
            let j = JointState {
                header,
                name: vec!["cart".into(), "theta1".into()],
                position: vec![i as f64 * 1e-3, 0.1],
                velocity: vec![1.0, 0.0],
                effort: vec![],
            };
            for (ch, topic, data) in [
                (sample, "/p/rcp/sample", pendulum_msgs::to_cdr(&s).unwrap()),
                (js, "/p/joint_states", pendulum_msgs::to_cdr(&j).unwrap()),
                (
                    truth,
                    "/p/sim/true_state",
                    pendulum_msgs::to_cdr(&j).unwrap(),
                ),
                (
                    clock,
                    "/clock",
                    pendulum_msgs::to_cdr(&Clock { clock: stamp }).unwrap(),
                ),
            ] {
                w.write(ch, i + 1, t, t, &data).unwrap();
                msgs.push((topic.to_string(), i + 1, t, data));
                if msgs.len() % 40 == 0 {
                    w.flush().unwrap();
                    checkpoints.push((out.len(), msgs.len()));
                }
            }
        }
        w.finish().unwrap();
        (out.bytes(), msgs, checkpoints)
    }

    /// Panics (briefly) unless `got` is the first `got.len()` of `want`.
    fn assert_prefix(got: &[Msg], want: &[Msg], what: &str) {
        assert!(
            got.len() <= want.len(),
            "{what}: {} > {} messages",
            got.len(),
            want.len()
        );
        if let Some(i) = (0..got.len()).find(|&i| got[i] != want[i]) {
            let (g, w) = (&got[i], &want[i]);
            panic!(
                "{what}: message {i} differs: got {} seq {} t {} ({} bytes), want {} seq {} t {} ({} bytes)",
                g.0, g.1, g.2, g.3.len(), w.0, w.1, w.2, w.3.len()
            );
        }
    }

    /// Panics unless `got` is `want` with some messages left out (order kept, none invented).
    fn assert_subsequence(got: &[Msg], want: &[Msg], what: &str) {
        let mut w = want.iter();
        for (i, g) in got.iter().enumerate() {
            assert!(
                w.any(|m| m == g),
                "{what}: message {i} ({} seq {}) is not among the written ones, in order",
                g.0,
                g.1
            );
        }
    }

    /// The messages of the synthetic bag without those of its `k`-th flushed chunk.
    fn all_but_chunk(msgs: &[Msg], checkpoints: &[(u64, usize)], k: usize) -> Vec<Msg> {
        let (from, to) = (checkpoints[k].1, checkpoints[k + 1].1);
        msgs[..from].iter().chain(&msgs[to..]).cloned().collect()
    }

    fn recover_bytes(input: &[u8]) -> Result<(RecoverReport, Vec<u8>), BagError> {
        let path = Path::new("in.mcap");
        let scanner = Scanner::new(Cursor::new(input), input.len() as u64, path)?;
        let (report, out) = recover_to(
            scanner,
            Cursor::new(Vec::new()),
            path,
            Path::new("out.mcap"),
        )?;
        Ok((report, out.into_inner()))
    }

    /// Reads a file with the mcap crate's strict reader (both magics, CRCs) and its summary.
    fn strict_read(bytes: &[u8]) -> Vec<Msg> {
        let summary = mcap::Summary::read(bytes)
            .expect("summary reads")
            .expect("file has a summary");
        let stats = summary.stats.expect("statistics");
        let stream = mcap::MessageStream::new_with_options(
            bytes,
            mcap::read::Options::ValidateChunkCrcs.into(),
        )
        .unwrap();
        let msgs: Vec<Msg> = stream
            .map(|m| {
                let m = m.expect("message reads");
                (
                    m.channel.topic.clone(),
                    m.sequence,
                    m.log_time,
                    m.data.into_owned(),
                )
            })
            .collect();
        assert_eq!(stats.message_count, msgs.len() as u64);
        msgs
    }

    #[test]
    fn complete_file_is_copied_whole() {
        let (bytes, msgs, _) = synthetic_bag();
        let (report, out) = recover_bytes(&bytes).unwrap();
        assert_eq!(report.end.reason, StopReason::Complete);
        assert_eq!(report.total_messages(), msgs.len() as u64);
        assert_eq!(report.messages["/clock"], 300);
        assert_eq!((report.schemas, report.channels), (3, 4));
        assert_eq!(report.metadata_records, 1);
        let got = strict_read(&out);
        assert_eq!(got.len(), msgs.len());
        assert_prefix(&got, &msgs, "complete");
    }

    #[test]
    fn every_truncation_keeps_every_flushed_chunk() {
        let (bytes, msgs, checkpoints) = synthetic_bag();
        let header_end = checkpoints[0].0; // header, metadata and topic chunks
        let header_record_end = 8 + 9 + u64::from_le_bytes(bytes[9..17].try_into().unwrap());
        let mut cuts: Vec<u64> = (0..bytes.len() as u64).step_by(53).collect();
        for &(len, _) in &checkpoints {
            cuts.extend(len.saturating_sub(12)..(len + 12).min(bytes.len() as u64));
        }
        cuts.extend(0..40);
        cuts.sort();
        cuts.dedup();
        let mut partial_chunk_at = Vec::new();
        for cut in cuts {
            let input = &bytes[..cut as usize];
            match recover_bytes(input) {
                Err(e) => {
                    assert!(cut < header_record_end, "cut at {cut}: {e}");
                    let msg = e.to_string();
                    if cut == 0 {
                        assert!(matches!(e, BagError::Empty { .. }), "{msg}");
                    } else {
                        assert!(matches!(e, BagError::TruncatedHeader { .. }), "{msg}");
                    }
                }
                Ok((report, out)) => {
                    let got = strict_read(&out);
                    let flushed = checkpoints
                        .iter()
                        .filter(|(len, _)| *len <= cut)
                        .map(|(_, n)| *n)
                        .max()
                        .unwrap_or(0);
                    assert!(
                        got.len() >= flushed,
                        "cut at {cut}: {} messages recovered, {flushed} were flushed ({})",
                        got.len(),
                        report.end.reason
                    );
                    assert_prefix(&got, &msgs, &format!("cut at {cut}"));
                    assert_eq!(report.total_messages(), got.len() as u64);
                    assert!(report.end.readable_bytes <= cut);
                    if cut >= header_end {
                        assert_eq!(report.channels, 4, "cut at {cut}");
                        assert_eq!(report.metadata_records, 1, "cut at {cut}");
                    }
                    // Chunks are all-or-nothing: a chunk is whole once its record is (its
                    // message indexes after it may still be missing).
                    if !checkpoints.iter().any(|&(_, n)| n == got.len()) {
                        partial_chunk_at.push(cut);
                    }
                }
            }
        }
        assert!(
            partial_chunk_at.is_empty(),
            "partial chunks at {partial_chunk_at:?}"
        );
    }

    #[test]
    fn corruption_never_panics_nor_invents_messages() {
        let (bytes, msgs, _) = synthetic_bag();
        for at in (8..bytes.len()).step_by(37) {
            for flip in [0x01u8, 0xff] {
                let mut b = bytes.clone();
                b[at] ^= flip;
                if let Ok((_, out)) = recover_bytes(&b) {
                    let got = strict_read(&out);
                    // A damaged opcode can turn a chunk into a skipped index record: then
                    // that chunk is missing, but nothing is ever invented or reordered.
                    assert_subsequence(&got, &msgs, &format!("byte {at} ^ {flip:#x}"));
                }
            }
        }
    }

    #[test]
    fn a_flipped_byte_loses_its_chunk_and_keeps_every_other() {
        let (bytes, msgs, checkpoints) = synthetic_bag();
        // The third flushed chunk (a chunk record, then its message indexes): a byte three
        // quarters into its body, in the compressed records; its framing stays intact.
        let start = checkpoints[2].0 as usize;
        assert_eq!(bytes[start], mcap::records::op::CHUNK);
        let len = u64::from_le_bytes(bytes[start + 1..start + 9].try_into().unwrap()) as usize;
        let mut b = bytes.clone();
        b[start + 9 + len * 3 / 4] ^= 0x01;
        let (report, out) = recover_bytes(&b).unwrap();
        assert_eq!(report.end.reason, StopReason::Complete, "{report}");
        assert_eq!(report.end.skipped.len(), 1, "{report}");
        assert!(report.to_string().contains("LOST: the chunk at byte"));
        let got = strict_read(&out);
        // Every message but the 40 of that chunk, in order.
        let want = all_but_chunk(&msgs, &checkpoints, 2);
        assert_eq!(got.len(), want.len());
        assert!(got == want, "all other chunks kept whole");
    }

    /// A damaged length of the third chunk record: its length runs past the end of the file
    /// (high byte), or is one byte short (the chunk does not decode and the next record
    /// would start one byte early). Either way that chunk is lost, the reader finds the next
    /// intact chunk by searching forward, and every other message is kept, in order.
    #[test]
    fn a_broken_chunk_length_loses_that_chunk_and_reading_resumes_at_the_next() {
        let (bytes, msgs, checkpoints) = synthetic_bag();
        let start = checkpoints[2].0 as usize;
        assert_eq!(bytes[start], mcap::records::op::CHUNK);
        let len = u64::from_le_bytes(bytes[start + 1..start + 9].try_into().unwrap());
        let want = all_but_chunk(&msgs, &checkpoints, 2);
        for (what, damaged) in [("past the end", len | 1 << 56), ("one short", len - 1)] {
            let mut b = bytes.clone();
            b[start + 1..start + 9].copy_from_slice(&damaged.to_le_bytes());
            let (report, out) = recover_bytes(&b).unwrap();
            assert_eq!(report.end.reason, StopReason::Complete, "{what}: {report}");
            let framing: Vec<_> = report.end.skipped.iter().filter(|s| s.framing).collect();
            assert_eq!(framing.len(), 1, "{what}: {report}");
            // The search resumed at the fourth chunk.
            assert_eq!(
                framing[0].offset + framing[0].bytes,
                checkpoints[3].0,
                "{what}: {report}"
            );
            assert!(
                report
                    .to_string()
                    .contains("where the record framing is broken"),
                "{what}: {report}"
            );
            let got = strict_read(&out);
            assert_eq!(got.len(), want.len(), "{what}");
            assert!(got == want, "{what}: all other chunks kept whole");
        }
    }

    /// Damage in the last chunk's framing: nothing intact follows but the metadata and the
    /// data end records, which the search finds; the messages before it are all kept.
    #[test]
    fn a_broken_last_chunk_keeps_everything_before_it() {
        let (bytes, msgs, checkpoints) = synthetic_bag();
        let (last_at, kept) = checkpoints[checkpoints.len() - 2];
        let mut b = bytes.clone();
        b[last_at as usize + 8] ^= 0x40;
        let (report, out) = recover_bytes(&b).unwrap();
        assert_eq!(report.end.reason, StopReason::Complete, "{report}");
        let got = strict_read(&out);
        assert_eq!(got.len(), kept, "{report}");
        assert_prefix(&got, &msgs, "last chunk broken");
    }

    #[test]
    fn bad_inputs_are_named() {
        let e = recover_bytes(b"").unwrap_err();
        assert!(e.to_string().contains("empty file"), "{e}");
        let e = recover_bytes(b"PK\x03\x04 a zip file").unwrap_err();
        assert!(e.to_string().contains("not an MCAP file"), "{e}");
        let e = recover_bytes(&mcap::MAGIC[..5]).unwrap_err();
        assert!(e.to_string().contains("inside the MCAP magic"), "{e}");
        let (bytes, _, _) = synthetic_bag();
        let e = recover_bytes(&bytes[..12]).unwrap_err();
        assert!(
            e.to_string().contains("inside the MCAP header record"),
            "{e}"
        );
        let missing = Path::new("/nonexistent/dir/x.mcap");
        let e = recover(missing, Path::new("/tmp/never-written.mcap")).unwrap_err();
        assert!(matches!(e, BagError::Open { .. }), "{e}");
        assert!(e.to_string().contains("/nonexistent/dir/x.mcap"), "{e}");
    }
}
