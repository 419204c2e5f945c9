//! The exciter and friction-monitor nodes: on a test bench, and in the one-process lockstep
//! executor with the simulator node (the multisine experiment of `launch-scripts/excite-sim`,
//! without DDS).

use pendulum_identify::node::{
    ExciterNode, FrictionMonitorNode, IN_COMMAND, IN_SAMPLE, OUT_COMMAND, OUT_ESTIMATE,
};
use pendulum_identify::{Combos, FrictionTracker, Multisine, MultisineSpec};
use pendulum_model::{rig::builtin, Rig};
use pendulum_msgs::io::ChannelMap;
use pendulum_msgs::{DiagnosticArray, Header, RcpCommand, RcpSample, Time};
use pendulum_runtime::bench::{on, Bench};
use pendulum_runtime::{Lockstep, RunEnd};
use pendulum_sim::{CartSetup, Pacing, Plant, SimNode, SimNodeConfig};

fn double() -> Rig {
    Rig::from_yaml_str(builtin::DOUBLE).unwrap()
}

fn multisine(duration_s: f64) -> Multisine {
    Multisine::new(MultisineSpec {
        duration_s,
        ..MultisineSpec::default()
    })
    .unwrap()
}

fn sample(seq: u32, last_command: u32) -> RcpSample {
    RcpSample {
        header: Header {
            stamp: Time::from_nanos(seq as i64 * 1_000_000),
            frame_id: "rig".into(),
        },
        sequence: seq,
        unit_time_us: 5_000_000 + seq as u64 * 1000,
        last_command_sequence: last_command,
        ..RcpSample::default()
    }
}

fn monitor(rig: &Rig) -> FrictionMonitorNode {
    let map = ChannelMap::for_links(rig.links.len());
    let q = std::f64::consts::TAU / 10000.0;
    let tracker =
        FrictionTracker::new(&Combos::from_rig(rig).unwrap(), 1e-3, 0.5, 0.95, &[q; 2]).unwrap();
    FrictionMonitorNode::new("rig", rig.clone(), map, tracker)
}

#[test]
fn the_exciter_answers_each_sample_with_the_signal_half_an_interval_ahead() {
    let map = ChannelMap::for_links(2);
    let (mut hold, _) = Bench::start(ExciterNode::new("rig", map.clone(), 1000.0, None), 0.0);
    let c = on::<RcpCommand>(&hold.input(0.001, IN_SAMPLE, sample(7, 0)), OUT_COMMAND);
    assert_eq!(c.len(), 1);
    assert_eq!((c[0].answers_sample, c[0].sequence), (7, 1));
    assert_ne!(c[0].flags & RcpCommand::FLAG_ARM, 0);
    assert_eq!(c[0].dac[map.accel_dac], 0.0);

    let ms = multisine(2.0);
    let (mut b, _) = Bench::start(
        ExciterNode::new("rig", map.clone(), 1000.0, Some(ms.clone())),
        0.0,
    );
    for k in 1..=3000u32 {
        let out = b.input(k as f64 * 1e-3, IN_SAMPLE, sample(k, k - 1));
        let c = &on::<RcpCommand>(&out, OUT_COMMAND)[0];
        // Time from the first sample's unit clock; applied over the next interval.
        let t = (k - 1) as f64 * 1e-3;
        let u = map.accel_to_volts(ms.acceleration(t + 1.5e-3));
        assert_eq!(c.dac[map.accel_dac], u, "sample {k}");
    }
    assert_eq!(b.node.commands(), 3000);
}

#[test]
fn a_sample_waits_for_the_command_it_reports() {
    let rig = double();
    let (mut b, _) = Bench::start(monitor(&rig), 0.0);
    // Sample 1 reports command 1, which is not known yet: it waits.
    b.input(0.001, IN_SAMPLE, sample(1, 1));
    assert_eq!(b.node.counts(), (0, 0));
    let cmd = RcpCommand {
        sequence: 1,
        answers_sample: 1,
        flags: RcpCommand::FLAG_ARM,
        ..RcpCommand::default()
    };
    b.input(0.0011, IN_COMMAND, cmd);
    assert_eq!(b.node.counts(), (1, 0));
    // Commands that never come: the oldest waiting samples are given up.
    for k in 2..=250u32 {
        b.input(k as f64 * 1e-3, IN_SAMPLE, sample(k, 1000 + k));
    }
    assert_eq!(b.node.counts(), (1, 249 - 200));
}

#[test]
fn multisine_experiment_in_lockstep_tracks_the_frictions() {
    let rig = double();
    let n = rig.links.len();
    let map = ChannelMap::for_links(n);
    let setup = CartSetup {
        rig: rig.clone(),
        channels: map.clone(),
        angles: vec![-std::f64::consts::PI, 0.0],
        cart_m: 0.0,
        rate_hz: 1000.0,
        substeps: 2,
        noise_counts: 0.5,
        seed: 1,
        param_error: 0.0,
        param_seed: 1,
        frame_id: "rig".into(),
        watchdog_ticks: pendulum_sim::DEFAULT_WATCHDOG_TICKS,
    };
    let mut ls = Lockstep::new();
    let sim = ls.add(SimNode::new(
        Plant::cart(&setup).unwrap(),
        SimNodeConfig {
            ns: "rig".into(),
            pacing: Pacing::Lockstep {
                step_timeout_s: 1.0,
            },
            duration_s: Some(3.0),
            impulses: vec![],
        },
    ));
    let ex = ls.add(ExciterNode::new("rig", map, 1000.0, Some(multisine(2.5))));
    let mon = ls.add(monitor(&rig));
    let end = ls.run(None, None).unwrap();
    assert!(
        matches!(&end, RunEnd::Finished { node, .. } if node == "/rig/sim"),
        "{end:?}"
    );
    let ticks = ls.node::<SimNode>(sim).unwrap().plant().stats().ticks;
    assert_eq!(ticks, 3000);
    assert_eq!(
        ls.node::<SimNode>(sim)
            .unwrap()
            .plant()
            .stats()
            .late_commands,
        0
    );
    assert_eq!(ls.node::<ExciterNode>(ex).unwrap().commands() as u64, ticks);
    let m = ls.node::<FrictionMonitorNode>(mon).unwrap();
    let (used, dropped) = m.counts();
    assert_eq!(dropped, 0);
    assert!(used >= ticks - 2, "{used} of {ticks}");
    let e = m.estimate();
    assert!(e.windows >= 5, "{e:?}");
    // Started at the simulated rig's frictions: it stays near them.
    let truth = Combos::from_rig(&rig).unwrap();
    assert!(
        (e.c[0] / truth.c[0] - 1.0).abs() < 0.5,
        "{:?} vs {:?}",
        e.c,
        truth.c
    );
}

#[test]
fn each_window_publishes_the_estimate() {
    let rig = double();
    let (mut b, _) = Bench::start(monitor(&rig), 0.0);
    let mut published: Vec<DiagnosticArray> = Vec::new();
    for k in 1..=1200u32 {
        let out = b.input(k as f64 * 1e-3, IN_SAMPLE, sample(k, 0));
        published.extend(on::<DiagnosticArray>(&out, OUT_ESTIMATE));
    }
    // Windows of 500 samples, the next starting where the last ended.
    assert_eq!(published.len(), 2, "{published:?}");
    let s = &published[0].status[0];
    assert_eq!(s.name, "pendulum_identify: friction");
    assert!(s.message.starts_with("c = ["), "{}", s.message);
    assert!(s.values.iter().any(|kv| kv.key == "c2_std_error"));
    assert_eq!(published[0].header.stamp, sample(501, 0).header.stamp);
}
