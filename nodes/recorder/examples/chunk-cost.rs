//! What finishing a chunk costs the recorder's reception thread: 20 s of the rig's loop
//! topics at 1 kHz (sample, command, joint states, true state, controller status, clock;
//! values that change like a run's) written as the recorder binary writes them
//! ([`BagWriter::spooled`]: mcap's in-memory chunks, the file I/O on the writer thread) to a
//! file in the temporary directory, with the time of every write that finished a chunk (zstd
//! compression of the chunk, handing its bytes to the queue) and of the other writes. Prints
//! the figures; asserts nothing.
//!
//! `cargo run --release -p pendulum_recorder --features cli --example chunk-cost`

use std::time::Instant;

use pendulum_msgs::{Clock, ControllerStatus, Header, JointState, RcpCommand, RcpSample, Time};
use pendulum_recorder::spool::SpoolSink;
use pendulum_recorder::BagWriter;

type Mem = BagWriter<SpoolSink>;

fn main() {
    let qos = pendulum_runtime::Qos::STREAM.offered_qos_yaml();
    let path = std::env::temp_dir().join(format!("chunk-cost-{}.mcap", std::process::id()));
    let mut w = BagWriter::spooled(&path).unwrap();
    let sample = w.add_topic::<RcpSample>("/r/rcp/sample", &qos).unwrap();
    let command = w.add_topic::<RcpCommand>("/r/rcp/command", &qos).unwrap();
    let est = w.add_topic::<JointState>("/r/joint_states", &qos).unwrap();
    let tru = w
        .add_topic::<JointState>("/r/sim/true_state", &qos)
        .unwrap();
    let status = w
        .add_topic::<ControllerStatus>("/r/controller/status", &qos)
        .unwrap();
    let clock = w.add_topic::<Clock>("/clock", &qos).unwrap();
    let names: Vec<String> = ["cart", "theta1", "theta2", "theta3"]
        .map(String::from)
        .to_vec();
    let (mut chunk_ns, mut other_ns) = (Vec::new(), Vec::new());
    let t0 = 1_800_000_000_000_000_000i64;
    for i in 0..20_000u32 {
        let ns = t0 + i as i64 * 1_000_000;
        let header = Header {
            stamp: Time::from_nanos(ns),
            frame_id: "rig".into(),
        };
        let t = i as f64 * 1e-3;
        let js = JointState {
            header: header.clone(),
            name: names.clone(),
            position: vec![0.1 * t.sin(), 0.01 * t.cos(), -0.02 * t.sin(), 0.005],
            velocity: vec![0.1 * t.cos(), -0.01 * t.sin(), 0.02, 0.0],
            effort: vec![],
        };
        let s = RcpSample {
            header: header.clone(),
            sequence: i,
            ..RcpSample::default()
        };
        let c = RcpCommand {
            header: header.clone(),
            sequence: i,
            answers_sample: i,
            ..RcpCommand::default()
        };
        let st = ControllerStatus {
            header: header.clone(),
            mode: "balance".into(),
            u: 0.3 * t.sin(),
            armed: true,
            ..ControllerStatus::default()
        };
        let log = ns as u64 + 200_000;
        let mut timed = |ch, msg: &dyn Fn(&mut Mem, u16)| {
            let before = w.unflushed_messages();
            let start = Instant::now();
            msg(&mut w, ch);
            let took = start.elapsed().as_nanos() as u64;
            if w.unflushed_messages() < before {
                chunk_ns.push(took);
            } else {
                other_ns.push(took);
            }
        };
        let seq = i + 1;
        let clk = Clock {
            clock: header.stamp,
        };
        timed(clock, &|w, ch| {
            w.write_message(ch, seq, log, log, &clk).unwrap()
        });
        timed(sample, &|w, ch| {
            w.write_message(ch, seq, log, log, &s).unwrap()
        });
        timed(tru, &|w, ch| {
            w.write_message(ch, seq, log, log, &js).unwrap()
        });
        timed(est, &|w, ch| {
            w.write_message(ch, seq, log, log, &js).unwrap()
        });
        timed(command, &|w, ch| {
            w.write_message(ch, seq, log, log, &c).unwrap()
        });
        timed(status, &|w, ch| {
            w.write_message(ch, seq, log, log, &st).unwrap()
        });
    }
    drop(w.finish().unwrap()); // the writer thread has written everything
    let size = std::fs::metadata(&path).map_or(0, |m| m.len());
    let _ = std::fs::remove_file(&path);
    let stats = |v: &mut Vec<u64>| {
        v.sort_unstable();
        let p = |q: f64| v[((v.len() - 1) as f64 * q) as usize] as f64 / 1e3;
        (v.len(), p(0.5), p(0.99), *v.last().unwrap() as f64 / 1e3)
    };
    let (n, p50, p99, max) = stats(&mut chunk_ns);
    println!(
        "{} messages, {:.1} MB file; writes that finished a chunk: {n}, p50 {p50:.0} us, p99 {p99:.0} us, max {max:.0} us",
        6 * 20_000,
        size as f64 / 1e6
    );
    let (n, p50, p99, max) = stats(&mut other_ns);
    println!("other writes: {n}, p50 {p50:.1} us, p99 {p99:.1} us, max {max:.0} us");
}
