//! Writer → file → reader round trips of the public API.

use std::collections::BTreeMap;
use std::path::PathBuf;

use pendulum_msgs::{Clock, Header, JointState, RcpSample, RosMessage, Time};
use pendulum_recorder::{
    read_bag, recover, BagError, BagWriter, StopReason, FLUSH_PERIOD_NS, QOS_METADATA_KEY,
};

const QOS: &str = "- history: 1\n  depth: 1000\n  reliability: 1\n  durability: 2\n";

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("pendulum_recorder_{name}_{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn js(i: u32) -> JointState {
    JointState {
        header: Header {
            stamp: Time::from_nanos(5_000_000_000 + i as i64 * 1_000_000),
            frame_id: "rig".into(),
        },
        name: vec!["cart".into(), "theta1".into()],
        position: vec![(i as f64 * 0.01).sin(), 0.5],
        velocity: vec![0.0, -1.0],
        effort: vec![],
    }
}

#[test]
fn round_trip_with_schemas_qos_and_metadata() {
    let dir = tmp("round_trip");
    let path = dir.join("a.mcap");
    let mut w = BagWriter::create(&path).unwrap();
    let run = BTreeMap::from([("scenario".to_string(), "swing-up".to_string())]);
    w.write_metadata("run", &run).unwrap();
    let a = w.add_topic::<JointState>("/ns/joint_states", QOS).unwrap();
    let b = w
        .add_topic::<JointState>("/ns/sim/true_state", QOS)
        .unwrap();
    let c = w.add_topic::<Clock>("/clock", QOS).unwrap();
    assert_ne!(a, b);
    // 1 s at 1 kHz: the chunk is closed every 100 ms of log time.
    for i in 0..1000u32 {
        let m = js(i);
        let log = 7_000_000_000 + i as u64 * 1_000_000;
        let stamp = m.header.stamp.as_nanos() as u64;
        w.write_message(a, i + 1, log, stamp, &m).unwrap();
        w.write_message(b, i + 1, log, stamp, &m).unwrap();
        if i % 10 == 0 {
            w.write_message(
                c,
                i / 10 + 1,
                log,
                log,
                &Clock {
                    clock: m.header.stamp,
                },
            )
            .unwrap();
        }
    }
    assert_eq!(w.message_count(a), 1000);
    w.write_metadata("recording", &BTreeMap::from([("k".into(), "v".into())]))
        .unwrap();
    w.finish().unwrap();

    let bag = read_bag(&path).unwrap();
    assert!(bag.is_complete(), "{:?}", bag.end);
    assert_eq!(bag.profile, "ros2");
    assert!(bag.library.starts_with("pendulum_recorder/"));
    assert_eq!(
        bag.topics(),
        ["/clock", "/ns/joint_states", "/ns/sim/true_state"]
    );
    // About 10 message chunks (one per 100 ms) plus one per topic definition.
    assert!(
        (10..=15).contains(&(bag.end.chunks)),
        "{} chunks",
        bag.end.chunks
    );
    let ch = bag.channels_of("/ns/joint_states").next().unwrap();
    assert_eq!(ch.schema_name, "sensor_msgs/msg/JointState");
    assert_eq!(ch.schema_encoding, "ros2msg");
    assert_eq!(ch.schema_text, JointState::schema_text());
    assert!(ch.schema_text.contains("MSG: builtin_interfaces/Time"));
    assert_eq!(ch.message_encoding, "cdr");
    assert_eq!(ch.metadata[QOS_METADATA_KEY], QOS);
    assert_eq!(ch.messages[3].sequence, 4);
    assert_eq!(ch.messages[3].log_time_ns, 7_003_000_000);
    assert_eq!(ch.messages[3].publish_time_ns, 5_003_000_000);

    let msgs = bag.messages::<JointState>("/ns/sim/true_state").unwrap();
    assert_eq!(msgs.len(), 1000);
    assert_eq!(msgs[999].1, js(999));
    assert_eq!(bag.messages::<Clock>("/clock").unwrap().len(), 100);
    assert_eq!(bag.metadata("run").unwrap()["scenario"], "swing-up");
    assert_eq!(bag.metadata("recording").unwrap()["k"], "v");
    assert_eq!(
        bag.log_time_span(),
        Some((7_000_000_000, 7_000_000_000 + 999 * 1_000_000))
    );

    // Typed access errors name the topic and type.
    let e = bag.messages::<RcpSample>("/clock").unwrap_err();
    assert!(matches!(e, BagError::WrongType { .. }), "{e}");
    assert!(e.to_string().contains("rosgraph_msgs/msg/Clock"), "{e}");
    let e = bag.messages::<Clock>("/nope").unwrap_err();
    assert!(e.to_string().contains("no topic /nope"), "{e}");

    // The mcap crate's indexed reader agrees.
    let bytes = std::fs::read(&path).unwrap();
    let summary = mcap::Summary::read(&bytes).unwrap().unwrap();
    let stats = summary.stats.unwrap();
    assert_eq!(stats.message_count, 2100);
    assert_eq!(stats.schema_count, 2);
    assert_eq!(summary.metadata_indexes.len(), 2);

    // Never overwrites.
    let e = BagWriter::create(&path).err().unwrap();
    assert!(matches!(e, BagError::Exists { .. }), "{e}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn flush_is_by_log_time() {
    assert_eq!(FLUSH_PERIOD_NS, 100_000_000);
    let dir = tmp("flush");
    let path = dir.join("f.mcap");
    let mut w = BagWriter::create(&path).unwrap();
    let a = w.add_topic::<Clock>("/clock", QOS).unwrap();
    let size = || std::fs::metadata(&path).unwrap().len();
    w.write_message(a, 1, 0, 0, &Clock::default()).unwrap();
    let after_first = size();
    w.write_message(a, 2, 99_000_000, 0, &Clock::default())
        .unwrap();
    // Both still in the open chunk (at most the chunk header reached the file).
    assert!(!w.flush_if_due(99_999_999).unwrap());
    w.write_message(a, 3, 100_000_000, 0, &Clock::default())
        .unwrap();
    let after_flush = size();
    assert!(
        after_flush > after_first + 30,
        "{after_first} -> {after_flush}"
    );
    // A writer dropped mid-chunk (as in a kill): the flushed chunk survives recovery.
    w.write_message(a, 4, 150_000_000, 0, &Clock::default())
        .unwrap();
    std::mem::forget(w); // no finish, no drop: the file is as a killed recorder leaves it
    let out = dir.join("r.mcap");
    let report = recover(&path, &out).unwrap();
    assert_eq!(report.messages["/clock"], 3, "{report}");
    assert!(
        matches!(
            report.end.reason,
            StopReason::UnfinishedChunk { .. }
                | StopReason::Truncated { .. }
                | StopReason::EndOfFile
        ),
        "{report}"
    );
    let bag = read_bag(&out).unwrap();
    assert!(bag.is_complete());
    let seqs: Vec<u32> = bag.channels[0]
        .messages
        .iter()
        .map(|m| m.sequence)
        .collect();
    assert_eq!(seqs, [1, 2, 3]);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn recover_names_bad_inputs() {
    let dir = tmp("bad");
    let out = dir.join("out.mcap");
    let check = |name: &str, bytes: Option<&[u8]>, want: &str| {
        let p = dir.join(name);
        if let Some(b) = bytes {
            std::fs::write(&p, b).unwrap();
        }
        let e = recover(&p, &out).unwrap_err();
        let msg = e.to_string();
        assert!(msg.contains(want), "{name}: {msg}");
        assert!(msg.contains(name), "{name}: {msg}");
        assert!(!out.exists());
    };
    check("missing.mcap", None, "cannot open");
    check("empty.mcap", Some(b""), "empty file");
    check("text.mcap", Some(b"just some text\n"), "not an MCAP file");
    check(
        "magic.mcap",
        Some(&mcap::MAGIC[..6]),
        "inside the MCAP magic",
    );
    let mut header = mcap::MAGIC.to_vec();
    header.extend_from_slice(&[0x01, 40, 0, 0, 0, 0, 0, 0, 0, 4, 0]);
    check(
        "header.mcap",
        Some(&header),
        "inside the MCAP header record",
    );
    let _ = std::fs::remove_dir_all(&dir);
}
