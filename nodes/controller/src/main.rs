//! `pendulum-controller`: LQ balancing as a ROS 2 node (see the crate doc).

use std::time::Duration;

use anyhow::Context as _;
use pendulum_controller::{command, LqBalance, LqConfig, SampleIndex};
use pendulum_model::{Equilibrium, Rig};
use pendulum_msgs::io::ChannelMap;
use pendulum_msgs::{
    DiagnosticArray, DiagnosticStatus, JointState, KeyValue, RcpCommand, RcpSample,
};
use pendulum_ros::args::Args;
use pendulum_ros::mio1::{Events, Interest, Poll, Token};
use pendulum_ros::shutdown::Shutdown;
use pendulum_ros::topics::{self, RigTopics};
use pendulum_ros::{qos, RosEnv, RosNode};

const USAGE: &str = "\
usage: pendulum-controller --rig FILE [options]
  --rig FILE             rig file (YAML): the model the LQR is designed on
  --channels FILE        channel map (YAML); default: acceleration on DAC 0, 3 (m/s^2)/V
  --ns NAME              topic namespace (default cart_pendulum)
  --equilibrium E        e.g. up-up-up (default: all up)
  --q Q1,..,Q9           diagonal of Q (default 100 on positions, 1 on rates, 10 on int y)
  --r R                  input weight (default 1)
  --max-angle DEG        disarm when a joint is further from the equilibrium (default 30)
  --rate HZ              the unit's sample rate (default 1000)";

const SAMPLES: Token = Token(0);
const STATES: Token = Token(1);

fn main() -> std::process::ExitCode {
    match run() {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("pendulum-controller: {e:#}");
            std::process::ExitCode::FAILURE
        }
    }
}

fn run() -> anyhow::Result<()> {
    let mut args = Args::from_env(&[], USAGE)?;
    let rig_path: String = args.required("rig")?;
    let channels_path = args.opt("channels");
    let ns: String = args.get("ns", topics::CART_PENDULUM.to_string())?;
    let eq = args.opt("equilibrium");
    let q = args.opt("q");
    let r: Option<f64> = args
        .opt("r")
        .map(|s| s.parse())
        .transpose()
        .context("--r")?;
    let max_angle: f64 = args.get("max-angle", 30.0)?;
    let period = 1.0 / args.get::<f64>("rate", 1000.0)?;
    args.finish()?;

    let rig = Rig::load(&rig_path)?;
    let n = rig.links.len();
    let map = match &channels_path {
        None => ChannelMap::for_links(n),
        Some(p) => {
            let text = std::fs::read_to_string(p).with_context(|| format!("cannot read {p}"))?;
            ChannelMap::from_yaml(&text, n).with_context(|| p.clone())?
        }
    };
    let mut cfg = LqConfig::upright(n);
    cfg.max_angle_deg = max_angle;
    if let Some(e) = eq {
        cfg.equilibrium = Equilibrium::parse_for(&e, n)?;
    }
    if let Some(q) = q {
        cfg.weights.q = q
            .split(',')
            .map(|v| v.trim().parse::<f64>())
            .collect::<Result<_, _>>()
            .with_context(|| format!("--q {q:?}"))?;
    }
    if let Some(r) = r {
        cfg.weights.r = r;
    }
    let eq_name = cfg.equilibrium.to_string();
    let mut ctrl = LqBalance::new(&rig, cfg)?;
    eprintln!(
        "pendulum-controller: LQR at {eq_name}, K = {:?}, Riccati residual {:.1e}",
        ctrl.gain()
            .iter()
            .map(|k| (k * 1000.0).round() / 1000.0)
            .collect::<Vec<_>>(),
        ctrl.riccati_residual()
    );

    let shutdown = Shutdown::install()?;
    let env = RosEnv::from_env()?;
    let topics = RigTopics::new(&ns);
    let mut node = RosNode::new(&topics.node("controller"), &env)?;
    let stream = qos::stream();
    let mut sample_sub = node.subscription::<RcpSample>(&topics.sample(), &stream)?;
    let mut state_sub = node.subscription::<JointState>(&topics.joint_states(), &stream)?;
    let command_pub = node.publisher::<RcpCommand>(&topics.command(), &stream)?;
    let diag_pub =
        node.publisher::<DiagnosticArray>(topics::DIAGNOSTICS, &qos::default_profile())?;

    let mut poll = Poll::new()?;
    poll.registry()
        .register(&mut sample_sub, SAMPLES, Interest::READABLE)?;
    poll.registry()
        .register(&mut state_sub, STATES, Interest::READABLE)?;
    let mut events = Events::with_capacity(8);
    let mut index = SampleIndex::new(256);
    let (mut seq, mut bad_states, mut unmatched) = (0u32, 0u64, 0u64);
    let mut reported_fault = false;
    while !shutdown.requested() {
        if let Err(e) = poll.poll(&mut events, Some(Duration::from_millis(100))) {
            if e.kind() == std::io::ErrorKind::Interrupted {
                continue;
            }
            return Err(e.into());
        }
        // Samples first: a state's sample is (nearly always) already here, one hop away.
        while let Ok(Some((s, _))) = sample_sub.take() {
            index.insert(s.header.stamp, s.sequence);
        }
        loop {
            let js = match state_sub.take() {
                Ok(Some((js, _))) => js,
                Ok(None) => break,
                Err(e) => {
                    bad_states += 1;
                    eprintln!("pendulum-controller: undecodable joint state: {e}");
                    continue;
                }
            };
            let out = match ctrl.step(&js) {
                Ok(o) => o,
                Err(e) => {
                    bad_states += 1;
                    if bad_states <= 10 {
                        eprintln!("pendulum-controller: {e}");
                    }
                    continue;
                }
            };
            if let (Some(f), false) = (ctrl.fault(), reported_fault) {
                eprintln!("pendulum-controller: FAULT, outputs disarmed: {f}");
                reported_fault = true;
            }
            if index.lookup(js.header.stamp).is_none() {
                while let Ok(Some((s, _))) = sample_sub.take() {
                    index.insert(s.header.stamp, s.sequence);
                }
            }
            let answers = match index.lookup_or_infer(js.header.stamp, period) {
                Some((a, exact)) => {
                    if !exact {
                        unmatched += 1;
                    }
                    a
                }
                None => {
                    unmatched += 1;
                    0
                }
            };
            seq = seq.wrapping_add(1);
            let cmd = command(&map, out, seq, answers, &js.header);
            command_pub
                .publish(cmd)
                .map_err(|e| anyhow::anyhow!("publish command: {e}"))?;
            if seq % 1000 == 0 {
                let d = DiagnosticArray {
                    header: js.header.clone(),
                    status: vec![DiagnosticStatus {
                        level: if ctrl.fault().is_some() {
                            DiagnosticStatus::ERROR
                        } else if bad_states > 0 || unmatched > 0 {
                            DiagnosticStatus::WARN
                        } else {
                            DiagnosticStatus::OK
                        },
                        name: "pendulum_controller: lq".into(),
                        message: ctrl.fault().unwrap_or("balancing").to_string(),
                        hardware_id: topics.namespace().into(),
                        values: vec![
                            KeyValue::new("commands", seq),
                            KeyValue::new("bad_states", bad_states),
                            KeyValue::new("inferred_sample_sequences", unmatched),
                            KeyValue::new("u", format!("{:.4}", out.u)),
                            KeyValue::new("integral_y", format!("{:.5}", ctrl.integral())),
                        ],
                    }],
                };
                let _ = diag_pub.publish(d);
            }
        }
    }
    eprintln!(
        "pendulum-controller: {seq} commands, {bad_states} bad states, {unmatched} sample sequences inferred{}",
        ctrl.fault()
            .map(|f| format!(", fault: {f}"))
            .unwrap_or_default()
    );
    std::thread::sleep(Duration::from_millis(200));
    Ok(())
}
