//! `pendulum-recorder`: records the rig's topics to an MCAP file that ROS 2 tools read (see
//! the library doc for what the file holds).
//!
//! | topic | type | QoS |
//! |---|---|---|
//! | `/<ns>/rcp/sample` | `pendulum_msgs/msg/RcpSample` | `qos::stream()`: reliable, volatile, keep-last 1000 |
//! | `/<ns>/rcp/command` | `pendulum_msgs/msg/RcpCommand` | `qos::stream()` |
//! | `/<ns>/joint_states` | `sensor_msgs/msg/JointState` | `qos::stream()` |
//! | `/<ns>/sim/true_state` | `sensor_msgs/msg/JointState` | `qos::stream()` |
//! | `/clock` | `rosgraph_msgs/msg/Clock` | `qos::default_profile()`: reliable, volatile, keep-last 10 |
//! | `/diagnostics` | `diagnostic_msgs/msg/DiagnosticArray` | `qos::default_profile()` |
//! | `/<ns>/plan` | `pendulum_msgs/msg/Plan` | `qos::latched()`: reliable, transient-local, keep-last 1 |
//! | `/<ns>/controller/status` | `pendulum_msgs/msg/ControllerStatus` | `qos::stream()` |
//! | `/<ns>/controller/command` | `std_msgs/msg/String` | `qos::default_profile()` |
//! | `/<ns>/deadbeat/signals` | `sensor_msgs/msg/JointState` | `qos::stream()` |
//!
//! All are subscriptions. Every subscription is polled with mio (50 ms timeout) on the main
//! thread and drained on readiness. Each message is stored with log time = wall-clock receive
//! time, publish time = header stamp (receive time for `/clock`), sequence = the DDS writer's
//! sequence number. Chunks are finished every 100 ms (also when idle), so a kill loses at most
//! that; `pendulum bag recover` finishes such a file. On SIGINT/SIGTERM (or `--duration`) the
//! recorder drains what is pending, writes the metadata record `recording` (per-topic message,
//! gap and duplicate counts), finishes the file and prints the counts. A write error stops the
//! recording; what was flushed stays in the file.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use anyhow::Context as _;
use pendulum_msgs::{
    Clock, ControllerStatus, DiagnosticArray, JointState, Plan, RcpCommand, RcpSample, RosMessage,
    StringMsg, Time,
};
use pendulum_recorder::{BagError, BagWriter, ChannelId, GapTracker};
use pendulum_ros::args::Args;
use pendulum_ros::mio1::{Events, Interest, Poll, Token};
use pendulum_ros::shutdown::Shutdown;
use pendulum_ros::topics::{self, RigTopics};
use pendulum_ros::{qos, QosProfile, RosEnv, RosNode, Subscription};

const USAGE: &str = "\
usage: pendulum-recorder --out FILE.mcap [options]
  --out FILE.mcap      output file (required; an existing file is never overwritten)
  --ns NAME            topic namespace (default cart_pendulum)
  --meta K=V,K=V,..    run description for the metadata record `run` (e.g. scenario=balance,rig=triple)
  --duration S         stop after S seconds (default: until SIGINT/SIGTERM)";

fn main() -> std::process::ExitCode {
    match run() {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("pendulum-recorder: {e:#}");
            std::process::ExitCode::FAILURE
        }
    }
}

/// The header stamp of stamped types.
trait Stamped {
    fn stamp(&self) -> Option<Time>;
}

impl Stamped for RcpSample {
    fn stamp(&self) -> Option<Time> {
        Some(self.header.stamp)
    }
}
impl Stamped for RcpCommand {
    fn stamp(&self) -> Option<Time> {
        Some(self.header.stamp)
    }
}
impl Stamped for JointState {
    fn stamp(&self) -> Option<Time> {
        Some(self.header.stamp)
    }
}
impl Stamped for DiagnosticArray {
    fn stamp(&self) -> Option<Time> {
        Some(self.header.stamp)
    }
}
impl Stamped for Clock {
    fn stamp(&self) -> Option<Time> {
        None
    }
}
impl Stamped for Plan {
    fn stamp(&self) -> Option<Time> {
        Some(self.header.stamp)
    }
}
impl Stamped for ControllerStatus {
    fn stamp(&self) -> Option<Time> {
        Some(self.header.stamp)
    }
}
impl Stamped for StringMsg {
    fn stamp(&self) -> Option<Time> {
        None
    }
}

/// A subscription recorded to one channel.
struct Stream<T: RosMessage> {
    sub: Subscription<T>,
    topic: String,
    channel: ChannelId,
    undecodable: u64,
}

/// What the main loop needs of a stream, whatever its type.
trait Drain {
    fn source(&mut self) -> &mut dyn pendulum_ros::mio1::event::Source;
    /// Takes every pending sample and writes it; returns how many.
    fn drain(
        &mut self,
        w: &mut BagWriter<std::io::BufWriter<std::fs::File>>,
        gaps: &mut GapTracker,
    ) -> Result<usize, BagError>;
    fn topic(&self) -> &str;
    fn undecodable(&self) -> u64;
}

fn nanos(t: Time) -> u64 {
    t.as_nanos().max(0) as u64
}

impl<T: RosMessage + Stamped> Drain for Stream<T> {
    fn source(&mut self) -> &mut dyn pendulum_ros::mio1::event::Source {
        &mut self.sub
    }

    fn drain(
        &mut self,
        w: &mut BagWriter<std::io::BufWriter<std::fs::File>>,
        gaps: &mut GapTracker,
    ) -> Result<usize, BagError> {
        let mut n = 0;
        loop {
            match self.sub.take() {
                Ok(Some((msg, info))) => {
                    let log = nanos(Time::now_wall());
                    let publish = msg.stamp().map_or(log, nanos);
                    let seq = info.sequence_number();
                    let writer = u128::from_le_bytes(info.publisher_gid().to_bytes16());
                    gaps.observe(&self.topic, writer, seq.max(0) as u64);
                    w.write_message(self.channel, seq as u32, log, publish, &msg)?;
                    n += 1;
                }
                Ok(None) => return Ok(n),
                Err(e) => {
                    if self.undecodable == 0 {
                        eprintln!("pendulum-recorder: {}: undecodable sample: {e}", self.topic);
                    }
                    self.undecodable += 1;
                    return Ok(n);
                }
            }
        }
    }

    fn topic(&self) -> &str {
        &self.topic
    }

    fn undecodable(&self) -> u64 {
        self.undecodable
    }
}

fn stream<T: RosMessage + Stamped>(
    node: &mut RosNode,
    w: &mut BagWriter<std::io::BufWriter<std::fs::File>>,
    topic: &str,
    profile: &QosProfile,
) -> anyhow::Result<Box<dyn Drain>> {
    let sub = node.subscription::<T>(topic, profile)?;
    let channel = w.add_topic::<T>(topic, &qos::offered_qos_yaml(profile))?;
    Ok(Box::new(Stream {
        sub,
        topic: topic.to_string(),
        channel,
        undecodable: 0,
    }))
}

fn run() -> anyhow::Result<()> {
    let mut args = Args::from_env(&[], USAGE)?;
    let out: PathBuf = args.required::<String>("out")?.into();
    let ns: String = args.get("ns", topics::CART_PENDULUM.to_string())?;
    let meta = args.opt("meta");
    let duration: f64 = args.get("duration", 0.0)?;
    args.finish()?;
    let mut run_meta = match &meta {
        None => BTreeMap::new(),
        Some(m) => pendulum_recorder::parse_key_values(m)
            .map_err(|e| anyhow::anyhow!("--meta: {e}\n\n{USAGE}"))?,
    };
    let command_line: Vec<String> = std::env::args().collect();
    run_meta
        .entry("command_line".into())
        .or_insert_with(|| command_line.join(" "));
    run_meta.entry("namespace".into()).or_insert(ns.clone());
    run_meta.insert("start_time_ns".into(), nanos(Time::now_wall()).to_string());

    let shutdown = Shutdown::install()?;
    let env = RosEnv::from_env()?;
    let topics = RigTopics::new(&ns);
    let mut w = BagWriter::create(&out)?;
    w.write_metadata(pendulum_recorder::RUN_METADATA, &run_meta)?;
    let mut node = RosNode::new(&topics.node("recorder"), &env)?;
    let s = qos::stream();
    let d = qos::default_profile();
    let mut streams: Vec<Box<dyn Drain>> = vec![
        stream::<RcpSample>(&mut node, &mut w, &topics.sample(), &s)?,
        stream::<RcpCommand>(&mut node, &mut w, &topics.command(), &s)?,
        stream::<JointState>(&mut node, &mut w, &topics.joint_states(), &s)?,
        stream::<JointState>(&mut node, &mut w, &topics.true_state(), &s)?,
        stream::<Clock>(&mut node, &mut w, topics::CLOCK, &d)?,
        stream::<DiagnosticArray>(&mut node, &mut w, topics::DIAGNOSTICS, &d)?,
        stream::<Plan>(&mut node, &mut w, &topics.plan(), &qos::latched())?,
        stream::<ControllerStatus>(&mut node, &mut w, &topics.controller_status(), &s)?,
        stream::<StringMsg>(&mut node, &mut w, &topics.controller_command(), &d)?,
        stream::<JointState>(&mut node, &mut w, &topics.deadbeat_signals(), &s)?,
    ];
    let mut poll = Poll::new()?;
    for (i, s) in streams.iter_mut().enumerate() {
        poll.registry()
            .register(s.source(), Token(i), Interest::READABLE)?;
    }
    let mut gaps = GapTracker::new();
    for s in &streams {
        gaps.register(s.topic());
    }
    eprintln!(
        "pendulum-recorder: recording {} topics to {} (domain {}{})",
        streams.len(),
        out.display(),
        env.domain_id,
        if env.localhost_only {
            ", localhost only"
        } else {
            ""
        }
    );

    let start = Instant::now();
    let mut events = Events::with_capacity(64);
    let mut failure: Option<anyhow::Error> = None;
    'record: while !shutdown.requested() {
        if duration > 0.0 && start.elapsed().as_secs_f64() >= duration {
            break;
        }
        if let Err(e) = poll.poll(&mut events, Some(Duration::from_millis(50))) {
            if e.kind() != std::io::ErrorKind::Interrupted {
                failure = Some(anyhow::Error::new(e).context("poll"));
                break;
            }
        }
        // Readiness is edge-triggered: drain every ready subscription until empty. Samples can
        // also arrive between a poll and a take, so the others are cheap to check as well.
        for s in streams.iter_mut() {
            if let Err(e) = s.drain(&mut w, &mut gaps) {
                failure = Some(e.into());
                break 'record;
            }
        }
        if let Err(e) = w.flush_if_due(nanos(Time::now_wall())) {
            failure = Some(e.into());
            break;
        }
    }

    if failure.is_none() {
        // Drain what is pending: until a pass finds nothing, at most 200 ms.
        let end = Instant::now() + Duration::from_millis(200);
        loop {
            let mut n = 0;
            for s in streams.iter_mut() {
                match s.drain(&mut w, &mut gaps) {
                    Ok(k) => n += k,
                    Err(e) => {
                        failure = Some(e.into());
                        break;
                    }
                }
            }
            if n == 0 || failure.is_some() || Instant::now() >= end {
                break;
            }
            let _ = poll.poll(&mut events, Some(Duration::from_millis(20)));
        }
    }

    let mut summary = BTreeMap::new();
    for s in &streams {
        let g = gaps.stats(s.topic());
        let t = s.topic();
        summary.insert(format!("{t}.messages"), g.messages.to_string());
        summary.insert(format!("{t}.gaps"), g.gaps.to_string());
        summary.insert(format!("{t}.missing"), g.missing.to_string());
        summary.insert(format!("{t}.duplicates"), g.duplicates.to_string());
        summary.insert(format!("{t}.publishers"), g.writers.to_string());
        summary.insert(format!("{t}.undecodable"), s.undecodable().to_string());
    }
    summary.insert(
        "duration_s".into(),
        format!("{:.3}", start.elapsed().as_secs_f64()),
    );
    summary.insert(
        "stop_reason".into(),
        match &failure {
            None => "shutdown".to_string(),
            Some(e) => format!("error: {e:#}"),
        },
    );
    print_counts(&out, &gaps, &streams);
    match finish(w, &summary) {
        Ok(()) => {}
        Err(e) if failure.is_none() => failure = Some(e),
        Err(e) => eprintln!("pendulum-recorder: {e:#}"),
    }
    match failure {
        None => Ok(()),
        Some(e) => Err(e.context(format!(
            "recording stopped; {} keeps what was flushed (`pendulum bag recover` finishes it)",
            out.display()
        ))),
    }
}

fn finish(
    mut w: BagWriter<std::io::BufWriter<std::fs::File>>,
    summary: &BTreeMap<String, String>,
) -> anyhow::Result<()> {
    let path = w.path().to_path_buf();
    w.write_metadata(pendulum_recorder::RECORDING_METADATA, summary)
        .context("writing the recording metadata")?;
    let file = w.finish()?;
    file.get_ref()
        .sync_all()
        .with_context(|| format!("sync {}", path.display()))?;
    Ok(())
}

fn print_counts(out: &Path, gaps: &GapTracker, streams: &[Box<dyn Drain>]) {
    eprintln!("pendulum-recorder: {}:", out.display());
    for s in streams {
        let g = gaps.stats(s.topic());
        eprintln!(
            "  {:<32} {:>8} messages, {} gaps ({} missing), {} duplicates, {} publishers{}",
            s.topic(),
            g.messages,
            g.gaps,
            g.missing,
            g.duplicates,
            g.writers,
            if s.undecodable() > 0 {
                format!(", {} undecodable", s.undecodable())
            } else {
                String::new()
            }
        );
    }
}
