//! The recorder as a [`Node`]: every recorded topic an input, each message written as CDR to
//! the [`BagWriter`] it was given, with the sequence-gap statistics, and the file finished
//! in [`Node::stop`].
//!
//! The node opens no file: the writer's [`Sink`] comes from whoever made the node (the binary
//! opens the output file, a test may use memory). Its log time is the node's clock
//! ([`Context::now`]): ROS time when it runs on DDS, simulation time in lockstep.

use std::collections::BTreeMap;

use pendulum_msgs::{DiagnosticStatus, Time};
use pendulum_runtime::topics::{self, RigTopics};
use pendulum_runtime::{
    Context, Message, MsgKind, Node, Origin, ParamDecl, ParamValue, Ports, Qos, Report,
};

use crate::writer::Sink;
use crate::{BagError, BagWriter, ChannelId, GapTracker, RECORDING_METADATA, RUN_METADATA};

/// Timer: finish the open chunk when messages waited [`crate::FLUSH_PERIOD_NS`] for it.
const TIMER_FLUSH: usize = 0;
/// Timer: the `duration` is over.
const TIMER_DURATION: usize = 1;

/// Encode failures are logged for the first one, then every this many.
const LOG_EVERY: u64 = 1000;

/// One recorded topic (one input, one channel).
#[derive(Debug, Clone)]
struct Recorded {
    topic: String,
    kind: MsgKind,
    qos: Qos,
    channel: ChannelId,
    /// Messages handled without an [`Origin`]: the node numbers them itself.
    own_sequence: u64,
    /// Messages that did not encode.
    unencodable: u64,
}

/// Keep-last depth of the recorder's own subscriptions [samples]: 2 s of a 2 kHz stream, so
/// that a recorder starved of CPU for up to 2 s loses nothing its publishers still hold (the
/// depth is the reader's; the channel metadata keep the publishers' QoS).
pub const RECORDER_DEPTH: usize = 4000;

/// What the recorder records of a rig under namespace `ns`: every topic of the node set, with
/// the QoS its publishers offer, in the order of the channels in the file.
pub fn recorded_topics(ns: &str) -> Vec<(String, MsgKind, Qos)> {
    let t = RigTopics::new(ns);
    vec![
        (t.sample(), MsgKind::RcpSample, Qos::STREAM),
        (t.command(), MsgKind::RcpCommand, Qos::STREAM),
        (t.joint_states(), MsgKind::JointState, Qos::STREAM),
        (t.true_state(), MsgKind::JointState, Qos::STREAM),
        (topics::CLOCK.into(), MsgKind::Clock, Qos::CLOCK),
        (
            topics::DIAGNOSTICS.into(),
            MsgKind::Diagnostics,
            Qos::DEFAULT,
        ),
        (t.plan(), MsgKind::Plan, Qos::LATCHED),
        (
            t.controller_status(),
            MsgKind::ControllerStatus,
            Qos::STREAM,
        ),
        (t.controller_command(), MsgKind::String, Qos::DEFAULT),
        (t.deadbeat_signals(), MsgKind::JointState, Qos::STREAM),
        (t.robot_description(), MsgKind::String, Qos::LATCHED),
        (topics::TF.into(), MsgKind::Tf, Qos::STREAM),
        (t.controller_reference(), MsgKind::JointState, Qos::STREAM),
    ]
}

/// The header stamp of stamped messages.
fn stamp(msg: &Message) -> Option<Time> {
    match msg {
        Message::RcpSample(m) => Some(m.header.stamp),
        Message::RcpCommand(m) => Some(m.header.stamp),
        Message::JointState(m) => Some(m.header.stamp),
        Message::Diagnostics(m) => Some(m.header.stamp),
        Message::Plan(m) => Some(m.header.stamp),
        Message::ControllerStatus(m) => Some(m.header.stamp),
        Message::Tf(m) => m.transforms.first().map(|t| t.header.stamp),
        Message::Clock(_) | Message::String(_) => None,
    }
}

fn nanos(t: Time) -> u64 {
    t.as_nanos().max(0) as u64
}

/// The counts of one topic at the end of a recording.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct TopicSummary {
    /// The topic.
    pub topic: String,
    /// Its sequence statistics.
    pub stats: crate::GapStats,
    /// Messages that did not encode (not written).
    pub unencodable: u64,
}

/// The recorder node (see the crate doc for what a recording holds).
pub struct RecorderNode<W: Sink> {
    name: String,
    recorded: Vec<Recorded>,
    writer: Option<BagWriter<W>>,
    run_meta: BTreeMap<String, String>,
    duration_s: Option<f64>,
    gaps: GapTracker,
    started: Option<Time>,
    /// Why the recording ends, once the node decided (else: a shutdown request).
    stop_reason: Option<String>,
    /// The first write error; nothing is written after it.
    failure: Option<String>,
    summary: Vec<TopicSummary>,
}

impl<W: Sink> RecorderNode<W> {
    /// A recorder of the topics of namespace `ns` ([`recorded_topics`]) into `writer`: adds
    /// their channels now (so a bad sink fails before the run). `run_meta` becomes the `run`
    /// metadata record, written at start with `namespace` and `start_time_ns` (the node's
    /// clock) added; `duration_s` ends the recording after that long.
    pub fn new(
        ns: &str,
        mut writer: BagWriter<W>,
        mut run_meta: BTreeMap<String, String>,
        duration_s: Option<f64>,
    ) -> Result<Self, BagError> {
        let t = RigTopics::new(ns);
        let mut recorded = Vec::new();
        for (topic, kind, qos) in recorded_topics(ns) {
            let channel = writer.add_topic_raw(
                &topic,
                &kind.type_name(),
                &kind.def().schema_text(),
                &qos.offered_qos_yaml(),
            )?;
            recorded.push(Recorded {
                topic,
                kind,
                qos,
                channel,
                own_sequence: 0,
                unencodable: 0,
            });
        }
        let mut gaps = GapTracker::new();
        for r in &recorded {
            gaps.register(&r.topic);
        }
        run_meta
            .entry("namespace".into())
            .or_insert_with(|| t.namespace().to_string());
        Ok(RecorderNode {
            name: t.node("recorder"),
            recorded,
            writer: Some(writer),
            run_meta,
            duration_s,
            gaps,
            started: None,
            stop_reason: None,
            failure: None,
            summary: Vec::new(),
        })
    }

    /// The file (as its writer names it).
    pub fn path(&self) -> String {
        self.writer
            .as_ref()
            .map_or_else(String::new, |w| w.path().display().to_string())
    }

    /// The sequence statistics so far.
    pub fn gaps(&self) -> &GapTracker {
        &self.gaps
    }

    /// The first write error, if the recording failed.
    pub fn failure(&self) -> Option<&str> {
        self.failure.as_deref()
    }

    /// Per-topic counts, once the recording is finished.
    pub fn summary(&self) -> &[TopicSummary] {
        &self.summary
    }

    /// Writes message `msg` of input `input`, received at `now` from `origin` (the DDS writer
    /// and its sequence number; `None` in process, where the node numbers each topic's
    /// messages 1, 2, 3, … itself). The MCAP `sequence` is that number (truncated to 32 bits);
    /// the publish time the header stamp, else `now`. A message that does not encode is
    /// counted and skipped; a write error is returned (and the writer refuses any more).
    pub fn record(
        &mut self,
        input: usize,
        msg: &Message,
        now: Time,
        origin: Option<Origin>,
    ) -> Result<(), BagError> {
        let Some(r) = self.recorded.get_mut(input) else {
            return Ok(());
        };
        let Some(w) = self.writer.as_mut() else {
            return Ok(());
        };
        let origin = origin.unwrap_or_else(|| {
            r.own_sequence += 1;
            Origin {
                writer: 0,
                sequence: r.own_sequence,
            }
        });
        self.gaps.observe(&r.topic, origin.writer, origin.sequence);
        let cdr = match msg.to_cdr() {
            Ok(c) => c,
            Err(e) => {
                r.unencodable += 1;
                if r.unencodable == 1 || r.unencodable.is_multiple_of(LOG_EVERY) {
                    log::warn!(
                        "{}: {} message(s) that do not encode so far: {e}",
                        r.topic,
                        r.unencodable
                    );
                }
                return Ok(());
            }
        };
        let log = nanos(now);
        let publish = stamp(msg).map_or(log, nanos);
        w.write(r.channel, origin.sequence as u32, log, publish, &cdr)
    }

    /// Arms the flush timer for the messages waiting in the open chunk.
    fn arm_flush(&self, ctx: &mut Context<'_>) {
        let Some(w) = self.writer.as_ref() else {
            return;
        };
        if w.unflushed_messages() == 0 || ctx.timer(TIMER_FLUSH).is_some() {
            return;
        }
        let last = w.last_flush_ns().unwrap_or(nanos(ctx.now()));
        let at = last
            .saturating_add(w.flush_period_ns())
            .min(i64::MAX as u64);
        ctx.set_timer(TIMER_FLUSH, Time::from_nanos(at as i64));
    }

    /// A write failed: the recording ends with exit code 1.
    fn fail(&mut self, e: BagError, ctx: &mut Context<'_>) {
        let why = format!(
            "recording stopped: {e}; {} keeps what was flushed (`pendulum bag recover` finishes it)",
            self.path()
        );
        log::error!("{why}");
        self.failure = Some(e.to_string());
        self.stop_reason = Some(format!("error: {e}"));
        ctx.finish(1, why);
    }

    fn summary_metadata(&self, now: Time) -> BTreeMap<String, String> {
        let mut m = BTreeMap::new();
        for r in &self.recorded {
            let g = self.gaps.stats(&r.topic);
            let t = &r.topic;
            m.insert(format!("{t}.messages"), g.messages.to_string());
            m.insert(format!("{t}.gaps"), g.gaps.to_string());
            m.insert(format!("{t}.missing"), g.missing.to_string());
            m.insert(format!("{t}.duplicates"), g.duplicates.to_string());
            m.insert(format!("{t}.publishers"), g.writers.to_string());
            if r.unencodable > 0 {
                m.insert(format!("{t}.unencodable"), r.unencodable.to_string());
            }
        }
        let start = self.started.unwrap_or(now);
        m.insert(
            "duration_s".into(),
            format!("{:.3}", (now.as_nanos() - start.as_nanos()) as f64 * 1e-9),
        );
        m.insert(
            "stop_reason".into(),
            self.stop_reason
                .clone()
                .unwrap_or_else(|| "shutdown".into()),
        );
        m
    }

    /// The per-topic counts as printed at the end (the launch scripts show them).
    fn counts_text(&self, path: &str) -> String {
        let mut s = format!("{path}:");
        for t in &self.summary {
            let g = &t.stats;
            s.push_str(&format!(
                "\n  {:<32} {:>8} messages, {} gaps ({} missing), {} duplicates, {} publishers{}",
                t.topic,
                g.messages,
                g.gaps,
                g.missing,
                g.duplicates,
                g.writers,
                if t.unencodable > 0 {
                    format!(", {} not encodable", t.unencodable)
                } else {
                    String::new()
                }
            ));
        }
        s
    }
}

impl<W: Sink + 'static> Node for RecorderNode<W> {
    fn name(&self) -> &str {
        &self.name
    }

    fn ports(&self) -> Ports {
        let mut p = Ports::new();
        for r in &self.recorded {
            p.inputs.push(pendulum_runtime::Port {
                topic: r.topic.clone(),
                kind: r.kind,
                qos: Qos {
                    depth: r.qos.depth.max(RECORDER_DEPTH),
                    ..r.qos
                },
            });
        }
        p.timers = 2;
        p
    }

    fn start(&mut self, ctx: &mut Context<'_>) {
        let now = ctx.now();
        self.started = Some(now);
        self.run_meta
            .insert("start_time_ns".into(), nanos(now).to_string());
        let meta = self.run_meta.clone();
        let Some(w) = self.writer.as_mut() else {
            return;
        };
        if let Err(e) = w.write_metadata(RUN_METADATA, &meta) {
            self.fail(e, ctx);
            return;
        }
        if let Some(d) = self.duration_s {
            ctx.set_timer(
                TIMER_DURATION,
                Time::from_nanos(now.as_nanos() + (d * 1e9).round() as i64),
            );
        }
        log::info!(
            "recording {} topics to {}",
            self.recorded.len(),
            self.path()
        );
    }

    fn on_message(&mut self, input: usize, msg: &Message, ctx: &mut Context<'_>) {
        if self.failure.is_some() {
            return;
        }
        match self.record(input, msg, ctx.now(), ctx.origin()) {
            Ok(()) => self.arm_flush(ctx),
            Err(e) => self.fail(e, ctx),
        }
    }

    fn on_timer(&mut self, timer: usize, ctx: &mut Context<'_>) {
        match timer {
            TIMER_FLUSH => {
                let Some(w) = self.writer.as_mut() else {
                    return;
                };
                if let Err(e) = w.flush_if_due(nanos(ctx.now())) {
                    self.fail(e, ctx);
                    return;
                }
                // Flushed by a message in between: the newer ones wait for the next period.
                self.arm_flush(ctx);
            }
            TIMER_DURATION => {
                self.stop_reason = Some("duration".into());
                ctx.finish(0, "duration reached");
            }
            _ => {}
        }
    }

    /// What is recorded, read-only: the topics, the duration and the run's metadata.
    fn parameters(&self) -> Vec<ParamDecl> {
        let topics: Vec<&str> = self.recorded.iter().map(|r| r.topic.as_str()).collect();
        vec![
            ParamDecl::read_only(
                "topics",
                ParamValue::String(topics.join(",")),
                "the topics recorded",
            ),
            ParamDecl::read_only(
                "duration_s",
                ParamValue::Double(self.duration_s.unwrap_or(0.0)),
                "the recording ends after this long [s] (0: when shut down)",
            ),
            ParamDecl::read_only(
                "metadata",
                ParamValue::String(
                    self.run_meta
                        .iter()
                        .map(|(k, v)| format!("{k}={v}"))
                        .collect::<Vec<_>>()
                        .join(","),
                ),
                "the run's metadata written into the file",
            ),
        ]
    }

    fn diagnostics(&self, r: &mut Report) {
        let (mut messages, mut gaps, mut missing) = (0, 0, 0);
        for s in self.gaps.topics().values() {
            messages += s.messages;
            gaps += s.gaps;
            missing += s.missing;
        }
        let level = if self.failure.is_some() {
            DiagnosticStatus::ERROR
        } else if gaps > 0 {
            DiagnosticStatus::WARN
        } else {
            DiagnosticStatus::OK
        };
        r.status(
            level,
            match &self.failure {
                Some(e) => format!("recording stopped: {e}"),
                None => format!("{messages} messages, {gaps} gaps ({missing} missing)"),
            },
        );
        r.value("file", self.path());
        r.value("messages", messages);
        r.value("gaps", gaps);
        r.value("missing", missing);
    }

    fn stop(&mut self, ctx: &mut Context<'_>) {
        let Some(mut w) = self.writer.take() else {
            return;
        };
        let now = ctx.now();
        let path = w.path().display().to_string();
        self.summary = self
            .recorded
            .iter()
            .map(|r| TopicSummary {
                topic: r.topic.clone(),
                stats: self.gaps.stats(&r.topic),
                unencodable: r.unencodable,
            })
            .collect();
        log::info!("{}", self.counts_text(&path));
        let meta = self.summary_metadata(now);
        let finished = w
            .write_metadata(RECORDING_METADATA, &meta)
            .and_then(|()| w.finish())
            .and_then(|mut out| {
                out.sync()
                    .map_err(|e| BagError::io(std::path::Path::new(&path), "sync", e))
            });
        if let Err(e) = finished {
            if self.failure.is_none() {
                let why = format!(
                    "cannot finish the recording: {e}; {path} keeps what was flushed (`pendulum bag recover` finishes it)"
                );
                log::error!("{why}");
                self.failure = Some(e.to_string());
                ctx.finish(1, why);
            } else {
                log::warn!("after the failure the file is left as flushed: {e}");
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use pendulum_msgs::{Header, RcpSample};
    use std::io::Cursor;

    fn node() -> RecorderNode<Cursor<Vec<u8>>> {
        let w = BagWriter::new(Cursor::new(Vec::new()), std::path::Path::new("mem.mcap")).unwrap();
        RecorderNode::new("rig", w, BTreeMap::new(), None).unwrap()
    }

    #[test]
    fn what_is_recorded_is_a_set_of_read_only_parameters() {
        let p = node().parameters();
        let get = |n: &str| p.iter().find(|d| d.name == n).unwrap().value.clone();
        let ParamValue::String(topics) = get("topics") else {
            panic!("topics is a string")
        };
        assert!(
            topics.split(',').any(|t| t == "/rig/rcp/command"),
            "{topics}"
        );
        assert_eq!(get("duration_s"), ParamValue::Double(0.0));
        assert!(p.iter().all(|d| d.read_only));
    }

    fn sample(seq: u32) -> Message {
        RcpSample {
            header: Header {
                stamp: Time::from_nanos(seq as i64 * 1_000_000),
                frame_id: "rig".into(),
            },
            sequence: seq,
            ..RcpSample::default()
        }
        .into()
    }

    #[test]
    fn dds_sequence_numbers_give_gaps_per_writer() {
        let mut n = node();
        let now = Time::from_nanos(1);
        let o = |writer, sequence| Some(Origin { writer, sequence });
        for (w, s) in [(7, 1), (7, 2), (9, 1), (7, 5), (9, 2), (7, 5)] {
            n.record(0, &sample(s as u32), now, o(w, s)).unwrap();
        }
        let g = n.gaps().stats("/rig/rcp/sample");
        assert_eq!(
            (g.messages, g.gaps, g.missing, g.duplicates, g.writers),
            (6, 1, 2, 1, 2)
        );
    }

    #[test]
    fn without_an_origin_each_topic_is_numbered_in_arrival_order() {
        let mut n = node();
        let now = Time::from_nanos(1);
        for s in [10, 11, 30] {
            n.record(0, &sample(s), now, None).unwrap();
        }
        n.record(2, &pendulum_msgs::JointState::default().into(), now, None)
            .unwrap();
        let g = n.gaps().stats("/rig/rcp/sample");
        assert_eq!((g.messages, g.gaps, g.writers), (3, 0, 1));
        assert_eq!(n.gaps().stats("/rig/joint_states").messages, 1);
        // An input the node does not have is ignored.
        n.record(99, &sample(1), now, None).unwrap();
    }

    #[test]
    fn a_waiting_chunk_is_finished_one_flush_period_later_even_when_idle() {
        use pendulum_runtime::bench::Bench;
        let (mut b, _) = Bench::start(node(), 10.0);
        assert_eq!(b.timer(TIMER_FLUSH), None);
        b.input(10.0, 0, sample(1));
        // The first message starts the flush clock: due one period later.
        assert_eq!(b.timer(TIMER_FLUSH), Some(10.1));
        b.input(10.05, 0, sample(2));
        assert_eq!(b.timer(TIMER_FLUSH), Some(10.1));
        b.advance_to(10.5);
        assert_eq!(b.timer(TIMER_FLUSH), None, "flushed, nothing waits");
        assert_eq!(b.node.writer.as_ref().unwrap().unflushed_messages(), 0);
        b.stop();
        assert!(b.node.failure().is_none());
        assert_eq!(b.node.summary()[0].stats.messages, 2);
        assert!(b.finished().is_none());
    }
}
