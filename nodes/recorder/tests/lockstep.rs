//! The recorder in process: a small publishing node and the recorder in the one-process
//! lockstep executor, then the file read back with the crate's reader.

use std::collections::BTreeMap;
use std::path::PathBuf;

use pendulum_msgs::{Clock, Header, RcpSample, StringMsg, Time};
use pendulum_recorder::{read_bag, BagWriter, RecorderNode, RECORDING_METADATA, RUN_METADATA};
use pendulum_runtime::topics::{self, RigTopics};
use pendulum_runtime::{Context, Lockstep, Message, Node, Ports, Qos, RunEnd};

/// Ticks of 1 ms: one `/clock`, one sample, and an operator string every second tick.
const TICKS: u32 = 1500;

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("pendulum_recorder_{name}_{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn ms(k: u32) -> Time {
    Time::from_nanos(k as i64 * 1_000_000)
}

/// Publishes `TICKS` ticks on a timer, then finishes.
struct Source {
    topics: RigTopics,
    k: u32,
}

impl Node for Source {
    fn name(&self) -> &str {
        "/rig/source"
    }

    fn ports(&self) -> Ports {
        let mut p = Ports::new();
        p.output::<Clock>(topics::CLOCK, Qos::DEFAULT);
        p.output::<RcpSample>(self.topics.sample(), Qos::STREAM);
        p.output::<StringMsg>(self.topics.controller_command(), Qos::DEFAULT);
        p.timers = 1;
        p
    }

    fn start(&mut self, ctx: &mut Context<'_>) {
        ctx.set_timer(0, ms(1));
    }

    fn on_message(&mut self, _: usize, _: &Message, _: &mut Context<'_>) {}

    fn on_timer(&mut self, _: usize, ctx: &mut Context<'_>) {
        self.k += 1;
        let k = self.k;
        ctx.publish(0, Clock { clock: ms(k) });
        ctx.publish(
            1,
            RcpSample {
                header: Header {
                    stamp: ms(k),
                    frame_id: "rig".into(),
                },
                sequence: k,
                unit_time_us: k as u64 * 1000,
                ..RcpSample::default()
            },
        );
        if k.is_multiple_of(2) {
            ctx.publish(
                2,
                StringMsg {
                    data: format!("tick {k}"),
                },
            );
        }
        if k == TICKS {
            ctx.finish(0, "done");
        } else {
            ctx.set_timer(0, ms(k + 1));
        }
    }
}

#[test]
fn records_a_lockstep_run_in_order_and_finishes_the_file() {
    let path = tmp("lockstep").join("run.mcap");
    let meta = BTreeMap::from([("scenario".to_string(), "test".to_string())]);
    let writer = BagWriter::create(&path).unwrap();
    let mut ls = Lockstep::new();
    let src = ls.add(Source {
        topics: RigTopics::new("rig"),
        k: 0,
    });
    let rec = ls.add(RecorderNode::new("rig", writer, meta, None).unwrap());
    let end = ls.run(None, None).unwrap();
    assert!(
        matches!(&end, RunEnd::Finished { node, .. } if node == "/rig/source"),
        "{end:?}"
    );
    assert_eq!(ls.node::<Source>(src).unwrap().k, TICKS);
    // The source's last tick is still in flight (the executor stops a node that finished
    // before delivering what it published last, and `stop` delivers only after stopping
    // everyone): deliver it at the same time, then stop.
    let now = ls.now();
    assert_eq!(ls.run(Some(now), None).unwrap(), RunEnd::Until);
    assert_eq!(ls.now(), now);
    ls.stop();
    let r = ls
        .node::<RecorderNode<std::io::BufWriter<std::fs::File>>>(rec)
        .unwrap();
    assert!(r.failure().is_none(), "{:?}", r.failure());
    let sample = r
        .summary()
        .iter()
        .find(|t| t.topic == "/rig/rcp/sample")
        .unwrap();
    assert_eq!(
        (sample.stats.messages, sample.stats.gaps),
        (TICKS as u64, 0)
    );

    let bag = read_bag(&path).unwrap();
    assert!(bag.is_complete(), "{:?}", bag.end);
    // Every recorded topic has its channel, with its publishers' QoS.
    assert_eq!(bag.topics().len(), 13, "{:?}", bag.topics());
    let ch = bag.channels_of("/rig/plan").next().unwrap();
    assert!(ch.metadata[pendulum_recorder::QOS_METADATA_KEY].contains("durability: 1\n"));

    // Samples: every one, in publication order, log time = the lockstep clock (the /clock
    // published just before), publish time = the stamp, sequence = the number on the topic.
    let samples = bag.messages::<RcpSample>("/rig/rcp/sample").unwrap();
    assert_eq!(samples.len(), TICKS as usize);
    for (i, (log, s)) in samples.iter().enumerate() {
        let k = i as u32 + 1;
        assert_eq!(s.sequence, k);
        assert_eq!(*log, ms(k).as_nanos() as u64);
    }
    let raw = bag.raw_messages("/rig/rcp/sample");
    assert!(raw
        .iter()
        .enumerate()
        .all(|(i, m)| m.sequence == i as u32 + 1 && m.publish_time_ns == m.log_time_ns));
    let clocks = bag.messages::<Clock>(topics::CLOCK).unwrap();
    assert_eq!(clocks.len(), TICKS as usize);
    assert!(clocks
        .iter()
        .all(|(log, c)| *log == c.clock.as_nanos() as u64));
    let strings = bag
        .messages::<StringMsg>("/rig/controller/command")
        .unwrap();
    assert_eq!(strings.len(), TICKS as usize / 2);
    assert_eq!(strings[0].1.data, "tick 2");
    // The executor's diagnostics of both nodes at 1 s of the clock.
    let diag = bag
        .messages::<pendulum_msgs::DiagnosticArray>(topics::DIAGNOSTICS)
        .unwrap();
    assert!(!diag.is_empty());
    assert!(diag
        .iter()
        .any(|(_, d)| d.status[0].name == "/rig/recorder"));

    let run = bag.metadata(RUN_METADATA).unwrap();
    assert_eq!(run["scenario"], "test");
    assert_eq!(run["namespace"], "rig");
    assert_eq!(run["start_time_ns"], "0");
    let rec = bag.metadata(RECORDING_METADATA).unwrap();
    assert_eq!(rec["/rig/rcp/sample.messages"], TICKS.to_string());
    assert_eq!(rec["/rig/rcp/sample.gaps"], "0");
    assert_eq!(rec["/rig/rcp/sample.publishers"], "1");
    assert_eq!(rec["/rig/joint_states.messages"], "0");
    assert_eq!(rec["duration_s"], "1.500");
    assert_eq!(rec["stop_reason"], "shutdown");
}

#[test]
fn a_duration_ends_the_recording() {
    let path = tmp("duration").join("run.mcap");
    let writer = BagWriter::create(&path).unwrap();
    let mut ls = Lockstep::new();
    ls.add(Source {
        topics: RigTopics::new("rig"),
        k: 0,
    });
    ls.add(RecorderNode::new("rig", writer, BTreeMap::new(), Some(0.5)).unwrap());
    let end = ls.run(None, None).unwrap();
    assert!(
        matches!(&end, RunEnd::Finished { node, finish } if node == "/rig/recorder" && finish.code == 0),
        "{end:?}"
    );
    ls.stop();
    let bag = read_bag(&path).unwrap();
    assert!(bag.is_complete());
    let n = bag.raw_messages("/rig/rcp/sample").len();
    assert!((499..=501).contains(&n), "{n}");
    assert_eq!(
        bag.metadata(RECORDING_METADATA).unwrap()["stop_reason"],
        "duration"
    );
}

#[cfg(feature = "cli")]
#[test]
fn existing_files_and_bad_paths_are_refused_by_name() {
    use clap::Parser;
    use pendulum_recorder::cli::{launch, RecorderArgs};

    #[derive(Parser)]
    struct Cli {
        #[command(flatten)]
        a: RecorderArgs,
    }
    let dir = tmp("cli");
    let existing = dir.join("there.mcap");
    std::fs::write(&existing, b"keep me").unwrap();
    let a = Cli::parse_from(["x", "--out", existing.to_str().unwrap()]).a;
    let e = format!("{:#}", launch(&a).err().unwrap());
    assert!(
        e.contains("there.mcap") && e.contains("exists already"),
        "{e}"
    );
    assert_eq!(std::fs::read(&existing).unwrap(), b"keep me");
    let missing = dir.join("no/such/dir/x.mcap");
    let a = Cli::parse_from(["x", "--out", missing.to_str().unwrap()]).a;
    let e = format!("{:#}", launch(&a).err().unwrap());
    assert!(
        e.contains("no/such/dir/x.mcap") && e.contains("cannot open"),
        "{e}"
    );
    assert!(Cli::try_parse_from(["x", "--out", "a.mcap", "--meta", "novalue"]).is_err());
    assert!(Cli::try_parse_from(["x", "--out", "a.mcap", "--duration", "-1"]).is_err());
}
